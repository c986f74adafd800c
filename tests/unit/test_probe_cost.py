"""The faster probe internals (issue 11, cost) give the bits of the code they replace.

Each fast path is checked against the slower formulation it stands for: the engine's own
``positions``/``velocities``, the half-stencil pair counts, the pair-list clusters, the numpy bincounts
of the flow boxes and the pair-list psi6. Bit for bit (``view(int64)``), not within a tolerance.
"""

import math

import numpy as np
import pytest

from solver import Scene, Simulation
from solver import neighbours as nb
from solver.probe_base import sim_positions, sim_velocities


def bits(a):
    a = np.ascontiguousarray(a)
    return a.view(np.int64) if a.dtype == np.float64 else a


@pytest.fixture(scope="module")
def cooled():
    """A real state: r = 0.6 cooled to tau = 30 (clusters forming), N = 3000."""
    scene = Scene(3000, packing_fraction=0.25, restitution=0.6, tc=1e-5, seed=4)
    sim = Simulation(scene, bookkeeping={"counts"})
    sim.equilibrate(5)
    sim.advance_to(float(scene.t_of(30.0)))
    return scene, sim


def test_sim_positions_and_velocities_are_the_bits_of_the_simulation_properties(cooled):
    scene, sim = cooled
    assert np.array_equal(bits(sim_positions(sim)), bits(sim.positions))
    assert np.array_equal(bits(sim_velocities(sim)), bits(sim.velocities))
    # rows re-sorted against particle ids (the engine keeps rows in cell order)
    assert not np.array_equal(sim.ids, np.arange(scene.n_particles))


def test_sim_positions_fall_back_to_the_attribute_of_other_objects():
    class Fake:
        positions = np.arange(8.0).reshape(4, 2)[::-1]  # not contiguous
        velocities = -np.arange(8.0).reshape(4, 2)

    p, v = sim_positions(Fake()), sim_velocities(Fake())
    assert p.flags.c_contiguous and np.array_equal(p, Fake.positions)
    assert np.array_equal(v, Fake.velocities)


def test_gather_rows_folds_as_numpy_mod_on_edge_values():
    L = 1.7
    rng = np.random.default_rng(0)
    P = np.zeros((40, 8))
    P[:, 0] = rng.uniform(-3 * L, 3 * L, 40)
    P[:, 1] = rng.uniform(0, L, 40)
    P[:8, 0] = [0.0, -0.0, L, -L, 2 * L, -1e-300, np.nextafter(L, 0), 5e-324]
    ids = rng.permutation(40)
    ref = np.empty((40, 2))
    ref[ids] = P[:, 0:2] % L
    assert np.array_equal(bits(nb.gather_rows(P, ids, 0, L)), bits(ref))
    raw = np.empty((40, 2))
    raw[ids] = P[:, 0:2]
    assert np.array_equal(bits(nb.gather_rows(P, ids, 0, 0.0)), bits(raw))  # L = 0: no folding


@pytest.mark.parametrize(
    "L, r_max, n", [(12.0, 1.1, 600), (12.0, 2.3, 300), (10.0, 4.9, 200), (50.0, 5.0, 4000)]
)
def test_pair_counts_of_the_row_ranges_are_the_half_stencil_counts(L, r_max, n):
    # cells per side for the row ranges: 21, 10, 4 (stencil path) and 20
    rng = np.random.default_rng(2)
    x = rng.uniform(0, L, (n, 2))
    x[:4] = [(0.0, 0.0), (L - 0.1, 0.0), (0.0, L - 0.1), (L - 0.05, L - 0.05)]  # across the corners
    edges = np.linspace(0.2, r_max, 37)
    ref = nb._pair_counts_stencil(x, L, edges)
    assert ref.sum() > 0
    assert np.array_equal(nb.pair_counts(x, L, edges), ref)
    for k in (1, 2, 3):
        if int(L / (r_max / k)) >= 2 * k + 1:
            assert np.array_equal(nb._pair_counts_rows(x, L, edges, k), ref)


