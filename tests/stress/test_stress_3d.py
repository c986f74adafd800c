"""Stress suite in 3D (hard spheres, ``Scene(dimension=3)``): the 2D suite's cases, with the invariants
of stress_support.Invariants (finite state, momentum, energy or the dissipation balance, no overlap
beyond 1e-12 d, progress) checked after every chunk.

* dense: elastic at nu = 0.5 (the initialiser's limit in 3D, a melted fcc lattice) and nu = 0.45;
  polydisperse, inelastic with TC at nu = 0.4;
* strong dissipation with the TC model (r = 0.3, 0.1) and inelastic collapse without it (tc = 0),
  detected and reported in bounded time (in a child process: a hang fails instead of blocking);
  no false alarm for r = 0.99;
* mixtures: mass ratio 1:100 (elastic equipartition, and inelastic with TC), diameter ratio 1:5;
* special states set with set_state: exactly touching pairs (approaching, receding, grazing), a
  Newton's cradle, spheres exactly on cell corners (x, y, z all on the cell grid, 0 = L included),
  spheres moving exactly along cell edges, the periodic seam, symmetric simultaneous collisions and a
  rigidly moving lattice (only simultaneous crossings).
"""

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from stress_support import OVERLAP_TOL, Invariants, place, run_in_chunks

from solver import Scene, Simulation

pytestmark = [
    pytest.mark.stress,
    pytest.mark.usefixtures("engine"),
]  # both 3D event loops (tests/conftest.py)

D = 1e-3  # diameter (m)
COLLAPSE_TIMEOUT_S = 120


def _scene(n, nu, r=1.0, tc=0.0, seed=0, **kw):
    return Scene(n_particles=n, packing_fraction=nu, restitution=r, tc=tc, seed=seed, dimension=3, **kw)


# ---- dense ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("nu", [0.45, 0.50])
def test_3d_dense_elastic_gas_conserves_and_never_overlaps(nu):
    sim = Simulation(_scene(1000, nu, seed=3))
    sim.equilibrate(20)  # starts melting the fcc lattice (fully melted at nu = 0.5 only after ~1500)
    inv = Invariants(sim, energy_tol=1e-10)
    inv.check("after equilibration")
    run_in_chunks(sim, inv, chunks=6, collisions_per_chunk=50_000)
    assert inv.checks == 7


def test_3d_dense_polydisperse_inelastic_with_tc():
    """nu = 0.4, diameters +-10 %, r = 0.8 with TC: the densest inelastic case here."""
    n = 1000
    d = D * np.random.default_rng(1).uniform(0.9, 1.1, n)
    sim = Simulation(_scene(n, 0.4, 0.8, 1e-5, seed=2, diameters=tuple(d)))
    sim.equilibrate(20)
    inv = Invariants(sim)
    run_in_chunks(sim, inv, chunks=5, collisions_per_chunk=40_000)


# ---- dissipation ------------------------------------------------------------------------------------
@pytest.mark.parametrize("r", [0.3, 0.1])
def test_3d_strong_dissipation_with_tc_keeps_invariants_and_progress(r):
    sim = Simulation(_scene(1000, 0.25, r, 1e-5, seed=1))
    sim.equilibrate(10)
    inv = Invariants(sim)
    run_in_chunks(sim, inv, chunks=8, collisions_per_chunk=50_000)
    assert sim.energy() < 1e-2  # cooled by orders of magnitude
    assert sim.elastic_collisions > 0  # and the TC model is what keeps it going


_COLLAPSE = textwrap.dedent("""
    import json, sys, time
    import numpy as np
    from solver import InelasticCollapseError, Scene, Simulation
    r, n, lists = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "lists"
    sim = Simulation(Scene(n_particles=n, packing_fraction=0.25, restitution=r, tc=0.0, seed=1, dimension=3),
                     neighbour_list=lists)
    sim.equilibrate(10)
    t = time.perf_counter()
    out = {"raised": False}
    try:
        sim.advance_to(float(sim.scene.t_of(1e6)))
    except InelasticCollapseError as exc:
        out = {"raised": True, "message": str(exc)}
    out.update(wall=time.perf_counter() - t, collisions=sim.collisions, t=sim.t,
               finite=bool(np.isfinite(sim.positions).all() and np.isfinite(sim.velocities).all()),
               min_gap_d=sim.min_gap() / sim.scene.diameter)
    print(json.dumps(out))
""")


