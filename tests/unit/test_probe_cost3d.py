"""The faster 3D probe kernels (issue 13, item 4; issue 11, cost) give what the code they replace gave.

Each fast path is checked against the slower formulation it stands for, on random, clustered
(a cooled r = 0.6 state and dense blobs) and lattice configurations: rdf pair counts of the row
ranges against the half stencil (integers: identical), cluster sizes of the fused sweep against the
pair list and labels (identical multisets), q6 sums and bonds of the sweep against the pair list
(bit for bit: the sums keep their order), the flow box sums against numpy's bincounts (bit for bit),
and the positions and velocities shared by the probes of a sample against those each probe reads.
"""

import numpy as np
import pytest

from solver import Scene, Simulation
from solver import neighbours3d as nb3
from solver.probe_base import SampleCache, SampleData


def bits(a):
    a = np.ascontiguousarray(a)
    return a.view(np.int64) if a.dtype == np.float64 else a


@pytest.fixture(scope="module")
def cooled3():
    """A real 3D state: r = 0.6 cooled to tau = 30 (clusters forming), N = 3000, nu = 0.25."""
    scene = Scene(3000, packing_fraction=0.25, restitution=0.6, tc=2.5e-6, seed=4, dimension=3)
    sim = Simulation(scene, bookkeeping={"counts"})
    sim.equilibrate(5)
    sim.advance_to(float(scene.t_of(30.0)))
    return scene, sim


def _blobs(n, L, rng, n_blobs=6, radius=1.5):
    """Dense blobs of points (overlaps allowed: the kernels do not care) plus a sparse gas, with
    points on the faces and corners of the box."""
    centres = rng.uniform(0, L, (n_blobs, 3))
    k = (3 * n) // 4
    x = centres[rng.integers(0, n_blobs, k)] + rng.normal(scale=radius / 2, size=(k, 3))
    x = np.concatenate([x, rng.uniform(0, L, (n - k, 3))])
    x[:5] = [
        (0, 0, 0),
        (L - 0.01, 0, 0),
        (0, L - 0.01, L - 0.01),
        (L - 0.02, L - 0.02, L - 0.02),
        (0, 0, 0.3),
    ]
    x = np.mod(x, L)
    x[x >= L] = 0.0
    return np.ascontiguousarray(x)


def _fcc(cells, a):
    base = np.array([(0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)])
    g = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), -1).reshape(-1, 1, 3)
    return np.ascontiguousarray(((g + base) * a).reshape(-1, 3))


def _configs(cooled3):
    """(name, x, L, d) of the configurations the tests run on."""
    scene, sim = cooled3
    rng = np.random.default_rng(11)
    L = 20.0
    return [
        ("cooled", np.ascontiguousarray(sim.positions), scene.box_length, scene.mean_diameter),
        ("random", rng.uniform(0, L, (3000, 3)), L, 1.0),
        ("blobs", _blobs(3000, L, rng), L, 1.0),
        ("fcc", _fcc(8, 1.0 * np.sqrt(2.0)), 8 * np.sqrt(2.0), 1.0),  # distances exactly on bin edges
    ]


