"""A long sample interval is checkpointed inside (study.runner.RunSession, at the engine's periodic
synchronisations), on schedule or when a stop is asked for (SIGTERM), and a run resumed from such a
checkpoint equals the uninterrupted run bit for bit.

An intermediate stop of the engine (``advance_to`` at a time between two samples) shifts the time
origin and changes the trajectory at round-off level; the synchronisations the event loop makes anyway
(every max(50 N, 1e5) events) do not, which is why the runner checkpoints there.
"""

import dataclasses

import numpy as np
import pytest
from test_stop import _dirs, _same_series

from solver import Scene, Simulation
from study import io as study_io
from study import layout
from study.runner import INTERRUPTED, Bookkeeping, RunSession, execute_run
from study.spec import parse_spec

SPEC = """
[campaign]
name = "mid"
[scene]
n_particles = 2000
packing_fraction = 0.25
tc = 1e-5
equilibrate = 5
[grid]
restitution = [0.6]
[sampling]
tau_min = 1.0
tau_max = 300.0
samples = 3
[probes]
names = ["energy", "clusters"]
[checkpoint]
interval = 1e9
"""


class Interrupt(Exception):
    pass


def _sim():
    sim = Simulation(Scene(2000, packing_fraction=0.25, restitution=0.6, tc=1e-5, seed=3))
    sim.equilibrate(5)
    return sim


def test_stopping_at_a_synchronisation_is_neutral_and_an_intermediate_stop_is_not(tmp_path):
    sc = Scene(2000, packing_fraction=0.25, restitution=0.6, tc=1e-5, seed=3)
    t_end = float(sc.t_of(300.0))
    straight = _sim()
    straight.advance_to(t_end)
    stopped = _sim()
    for f in (0.13, 0.5, 0.77):
        stopped.advance_to(f * t_end)
    stopped.advance_to(t_end)
    assert stopped.collisions > 0
    assert not np.array_equal(straight.positions, stopped.positions)  # why the runner does not do this

    hooked = _sim()
    syncs = []

    def save(sim):
        syncs.append(sim.t)
        sim.save_checkpoint(tmp_path / f"sync{len(syncs)}.h5")

    hooked.advance_to(t_end, on_sync=save)
    assert len(syncs) >= 2 and all(0 < t < t_end for t in syncs)
    np.testing.assert_array_equal(hooked.positions, straight.positions)
    for j in range(1, len(syncs) + 1):
        resumed = Simulation.from_checkpoint(tmp_path / f"sync{j}.h5")
        resumed.advance_to(t_end)
        assert resumed.collisions == straight.collisions and resumed.t == straight.t
        np.testing.assert_array_equal(resumed.positions, straight.positions)
        np.testing.assert_array_equal(resumed.velocities, straight.velocities)


def test_a_run_killed_inside_a_sample_interval_resumes_from_there_bit_for_bit(tmp_path, monkeypatch):
    (run,) = parse_spec(SPEC, "mid.toml").runs
    ref, cut = _dirs(tmp_path, "ref", "cut")
    execute_run(run, ref)  # no checkpoints (interval 1e9)

    every = dataclasses.replace(run, checkpoint_interval=0.0)
    original = RunSession.at_sync
    calls = []

    def checkpoint_then_die(self, advance_start):
        stop = original(self, advance_start)
        calls.append(self.sim.t)
        if len(calls) == 2:
            raise Interrupt  # a kill right after the second checkpoint inside an interval
        return stop

    monkeypatch.setattr(RunSession, "at_sync", checkpoint_then_die)
    with pytest.raises(Interrupt):
        execute_run(every, cut)
    monkeypatch.setattr(RunSession, "at_sync", original)

    ckpt = layout.checkpoint_file(cut, run.run_id)
    saved = Simulation.from_checkpoint(ckpt)
    bk = Bookkeeping.from_extra(saved.checkpoint_extra)
    grid = run.scene().t_of(run.tau_grid())
    assert grid[bk.k] < saved.t < grid[bk.k + 1], "the checkpoint is not inside a sample interval"
    assert saved.t == calls[-1]

    rec = execute_run(every, cut)
    assert rec.resumed == 1 and rec.samples_done == len(grid)
    _same_series(ref, cut, run)