def test_pair_counts_of_the_row_ranges_on_a_cooled_state_and_a_lattice(cooled):
    scene, sim = cooled
    d, L = scene.mean_diameter, scene.box_length
    edges = d * (0.5 + 0.02 * np.arange(226))
    x = sim.positions
    assert np.array_equal(nb.pair_counts(x, L, edges), nb.ckdtree_pair_counts(x, L, edges))
    # square lattice of spacing 1 in a box of 30: distances sqrt(i^2 + j^2) on bin edges
    g = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0)), -1).reshape(-1, 2)
    e = np.arange(0.5, 5.01, 0.25)
    assert np.array_equal(nb.pair_counts(g, 30.0, e), nb.ckdtree_pair_counts(g, 30.0, e))


@pytest.mark.parametrize(
    "edges",
    [
        np.array([0.0, 0.3, 0.31, 0.5, 1.0, 1.0 + 1e-12, 2.0, 2.0 + 1e-9, 3.0]),  # r = 0, near-equal edges
        np.geomspace(0.05, 3.0, 60),  # uneven widths: a table cell of the smallest spacing
        np.linspace(0.0, 3.0, 301),  # from r = 0: the table capped at RDF_TABLE_PER_BIN cells per bin
        0.5 + 0.02 * np.arange(126),  # the probe's grid: one edge per table cell, one comparison
        np.linspace(0.4, 3.0, 14),
    ],
)
def test_rdf_bins_from_the_r2_table_are_scipys(edges):
    """The sweep's bins come from a table over r^2, corrected against the squared edges: the counts
    of scipy's cKDTree for any edges (uneven, from 0, pairs exactly on an edge of a lattice). Where
    every table cell holds one edge at most (``exact``), one comparison gives the slot of any r^2."""
    rng = np.random.default_rng(5)
    L = 30.0
    x = rng.uniform(0, L, (3000, 2))
    assert np.array_equal(nb.pair_counts(x, L, edges), nb.ckdtree_pair_counts(x, L, edges))
    g = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0)), -1).reshape(-1, 2) * 0.5
    ge = np.unique(np.concatenate([edges, np.sqrt(np.arange(1, 36)) * 0.5]))
    ge = ge[ge <= 3.0]
    assert np.array_equal(nb.pair_counts(g, 15.0, ge), nb.ckdtree_pair_counts(g, 15.0, ge))
    ext = np.concatenate([[-np.inf], edges**2, [np.inf]])
    hi2 = float(edges[-1] ** 2)
    tab, inv_h, exact = nb._r2_slot_table(ext, hi2)
    assert tab.size <= nb.RDF_TABLE_PER_BIN * (edges.size - 1) + 67
    assert exact == (edges[0] > 0.3)  # the uneven and the from-0 grids put two edges in some cells
    # every r^2 up to hi2: random, the squared edges and their neighbouring doubles, the cell bounds
    e2 = edges**2
    r2 = np.concatenate(
        [
            rng.uniform(0.0, hi2, 20000),
            e2,
            np.nextafter(e2, 0.0),
            np.nextafter(e2, np.inf),
            np.arange(tab.size) / inv_h,
            np.nextafter(np.arange(tab.size) / inv_h, 0.0),
        ]
    )
    r2 = r2[(r2 >= 0.0) & (r2 <= hi2)]
    want = np.searchsorted(ext, r2, side="left") - 1  # ext[s] < r2 <= ext[s + 1]
    cell = (r2 * inv_h).astype(np.uint64)
    s = tab[cell].astype(np.int64)
    # the table's slot is the count of the edges e with e * inv_h below the cell (computed as the
    # sweep computes the cell), so at most the edges inside the r^2's own cell are left to correct
    assert np.array_equal(s, np.sum(e2[None, :] * inv_h < cell[:, None].astype(np.float64), axis=1))
    assert np.all(s <= want)
    if exact:
        assert np.array_equal(s + (ext[s + 1] < r2), want)


