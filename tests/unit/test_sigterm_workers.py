"""SIGTERM on ``study run --workers 2`` (local helper processes, no MPI) behaves as under MPI
(tests/mpi/test_sigterm_mpi.py): every run in flight is checkpointed at its last sample, the catalogue
is written, the exit code is the documented "resubmit me" 75, and a second ``study run --workers 2``
finishes the campaign with the results of an uninterrupted campaign, bit for bit.

The measurements (time from SIGTERM to exit, samples redone) are printed; run with ``-s`` to see them.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "mpi"))

import pytest  # noqa: E402
from mpi_support import TIMEOUT, clean_env, kill_tree, study_cmd  # noqa: E402
from test_campaign_mpi import catalogue_rows, snapshot_files, write_spec  # noqa: E402
from test_sigterm_mpi import (  # noqa: E402
    assert_resumed_runs_equal_uninterrupted_ones,
    checkpoint_sample,
    wait_for_a_run_in_flight,
)

from solver import Simulation  # noqa: E402
from study import catalogue as cat  # noqa: E402
from study import io as study_io  # noqa: E402
from study import layout  # noqa: E402
from study.coordinator import EXIT_RESUBMIT  # noqa: E402
from study.runner import INTERRUPTED  # noqa: E402
from study.spec import load_spec  # noqa: E402


def _run(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        study_cmd(*args, ranks=None), capture_output=True, text=True, timeout=TIMEOUT, env=clean_env()
    )


def test_sigterm_on_local_workers_checkpoints_runs_in_flight_and_resume_is_bit_for_bit(tmp_path):
    # checkpoint interval 600 s: no periodic checkpoint, every checkpoint here is SIGTERM's
    # N = 16000, tau to 600: a run lasts several seconds even on a fast, quiet machine, longer than the
    # catalogue lags behind it (~2 s), so the signal can find one far from its end (with N = 8000 and tau
    # to 300 the whole campaign once took 3 s on the CI machine and ended before the signal)
    spec = write_spec(tmp_path, n=16000, seeds=2, tau_max=600.0, samples=16, interval=600.0)
    runs = {r.run_id: r for r in load_spec(spec).runs}
    ref, out = tmp_path / "ref", tmp_path / "out"

    job = subprocess.Popen(
        study_cmd("run", spec, "--out", out, "--workers", 2, ranks=None),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=clean_env(),
        start_new_session=True,
    )
    try:
        flying = wait_for_a_run_in_flight(job, out, runs)
        done_before = snapshot_files(out)
        t_signal, t_signal_unix = time.monotonic(), time.time()
        os.kill(job.pid, signal.SIGTERM)  # to the coordinating process only, as a batch script's trap
        try:
            rc = job.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail("study run --workers did not exit within 60 s of SIGTERM")
        t_exit = time.monotonic() - t_signal
        stderr = job.stderr.read().decode()
    finally:
        if job.poll() is None:
            kill_tree(job)
        job.stderr.close()

    assert rc == EXIT_RESUBMIT, f"exit code {rc}, expected {EXIT_RESUBMIT}:\n{stderr}"
    assert "stopped by SIGTERM" in stderr and "Traceback" not in stderr, stderr
    rows, meta = catalogue_rows(out)
    assert meta["ranks"] == 2  # two local workers, recorded as ranks 0 and 1
    by_id = {r.run_id: r for r in rows}
    assert not [r.label for r in rows if r.status in ("failed", "running")], "a run failed or is left running"
    assert done_before and snapshot_files(out).items() >= done_before.items()
    leftovers = [p.name for p in (out / "runs").iterdir() if ".tmp" in p.name or p.name.endswith(".part")]
    assert not leftovers, leftovers
    redone = {}
    for rid, k_signal in flying.items():
        row = by_id[rid]
        if row.status == "done":  # reached its last sample before it could stop
            continue
        ckpt = layout.checkpoint_file(out, rid)
        assert row.status == "pending" and row.stop_reason == INTERRUPTED, row
        assert ckpt.exists(), f"{row.label}: interrupted without a checkpoint"
        k_ckpt = checkpoint_sample(ckpt)
        assert k_ckpt >= k_signal, f"{row.label}: checkpoint at sample {k_ckpt} < {k_signal} reached"
        assert ckpt.stat().st_mtime >= t_signal_unix - 0.01  # written on the signal, not before
        assert row.samples_done == k_ckpt + 1
        assert Simulation.from_checkpoint(ckpt).collisions == row.collisions
        redone[row.label] = (k_signal, k_ckpt, round(ckpt.stat().st_mtime - t_signal_unix, 2))
    assert redone, "no run in flight was checkpointed"
    assert t_exit < 30.0, f"{t_exit:.1f} s from SIGTERM to exit"
    print(
        f"\n--workers 2: SIGTERM -> exit: {t_exit:.2f} s; runs in flight: label: (last sample in the "
        f"catalogue at the signal, sample checkpointed, checkpoint written s after the signal): "
        f"{redone}; samples redone on resume: 0"
    )

    p = _run("run", spec, "--out", out, "--workers", 2)
    assert p.returncode == 0, p.stderr
    rows, _ = catalogue_rows(out)
    assert len(rows) == len(runs) and all(r.status == "done" for r in rows)
    after = snapshot_files(out)
    for name, stamp in done_before.items():  # finished before the signal: never done again
        assert after[name] == stamp, name
    for label in redone:
        rid = next(r.run_id for r in rows if r.label == label)
        assert study_io.read_run(cat.run_file(out, rid))["attrs"]["resumed"] == 1, label
    assert_resumed_runs_equal_uninterrupted_ones(out, runs, redone, ref)
