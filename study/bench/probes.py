"""Section ``probes``: a bare run (sampled on a time grid, no probe) against the engine's own benchmark
(:func:`solver.bench.run`) and against each in-loop bookkeeping flag, and the cost of every sample
probe: its first call in a fresh process (loading its numba kernels from the on-disk cache), one
steady-state sample on a cooled state at each N, and a run of the demo campaign (``jobs/demo.toml``)
with every probe timed apart."""

from __future__ import annotations

import gc
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .config import CLUSTER_R, PACKING_FRACTION, TC_PAPER, Log
from .engine import warm_kernels

BOOKKEEPING_VARIANTS = {
    "bare": frozenset(),
    "counts": frozenset({"counts"}),
    "last_collision": frozenset({"last_collision"}),
    "virial": frozenset({"virial"}),
    "all": frozenset({"counts", "last_collision", "virial"}),
}

#: The variants of the loop table: the engine's own benchmark, then the bookkeeping variants.
LOOP_VARIANTS = ("solver.bench", *BOOKKEEPING_VARIANTS)


def _sampled_rate(
    n: int, seed: int, collisions: int, bookkeeping: frozenset, samples: int = 20
) -> tuple[float, float]:
    """A bare run as a campaign makes it: elastic, stopped at ``samples`` times where t and the
    collision count are recorded; same start and warm-up as :func:`solver.bench.run`.

    Returns collisions per second of wall time and per second of this process's CPU time (the
    latter hardly sees other processes on the machine)."""
    from solver import Scene, Simulation
    from solver.scene import enskog_rate

    scene = Scene(n_particles=n, packing_fraction=PACKING_FRACTION, restitution=1.0, tc=0.0, seed=seed)
    sim = Simulation(scene, bookkeeping=bookkeeping)
    sim.advance_collisions(1)
    sim.advance_collisions(min(n, collisions))
    rate = enskog_rate(PACKING_FRACTION, sim.vbar, scene.mean_diameter)
    t0 = sim.t
    t_end = t0 + 2.0 * collisions / (n * rate)
    times = np.linspace(t0, t_end, samples + 1)[1:]
    record = np.empty((samples, 2))
    c0 = sim.collisions
    cpu = time.process_time()
    t = time.perf_counter()
    for k, tk in enumerate(times):
        sim.advance_to(float(tk))
        record[k] = sim.t, sim.collisions
    wall = time.perf_counter() - t
    cpu = time.process_time() - cpu
    done = sim.collisions - c0
    return done / wall, done / cpu if cpu > 0 else math.nan


def _variant_rates(variant: str, n: int, collisions: int, seed: int) -> tuple[float, float]:
    """Collisions per wall second and per CPU second of one variant's timed loop."""
    if variant == "solver.bench":  # elastic, nu = 0.25
        from solver import bench as solver_bench

        rec = solver_bench.run(n, PACKING_FRACTION, collisions, 1.0, 0.0, seed=seed)
        return rec["collisions_per_s"], rec["collisions_per_cpu_s"]
    return _sampled_rate(n, seed, collisions, BOOKKEEPING_VARIANTS[variant])


def _loop_rows(cfg: dict, n: int, log: Log) -> list[dict]:
    """The loop variants at N = n, in interleaved rounds (rotated: no fixed order bias); medians."""
    names = list(LOOP_VARIANTS)
    C = cfg["probe_collisions"]
    rates: dict[str, list[float]] = {v: [] for v in names}
    cpu_rates: dict[str, list[float]] = {v: [] for v in names}
    for rnd in range(cfg["probe_rounds"]):
        order = names[rnd % len(names) :] + names[: rnd % len(names)]
        for v in order:
            gc.collect()
            wall_rate, cpu_rate = _variant_rates(v, n, C, seed=1 + rnd)
            rates[v].append(wall_rate)
            cpu_rates[v].append(cpu_rate)
        log(
            f"probes: N={n} round {rnd + 1}/{cfg['probe_rounds']}: "
            + ", ".join(f"{v} {rates[v][-1] / 1e6:.3f}" for v in names)
            + " M/s"
        )
    med = {v: float(np.median(rates[v])) for v in names}
    cmed = {v: float(np.nanmedian(cpu_rates[v])) for v in names}
    return [
        {
            "n_particles": n,
            "variant": v,
            "collisions": C,
            "rounds": cfg["probe_rounds"],
            "collisions_per_s": med[v],
            "spread": float(np.ptp(rates[v]) / med[v]),
            "relative_to_bare": med[v] / med["bare"],
            "cost": 1.0 - med[v] / med["bare"],
            "collisions_per_cpu_s": cmed[v],
            "cpu_cost": 1.0 - cmed[v] / cmed["bare"],
        }
        for v in names
    ]


