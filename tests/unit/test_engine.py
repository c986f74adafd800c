"""Unit tests of the ED engine: kernels, collision rule, small boxes, restart, errors."""

import math

import numpy as np
import pytest

from solver import InelasticCollapseError, Scene, Simulation
from solver import engine as E


def _check_tree(tk, ti, off, key, rank=None):
    """Every node is (smallest key, lowest leaf index with it) of its subtree; padding is +inf. With
    ``rank``, ties between equal finite keys go to the leaf of lower rank instead."""
    n = key.shape[0]
    np.testing.assert_array_equal(tk[:n], key)
    assert np.all(np.isinf(tk[n : off[1]]))
    o1 = off[1]
    leaf_of = np.arange(off[1])  # winner leaf of every entry of the level below
    keys = tk[: off[1]]
    for lev in range(1, len(off) - 1):
        m = off[lev + 1] - off[lev]
        blocks = keys.reshape(-1, E.TREE_D)
        real = min(m, blocks.shape[0])
        c = np.argmin(blocks, axis=1)  # first minimum: the lowest index
        if rank is not None:
            for k in np.nonzero(np.isfinite(blocks.min(axis=1)))[0]:
                tied = np.nonzero(blocks[k] == blocks[k].min())[0]
                c[k] = min(tied, key=lambda q: rank[leaf_of.reshape(-1, E.TREE_D)[k, q]])
        want_k = blocks[np.arange(blocks.shape[0]), c]
        want_i = leaf_of.reshape(-1, E.TREE_D)[np.arange(blocks.shape[0]), c]
        got_k = tk[off[lev] : off[lev] + real]
        got_i = ti[off[lev] - o1 : off[lev] - o1 + real]
        np.testing.assert_array_equal(got_k, want_k[:real])
        np.testing.assert_array_equal(got_i, want_i[:real])
        keys = tk[off[lev] : off[lev + 1]]
        leaf_of = np.concatenate([want_i, np.full(m - blocks.shape[0], -1)])


@pytest.mark.parametrize("n", [1, 2, 7, 8, 9, 64, 65, 257, 4097])
def test_tournament_tree_holds_the_earliest_event_of_every_subtree(n):
    rng = np.random.default_rng(n)
    key = rng.random(n)
    off, tk, ti = E.tree_alloc(n)
    root = off[-2]
    for build in (E.tree_build, E.tree_build.py_func):
        build(tk, ti, off, key)
        _check_tree(tk, ti, off, key)
        assert tk[root] == key.min() and ti[root - off[1]] == np.argmin(key)
    # random updates, ties (keys from a small set) and particles without events (+inf)
    for _ in range(3000):
        i = int(rng.integers(n))
        key[i] = rng.choice([rng.random(), 0.25, 0.5, math.inf])
        E.tree_update(tk, ti, off, i, key[i], 0)
    _check_tree(tk, ti, off, key)
    if np.isfinite(key).any():
        assert tk[root] == key.min() and ti[root - off[1]] == np.argmin(key)


@pytest.mark.parametrize("n", [9, 700, 5000])
def test_tree_with_ranks_breaks_ties_by_rank_after_updates(n):
    """After a re-sort the tree breaks ties between equal finite keys by rank (the rows' order at the
    last full sort); blocks without a tie take the selects' path (session 17): both give the ranked
    scan's winner, here on keys from a small set (many ties), +inf keys, and random ranks."""
    rng = np.random.default_rng(n + 1)
    rank = rng.permutation(n).astype(E.INDEX)
    key = rng.choice([0.25, 0.5, 0.75, math.inf], size=n)
    off, tk, ti = E.tree_alloc(n)
    E.tree_build(tk, ti, off, key, rank)
    _check_tree(tk, ti, off, key, rank)
    for _ in range(4000):
        i = int(rng.integers(n))
        key[i] = rng.choice([rng.random(), 0.25, 0.5, math.inf])
        E.tree_update(tk, ti, off, i, key[i], 0, rank)
    _check_tree(tk, ti, off, key, rank)


