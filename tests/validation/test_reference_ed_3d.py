"""Stand-alone checks of the 3D brute-force reference (tests/validation/reference_ed.py with (N, 3)
arrays) and of the hard-sphere equation of state (tests/validation/reference/eos3d.py); no engine needed.
"""

import math

import numpy as np
import pytest
from reference.eos3d import (
    COEFFS_3D,
    KLM_MD_POINT,
    KLM_TERMS,
    collision_rate_reference,
    z_carnahan_starling,
    z_from_collision_rate,
    z_klm,
    z_virial_pade,
)
from reference_ed import BruteForceED


def random_gas_3d(n, nu, seed, d=1e-3, masses=None, diameters=None, speed=0.1):
    """Non-overlapping random spheres (sequential insertion) in a cube, Maxwellian velocities, P = 0."""
    rng = np.random.default_rng(seed)
    dia = np.full(n, d) if diameters is None else np.asarray(diameters, float)
    m = np.ones(n) if masses is None else np.asarray(masses, float)
    L = (np.sum(math.pi * dia**3 / 6) / nu) ** (1 / 3)
    x = np.empty((n, 3))
    k = 0
    while k < n:
        c = rng.random(3) * L
        dr = x[:k] - c
        dr -= L * np.round(dr / L)
        if k == 0 or np.all(np.sqrt((dr**2).sum(1)) > 0.5 * (dia[:k] + dia[k]) * (1 + 1e-9)):
            x[k] = c
            k += 1
    v = rng.normal(scale=speed, size=(n, 3))
    v -= (m[:, None] * v).sum(0) / m.sum()
    return x, v, dia, m, L


def _contact_time(dx, dv, s):
    b, vv, rr = dx @ dv, dv @ dv, dx @ dx
    return (-b - math.sqrt(b * b - vv * (rr - s * s))) / vv


def test_reference_3d_refuses_other_shapes():
    with pytest.raises(ValueError, match="D = 2 or 3"):
        BruteForceED(np.zeros((3, 4)), np.zeros((3, 4)), np.ones(3), np.ones(3), 10.0)
    with pytest.raises(ValueError, match="D = 2 or 3"):
        BruteForceED(np.zeros((3, 3)), np.zeros((3, 2)), np.ones(3), np.ones(3), 10.0)


