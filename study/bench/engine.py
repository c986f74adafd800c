"""Section ``speed``: pair collisions per second of the event loop against N and the packing fraction,
set-up time and memory; section ``compile``: numba compilation and cached start-up of a fresh process."""

from __future__ import annotations

import gc
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from .config import PACKING_FRACTION, TC_PAPER, Log
from .machine import peak_rss_bytes, rss_bytes


def warm_kernels(r: float, tc: float, bookkeeping=frozenset(), dimension: int = 2) -> None:
    """Compile (or load from the cache) the event loops a timed run will use, untimed."""
    from solver import Scene, Simulation

    kw = {"dimension": dimension} if dimension != 2 else {}
    sim = Simulation(
        Scene(200, packing_fraction=0.25, restitution=r, tc=tc, seed=99, **kw), bookkeeping=bookkeeping
    )
    sim.equilibrate(2)
    sim.advance_collisions(50)


def _time_engine(
    n: int,
    nu: float,
    r: float,
    tc: float,
    seed: int,
    collisions: int,
    warm_per_particle: float,
    dimension: int = 2,
) -> dict:
    """One timed event loop: set-up, elastic warm-up (melts a lattice start), then ``collisions``
    pair collisions (cooling from t = 0 when r < 1)."""
    from solver import Scene, Simulation
    from solver.bench import sim_state_bytes

    gc.collect()
    rss0 = rss_bytes()
    t = time.perf_counter()
    kw = {"dimension": dimension} if dimension != 2 else {}
    scene = Scene(n_particles=n, packing_fraction=nu, restitution=r, tc=tc, seed=seed, **kw)
    sim = Simulation(scene)
    setup = time.perf_counter() - t
    t = time.perf_counter()
    sim.equilibrate(warm_per_particle)
    warm = time.perf_counter() - t
    sim.advance_collisions(1)
    cross0, c0 = sim.crossings, sim.collisions
    t = time.perf_counter()
    sim.advance_collisions(collisions)
    wall = time.perf_counter() - t
    done = sim.collisions - c0
    rec = {
        "wall_s": wall,
        "collisions": done,
        "setup_s": setup,
        "warmup_s": warm,
        "crossings_per_collision": (sim.crossings - cross0) / max(done, 1),
        "bytes_per_particle": sim_state_bytes(sim) / n,
        "rss_growth_per_particle": (rss_bytes() - rss0) / n,
        "elastic_tc_fraction": sim.elastic_collisions / max(sim.collisions, 1),
    }
    del sim
    return rec


def _speed_row(
    cfg: dict, n: int, nu: float, r: float, tc: float, sweep: str, log: Log, dimension: int = 2
) -> dict:
    per = cfg["speed_per_particle"]
    collisions = int(per * n)
    reps = 1
    if r == 1.0:
        collisions = max(collisions, cfg["speed_min_collisions"])
    else:  # a cooling run cannot be made longer without changing its state: repeat it instead
        reps = int(min(9, max(1, math.ceil(cfg["speed_min_collisions"] / collisions))))
    warm = 5.0 if nu <= 0.4 else 20.0
    recs = [_time_engine(n, nu, r, tc, seed, collisions, warm, dimension) for seed in range(1, reps + 1)]
    walls = np.array([x["wall_s"] for x in recs])
    rates = np.array([x["collisions"] / x["wall_s"] for x in recs])
    row = {
        "sweep": sweep,
        "dimension": dimension,
        "n_particles": n,
        "packing_fraction": nu,
        "restitution": r,
        "tc": tc,
        "collisions": int(recs[0]["collisions"]),
        "repeats": reps,
        "wall_s": float(np.median(walls)),
        "collisions_per_s": float(np.median(rates)),
        "crossings_per_collision": float(np.median([x["crossings_per_collision"] for x in recs])),
        "setup_s": float(np.median([x["setup_s"] for x in recs])),
        "bytes_per_particle": recs[0]["bytes_per_particle"],
        "rss_growth_per_particle": float(max(x["rss_growth_per_particle"] for x in recs)),
        "peak_rss_mb": peak_rss_bytes() / 2**20,
        "elastic_tc_fraction": float(np.median([x["elastic_tc_fraction"] for x in recs])),
    }
    log(
        f"speed: {dimension}D N={n} nu={nu} r={r} tc={tc:g}: "
        f"{row['collisions_per_s'] / 1e6:.3f} M collisions/s "
        f"({row['collisions']} x {reps}, set-up {row['setup_s']:.2f} s)"
    )
    return row


def bench_speed(cfg: dict, log: Log, dimension: int = 2) -> dict:
    """Collisions per second against N and nu, elastic and r = 0.8 / tc = 1e-5; memory.

    ``dimension = 3``: hard spheres, the nu sweep without the values above the 3D initialiser's
    limit (:data:`solver.scene.MAX_PACKING_FRACTION_3D`)."""
    from solver.scene import MAX_PACKING_FRACTION_3D

    warm_kernels(1.0, 0.0, dimension=dimension)
    warm_kernels(0.8, TC_PAPER, dimension=dimension)
    rows = []
    for n in cfg["speed_n"]:  # ascending N: the peak RSS after a row is that row's
        for r, tc in ((1.0, 0.0), (0.8, TC_PAPER)):
            rows.append(_speed_row(cfg, n, PACKING_FRACTION, r, tc, "N", log, dimension))
    for nu in cfg["speed_nu"]:
        if dimension == 3 and nu > MAX_PACKING_FRACTION_3D:
            continue
        for r, tc in ((1.0, 0.0), (0.8, TC_PAPER)):
            rows.append(_speed_row(cfg, cfg["speed_nu_n"], nu, r, tc, "nu", log, dimension))
    return {"rows": rows, "dimension": dimension}


_COMPILE_SCRIPT = r"""
import json, sys, time
t0 = time.perf_counter()
from solver import Scene, Simulation
t1 = time.perf_counter()
sim = Simulation(Scene(1000, packing_fraction=0.25, restitution=1.0, tc=0.0, seed=1))
t2 = time.perf_counter()
sim.advance_collisions(1)
t3 = time.perf_counter()
sim = Simulation(Scene(1000, packing_fraction=0.25, restitution=0.8, tc=1e-5, seed=1))
sim.advance_collisions(1)
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "setup_s": t2 - t1, "elastic_loop_s": t3 - t2,
                  "inelastic_loop_s": t4 - t3, "total_s": t4 - t0}))
"""


def bench_compile(cfg: dict, log: Log) -> dict:
    """Numba compile time (fresh process, empty cache) and cached start-up (second process)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="coolgas-numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for phase in ("compile", "cached"):
            t = time.perf_counter()
            p = subprocess.run(
                [sys.executable, "-c", _COMPILE_SCRIPT],
                env=env,
                capture_output=True,
                check=False,
                text=True,
                timeout=900,
            )
            wall = time.perf_counter() - t
            if p.returncode != 0:
                raise RuntimeError(f"compile benchmark process failed:\n{p.stderr[-2000:]}")
            rec = json.loads(p.stdout.strip().splitlines()[-1])
            rec["process_s"] = wall
            out[phase] = rec
            log(
                f"compile: {phase}: import {rec['import_s']:.2f} s, set-up {rec['setup_s']:.2f} s, "
                f"event loops {rec['elastic_loop_s'] + rec['inelastic_loop_s']:.2f} s, "
                f"process {wall:.2f} s"
            )
    return out