def test_tree_update_reports_new_winners_of_the_lookahead_level():
    n = 5000
    rng = np.random.default_rng(1)
    key = rng.random(n)
    off, tk, ti = E.tree_alloc(n)
    E.tree_build(tk, ti, off, key)
    la = E.lookahead_level(off, n, enable=True)
    assert 1 <= la < len(off) - 2 and off[la + 1] - off[la] <= E.LOOKAHEAD_NODES
    assert E.lookahead_level(off, n) == 0  # small N: no lookahead by default
    lo, hi = off[la], off[la] + (n - 1) // E.TREE_D**la + 1
    reported = 0

    def level():
        return np.stack([tk[lo:hi], ti[lo - off[1] : hi - off[1]].astype(float)])

    for _ in range(2000):
        i = int(rng.integers(n))
        before = level()
        w = E.tree_update(tk, ti, off, i, rng.random(), la)
        after = level()
        changed = np.nonzero((before != after).any(axis=0))[0]  # key or winner of a node moved
        if w >= 0:
            reported += 1
            assert len(changed) == 1 and after[1, changed[0]] == w
        else:
            assert len(changed) == 0
    assert reported > 0
    _check_tree(tk, ti, off, tk[:n].copy())


def test_time_origin_shift_leaves_the_tree_a_function_of_its_event_times():
    """A shift can round two different event times to one number: the tie goes to the lower index,
    as in a tree rebuilt from the leaves (what a restored checkpoint does)."""
    n = 2
    P = np.zeros((n, E.NCOL))
    Q = np.zeros((n, E.NQ))
    Q[:, E.CT] = [3.0 + 2.0**-51, 3.0]
    Q[:, E.XT] = math.inf
    key = np.minimum(Q[:, E.CT], Q[:, E.XT])
    off, tk, ti = E.tree_alloc(n)
    E.tree_build(tk, ti, off, key)
    root = off[-2]
    assert ti[root - off[1]] == 1  # 3.0 is the earlier time
    E.synchronise(P, Q, 2.0**-52, tk, ti, off)
    shifted = np.minimum(Q[:, E.CT], Q[:, E.XT])
    assert shifted[0] == shifted[1] == 3.0  # the shift made a tie
    _check_tree(tk, ti, off, shifted)
    assert ti[root - off[1]] == 0
    # and a larger tree after a shift of random keys
    rng = np.random.default_rng(3)
    n = 5000
    P = np.zeros((n, E.NCOL))
    Q = np.zeros((n, E.NQ))
    Q[:, E.CT] = rng.random(n)
    Q[:, E.XT] = np.where(rng.random(n) < 0.1, math.inf, rng.random(n))
    off, tk, ti = E.tree_alloc(n)
    E.tree_build(tk, ti, off, np.minimum(Q[:, E.CT], Q[:, E.XT]))
    E.synchronise(P, Q, 0.37, tk, ti, off)
    _check_tree(tk, ti, off, np.minimum(Q[:, E.CT], Q[:, E.XT]))


def test_lookahead_prefetch_changes_no_result():
    """The upcoming-event prefetch (on by default for N >= 30000) only changes timing."""
    scene = Scene(n_particles=3000, packing_fraction=0.3, restitution=0.8, tc=1e-5, seed=4)
    runs = []
    for enable in (False, True):
        sim = Simulation(scene)  # the default loop variants: without the lookahead shared with other tests
        sim.lookahead = E.lookahead_level(sim.toff, scene.n_particles, enable=enable)
        assert (sim.lookahead > 0) == enable
        sim.equilibrate(3)
        sim.advance_to(scene.t_of(5.0))
        runs.append(sim)
    a, b = runs
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    np.testing.assert_array_equal(a.collision_counts, b.collision_counts)
    assert a.collisions == b.collisions > 0


