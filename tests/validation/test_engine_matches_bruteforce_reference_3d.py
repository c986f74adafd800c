"""The 3D engine against the brute-force O(N^2) reference (tests/validation/reference_ed.py, (N, 3)).

1. Deterministic: from the same state (the engine's, after equilibration) the first 50 collisions
   happen at the same times between the same pairs, and positions / velocities agree to 1e-9 d and
   1e-9 vbar0 (only short: chaos amplifies rounding differences later). Scenes: elastic; inelastic
   r = 0.7 without TC; TC (r = 0.5 with a tc long enough that a fifth of the collisions are made
   elastic); polydisperse spheres with mixed masses; and a box of only 3.3 diameters where most
   collisions are between periodic images.
2. Statistical: N = 64, r = 0.9, tc = 1e-5 s to tau = 4 over 40 seeds; the ensemble means of
   E(tau) of engine and reference agree within 3 combined standard errors at tau = 1, 2, 4
   (``--run-long``: N = 100 to tau = 6, as in 2D).
"""

import math

import numpy as np
import pytest
from validation_support import periodic_diff, reference_from_sim

from solver import Scene, Simulation

pytestmark = pytest.mark.usefixtures("engine")  # both 3D event loops (tests/conftest.py)

N_COLL = 50


def _poly_scene(n, seed):
    rng = np.random.default_rng(2000 + seed)
    d = 1e-3 * rng.uniform(0.7, 1.3, n)
    m = (d / 1e-3) ** 3 * rng.uniform(0.5, 2.0, n)
    return Scene(
        n,
        packing_fraction=0.25,
        restitution=0.7,
        tc=0.0,
        seed=seed,
        diameters=tuple(d),
        masses=tuple(m),
        dimension=3,
    )


def _mono(n, nu, r, tc, seed):
    return Scene(n, packing_fraction=nu, restitution=r, tc=tc, seed=seed, dimension=3)


SCENES = {
    "elastic": lambda: _mono(100, 0.25, 1.0, 0.0, 1),
    "inelastic": lambda: _mono(100, 0.25, 0.7, 0.0, 2),
    # t_E(0) at nu = 0.3 is 0.69 ms: tc = 2e-4 s makes many re-collisions elastic
    "tc": lambda: _mono(100, 0.3, 0.5, 2e-4, 3),
    "poly_mixed_mass": lambda: _poly_scene(100, 4),
    "periodic_images": lambda: _mono(20, 0.3, 0.8, 0.0, 5),
}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_engine_3d_matches_bruteforce_reference_first_collisions(name):
    scene = SCENES[name]()
    sim = Simulation(scene, bookkeeping={"last_collision"})
    sim.equilibrate(20)
    assert sim.positions.shape == (scene.n_particles, 3)
    ref = reference_from_sim(sim, scene)
    assert ref.dimension == 3
    ref.run_collisions(N_COLL + 1)
    times = np.array([t for t, _, _ in ref.log])
    pairs = [(i, j) for _, i, j in ref.log]
    ref = reference_from_sim(sim, scene)  # replay, stopping between collisions
    d, v0, L = scene.mean_diameter, scene.vbar0, scene.box_length
    worst_x = worst_v = 0.0
    for k in range(N_COLL):
        t_mid = 0.5 * (times[k] + times[k + 1])
        sim.advance_to(t_mid)
        ref.advance_to(t_mid)
        assert sim.collisions == ref.collisions == k + 1, f"collision {k + 1}: counts differ"
        dx = np.max(np.abs(periodic_diff(sim.positions, ref.x, L))) / d
        dv = np.max(np.abs(sim.velocities - ref.v)) / v0
        worst_x, worst_v = max(worst_x, dx), max(worst_v, dv)
        assert dx < 1e-9 and dv < 1e-9, f"collision {k + 1}: |dx| = {dx:.2e} d, |dv| = {dv:.2e} vbar0"
    assert sim.kinetic_energy() == pytest.approx(ref.kinetic_energy(), rel=1e-12)
    if scene.restitution < 1:
        assert sim.dissipated_energy == pytest.approx(ref.dissipated, rel=1e-10)
    assert sim.elastic_collisions == ref.elastic_collisions
    if name == "tc":
        assert ref.elastic_collisions >= 5, "the TC model was not exercised"
    # the replay made the same collisions between the same pairs as the first pass
    assert [(i, j) for _, i, j in ref.log] == pairs[:N_COLL]
    print(
        f"\n[bruteforce 3d {name}] {N_COLL} collisions identical: max |dx| = {worst_x:.1e} d, "
        f"max |dv| = {worst_v:.1e} vbar0, TC-elastic in reference: {ref.elastic_collisions}"
    )


def test_engine_3d_periodic_image_pairs_are_exercised():
    """In the 3.3-diameter box most of the first 50 collisions happen across the periodic boundary
    (the raw coordinate difference of the partners exceeds L/2 in some axis)."""
    scene = SCENES["periodic_images"]()
    sim = Simulation(scene)
    sim.equilibrate(20)
    ref = reference_from_sim(sim, scene)
    L = scene.box_length
    through = 0
    for _ in range(N_COLL):
        ref.step()
        _, i, j = ref.log[-1]
        through += bool(np.any(np.abs(ref.x[i] - ref.x[j]) > 0.5 * L))
    assert through >= N_COLL // 4, f"only {through} of {N_COLL} collisions through the boundary"


SEEDS = range(40)


def _energy_ensemble(n, taus):
    E_eng = np.empty((len(SEEDS), len(taus)))
    E_ref = np.empty_like(E_eng)
    for s, seed in enumerate(SEEDS):
        scene = Scene(n, packing_fraction=0.25, restitution=0.9, tc=1e-5, seed=seed, dimension=3)
        sim = Simulation(scene)
        sim.equilibrate(20)
        ref = reference_from_sim(sim, scene)
        K0 = ref.kinetic_energy()
        for k, tau in enumerate(taus):
            t = scene.t_of(tau)
            sim.advance_to(t)
            ref.advance_to(t)
            E_eng[s, k] = sim.energy()
            E_ref[s, k] = ref.kinetic_energy() / K0
    m_e, m_r = E_eng.mean(0), E_ref.mean(0)
    se = np.sqrt(E_eng.var(0, ddof=1) / len(SEEDS) + E_ref.var(0, ddof=1) / len(SEEDS))
    print(f"\n[bruteforce 3d ensemble N={n}] tau  E_engine  E_reference  diff/se")
    for k, tau in enumerate(taus):
        z = (m_e[k] - m_r[k]) / se[k]
        print(f"[bruteforce 3d ensemble N={n}] {tau:4.1f}  {m_e[k]:.5f}   {m_r[k]:.5f}     {z:+.2f}")
    assert np.all(np.abs(m_e - m_r) < 3 * se)
    assert np.all(se / m_r < 0.05), "ensemble too small to be a test"
    assert math.isfinite(float(m_e.sum()))


def test_engine_3d_matches_bruteforce_reference_energy_ensemble():
    _energy_ensemble(64, np.array([1.0, 2.0, 4.0]))


@pytest.mark.long
def test_engine_3d_matches_bruteforce_reference_energy_ensemble_long():
    _energy_ensemble(100, np.array([1.0, 2.0, 4.0, 6.0]))