# ---- rdf ------------------------------------------------------------------------------------------------
def test_gather_rows3_are_the_bits_of_the_numpy_positions_and_velocities(cooled3):
    from solver import engine as E
    from solver import neighbours as nb

    scene, sim = cooled3
    ref = np.empty((scene.n_particles, 3))
    ref[sim.ids] = sim.P[:, [E.X, E.Y, E.Z]] % sim.L  # the former Simulation.positions in 3D
    assert np.array_equal(bits(sim.positions), bits(ref))
    ref[sim.ids] = sim.P[:, [E.VX, E.VY, E.VZ]]
    assert np.array_equal(bits(sim.velocities), bits(ref))
    assert not np.array_equal(sim.ids, np.arange(scene.n_particles))
    # edge values of the folding: 0, -0, L, -L, outside, subnormal, just below L
    L = 1.7
    rng = np.random.default_rng(0)
    P = np.zeros((40, 10))
    P[:, [0, 1, 8]] = rng.uniform(-3 * L, 3 * L, (40, 3))
    edge = [0.0, -0.0, L, -L, 2 * L, -1e-300, np.nextafter(L, 0), 5e-324]
    P[:8, 0] = edge
    P[8:16, 1] = edge
    P[16:24, 8] = edge
    ids = rng.permutation(40)
    ref = np.empty((40, 3))
    ref[ids] = P[:, [0, 1, 8]] % L
    assert np.array_equal(bits(nb.gather_rows3(P, ids, 0, 8, L)), bits(ref))
    ref[ids] = P[:, [2, 3, 9]]
    assert np.array_equal(bits(nb.gather_rows3(P, ids, 2, 9, 0.0)), bits(ref))  # L = 0: no folding


def test_pair_counts3_of_the_row_ranges_are_the_half_stencil_counts(cooled3):
    for name, x, L, d in _configs(cooled3):
        for r_max in (2.0 * d, 3.3 * d, 0.45 * L):
            edges = d * np.linspace(0.5, r_max / d, 41)
            ref = nb3._pair_counts3_stencil(x, L, edges)
            assert ref.sum() > 0, name
            assert np.array_equal(nb3.pair_counts3(x, L, edges), ref), (name, r_max)
            for k in (1, 2, 3, 4, 5):
                if int(L / (edges[-1] / k)) >= 2 * k + 1:
                    assert np.array_equal(nb3._pair_counts3_rows(x, L, edges, k), ref), (name, r_max, k)


def test_pair_counts3_on_a_lattice_match_ckdtree():
    x = _fcc(10, 1.0)  # fcc of cube side 1: shells at 1/sqrt(2), 1, sqrt(3/2), sqrt(2), ... (ties)
    edges = np.arange(0.5, 2.76, 0.125)
    ref = nb3.ckdtree_pair_counts3(x, 10.0, edges)
    assert int(10.0 / (edges[-1] / nb3.RDF_SPLIT3)) >= 2 * nb3.RDF_SPLIT3 + 1  # the row ranges
    assert np.array_equal(nb3.pair_counts3(x, 10.0, edges), ref)
    small = _fcc(5, 1.0)  # 5 cells of 2.75 / 4 a side: the half stencil
    ref = nb3.ckdtree_pair_counts3(small, 5.0, edges[:12])
    assert np.array_equal(nb3.pair_counts3(small, 5.0, edges[:12]), ref)


def test_forward_rows_cover_the_half_space_once_and_trim_to_the_sphere():
    k, w = 4, 1.0
    rows = nb3._forward_rows(k, w, k * w)
    cells = set()
    for dy, dz, kx in rows:
        lo = 0 if (dy, dz) == (0, 0) else -kx
        cells |= {(dx, int(dy), int(dz)) for dx in range(lo, int(kx) + 1)}
    # the cells within |d| <= k whose nearest point is within k w, forward half space (and the own cell)
    want = set()
    for dz in range(-k, k + 1):
        for dy in range(-k, k + 1):
            for dx in range(-k, k + 1):
                near = sum(max(abs(c) - 1, 0) ** 2 for c in (dx, dy, dz))
                if near <= k * k and (dz, dy, dx) >= (0, 0, 0):
                    want.add((dx, dy, dz))
    assert cells == want
    assert (4, 4, 4) not in cells and (4, 1, 1) in cells


# ---- clusters -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("poly", [False, True])
def test_fused_cluster_sweep3_finds_the_pair_list_clusters(cooled3, poly):
    for name, x, L, d in _configs(cooled3):
        diam = np.full(x.shape[0], d)
        if poly:
            diam = diam * np.random.default_rng(5).uniform(0.8, 1.0, diam.size)
        for S in ([0.1], [0.1, 0.05, 0.2], [0.0, 0.5]):
            fused = nb3.cluster_sizes3(x, L, diam, S)
            listed = nb3._cluster_sizes3_listed(x, L, diam, S)
            assert len(fused) == len(listed) == len(S)
            for a, b in zip(fused, listed, strict=True):
                assert a.sum() == x.shape[0]
                assert np.array_equal(np.sort(a), np.sort(b)), (name, S)
            assert any(s.max() > 1 for s in fused), name


