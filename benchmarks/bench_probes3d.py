"""Cost of one sample of every 3D probe on cooled hard-sphere states, and A/B between two source trees.

Cooled states (r = 0.6, nu = 0.25, tc = 2.5e-6 s, 5 elastic collisions per sphere, then the 3D run to
``--tau``) are made once and kept in ``--cache`` (an .npz per N). Each probe of ``jobs/spheres3d.toml``
(its options) is timed in CPU time per sample (``time.process_time``), the median of ``--reps`` calls
after one untimed call.

    python benchmarks/bench_probes3d.py --n 10000 100000                  # this tree
    python benchmarks/bench_probes3d.py --ab DIR_A DIR_B --rounds 3 --n 10000 100000
    python benchmarks/bench_probes3d.py --run 100000 --tau-max 100 --ab DIR_A DIR_B --rounds 2

``all (one list)`` is one sample of all the probes made together by ``make_probes`` (as a run makes
them: they share the positions and velocities of a sample); ``sim.positions`` and ``sim.velocities``
one read of the simulation's properties (once per sample in a run). ``--run N`` times a spheres3d-like run
instead (``jobs/spheres3d.toml``'s scene, probes and tau grid up to ``--tau-max``, r = 0.6, seed 0,
``--equilibrate`` elastic collisions per sphere), every probe in CPU time: the probe share of the run
with and without the equilibration.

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
    for name in ("positions", "velocities"):  # Simulation's properties (read once per sample by the probes)
        getattr(sim, name)
        ts = []
        for _ in range(reps):
            t = time.process_time()
            getattr(sim, name)
            ts.append(time.process_time() - t)
        out[f"sim.{name}"] = 1e3 * float(np.median(ts))
    probes = make_probes(list(names), scene, {k: v for k, v in OPTIONS.items() if k in names})
    ts = []
    for rep in range(reps + 1):
        t = time.process_time()
        for p in probes:
            p.sample(sim, 1 + rep, tau)
        ts.append(time.process_time() - t)
    out["all (one list)"] = 1e3 * float(np.median(ts[1:]))
    return out


def time_run(n: int, tau_max: float, equilibrate: float) -> dict:
    """A spheres3d-like run (r = 0.6, seed 0) to tau_max with every probe timed apart (CPU s)."""
    from solver import Scene, Simulation
    from solver.probes import make_probes

    scene = Scene(n_particles=n, seed=0, dimension=3, **SCENE)
    log = np.logspace(-2.0, 3.0, 60)
    log[-1] = 1000.0
    tau = np.concatenate([[0.0], log[log <= tau_max * (1 + 1e-12)]])
    t_grid = scene.t_of(tau)
    cpu0 = time.process_time()
    probes = make_probes(list(NAMES), scene, OPTIONS)
    sim = Simulation(scene, bookkeeping=frozenset().union(*(p.bookkeeping for p in probes)))
    sim.equilibrate(equilibrate)
    equil = time.process_time() - cpu0
    spent = dict.fromkeys(NAMES, 0.0)
    loop = 0.0
    for k in range(len(tau)):
        if k:
            t = time.process_time()
            sim.advance_to(float(t_grid[k]))
            loop += time.process_time() - t
        for p in probes:
            t = time.process_time()
            p.sample(sim, k, float(tau[k]))
            spent[p.name] += time.process_time() - t
    total = time.process_time() - cpu0
    probe = sum(spent.values())
    return {
        "samples": len(tau),
        "run_cpu_s": total,
        "equilibration_cpu_s": equil,
        "loop_cpu_s": loop,
        "probe_cpu_s": probe,
        "probe_share": probe / total,
        "probe_share_after_equilibration": probe / (total - equil),
        "per_probe_s": spent,
    }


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
    ap.add_argument("--run", type=int, metavar="N", help="time a spheres3d-like run of N spheres instead")
    ap.add_argument("--tau-max", type=float, default=100.0)
    ap.add_argument("--equilibrate", type=float, default=100.0)
    a = ap.parse_args(argv)
    if a.run and not a.ab:
        print(json.dumps(time_run(a.run, a.tau_max, a.equilibrate)))
        return 0
    if a.run:
        return _run_ab(a)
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
        for p in [*a.probes, "sum", "all (one list)", "sim.positions", "sim.velocities"]:
            if p == "sum":
                va = [sum(v for q, v in r[n].items() if q in a.probes) for r in got["A"]]
                vb = [sum(v for q, v in r[n].items() if q in a.probes) for r in got["B"]]
            else:
                va = [r[n][p] for r in got["A"]]
                vb = [r[n][p] for r in got["B"]]
            ma, mb = float(np.median(va)), float(np.median(vb))
            print(f"| {n} | {p} | {ma:.3g} | {mb:.3g} | {ma / mb:.2f} |")
    return 0


def _run_ab(a) -> int:
    """Interleaved A/B of :func:`time_run` (B first in odd rounds); medians per tree."""
    trees = {"A": a.ab[0], "B": a.ab[1]}
    got: dict[str, list[dict]] = {"A": [], "B": []}
    args = ["--run", str(a.run), "--tau-max", str(a.tau_max), "--equilibrate", str(a.equilibrate)]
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
            print(f"round {rnd + 1} {key}: {json.dumps(got[key][-1])}", file=sys.stderr)
    for key in "AB":
        recs = got[key]
        med = {k: float(np.median([r[k] for r in recs])) for k in recs[0] if k != "per_probe_s"}
        per = {p: float(np.median([r["per_probe_s"][p] for r in recs])) for p in NAMES}
        print(f"{key} ({trees[key]}): " + ", ".join(f"{k} {v:.4g}" for k, v in med.items()))
        print("    per probe (s): " + ", ".join(f"{p} {v:.3g}" for p, v in per.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
