"""coolgas against an external ED code, side by side in the same minutes: disks (issue 15), spheres (13).

::

    python benchmarks/bench_anchor.py --edmd /path/to/Cylinder2D/mdhdd --n 10000 --collisions 2000000
    python benchmarks/bench_anchor.py --edmd /path/to/mdhdd --n 99856 --rounds 3 --json

The anchor is l09rin/EDMD's ``harddisks`` (a 2D fork of Smallenburg's EDMD: cells, neighbour shells,
a calendar of event lists), built outside this repository::

    git clone https://github.com/l09rin/EDMD && cd EDMD/Cylinder2D && make mdhdd

Nothing of it is part of coolgas; this script only runs the binary. Both codes simulate the same
scene: N monodisperse elastic disks at area fraction nu (default 0.25) from a random start with
Maxwell-Boltzmann velocities. Every round runs the anchor once, then ``python -m solver.bench --json``
once (same N, nu, about the same number of collisions), so a change of machine load hits both alike.
A rate is pair collisions per second of process CPU time: for the anchor its whole process
(``os.wait4`` rusage; set-up is ~1 % of a run of 2e6 collisions at N = 1e4, and is counted against
it), for coolgas the event loop (``collisions_per_cpu_s``). The anchor's simulated time for the
requested collisions is calibrated once by a short run. Prints per-round rates and the medians with
their ratio. Not a test: pytest does not collect it.

``--dimension 3`` runs spheres instead (issue 13), against Smallenburg's EDMD ``Cell`` variant
(FSmallenburg/EDMD), also built outside this repository. Its ``main`` takes no arguments, so the
anchor is a build whose ``main`` is replaced by one that reads ``N NU COLLISIONS`` from its command
line, sets ``initialconfig = 1`` (fcc start; N must be 4 m^3), ``maxtime`` and ``writeinterval`` out
of reach, calls ``init()``, runs ``step()`` until 20 N collisions (``colcounter``) for warm-up, then
times ``COLLISIONS`` more with ``clock()`` and prints
``RATE N R M/s (C collisions in T s)``; built with the Makefile's flags
(``gcc -Ofast -funroll-loops -march=native``)::

    python benchmarks/bench_anchor.py --dimension 3 --edmd /path/to/EDMD/Cell/md --n 10000 --rounds 5

The anchor runs at the 4 m^3 nearest to ``--n`` (10976 for 1e4, 97556 for 1e5), in a scratch
directory (it writes a pressure file); its rate is its own timed loop in CPU time, after set-up and
warm-up, and coolgas's is ``python -m solver.bench --dimension 3`` (which equilibrates first, too).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from bench_ab import solver_bench  # the sibling script (this directory is on sys.path when run)

REPO = Path(__file__).resolve().parents[1]
_LINE = re.compile(r"Simtime: ([0-9.eE+-]+), Collisions: (\d+)")


def edmd_input(n: int, nu: float, sim_time: float, seed: int) -> str:
    """The anchor's parameter file: monodisperse (size ratio 1, all large), random start, no
    thermostat, no snapshots inside the run, ten progress lines."""
    return (
        f"N_particles {n}\narea_fraction {nu}\ninitial_configuration random\nsize_ratio 1.0\n"
        f"large_spheres_fraction 1.0\ntime {sim_time}\nsnapshots {10 * sim_time}\n"
        f"write_interval {sim_time / 10}\nseed {seed}\n"
    )


def run_edmd(binary: Path, n: int, nu: float, sim_time: float, seed: int = 1) -> dict:
    """One anchor run in a scratch directory, waited for with ``os.wait4`` so that its own rusage is
    read: ``{"collisions", "cpu_s", "rate"}`` (M collisions per CPU-second, whole process)."""
    with tempfile.TemporaryDirectory(prefix="coolgas-anchor-") as tmp:
        (Path(tmp) / "input.dat").write_text(edmd_input(n, nu, sim_time, seed))
        log = Path(tmp) / "stdout.txt"
        with open(log, "w") as fh:
            proc = subprocess.Popen([str(binary), "input.dat"], cwd=tmp, stdout=fh, stderr=subprocess.STDOUT)
            _, status, usage = os.wait4(proc.pid, 0)
            proc.returncode = os.waitstatus_to_exitcode(status)
        out = log.read_text(errors="replace")
    if proc.returncode != 0:
        raise RuntimeError(f"{binary} exited with status {proc.returncode}:\n{out[-2000:]}")
    hits = _LINE.findall(out)
    if not hits:
        raise RuntimeError(f"{binary}: no 'Simtime: ..., Collisions: ...' line in its output:\n{out[-2000:]}")
    coll = int(hits[-1][1])
    cpu = usage.ru_utime + usage.ru_stime
    return {"collisions": coll, "cpu_s": cpu, "rate": coll / cpu / 1e6}


_RATE3 = re.compile(r"RATE (\d+) ([0-9.eE+-]+) M/s \((\d+) collisions in ([0-9.eE+-]+) s\)")


def edmd3_n(n: int) -> int:
    """The sphere count 4 m^3 nearest to *n* (the 3D anchor starts from an fcc lattice of m^3 cells)."""
    m = max(1, round((n / 4.0) ** (1.0 / 3.0)))
    return 4 * m**3


def run_edmd3(binary: Path, n: int, nu: float, collisions: int) -> dict:
    """One run of the 3D anchor (``BINARY N NU COLLISIONS``, see the module docstring) in a scratch
    directory: ``{"n", "collisions", "cpu_s", "rate"}`` as it printed them (M collisions per
    CPU-second of its timed loop)."""
    with tempfile.TemporaryDirectory(prefix="coolgas-anchor3-") as tmp:
        res = subprocess.run(
            [str(binary), str(n), str(nu), str(collisions)], cwd=tmp, capture_output=True, text=True
        )
    out = res.stdout + res.stderr
    if res.returncode != 0:
        raise RuntimeError(f"{binary} exited with status {res.returncode}:\n{out[-2000:]}")
    hits = _RATE3.findall(out)
    if not hits:
        raise RuntimeError(
            f"{binary}: no 'RATE N R M/s (C collisions in T s)' line in its output (is it the 3D "
            f"anchor build described in benchmarks/bench_anchor.py?):\n{out[-2000:]}"
        )
    n_run, rate, coll, cpu = hits[-1]
    return {"n": int(n_run), "collisions": int(coll), "cpu_s": float(cpu), "rate": float(rate)}


def run_coolgas(n: int, nu: float, collisions: int, tree: Path, dimension: int = 2) -> dict:
    """``python -m solver.bench --json`` in *tree* (its ``solver`` package is the one imported)."""
    rec = solver_bench(
        tree, n=n, packing_fraction=nu, collisions=collisions, dimension=None if dimension == 2 else dimension
    )
    return {"collisions": rec["collisions"], "cpu_s": rec["cpu_s"], "rate": rec["collisions_per_cpu_s"] / 1e6}


def main(argv=None) -> int:
    """The command line; an anchor or coolgas run that fails ends it with its message and exit code 1."""
    try:
        return _main(argv)
    except RuntimeError as e:
        print(f"bench_anchor: {e}", file=sys.stderr)
        return 1


def _main(argv) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--edmd",
        type=Path,
        required=True,
        help="the anchor's binary (2D: Cylinder2D/mdhdd; 3D: Cell/md, main as in the docstring)",
    )
    p.add_argument(
        "--dimension", type=int, choices=(2, 3), default=2, help="disks (2, default) or spheres (3)"
    )
    p.add_argument("--n", type=int, default=10000)
    p.add_argument("--packing-fraction", type=float, default=0.25)
    p.add_argument("--collisions", type=int, default=2_000_000)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--tree", type=Path, default=REPO, help="source tree of coolgas (default: this one)")
    p.add_argument("--json", action="store_true", help="print one JSON object at the end")
    a = p.parse_args(argv)
    if not (a.edmd.is_file() and os.access(a.edmd, os.X_OK)):
        build = (
            "'make mdhdd' in Cylinder2D"
            if a.dimension == 2
            else "'make' in Cell, with the main of this script's docstring"
        )
        p.error(f"--edmd {a.edmd}: not an executable file (build it with {build})")
    if a.n < 4 or a.collisions < 1000 or a.rounds < 1 or not (0.0 < a.packing_fraction < 0.8):
        p.error("need --n >= 4, --collisions >= 1000, --rounds >= 1 and 0 < --packing-fraction < 0.8")
    if a.dimension == 2:
        # calibrate the anchor's simulated time for the requested collisions (rate ~ steady after t ~ 1)
        probe = run_edmd(a.edmd, a.n, a.packing_fraction, 2.0)
        sim_time = 2.0 * a.collisions / max(probe["collisions"], 1)
        print(f"anchor: {probe['collisions']} collisions in t = 2; t = {sim_time:.4g} per round", flush=True)
        n_anchor = a.n

        def anchor(k):
            return run_edmd(a.edmd, a.n, a.packing_fraction, sim_time, seed=1 + k)
    else:
        n_anchor = edmd3_n(a.n)

        def anchor(k):
            return run_edmd3(a.edmd, n_anchor, a.packing_fraction, a.collisions)

    rows = []
    for k in range(a.rounds):
        e = anchor(k)
        c = run_coolgas(a.n, a.packing_fraction, a.collisions, a.tree, dimension=a.dimension)
        rows.append({"anchor": e, "coolgas": c})
        print(
            f"round {k + 1}: anchor {e['rate']:.3f} M/s ({e['collisions']} in {e['cpu_s']:.1f} s), "
            f"coolgas {c['rate']:.3f} M/s ({c['collisions']} in {c['cpu_s']:.1f} s), "
            f"ratio {c['rate'] / e['rate']:.2f}",
            flush=True,
        )
    ma = statistics.median(r["anchor"]["rate"] for r in rows)
    mc = statistics.median(r["coolgas"]["rate"] for r in rows)
    ratios = [r["coolgas"]["rate"] / r["anchor"]["rate"] for r in rows]
    nu = a.packing_fraction
    at = "" if n_anchor == a.n else f" (anchor {n_anchor})"
    print(
        f"{a.dimension}D, N = {a.n}{at}, nu = {nu}: medians anchor {ma:.3f}, coolgas {mc:.3f} M/s: "
        f"{mc / ma:.2f}x (rounds {min(ratios):.2f}-{max(ratios):.2f}x)"
    )
    if a.json:
        doc = {"dimension": a.dimension, "n": a.n, "n_anchor": n_anchor, "packing_fraction": nu}
        print(json.dumps({**doc, "rounds": rows, "ratio": mc / ma}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