def test_rdf_alone_sweep_eight_at_a_time_gives_the_scalar_sweeps_counts(cooled):
    """The rdf alone (``_rdf_alone_sweep``: the squared distances eight partners at a time, packed,
    binned in batches) counts what the scalar sweep (``_rdf_sweep`` without clusters) and scipy
    count: a cooled state, dense blobs (cells of 20-100 disks, ranges far longer than 8, batches
    flushed mid-cell), a lattice with distances on the edges and on the cell edges, disks on the
    cell edges and across the corners (wrap-around), boxes of 3, 4 and 5 cells a side (the k = 2
    cells of a box of 2.5-3 r_max as well), a few disks (ranges shorter than 8, the last eight
    read from the spare entries), and uneven edges (the table's correction loops)."""
    scene, sim = cooled
    d, L = scene.mean_diameter, scene.box_length
    grid = d * (0.5 + 0.02 * np.arange(226))
    rng = np.random.default_rng(11)
    blobs = rng.uniform(0, L, (5, 2))[rng.integers(0, 5, 2500)] + rng.normal(scale=1.5 * d, size=(2500, 2))
    w = 5.0  # cells of r_max = 5 in a box of 30 (6 a side at k = 1)
    on_edges = np.concatenate(
        [
            rng.integers(0, 6, (300, 2)) * w,  # on cell corners: coincident disks too
            np.column_stack([rng.integers(0, 6, 300) * w, rng.uniform(0, 30.0, 300)]),
            rng.uniform(0, 30.0, (300, 2)),
            [(0.0, 0.0), (30.0 - 1e-9, 0.0), (0.0, 30.0 - 1e-9), (30.0 - 1e-9, 30.0 - 1e-9)],
        ]
    )
    lattice = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0)), -1).reshape(-1, 2)
    cases = [
        (sim.positions, L, grid),
        (nb.wrapped(blobs, L), L, grid),
        (lattice, 30.0, np.arange(0.5, 5.01, 0.25)),  # r = 1, sqrt 2, 2, ... on edges; cells of 5
        (lattice * (5.0 / 3.0), 50.0, np.linspace(0.5, 5.0, 91)),  # disks on the cell edges
        (on_edges, 30.0, np.linspace(0.2, 5.0, 49)),
        (on_edges, 30.0, np.geomspace(0.05, 5.0, 40)),  # uneven: two edges in a table cell
        (rng.uniform(0, 15.0, (400, 2)), 15.0, np.linspace(0.3, 5.0, 30)),  # 3 cells a side
        (rng.uniform(0, 21.0, (500, 2)), 21.0, np.linspace(0.3, 5.0, 30)),  # 4
        (rng.uniform(0, 13.5, (300, 2)), 13.5, np.linspace(0.3, 5.0, 30)),  # 2.7 r_max: k = 2
    ]
    for n in (1, 2, 3, 5, 9, 17):  # few disks: ranges of 1 to 16, odd cells
        cases.append((rng.uniform(0, 16.0, (n, 2)), 16.0, np.linspace(0.1, 5.0, 25)))
    totals = []
    for x, box, edges in cases:
        x = np.ascontiguousarray(x, dtype=np.float64)
        want = nb.ckdtree_pair_counts(x, box, edges)
        assert np.array_equal(nb.pair_counts(x, box, edges), want)
        for k in (1, 2):
            if int(box / (edges[-1] / k)) >= 2 * k + 1:
                scalar = nb._rdf_sweep(x, box, edges, k, np.empty(1), False, 0.0)[0]
                assert np.array_equal(scalar, want)
                assert np.array_equal(nb._rdf_alone_sweep(x, box, edges, k), want)
        totals.append(want.sum())
    assert totals[1] > 2 * nb.RDF_BIN_BATCH  # the blobs flush batches mid-sweep


@pytest.mark.parametrize("poly", [False, True])
def test_fused_cluster_sweep_finds_the_pair_list_clusters(cooled, poly):
    scene, sim = cooled
    x, L = sim.positions, scene.box_length
    diam = scene.diameter_array()
    if poly:
        diam = diam * np.random.default_rng(5).uniform(0.8, 1.0, diam.size)
    for S in (0.0, 0.1, 0.2):
        fused = nb.cluster_sizes(x, L, diam, [S])[0]  # one cutoff: the fused sweep
        listed = nb.cluster_sizes(x, L, diam, [S, S + 1.0])[0]  # two: pair list + labels
        assert fused.sum() == scene.n_particles
        assert np.array_equal(np.sort(fused), np.sort(listed))
        assert np.array_equal(np.sort(fused), np.sort(nb.ckdtree_cluster_sizes(x, L, diam, S)))


