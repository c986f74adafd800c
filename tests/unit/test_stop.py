"""Stopping a campaign without losing work (SIGTERM at a time limit) and the per-run wall-time
override (``study run --wall-time``), on one process with the real engine at tiny N."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from study import catalogue as cat
from study import io as study_io
from study import layout
from study.cli import EXIT_RESUBMIT, main
from study.coordinator import RunExecutor, run_campaign, with_wall_time
from study.runner import INTERRUPTED, Bookkeeping, execute_run
from study.spec import SpecError, parse_spec

SPEC = """
[campaign]
name = "stop"
[scene]
n_particles = 200
equilibrate = 10
[grid]
restitution = [0.8, 0.6]
[sampling]
tau_min = 0.1
tau_max = 10.0
samples = 6
[probes]
names = ["energy", "clusters", "rdf", "collision_counts", "snapshot"]
[probes.rdf]
r_max = 2.0
dr = 0.1
[probes.collision_counts]
count_max = 50
[probes.snapshot]
taus = [1.0, 5.0]
[checkpoint]
interval = 1e9
"""


@pytest.fixture(scope="module")
def runs():
    return parse_spec(SPEC, "stop.toml").runs


def _dirs(tmp_path, *names):
    out = []
    for n in names:
        (tmp_path / n / "runs").mkdir(parents=True)
        out.append(tmp_path / n)
    return out


def _same_series(a_dir, b_dir, run):
    a = study_io.read_run(cat.run_file(a_dir, run.run_id))["variables"]
    b = study_io.read_run(cat.run_file(b_dir, run.run_id))["variables"]
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def _checkpoint_k(path: Path) -> int:
    from solver import Simulation

    return Bookkeeping.from_extra(Simulation.from_checkpoint(path).checkpoint_extra).k


@pytest.mark.parametrize("stop_after", [0, 3])
def test_a_stop_request_checkpoints_at_the_next_sample_and_resumes_bit_for_bit(runs, tmp_path, stop_after):
    """Checkpoint interval 1e9: the only checkpoint is the stop's. Stop requested after sample
    *stop_after* (0: right after the equilibration)."""
    run = runs[0]
    ref, cut = _dirs(tmp_path, "ref", "cut")
    execute_run(run, ref)
    reached = []
    rec = execute_run(
        run,
        cut,
        progress=lambda d: reached.append(d.k),
        should_stop=lambda: bool(reached) and reached[-1] >= stop_after,
    )
    ckpt = layout.checkpoint_file(cut, run.run_id)
    assert rec.status == "pending" and rec.stop_reason == INTERRUPTED
    assert not cat.run_file(cut, run.run_id).exists() and ckpt.exists()
    # stopped at the first sample time after the request: no sample taken after it, none lost
    assert reached[-1] == stop_after and _checkpoint_k(ckpt) == stop_after
    assert rec.samples_done == stop_after + 1 and 0 < rec.progress < 1
    assert rec.attempt_collisions > 0 and rec.collisions >= 0
    rec2 = execute_run(run, cut, attempt=2)
    assert rec2.status == "done" and rec2.resumed == 1 and not ckpt.exists()
    _same_series(ref, cut, run)


def test_a_stop_before_the_run_starts_leaves_it_untouched(runs, tmp_path):
    (cut,) = _dirs(tmp_path, "cut")
    rec = execute_run(runs[0], cut, should_stop=lambda: True)
    assert rec.status == "pending" and rec.stop_reason == INTERRUPTED and rec.samples_done is None
    assert os.listdir(cut / "runs") == []


def _longer(text: str) -> str:
    """Runs of a few seconds (the helper reports progress at most every 0.2 s, the catalogue lags by
    ~1 s), with short sample steps."""
    for a, b in (("n_particles = 200", "n_particles = 4000"), ("tau_max = 10.0", "tau_max = 300.0")):
        text = text.replace(a, b)
    return text.replace("samples = 6", "samples = 20")


def test_sigterm_to_the_helper_process_checkpoints_its_run(tmp_path):
    run = parse_spec(_longer(SPEC), "stop.toml").runs[1]
    ref, cut = _dirs(tmp_path, "ref", "cut")
    execute_run(run, ref)
    ex = RunExecutor(cut, 0, "host").start()
    try:
        ex.submit(run, 1)
        msgs = []
        while not msgs:  # the first report ("equilibrating") comes from inside the run
            msgs += ex.poll(0.05)
        assert ex.busy and msgs[0][0] == "progress", msgs
        ex.interrupt()  # SIGTERM while the run equilibrates or cools
        while ex.busy:
            msgs += ex.poll(0.5)
        rec = msgs[-1][1]
        assert msgs[-1][0] == "result" and rec.status == "pending" and rec.stop_reason == INTERRUPTED
        assert rec.samples_done >= 1 and rec.samples_done < len(run.tau_grid())
        assert layout.checkpoint_file(cut, run.run_id).exists()
    finally:
        ex.close()
    assert execute_run(run, cut).resumed == 1
    _same_series(ref, cut, run)


def _spec_file(tmp_path, extra=""):
    p = tmp_path / "stop.toml"
    p.write_text(SPEC + extra)
    return p


def test_study_run_on_sigterm_exits_with_the_resubmit_code_and_resumes(tmp_path):
    """Serial `study run` (no MPI): SIGTERM mid-run -> exit 75, the catalogue says pending (not
    failed); the same command finishes the campaign with the uninterrupted results."""
    spec = _spec_file(tmp_path)
    spec.write_text(_longer(spec.read_text()))
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert main(["run", str(spec), "--out", str(ref), "--no-progress"]) == 0
    cmd = [sys.executable, "-m", "study.cli", "run", str(spec), "--out", str(out), "--no-progress"]
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PMI_", "PMIX_", "OMPI_", "COOLGAS_"))}
    job = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # a run in flight past its first sample
            rows = []
            if (out / cat.CATALOGUE_NAME).exists():
                try:
                    with cat.Catalogue(out / cat.CATALOGUE_NAME, readonly=True) as c:
                        rows = c.rows()
                except cat.CatalogueError:
                    pass
            # the catalogue lags by ~1 s: a run just started (or far from its end) is still in flight
            if any(r.status == "running" and (r.progress or 0) < 0.45 for r in rows):
                break
            assert job.poll() is None, job.stderr.read()
            time.sleep(0.02)
        job.send_signal(signal.SIGTERM)
        rc = job.wait(timeout=60)
        err = job.stderr.read()
    finally:
        if job.poll() is None:
            job.kill()
            job.wait()
    assert rc == EXIT_RESUBMIT, err
    with cat.Catalogue(out / cat.CATALOGUE_NAME, readonly=True) as c:
        rows = c.rows()
    assert {r.status for r in rows} <= {"done", "pending"}, err
    assert any(r.stop_reason == INTERRUPTED for r in rows), (err, rows)
    assert main(["run", str(spec), "--out", str(out), "--no-progress"]) == 0
    for run in parse_spec(spec.read_text(), str(spec)).runs:
        _same_series(ref, out, run)


def test_wall_time_override_sets_every_runs_budget_and_keeps_the_run_ids(tmp_path):
    spec = parse_spec(SPEC, "stop.toml")
    tight = with_wall_time(spec, 1e-6)
    assert [r.run_id for r in tight.runs] == [r.run_id for r in spec.runs]
    assert tight.stop.wall_time == 1e-6 and all(r.stop.wall_time == 1e-6 for r in tight.runs)
    with pytest.raises(SpecError, match="wall_time override"):
        with_wall_time(spec, -1.0)
    res = run_campaign(
        _spec_file(tmp_path), tmp_path / "out", in_process=True, wall_time=1e-6, show_progress=False
    )
    assert res.exit_code == 0
    with cat.Catalogue(tmp_path / "out" / cat.CATALOGUE_NAME, readonly=True) as c:
        rows = c.rows()
    # the budget is checked before each sample after tau = 0: every run ends after its first sample
    assert len(rows) == 2 and all(r.stop_reason == "wall_time" and r.samples_done == 1 for r in rows)


@pytest.mark.parametrize("bad", ["0", "-5", "nan", "soon"])
def test_wall_time_option_rejects_what_is_not_a_positive_duration(tmp_path, capsys, bad):
    with pytest.raises(SystemExit) as exc:
        main(["run", str(_spec_file(tmp_path)), "--wall-time", bad])
    assert exc.value.code == 2 and "--wall-time" in capsys.readouterr().err


def test_run_help_documents_every_exit_code(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = capsys.readouterr().out
    for code in ("0", "1", "2", "3", str(EXIT_RESUBMIT)):
        assert f"\n  {code} " in text
    assert "SIGTERM" in text and "--wall-time" in text


def test_study_run_ranks_passes_wall_time_and_sigterm_on_to_mpiexec(tmp_path, monkeypatch):
    """`study run --ranks N` starts mpiexec itself: --wall-time goes on its command line, and SIGTERM
    to `study` (a batch script's trap) goes on to mpiexec, whose exit code it returns."""
    from study import cli

    seen = {"signals": []}

    class FakeJob:  # the launched mpiexec: the time limit's SIGTERM arrives while study waits
        def __init__(self, cmd):
            seen["cmd"] = cmd

        def send_signal(self, sig):
            seen["signals"].append(sig)

        def wait(self):
            os.kill(os.getpid(), signal.SIGTERM)
            return EXIT_RESUBMIT if seen["signals"] else 0

    monkeypatch.setattr(cli.subprocess, "Popen", FakeJob)
    before = signal.getsignal(signal.SIGTERM)
    rc = main(
        [
            "run",
            str(_spec_file(tmp_path)),
            "--out",
            str(tmp_path / "o"),
            "--ranks",
            "2",
            "--wall-time",
            "3600",
        ]
    )
    assert rc == EXIT_RESUBMIT and seen["signals"] == [signal.SIGTERM]
    assert seen["cmd"][-2:] == ["--wall-time", "3600.0"]
    assert signal.getsignal(signal.SIGTERM) is before  # restored
