"""Profile of the paper's campaign: the engine's work per regime (issue 15, "Measure first").

::

    python benchmarks/profile_workload.py                    # N = 99856 as jobs/luding2002.toml
    python benchmarks/profile_workload.py --n 10000          # a smaller box: states in minutes, not hours
    python benchmarks/profile_workload.py --n 10000 --json   # one JSON document

Pieces of ``jobs/luding2002.toml`` (seed 0; r = 0.9 and 0.6; N from the spec or ``--n``): the run is
made once as the campaign's runner makes it (``Simulation``, ``equilibrate``, ``advance_to`` through
the spec's tau grid) and its state saved with ``save_checkpoint`` at tau = 1, 100 and 1000 into a
cache directory outside the repository (``--cache``, default ``~/.cache/coolgas-profile``). Every
round then restores each state and runs ``--per-particle`` collisions per particle from it, once
with the event loop of a run (collisions per CPU-second) and once with the profiling loop
(``make_advance(..., profile=True)``: time-stamp-counter ticks per event type, tree update and
prediction, whose shares split the plain loop's CPU time), interleaved over regimes and rounds
(medians). Per regime it reports:

- collisions per CPU-second of the event loop;
- cell crossings, stale candidates (invalidated collision events) and events per collision;
- the TC-elastic fraction (collisions made elastic by the TC model);
- time per event type (valid collision, stale candidate, crossing) and the shares of the tree
  updates and the predictions in the loop;
- the mean occupancy of the 9 cells a colliding particle scans (collision-weighted);
- probe share: CPU time of one sample of the campaign's probes against the loop's CPU time between
  two samples of the tau grid around the state (its collisions from the piece's collision rate).

Not a test: pytest does not collect it. Results do not depend on the profiling loop (it only reads
the counter), so the two loops run the same collisions.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SPEC = REPO / "jobs" / "luding2002.toml"
TAUS = (1.0, 100.0, 1000.0)
RESTITUTIONS = (0.9, 0.6)


def _run_spec(r: float, seed: int):
    from study.spec import load_spec

    spec = load_spec(SPEC)
    for run in spec.runs:
        if run.params["restitution"] == r and run.params["seed"] == seed:
            return run
    raise SystemExit(f"profile_workload: {SPEC.name} has no run with restitution {r} and seed {seed}")


def _scene(run, n: int | None):
    from solver import Scene

    params = dict(run.scene_params)
    if n is not None:
        params["n_particles"] = int(n)
    return Scene(**params)


def _state_path(cache: Path, scene, tau: float) -> Path:
    return cache / f"luding2002_n{scene.n_particles}_r{scene.restitution}_seed{scene.seed}_tau{tau:g}.h5"


def make_states(run, scene, taus, cache: Path, log=print) -> dict[float, Path]:
    """The run's states at ``taus`` (made once, as the runner makes the run, then read from ``cache``)."""
    from solver import Simulation
    from solver.probes import make_probes

    paths = {tau: _state_path(cache, scene, tau) for tau in taus}
    if all(p.exists() for p in paths.values()):
        return paths
    cache.mkdir(parents=True, exist_ok=True)
    probes = make_probes(run.probes, scene, run.probe_options)
    bookkeeping = frozenset().union(*(p.bookkeeping for p in probes)) if probes else frozenset()
    t = time.perf_counter()
    sim = Simulation(scene, bookkeeping=bookkeeping)
    sim.equilibrate(run.equilibrate)
    log(f"  r = {scene.restitution}: equilibrated ({time.perf_counter() - t:.0f} s)")
    grid = run.tau_grid()
    t_grid = scene.t_of(grid)
    k = 1
    for tau in sorted(taus):
        while k < len(grid) and grid[k] <= tau * (1 + 1e-12):  # the runner's advance_to calls
            sim.advance_to(float(t_grid[k]))
            k += 1
        if sim.t < float(scene.t_of(tau)) * (1 - 1e-12):  # tau between two grid points
            sim.advance_to(float(scene.t_of(tau)))
        sim.save_checkpoint(paths[tau])
        log(
            f"  r = {scene.restitution}: tau = {tau:g} saved after {sim.collisions / scene.n_particles:.0f} "
            f"collisions per particle ({time.perf_counter() - t:.0f} s)"
        )
    return paths


def _load(path: Path, cell_factor: float | None, row_order: str | None = None):
    from solver import Simulation
    from solver import engine as E

    sim = Simulation.from_checkpoint(path)
    if cell_factor is not None:  # the same state with other cells (events predicted afresh)
        dmax = float(sim.P[:, E.RAD].max()) * 2.0
        sim.cell_factor = float(cell_factor)
        sim.nc = max(1, int(sim.L / (dmax * sim.cell_factor)))
        sim.w = sim.L / sim.nc
        sim.head = np.empty(sim.nc * sim.nc, dtype=E.INDEX)
        sim._rebuild()
    if row_order is not None:  # rows re-ordered (events predicted afresh; "keep": only that)
        n = sim.scene.n_particles
        order = {"keep": np.arange(n), "morton": None, "random": np.random.default_rng(0).permutation(n)}
        sim._sort_and_rebuild(order=order[row_order])
    return sim


