"""Engine benchmark: ``python -m solver.bench --n 10000 --packing-fraction 0.25 --collisions 2000000 --json``.

``--dimension 3`` benchmarks hard spheres (packing fraction = volume fraction) with the same loop;
``--neighbour-list on|off`` chooses the 3D loop with neighbour lists or the cell loop (default: the
Simulation's), ``--skin`` the lists' skin. With lists, ``crossings_per_collision`` counts shell leaves.

Set-up (initial state), the first call of the event loop (numba compile, or loading it from the
on-disk cache) and the timed event loop are reported apart. The event rate counts pair collisions per
second of the event loop only (cell crossings and invalidated events are the engine's own overhead);
``cpu_s`` and ``collisions_per_cpu_s`` are the same loop in process CPU time, which other processes on
the machine hardly change.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import time

import numpy as np

ROW_ORDERS = ("morton", "random")


def run(
    n: int,
    packing_fraction: float,
    collisions: int,
    restitution: float = 1.0,
    tc: float = 0.0,
    seed: int = 1,
    cell_factor: float | None = None,
    bookkeeping=(),
    repeat: int = 1,
    row_order: str = "morton",
    dimension: int = 2,
    neighbour_list: bool | None = None,
    skin: float | None = None,
) -> dict:
    """Run the benchmark and return the record (see module docstring).

    ``row_order="random"`` shuffles the particle rows after set-up instead of keeping the engine's
    Morton order (same trajectories, other memory layout): a measurement of what locality buys.
    """
    from solver import Scene, Simulation

    if row_order not in ROW_ORDERS:
        raise ValueError(f"row_order {row_order!r}: must be one of {', '.join(ROW_ORDERS)}")
    t = time.perf_counter()
    kw = {"dimension": dimension} if dimension != 2 else {}
    scene = Scene(
        n_particles=n, packing_fraction=packing_fraction, restitution=restitution, tc=tc, seed=seed, **kw
    )
    sim = Simulation(
        scene,
        bookkeeping=frozenset(bookkeeping),
        cell_factor=cell_factor,
        neighbour_list=neighbour_list,
        skin=skin,
    )
    if row_order == "random":
        sim._sort_and_rebuild(order=np.random.default_rng(seed).permutation(n))
    setup_s = time.perf_counter() - t
    t = time.perf_counter()
    sim.advance_collisions(1)  # compile (or load from cache) the event loop
    compile_s = time.perf_counter() - t
    sim.advance_collisions(min(n, collisions))  # warm up: caches, branch predictors
    K0 = sim.kinetic_energy()
    p0 = sim.momentum()
    pscale = float(np.sum(sim.masses * np.linalg.norm(sim.velocities, axis=1)))
    walls, cpus = [], []
    done = 0
    cross0 = sim.crossings
    for _ in range(max(1, repeat)):
        t, c = time.perf_counter(), time.process_time()
        done_k = sim.advance_collisions(collisions)
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
        done += done_k
    wall = float(np.median(walls))
    cpu = float(np.median(cpus))
    rec = dict(
        dimension=dimension,
        n_particles=n,
        packing_fraction=packing_fraction,
        restitution=restitution,
        tc=tc,
        cell_factor=sim.cell_factor,
        neighbour_list=sim.neighbour_list,
        skin=sim.skin if sim.neighbour_list else None,
        list_capacity=int(sim.nbr.shape[1]) if sim.neighbour_list else None,
        bookkeeping=sorted(bookkeeping),
        collisions=int(done // max(1, repeat)),
        repeat=max(1, repeat),
        wall_s=wall,
        collisions_per_s=(done / max(1, repeat)) / wall if wall > 0 else math.inf,
        cpu_s=cpu,  # CPU time of the same loop (robust to other processes on the machine)
        collisions_per_cpu_s=(done / max(1, repeat)) / cpu if cpu > 0 else math.nan,
        crossings_per_collision=(sim.crossings - cross0) / max(done, 1),
        setup_s=setup_s,
        compile_s=compile_s,
        energy_drift=abs(sim.kinetic_energy() - K0) / K0,
        momentum_drift=float(np.linalg.norm(sim.momentum() - p0)) / pscale,
        max_overlap=max(0.0, -sim.min_gap()) / scene.diameter,
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        bytes_per_particle=sim_state_bytes(sim) / n,
        row_order=row_order,
    )
    if restitution < 1.0:
        rec["energy_drift"] = None  # not conserved: drift is meaningful for elastic runs only
    return rec


def sim_state_bytes(sim) -> int:
    """Bytes held by the engine's state arrays (the checkpointed ones, with the neighbour lists and
    shell centres if any, and the event tree)."""
    return int(sum(getattr(sim, k).nbytes for k in sim._ARRAYS + ("tk", "ti")))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m solver.bench", description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=10_000, help="number of disks (spheres)")
    p.add_argument("--dimension", type=int, choices=(2, 3), default=2, help="2: disks, 3: spheres")
    p.add_argument("--packing-fraction", type=float, default=0.25)
    p.add_argument("--collisions", type=int, default=2_000_000, help="timed pair collisions")
    p.add_argument("--restitution", type=float, default=1.0)
    p.add_argument("--tc", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument(
        "--cell-factor", type=float, default=None, help="cell side / largest diameter (default: auto)"
    )
    p.add_argument(
        "--neighbour-list",
        choices=("on", "off"),
        default=None,
        help="3D: neighbour lists with a shell (on) or cells (off); default: the Simulation's",
    )
    p.add_argument("--skin", type=float, default=None, help="neighbour-list skin in largest diameters")
    p.add_argument("--bookkeeping", default="", help="comma-separated: counts,last_collision,virial")
    p.add_argument("--repeat", type=int, default=1, help="timed repetitions (median wall time)")
    p.add_argument(
        "--row-order",
        choices=ROW_ORDERS,
        default="morton",
        help="memory order of the particle rows (random: shuffled after set-up)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args(argv)
    if a.n < 2 or a.collisions < 1:
        p.error("--n must be >= 2 and --collisions >= 1")
    bk = tuple(x for x in a.bookkeeping.split(",") if x)
    try:
        rec = run(
            a.n,
            a.packing_fraction,
            a.collisions,
            a.restitution,
            a.tc,
            a.seed,
            a.cell_factor,
            bk,
            a.repeat,
            a.row_order,
            a.dimension,
            None if a.neighbour_list is None else a.neighbour_list == "on",
            a.skin,
        )
    except ValueError as e:
        print(f"solver.bench: {e}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(rec))
    else:
        for k, v in rec.items():
            print(f"{k:>24}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