@pytest.mark.parametrize("dimension,nlist", [(2, False), (3, False), (3, True)])
def test_the_profiling_build_changes_no_result_and_counts_every_event(dimension, nlist):
    """make_advance(..., profile=True) (benchmarks/profile_workload.py): the same collisions bit for
    bit, and its per-type counts are the loop's event counters (a collision predicts two particles,
    a stale candidate or a crossing / shell leave one; every prediction updates the tree once)."""
    scene = Scene(
        n_particles=600, packing_fraction=0.3, restitution=0.8, tc=1e-5, seed=3, dimension=dimension
    )
    runs = []
    for profile in (False, True):  # straight from the initial state: one loop variant each
        sim = Simulation(scene, neighbour_list=nlist)
        sim._profile = profile
        s0 = sim.stats.copy()
        sim.advance_to(scene.t_of(3.0))
        runs.append((sim, sim.stats - s0))
    (a, _), (b, ds) = runs
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    np.testing.assert_array_equal(a.collision_counts, b.collision_counts)
    assert not a.prof.any()  # without the profile the array is not touched
    coll, stale, cross = int(ds[E.S_COLL]), int(ds[E.S_INVALID]), int(ds[E.S_CROSS])
    assert coll > 0 and stale > 0 and cross > 0
    pr = b.prof
    assert (pr[E.PR_N_COLL], pr[E.PR_N_STALE], pr[E.PR_N_CROSS]) == (coll, stale, cross)
    assert pr[E.PR_N_PRED] == pr[E.PR_N_TREE] == 2 * coll + stale + cross
    # ticks: every event type took time, and prediction plus tree update fit inside the events
    events = pr[E.PR_T_COLL] + pr[E.PR_T_STALE] + pr[E.PR_T_CROSS]
    assert min(pr[E.PR_T_COLL], pr[E.PR_T_STALE], pr[E.PR_T_CROSS], pr[E.PR_T_PRED]) > 0
    assert pr[E.PR_T_PRED] + pr[E.PR_T_TREE] < events


def _two_disks(m1, m2, d1, d2, r, b=0.3):
    """Disk 0 at rest, disk 1 coming along -x with impact parameter b (in contact distances)."""
    scene = Scene(
        n_particles=2, packing_fraction=0.01, restitution=r, tc=0.0, diameters=(d1, d2), masses=(m1, m2)
    )
    sim = Simulation(scene)
    L = sim.L
    sig = 0.5 * (d1 + d2)
    sim.set_state([[0.5 * L, 0.5 * L], [0.5 * L + 3 * sig, 0.5 * L + b * sig]], [[0.0, 0.0], [-1.0, 0.0]])
    sim.K0 = sim.kinetic_energy()
    return sim, sig


@pytest.mark.parametrize(
    "m1,m2,d1,d2,r", [(1.0, 1.0, 1e-3, 1e-3, 1.0), (1.0, 3.0, 1e-3, 2e-3, 0.7), (5.0, 0.2, 3e-3, 1e-3, 0.0)]
)
def test_single_collision_follows_eq_1_2(m1, m2, d1, d2, r):
    """Luding 2002 Eq. (1)-(2): dP = -m12 (1 + r) v_c^(n) n, general masses and diameters."""
    sim, sig = _two_disks(m1, m2, d1, d2, r)
    v_before = sim.velocities
    x_before = sim.positions
    assert sim.advance_collisions(1) == 1
    v_after = sim.velocities
    # analytic: contact when |x2 - x1| = sig, x2 moving along -x
    b = 0.3 * sig
    dxc = math.sqrt(sig**2 - b**2)
    n = np.array([-dxc, -b]) / sig  # from 2 to 1
    vc = v_before[0] - v_before[1]
    vn = vc @ n
    m12 = m1 * m2 / (m1 + m2)
    dP = -m12 * (1 + r) * vn * n
    np.testing.assert_allclose(v_after[0], v_before[0] + dP / m1, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v_after[1], v_before[1] - dP / m2, rtol=1e-12, atol=1e-15)
    # momentum exact, energy loss = m12 (1 - r^2) vn^2 / 2
    p0 = m1 * v_before[0] + m2 * v_before[1]
    p1 = m1 * v_after[0] + m2 * v_after[1]
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-14)
    dK = 0.5 * m12 * (1 - r * r) * vn * vn
    assert sim.dissipated_energy == pytest.approx(dK, rel=1e-12, abs=1e-18)
    assert sim.K0 - sim.kinetic_energy() == pytest.approx(dK, rel=1e-9, abs=1e-15)
    assert x_before.shape == (2, 2)


