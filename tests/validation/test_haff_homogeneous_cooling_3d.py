"""Homogeneous cooling of inelastic hard spheres: Haff's law in 3D and the collision count it implies.

Theory (solver.Scene.tau_of gives the derivation): ``E(tau) = (1 + tau)^-2`` with
``tau = (1 - r^2) omega_0 t / 6`` (D = 3), omega_0 the equilibrium per-particle collision rate at
vbar0; collisions per particle ``2 C / N = (6 / (1 - r^2)) ln(1 + tau)`` (integrating
``omega(t) = omega_0 sqrt(E)`` over Haff's law).

The reference uses the accurate contact value: ``omega_0 = 24 nu g vbar0 / (sqrt(pi) d)`` with
``g = (Z_KLM - 1) / (4 nu)`` (reference/eos3d.py), i.e. ``tau_true = tau_scene g_KLM / g_CS``: the
Scene's Carnahan-Starling g is 0.29 % low at nu = 0.25, which alone would move E(10) by 0.5 %. The
Scene's tau is printed alongside.

r = 0.99, nu = 0.25, no TC model (tc = 0): with TC a fraction ~2 omega tc of the collisions would be
elastic, which is not what Haff's law describes. The box must be smaller than the shear-instability
length (long-wavelength shear modes grow relative to T, see the 2D test): N = 500 spheres give
L = 10.2 d. The measured excess of E over Haff grows with the box; it is printed for N = 1000
(L = 12.8 d) in the long test.

Tolerance (as in 2D): |E/Haff - 1| <= 1.5 %, and 3 se must be below 1.5 % so that the test resolves
it; collisions per particle within 1 %. Haff's law is the leading-order (homogeneous, Maxwellian)
theory, so agreement within a few se is not expected. Measured: at N = 500 (40 seeds, 7.2 million
collisions) E lies +0.1 to +0.4 % above it (1 to 3.7 se), the collision count -0.02 to -0.09 %
(<= 2 se); at N = 1000 (L = 12.8 d, 60 seeds, 2.2e7 collisions, the long test) E is +0.40 +- 0.07 %
above it from tau = 3 to 10, the collision count within +0.05 %. The default test runs 20 of the
N = 500 seeds (3 se = 0.6 % at tau = 10). Known effects of that sign: the non-Maxwellian cooling
state (Sonine a2 = -0.0024 at r = 0.99, D = 3, van Noije & Ernst, Granular Matter 1 (1998) 57, slows
the cooling by 3 |a2| / 16 = 0.05 %) and growing velocity correlations (long-wavelength shear modes,
as in 2D: the excess grows with the box, +0.23 % at L = 10.2 d, +0.40 % at 12.8 d, tau = 10).
"""

import math

import numpy as np
import pytest
from reference.eos3d import contact_value_reference

from solver import Scene, Simulation, contact_value, haff_energy

NU = 0.25
R = 0.99
TAUS = np.array([0.5, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0])


def _haff_run(n, seeds):
    E = np.empty((len(seeds), len(TAUS)))
    C = np.empty_like(E)
    g_ratio = float(contact_value_reference(NU)) / contact_value(NU, 3)
    for s, seed in enumerate(seeds):
        scene = Scene(n, packing_fraction=NU, restitution=R, tc=0.0, seed=seed, dimension=3)
        sim = Simulation(scene)
        sim.equilibrate(100)
        for k, tau in enumerate(TAUS):
            sim.advance_to(scene.t_of(tau / g_ratio))  # the Scene time at which tau_true = tau
            E[s, k] = sim.energy()
            C[s, k] = 2 * sim.collisions / n
    e_mean, e_se = E.mean(0), E.std(0, ddof=1) / math.sqrt(len(seeds))
    c_mean, c_se = C.mean(0), C.std(0, ddof=1) / math.sqrt(len(seeds))
    haff = haff_energy(TAUS)
    haff_scene = haff_energy(TAUS / g_ratio)
    c_theory = 6 / (1 - R**2) * np.log1p(TAUS)
    L = scene.box_length / scene.diameter
    print(f"\n[haff 3d] N={n} (L = {L:.1f} d), {len(seeds)} seeds, {int(C[:, -1].sum() * n / 2)} collisions")
    print("[haff 3d] tau    E/Haff-1   (se)     E/Haff(Scene tau)-1   C/theory-1  (se)")
    for k, tau in enumerate(TAUS):
        print(
            f"[haff 3d] {tau:5.1f}  {e_mean[k] / haff[k] - 1:+.4f}  ({e_se[k] / haff[k]:.4f})  "
            f"{e_mean[k] / haff_scene[k] - 1:+.4f}               {c_mean[k] / c_theory[k] - 1:+.4f}  "
            f"({c_se[k] / c_theory[k]:.4f})"
        )
    return e_mean, e_se, c_mean, haff, c_theory


def test_haff_homogeneous_cooling_3d():
    e_mean, e_se, c_mean, haff, c_theory = _haff_run(500, range(20))
    assert np.all(3 * e_se / haff < 0.015), "too few seeds for the 1.5 % tolerance"
    np.testing.assert_array_less(np.abs(e_mean / haff - 1), 0.015)
    np.testing.assert_array_less(np.abs(c_mean / c_theory - 1), 0.01)


@pytest.mark.long
def test_haff_homogeneous_cooling_3d_box_size():
    """Larger box (N = 1000, L = 12.8 d), more seeds: still Haff within 3 se and 1.5 %."""
    e_mean, e_se, c_mean, haff, c_theory = _haff_run(1000, range(100, 160))
    assert np.all(3 * e_se / haff < 0.01)
    np.testing.assert_array_less(np.abs(e_mean / haff - 1), 0.015)
    np.testing.assert_array_less(np.abs(c_mean / c_theory - 1), 0.01)
