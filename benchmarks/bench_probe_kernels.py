"""Time per sample of the sample probes, before (scipy) and after (numba cell-list kernels).

    python benchmarks/bench_probe_kernels.py [--n 10000 100000 1000000] [--reps 3] [--cache DIR]
        [--freud] [--r 0.6] [--tau 100]

States are real cooled states: N disks at nu = 0.25, r = 0.6 (--r), tc = 1e-5 s, equilibrated for 10
collisions per particle, then cooled to tau = 100 (--tau; clusters formed; cached as .npz in --cache).
For each N the script checks that the kernels give the same integers as the scipy code they replace
(cluster sizes at S = 0.05, 0.1, 0.2 and rdf pair counts) and prints the median CPU time of one
sample (the first call, which pays imports and compilation, is not timed). With --freud it also
times freud-analysis (one thread) on the same state: AABB neighbour query + Cluster, RDF, Hexatic.
A measurement, not a test: nothing is asserted about times.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver import Scene  # noqa: E402


def state_sim(scene, data):
    """A Simulation holding a saved state (positions, velocities): the probes read it as in a run
    (``sim.positions`` and ``sim.collision_counts`` cost what they cost in a run)."""
    from solver import Simulation

    sim = Simulation(scene, bookkeeping={"counts"})
    sim.set_state(data["positions"], data["velocities"])
    sim.advance_collisions(max(1, scene.n_particles // 20))  # counts since the last sample: not all 0
    return sim


def cooled_state(n: int, cache: Path, tau: float = 100.0, r: float = 0.6):
    scene = Scene(n_particles=n, packing_fraction=0.25, restitution=r, tc=1e-5, seed=1)
    path = cache / f"cooled_n{n}_r{r}_tau{tau:g}.npz"
    if not path.exists():
        from solver import Simulation

        t0 = time.perf_counter()
        sim = Simulation(scene, bookkeeping={"counts"})
        sim.equilibrate(10)
        sim.advance_to(float(scene.t_of(tau)))
        cache.mkdir(parents=True, exist_ok=True)
        np.savez(
            path,
            positions=sim.positions,
            velocities=sim.velocities,
        )
        print(f"# made state N={n} tau={tau} in {time.perf_counter() - t0:.1f} s", flush=True)
    return scene, state_sim(scene, dict(np.load(path)))


def timed(fn, reps):
    """Median CPU time of one call (s): the machine is shared, CPU time hardly depends on the load
    (every kernel here runs on one thread)."""
    fn()  # imports, compilation
    ts = []
    for _ in range(reps):
        t = time.process_time()
        fn()
        ts.append(time.process_time() - t)
    return statistics.median(ts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--cache", type=Path, default=Path("/tmp/coolgas-bench-states"))
    ap.add_argument("--freud", action="store_true", help="also time freud-analysis (one thread)")
    ap.add_argument("--r", type=float, default=0.6, help="restitution of the cooled state (default 0.6)")
    ap.add_argument("--tau", type=float, default=100.0, help="tau of the cooled state (default 100)")
    args = ap.parse_args(argv)

    from solver import neighbours as nb
    from solver.probes import make_probes

    print("| N | probe | before (scipy) ms | after ms | speed-up | identical |")
    print("|---|---|---|---|---|---|")
    for n in args.n:
        scene, sim = cooled_state(n, args.cache, tau=args.tau, r=args.r)
        L = scene.box_length
        d = scene.diameter_array()
        x = np.mod(sim.positions, L)
        x[x >= L] = 0.0
        # clusters (paper's S) and rdf (default bins) against the former scipy code
        same_c = all(
            np.array_equal(np.sort(a), np.sort(nb.ckdtree_cluster_sizes(x, L, d, S)))
            for a, S in zip(nb.cluster_sizes(x, L, d, [0.05, 0.1, 0.2]), [0.05, 0.1, 0.2])
        )
        (rdf,) = make_probes(["rdf"], scene)
        edges = rdf.edges * scene.mean_diameter
        same_g = np.array_equal(nb.pair_counts(x, L, edges), nb.ckdtree_pair_counts(x, L, edges))
        kernel_rows(n, scene, sim, x, L, d, edges, same_c, same_g, args.reps)
        if args.freud:
            freud_rows(n, x, L, d, edges, args.reps)
    return 0


def kernel_rows(n, scene, sim, x, L, d, edges, same_c, same_g, reps):
    from solver import neighbours as nb
    from solver.probes import make_probes

    rows = [
        (
            "clusters",
            lambda: nb.ckdtree_cluster_sizes(x, L, d, 0.1),
            lambda: nb.cluster_sizes(x, L, d, [0.1]),
            same_c,
        ),
        ("rdf", lambda: nb.ckdtree_pair_counts(x, L, edges), lambda: nb.pair_counts(x, L, edges), same_g),
    ]
    dd = np.asarray(d, dtype=np.float64)
    if hasattr(nb, "pair_counts_and_cluster_sizes"):  # the rdf's sweep also joins the clusters

        def both():
            return nb.pair_counts(x, L, edges), nb.cluster_sizes(x, L, dd, [0.1])[0]

        def fused():
            return nb.pair_counts_and_cluster_sizes(x, L, edges, dd, 0.1)

        (g0, c0), (g1, c1) = both(), fused()
        same_f = np.array_equal(g0, g1) and np.array_equal(np.sort(c0), np.sort(c1))
        rows.append(("rdf + clusters, one sweep (before: two)", both, fused, same_f))
    if hasattr(nb, "psi6_and_cluster_sizes"):  # the psi6 sweep also joins the clusters
        from solver.probes import PROBE_DEFAULTS

        rc = PROBE_DEFAULTS["order"]["cutoff"] * scene.mean_diameter

        def psi6_both():
            return nb.bond_order_sweep(x, L, rc), nb.cluster_sizes(x, L, dd, [0.1])[0]

        def psi6_fused():
            return nb.psi6_and_cluster_sizes(x, L, rc, dd, 0.1)

        (p0, c0), p1 = psi6_both(), psi6_fused()
        same_p = all(np.array_equal(a.view(np.int64), b.view(np.int64)) for a, b in zip(p0[:2], p1[:2]))
        same_p = same_p and np.array_equal(p0[2], p1[2]) and np.array_equal(np.sort(c0), np.sort(p1[3]))
        rows.append(("psi6 + clusters, one sweep (before: two)", psi6_both, psi6_fused, same_p))
    for name, before, after, same in rows:
        tb, ta = timed(before, reps), timed(after, reps)
        print(
            f"| {n} | {name} kernel | {1e3 * tb:.1f} | {1e3 * ta:.1f} | {tb / ta:.1f}x | {same} |", flush=True
        )
    # whole probes as the runner calls them (defaults; clusters also with three cutoffs)
    cases = [(name, {}) for name in ("energy", "clusters", "rdf", "collision_counts", "flow", "order")]
    cases.append(("clusters", {"clusters": {"S": [0.1, 0.05, 0.2]}}))
    for name, opts in cases:
        label = name + (" (S = 0.1, 0.05, 0.2)" if opts else "")
        try:
            (p,) = make_probes([name], scene, opts)
        except ValueError as exc:  # a probe this checkout does not have
            print(f"| {n} | probe {label} | | skipped: {exc} | | |")
            continue
        ta = timed(lambda p=p: p.sample(sim, 1, 100.0), reps)
        print(f"| {n} | probe {label} | | {1e3 * ta:.3g} | | |", flush=True)


def freud_rows(n, x, L, d, edges, reps):
    import freud

    freud.parallel.set_num_threads(1)
    box = freud.box.Box.square(L)
    pts = np.column_stack([x - 0.5 * L, np.zeros(n)]).astype(np.float32)
    rc = 1.1 * float(d.max())

    def clusters():
        cl = freud.cluster.Cluster()
        cl.compute((box, pts), neighbors={"r_max": rc})
        return np.bincount(cl.cluster_idx)

    def rdf():
        g = freud.density.RDF(bins=edges.size - 1, r_max=float(edges[-1]), r_min=float(edges[0]))
        g.compute((box, pts), reset=True)
        return g

    def hexatic():
        h = freud.order.Hexatic(k=6)
        h.compute((box, pts), neighbors={"r_max": 1.2 * float(d.max())})
        return h.particle_order

    from solver import neighbours as nb

    ref = np.sort(nb.ckdtree_cluster_sizes(x, L, d, 0.1))
    same = np.array_equal(np.sort(clusters()), ref)
    for name, fn, ok in (("clusters", clusters, same), ("rdf", rdf, ""), ("psi6", hexatic, "")):
        t = timed(fn, reps)
        print(f"| {n} | freud {name} (1 thread) | | {1e3 * t:.1f} | | {ok} |", flush=True)


if __name__ == "__main__":
    sys.exit(main())
