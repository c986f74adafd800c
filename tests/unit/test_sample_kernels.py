"""The kernels of solver/sample_kernels.py give the bits of the numpy code they replace.

Each is checked against that numpy code, written out here, bit for bit (``view(int64)``): the
kinetic energy in rank order (2D and 3D, rows re-sorted or not), the collision counts across the
int32 wrap-around, the collision-count histogram, and the flow probe's values from its box fields.
"""

import math

import numpy as np
import pytest
from test_probe_cost import _flow_fourier_reference, bits

import solver.engine as E
from solver import Scene, Simulation
from solver.probes import make_probes
from solver.sample_kernels import count_histogram, counts_since


def _numpy_kinetic_energy(sim):
    """The former Simulation.kinetic_energy: the rows in rank order, then one numpy expression."""
    P = sim.P
    if getattr(sim, "_ranked", False):
        P = np.empty_like(sim.P)
        P[sim.rank] = sim.P
    if sim.dimension == 3:
        return 0.5 * float(np.sum((P[:, E.VX] ** 2 + P[:, E.VY] ** 2 + P[:, E.VZ] ** 2) / P[:, E.IMASS]))
    return 0.5 * float(np.sum((P[:, E.VX] ** 2 + P[:, E.VY] ** 2) / P[:, E.IMASS]))


@pytest.mark.parametrize("dimension", [2, 3])
def test_kinetic_energy_is_the_numpy_sum_in_rank_order(dimension):
    rng = np.random.default_rng(5)
    scene = Scene(
        700,
        packing_fraction=0.2,
        restitution=0.8,
        dimension=dimension,
        seed=2,
        diameters=rng.uniform(0.8, 1.2, 700),  # different masses: the division by 1/m matters
    )
    sim = Simulation(scene)
    assert not sim._ranked
    assert sim.kinetic_energy() == _numpy_kinetic_energy(sim)
    sim.advance_collisions(3000)
    sim._resort_rows()  # rows in another order than their ranks
    assert sim._ranked and not np.array_equal(sim.rank, np.arange(700))
    ke = sim.kinetic_energy()
    assert bits(ke) == bits(_numpy_kinetic_energy(sim))


def test_collision_counts_are_the_counter_differences_modulo_2_to_the_32():
    rng = np.random.default_rng(1)
    n = 500
    info = np.iinfo(np.int32)
    I = rng.integers(info.min, info.max, (n, E.CC + 2), dtype=np.int64).astype(np.int32)
    c0 = rng.integers(info.min, info.max, n, dtype=np.int64).astype(np.int32)
    I[:5, E.CC] = [info.min, info.max, 0, -1, info.min + 3]  # across the wrap-around
    c0[:5] = [info.max, info.min, -1, 0, info.max - 2]
    ids = rng.permutation(n)
    ref = np.empty(n, dtype=np.int64)
    ref[ids] = (I[:, E.CC] - c0).astype(np.uint32).astype(np.int64)
    got = counts_since(I, E.CC, c0, ids)
    assert got.dtype == np.int64 and np.array_equal(got, ref)
    assert got[ids[0]] == 1 and got[ids[2]] == 1 and got[ids[4]] == 6


@pytest.mark.parametrize("options", [{}, {"bins": "unit", "count_max": 40}, {"count_max": 1000}])
def test_count_histogram_is_the_binning_of_the_wrapped_differences(options):
    scene = Scene(3000, packing_fraction=0.05)
    (p,) = make_probes(["collision_counts"], scene, {"collision_counts": options})
    rng = np.random.default_rng(9)
    start = rng.integers(0, 2**32, 3000)
    delta = np.concatenate([rng.integers(0, 80, 1502), rng.integers(0, 2**32, 1490), 2**16 + np.arange(8)])
    delta[:2] = [0, 2**32 - 1]
    counts = (start + delta) % 2**32  # the counters wrap around: counts < start for many
    assert np.count_nonzero(counts < start) > 100
    e = p.edges
    ref = np.array([np.sum((delta >= lo) & (delta < hi)) for lo, hi in zip(e[:-1], e[1:])])
    assert np.array_equal(count_histogram(counts, start, p._table, e), ref)