@pytest.mark.parametrize("poly", [False, True])
def test_rdf_sweep_with_clusters_gives_the_pair_counts_and_the_clusters(cooled, poly):
    """One sweep for the rdf and the clusters of one cutoff: the counts of pair_counts, the cluster
    sizes of cluster_sizes (as multisets), on a cooled state, dense blobs and a lattice whose
    distances lie near the cutoff and the bin edges."""
    scene, sim = cooled
    d, L = scene.mean_diameter, scene.box_length
    rng = np.random.default_rng(8)
    blobs = rng.uniform(0, L, (6, 2))[rng.integers(0, 6, 2000)] + rng.normal(scale=2 * d, size=(2000, 2))
    blobs = np.concatenate([blobs, rng.uniform(0, L, (1000, 2)), [(0.0, 0.0), (L - 1e-6, L - 1e-6)]])
    g = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0)), -1).reshape(-1, 2) * 1.1 * d
    cases = [
        (sim.positions, L, d * (0.5 + 0.02 * np.arange(226))),
        (nb.wrapped(blobs, L), L, d * (0.5 + 0.02 * np.arange(226))),
        (g, 33.0 * d, d * np.arange(0.5, 5.01, 0.275)),
        # cells of about r_max / 2 = 1.0 d: a cutoff above the cell side makes both rows of the
        # sweep hold bonds (kb = k), one at or below it only the first
        (sim.positions, L, d * np.linspace(0.5, 2.0, 31)),
    ]
    for x, box, edges in cases:
        diam = np.full(x.shape[0], d)
        if poly:
            diam = diam * rng.uniform(0.8, 1.0, diam.size)
        for S in (0.0, 0.1, 0.2):
            counts, sizes = nb.pair_counts_and_cluster_sizes(x, box, edges, diam, S)
            assert np.array_equal(counts, nb.pair_counts(x, box, edges))
            ref = nb.cluster_sizes(x, box, diam, [S])[0]
            assert sizes.sum() == x.shape[0] and np.array_equal(np.sort(sizes), np.sort(ref))


def test_rdf_sweep_with_clusters_declines_a_cutoff_beyond_r_max_or_a_small_box():
    x = np.random.default_rng(9).uniform(0, 20.0, (400, 2))
    edges = np.linspace(0.5, 2.0, 31)
    assert nb.pair_counts_and_cluster_sizes(x, 20.0, edges, np.ones(400), 1.5) is None  # 2.5 > 2.0
    assert nb.pair_counts_and_cluster_sizes(x, 20.0, edges, np.ones(400), 1.0) is not None  # 2.0 = r_max
    assert nb.pair_counts_and_cluster_sizes(x, 4.5, edges, np.ones(400), 0.1) is None  # 4 rdf cells a side
    assert nb.pair_counts_and_cluster_sizes(x[:0], 20.0, edges, np.ones(1), 0.1) is None


def test_make_probes_shares_a_sweep_with_one_cutoff_clusters_in_2d_only(monkeypatch):
    from solver.probes import make_probes

    shared = ("_rdf_clusters", "_psi6_clusters", "_shared_sweep")
    scene = Scene(1500, packing_fraction=0.25, restitution=0.7, tc=1e-5, seed=3)
    # where the rdf alone has the eight-lane sweep, it and the clusters' kernel apart beat the fused
    # sweep: no sharing
    monkeypatch.setattr(nb, "RDF_EIGHT_LANES", True)
    for names, opts in ((["rdf", "clusters"], {}), (["rdf", "order", "clusters"], {"clusters": {"S": 0.3}})):
        assert not any(k in p.__dict__ for p in make_probes(names, scene, opts) for k in shared), names
    monkeypatch.setattr(nb, "RDF_EIGHT_LANES", False)  # the scalar rdf: the fused sweep (any machine)
    r, c = make_probes(["rdf", "clusters"], scene)
    assert r._rdf_clusters is c._shared_sweep
    # with the order probe the clusters go with psi6 (cutoff 1.1 d within 1.2 d), the rdf counts alone
    r, c, o = make_probes(["rdf", "clusters", "order"], scene)
    assert o._psi6_clusters is c._shared_sweep and "_rdf_clusters" not in r.__dict__
    # a cluster cutoff beyond psi6's: the rdf's sweep again
    r, c, o = make_probes(["rdf", "clusters", "order"], scene, {"clusters": {"S": 0.25}})
    assert r._rdf_clusters is c._shared_sweep and "_psi6_clusters" not in o.__dict__
    for names, opts in (
        (["rdf"], {}),
        (["clusters"], {}),
        (["order"], {}),
        (["rdf", "order"], {}),
        (["rdf", "clusters", "order"], {"clusters": {"S": [0.1, 0.2]}}),  # several cutoffs: their own
        (["rdf", "clusters"], {"rdf": {"r_max": 1.06}}),  # the cutoff 1.1 d beyond r_max
    ):
        probes = make_probes(names, scene, opts)
        assert not any(k in p.__dict__ for p in probes for k in shared), names
    scene3 = Scene(1500, packing_fraction=0.25, restitution=0.7, tc=1e-5, seed=3, dimension=3)
    probes3 = make_probes(["rdf", "clusters", "order"], scene3)
    assert not any(k in p.__dict__ for p in probes3 for k in shared)