#: The paper's probes (Luding 2002): one sample of them at N = 1e6 should take at most 1 s.
PAPER_PROBES = ("energy", "clusters", "rdf", "collision_counts", "snapshot")
#: Samples of a run: the demo campaign's (jobs/demo.toml: tau = 0 and 50 more) and the paper's 81.
DEMO_SAMPLES = 51
PAPER_SAMPLES = 81
#: The cooled state of the per-sample costs: r = CLUSTER_R at this tau (clusters forming).
SAMPLE_TAU = 50.0
#: jobs/demo.toml (its scene, sampling and probes), for the run of :func:`_demo_run`.
DEMO = {
    "n_particles": 10_000,
    "packing_fraction": 0.25,
    "tc": 1e-5,
    "diameter": 1e-3,
    "mass": 1.0,
    "vbar0": 0.1444,
    "equilibrate": 100.0,
    "tau_min": 0.01,
    "tau_max": 1000.0,
    "samples": 50,
    "restitutions": (0.9, 0.6),
    "probes": ("energy", "clusters", "rdf", "collision_counts", "snapshot", "velocity", "flow", "order"),
    "options": {"snapshot": {"taus": [1.0, 15.7, 62.8, 1000.0]}},
}


def _state_cache() -> Path:
    """Where cooled states are kept between bench runs (``COOLGAS_BENCH_CACHE`` or ~/.cache)."""
    return Path(os.environ.get("COOLGAS_BENCH_CACHE", Path.home() / ".cache" / "coolgas-bench"))