@pytest.mark.parametrize("n,nu", [(2, 0.2), (3, 0.3), (6, 0.25), (30, 0.5)])
def test_tiny_boxes_of_one_or_two_cells_conserve_and_do_not_overlap(n, nu):
    sim = Simulation(Scene(n_particles=n, packing_fraction=nu, restitution=1.0, tc=0.0, seed=4))
    K0 = sim.kinetic_energy()
    p0 = sim.momentum()
    sim.advance_collisions(5000 if n > 2 else 50)
    assert sim.kinetic_energy() == pytest.approx(K0, rel=1e-12)
    np.testing.assert_allclose(sim.momentum(), p0, atol=1e-13)
    assert sim.min_gap() > -1e-9 * sim.scene.diameter


def test_initial_state_has_zero_momentum_and_exact_vbar0():
    scene = Scene(n_particles=500, packing_fraction=0.3, seed=9, vbar0=0.2)
    sim = Simulation(scene)
    assert sim.vbar == pytest.approx(0.2, rel=1e-14)
    np.testing.assert_allclose(sim.momentum(), 0.0, atol=1e-13)
    assert sim.min_gap() >= 0.0


@pytest.mark.parametrize("nu", [0.6, 0.8])
def test_dense_lattice_start_is_overlap_free_and_melts(nu):
    sim = Simulation(Scene(n_particles=400, packing_fraction=nu, restitution=1.0, tc=0.0, seed=1))
    assert sim.min_gap() >= 0.0
    sim.equilibrate(20)
    assert sim.t == 0.0 and sim.collisions == 0
    assert sim.min_gap() > -1e-9 * 1e-3


def test_same_seed_same_state_different_seed_different_state():
    a = Simulation(Scene(n_particles=300, seed=5))
    b = Simulation(Scene(n_particles=300, seed=5))
    c = Simulation(Scene(n_particles=300, seed=6))
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.allclose(a.positions, c.positions)


def test_equilibrate_resets_clock_and_counters():
    sim = Simulation(Scene(n_particles=400, seed=2, restitution=0.9), bookkeeping={"counts"})
    done = sim.equilibrate(10)
    assert done == 2000
    assert sim.t == 0.0 and sim.collisions == 0
    assert np.all(sim.collision_counts == 0)
    assert sim.vbar == pytest.approx(sim.scene.vbar0, rel=1e-14)
    sim.advance_to(0.01)
    assert sim.collision_counts.sum() == 2 * sim.collisions


def test_checkpoint_restart_continues_bitwise(tmp_path):
    scene = Scene(n_particles=600, packing_fraction=0.3, restitution=0.8, tc=1e-5, seed=7)
    a = Simulation(scene, bookkeeping={"counts"})
    a.equilibrate(5)
    t1, t2 = scene.t_of(2.0), scene.t_of(20.0)
    a.advance_to(t1)
    a.save_checkpoint(tmp_path / "c.h5", extra={"series": np.arange(3.0)})
    a.advance_to(t2)
    b = Simulation.from_checkpoint(tmp_path / "c.h5")
    np.testing.assert_array_equal(b.checkpoint_extra["series"], np.arange(3.0))
    b.advance_to(t2)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    assert a.collisions == b.collisions
    np.testing.assert_array_equal(a.collision_counts, b.collision_counts)


def test_checkpoint_with_int64_indices_of_earlier_versions_continues_bitwise(tmp_path):
    """Checkpoints written before the index arrays became int32 are read and continue identically."""
    import h5py

    scene = Scene(n_particles=400, packing_fraction=0.3, restitution=0.9, tc=1e-5, seed=3)
    a = Simulation(scene, bookkeeping={"counts"})
    a.equilibrate(5)
    a.advance_to(scene.t_of(1.0))
    a.save_checkpoint(tmp_path / "c.h5")
    with h5py.File(tmp_path / "c.h5", "r+") as f:
        for name in ("I", "head", "ccount0"):
            data = f[name][()].astype(np.int64)
            del f[name]
            f.create_dataset(name, data=data)
    b = Simulation.from_checkpoint(tmp_path / "c.h5")
    assert b.I.dtype == np.int32 and b.head.dtype == np.int32
    t2 = scene.t_of(10.0)
    a.advance_to(t2)
    b.advance_to(t2)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.collision_counts, b.collision_counts)