@pytest.mark.parametrize(
    "names, opts, via",
    [
        (["energy", "clusters", "rdf", "order"], {}, "_psi6_clusters"),  # clusters with psi6
        (["clusters", "rdf"], {}, "_rdf_clusters"),  # clusters with the rdf
        (["order", "rdf", "clusters"], {"clusters": {"S": 0.2}}, "_psi6_clusters"),  # 1.2 d: within psi6's
        (["rdf", "order", "clusters"], {"clusters": {"S": 0.3}}, "_rdf_clusters"),  # beyond: with the rdf
    ],
)
def test_probes_sharing_a_sweep_write_the_bits_they_write_alone(cooled, names, opts, via, monkeypatch):
    from solver.probes import make_probes

    monkeypatch.setattr(nb, "RDF_EIGHT_LANES", False)  # the fused rdf sweep is shared on any machine
    scene, sim = cooled
    together = make_probes(names, scene, opts)
    assert any(via in p.__dict__ for p in together)  # the sweep is shared as the case says
    for p in together:
        (alone,) = make_probes([p.name], scene, opts)
        a, b = p.sample(sim, 0, 1.0), alone.sample(sim, 0, 1.0)
        assert a.keys() == b.keys()
        for key in a:
            assert np.array_equal(bits(np.asarray(a[key])), bits(np.asarray(b[key]))), (p.name, key)


def test_fused_cluster_sweep_in_a_box_of_two_cells_falls_back_to_the_pair_list():
    rng = np.random.default_rng(6)
    L, d = 3.0, 1.0
    x = rng.uniform(0, L, (12, 2))
    sizes = nb.cluster_sizes(x, L, np.full(12, d), [0.1])[0]
    assert nb._cluster_roots(x, L, np.full(1, d), False, 1.1).size == 0  # 2 cells a side: no sweep
    assert np.array_equal(np.sort(sizes), np.sort(nb.ckdtree_cluster_sizes(x, L, np.full(12, d), 0.1)))


def test_box_sums_are_the_bits_of_the_numpy_bincounts(cooled):
    scene, sim = cooled
    L, nb_ = scene.box_length, 13
    b = L / nb_
    x, v = sim.positions, sim.velocities
    m = np.random.default_rng(7).uniform(0.5, 2.0, scene.n_particles)
    ix = np.minimum((x[:, 0] / b).astype(np.int64), nb_ - 1)
    iy = np.minimum((x[:, 1] / b).astype(np.int64), nb_ - 1)
    c = iy * nb_ + ix
    size = nb_ * nb_
    ref = [
        np.bincount(c, minlength=size),
        np.bincount(c, weights=m, minlength=size),
        np.bincount(c, weights=m * v[:, 0], minlength=size),
        np.bincount(c, weights=m * v[:, 1], minlength=size),
        np.bincount(c, weights=0.5 * m * (v[:, 0] ** 2 + v[:, 1] ** 2), minlength=size),
    ]
    got = nb.box_sums(x, v, m, b, nb_)
    for a, r in zip(got, ref):
        assert a.shape == (nb_, nb_)
        assert np.array_equal(bits(a).ravel(), bits(r))


def _psi6_reference(x, L, rc):
    return nb.bond_order(*nb.sorted_pairs(x, L, rc), rc)


