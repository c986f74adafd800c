"""SIGTERM (a batch system's time limit) on a two-rank campaign: nothing is lost, the job exits with
the documented "resubmit me" code, and a second ``study run`` finishes it with the results of an
uninterrupted campaign, bit for bit.

The measurements (time from SIGTERM to exit, samples redone) are printed; run with ``-s`` to see them.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mpi_support import TIMEOUT, clean_env, kill_tree, run_study, study_cmd
from test_campaign_mpi import catalogue_rows, snapshot_files, write_spec

from solver import Simulation
from study import catalogue as cat
from study import layout
from study.coordinator import EXIT_RESUBMIT
from study.runner import INTERRUPTED, Bookkeeping, execute_run
from study.spec import load_spec

pytestmark = pytest.mark.mpi

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
import compare_runs  # noqa: E402

#: Attributes that differ by design between an interrupted + resumed run and an uninterrupted one.
PER_ATTEMPT = {"resumed", "attempts"}


def assert_resumed_runs_equal_uninterrupted_ones(out: Path, runs: dict, labels, ref: Path) -> None:
    """Each run of *labels* (interrupted by the signal, resumed, done in *out*) against the same run
    made uninterrupted in this process (:func:`study.runner.execute_run`, as a one-process `study
    run` makes it): the run files are the same bit for bit, but for the per-attempt attributes. Only
    these runs: the others ran once, without a signal, as in tests/mpi/test_campaign_mpi.py."""
    (ref / "runs").mkdir(parents=True)
    by_label = {r.label: r for r in runs.values()}
    for label in labels:
        run = by_label[label]
        execute_run(run, ref)
        diffs = compare_runs.compare_files(
            layout.run_file(ref, run.run_id),
            layout.run_file(out, run.run_id),
            compare_runs.VOLATILE | PER_ATTEMPT,
        )
        assert not diffs, (label, diffs)


def checkpoint_sample(path: Path) -> int:
    """The sample index k saved in a run's checkpoint (its :class:`study.runner.Bookkeeping`)."""
    return Bookkeeping.from_extra(Simulation.from_checkpoint(path).checkpoint_extra).k


def samples_reached(run, fraction: float) -> int:
    """The last sample k whose expected cost fraction is <= *fraction* (the catalogue's progress;
    -1: equilibrating)."""
    total = run.expected_cost()
    fractions = [run.expected_cost(t) / total for t in run.tau_grid()]
    return max((k for k, f in enumerate(fractions) if 0 < fraction and f <= fraction + 1e-12), default=-1)


def wait_for_a_run_in_flight(job, out: Path, runs: dict, require_done: bool = True) -> dict:
    """Poll the catalogue until a run is done (if *require_done*) and another one is in flight with
    its first sample (tau = 0, after the equilibration) taken; return ``{run_id: last sample reached}``
    of the runs in flight (from the catalogue's progress, which lags the runs by up to ~2 s: a lower
    bound)."""
    catalogue = out / cat.CATALOGUE_NAME
    deadline = time.monotonic() + TIMEOUT
    while True:
        assert time.monotonic() < deadline, "no run finished and none got past its first sample"
        if job.poll() is not None:
            err = job.stderr.read() if job.stderr else ""
            pytest.fail(
                f"campaign ended before the signal: {err.decode() if isinstance(err, bytes) else err}"
            )
        if catalogue.exists():
            try:
                rows, _ = catalogue_rows(out)
            except cat.CatalogueError:  # being created
                rows = []
            done = [r for r in rows if r.status == "done"]
            running = [r for r in rows if r.status == "running"]
            flying = {r.run_id: samples_reached(runs[r.run_id], r.progress or 0.0) for r in running}
            # one far from its end (the catalogue lags by ~2 s): still in flight when the signal arrives
            if (done or not require_done) and any(
                flying[r.run_id] >= 0 and (r.progress or 0.0) < 0.45 for r in running
            ):
                return flying
        time.sleep(0.05)


