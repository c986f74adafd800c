"""The 3D (hard-sphere) engine: Eq. (1)-(2) with a 3D normal against analytic two-sphere collisions,
periodic images through every face, edge and corner, conservation, initial states, checkpoints,
set_state, the TC model and collapse detection (the long validation lives in tests/validation)."""

import itertools
import math

import numpy as np
import pytest

from solver import InelasticCollapseError, Scene, Simulation
from solver import engine as E
from solver.scene import MAX_PACKING_FRACTION_3D
from solver.simulation import RSA_LIMIT_3D

pytestmark = pytest.mark.usefixtures("engine")  # both 3D event loops (tests/conftest.py)


def _two_spheres(m1, m2, d1, d2, r, nu=0.002, cell_factor=1.0):
    scene = Scene(
        n_particles=2,
        packing_fraction=nu,
        restitution=r,
        tc=0.0,
        diameters=(d1, d2),
        masses=(m1, m2),
        dimension=3,
    )
    return Simulation(scene, cell_factor=cell_factor)


def _analytic(x1, x2, v1, v2, m1, m2, sig, r, L):
    """Contact time and velocities after it, from the quadratic |dx + dv t| = sig and Eq. (1)-(2)."""
    dx = x1 - x2
    dx -= L * np.round(dx / L)
    dv = v1 - v2
    b = dx @ dv
    a = dv @ dv
    c = dx @ dx - sig * sig
    t = (-b - math.sqrt(b * b - a * c)) / a
    xc = dx + dv * t
    n = xc / np.linalg.norm(xc)  # from 2 to 1
    vn = dv @ n
    m12 = m1 * m2 / (m1 + m2)
    dP = -m12 * (1 + r) * vn * n
    return t, v1 + dP / m1, v2 - dP / m2, 0.5 * m12 * (1 - r * r) * vn * vn