def _occupancy(sim, counts) -> float:
    """Mean number of other particles in the 9 cells around a colliding particle (collision-weighted)."""
    from solver import engine as E

    nc = sim.nc
    cell = sim.I[:, E.CELL].astype(np.int64)
    occ = np.bincount(cell, minlength=nc * nc).reshape(nc, nc)
    occ9 = sum(np.roll(np.roll(occ, dy, 0), dx, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1))
    per_row = occ9.ravel()[cell] - 1
    w = counts.astype(float)
    return float(np.sum(per_row * w) / max(np.sum(w), 1.0))


def piece(
    path: Path, collisions: int, profile: bool, cell_factor: float | None, row_order: str | None = None
) -> dict:
    """Run ``collisions`` collisions from the state at ``path``; the counters and CPU time of the loop."""
    from solver import engine as E

    sim = _load(path, cell_factor, row_order)
    if profile:
        sim._profile = True
    sim.advance_collisions(1)  # compile or load the loop outside the timing
    s0 = sim.stats.copy()
    t_sim0 = sim.t
    counts0 = sim.I[:, E.CC].copy()
    if profile:
        sim.prof[:] = 0
    c = time.process_time()
    sim.advance_collisions(collisions)
    cpu = time.process_time() - c
    ds = sim.stats - s0
    rec = dict(
        cpu_s=cpu,
        collisions=int(ds[E.S_COLL]),
        crossings=int(ds[E.S_CROSS]),
        stale=int(ds[E.S_INVALID]),
        elastic_tc=int(ds[E.S_ELASTIC_TC]),
        sim_time=sim.t - t_sim0,
        tau_end=float(sim.scene.tau_of(sim.t)),
        prof=[int(x) for x in sim.prof] if profile else [],
    )
    if not profile:
        counts = (sim.I[:, E.CC] - counts0).astype(np.uint32).astype(np.int64)
        rec["occupancy9"] = _occupancy(sim, counts)
        rec["cells_per_side"] = sim.nc
        rec["_sim"] = sim
    return rec


def probe_cost(run, sim, tau: float, repeat: int = 3) -> float:
    """CPU seconds of one sample of the campaign's probes at the state (median of ``repeat``)."""
    from solver.probes import make_probes

    grid = run.tau_grid()
    k = int(np.argmin(np.abs(grid - tau)))
    out = []
    for _ in range(repeat):
        probes = make_probes(run.probes, sim.scene, run.probe_options)
        c = time.process_time()
        for p in probes:
            p.sample(sim, k, float(grid[k]))
        out.append(time.process_time() - c)
    return float(statistics.median(out))