@pytest.mark.parametrize("r,n", [(0.1, 1000), (0.3, 2000)])
def test_3d_collapse_without_tc_is_detected_and_reported_in_bounded_time(r, n, engine):
    p = subprocess.run(
        [sys.executable, "-c", _COLLAPSE, str(r), str(n), engine],
        capture_output=True,
        text=True,
        check=False,
        timeout=COLLAPSE_TIMEOUT_S,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["raised"], f"no InelasticCollapseError for r = {r}, tc = 0 in 3D: {out}"
    msg = out["message"]
    assert "inelastic collapse" in msg and "tc" in msg, msg
    assert out["wall"] < 60.0, out
    assert out["finite"] and out["min_gap_d"] >= -OVERLAP_TOL, out


def test_3d_collapse_detection_does_not_fire_in_homogeneous_cooling():
    sim = Simulation(_scene(2000, 0.25, 0.99, 0.0, seed=4))
    sim.equilibrate(10)
    inv = Invariants(sim)
    run_in_chunks(sim, inv, chunks=4, collisions_per_chunk=250_000)


# ---- mixtures ---------------------------------------------------------------------------------------
def _species(n, fraction, rng):
    sel = np.zeros(n, dtype=bool)
    sel[rng.choice(n, int(fraction * n), replace=False)] = True
    return sel


def test_3d_mass_ratio_1_to_100_elastic_reaches_equipartition():
    n = 1000
    heavy = _species(n, 0.5, np.random.default_rng(5))
    sim = Simulation(_scene(n, 0.25, seed=5, masses=tuple(np.where(heavy, 100.0, 1.0))))
    inv = Invariants(sim)
    run_in_chunks(sim, inv, chunks=4, collisions_per_chunk=50_000)  # relaxes the temperatures
    ratios = []
    for _ in range(10):
        run_in_chunks(sim, inv, chunks=1, collisions_per_chunk=20_000)
        ke = 0.5 * sim.masses * np.sum(sim.velocities**2, axis=1)
        ratios.append(ke[heavy].mean() / ke[~heavy].mean())
    # 10 samples of 500 + 500 spheres (3 degrees of freedom each): statistical error ~ 2 %
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.08), ratios


@pytest.mark.parametrize("r,tc", [(0.8, 1e-5), (0.5, 1e-5)])
def test_3d_mass_ratio_1_to_100_inelastic(r, tc):
    n = 1000
    heavy = _species(n, 0.2, np.random.default_rng(6))
    sim = Simulation(_scene(n, 0.3, r, tc, seed=6, masses=tuple(np.where(heavy, 100.0, 1.0))))
    sim.equilibrate(10)
    inv = Invariants(sim)
    run_in_chunks(sim, inv, chunks=5, collisions_per_chunk=40_000)


@pytest.mark.parametrize("r,with_masses", [(1.0, False), (1.0, True), (0.8, True)])
def test_3d_diameter_ratio_1_to_5(r, with_masses):
    """5 % big spheres (5 d) among small ones: cells are sized by the big spheres, so a cell holds
    many small ones; masses proportional to volume when ``with_masses``."""
    n = 2000
    big = _species(n, 0.05, np.random.default_rng(7))
    d = np.where(big, 5 * D, D)
    kw = {"masses": tuple((d / D) ** 3)} if with_masses else {}
    sim = Simulation(_scene(n, 0.25, r, 1e-5 if r < 1 else 0.0, seed=7, diameters=tuple(d), **kw))
    assert sim.min_gap() >= 0.0
    sim.equilibrate(10)
    inv = Invariants(sim)
    run_in_chunks(sim, inv, chunks=5, collisions_per_chunk=40_000)


# ---- special states ---------------------------------------------------------------------------------
def _sim(n, nu, r=1.0, tc=0.0, seed=0):
    # cell side fixed at 1.25 d: the border tests place spheres on the cell grid and need its size
    return Simulation(_scene(n, nu, r, tc, seed), cell_factor=1.25)