def test_sigterm_checkpoints_runs_in_flight_and_resume_gives_the_uninterrupted_results(tmp_path):
    # checkpoint interval 600 s: no periodic checkpoint in this test, every checkpoint is SIGTERM's
    # N = 16000, tau to 600: a run lasts several seconds, longer than the catalogue lags behind it
    # (~2 s), so the signal can find one far from its end even on a fast, quiet machine
    spec = write_spec(tmp_path, n=16000, seeds=2, tau_max=600.0, samples=16, interval=600.0)
    runs = {r.run_id: r for r in load_spec(spec).runs}
    ref, out = tmp_path / "ref", tmp_path / "out"

    job = subprocess.Popen(
        study_cmd("run", spec, "--out", out),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=clean_env(),
        start_new_session=True,
    )
    try:
        flying = wait_for_a_run_in_flight(job, out, runs)
        done_before = snapshot_files(out)
        t_signal, t_signal_unix = time.monotonic(), time.time()
        os.kill(job.pid, signal.SIGTERM)  # to mpiexec, as Slurm's trap in the batch script does
        try:
            rc = job.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail("the job did not exit within 60 s of SIGTERM")
        t_exit = time.monotonic() - t_signal
        stderr = job.stderr.read().decode()
    finally:
        if job.poll() is None:
            kill_tree(job)
        job.stderr.close()

    assert rc == EXIT_RESUBMIT, f"exit code {rc}, expected {EXIT_RESUBMIT}:\n{stderr}"
    assert "stopped by SIGTERM" in stderr and "Traceback" not in stderr, stderr
    rows, meta = catalogue_rows(out)
    assert meta["ranks"] == 2
    by_id = {r.run_id: r for r in rows}
    assert not [r.label for r in rows if r.status in ("failed", "running")], (
        "a run was failed or left running"
    )
    # nothing lost: what was done is still done, untouched
    assert done_before and snapshot_files(out).items() >= done_before.items()
    for name in done_before:
        assert by_id[name.split(".")[0]].status == "done"
    # every run in flight at the signal was checkpointed at (or after) the last sample it had reported
    redone = {}
    for rid, k_signal in flying.items():
        row = by_id[rid]
        ckpt = layout.checkpoint_file(out, rid)
        if row.status == "done":  # it reached its last sample before it could stop
            continue
        assert row.status == "pending" and row.stop_reason == INTERRUPTED, row
        assert ckpt.exists(), f"{row.label}: interrupted without a checkpoint"
        k_ckpt = checkpoint_sample(ckpt)
        assert k_ckpt >= k_signal, f"{row.label}: checkpoint at sample {k_ckpt} < {k_signal} reached"
        # written after the signal (no periodic checkpoints here): it holds the step in progress at
        # the signal; and the session ended right there (no work done after it, none to redo)
        assert ckpt.stat().st_mtime >= t_signal_unix - 0.01
        assert row.samples_done == k_ckpt + 1
        assert Simulation.from_checkpoint(ckpt).collisions == row.collisions
        redone[row.label] = (k_signal, k_ckpt, round(ckpt.stat().st_mtime - t_signal_unix, 2))
    assert redone, "no run in flight was checkpointed"
    assert t_exit < 30.0, f"{t_exit:.1f} s from SIGTERM to exit"
    print(
        f"\nSIGTERM -> exit: {t_exit:.2f} s; runs in flight: label: (last sample in the catalogue at "
        f"the signal, sample checkpointed, checkpoint written s after the signal): {redone}; "
        "samples redone on resume: 0"
    )

    p = run_study("run", spec, "--out", out)
    assert p.returncode == 0, p.stderr
    rows, _ = catalogue_rows(out)
    assert len(rows) == len(runs) and all(r.status == "done" for r in rows)
    after = snapshot_files(out)
    for name, stamp in done_before.items():  # finished before the signal: never done again
        assert after[name] == stamp, name
    from study import io as study_io

    for label in redone:
        rid = next(r.run_id for r in rows if r.label == label)
        assert study_io.read_run(cat.run_file(out, rid))["attrs"]["resumed"] == 1, label
    assert_resumed_runs_equal_uninterrupted_ones(out, runs, redone, ref)