def sample_interval(run, scene, tau: float) -> float:
    """Simulated time between the tau-grid samples around tau (the grid's spacing there)."""
    grid = run.tau_grid()
    k = int(np.argmin(np.abs(grid - tau)))
    k = min(max(k, 1), len(grid) - 2)
    return float(scene.t_of(grid[k + 1]) - scene.t_of(grid[k]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=None, help="particles (default: the spec's, 99856)")
    ap.add_argument("--r", default=",".join(map(str, RESTITUTIONS)), help="restitutions (comma-separated)")
    ap.add_argument("--taus", default=",".join(f"{t:g}" for t in TAUS), help="states (comma-separated)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", type=Path, default=Path.home() / ".cache" / "coolgas-profile")
    ap.add_argument("--per-particle", type=float, default=20.0, help="timed collisions per particle")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (medians)")
    ap.add_argument("--cell-factor", type=float, default=None, help="re-cell the states (default: theirs)")
    ap.add_argument(
        "--row-order",
        choices=("keep", "morton", "random"),
        default=None,
        help="re-order the states' rows first (keep: events re-predicted only; default: as saved)",
    )
    ap.add_argument("--no-profile", action="store_true", help="skip the profiling loop")
    ap.add_argument("--no-probes", action="store_true", help="skip the probe timing")
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    a = ap.parse_args(argv)
    rs = [float(x) for x in a.r.split(",") if x]
    taus = [float(x) for x in a.taus.split(",") if x]
    log = (lambda *x: print(*x, file=sys.stderr)) if a.json else print

    regimes = []
    for r in rs:
        run = _run_spec(r, a.seed)
        scene = _scene(run, a.n)
        paths = make_states(run, scene, taus, a.cache, log)
        for tau in taus:
            regimes.append(dict(r=r, tau=tau, run=run, scene=scene, path=paths[tau]))
    n = regimes[0]["scene"].n_particles
    coll = max(1, int(a.per_particle * n))
    variants = [False] if a.no_profile else [False, True]
    res = {(i, p): [] for i in range(len(regimes)) for p in variants}
    probe = {i: [] for i in range(len(regimes))}
    with open("/proc/loadavg") as f:
        load0 = f.read().split()[0]
    for k in range(a.rounds):
        for i, g in enumerate(regimes):
            for p in variants:
                rec = piece(g["path"], coll, p, a.cell_factor, a.row_order)
                sim = rec.pop("_sim", None)
                res[(i, p)].append(rec)
                if sim is not None and not a.no_probes:
                    probe[i].append(probe_cost(g["run"], sim, g["tau"]))
        log(f"round {k + 1}/{a.rounds} done")
    with open("/proc/loadavg") as f:
        load1 = f.read().split()[0]

    from solver import engine as E

    rows = []
    for i, g in enumerate(regimes):
        plain = res[(i, False)]
        med = statistics.median
        nc_ = plain[0]["collisions"]
        rate = med([x["collisions"] / x["cpu_s"] for x in plain])
        cpu_per_coll = 1.0 / rate
        row = dict(
            n_particles=n,
            restitution=g["r"],
            tau=g["tau"],
            tau_end=plain[0]["tau_end"],
            collisions=nc_,
            collisions_per_cpu_s=rate,
            crossings_per_collision=plain[0]["crossings"] / nc_,
            stale_per_collision=plain[0]["stale"] / nc_,
            events_per_collision=(nc_ + plain[0]["crossings"] + plain[0]["stale"]) / nc_,
            tc_elastic_fraction=plain[0]["elastic_tc"] / nc_,
            occupancy9=plain[0]["occupancy9"],
            cells_per_side=plain[0]["cells_per_side"],
        )
        if True in variants:
            prof = np.array([x["prof"] for x in res[(i, True)]], dtype=float)
            prof_rate = med([x["collisions"] / x["cpu_s"] for x in res[(i, True)]])
            tot = prof[:, E.PR_T_COLL] + prof[:, E.PR_T_STALE] + prof[:, E.PR_T_CROSS]
            share = {
                name: float(np.median(prof[:, col] / tot))
                for name, col in (
                    ("coll", E.PR_T_COLL),
                    ("stale", E.PR_T_STALE),
                    ("cross", E.PR_T_CROSS),
                    ("tree", E.PR_T_TREE),
                    ("predict", E.PR_T_PRED),
                )
            }
            # the plain loop's CPU time per collision, split by the profiled shares
            cnt = {
                "coll": nc_,
                "stale": plain[0]["stale"],
                "cross": plain[0]["crossings"],
            }
            row.update(
                {f"share_{k}": v for k, v in share.items()},
                ns_per_collision_event=1e9 * cpu_per_coll * share["coll"],
                ns_per_stale_event=1e9 * cpu_per_coll * share["stale"] * nc_ / max(cnt["stale"], 1),
                ns_per_crossing_event=1e9 * cpu_per_coll * share["cross"] * nc_ / max(cnt["cross"], 1),
                profile_overhead=rate / prof_rate,
            )
        dt = sample_interval(g["run"], g["scene"], g["tau"])
        coll_per_s_sim = med([x["collisions"] / x["sim_time"] for x in plain])
        loop_between = coll_per_s_sim * dt / rate
        pc = med(probe[i]) if probe[i] else float("nan")
        row.update(
            probe_cpu_s=pc,
            loop_cpu_s_between_samples=loop_between,
            probe_share=pc / (pc + loop_between),
        )
        rows.append(row)
    doc = dict(load_average_start=load0, load_average_end=load1, rounds=a.rounds, rows=rows)
    if a.json:
        print(json.dumps(doc))
        return 0
    print(
        f"N = {n}, {a.per_particle:g} collisions per particle per piece, {a.rounds} interleaved rounds "
        f"(medians), load average {load0} -> {load1}"
    )
    head = (
        "| r | tau (piece) | M coll/CPU-s | cross/coll | stale/coll | events/coll | TC-elastic | 9-cell occ. "
        "| ns/coll ev | ns/stale ev | ns/cross ev | tree share | predict share | probe ms | loop s/sample "
        "| probe share |"
    )
    print(head)
    print("|" + "---:|" * (head.count("|") - 1))
    for w in rows:
        print(
            f"| {w['restitution']} | {w['tau']:g}-{w['tau_end']:.3g} | {w['collisions_per_cpu_s'] / 1e6:.3f} "
            f"| {w['crossings_per_collision']:.2f} | {w['stale_per_collision']:.3f} "
            f"| {w['events_per_collision']:.2f} | {w['tc_elastic_fraction']:.3f} | {w['occupancy9']:.2f} "
            f"| {w.get('ns_per_collision_event', float('nan')):.0f} "
            f"| {w.get('ns_per_stale_event', float('nan')):.0f} "
            f"| {w.get('ns_per_crossing_event', float('nan')):.0f} "
            f"| {w.get('share_tree', float('nan')):.2f} | {w.get('share_predict', float('nan')):.2f} "
            f"| {1e3 * w['probe_cpu_s']:.1f} | {w['loop_cpu_s_between_samples']:.2f} "
            f"| {w['probe_share']:.3f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