def _flow_fourier_reference(p, cnt, mass, jx, jy, K0):
    """The flow probe's spectra and vortex length one field at a time (the code before the fields
    were stacked into one transform call)."""
    nb_ = p.boxes_per_side
    fx, fy, fr = np.fft.rfft2(jx), np.fft.rfft2(jy), np.fft.rfft2(cnt.astype(np.float64))
    jl = p._cx * fx + p._cy * fy
    jt = p._cx * fy - p._cy * fx
    norm = p._n / (2.0 * p._M * K0)
    occ = cnt > 0
    w = occ.astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        ux = np.where(occ, jx / mass, 0.0)
        uy = np.where(occ, jy / mass, 0.0)

    def corr(a, axis):
        f = np.fft.rfft(a, axis=axis)
        return np.fft.irfft(np.sum(f.real**2 + f.imag**2, axis=1 - axis), n=nb_)

    num = corr(uy, 1) + corr(ux, 0)
    den = corr(w, 1) + corr(w, 0)
    half = nb_ // 2 + 1
    with np.errstate(invalid="ignore", divide="ignore"):
        c = num[:half] / den[:half]
    vortex = math.nan
    for r in range(1, half):
        if c[r] <= 0.0:
            vortex = (r - 1 + c[r - 1] / (c[r - 1] - c[r])) * p._b / p._d
            break
    return {
        "transverse_spectrum": norm * p._shell_mean(jt.real**2 + jt.imag**2),
        "longitudinal_spectrum": norm * p._shell_mean(jl.real**2 + jl.imag**2),
        "structure_factor": p._shell_mean(fr.real**2 + fr.imag**2) / p._n,
        "vortex_length": np.float64(vortex),
    }


@pytest.mark.parametrize("box", [4.0, 3.0, 7.3])  # 24, 32, 13 boxes a side (even and odd)
def test_flow_fourier_modes_of_the_stacked_fields_are_the_bits_of_one_field_at_a_time(cooled, box):
    from solver.probes import make_probes

    scene, sim = cooled
    (p,) = make_probes(["flow"], scene, {"flow": {"box": box}})
    out = p.sample(sim, 0, 1.0)
    cnt, mass, jx, jy, _ = p.fields(sim)
    ref = _flow_fourier_reference(p, cnt, mass, jx, jy, float(sim.K0))
    for key, val in ref.items():
        assert np.array_equal(bits(np.asarray(out[key])), bits(np.asarray(val))), key
    # random fields of any scale: test_sample_kernels.py::test_flow_values_are_the_bits_of_the_numpy_code


def test_bond_order_sweep_is_the_pair_list_psi6_bit_for_bit(cooled):
    scene, sim = cooled
    rc = 1.2 * scene.mean_diameter
    x, L = sim.positions, scene.box_length
    for got, ref in zip(nb.bond_order_sweep(x, L, rc), _psi6_reference(x, L, rc)):
        assert np.array_equal(bits(got), bits(ref))
    rng = np.random.default_rng(8)
    for trial in range(40):  # small boxes (2 to 6 cells a side), lattices with exact ties
        n = int(rng.integers(2, 200))
        rc = float(rng.uniform(0.15, 0.45))
        x = rng.random((n, 2))
        if trial % 4 == 0:
            k = math.isqrt(n) + 1
            x = (np.stack(np.meshgrid(np.arange(k), np.arange(k)), -1).reshape(-1, 2)[:n] + 0.5) / k
        for got, ref in zip(nb.bond_order_sweep(x, 1.0, rc), _psi6_reference(x, 1.0, rc)):
            assert np.array_equal(bits(got), bits(ref))


def test_probe_samples_on_a_simulation_equal_those_on_its_copied_arrays(cooled):
    """The probes reading the engine rows give what they give on plain arrays of the same state."""
    from solver.probes import make_probes

    scene, sim = cooled

    class Plain:
        positions = sim.positions
        velocities = sim.velocities
        collision_counts = sim.collision_counts
        t = sim.t
        K0 = sim.K0

        def energy(self):
            return sim.energy()

    names = ["clusters", "rdf", "velocity", "flow", "order"]
    a = make_probes(names, scene)
    b = make_probes(names, scene)
    for pa, pb in zip(a, b):
        ra, rb = pa.sample(sim, 0, 1.0), pb.sample(Plain(), 0, 1.0)
        assert ra.keys() == rb.keys()
        for key in ra:
            assert np.array_equal(bits(np.asarray(ra[key])), bits(np.asarray(rb[key]))), (pa.name, key)


