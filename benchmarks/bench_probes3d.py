"""Cost of one sample of every 3D probe on cooled hard-sphere states, and A/B between two source trees.

Cooled states (r = 0.6, nu = 0.25, tc = 2.5e-6 s, 5 elastic collisions per sphere, then the 3D run to
``--tau``) are made once and kept in ``--cache`` (an .npz per N). Each probe of ``jobs/spheres3d.toml``
(its options) is timed in CPU time per sample (``time.process_time``), the median of ``--reps`` calls
after one untimed call.

    python benchmarks/bench_probes3d.py --n 10000 100000                  # this tree
    python benchmarks/bench_probes3d.py --ab DIR_A DIR_B --rounds 3 --n 10000 100000

``--ab`` runs the timing in a subprocess with ``PYTHONPATH=DIR`` (a tree made by
``git archive REV solver | tar -x -C DIR``), alternating A and B (B first in even rounds), and prints
the medians over rounds per probe and tree.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: The probes and options of jobs/spheres3d.toml.
NAMES = ("energy", "clusters", "rdf", "collision_counts", "snapshot", "velocity", "flow", "order")
OPTIONS = {
    "clusters": {"S": [0.1, 0.05, 0.2]},
    "order": {"cutoff": 1.4, "threshold": 0.7, "min_neighbours": 7, "taus": [1e9]},
    "snapshot": {"taus": [1e9]},
    "flow": {"taus": [1e9]},
}
SCENE = dict(packing_fraction=0.25, restitution=0.6, tc=2.5e-6, diameter=1e-3, mass=1.0, vbar0=0.1444)


def cooled(n: int, tau: float, cache: Path):
    """(scene, sim) at tau on the cooled state of N = n (made and cached when missing)."""
    from solver import Scene, Simulation

    scene = Scene(n_particles=n, seed=1, dimension=3, **SCENE)
    sim = Simulation(scene, bookkeeping={"counts"})
    path = cache / f"cooled3_n{n}_tau{tau:g}.npz"
    if path.exists():
        with np.load(path) as f:
            sim.set_state(f["positions"], f["velocities"])
    else:
        sim.equilibrate(5)
        sim.advance_to(float(scene.t_of(tau)))
        cache.mkdir(parents=True, exist_ok=True)
        np.savez(path, positions=sim.positions, velocities=sim.velocities)
    sim.advance_collisions(max(1, n // 20))  # collision counts since the last sample
    return scene, sim


def time_probes(n: int, tau: float, reps: int, cache: Path, names=NAMES) -> dict[str, float]:
    """ms of CPU time per sample of each probe (median of reps after one untimed call)."""
    from solver.probes import make_probes

    scene, sim = cooled(n, tau, cache)
    out = {}
    for name in names:
        p = make_probes([name], scene, {name: OPTIONS[name]} if name in OPTIONS else {})[0]
        p.sample(sim, 1, tau)
        ts = []
        for _ in range(reps):
            t = time.process_time()
            p.sample(sim, 1, tau)
            ts.append(time.process_time() - t)
        out[name] = 1e3 * float(np.median(ts))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--tau", type=float, default=50.0)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "coolgas-probes3d")
    ap.add_argument("--probes", nargs="+", default=list(NAMES))
    ap.add_argument("--ab", nargs=2, metavar=("DIR_A", "DIR_B"))
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if not a.ab:
        res = {n: time_probes(n, a.tau, a.reps, a.cache, a.probes) for n in a.n}
        if a.json:
            print(json.dumps(res))
        else:
            for n, r in res.items():
                print(f"N={n}: " + ", ".join(f"{k} {v:.3g} ms" for k, v in r.items()))
        return 0
    trees = {"A": a.ab[0], "B": a.ab[1]}
    got: dict[str, list[dict]] = {"A": [], "B": []}
    args = ["--n", *map(str, a.n), "--tau", str(a.tau), "--reps", str(a.reps), "--cache", str(a.cache)]
    args += ["--probes", *a.probes, "--json"]
    for rnd in range(a.rounds):
        for key in "AB" if rnd % 2 == 0 else "BA":
            env = {**os.environ, "PYTHONPATH": str(Path(trees[key]).resolve())}
            out = subprocess.run(
                [sys.executable, str(Path(__file__).resolve()), *args],
                env=env,
                capture_output=True,
                text=True,
                check=True,
                cwd=trees[key],
            ).stdout
            got[key].append(json.loads(out.strip().splitlines()[-1]))
            print(f"round {rnd + 1} {key}: {got[key][-1]}", file=sys.stderr)
    print("| N | probe | A ms | B ms | A/B |")
    print("|---|---|---|---|---|")
    for n in map(str, a.n):
        for p in [*a.probes, "all"]:
            if p == "all":
                va = [sum(r[n].values()) for r in got["A"]]
                vb = [sum(r[n].values()) for r in got["B"]]
            else:
                va = [r[n][p] for r in got["A"]]
                vb = [r[n][p] for r in got["B"]]
            ma, mb = float(np.median(va)), float(np.median(vb))
            print(f"| {n} | {p} | {ma:.3g} | {mb:.3g} | {ma / mb:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