def test_3d_touching_pairs_approaching_receding_and_grazing():
    """Pairs at centre distance exactly d along x, y or z: a third approach head-on, a third recede,
    a third move tangentially (exactly grazing); then the gas runs on."""
    side = 5
    n = 2 * side**3
    sim = _sim(n, 0.03, seed=1)
    a = sim.L / side
    rng = np.random.default_rng(1)
    pos, vel = [], []
    k = n_head_on = 0
    for i in range(side):
        for j in range(side):
            for m in range(side):
                c = np.array([(i + 0.3) * a, (j + 0.5) * a, (m + 0.5) * a])
                axis = k % 3
                e, t, u = np.eye(3)[axis], np.eye(3)[(axis + 1) % 3], np.eye(3)[(axis + 2) % 3]
                pos += [c, c + D * e]  # exactly touching along x, y or z
                kind = (k // 3) % 3
                if kind == 0:  # approaching head-on
                    vel += [0.1 * e, -0.1 * e]
                    n_head_on += 1
                elif kind == 1:  # receding
                    vel += [-0.1 * e, 0.1 * e]
                else:  # tangential: grazing contact
                    vel += [0.1 * t, -0.1 * t]
                # break the lattice's symmetry a bit, perpendicular to the contact normal only
                vel[-1] = vel[-1] + 0.01 * rng.standard_normal() * u
                k += 1
    place(sim, pos, vel)
    inv = Invariants(sim)
    inv.check("start")
    done = sim.advance_collisions(n_head_on)  # the approaching pairs collide at once
    assert done == n_head_on
    # exactly the head-on pairs collided (elastic, equal masses: their normal velocities swapped);
    # the receding and grazing pairs did not. (sim.t is not checked: after the n-th collision the
    # loop synchronises at the next pending event, which can be later, by design and in 2D as well.)
    v = sim.velocities
    vel = np.array(vel)
    head_on = np.array([(q // 3) % 3 == 0 for q in range(n // 2)])
    for q in range(n // 2):
        axis = q % 3
        if head_on[q]:
            assert v[2 * q, axis] == pytest.approx(vel[2 * q + 1, axis], abs=1e-12), q
            assert v[2 * q + 1, axis] == pytest.approx(vel[2 * q, axis], abs=1e-12), q
        else:
            np.testing.assert_array_equal(v[2 * q : 2 * q + 2], vel[2 * q : 2 * q + 2])
    inv.check("after the contact collisions")
    run_in_chunks(sim, inv, chunks=4, collisions_per_chunk=5_000)


@pytest.mark.parametrize("k", [3, 6, 12])
def test_3d_newtons_cradle_of_touching_spheres(k):
    """k touching spheres at rest on a line along the body diagonal direction (1, 1, 1)/sqrt(3), one
    more arriving head-on: a chain of collisions at one instant; equal masses, elastic: the last
    sphere leaves with the velocity of the first."""
    n = k + 1
    sim = _sim(n, 0.0002)
    L = sim.L
    e = np.ones(3) / math.sqrt(3.0)
    assert (k + 3) * D < L / 2
    x0 = np.full(3, 0.3 * L)
    pos = [x0 - 2 * D * e] + [x0 + i * D * e for i in range(k)]
    vel = [0.2 * e] + [np.zeros(3)] * k
    place(sim, pos, vel)
    inv = Invariants(sim)
    assert sim.advance_collisions(k) == k
    v = sim.velocities
    np.testing.assert_allclose(v[-1], 0.2 * e, atol=1e-12)
    np.testing.assert_allclose(v[:-1], 0.0, atol=1e-12)
    inv.check("after the cradle")


def _corner_lattice(sim, n, rng):
    """n distinct corners (i w, j w, k w) of the cell grid (0 = L included), every other one in a
    3D checkerboard so that neighbours are >= sqrt(2) w > d apart; where the checkerboard has too few
    (the neighbour-list engine's cells are wider than the cell engine's, side >= d + skin) and the
    cells are wider than 1.2 d, every corner (neighbours w > 1.2 d apart, still no contact)."""
    nc, w = sim.nc, sim.w
    assert w >= D
    grid = [(i, j, k) for k in range(nc) for j in range(nc) for i in range(nc)]
    pts = [p for p in grid if sum(p) % 2 == 0]
    if len(pts) < n and w > 1.2 * D:
        pts = grid
    assert len(pts) >= n
    pick = rng.choice(len(pts), n, replace=False)
    return np.array([[pts[p][0] * w, pts[p][1] * w, pts[p][2] * w] for p in pick])


@pytest.mark.parametrize("r,tc", [(1.0, 0.0), (0.8, 1e-5)])
def test_3d_spheres_exactly_on_cell_corners(r, tc):
    n = 500
    sim = _sim(n, 0.1, r, tc, seed=2)
    rng = np.random.default_rng(2)
    pos = _corner_lattice(sim, n, rng)
    for c in range(3):
        assert np.any(pos[:, c] == 0.0)
    vel = rng.standard_normal((n, 3)) * 0.1
    vel -= vel.mean(axis=0)
    place(sim, pos, vel)
    inv = Invariants(sim)
    inv.check("start")
    run_in_chunks(sim, inv, chunks=4, collisions_per_chunk=20_000)


def test_3d_spheres_moving_exactly_along_cell_edges():
    """All spheres on cell corners, each moving exactly along a cell edge (only one velocity
    component non-zero), so they stay on the edges (three borders at once) while crossings and
    head-on collisions happen there."""
    n = 500
    sim = _sim(n, 0.1, seed=3)
    rng = np.random.default_rng(3)
    pos = _corner_lattice(sim, n, rng)
    speed = rng.uniform(0.05, 0.15, n) * rng.choice([-1.0, 1.0], n)
    axis = rng.integers(0, 3, n)
    vel = np.zeros((n, 3))
    vel[np.arange(n), axis] = speed
    place(sim, pos, vel)  # not momentum-free: the invariants are measured from here, that is fine
    inv = Invariants(sim)
    run_in_chunks(sim, inv, chunks=4, collisions_per_chunk=10_000)


def test_3d_two_spheres_on_the_periodic_seam_edge():
    """Two spheres moving along the line x = 0, y = 0 (= L), an edge of the periodic box where three
    seams meet, head-on and round the box."""
    sim = _sim(2, 0.001, seed=4)
    L = sim.L
    place(sim, [[0.0, 0.0, 0.25 * L], [0.0, 0.0, 0.75 * L]], [[0.0, 0.0, 0.1], [0.0, 0.0, -0.1]])
    inv = Invariants(sim)
    run_in_chunks(sim, inv, chunks=3, collisions_per_chunk=20)
    for c in (0, 1):
        x = sim.positions[:, c]
        assert np.all((np.abs(x) <= 1e-12 * L) | (np.abs(x - L) <= 1e-12 * L)), x


def test_3d_symmetric_lattice_collides_in_simultaneous_rounds():
    """Rows of spheres spaced a apart along x, alternating velocities +v and -v: all pairs (2m, 2m+1)
    touch at t1 = g/(2v) (g = a - d), then all pairs (2m+1, 2m+2) at t1 + g/v, and so on: every
    round is N/2 collisions at one instant. The count after any time is exact."""
    per_row, rows = 8, 4
    n = per_row * rows * rows
    sim = _sim(n, 0.02)
    L = sim.L
    a, h = L / per_row, L / rows
    v = 0.1
    pos = [
        [(i + 0.5) * a, (j + 0.5) * h, (k + 0.5) * h]
        for k in range(rows)
        for j in range(rows)
        for i in range(per_row)
    ]
    vel = [
        [v if i % 2 == 0 else -v, 0.0, 0.0] for k in range(rows) for j in range(rows) for i in range(per_row)
    ]
    place(sim, pos, vel)
    inv = Invariants(sim)
    g = a - D
    period = g / v
    for rounds in (1, 2, 5, 17):
        sim.advance_to(g / (2 * v) + (rounds - 1) * period + 0.5 * period)  # halfway between rounds
        assert sim.collisions == rounds * n // 2, (rounds, sim.collisions)
        inv.check(f"after {rounds} rounds")
    np.testing.assert_allclose(np.abs(sim.velocities[:, 0]), v, rtol=1e-12)
    np.testing.assert_allclose(sim.velocities[:, 1:], 0.0, atol=1e-15)


def test_3d_rigidly_moving_lattice_has_only_simultaneous_crossings():
    """A cubic lattice with one common velocity: no collision ever, all cell crossings at equal
    times; the clock must reach the stop time and the lattice move exactly."""
    side = 8
    n = side**3
    sim = _sim(n, 0.1)
    L = sim.L
    a = L / side
    pos = np.array(
        [
            [(i + 0.5) * a, (j + 0.5) * a, (k + 0.5) * a]
            for k in range(side)
            for j in range(side)
            for i in range(side)
        ]
    )
    v = np.array([0.1, 0.05, -0.025])
    place(sim, pos, np.tile(v, (n, 1)))
    inv = Invariants(sim)
    T = 3.0 * L / 0.1  # three times round the box in x
    sim.advance_to(T)
    assert sim.collisions == 0
    assert sim.crossings > 0
    assert sim.t == pytest.approx(T, rel=1e-12)
    expected = (pos + v * T) % L
    diff = (sim.positions - expected + 0.5 * L) % L - 0.5 * L
    assert np.max(np.abs(diff)) < 1e-9 * L
    inv.check("after three turns")
    assert math.isfinite(sim.min_gap())