def test_version_1_checkpoint_with_an_event_heap_continues_bitwise(tmp_path):
    """Version 1 stored the event heap (hk, hid); version 2 rebuilds the tree from the event times."""
    import h5py

    from solver.simulation import CHECKPOINT_VERSION

    scene = Scene(n_particles=500, packing_fraction=0.25, restitution=0.9, tc=1e-5, seed=8)
    a = Simulation(scene, bookkeeping={"counts"})
    a.equilibrate(5)
    a.advance_to(scene.t_of(1.0))
    a.save_checkpoint(tmp_path / "c.h5")
    with h5py.File(tmp_path / "c.h5", "r+") as f:
        assert f.attrs["version"] == CHECKPOINT_VERSION == 2 and "hk" not in f
        f.attrs["version"] = 1
        key = np.minimum(f["Q"][:, E.CT], f["Q"][:, E.XT])
        f.create_dataset("hk", data=np.sort(key))
        f.create_dataset("hid", data=np.argsort(key, kind="stable"))
    b = Simulation.from_checkpoint(tmp_path / "c.h5")
    t2 = scene.t_of(8.0)
    a.advance_to(t2)
    b.advance_to(t2)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.collision_counts, b.collision_counts)
    with h5py.File(tmp_path / "c.h5", "r+") as f:
        f.attrs["version"] = 3
    with pytest.raises(ValueError, match="version 3"):
        Simulation.from_checkpoint(tmp_path / "c.h5")


def test_collision_counts_survive_int32_counter_wrap_around():
    scene = Scene(n_particles=200, packing_fraction=0.2, seed=1)
    sim = Simulation(scene, bookkeeping={"counts"})
    sim.equilibrate(2)
    # put every counter just below the int32 limit, as after 2^31 collisions of a particle
    offset = np.int32(np.iinfo(np.int32).max - 3)
    sim.I[:, E.CC] += offset
    sim.ccount0 += offset
    sim.advance_to(scene.t_of(3.0))
    counts = sim.collision_counts
    assert np.any(sim.I[:, E.CC] < 0)  # wrapped
    assert counts.min() >= 0 and counts.sum() == 2 * sim.collisions


def test_inelastic_collapse_without_tc_is_detected():
    sim = Simulation(Scene(n_particles=1000, packing_fraction=0.4, restitution=0.3, tc=0.0, seed=2))
    with pytest.raises(InelasticCollapseError, match="inelastic collapse"):
        sim.advance_to(sim.scene.t_of(1e5))


def test_tc_model_prevents_collapse_and_counts_elastic_collisions():
    sim = Simulation(Scene(n_particles=1000, packing_fraction=0.4, restitution=0.3, tc=1e-5, seed=2))
    sim.equilibrate(5)
    sim.advance_to(sim.scene.t_of(1e3))
    assert sim.elastic_collisions > 0
    assert np.isfinite(sim.energy()) and sim.energy() < 1e-3
    assert sim.min_gap() > -1e-9 * 1e-3


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(n_particles=1), "n_particles"),
        (dict(n_particles=10, restitution=1.2), "restitution"),
        (dict(n_particles=10, restitution=-0.1), "restitution"),
        (dict(n_particles=10, packing_fraction=0.95), "packing_fraction"),
        (dict(n_particles=10, packing_fraction=0.0), "packing_fraction"),
        (dict(n_particles=10, tc=-1.0), "tc"),
        (dict(n_particles=10, diameter=0.0), "diameter"),
        (dict(n_particles=10, seed=-1), "seed"),
        (dict(n_particles=3, diameters=(1e-3, 1e-3)), "diameters"),
        (dict(n_particles=10, vbar0=float("nan")), "vbar0"),
        (dict(n_particles="10"), "n_particles"),
    ],
)
def test_invalid_scene_names_field_value_and_range(kwargs, field):
    with pytest.raises(ValueError, match=rf"Scene\.{field} = .* allowed"):
        Scene(**kwargs)


