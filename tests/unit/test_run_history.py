"""The ``history`` of a run file: one line per session of the run (study/runner.py).

A run interrupted at a checkpoint and resumed (once or more) gets a line for every session: when it
began, the coolgas version and commit, host and rank, the attempt, and from which sample it
continued. The data stay bit for bit those of an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import re

import netCDF4
import pytest
from test_stop import _dirs, _same_series

from solver import Simulation
from study import catalogue as cat
from study import io as study_io
from study import layout
from study.runner import Bookkeeping, execute_run
from study.spec import parse_spec

SPEC = """
[campaign]
name = "history"
[scene]
n_particles = 200
equilibrate = 10
[grid]
restitution = [0.8]
[sampling]
tau_min = 0.1
tau_max = 10.0
samples = 6
[probes]
names = ["energy", "clusters"]
[checkpoint]
interval = 1e9
"""

LINE = re.compile(r"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ): (.+)")


@pytest.fixture(scope="module")
def run():
    return parse_spec(SPEC, "history.toml").runs[0]


def _history(directory, run) -> list[str]:
    with netCDF4.Dataset(cat.run_file(directory, run.run_id)) as ds:
        return str(ds.getncattr("history")).splitlines()


def _stopped_after(run, directory, k, attempt):
    """A session of *run* stopped (checkpointed) right after sample *k*."""
    reached = []
    rec = execute_run(
        run,
        directory,
        attempt=attempt,
        host="hostA",
        progress=lambda d: reached.append(d.k),
        should_stop=lambda: bool(reached) and reached[-1] >= k,
    )
    assert rec.status == "pending" and layout.checkpoint_file(directory, run.run_id).exists()
    return rec


def test_a_run_in_one_session_has_one_line(run, tmp_path):
    (d,) = _dirs(tmp_path, "one")
    execute_run(run, d, host="hostA", rank=2)
    [line] = _history(d, run)
    when, text = LINE.fullmatch(line).groups()
    version = study_io.provenance()["coolgas_version"]
    assert text.startswith(f"coolgas {version} (commit ")
    assert "`study run` on hostA (rank 2), attempt 1, from the start" in text


def test_a_run_resumed_twice_has_a_line_per_session(run, tmp_path):
    ref, cut = _dirs(tmp_path, "ref", "cut")
    execute_run(run, ref)
    _stopped_after(run, cut, 1, attempt=1)
    _stopped_after(run, cut, 3, attempt=2)
    rec = execute_run(run, cut, attempt=3, host="hostB")
    assert rec.status == "done" and rec.resumed == 2
    lines = _history(cut, run)
    assert len(lines) == 3 and all(LINE.fullmatch(x) for x in lines), lines
    tau = run.tau_grid()
    n = len(tau) - 1
    assert lines[0].endswith("on hostA (rank 0), attempt 1, from the start")
    assert lines[1].endswith(
        f"on hostA (rank 0), attempt 2, resumed after sample 1 of {n} (tau = {tau[1]:.6g})"
    )
    assert lines[2].endswith(
        f"on hostB (rank 0), attempt 3, resumed after sample 3 of {n} (tau = {tau[3]:.6g})"
    )
    times = [LINE.fullmatch(x).group(1) for x in lines]
    assert times == sorted(times)
    _same_series(ref, cut, run)  # the history is metadata: the data are those of one session


def test_a_checkpoint_without_session_lines_still_gives_every_session_a_line(run, tmp_path):
    (d,) = _dirs(tmp_path, "old")
    _stopped_after(run, d, 2, attempt=1)
    ckpt = layout.checkpoint_file(d, run.run_id)
    sim = Simulation.from_checkpoint(ckpt)
    bk = Bookkeeping.from_extra(sim.checkpoint_extra)
    assert bk.history.count("\n") == 0 and "attempt 1, from the start" in bk.history
    # the bookkeeping as an earlier version wrote it: no session lines
    older = dict(sim.checkpoint_extra)
    older.update(dataclasses.replace(bk, history="").to_extra())
    sim.save_checkpoint(ckpt, extra=older)
    execute_run(run, d, attempt=2)
    lines = _history(d, run)
    assert len(lines) == 2 and all(LINE.fullmatch(x) for x in lines), lines
    assert "1 earlier session(s) (not recorded" in lines[0]
    assert lines[0].startswith(study_io.utc_time(bk.start_time))
    assert "attempt 2, resumed after sample 2" in lines[1]