def test_reference_3d_single_oblique_collision_matches_eq_1_2():
    """Two spheres of masses 1 and 3, diameters 1 and 2 mm, an oblique impact off all axes, r = 0.7:
    contact time from |dx + dv t| = sigma, Eq. (2) impulse along the 3D normal, both tangential
    components of the relative velocity unchanged."""
    d = np.array([1e-3, 2e-3])
    m = np.array([1.0, 3.0])
    L = 0.1
    x = np.array([[0.05, 0.05, 0.05], [0.05 + 1.5e-3 + 1e-4, 0.05 + 4e-4, 0.05 - 3e-4]])
    v = np.array([[0.2, 0.05, -0.03], [-0.1, 0.0, 0.02]])
    ref = BruteForceED(x, v, d, m, L, restitution=0.7)
    assert ref.dimension == 3
    ref.step()
    dx, dv, s = x[0] - x[1], v[0] - v[1], 0.5 * d.sum()
    t = _contact_time(dx, dv, s)
    nvec = (dx + dv * t) / s
    vn = dv @ nvec
    m12 = m[0] * m[1] / m.sum()
    dP = -m12 * 1.7 * vn * nvec
    assert ref.t == pytest.approx(t, rel=1e-12)
    assert ref.collisions == 1 and ref.log == [(ref.t, 0, 1)]
    np.testing.assert_allclose(ref.x[0], x[0] + v[0] * t, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ref.v[0], v[0] + dP / m[0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(ref.v[1], v[1] - dP / m[1], rtol=0, atol=1e-14)
    dv2 = ref.v[0] - ref.v[1]
    assert dv2 @ nvec == pytest.approx(-0.7 * vn, rel=1e-12)
    t1 = np.cross(nvec, [0.0, 0.0, 1.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(nvec, t1)
    for tv in (t1, t2):
        assert dv2 @ tv == pytest.approx(dv @ tv, rel=1e-12, abs=1e-15)
    # dissipated energy: m12 (1 - r^2) vn^2 / 2, and the total kinetic energy drops by exactly that
    assert ref.dissipated == pytest.approx(0.5 * m12 * (1 - 0.49) * vn * vn, rel=1e-12)
    K0 = 0.5 * float(np.sum(m * (v**2).sum(1)))
    assert K0 - ref.kinetic_energy() == pytest.approx(ref.dissipated, rel=1e-10)
    np.testing.assert_allclose(ref.momentum(), (m[:, None] * v).sum(0), rtol=0, atol=1e-15)
    assert ref.virial_sum == pytest.approx(s * np.linalg.norm(dP), rel=1e-12)


def test_reference_3d_collision_through_the_periodic_corner():
    """Two spheres near opposite corners of the cube meet through the corner image (minimum image in
    all three coordinates at once); head-on, equal masses, elastic: they exchange velocities."""
    L = 0.02
    d = np.array([1e-3, 1e-3])
    eps = 1e-3
    x = np.array([[eps, eps, eps], [L - eps, L - eps, L - eps]])
    u = np.array([1.0, 1.0, 1.0]) / math.sqrt(3.0)
    v = np.array([-0.1 * u, 0.1 * u])  # moving apart in the box, towards each other through the corner
    ref = BruteForceED(x, v, d, np.ones(2), L, restitution=1.0)
    ref.step()
    gap0 = 2 * eps * math.sqrt(3.0)  # centre distance through the corner
    t = (gap0 - 1e-3) / 0.2
    assert ref.t == pytest.approx(t, rel=1e-12)
    np.testing.assert_allclose(ref.v, v[::-1], rtol=0, atol=1e-15)
    assert np.all((ref.x >= 0) & (ref.x < L))


def test_reference_3d_elastic_conserves_energy_and_momentum():
    x, v, d, m, L = random_gas_3d(60, 0.3, seed=1)
    ref = BruteForceED(x, v, d, m, L, restitution=1.0)
    K0, P0 = ref.kinetic_energy(), ref.momentum()
    ref.run_collisions(3000)
    scale = float(np.sum(m * np.sqrt((ref.v**2).sum(1))))
    assert abs(ref.kinetic_energy() / K0 - 1) < 1e-12
    assert np.all(np.abs(ref.momentum() - P0) < 1e-13 * scale)
    assert ref.min_gap() > -1e-9 * d.max()
    assert ref.counts.sum() == 2 * ref.collisions


def test_reference_3d_inelastic_mixture_energy_bookkeeping_and_momentum():
    """Mixed masses and diameters, r = 0.8: the K loss equals the per-collision sum of Eq. (1)-(2)."""
    rng = np.random.default_rng(2)
    n = 50
    x, v, d, m, L = random_gas_3d(
        n, 0.25, seed=2, masses=rng.uniform(0.5, 2.0, n), diameters=1e-3 * rng.uniform(0.8, 1.2, n)
    )
    ref = BruteForceED(x, v, d, m, L, restitution=0.8, tc=0.0)
    K0, P0 = ref.kinetic_energy(), ref.momentum()
    ref.run_collisions(600)
    scale = float(np.sum(m * np.sqrt((v**2).sum(1))))
    assert np.all(np.abs(ref.momentum() - P0) < 1e-13 * scale)
    assert K0 - ref.kinetic_energy() == pytest.approx(ref.dissipated, rel=1e-10)
    assert ref.kinetic_energy() < 0.9 * K0
    assert ref.min_gap() > -1e-9 * d.max()


def test_reference_3d_tc_model_makes_quick_recollisions_elastic():
    x, v, d, m, L = random_gas_3d(50, 0.3, seed=3)
    ref = BruteForceED(x, v, d, m, L, restitution=0.5, tc=1e9)  # every second collision of a particle
    ref.run_collisions(200)
    first = np.zeros(len(x), bool)
    n_inel = 0
    for _, i, j in ref.log:
        n_inel += (not first[i]) and (not first[j])
        first[i] = first[j] = True
    assert ref.elastic_collisions == ref.collisions - n_inel
    assert 0 < n_inel < ref.collisions


def test_reference_3d_collision_rate_is_enskog():
    """The reference's own collision rate in an elastic gas at nu = 0.05 (100 spheres, 12 seeds, 9600
    collisions) against omega = 24 nu g vbar / (sqrt(pi) d) with the KLM contact value: an independent
    check of the 3D kinetics and of the rate formula used to get Z from the engine's rate."""
    n, nu = 100, 0.05
    rates, preds = [], []
    for seed in range(12):
        x, v, d, m, L = random_gas_3d(n, nu, seed=10 + seed)
        ref = BruteForceED(x, v, d, m, L)
        ref.run_collisions(200)  # relax the insertion state
        c0, t0 = ref.collisions, ref.t
        ref.run_collisions(800)
        rates.append(2 * (ref.collisions - c0) / (n * (ref.t - t0)))
        T = 2 * ref.kinetic_energy() / (3 * (n - 1))  # zero total momentum: 3(N - 1) degrees of freedom
        preds.append(float(collision_rate_reference(nu, math.sqrt(T), 1e-3)))
    ratio = np.array(rates) / np.array(preds)
    se = ratio.std(ddof=1) / math.sqrt(len(ratio))
    print(f"\n[reference 3d] rate / Enskog(KLM g) = {ratio.mean():.4f} +- {se:.4f}")
    # 9600 collisions: ~1 % statistical error; the test is against gross errors (factors sqrt(2), pi).
    # With 6 seeds (~1.5 %) the estimated se itself scattered past 0.02 on another host, whose
    # trajectories differ in the last bits (docs/performance-notes.md, session 15)
    assert abs(ratio.mean() - 1) < max(4 * se, 0.03)
    assert se < 0.02


# ---- the equation of state ------------------------------------------------------------------------
def test_klm_reproduces_its_md_point():
    rho, z, sd = KLM_MD_POINT
    nu = math.pi / 6 * rho
    assert abs(float(z_klm(nu)) - z) < 3 * sd


def test_klm_taylor_series_reproduces_b2_to_b6():
    """Expand Z_KLM(nu) with x = nu/(1 - nu) = sum_k nu^k: the coefficients of nu^1..nu^5 must be
    the virial coefficients B2..B6 of Clisby & McCoy (D = 3), to which the fit was constrained."""
    order = 6
    xser = np.array([0.0] + [1.0] * (order - 1))  # x = nu + nu^2 + ... (truncated)
    total = np.zeros(order)
    total[0] = 1.0
    power = np.zeros(order)
    power[0] = 1.0
    powers = {0: power}
    for k in range(1, 23):
        powers[k] = np.convolve(powers[k - 1], xser)[:order]
    for k, c in KLM_TERMS:
        total += c * powers[k]
    np.testing.assert_allclose(total[:6], COEFFS_3D[:6], rtol=2e-5)


@pytest.mark.parametrize("nu", [0.05, 0.1, 0.2, 0.3])
def test_klm_agrees_with_pade_virial_at_moderate_density(nu):
    assert float(z_virial_pade(nu)) == pytest.approx(float(z_klm(nu)), rel=1e-5)


@pytest.mark.parametrize("nu", [0.1, 0.2, 0.3, 0.4, 0.5])
def test_carnahan_starling_within_a_few_tenths_of_a_percent(nu):
    assert abs(float(z_carnahan_starling(nu)) / float(z_klm(nu)) - 1) < 0.003


def test_z_from_rate_inverts_the_rate():
    for nu in (0.1, 0.3, 0.5):
        rate = float(collision_rate_reference(nu, 0.3, 1e-3))
        assert z_from_collision_rate(rate, 0.3, 1e-3) == pytest.approx(float(z_klm(nu)), rel=1e-13)


def test_eos_refuses_out_of_range():
    with pytest.raises(ValueError, match="nu"):
        z_klm(0.6)