def _cooled_sim(n: int, log: Log):
    """A Simulation at tau = SAMPLE_TAU (r = CLUSTER_R, tc = TC_PAPER, 10 elastic collisions per
    particle first), with collisions since the last sample. The state (positions, velocities) is
    cached on disk: a cooled N = 1e6 state takes minutes; the cost of a probe depends on the state,
    not on how it was reached."""
    from solver import Scene, Simulation

    scene = Scene(
        n_particles=n, packing_fraction=PACKING_FRACTION, restitution=CLUSTER_R, tc=TC_PAPER, seed=1
    )
    path = _state_cache() / f"cooled_n{n}_r{CLUSTER_R}_tau{SAMPLE_TAU:g}.npz"
    sim = Simulation(scene, bookkeeping={"counts"})
    state = None
    if path.exists():
        try:
            with np.load(path) as f:
                state = f["positions"], f["velocities"]
        except (OSError, KeyError, ValueError):
            state = None
    if state is not None and state[0].shape == (n, 2):
        sim.set_state(*state)
    else:
        t = time.perf_counter()
        sim.equilibrate(10)
        sim.advance_to(float(scene.t_of(SAMPLE_TAU)))
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp.npz")
            np.savez(tmp, positions=sim.positions, velocities=sim.velocities)
            os.replace(tmp, path)
        except OSError:
            pass
        log(f"probes: N={n} cooled state made in {time.perf_counter() - t:.1f} s (cached in {path})")
    sim.advance_collisions(max(1, n // 20))  # collision counts since the last sample: not all 0
    return scene, sim


def _sample_rows(cfg: dict, n: int, bare_rate: float, log: Log) -> list[dict]:
    """The steady-state cost of one sample of every sample probe on a cooled state (clusters
    forming), in CPU time (the median of ``sample_reps`` calls after one untimed call), also in
    collisions of the bare loop (``bare_rate`` per second), and per run of 51 and 81 samples.

    ``snapshot`` is timed twice: at a sample that takes a snapshot (``snapshot (due)``) and at one
    that does not (its other samples only keep collision counts)."""
    from solver.probes import PROBE_NAMES, make_probes

    scene, sim = _cooled_sim(n, log)
    cases = [(name, name, {}) for name in PROBE_NAMES]
    cases.insert(PROBE_NAMES.index("snapshot") + 1, ("snapshot (due)", "snapshot", {"taus": [0.0]}))
    cases[PROBE_NAMES.index("snapshot")] = ("snapshot", "snapshot", {"taus": [1e9]})
    rows = []
    for label, name, opts in cases:
        times = []
        for rep in range(cfg["sample_reps"] + 1):
            p = make_probes([name], scene, {name: opts} if opts else {})[0]
            gc.collect()
            t = time.process_time()
            p.sample(sim, 1, SAMPLE_TAU)
            dt = time.process_time() - t
            if rep:  # the first call pays imports and kernel loading
                times.append(dt)
        ms = 1e3 * float(np.median(times))
        rows.append(
            {
                "n_particles": n,
                "probe": label,
                "ms_per_sample": ms,
                "us_per_particle": 1e3 * ms / n,
                "equivalent_collisions": ms * 1e-3 * bare_rate,
                "equivalent_collisions_per_particle": ms * 1e-3 * bare_rate / n,
                "s_per_demo_run": DEMO_SAMPLES * ms * 1e-3,
                "s_per_paper_run": PAPER_SAMPLES * ms * 1e-3,
            }
        )
        log(f"probes: N={n} sample probe {label}: {ms:.3g} ms per sample")
    by = {r["probe"]: r["ms_per_sample"] for r in rows}
    for label, names in (
        ("paper's probes (snapshot due)", [*PAPER_PROBES[:-1], "snapshot (due)"]),
        ("all probes (snapshot not due)", list(PROBE_NAMES)),
    ):
        ms = sum(by[k] for k in names)
        rows.append(
            {
                "n_particles": n,
                "probe": label,
                "ms_per_sample": ms,
                "us_per_particle": 1e3 * ms / n,
                "equivalent_collisions": ms * 1e-3 * bare_rate,
                "equivalent_collisions_per_particle": ms * 1e-3 * bare_rate / n,
                "s_per_demo_run": DEMO_SAMPLES * ms * 1e-3,
                "s_per_paper_run": PAPER_SAMPLES * ms * 1e-3,
            }
        )
    return rows


_FIRST_CALL = """
import json, sys, time
t = time.perf_counter()
import numpy as np
from solver import Scene, Simulation
from solver.probes import PROBE_NAMES, make_probes
imports = time.perf_counter() - t
scene = Scene(n_particles=400, packing_fraction=0.25, restitution=0.9, tc=1e-5, seed=3)
sim = Simulation(scene, bookkeeping={"counts"})
sim.equilibrate(5)
sim.advance_to(float(scene.t_of(1.0)))
out = {"imports_s": imports}
for name in PROBE_NAMES:
    opts = {"snapshot": {"taus": [0.0]}} if name == "snapshot" else {}
    ts = []
    for rep in range(3):
        t = time.perf_counter()
        p = make_probes([name], scene, opts)[0]
        p.sample(sim, 1, 1.0)
        ts.append(time.perf_counter() - t)
    out[name] = [ts[0], min(ts[1:])]
print(json.dumps(out))
"""


def _first_call_rows(log: Log) -> dict:
    """The once-per-process cost of each probe: its first construction and sample in a fresh Python
    process (numba kernels loaded from the on-disk cache, which the earlier sections filled), minus
    a later call, on a small scene (N = 400, so the compute is negligible). Probes are called in
    :data:`solver.probes.PROBE_NAMES` order, so a kernel shared by two probes is charged to the
    first. A campaign's helper process pays this once, for all its runs."""
    proc = subprocess.run(
        [sys.executable, "-c", _FIRST_CALL], capture_output=True, text=True, timeout=600, check=False
    )
    if proc.returncode != 0:
        log(f"probes: first-call measurement failed: {proc.stderr.strip()[-300:]}")
        return {}
    doc = json.loads(proc.stdout.strip().splitlines()[-1])
    out = {"imports_s": doc.pop("imports_s")}
    for name, (first, later) in doc.items():
        out[name] = max(0.0, first - later)
    log("probes: first call (ms): " + ", ".join(f"{k} {1e3 * v:.0f}" for k, v in out.items()))
    return out


def _demo_run(r: float, log: Log, warm_up: bool = True) -> dict:
    """One run of jobs/demo.toml (seed 0, restitution r) as the runner makes it (equilibration,
    sample 0, then advance and sample on the tau grid), with the CPU time of the event loop and of
    every probe kept apart. ``warm_up``: first (untimed) the warm-up of a helper process
    (:func:`study.runner.warm_up`), as a campaign's runs find them; without it the run pays the loading
    of the kernels it calls first (see :func:`_first_call_rows` for that once-per-process cost)."""
    from solver import Scene, Simulation
    from solver.probes import make_probes
    from study.spec import Sampling

    if warm_up:
        from study.runner import warm_up as helper_warm_up

        helper_warm_up()

    d = DEMO
    scene = Scene(
        n_particles=d["n_particles"],
        packing_fraction=d["packing_fraction"],
        restitution=r,
        tc=d["tc"],
        diameter=d["diameter"],
        mass=d["mass"],
        vbar0=d["vbar0"],
        seed=0,
    )
    tau = Sampling(d["tau_min"], d["tau_max"], d["samples"]).grid()
    t_grid = scene.t_of(tau)
    cpu0 = time.process_time()
    probes = make_probes(d["probes"], scene, d["options"])
    sim = Simulation(scene, bookkeeping=frozenset().union(*(p.bookkeeping for p in probes)))
    sim.equilibrate(d["equilibrate"])
    spent = dict.fromkeys(d["probes"], 0.0)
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
    probe_total = sum(spent.values())
    log(f"probes: demo run r={r}: {total:.2f} s CPU, probes {probe_total:.3f} s ({probe_total / total:.1%})")
    return {
        "restitution": r,
        "warm_up": warm_up,
        "samples": len(tau),
        "run_cpu_s": total,
        "loop_cpu_s": loop,
        "probe_cpu_s": probe_total,
        "probe_share": probe_total / total,
        "per_probe_s": spent,
    }


def _checks(n: int, loop_rows: list[dict]) -> dict:
    """The bare run within 3 % of solver.bench, all bookkeeping within 15 % (at the first N); judged
    on CPU time when it is known (other processes on the machine hardly change it)."""
    by = {r["variant"]: r for r in loop_rows if r["n_particles"] == n}
    checks = {
        "n_particles": n,
        "bare_over_solver_bench": by["bare"]["collisions_per_s"] / by["solver.bench"]["collisions_per_s"],
        "bare_over_solver_bench_cpu": by["bare"]["collisions_per_cpu_s"]
        / by["solver.bench"]["collisions_per_cpu_s"],
        "all_bookkeeping_cost": by["all"]["cost"],
        "all_bookkeeping_cpu_cost": by["all"]["cpu_cost"],
    }
    ratio = checks["bare_over_solver_bench_cpu"]
    if not math.isfinite(ratio):
        ratio = checks["bare_over_solver_bench"]
    cost = checks["all_bookkeeping_cpu_cost"]
    if not math.isfinite(cost):
        cost = checks["all_bookkeeping_cost"]
    checks["bare_within_3_percent"] = abs(ratio - 1.0) <= 0.03
    checks["all_bookkeeping_within_15_percent"] = cost <= 0.15
    return checks


def bench_probes(cfg: dict, log: Log) -> dict:
    """In-loop bookkeeping against a bare run and solver.bench; sample-probe costs (first call,
    steady state per sample and per run); the demo campaign's runs with every probe timed."""
    for bk in BOOKKEEPING_VARIANTS.values():
        warm_kernels(1.0, 0.0, bk)
    loop_rows, sample_rows = [], []
    bare_rates = {}
    for n in cfg["probe_n"]:
        rows = _loop_rows(cfg, n, log)
        loop_rows += rows
        bare_rates[n] = next(r["collisions_per_s"] for r in rows if r["variant"] == "bare")
    for n in cfg.get("probe_sample_n", cfg["probe_n"]):
        bare = bare_rates.get(n, math.nan)
        sample_rows += _sample_rows(cfg, n, bare, log)
    out = {"loop": loop_rows, "samples": sample_rows, "checks": _checks(cfg["probe_n"][0], loop_rows)}
    out["first_call"] = _first_call_rows(log) if cfg.get("probe_first_call", True) else {}
    out["demo_runs"] = [_demo_run(r, log) for r in cfg.get("probe_demo_r", ())]
    return out


_AB_CODE = (
    "import json, sys; from study.bench.probes import _demo_run; "
    "print(json.dumps(_demo_run(float(sys.argv[1]), lambda m: None, sys.argv[2] == '1')))"
)


def demo_ab(
    trees: list[str], rounds: int = 3, restitutions=(0.9, 0.6), log: Log = print, warm_up: bool = True
) -> dict:
    """Interleaved A/B of the probe cost of a jobs/demo.toml run (:func:`_demo_run`) between source
    trees: each tree is a directory holding a ``solver/`` package (e.g. ``git archive REV solver |
    tar -x -C DIR``), imported ahead of this checkout's (``PYTHONPATH=DIR:<repo>``), so the probes
    and the engine are the tree's and the timing code is this one. Each round runs every tree once
    per restitution in a fresh process, the order alternating between rounds, so a change of the
    machine's load hits all trees alike. Returns ``{tree: {r: [run records]}}`` and logs the
    medians (the first run of a tree may pay numba compilation: give it a round to warm).
    ``warm_up``: each run after the runner's warm-up of this checkout (:func:`_demo_run`), which
    loads the probes' kernels only for a tree that has :func:`solver.probes.warm_up`."""
    repo = Path(__file__).resolve().parents[2]
    out: dict = {t: {r: [] for r in restitutions} for t in trees}
    for rnd in range(rounds):
        order = trees if rnd % 2 == 0 else trees[::-1]
        for r in restitutions:
            for tree in order:
                env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(tree).resolve()), str(repo)])}
                proc = subprocess.run(
                    [sys.executable, "-c", _AB_CODE, str(r), "1" if warm_up else "0"],
                    cwd=tree,
                    env=env,
                    capture_output=True,
                    text=True,
                    check=True,
                )
                rec = json.loads(proc.stdout.strip().splitlines()[-1])
                out[tree][r].append(rec)
                log(
                    f"round {rnd + 1} r={r} {tree}: run {rec['run_cpu_s']:.2f} s CPU, probes "
                    f"{rec['probe_cpu_s']:.3f} s ({rec['probe_share']:.1%})"
                )
    for tree in trees:
        for r in restitutions:
            recs = out[tree][r]
            per = {k: float(np.median([d["per_probe_s"][k] for d in recs])) for k in recs[0]["per_probe_s"]}
            n = recs[0]["samples"]
            log(
                f"{tree} r={r}: median probe share {float(np.median([d['probe_share'] for d in recs])):.2%}, "
                f"run {float(np.median([d['run_cpu_s'] for d in recs])):.2f} s, probes "
                f"{float(np.median([d['probe_cpu_s'] for d in recs])):.3f} s; ms per sample: "
                + ", ".join(f"{k} {1e3 * v / n:.2f}" for k, v in per.items())
            )
    return out


if __name__ == "__main__":  # python -m study.bench.probes --ab DIR_A DIR_B [--rounds 3]
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m study.bench.probes",
        description="Interleaved A/B of the probe cost of a jobs/demo.toml run between source trees.",
    )
    ap.add_argument("--ab", nargs="+", required=True, metavar="DIR", help="trees holding a solver/ package")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--r", type=float, nargs="+", default=[0.9, 0.6], help="restitutions (default 0.9 0.6)")
    ap.add_argument("--json", help="write the run records to this file")
    ap.add_argument("--cold", action="store_true", help="no warm-up: each run loads its kernels itself")
    a = ap.parse_args()
    bad = [t for t in a.ab if not (Path(t) / "solver").is_dir()]
    if bad:
        ap.error(f"--ab: {', '.join(bad)}: no solver/ package in the directory")
    res = demo_ab(a.ab, a.rounds, tuple(a.r), warm_up=not a.cold)
    if a.json:
        Path(a.json).write_text(json.dumps({t: {str(r): v for r, v in d.items()} for t, d in res.items()}))