def _numpy_flow_values(p, cnt, mass, jx, jy, ke, E_, K0):
    """The former FlowProbe.sample from the box fields: numpy on each field apart (the spectra and
    the vortex length as in tests/unit/test_probe_cost.py, the energies here)."""
    occ = cnt > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        kcg = np.where(occ, 0.5 * (jx * jx + jy * jy) / mass, 0.0)
        noise = np.where(cnt >= 2, (ke - kcg) / (cnt - 1), 0.0)
    flow = float(np.sum(np.where(cnt >= 2, kcg - noise, 0.0))) / K0
    return {
        "flow_energy": flow,
        "thermal_energy": E_ - flow,
        "flow_energy_uncorrected": float(kcg.sum()) / K0,
        **_flow_fourier_reference(p, cnt, mass, jx, jy, K0),
    }


@pytest.mark.parametrize("box", [4.0, 3.0, 7.3, 11.0])  # 24, 32, 13, 9 boxes a side (even and odd)
def test_flow_values_are_the_bits_of_the_numpy_code(box):
    scene = Scene(3000, packing_fraction=0.25, seed=3)
    (p,) = make_probes(["flow"], scene, {"flow": {"box": box}})
    rng = np.random.default_rng(int(10 * box))
    shape = (p.boxes_per_side,) * 2
    for _ in range(25):  # fields of any scale, empty and singly occupied boxes, unequal masses
        cnt = rng.integers(0, 5, shape)
        occ = cnt > 0
        mass = cnt * rng.uniform(0.5, 2.0, shape)
        scale = 10.0 ** rng.uniform(-8, 2)
        jx, jy = rng.normal(size=(2, *shape)) * scale * occ
        with np.errstate(invalid="ignore", divide="ignore"):
            ke = np.where(occ, 0.5 * (jx**2 + jy**2) / mass + rng.uniform(0, 1, shape) * scale**2, 0.0)
        E_, K0 = rng.uniform(0.01, 1.0), 10.0 ** rng.uniform(-3, 3)
        got = p.values(cnt, mass, jx, jy, ke, E_, K0)
        ref = _numpy_flow_values(p, cnt, mass, jx, jy, ke, E_, K0)
        assert set(got) == set(ref)
        for key, val in ref.items():
            assert np.array_equal(bits(got[key]), bits(val)), key


def test_psi6_is_assembled_with_the_bits_of_re_plus_1j_im():
    from solver import neighbours

    scene = Scene(3000, packing_fraction=0.25, restitution=0.6, tc=1e-5, seed=4)
    sim = Simulation(scene)
    sim.advance_collisions(20000)
    (p,) = make_probes(["order"], scene)
    x = sim.positions
    psi, nnb = p.psi6(x)
    re, im, nnb_ref = neighbours.bond_order_sweep(x, scene.box_length, p._rc)
    assert np.any(nnb_ref == 0)  # disks without a neighbour: psi6 = 0 there
    assert np.array_equal(psi.view(np.int64), (re + 1j * im).view(np.int64))
    assert np.array_equal(nnb, nnb_ref)


def test_cluster_moments_and_size_bins_are_those_of_the_numpy_sums():
    from solver.probes_structure import size_bin_edges
    from solver.sample_kernels import size_moments

    rng = np.random.default_rng(12)
    for n in (1, 9, 10, 137, 10000):
        e = size_bin_edges(n)
        for _ in range(10):  # a random partition of n disks into clusters, sizes 1 .. n
            cuts = np.sort(rng.choice(np.arange(1, n), size=int(rng.integers(0, min(n, 50))), replace=False))
            sizes = np.diff(np.concatenate([[0], cuts, [n]])).astype(np.int64)
            total, largest, squares, hist = size_moments(sizes, e)
            ref_hist = np.add.reduceat(np.bincount(sizes, minlength=e[-1]), e[:-1])
            assert np.array_equal(hist, ref_hist) and total == n and hist.sum() == sizes.size
            assert largest == sizes.max()
            nf = float(sizes.sum())
            assert bits(float(squares) / nf) == bits(float(np.sum(sizes.astype(np.float64) ** 2) / nf))


def test_crystalline_count_is_numpys():
    from solver.sample_kernels import count_crystalline

    rng = np.random.default_rng(13)
    a = rng.uniform(0, 1, 5000)
    a[:10] = 0.7  # on the threshold: not counted (strict)
    nnb = rng.integers(0, 8, 5000)
    for thr, mn in ((0.7, 5), (0.0, 0), (0.95, 6)):
        assert count_crystalline(a, nnb, thr, mn) == np.count_nonzero((a > thr) & (nnb >= mn))