def test_fused_cluster_sweep3_in_a_box_of_two_cells_falls_back_to_the_pair_list():
    rng = np.random.default_rng(6)
    L, d = 3.0, 1.0
    x = rng.uniform(0, L, (30, 3))
    diam = np.full(30, d)
    sizes, counts = nb3._cluster_roots3(x, L, diam[:1], False, np.array([1.1]))
    assert sizes.size == 0 and counts.size == 0  # 2 cells a side: no sweep
    got = nb3.cluster_sizes3(x, L, diam, [0.1])[0]
    assert np.array_equal(np.sort(got), np.sort(nb3._cluster_sizes3_listed(x, L, diam, [0.1])[0]))


# ---- q6 -------------------------------------------------------------------------------------------------
def _q6_reference(x, L, rc, threshold):
    pairs = nb3.sorted_pairs3(x, L, rc)
    re, im, nnb = nb3.q6_vectors(*pairs, rc)
    return re, im, nnb, nb3.q6_bonds(*pairs, rc, re, im, threshold)


def test_q6_sweep_is_the_pair_list_q6_bit_for_bit(cooled3):
    for name, x, L, d in _configs(cooled3):
        for rc in (1.2 * d, 1.4 * d, 2.1 * d):
            got = nb3.q6_sweep(x, L, rc, 0.7)
            ref = _q6_reference(x, L, rc, 0.7)
            assert ref[2].sum() > 0, name
            for g, r in zip(got, ref, strict=True):
                assert np.array_equal(bits(g), bits(r)), (name, rc)
    rng = np.random.default_rng(8)
    for trial in range(30):  # small boxes: 3 to 6 cells a side (wrapped rows everywhere), and 1-2 (none)
        n = int(rng.integers(2, 300))
        rc = float(rng.uniform(0.15, 0.4))
        x = rng.random((n, 3))
        if trial % 3 == 0:
            k = round(n ** (1 / 3)) + 1
            g = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
            x = np.ascontiguousarray((g + 0.5) / k)
        got = nb3.q6_sweep(x, 1.0, rc, 0.5)
        if int(1.0 / max(rc, (1.0 / n) ** (1 / 3))) < 3:
            assert got[2].size == 0  # no sweep: the probe uses the pair list
            continue
        for g, r in zip(got, _q6_reference(x, 1.0, rc, 0.5), strict=True):
            assert np.array_equal(bits(g), bits(r)), trial


def test_order3_probe_in_a_small_box_uses_the_pair_list():
    from solver.probes import make_probes

    scene = Scene(20, packing_fraction=0.3, restitution=0.9, tc=1e-5, seed=2, dimension=3)
    sim = Simulation(scene)
    p = make_probes(["order"], scene, {"order": {"cutoff": 1.4}})[0]
    q, Q, nnb, bonds = p.q6(sim.positions)
    x = np.mod(sim.positions, scene.box_length)
    rc = 1.4 * scene.mean_diameter
    assert nb3.q6_sweep(x, scene.box_length, rc, 0.7)[2].size == 0  # fewer than 3 cells a side
    re, im, nnb_ref, bonds_ref = _q6_reference(x, scene.box_length, rc, 0.7)
    assert np.array_equal(nnb, nnb_ref) and np.array_equal(bonds, bonds_ref)
    assert np.array_equal(bits(q), bits(nb3.q6_local(re, im)))