def test_unreachable_dense_scene_is_refused_with_the_field_named():
    with pytest.raises(ValueError, match="packing_fraction"):
        Simulation(Scene(n_particles=7, packing_fraction=0.85, seed=0))


def test_advance_to_rejects_the_past_and_nan():
    sim = Simulation(Scene(n_particles=50))
    sim.advance_to(0.01)
    with pytest.raises(ValueError, match="before the current time"):
        sim.advance_to(0.005)
    with pytest.raises(ValueError, match="t_stop"):
        sim.advance_to(float("nan"))


def test_bookkeeping_not_requested_is_refused():
    sim = Simulation(Scene(n_particles=50, tc=0.0))
    with pytest.raises(RuntimeError, match="virial"):
        _ = sim.virial_sum
    with pytest.raises(ValueError, match="unknown bookkeeping"):
        Simulation(Scene(n_particles=50), bookkeeping={"nonsense"})


def test_set_state_refuses_overlaps_and_bad_shapes():
    sim = Simulation(Scene(n_particles=2, packing_fraction=0.01, tc=0.0))
    L = sim.L
    with pytest.raises(ValueError, match="overlap"):
        sim.set_state([[0.5 * L, 0.5 * L], [0.5 * L + 0.5e-3, 0.5 * L]], np.zeros((2, 2)))
    with pytest.raises(ValueError, match="positions"):
        sim.set_state(np.zeros((3, 2)), np.zeros((2, 2)))


def test_exactly_touching_disks_moving_apart_do_not_collide():
    sim = Simulation(Scene(n_particles=2, packing_fraction=0.01, restitution=1.0, tc=0.0))
    L = sim.L
    sim.set_state([[0.3 * L, 0.5 * L], [0.3 * L + 1e-3, 0.5 * L]], [[-1.0, 0.0], [1.0, 0.0]])
    sim.advance_to(1e-3)
    assert sim.collisions == 0


def test_row_resort_during_the_run_changes_no_result():
    """The periodic re-sort of the rows into cell order (on from N = RESORT_MIN_N) only renames rows:
    a cooling run into the cluster regime, re-sorted at every synchronisation (every 1.5e5 events),
    ends bit for bit where it ends without them (collisions whose partners predicted them at the same
    time included: the tree breaks such ties by rank, not by row)."""
    scene = Scene(n_particles=3000, packing_fraction=0.25, restitution=0.6, tc=1e-5, seed=5)
    runs = []
    for resort in (False, True):
        sim = Simulation(scene, bookkeeping={"counts", "virial"})
        sim._resort = resort
        sim._resort_after = 0
        sim.equilibrate(5)
        sim.advance_to(scene.t_of(300.0))
        runs.append(sim)
    a, b = runs
    assert a.collisions == b.collisions > 50 * scene.n_particles
    assert a.crossings == b.crossings
    assert not np.array_equal(a.ids, b.ids)  # the rows were re-ordered
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    np.testing.assert_array_equal(a.collision_counts, b.collision_counts)
    np.testing.assert_array_equal(a.last_collision_times, b.last_collision_times)
    assert a.virial_sum == b.virial_sum and a.dissipated_energy == b.dissipated_energy


def test_checkpoint_of_a_resorted_run_continues_bitwise(tmp_path):
    """A run whose rows were re-sorted is checkpointed with its ranks and continues identically."""
    scene = Scene(n_particles=2000, packing_fraction=0.25, restitution=0.6, tc=1e-5, seed=6)
    a = Simulation(scene)
    a._resort = True
    a._resort_after = 0
    a.equilibrate(5)
    a.advance_to(scene.t_of(100.0))
    assert not np.array_equal(a.rank, np.arange(scene.n_particles))  # re-sorted since the last sort
    a.save_checkpoint(tmp_path / "c.h5")
    b = Simulation.from_checkpoint(tmp_path / "c.h5")
    b._resort = True
    b._resort_after = 0
    np.testing.assert_array_equal(a.rank, b.rank)
    a.advance_to(scene.t_of(200.0))
    b.advance_to(scene.t_of(200.0))
    assert a.collisions == b.collisions
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