def _numpy_reads(sim):
    """The reads of a sample as numpy made them before the gather kernels: positions ``P[:, X:Y+1] %
    L`` and velocities scattered by id, the energy of :func:`_numpy_kinetic_energy`, the counts."""
    pos = np.empty((sim.P.shape[0], 2))
    pos[sim.ids] = sim.P[:, E.X : E.Y + 1] % sim.L
    vel = np.empty_like(pos)
    vel[sim.ids] = sim.P[:, E.VX : E.VY + 1]
    cnt = np.empty(sim.P.shape[0], dtype=np.int64)
    cnt[sim.ids] = (sim.I[:, E.CC] - sim.ccount0).astype(np.uint32).astype(np.int64)
    return pos, vel, _numpy_kinetic_energy(sim) / sim.K0, cnt


def test_reads_in_one_pass_are_the_bits_of_the_numpy_reads():
    from solver.probe_base import READS, SampleData

    rng = np.random.default_rng(14)
    scene = Scene(700, packing_fraction=0.2, restitution=0.8, seed=3, diameters=rng.uniform(0.8, 1.2, 700))
    sim = Simulation(scene, bookkeeping={"counts"})
    sim.advance_collisions(3000)
    sim._resort_rows()  # rows in another order than their ranks and ids
    assert sim._ranked
    sim.I[:3, E.CC] = np.iinfo(np.int32).min  # counters across the wrap-around
    sim.ccount0[:3] = np.iinfo(np.int32).max
    for edge in (False, True):
        if edge:  # coordinates on and beyond the box edges (each folded as np.mod folds it)
            sim.P[:4, E.X] = [0.0, -0.0, sim.L, -1e-300]
        pos, vel, energy, cnt = _numpy_reads(sim)
        for wants in ([], ["positions"], ["energy", "counts"], list(READS)):
            d = SampleData(sim, frozenset(wants))
            assert np.array_equal(bits(d.positions()), bits(pos))
            assert np.array_equal(bits(d.velocities()), bits(vel))
            assert bits(d.energy()) == bits(energy)
            assert np.array_equal(d.collision_counts(), cnt)
            x = d.wrapped_positions(sim.L)
            assert (x is d.positions()) == (not edge)  # inside [0, L): wrapped's own test
            assert np.all((x >= 0) & (x < sim.L))
    sim.P[:4, E.X] = 0.5 * sim.L


def test_a_probe_list_reads_its_sample_in_one_pass(monkeypatch):
    scene = Scene(500, packing_fraction=0.2, restitution=0.8, seed=1)
    sim = Simulation(scene, bookkeeping={"counts"})
    sim.advance_collisions(2000)
    calls = []
    reads = Simulation.sample_reads
    monkeypatch.setattr(Simulation, "sample_reads", lambda s, *a: calls.append(a) or reads(s, *a))
    names = ["energy", "collision_counts", "snapshot", "velocity", "flow", "order"]
    a = make_probes(names, scene)
    got = [p.sample(sim, 0, 1.0) for p in a]
    assert calls == [(True, True, True, True)]
    alone = [make_probes([n], scene)[0].sample(sim, 0, 1.0) for n in names]
    for ra, rb in zip(got, alone):
        assert ra.keys() == rb.keys()
        for key in ra:
            assert np.array_equal(bits(np.asarray(ra[key])), bits(np.asarray(rb[key]))), key


def test_pairwise_sum_is_numpys_sum():
    from solver.sample_kernels import _pairwise_sum

    rng = np.random.default_rng(15)
    for n in [*range(0, 140), 255, 256, 257, 1000, 1936, 8192]:
        a = rng.normal(size=n) * 10.0 ** rng.uniform(-6, 6, n)
        assert bits(_pairwise_sum(a)) == bits(np.sum(a)), n
    assert bits(_pairwise_sum(np.array([-0.0, -0.0]))) == bits(np.sum(np.array([-0.0, -0.0])))