# ---- flow -----------------------------------------------------------------------------------------------
def test_box_sums3_are_the_bits_of_the_numpy_bincounts(cooled3):
    scene, sim = cooled3
    L, nb_ = scene.box_length, 9
    b = L / nb_
    x, v = sim.positions, sim.velocities
    m = np.random.default_rng(7).uniform(0.5, 2.0, scene.n_particles)
    i = [np.minimum((x[:, a] / b).astype(np.int64), nb_ - 1) for a in range(3)]
    c = (i[2] * nb_ + i[1]) * nb_ + i[0]
    size = nb_**3
    v2 = np.einsum("ij,ij->i", v, v)
    ref = [np.bincount(c, minlength=size), np.bincount(c, weights=m, minlength=size)]
    ref += [np.bincount(c, weights=m * v[:, a], minlength=size) for a in range(3)]
    ref.append(np.bincount(c, weights=0.5 * m * v2, minlength=size))
    got = nb3.box_sums3(x, v, v2, m, b, nb_)
    assert len(got) == 6
    for a, r in zip(got, ref, strict=True):
        assert a.shape == (nb_, nb_, nb_)
        assert np.array_equal(bits(a).ravel(), bits(r))


# ---- the positions and velocities shared by the probes of a sample --------------------------------------
def _all_names():
    from solver.probes import PROBE_NAMES

    return list(PROBE_NAMES)


@pytest.mark.parametrize("dimension", [2, 3])
def test_probes_of_one_list_give_what_each_probe_alone_gives(dimension):
    from solver.probes import make_probes

    scene = Scene(1500, packing_fraction=0.25, restitution=0.7, tc=1e-5, seed=3, dimension=dimension)
    sim = Simulation(scene, bookkeeping={"counts"})
    sim.equilibrate(3)
    names = _all_names()
    opts = {"snapshot": {"taus": [0.5]}, "order": {"taus": [0.5]}, "flow": {"taus": [0.5]}}
    together = make_probes(names, scene, opts)
    alone = [make_probes([n], scene, opts)[0] for n in names]
    leader = next(p for p in together if p.shares_sample_data)
    assert leader.name == "energy"  # the first probe of the list that shares
    assert all(p._sample_cache is leader._sample_cache for p in together if p.shares_sample_data)
    for k, tau in enumerate((0.0, 0.25, 0.5, 1.0)):
        if k:
            sim.advance_to(float(scene.t_of(tau)))
        for pa, pb in zip(together, alone, strict=True):
            ra, rb = pa.sample(sim, k, tau), pb.sample(sim, k, tau)
            assert ra.keys() == rb.keys()
            for key in ra:
                assert np.array_equal(bits(np.asarray(ra[key])), bits(np.asarray(rb[key]))), (pa.name, key)
    for pa, pb in zip(together, alone, strict=True):
        ea, eb = pa.extra(), pb.extra()
        for key in ea:
            assert np.array_equal(bits(np.asarray(ea[key][1])), bits(np.asarray(eb[key][1]))), key


def test_sample_cache_reads_afresh_for_a_new_sample_another_simulation_or_a_moved_state():
    scene = Scene(500, packing_fraction=0.2, restitution=0.8, tc=1e-5, seed=5, dimension=3)
    sim = Simulation(scene, bookkeeping={"counts"})

    class P:
        pass

    lead, other = P(), P()
    cache = SampleCache()
    cache.leader = lead
    d0 = cache.get(lead, sim)
    assert cache.get(other, sim) is d0  # the same sample: shared
    x = d0.positions()
    assert d0.positions() is x and np.array_equal(bits(x), bits(sim.positions))
    assert np.array_equal(bits(d0.velocities()), bits(sim.velocities))
    assert cache.get(lead, sim) is not d0  # the leader starts every sample
    d1 = cache.data

    class Fake:
        t = sim.t
        collisions = sim.collisions
        positions = sim.positions + 0.0
        velocities = sim.velocities

    assert cache.get(other, Fake()) is not d1  # another object at the same time and count
    moved = SampleData(sim)
    sim.advance_collisions(10)
    assert cache.get(other, sim) is not moved and cache.data.key != moved.key
