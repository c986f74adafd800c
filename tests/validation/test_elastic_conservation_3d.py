"""Elastic hard spheres conserve energy and momentum and never overlap (Luding 2002, Eq. (1)-(2), r = 1,
with the 3D contact normal).

* default suite: N = 4000 spheres at nu = 0.25, >= 5e5 collisions after equilibration;
* ``--run-long``: N = 1e4, >= 1e7 collisions (the issue's number), and N = 2000 at nu = 0.45 with
  >= 2e6 collisions (dense: many near-simultaneous events).

Asserted after every quarter of the run: relative energy drift |K/K0 - 1| <= 1e-12, momentum drift
|P - P0| <= 1e-12 sum_i m_i |v_i|, no pair overlapping by more than 1e-9 d (periodic cKDTree on
``sim.positions``, independent of the engine's own ``min_gap``).
"""

import numpy as np
import pytest
from validation_support import min_gap_kdtree

from solver import Scene, Simulation, enskog_rate

pytestmark = pytest.mark.usefixtures("engine")  # both 3D event loops (tests/conftest.py)


def _run(n, nu, min_collisions, seed):
    scene = Scene(n, packing_fraction=nu, restitution=1.0, tc=0.0, seed=seed, dimension=3)
    sim = Simulation(scene)
    sim.equilibrate(20)
    K0 = sim.kinetic_energy()
    m = sim.masses
    P0 = (m[:, None] * sim.velocities).sum(axis=0)
    d = scene.diameter
    t_needed = 2 * min_collisions / (n * enskog_rate(nu, scene.vbar0, d, 3))
    worst_gap, worst_dE, worst_dP = np.inf, 0.0, 0.0
    for k in range(1, 5):  # check along the way, not only at the end
        sim.advance_to(1.05 * t_needed * k / 4)
        v = sim.velocities
        worst_gap = min(worst_gap, min_gap_kdtree(sim.positions, sim.diameters, scene.box_length))
        worst_dE = max(worst_dE, abs(sim.kinetic_energy() / K0 - 1.0))
        scale = np.sum(m * np.sqrt(np.einsum("ij,ij->i", v, v)))
        worst_dP = max(worst_dP, float(np.max(np.abs((m[:, None] * v).sum(axis=0) - P0)) / scale))
    assert sim.positions.shape == (n, 3)
    assert sim.collisions >= min_collisions
    print(
        f"\n[elastic 3d] N={n} nu={nu}: {sim.collisions} collisions: max |K/K0-1| = {worst_dE:.2e}, "
        f"max |dP|/sum m|v| = {worst_dP:.2e}, min gap = {worst_gap / d:.2e} d, "
        f"engine min_gap = {sim.min_gap() / d:.2e} d"
    )
    assert worst_dE <= 1e-12
    assert worst_dP <= 1e-12
    assert worst_gap >= -1e-9 * d
    assert sim.min_gap() >= -1e-9 * d


def test_elastic_conservation_3d_energy_momentum_no_overlap():
    _run(4000, 0.25, 500_000, seed=11)


@pytest.mark.long
def test_elastic_conservation_3d_1e7_collisions():
    _run(10_000, 0.25, 10_000_000, seed=12)


@pytest.mark.long
def test_elastic_conservation_3d_dense():
    _run(2000, 0.45, 2_000_000, seed=13)