FAKE_SBATCH = """#!/bin/bash
echo "$*" >> "{log}"
echo 4243
"""


def test_the_slurm_template_resubmits_itself_on_the_time_limit_signal_only(tmp_path):
    """jobs/slurm/campaign.sbatch outside Slurm: a fake `sbatch` on PATH logs its arguments. USR1
    (Slurm's --signal=B:USR1@...) -> the runs are checkpointed, exit 75, one resubmission with a
    dependency on this job; TERM (scancel) -> checkpointed, no resubmission; the resubmission cap
    holds; the last job completes the campaign and submits nothing."""
    # 6 runs, so that the third signal still finds runs left to do on a quick machine
    spec = write_spec(tmp_path, n=20000, seeds=3, tau_max=300.0, samples=16, interval=600.0)
    runs = {r.run_id: r for r in load_spec(spec).runs}
    out = tmp_path / "out"
    bindir = tmp_path / "bin"
    bindir.mkdir()
    log = tmp_path / "sbatch.log"
    (bindir / "sbatch").write_text(FAKE_SBATCH.format(log=log))
    (bindir / "sbatch").chmod(0o755)
    script = ROOT / "jobs" / "slurm" / "campaign.sbatch"

    def job(resubmits: int, max_resubmits: int = 20):
        env = clean_env(
            PATH=f"{bindir}:{os.environ['PATH']}",
            SLURM_JOB_ID="4242",
            SLURM_NTASKS="2",
            SLURM_SUBMIT_DIR=str(tmp_path),
            SPEC=str(spec),
            OUT=str(out),
            VENV=sys.prefix,
            STUDY_RESUBMITS=str(resubmits),
            MAX_RESUBMITS=str(max_resubmits),
        )
        return subprocess.Popen(
            ["bash", str(script)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            start_new_session=True,
        )

    def interrupt(sig, resubmits, max_resubmits=20):
        p = job(resubmits, max_resubmits)
        try:
            wait_for_a_run_in_flight(p, out, runs, require_done=False)
            os.kill(p.pid, sig)  # to the batch shell, as Slurm does
            rc = p.wait(timeout=60)
            return rc, p.stderr.read().decode() + p.stdout.read().decode()
        finally:
            if p.poll() is None:
                kill_tree(p)
            p.stdout.close()
            p.stderr.close()

    def submitted():
        return log.read_text().splitlines() if log.exists() else []

    rc, text = interrupt(signal.SIGTERM, 0)  # scancel
    assert rc == EXIT_RESUBMIT and "no resubmission" in text and submitted() == [], text
    rc, text = interrupt(signal.SIGUSR1, 1, max_resubmits=1)  # the cap is reached
    assert rc == EXIT_RESUBMIT and "1 resubmissions done" in text and submitted() == [], text
    rc, text = interrupt(signal.SIGUSR1, 1)  # the time limit
    assert rc == EXIT_RESUBMIT and "resubmitted as job 4243" in text, text
    assert submitted() == [f"--parsable --dependency=afterany:4242 --export=ALL,STUDY_RESUBMITS=2 {script}"]
    rows, _ = catalogue_rows(out)
    assert not [r for r in rows if r.status in ("failed", "running")]
    assert any(r.status == "pending" for r in rows)  # work left for the resubmitted job

    p = job(2)  # the resubmitted job finishes the campaign
    try:
        rc = p.wait(timeout=TIMEOUT)
        text = p.stderr.read().decode() + p.stdout.read().decode()
    finally:
        if p.poll() is None:
            kill_tree(p)
        p.stdout.close()
        p.stderr.close()
    assert rc == 0 and "is complete" in text, text
    assert len(submitted()) == 1
    rows, _ = catalogue_rows(out)
    assert len(rows) == len(runs) and all(r.status == "done" for r in rows)