def test_a_stop_requested_inside_a_sample_interval_checkpoints_there_and_resumes_bit_for_bit(tmp_path):
    """SIGTERM's path (RunSession.should_stop) does not wait for the next sample: the engine stops at
    its next synchronisation, the run is checkpointed there and comes back pending; resumed, it gives
    the uninterrupted run file bit for bit."""
    (run,) = parse_spec(SPEC, "mid.toml").runs
    ref, cut = _dirs(tmp_path, "ref", "cut")
    execute_run(run, ref)
    grid = run.scene().t_of(run.tau_grid())
    polls = []

    def should_stop():  # asked for once the last sample interval is under way
        t = session.sim.t if session.sim is not None else -1.0
        polls.append(t)
        return t > grid[-2]

    session = RunSession(run, cut, should_stop=should_stop)
    rec = session.execute()
    assert rec.status == "pending" and rec.stop_reason == INTERRUPTED
    ckpt = layout.checkpoint_file(cut, run.run_id)
    saved = Simulation.from_checkpoint(ckpt)
    bk = Bookkeeping.from_extra(saved.checkpoint_extra)
    assert bk.k == len(grid) - 2 and rec.samples_done == len(grid) - 1
    assert grid[-2] < saved.t < grid[-1], "not stopped inside the sample interval"
    assert saved.t == polls[-1] and sum(t > grid[-2] for t in polls) == 1  # stopped at the first sync
    assert saved.collisions == rec.collisions == session.sim.collisions  # nothing run after it
    assert not layout.run_file(cut, run.run_id).exists()

    reports = []
    done = execute_run(run, cut, progress=reports.append)
    assert done.status == "done" and done.resumed == 1 and not ckpt.exists()
    # the resumed session reports where it resumed before it advances (the catalogue's progress)
    assert reports[0].k == bk.k and reports[0].fraction > 0 and reports[0].attempt_collisions == 0
    assert reports[0].collisions == bk.equilibration_collisions + saved.collisions
    _same_series(ref, cut, run)


def test_a_run_resumed_inside_a_sample_interval_checks_its_budgets_where_the_uninterrupted_run_did(tmp_path):
    """The [stop] budgets are checked at sample times. A run resumed inside interval k (from a
    checkpoint there) must not check them again before sample k: with a collision budget that the
    stop state already exceeds but sample k - 1 did not, it goes on to sample k as the uninterrupted
    run does, and the two run files are the same bit for bit."""
    (free,) = parse_spec(SPEC, "mid.toml").runs
    (probe,) = _dirs(tmp_path, "probe")
    execute_run(free, probe)
    counts = study_io.read_run(layout.run_file(probe, free.run_id))["variables"]["collisions"]
    budget = int(counts[-2]) + 1  # above sample -2's count: the uninterrupted run reaches sample -1
    (run,) = parse_spec(SPEC + f"[stop]\ncollisions = {budget}\n", "mid.toml").runs
    ref, cut = _dirs(tmp_path, "ref", "cut")
    done = execute_run(run, ref)
    assert done.samples_done == len(counts) and done.stop_reason == "tau_max"
    grid = run.scene().t_of(run.tau_grid())

    def should_stop():  # the last interval is under way
        return session.sim is not None and session.sim.t > grid[-2]

    session = RunSession(run, cut, should_stop=should_stop)
    assert session.execute().status == "pending"
    saved = Simulation.from_checkpoint(layout.checkpoint_file(cut, run.run_id))
    assert grid[-2] < saved.t < grid[-1] and saved.collisions >= budget  # past the budget already
    resumed = execute_run(run, cut)
    assert resumed.stop_reason == "tau_max" and resumed.samples_done == len(counts)
    _same_series(ref, cut, run)


def test_a_stop_on_the_way_to_a_fixed_counting_window_resumes_bit_for_bit(tmp_path):
    """A probe's fixed-length window (collision_counts, window = "fixed") stops the engine at its
    start; a stop asked for before that start is made there and then, checkpointed, and the resumed
    run finds the same window start: the same run file bit for bit."""
    text = SPEC.replace('names = ["energy", "clusters"]', 'names = ["energy", "collision_counts"]')
    text += '[probes.collision_counts]\nwindow = "fixed"\ndtau = 1.0\n'
    (run,) = parse_spec(text, "mid.toml").runs
    ref, cut = _dirs(tmp_path, "ref", "cut")
    execute_run(run, ref)
    tau = run.tau_grid()
    grid = run.scene().t_of(tau)
    t_open = float(run.scene().t_of(tau[-1] - 1.0))  # the last window's start

    def should_stop():  # on the way from the second-last sample to the last window
        return session.sim is not None and session.sim.t > grid[-2]

    session = RunSession(run, cut, should_stop=should_stop)
    assert session.execute().status == "pending"
    saved = Simulation.from_checkpoint(layout.checkpoint_file(cut, run.run_id))
    assert grid[-2] < saved.t < t_open, "not stopped before the window opened"
    assert execute_run(run, cut).resumed == 1
    _same_series(ref, cut, run)


def test_a_checkpoint_is_due_one_chance_before_the_interval_would_pass(monkeypatch):
    """Chances every 3 s, interval 10 s: checkpoints at 9 and 18 s (waiting for 12 s would lose more
    than the interval), never more than 10 s of work behind."""
    import study.runner as runner_module

    (run,) = parse_spec(SPEC, "mid.toml").runs
    clock = [0.0]

    class FakeTime:
        @staticmethod
        def perf_counter():
            return clock[0]

    monkeypatch.setattr(runner_module, "time", FakeTime)
    session = RunSession(dataclasses.replace(run, checkpoint_interval=10.0), "unused")
    session.last_checkpoint = session.last_chance = 0.0
    taken = []
    for t in range(3, 31, 3):
        clock[0] = float(t)
        if session.checkpoint_due():
            taken.append(t)
            session.last_checkpoint = clock[0]
    assert taken == [9, 18, 27]
    clock[0] = 57.0  # a chance after a long gap: overdue
    assert session.checkpoint_due()