@pytest.mark.parametrize(
    "m1,m2,d1,d2,r,offset",
    [
        (1.0, 1.0, 1e-3, 1e-3, 1.0, (0.0, 0.0)),  # nearly head-on
        (1.0, 1.0, 1e-3, 1e-3, 0.5, (0.3, 0.4)),  # oblique
        (1.0, 3.0, 1e-3, 2e-3, 0.7, (0.2, -0.5)),  # mixed masses and diameters
        (5.0, 0.2, 3e-3, 1e-3, 0.0, (-0.6, 0.1)),
    ],
)
def test_two_sphere_collision_follows_eq_1_2_in_3d(m1, m2, d1, d2, r, offset):
    """Luding 2002 Eq. (1)-(2) with the 3D contact normal: contact time, velocities, momentum and the
    energy lost, against the analytic result."""
    sim = _two_spheres(m1, m2, d1, d2, r)
    L = sim.L
    sig = 0.5 * (d1 + d2)
    x1 = np.array([0.5, 0.5, 0.5]) * L
    x2 = x1 + np.array([3.0, offset[0], offset[1]]) * sig  # impact parameter in y and z
    v1 = np.array([0.02, 0.01, -0.03])
    v2 = np.array([-1.0, 0.05, 0.02])
    sim.set_state([x1, x2], [v1, v2])
    sim.K0 = sim.kinetic_energy()
    t, v1a, v2a, dK = _analytic(x1, x2, v1, v2, m1, m2, sig, r, L)
    sim.advance_to(t * (1 + 1e-9))
    assert sim.collisions == 1
    np.testing.assert_allclose(sim.velocities[0], v1a, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(sim.velocities[1], v2a, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(sim.momentum(), m1 * v1 + m2 * v2, rtol=0, atol=1e-13)
    assert sim.dissipated_energy == pytest.approx(dK, rel=1e-10, abs=1e-18)
    assert sim.K0 - sim.kinetic_energy() == pytest.approx(dK, rel=1e-8, abs=1e-14)
    # at the collision the spheres touched: back-propagate to time t
    dx = (sim.positions[0] - v1a * (sim.t - t)) - (sim.positions[1] - v2a * (sim.t - t))
    dx -= L * np.round(dx / L)
    assert np.linalg.norm(dx) == pytest.approx(sig, rel=1e-9)


DIRECTIONS = [o for o in itertools.product((-1, 0, 1), repeat=3) if o != (0, 0, 0)]


@pytest.mark.parametrize("cell_factor", [1.0, 4.0, None])  # 10, 2 and 1 cells a side
@pytest.mark.parametrize("direction", DIRECTIONS)
def test_collision_through_every_face_edge_and_corner(direction, cell_factor):
    """Sphere 1 sits at a face, edge or corner of the box; sphere 2 approaches it through the periodic
    boundary along ``direction`` (and off-axis a little): the collision happens with the image,
    at the analytic time and with the analytic velocities, for boxes of 10, 2 and 1 cells a side."""
    sim = _two_spheres(1.0, 2.0, 1e-3, 1.4e-3, 0.8, cell_factor=cell_factor)
    L = sim.L
    sig = 1.2e-3
    o = np.array(direction, dtype=float)
    u = o / np.linalg.norm(o)
    x1 = np.where(o > 0, L - 0.3 * sig, np.where(o < 0, 0.3 * sig, 0.5 * L))
    x2 = (x1 + u * 2.5 * sig + np.array([0.07, -0.05, 0.03]) * sig) % L  # across the boundary
    v1 = np.array([0.01, -0.02, 0.015])
    v2 = -0.9 * u
    sim.set_state([x1, x2], [v1, v2])
    t, v1a, v2a, _ = _analytic(x1, x2, v1, v2, 1.0, 2.0, sig, 0.8, L)
    sim.advance_to(0.999 * t)
    assert sim.collisions == 0
    sim.advance_to(t * (1 + 1e-9))
    assert sim.collisions == 1
    np.testing.assert_allclose(sim.velocities, [v1a, v2a], rtol=1e-9, atol=1e-12)
    pos = sim.positions
    assert pos.shape == (2, 3) and np.all((pos >= 0) & (pos < L))


def test_head_on_equal_spheres_exchange_velocities():
    sim = _two_spheres(1.0, 1.0, 1e-3, 1e-3, 1.0)
    L = sim.L
    u = np.array([1.0, 2.0, -2.0]) / 3.0  # the line of centres, off every axis
    x1 = np.full(3, 0.5 * L)
    sim.set_state([x1, x1 + 4e-3 * u], [0.3 * u, -0.5 * u])
    sim.advance_to(4e-3)
    assert sim.collisions == 1
    np.testing.assert_allclose(sim.velocities, [-0.5 * u, 0.3 * u], rtol=1e-12, atol=1e-15)
    # contact after (4 - 1) mm / 0.8 m/s
    np.testing.assert_allclose(sim.positions[0], x1 + 0.3 * u * 3.75e-3 - 0.5 * u * 0.25e-3, rtol=1e-12)


@pytest.mark.parametrize(
    "n,nu,cf", [(2, 0.05, None), (3, 0.08, None), (8, 0.2, None), (40, 0.4, None), (60, 0.3, 1.0)]
)
def test_tiny_boxes_of_one_or_two_cells_conserve_and_do_not_overlap(n, nu, cf):
    sim = Simulation(
        Scene(n_particles=n, packing_fraction=nu, restitution=1.0, tc=0.0, seed=4, dimension=3),
        cell_factor=cf,
    )
    assert sim.nc <= 3 if cf is None else True
    K0 = sim.kinetic_energy()
    p0 = sim.momentum()
    sim.advance_collisions(5000 if n > 2 else 50)
    assert sim.collisions > 0
    assert sim.kinetic_energy() == pytest.approx(K0, rel=1e-12)
    np.testing.assert_allclose(sim.momentum(), p0, atol=1e-13)
    assert sim.min_gap() > -1e-9 * sim.scene.diameter


def test_elastic_run_conserves_energy_and_momentum_and_keeps_spheres_apart():
    scene = Scene(n_particles=3000, packing_fraction=0.3, restitution=1.0, tc=0.0, seed=3, dimension=3)
    sim = Simulation(scene, cell_factor=1.0)
    K0, p0 = sim.kinetic_energy(), sim.momentum()
    assert sim.advance_collisions(300_000) == 300_000
    assert sim.kinetic_energy() == pytest.approx(K0, rel=1e-12)
    scale = float(np.sum(sim.masses * np.linalg.norm(sim.velocities, axis=1)))
    assert np.max(np.abs(sim.momentum() - p0)) < 1e-13 * scale
    assert sim.min_gap() > -1e-10 * scene.diameter
    assert sim.dissipated_energy == 0.0
    assert sim.collision_counts.sum() == 2 * sim.collisions


def test_mixture_conserves_and_keeps_large_and_small_spheres_apart():
    rng = np.random.default_rng(5)
    n = 1500
    d = np.where(rng.random(n) < 0.3, 2e-3, 1e-3)
    m = (d / 1e-3) ** 3
    scene = Scene(
        n, packing_fraction=0.25, restitution=1.0, tc=0.0, diameters=tuple(d), masses=tuple(m), dimension=3
    )
    sim = Simulation(scene)
    np.testing.assert_array_equal(sim.diameters, d)
    np.testing.assert_array_equal(sim.masses, m)
    K0, p0 = sim.kinetic_energy(), sim.momentum()
    sim.advance_collisions(100_000)
    assert sim.kinetic_energy() == pytest.approx(K0, rel=1e-12)
    np.testing.assert_allclose(sim.momentum(), p0, atol=1e-12)
    assert sim.min_gap() > -1e-10 * 1e-3


def test_initial_state_has_zero_momentum_and_the_3d_vbar0():
    scene = Scene(n_particles=800, packing_fraction=0.2, seed=9, vbar0=0.2, dimension=3)
    sim = Simulation(scene)
    assert sim.positions.shape == sim.velocities.shape == (800, 3)
    assert sim.vbar == pytest.approx(0.2, rel=1e-14)
    # vbar = sqrt(T / m), K = (3/2) N T
    assert sim.kinetic_energy() == pytest.approx(1.5 * 800 * 1.0 * 0.2**2, rel=1e-14)
    np.testing.assert_allclose(sim.momentum(), 0.0, atol=1e-13)
    assert sim.min_gap() >= 0.0
    # the velocity components are independent Maxwellians: each carries a third of K
    v2 = np.mean(sim.velocities**2, axis=0)
    np.testing.assert_allclose(v2, 0.2**2, rtol=0.15)


@pytest.mark.parametrize("n", [2000, 2048, 1500, 3001])
@pytest.mark.parametrize("nu", [RSA_LIMIT_3D, RSA_LIMIT_3D + 0.01, 0.45, MAX_PACKING_FRACTION_3D])
def test_initial_states_up_to_the_densest_allowed_nu_have_no_overlaps(n, nu):
    scene = Scene(n_particles=n, packing_fraction=nu, restitution=1.0, tc=0.0, seed=2, dimension=3)
    sim = Simulation(scene)
    assert sim.min_gap() >= 0.0
    assert np.all((sim.positions >= 0) & (sim.positions < sim.L))


def test_dense_fcc_start_melts():
    """At the densest allowed nu the lattice start loses its order in the elastic collisions of the
    equilibration: the structure factor at the lattice's (111) peak falls from N (the lattice) to
    order 1 (a fluid), overlap-free."""
    n = 2048
    scene = Scene(n, packing_fraction=MAX_PACKING_FRACTION_3D, restitution=1.0, tc=0.0, seed=1, dimension=3)
    sim = Simulation(scene)
    m = int(math.sqrt(0.5) * sim.L / (scene.diameter * (1 + 1e-9)))  # the fcc cells a side
    k = 2 * np.pi * m / sim.L * np.ones(3)

    def s111():
        return abs(np.exp(1j * sim.positions @ k).sum()) ** 2 / n

    assert s111() == pytest.approx(n, rel=1e-9)
    sim.equilibrate(150)
    assert sim.t == 0.0 and sim.collisions == 0
    assert s111() < 20
    assert sim.min_gap() > -1e-9 * scene.diameter


def test_same_seed_same_state_and_2d_3d_differ():
    a = Simulation(Scene(n_particles=300, seed=5, dimension=3))
    b = Simulation(Scene(n_particles=300, seed=5, dimension=3))
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    assert Simulation(Scene(n_particles=300, seed=5)).positions.shape == (300, 2)


def test_checkpoint_restart_continues_bitwise_in_3d(tmp_path):
    scene = Scene(n_particles=1500, packing_fraction=0.3, restitution=0.8, tc=1e-5, seed=7, dimension=3)
    a = Simulation(scene, bookkeeping={"counts", "virial"})
    a.equilibrate(5)
    t1, t2 = scene.t_of(2.0), scene.t_of(20.0)
    a.advance_to(t1)
    a.save_checkpoint(tmp_path / "c.h5", extra={"series": np.arange(3.0)})
    a.advance_to(t2)
    b = Simulation.from_checkpoint(tmp_path / "c.h5")
    assert b.scene == scene and b.dimension == 3
    b.advance_to(t2)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    assert a.collisions == b.collisions and a.elastic_collisions == b.elastic_collisions > 0
    np.testing.assert_array_equal(a.collision_counts, b.collision_counts)
    np.testing.assert_array_equal(a.last_collision_times, b.last_collision_times)
    assert a.virial_sum == b.virial_sum and a.dissipated_energy == b.dissipated_energy


def test_checkpoint_saved_at_a_periodic_synchronisation_continues_bitwise(tmp_path):
    """Saved inside advance_to (on_sync, as the runner does) and continued with the same t_stop."""
    scene = Scene(n_particles=1200, packing_fraction=0.25, restitution=0.9, tc=1e-5, seed=8, dimension=3)
    t_stop = scene.t_of(1000.0)  # about 1.4e5 collisions and 1e5 crossings: one sync every 1e5 events
    saved = []

    def on_sync(sim):
        if not saved:
            sim.save_checkpoint(tmp_path / "s.h5")
            saved.append(sim.collisions)

    a = Simulation(scene)
    a.equilibrate(2)
    a.advance_to(t_stop, on_sync=on_sync)
    assert saved and 0 < saved[0] < a.collisions
    b = Simulation.from_checkpoint(tmp_path / "s.h5")
    b.advance_to(t_stop)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    assert a.collisions == b.collisions


def test_row_resort_changes_no_result_in_3d():
    scene = Scene(n_particles=2000, packing_fraction=0.25, restitution=0.6, tc=1e-5, seed=5, dimension=3)
    runs = []
    for resort in (False, True):
        sim = Simulation(scene, bookkeeping={"counts"})
        sim._resort = resort
        sim._resort_after = 0
        sim.equilibrate(5)
        sim.advance_to(scene.t_of(2000.0))
        runs.append(sim)
    a, b = runs
    assert a.collisions == b.collisions > 50 * scene.n_particles
    assert not np.array_equal(a.ids, b.ids)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    np.testing.assert_array_equal(a.collision_counts, b.collision_counts)


def test_set_state_in_3d_replaces_the_state_and_refuses_overlaps_and_bad_shapes():
    sim = Simulation(Scene(n_particles=3, packing_fraction=0.01, restitution=1.0, tc=0.0, dimension=3))
    L = sim.L
    pos = np.array([[0.2, 0.2, 0.2], [0.5, 0.5, 0.5], [0.8, 0.2, 0.6]]) * L
    vel = np.array([[0.1, 0.0, 0.0], [0.0, -0.1, 0.2], [0.0, 0.0, 0.0]])
    sim.set_state(pos + L, vel)  # wrapped into the box
    np.testing.assert_allclose(sim.positions, pos, rtol=1e-15)
    np.testing.assert_array_equal(sim.velocities, vel)
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        sim.set_state(pos[:, :2], vel[:, :2])
    with pytest.raises(ValueError, match="overlap"):
        sim.set_state([[0, 0, 0], [0.5e-3, 0, 0], [0.5 * L, 0.5 * L, 0.5 * L]], vel)
    with pytest.raises(ValueError, match="finite"):
        sim.set_state(pos, np.full((3, 3), np.nan))


def test_touching_spheres_moving_apart_do_not_collide_and_approaching_ones_do_at_once():
    sim = Simulation(Scene(n_particles=2, packing_fraction=0.01, restitution=1.0, tc=0.0, dimension=3))
    L = sim.L
    x = np.array([[0.3, 0.5, 0.5], [0.3, 0.5, 0.5]]) * L
    x[1] += np.array([1.0, 1.0, 1.0]) * 1e-3 / math.sqrt(3)  # touching along the diagonal
    sim.set_state(x, [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    sim.advance_to(1e-4)
    assert sim.collisions == 0
    sim.set_state(x, [[1.0, 1.0, 1.0], [-1.0, -1.0, -1.0]])
    sim.advance_to(sim.t + 1e-12)  # the collision is at once
    assert sim.collisions == 1
    np.testing.assert_allclose(sim.velocities, [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]], rtol=1e-12)


def test_spheres_on_cell_borders_and_in_a_cubic_lattice_stay_apart():
    """A simple cubic lattice with every sphere exactly on cell borders, moving along the axes and
    diagonals (degenerate events, simultaneous collisions): conserves energy, no overlaps."""
    n = 216
    scene = Scene(n_particles=n, packing_fraction=0.2, restitution=1.0, tc=0.0, dimension=3)
    sim = Simulation(scene, cell_factor=1.0)
    m = 6
    a = sim.L / m
    g = np.stack(np.meshgrid(*(np.arange(m),) * 3, indexing="ij"), axis=-1).reshape(-1, 3) * a
    rng = np.random.default_rng(0)
    v = rng.choice([-1.0, 0.0, 1.0], size=(n, 3)) * 0.1
    sim.set_state(g, v)
    K0 = sim.kinetic_energy()
    sim.advance_collisions(20_000)
    assert sim.kinetic_energy() == pytest.approx(K0, rel=1e-12)
    assert sim.min_gap() > -1e-10 * scene.diameter


def test_inelastic_collapse_without_tc_is_detected_in_3d():
    scene = Scene(n_particles=500, packing_fraction=0.35, restitution=0.1, tc=0.0, seed=2, dimension=3)
    sim = Simulation(scene)
    with pytest.raises(InelasticCollapseError, match="inelastic collapse"):
        sim.advance_collisions(5_000_000)


def test_tc_model_prevents_collapse_in_3d_and_energy_bookkeeping_adds_up():
    scene = Scene(n_particles=500, packing_fraction=0.35, restitution=0.1, tc=1e-5, seed=2, dimension=3)
    sim = Simulation(scene, bookkeeping={"last_collision"})
    K0 = sim.kinetic_energy()
    sim.advance_collisions(300_000)
    assert sim.elastic_collisions > 0
    assert K0 - sim.kinetic_energy() == pytest.approx(sim.dissipated_energy, rel=1e-9)
    lc = sim.last_collision_times
    assert np.all(lc <= sim.t) and np.any(np.isfinite(lc))


def test_make_advance_refuses_other_dimensions():
    with pytest.raises(ValueError, match="dimension"):
        E.make_advance(False, False, False, False, dimension=4)


def test_3d_state_stays_within_the_memory_budget():
    """<= 250 B per particle (issue 13) for the arrays the engine holds per particle."""
    from solver.bench import sim_state_bytes

    sim = Simulation(Scene(n_particles=20_000, packing_fraction=0.25, restitution=1.0, tc=0.0, dimension=3))
    assert sim_state_bytes(sim) / 20_000 <= 250


@pytest.mark.parametrize("dimension", [2, 3])
def test_event_loop_closures_hold_plain_values_only_so_the_disk_cache_serves_them(dimension):
    """numba keys a cached closure by its variables; a jitted function among them pickles differently
    in every process, and every process would compile the event loop again (10 s)."""
    loop = E.make_advance(True, True, False, True, dimension=dimension)
    cells = [c.cell_contents for c in loop.py_func.__closure__]
    assert cells and all(type(v) in (bool, int) for v in cells), cells