def test_bench_probe_cost_table_first_call_per_sample_per_run_and_demo_run(monkeypatch, tmp_path):
    """``study bench``'s probe-cost pieces on tiny sizes: the machinery, not the numbers."""
    from solver.probes import PROBE_NAMES
    from study.bench import probes as bp
    from study.bench.tables import format_probes

    monkeypatch.setenv("COOLGAS_BENCH_CACHE", str(tmp_path))
    monkeypatch.setattr(bp, "DEMO", {**bp.DEMO, "n_particles": 400, "samples": 6, "tau_max": 5.0})
    monkeypatch.setattr(bp, "SAMPLE_TAU", 2.0)
    logged = []
    rows = bp._sample_rows({"sample_reps": 1}, 500, 1e6, logged.append)
    assert list(tmp_path.glob("cooled_n500_*.npz"))  # the cooled state is cached ...
    again = bp._sample_rows({"sample_reps": 1}, 500, 1e6, logged.append)  # ... and reused
    assert [r["probe"] for r in again] == [r["probe"] for r in rows]
    by = {r["probe"]: r for r in rows}
    assert set(PROBE_NAMES) | {"snapshot (due)"} <= set(by)
    total = by["all probes (snapshot not due)"]["ms_per_sample"]
    assert total == pytest.approx(sum(by[p]["ms_per_sample"] for p in PROBE_NAMES))
    assert by["rdf"]["s_per_paper_run"] == pytest.approx(81 * 1e-3 * by["rdf"]["ms_per_sample"])
    demo = bp._demo_run(0.9, logged.append)
    assert demo["samples"] == 7 and set(demo["per_probe_s"]) == set(bp.DEMO["probes"])
    assert 0.0 < demo["probe_cpu_s"] < demo["run_cpu_s"]
    assert demo["probe_share"] == pytest.approx(demo["probe_cpu_s"] / demo["run_cpu_s"])
    first = bp._first_call_rows(logged.append)
    assert set(first) == {"imports_s", *PROBE_NAMES} and all(v >= 0.0 for v in first.values())
    text = format_probes(
        {
            "loop": [],
            "samples": rows,
            "checks": {
                "n_particles": 500,
                "bare_over_solver_bench": 1.0,
                "bare_over_solver_bench_cpu": 1.0,
                "all_bookkeeping_cost": 0.0,
                "all_bookkeeping_cpu_cost": 0.0,
                "bare_within_3_percent": True,
                "all_bookkeeping_within_15_percent": True,
            },
            "first_call": first,
            "demo_runs": [demo],
        }
    )
    for title in ("first call (ms, once per process)", "s per run of 81 samples", "Runs of jobs/demo.toml"):
        assert title in text


def test_snapshot_wrapping_skips_np_mod_only_where_it_is_the_identity():
    from solver.probes import _wrapped_positions

    L = 2.5
    rng = np.random.default_rng(9)
    inside = rng.uniform(1e-9, L, (50, 2))
    assert np.array_equal(bits(_wrapped_positions(inside, L)), bits(np.mod(inside, L)))
    edge = inside.copy()
    edge[:6, 0] = [0.0, -0.0, L, -1e-300, 3 * L + 0.1, -0.2]
    ref = np.mod(edge, L)
    ref[ref >= L] = 0.0
    assert np.array_equal(bits(_wrapped_positions(edge, L)), bits(ref))


