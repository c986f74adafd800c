"""Interleaved A/B comparison of the engine between source trees or git revisions.

::

    python benchmarks/bench_ab.py b0d869f HEAD --n 1000000 --collisions 1500000 --rounds 4
    python benchmarks/bench_ab.py /path/to/tree-a /path/to/tree-b --n 100000
    python benchmarks/bench_ab.py REV_A REV_B --dimension 3 --n 100000   # spheres (nu = volume fraction)
    python benchmarks/bench_ab.py REV_A REV_B --workload --n 10000 --rounds 3   # the campaign's regimes

Each argument is a directory holding a ``solver/`` package or a git revision of this repository
(checked out into a temporary worktree, removed afterwards). Every round runs
``python -m solver.bench --json`` once per tree, in the tree's directory so that its ``solver`` is
the one imported, and the rounds alternate between trees, so a change of machine load hits all of
them alike. Prints the median of the CPU-time event rates per tree and its ratio to the first. This
is how the A/B medians of docs/performance-notes.md were measured. With ``--workload`` each
invocation is instead
``benchmarks/profile_workload.py --no-profile --no-probes --rounds 1`` of this tree, importing the
tree's ``solver`` (PYTHONPATH), on the paper campaign's saved states (made once by that script):
one rate per regime (r, tau). Not a test: pytest does not collect it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _tree(arg: str, tmp: Path, made: list[Path]) -> Path:
    p = Path(arg)
    if (p / "solver").is_dir():
        return p.resolve()
    dest = tmp / f"wt{len(made)}"
    r = subprocess.run(
        ["git", "-C", str(REPO), "worktree", "add", "--detach", str(dest), arg],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        raise SystemExit(
            f"bench_ab: {arg!r} is neither a directory with solver/ nor a git revision "
            f"of {REPO}: {r.stderr.strip()}"
        )
    made.append(dest)
    return dest


def _workload(tree: Path, a) -> dict:
    cmd = [
        sys.executable,
        str(REPO / "benchmarks" / "profile_workload.py"),
        "--no-profile",
        "--no-probes",
        "--rounds",
        "1",
        "--per-particle",
        str(a.per_particle),
        "--json",
    ]
    if a.n_given:
        cmd += ["--n", str(a.n)]
    cmd += a.workload_args.split()
    env = {**os.environ, "PYTHONPATH": str(tree)}
    r = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise SystemExit(f"bench_ab: profile_workload failed in {tree}:\n{r.stderr}")
    rows = json.loads(r.stdout)["rows"]
    return {f"r={w['restitution']:g} tau={w['tau']:g}": float(w["collisions_per_cpu_s"]) for w in rows}


def solver_bench(tree: Path, **options) -> dict:
    """The record of ``python -m solver.bench --json`` run in *tree* (so that its ``solver`` is the
    one imported), with *options* as its options (``packing_fraction=0.25``: ``--packing-fraction
    0.25``; None: left out). RuntimeError with the end of its stderr if it fails. Shared with
    benchmarks/bench_anchor.py."""
    cmd = [sys.executable, "-m", "solver.bench", "--json"]
    for key, value in options.items():
        if value is not None:
            cmd += [f"--{key.replace('_', '-')}", str(value)]
    r = subprocess.run(cmd, cwd=tree, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"solver.bench failed in {tree}:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def _rate(tree: Path, a) -> float:
    try:
        rec = solver_bench(
            tree,
            n=a.n,
            packing_fraction=a.packing_fraction,
            collisions=a.collisions,
            repeat=a.repeat,
            dimension=None if a.dimension == 2 else a.dimension,  # older trees have no --dimension
        )
    except RuntimeError as e:
        raise SystemExit(f"bench_ab: {e}") from None
    return float(rec["collisions_per_cpu_s"])


def _main_workload(a) -> int:
    made: list[Path] = []
    with tempfile.TemporaryDirectory() as tmp:
        try:
            trees = [_tree(t, Path(tmp), made) for t in a.trees]
            rates: list[dict[str, list[float]]] = [{} for _ in trees]
            for k in range(a.rounds):
                for i, t in enumerate(trees):
                    for key, v in _workload(t, a).items():
                        rates[i].setdefault(key, []).append(v)
                print(f"round {k + 1}/{a.rounds} done", file=sys.stderr)
        finally:
            for d in made:
                subprocess.run(
                    ["git", "-C", str(REPO), "worktree", "remove", "--force", str(d)], capture_output=True
                )
    print(f"campaign regimes, {a.rounds} interleaved rounds, median of collisions per CPU-second:")
    for key in rates[0]:
        base = statistics.median(rates[0][key])
        cells = []
        for name, r in zip(a.trees, rates):
            med = statistics.median(r[key])
            cells.append(f"{name}: {med / 1e6:.3f} M/s (x{med / base:.3f})")
        print(f"  {key}: " + "; ".join(cells))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trees", nargs="+", help="directories with solver/ or git revisions")
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--packing-fraction", type=float, default=0.25)
    ap.add_argument("--dimension", type=int, choices=(2, 3), default=2, help="2: disks, 3: spheres")
    ap.add_argument("--collisions", type=int, default=2_000_000)
    ap.add_argument("--repeat", type=int, default=3, help="timed repetitions per invocation")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--workload", action="store_true", help="the campaign's regimes (profile_workload.py)")
    ap.add_argument(
        "--per-particle", type=float, default=20.0, help="with --workload: collisions per particle"
    )
    ap.add_argument(
        "--workload-args", default="", help="with --workload: more options of profile_workload.py"
    )
    a = ap.parse_args(argv)
    a.n_given = any(x == "--n" or x.startswith("--n=") for x in (argv if argv is not None else sys.argv[1:]))
    if a.workload:
        return _main_workload(a)
    made: list[Path] = []
    with tempfile.TemporaryDirectory() as tmp:
        try:
            trees = [_tree(t, Path(tmp), made) for t in a.trees]
            for t in trees:  # compile (or load the cache) outside the timed rounds
                warm = argparse.Namespace(**{**vars(a), "n": 1000, "collisions": 1000, "repeat": 1})
                _rate(t, warm)
            rates: list[list[float]] = [[] for _ in trees]
            for k in range(a.rounds):
                for i, t in enumerate(trees):
                    rates[i].append(_rate(t, a))
                print(
                    f"round {k + 1}/{a.rounds}: " + ", ".join(f"{r[-1] / 1e6:.3f}" for r in rates) + " M/s",
                    file=sys.stderr,
                )
        finally:
            for d in made:
                subprocess.run(
                    ["git", "-C", str(REPO), "worktree", "remove", "--force", str(d)], capture_output=True
                )
    base = statistics.median(rates[0])
    print(
        f"N = {a.n}, {a.dimension}D, nu = {a.packing_fraction}, {a.rounds} interleaved rounds, median of "
        f"collisions per CPU-second:"
    )
    for name, r in zip(a.trees, rates):
        med = statistics.median(r)
        print(
            f"  {name}: {med / 1e6:.3f} M/s  (x{med / base:.3f}; rounds "
            + ", ".join(f"{v / 1e6:.3f}" for v in r)
            + ")"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