def _python_velocity_moments(v, m, dc, nbin):
    """The velocity probe's kernel as it was (three passes, each sum in particle order), in Python."""
    sx = sy = sm = 0.0
    for i in range(len(m)):
        sx += m[i] * v[i, 0]
        sy += m[i] * v[i, 1]
        sm += m[i]
    ux, uy = sx / sm, sy / sm
    total = 0.0
    for i in range(len(m)):
        wx, wy = v[i, 0] - ux, v[i, 1] - uy
        total += m[i] * (wx * wx + wy * wy)
    scale = len(m) / total
    s2 = s3 = 0.0
    hist, over = [0] * nbin, 0
    for i in range(len(m)):
        wx, wy = v[i, 0] - ux, v[i, 1] - uy
        x = m[i] * (wx * wx + wy * wy) * scale
        s2 += x * x
        s3 += x * x * x
        b = int(math.sqrt(x) * (1.0 / dc))
        if b < nbin:
            hist[b] += 1
        else:
            over += 1
    return s2 / len(m), s3 / len(m), over, hist


def test_velocity_kernel_is_the_three_pass_sums():
    rng = np.random.default_rng(16)
    scene = Scene(900, packing_fraction=0.2, seed=5, diameters=rng.uniform(0.8, 1.2, 900))
    (p,) = make_probes(["velocity"], scene, {"velocity": {"c_max": 3.0, "dc": 0.1}})
    for _ in range(5):  # some speeds beyond c_max: the overflow
        v = rng.normal(size=(900, 2)) * rng.uniform(0.5, 2.0, (900, 1)) + rng.normal(size=2)
        hist = np.zeros(p._nbin, dtype=np.int64)
        m2, m3, over = p._kernel(v, p._m, 1.0 / p.options["dc"], hist)
        r2, r3, rover, rhist = _python_velocity_moments(v, p._m, p.options["dc"], p._nbin)
        assert bits(m2) == bits(r2) and bits(m3) == bits(r3)
        assert over == rover > 0 and hist.tolist() == rhist


def test_snapshot_probe_between_snapshots_only_moves_its_memory_on():
    scene = Scene(400, packing_fraction=0.2, restitution=0.8, tc=1e-5, seed=6)
    sim = Simulation(scene, bookkeeping={"counts"})
    opts = {"snapshot": {"taus": [0.3, 1.0, 2.5], "window": 0.5}}
    (fast,) = make_probes(["snapshot"], scene, opts)
    (slow,) = make_probes(["snapshot"], scene, opts)
    slow._thresholds = lambda: -math.inf  # every sample through the full tests
    # taus on the thresholds (0.15 = 0.5 * 0.3 opens a window; 1.0 and 2.5 are due), and between
    for k, tau in enumerate([0.0, 0.1, 0.15, 0.2, 0.3, 0.5, 0.9999999999, 1.0, 1.2, 1.25, 2.0, 2.5, 3.0]):
        if k:
            sim.advance_to(float(scene.t_of(tau)))
        fast.sample(sim, k, tau)
        slow.sample(sim, k, tau)
        if k == 6:  # a restart in between
            (again,) = make_probes(["snapshot"], scene, opts)
            again.set_state(fast.get_state())
            fast = again
        a, b = fast.get_state(), slow.get_state()
        assert a.keys() == b.keys()
        for key in a:
            assert np.array_equal(bits(a[key]), bits(b[key]), equal_nan=True), (tau, key)
    assert np.all(np.isfinite(fast.get_state()["tau"]))


def test_field_snapshots_due_are_the_numpy_test_at_every_sample():
    from solver.probes_structure import _Snapshots

    req = np.array([0.3, 1.0, 1.0, 2.5])
    snap = _Snapshots(req, {"a": ((2,), np.dtype("float64"), np.nan)})
    taus = [0.0, 0.1, 0.2999999999, 0.3, 0.5, 0.9999999999, 1.0, 1.2, 2.0, 2.5, 3.0]
    for k, tau in enumerate(taus):
        ref = np.flatnonzero(np.isnan(snap.tau) & (req <= tau * (1.0 + 1e-9)))
        got = snap.due(tau)
        assert got.tolist() == ref.tolist(), tau
        for i in got:
            snap.tau[i] = tau
        if k == 4:  # restored from a state in between
            state = snap.get_state()
            snap = _Snapshots(req, {"a": ((2,), np.dtype("float64"), np.nan)})
            snap.set_state(state, "x")
    assert np.all(np.isfinite(snap.tau))
