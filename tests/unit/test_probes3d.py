"""The probes in three dimensions (solver/probes3d.py, solver/neighbours3d.py) on synthetic states:
random gas, fcc and hcp crystals, a shear flow, velocity distributions with known moments."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from solver import neighbours3d as nb3
from solver.probes import _PROBE_CLASSES, PairCorrelationProbe, make_probes, sonine_a2_theory
from solver.probes3d import check_dimension, forms_3d, sonine_moments
from solver.scene import Scene


def _scene3(n=2000, nu=0.25, **kw):
    return Scene(n_particles=n, packing_fraction=nu, dimension=3, **kw)


def _sim(scene, x, v, K0=None, counts=None, t=1.0):
    m = scene.mass_array()
    K = 0.5 * float(np.sum(m[:, None] * v * v))
    K0 = K if K0 is None else K0
    return SimpleNamespace(
        positions=x,
        velocities=v,
        K0=K0,
        energy=lambda: K / K0,
        collision_counts=np.zeros(len(x), dtype=np.int64) if counts is None else counts,
        t=t,
        collisions=0,
        elastic_collisions=0,
    )


def _fcc(cells, a):
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    g = np.array([[i, j, k] for k in range(cells) for j in range(cells) for i in range(cells)], float)
    return ((g[:, None, :] + base[None]).reshape(-1, 3)) * a


def _fcc_scene(cells, nu):
    """A 3D scene of 4 cells^3 spheres and an fcc lattice filling its box; nearest neighbours at
    (0.74048 / nu)^(1/3) d."""
    sc = _scene3(4 * cells**3, nu)
    return sc, _fcc(cells, sc.box_length / cells)


def _hcp(nx, ny, nz, d):
    """hcp with nearest-neighbour distance d in an orthorhombic periodic box (nx, 2 ny, 2 nz cells)."""
    pts = []
    c = d * math.sqrt(8.0 / 3.0)
    for k in range(2 * nz):
        layer = k % 2
        for j in range(2 * ny):
            for i in range(nx):
                x = (i + 0.5 * (j % 2) + (0.5 if layer else 0.0)) * d
                y = (j + (1.0 / 3.0 if layer else 0.0)) * d * math.sqrt(3.0) / 2.0
                pts.append((x, y, k * c / 2.0))
    box = np.array([nx * d, 2 * ny * d * math.sqrt(3.0) / 2.0, nz * c])
    return np.array(pts), box


# ---- kernels ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n, L, rmax", [(40, 6.0, 2.9), (3000, 12.0, 5.0), (3000, 12.0, 1.1)])
def test_pair_counts3_match_ckdtree(n, L, rmax):
    x = np.random.default_rng(n).random((n, 3)) * L
    edges = np.linspace(0.3, rmax, 37)
    assert np.array_equal(nb3.pair_counts3(x, L, edges), nb3.ckdtree_pair_counts3(x, L, edges))


@pytest.mark.parametrize("n, rcut", [(300, 1.5), (30, 2.5)])
def test_sorted_pairs3_is_every_pair_within_the_cutoff(n, rcut):
    L = 10.0 if n > 100 else 5.2
    x = np.random.default_rng(3).random((n, 3)) * L
    order, a, b, dx, dy, dz = nb3.sorted_pairs3(x, L, rcut)
    got = {(min(p, q), max(p, q)) for p, q in zip(order[a], order[b], strict=True)}
    d = x[None] - x[:, None]
    d -= L * np.rint(d / L)
    r2 = (d**2).sum(-1)
    want = {(i, j) for i in range(n) for j in range(i + 1, n) if r2[i, j] <= rcut * rcut}
    assert got == want and len(got) == len(a)
    # the displacements are the minimum images from order[a] to order[b]
    assert np.allclose(np.stack([dx, dy, dz], 1), d[order[a], order[b]], atol=1e-12)


def _reference_clusters(x, L, diam, S):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    d = x[None] - x[:, None]
    d -= L * np.round(d / L)
    cut = (1.0 + S) * 0.5 * (diam[:, None] + diam[None, :])
    i, j = np.nonzero(np.triu((d**2).sum(-1) < cut * cut, 1))
    g = coo_matrix((np.ones(i.size), (i, j)), shape=(len(x), len(x)))
    return np.sort(np.bincount(connected_components(g, directed=False)[1]))


@pytest.mark.parametrize("poly", [False, True])
def test_cluster_sizes3_match_connected_components(poly):
    rng = np.random.default_rng(5)
    n, L = 800, 9.0
    x = rng.random((n, 3)) * L
    diam = rng.uniform(0.7, 1.3, n) if poly else np.ones(n)
    S = [0.1, 0.3]
    got = nb3.cluster_sizes3(x, L, diam, S)
    for s, sizes in zip(S, got, strict=True):
        assert np.array_equal(np.sort(sizes), _reference_clusters(x, L, diam, s))
    assert got[1].size < got[0].size  # a larger cutoff joins clusters


def test_q6_of_random_bonds_matches_scipy_spherical_harmonics():
    from scipy.special import sph_harm_y

    rng = np.random.default_rng(7)
    bonds = rng.normal(size=(9, 3))
    x = np.vstack([[5.0, 5.0, 5.0], 5.0 + 0.3 * bonds / np.linalg.norm(bonds, axis=1)[:, None] * 3])
    L = 20.0
    pairs = nb3.sorted_pairs3(x, L, 1.0)
    re, im, nnb = nb3.q6_vectors(*pairs, 1.0)
    assert nnb[0] == 9
    u = bonds / np.linalg.norm(bonds, axis=1)[:, None]
    theta, phi = np.arccos(u[:, 2]), np.arctan2(u[:, 1], u[:, 0])
    for m in range(7):
        y = sph_harm_y(6, m, theta, phi).mean()
        assert re[0, m] == pytest.approx(y.real, abs=1e-12)
        assert im[0, m] == pytest.approx(y.imag, abs=1e-12)
    q_all = np.array([sph_harm_y(6, m, theta, phi).mean() for m in range(-6, 7)])
    assert nb3.q6_local(re, im)[0] == pytest.approx(math.sqrt(4 * math.pi / 13 * np.sum(np.abs(q_all) ** 2)))


def test_q6_of_fcc_and_hcp_are_the_steinhardt_values():
    # Steinhardt, Nelson & Ronchetti (1983), Table I: fcc 0.57452, hcp 0.48476 (12 nearest neighbours)
    d = 1.0
    x = _fcc(4, d * math.sqrt(2.0))
    L = 4 * math.sqrt(2.0)
    pairs = nb3.sorted_pairs3(x, L, 1.2)
    re, im, nnb = nb3.q6_vectors(*pairs, 1.2)
    assert np.all(nnb == 12)
    assert np.allclose(nb3.q6_local(re, im), 0.57452, atol=5e-5)
    assert np.all(nb3.q6_bonds(*pairs, 1.2, re, im, 0.7) == 12)
    xh, box = _hcp(6, 3, 3, d)
    # embed the hcp block in a larger cubic box and look at interior particles only
    Lc = float(box.max()) + 6.0
    pairs = nb3.sorted_pairs3(xh + 1.0, Lc, 1.2)
    re, im, nnb = nb3.q6_vectors(*pairs, 1.2)
    q = nb3.q6_local(re, im)
    inner = nnb == 12
    assert inner.sum() > 20
    assert np.allclose(q[inner], 0.48476, atol=5e-5)


# ---- probes ----------------------------------------------------------------------------------------------
def test_make_probes_dispatches_on_the_dimension_and_2d_is_untouched():
    forms = forms_3d(_PROBE_CLASSES)
    names = list(forms)
    p2 = make_probes(names, Scene(n_particles=400))
    assert [type(p) for p in p2] == [_PROBE_CLASSES[n] for n in names]
    p3 = make_probes(names, _scene3(2000))
    assert [type(p) for p in p3] == [forms[n] for n in names]
    # the 3D forms are the 2D classes where nothing depends on the dimension, subclasses elsewhere
    for n in names:
        assert issubclass(forms[n], _PROBE_CLASSES[n])
        assert (forms[n] is _PROBE_CLASSES[n]) == (n in ("energy", "collision_counts"))


def test_make_probes_refuses_a_3d_scene_for_a_probe_without_a_3d_form(monkeypatch):
    import solver.probes3d as p3

    monkeypatch.delitem(p3.forms_3d(_PROBE_CLASSES), "flow")
    with pytest.raises(ValueError, match=r"probe 'flow' has no form in dimension 3"):
        make_probes(["energy", "flow"], _scene3(2000))
    assert [p.name for p in make_probes(["energy", "flow"], Scene(n_particles=400))] == ["energy", "flow"]


def test_a_probe_without_a_3d_form_is_refused_by_name():
    scene = _scene3(400)
    with pytest.raises(ValueError, match=r"probe 'rdf' has no form in dimension 3"):
        check_dimension(["energy", "rdf"], scene, available={"energy": None})
    assert check_dimension(["energy"], Scene(n_particles=400), available={}) == 2
    with pytest.raises(ValueError, match="leave it out"):
        check_dimension(["order"], scene, available={})


def test_rdf3_of_an_ideal_gas_is_one_and_fcc_has_its_shells():
    scene = _scene3(4000, 0.2)
    (p,) = make_probes(["rdf"], scene, {"rdf": {"r_min": 0.0, "r_max": 4.0, "dr": 0.25}})
    L = scene.box_length
    g = np.mean([p.pair_correlation(np.random.default_rng(s).random((4000, 3)) * L) for s in range(3)], 0)
    # the shell normalisation 4 pi r^2 dr n: g = 1 within the counting noise (the 2D form would not be)
    n_pairs = p._ideal * 3
    assert np.all(np.abs(g - 1.0) < 5.0 / np.sqrt(n_pairs))
    p2 = PairCorrelationProbe(scene, p.options)
    assert not np.allclose(p2._ideal, p._ideal)
    # fcc: pairs only at sqrt(n) a (a the nearest-neighbour distance)
    sc, x = _fcc_scene(10, 0.45)
    a = sc.box_length / 10 / math.sqrt(2.0) / sc.mean_diameter
    assert a == pytest.approx((math.pi / (3 * math.sqrt(2.0)) / 0.45) ** (1 / 3))
    (pf,) = make_probes(["rdf"], sc, {"rdf": {"r_min": 0.5, "r_max": 3.0, "dr": 0.02}})
    g = pf.pair_correlation(x)
    centres = pf.coords()["separation"][0]
    filled = centres[g > 0]
    shells = a * np.sqrt(np.arange(1.0, 9.0))  # fcc: r^2 = n a^2 for every n >= 1
    assert np.all(np.min(np.abs(filled[:, None] - shells[None]), axis=1) < 0.02)
    # 12 nearest neighbours: the first shell holds N * 12 / 2 pairs
    first = np.abs(centres - a) < 0.02
    assert np.sum(g[first] * pf._ideal[first]) == pytest.approx(len(x) * 6)


def test_clusters3_probe_sees_an_fcc_crystal_as_one_cluster():
    sc, x = _fcc_scene(5, 0.45)  # nearest neighbours at 1.18 d
    (p,) = make_probes(["clusters"], sc, {"clusters": {"S": [0.25, 0.1]}})
    sizes = p.cluster_sizes_all(x)
    assert sizes[0].tolist() == [len(x)]  # 1.18 d < 1.25 d: bonded
    assert np.all(sizes[1] == 1)  # 1.18 d > 1.1 d: free


def test_velocity3_sonine_coefficients_of_a_monokinetic_gas():
    # |w| the same for all: c^2 = 3/2, <c^4> = 9/4 -> a2 = 9/4 / (15/4) - 1 = -2/5,
    # <c^6> = 27/8 -> a3 = 1 + 3 a2 - 27/105
    scene = _scene3(2000)
    rng = np.random.default_rng(2)
    u = rng.normal(size=(1000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    v = np.vstack([u, -u]) * 0.3
    (p,) = make_probes(["velocity"], scene)
    out = p.sample(_sim(scene, rng.random((2000, 3)), v), 0, 0.0)
    assert out["sonine_a2"] == pytest.approx(-0.4, abs=1e-12)
    assert out["sonine_a3"] == pytest.approx(1.0 - 1.2 - 27.0 / 105.0, abs=1e-12)
    assert p.reduced_speed_squared(v) == pytest.approx(np.full(2000, 1.5))
    assert np.sum(out["velocity_distribution"]) * p.options["dc"] == pytest.approx(1.0)


def test_velocity3_of_a_maxwellian_has_small_a2_and_the_3d_speed_distribution():
    n = 200_000
    scene = _scene3(n)
    rng = np.random.default_rng(4)
    v = rng.normal(size=(n, 3))
    (p,) = make_probes(["velocity"], scene)
    out = p.sample(_sim(scene, np.zeros((n, 3)), v), 0, 0.0)
    # standard error of a2 for a Maxwellian: sqrt(Var(c^4))/(15/4)/sqrt(N) ~ 2.2/sqrt(N)
    assert abs(out["sonine_a2"]) < 5 * 2.2 / math.sqrt(n)
    c = p.coords()["reduced_speed"][0]
    maxwell = 4.0 / math.sqrt(math.pi) * c * c * np.exp(-c * c)
    assert np.max(np.abs(out["velocity_distribution"] - maxwell)) < 0.02
    # the 2D normalisation <c^4>/2 - 1 of the same c^2 (mean 1 there) would read a2 = 5/6 - 1
    x = p.reduced_speed_squared(v) / 1.5
    assert np.mean(x * x) / 2 - 1 == pytest.approx(-1.0 / 6.0, abs=0.01)


def test_sonine_moments_and_the_3d_a2_theory():
    assert sonine_moments(2) == (2.0, 6.0)
    assert sonine_moments(3) == (15.0 / 4.0, 105.0 / 8.0)
    # van Noije & Ernst (1998): 3D a2 = 16 (1 - r)(1 - 2 r^2) / (81 - 17 r + 30 r^2 (1 - r))
    for r in (0.9, 0.8, 0.6):
        want = 16 * (1 - r) * (1 - 2 * r * r) / (81 - 17 * r + 30 * r * r * (1 - r))
        assert sonine_a2_theory(r, 3) == pytest.approx(want)
    # the 2D form of the project is the same expression at d = 2: 57 - 25 r + 30 r^2 (1 - r)
    assert sonine_a2_theory(0.9, 2) == pytest.approx(16 * 0.1 * (1 - 1.62) / (57 - 22.5 + 30 * 0.81 * 0.1))
    assert sonine_a2_theory(1.0 / math.sqrt(2.0), 3) == pytest.approx(0.0, abs=1e-15)


def test_flow3_of_a_shear_wave_is_transverse_and_a_gas_is_at_equipartition():
    n = 20000
    scene = _scene3(n, 0.2)
    L = scene.box_length
    rng = np.random.default_rng(6)
    x = rng.random((n, 3)) * L
    (p,) = make_probes(["flow"], scene, {"flow": {"box": 2.0, "taus": [0.0]}})
    # pure shear: v_x = U sin(2 pi z / L), no thermal motion
    v = np.zeros((n, 3))
    v[:, 0] = np.sin(2 * math.pi * x[:, 2] / L)
    out = p.sample(_sim(scene, x, v), 0, 0.0)
    assert out["flow_energy"] > 0.9
    assert out["transverse_spectrum"][0] > 100 * out["longitudinal_spectrum"][0]
    assert np.argmax(out["transverse_spectrum"]) == 0
    # a sound wave: v_z = U sin(2 pi z / L) is longitudinal
    v2 = np.zeros((n, 3))
    v2[:, 2] = v[:, 0]
    out2 = p.sample(_sim(scene, x, v2), 1, 1.0)
    assert out2["longitudinal_spectrum"][0] > 100 * out2["transverse_spectrum"][0]
    # molecular chaos: flow energy ~ 0, spectra at 2E/3 and E/3, S(k) ~ 1
    vg = rng.normal(size=(n, 3))
    out3 = p.sample(_sim(scene, x, vg), 2, 2.0)
    assert abs(out3["flow_energy"]) < 0.02
    modes = p.extra()["wavenumber_modes"][1]
    assert modes.sum() > 1000  # each mode is an exponential variable: the mean over modes is good to ~3 %

    def mean(s):
        return float(np.sum(s * modes) / modes.sum())

    assert mean(out3["transverse_spectrum"]) == pytest.approx(2.0 / 3.0, rel=0.1)
    assert mean(out3["longitudinal_spectrum"]) == pytest.approx(1.0 / 3.0, rel=0.1)
    assert mean(out3["structure_factor"]) == pytest.approx(1.0, rel=0.1)
    ext = p.extra()
    nb = p.boxes_per_side
    assert ext["flow_snapshot_uz"][0] == ("flow_snapshot", "box_z", "box_y", "box_x")
    assert ext["flow_snapshot_count"][1].shape == (1, nb, nb, nb)
    assert int(ext["flow_snapshot_count"][1][0].sum()) == n


def test_flow3_vortex_length_of_a_shear_wave_is_a_quarter_wavelength():
    n = 20000
    scene = _scene3(n, 0.2)
    L = scene.box_length
    x = np.random.default_rng(8).random((n, 3)) * L
    v = np.zeros((n, 3))
    k = 2 * math.pi / L
    # u_y = cos(k x) cos(k z): its correlations along x and along z are cos(k s)/4 (the other four of
    # the six transverse correlations vanish), so the first zero is at s = L/4
    v[:, 1] = np.cos(k * x[:, 0]) * np.cos(k * x[:, 2])
    (p,) = make_probes(["flow"], scene, {"flow": {"taus": []}})
    out = p.sample(_sim(scene, x, v), 0, 0.0)
    assert out["vortex_length"] * scene.mean_diameter == pytest.approx(L / 4, rel=0.15)
    # a shear wave u_y = cos(k x) is constant along z: the mean transverse correlation stays >= 0
    v[:, 1] = np.cos(k * x[:, 0])
    assert math.isnan(p.sample(_sim(scene, x, v), 1, 1.0)["vortex_length"])


def test_order3_probe_on_fcc_and_gas():
    sc, x = _fcc_scene(5, 0.45)  # shells at 1.18 d and 1.67 d
    (p,) = make_probes(
        ["order"], sc, {"order": {"cutoff": 1.4, "threshold": 0.7, "min_neighbours": 7, "taus": [0.0]}}
    )
    sim = _sim(sc, x, np.ones((len(x), 3)))
    out = p.sample(sim, 0, 0.0)
    assert out["q6_mean"] == pytest.approx(0.57452, abs=1e-4)
    assert out["q6_global"] == pytest.approx(0.57452, abs=1e-4)  # one crystal: global = local
    assert out["crystalline_fraction"] == 1.0
    ext = p.extra()
    assert np.all(ext["q6_snapshot_bonds"][1][0] == 12)
    gas = np.random.default_rng(9).random((len(x), 3)) * sc.box_length
    out = p.sample(_sim(sc, gas, np.ones((len(x), 3))), 1, 1.0)
    assert out["crystalline_fraction"] < 0.02
    assert out["q6_global"] < 0.1
    with pytest.raises(ValueError, match="dimension 3"):
        p.psi6(x)


def test_snapshot3_keeps_z_and_round_trips_its_state():
    scene = _scene3(500)
    (p,) = make_probes(["snapshot"], scene, {"snapshot": {"taus": [1.0]}})
    x = np.random.default_rng(1).random((500, 3)) * scene.box_length
    p.sample(_sim(scene, x, np.ones((500, 3)), t=0.5), 0, 0.5)
    state = p.get_state()
    (q,) = make_probes(["snapshot"], scene, {"snapshot": {"taus": [1.0]}})
    q.set_state(state)
    q.sample(_sim(scene, x, np.ones((500, 3)), t=1.0), 1, 1.0)
    ext = q.extra()
    assert np.allclose(ext["snapshot_z"][1][0], x[:, 2].astype(np.float32))
    assert ext["snapshot_z"][0] == ("snapshot", "particle")