def _psi6_cluster_cases(scene, sim):
    """States for the psi6 sweep with the clusters: a cooled state, dense blobs, a triangular lattice
    whose spacing sits on the cutoff (1.1 d) and within the psi6 cutoff, disks on cell edges and
    coincident disks, and a box of three cells a side."""
    d, L = scene.mean_diameter, scene.box_length
    rng = np.random.default_rng(12)
    blobs = rng.uniform(0, L, (6, 2))[rng.integers(0, 6, 2000)] + rng.normal(scale=2 * d, size=(2000, 2))
    blobs = np.concatenate([blobs, rng.uniform(0, L, (1000, 2))])
    k = 40
    i, j = np.meshgrid(np.arange(k), np.arange(k))
    tri = np.column_stack([(i + 0.5 * (j % 2)).ravel(), (j * math.sqrt(3) / 2).ravel()]) * 1.1 * d
    side = max(1.2 * d, math.sqrt(L * L / 3000))
    w = L / int(L / side)
    edge = rng.uniform(0, L, (3000, 2))
    edge[:600, 0] = w * rng.integers(0, int(L / side), 600)  # on the cell edges of the sweep
    edge[600:900, 1] = w * rng.integers(0, int(L / side), 300)
    edge[900:920] = edge[920:940]  # coincident disks: bonded, not psi6 neighbours
    small = rng.uniform(0, 3.7 * d, (30, 2))  # 3 cells a side
    return [
        (sim.positions, L),
        (nb.wrapped(blobs, L), L),
        (tri, 1.1 * d * k),
        (edge, L),
        (small, 3.7 * d),
    ]


@pytest.mark.parametrize("poly", [False, True])
def test_psi6_sweep_with_clusters_gives_the_bits_of_psi6_and_the_clusters(cooled, poly):
    """One sweep for psi6 and the clusters of one cutoff: psi6 bit for bit that of bond_order_sweep
    (and of the pair list), the cluster sizes those of cluster_sizes and of scipy (as multisets)."""
    scene, sim = cooled
    d = scene.mean_diameter
    rng = np.random.default_rng(13)
    for x, box in _psi6_cluster_cases(scene, sim):
        diam = np.full(x.shape[0], d)
        if poly:
            diam = diam * rng.uniform(0.8, 1.0, diam.size)
        rc = 1.2 * d
        ref = nb.bond_order_sweep(x, box, rc)
        if not poly:  # psi6 does not depend on the diameters: against the pair list once
            for got, want in zip(ref, _psi6_reference(x, box, rc)):
                assert np.array_equal(bits(got), bits(want))
        for S in (0.0, 0.1, 0.2):
            out = nb.psi6_and_cluster_sizes(x, box, rc, diam, S)
            assert out is not None
            for got, want in zip(out[:3], ref):
                assert np.array_equal(bits(got), bits(want))
            sizes = out[3]
            want = nb.cluster_sizes(x, box, diam, [S])[0]
            assert sizes.sum() == x.shape[0] and np.array_equal(np.sort(sizes), np.sort(want))
            assert np.array_equal(np.sort(sizes), np.sort(nb.ckdtree_cluster_sizes(x, box, diam, S)))


def test_psi6_sweep_with_clusters_declines_a_cutoff_beyond_the_psi6_cutoff_or_a_small_box():
    x = np.random.default_rng(14).uniform(0, 20.0, (400, 2))
    d = np.ones(400)
    assert nb.psi6_and_cluster_sizes(x, 20.0, 1.2, d, 0.25) is None  # 1.25 > 1.2
    assert nb.psi6_and_cluster_sizes(x, 20.0, 1.2, d, 0.2) is not None  # 1.2 = the psi6 cutoff
    assert nb.psi6_and_cluster_sizes(x, 3.5, 1.2, d, 0.1) is None  # 2 cells a side
    assert nb.psi6_and_cluster_sizes(x[:0], 20.0, 1.2, d[:1], 0.1) is None
    assert not nb.psi6_sweep_takes_clusters(400, 3.5, 1.2, 1.0, 0.1)
    assert nb.psi6_sweep_takes_clusters(400, 20.0, 1.2, 1.0, 0.1)


def test_root_sizes_in_one_pass_are_the_sizes_of_the_trees():
    """The union-find forests of the sweeps keep the smaller root (parent[i] <= i): one pass gives
    the tree sizes, in the order of the roots, as a find per element would."""
    rng = np.random.default_rng(15)
    for n in (1, 2, 50, 3000):
        parent = np.arange(n)
        for _ in range(int(rng.integers(0, 2 * n))):
            i, j = rng.integers(0, n, 2)
            ri, rj = nb._find(parent, i), nb._find(parent, j)
            if ri != rj:
                parent[max(ri, rj)] = min(ri, rj)
        assert np.all(parent <= np.arange(n))
        roots = np.array([nb._find(parent.copy(), i) for i in range(n)])
        want = np.bincount(roots, minlength=n)
        assert np.array_equal(nb._root_sizes(parent.copy()), want[want > 0])
