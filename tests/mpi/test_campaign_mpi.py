"""Campaigns on two real MPI ranks (mpiexec -n 2 python -m mpi4py -m study.cli ...).

Each test fails when the job runs on one rank only: the catalogue must record two ranks and runs
done by both of them.
"""

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mpi_support import MPIEXEC, TIMEOUT, clean_env, kill_tree, run_study, study_cmd

from study import catalogue as cat
from study import io as study_io
from study.spec import load_spec

pytestmark = pytest.mark.mpi

SPEC = """
[campaign]
name = "mpi"
[scene]
n_particles = {n}
equilibrate = 10
[grid]
restitution = [0.9, 0.7]
seed = {{ start = 0, count = {seeds} }}
{extra}
[sampling]
tau_min = 0.1
tau_max = {tau_max}
samples = {samples}
[probes]
names = ["energy", "clusters", "rdf", "collision_counts", "snapshot"]
[probes.rdf]
r_max = 2.0
dr = 0.1
[probes.collision_counts]
count_max = 50
[probes.snapshot]
taus = [1.0]
[checkpoint]
interval = {interval}
"""


def write_spec(tmp_path, n=300, seeds=2, tau_max=20.0, samples=8, interval=600.0, extra=""):
    p = tmp_path / "spec.toml"
    p.write_text(
        SPEC.format(n=n, seeds=seeds, tau_max=tau_max, samples=samples, interval=interval, extra=extra)
    )
    return p


def catalogue_rows(out):
    with cat.Catalogue(Path(out) / cat.CATALOGUE_NAME, readonly=True) as c:
        return c.rows(), c.meta()


def assert_two_ranks_worked(rows, meta, statuses=("done",)):
    assert meta["ranks"] == 2, "the job did not run on two MPI ranks"
    ranks = {r.rank for r in rows if r.status in statuses}
    assert ranks == {0, 1}, (
        f"runs ({'/'.join(statuses)}) were handled by ranks {ranks}, expected both 0 and 1"
    )


def test_two_rank_campaign_completes_and_files_match_the_catalogue(tmp_path):
    spec = write_spec(tmp_path)
    out = tmp_path / "out"
    p = run_study("run", spec, "--out", out)
    assert p.returncode == 0, p.stderr
    assert "4/4 runs done" in p.stderr and "on 2 ranks" in p.stderr
    rows, meta = catalogue_rows(out)
    assert_two_ranks_worked(rows, meta)
    runs = load_spec(spec).runs
    assert {r.run_id for r in rows} == {r.run_id for r in runs}
    assert all(r.status == "done" and r.attempts == 1 for r in rows)
    files = sorted(p.name for p in (out / "runs").iterdir())
    assert files == sorted(f"{r.run_id}.nc" for r in runs)  # no .part, no checkpoints left
    for row in rows:
        path = out / row.path
        summary = study_io.read_run_summary(path)
        assert summary is not None and summary["run_id"] == row.run_id
        assert summary["rank"] == row.rank and summary["final_collisions"] == row.collisions
    # the files are the truth: a rebuilt catalogue agrees with the one the coordinator wrote
    assert run_study("reindex", out, ranks=None).returncode == 0
    rebuilt, _ = catalogue_rows(out)
    key = lambda r: (r.run_id, r.status, r.rank, r.collisions, r.path)  # noqa: E731
    assert sorted(map(key, rebuilt)) == sorted(map(key, rows))


def snapshot_files(out):
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "runs").glob("*.nc")}


def test_sigkill_midway_then_resume_gives_the_uninterrupted_results(tmp_path):
    spec = write_spec(tmp_path, n=1000, seeds=3, tau_max=100.0, samples=16, interval=0.0)
    runs = load_spec(spec).runs
    ref, out = tmp_path / "ref", tmp_path / "out"
    p = run_study("run", spec, "--out", ref, ranks=None)  # uninterrupted, one process, no MPI
    assert p.returncode == 0, p.stderr

    job = subprocess.Popen(
        study_cmd("run", spec, "--out", out),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=clean_env(),
        start_new_session=True,
    )
    deadline = time.monotonic() + TIMEOUT
    try:
        while time.monotonic() < deadline:  # kill once a run is done and another is mid-way
            done = (
                {p.name.split(".")[0] for p in (out / "runs").glob("*.nc")}
                if (out / "runs").is_dir()
                else set()
            )
            ckpts = {p.name.split(".")[0] for p in (out / "runs").glob("*.ckpt.h5")} if done else set()
            if done and ckpts - done:
                break
            assert job.poll() is None, (
                "campaign ended before it could be killed: " + job.stderr.read().decode()
            )
            time.sleep(0.005)
        else:
            pytest.fail("no run finished in time")
    finally:
        kill_tree(job)
        job.stderr.close()
    before = snapshot_files(out)
    assert 0 < len(before) < len(runs)
    assert all(study_io.is_complete(out / "runs" / name) for name in before)
    killed_rows, _ = catalogue_rows(out)  # may lag the files; never ahead of them
    for row in killed_rows:
        if row.status == "done":
            assert study_io.is_complete(out / row.path), row.label

    p = run_study("run", spec, "--out", out)
    assert p.returncode == 0, p.stderr
    rows, meta = catalogue_rows(out)
    assert meta["ranks"] == 2
    assert all(r.status == "done" for r in rows) and len(rows) == len(runs)
    after = snapshot_files(out)
    for name, stamp in before.items():  # finished before the kill: never done again
        assert after[name] == stamp, name
    attempts = {r.run_id: r.attempts for r in rows}
    assert all(attempts[name.split(".")[0]] == 1 for name in before)
    resumed = [study_io.read_run(out / "runs" / n)["attrs"]["resumed"] for n in after if n not in before]
    assert max(resumed) >= 1, "no run continued from its checkpoint"
    assert not list((out / "runs").glob("*.part")) and not list((out / "runs").glob("*.ckpt.h5"))
    for run in runs:  # same values as the uninterrupted campaign, bit for bit
        a = study_io.read_run(cat.run_file(ref, run.run_id))["variables"]
        b = study_io.read_run(cat.run_file(out, run.run_id))["variables"]
        assert a.keys() == b.keys()
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=f"{run.label}: {name}")


def test_failing_runs_are_isolated_and_the_exit_code_is_nonzero(tmp_path):
    extra = "[[runs]]\npacking_fraction = 0.95\n[[runs]]\nseed = 7\n"
    spec = write_spec(tmp_path, extra=extra)
    out = tmp_path / "out"
    # `study run --ranks 2` starts mpiexec itself; runs[1] kills its helper process (test hook)
    p = subprocess.run(
        [sys.executable, "-m", "study.cli", "run", str(spec), "--out", str(out), "--ranks", "2"],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        env=clean_env(COOLGAS_TEST_CRASH_LABEL="runs[1]"),
    )
    assert p.returncode == 1, p.stderr
    assert "4/6 runs done, 2 FAILED" in p.stderr
    rows, meta = catalogue_rows(out)
    # both ranks handled runs, done or failed: the rank whose helper process was killed respawns it,
    # and on a loaded machine rank 0 may finish every remaining run meanwhile (seen once, session 19)
    assert_two_ranks_worked(rows, meta, statuses=("done", "failed"))
    by_label = {r.label: r for r in rows}
    assert by_label["runs[0]"].status == "failed"
    assert "Scene.packing_fraction = 0.95 is invalid" in by_label["runs[0]"].error
    assert "Traceback" in by_label["runs[0]"].error
    assert by_label["runs[1]"].status == "failed" and "died" in by_label["runs[1]"].error
    assert sum(r.status == "done" for r in rows) == 4
    s = run_study("status", out, ranks=None)
    assert s.returncode == 1 and "2 failed" in s.stdout and "packing_fraction" in s.stdout


FAULTY_WORKER = """
import sys
from mpi4py import MPI
import study.coordinator as co
from study import cli
if MPI.COMM_WORLD.rank == 1:
    def submit(self, run, attempt):
        raise RuntimeError("injected fault in the worker loop")
    co.RunExecutor.submit = submit
if __name__ == "__main__":  # the run helpers are spawned and re-import this script
    sys.exit(cli.main(sys.argv[1:]))
"""


def test_an_unhandled_error_on_one_rank_aborts_the_job_instead_of_hanging(tmp_path):
    spec = write_spec(tmp_path)
    script = tmp_path / "faulty.py"
    script.write_text(FAULTY_WORKER)
    t0 = time.monotonic()
    p = subprocess.run(
        [
            MPIEXEC,
            "-n",
            "2",
            sys.executable,
            "-m",
            "mpi4py",
            str(script),
            "run",
            str(spec),
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        env=clean_env(),
    )
    assert p.returncode != 0
    assert "injected fault in the worker loop" in p.stderr and "aborting the MPI job" in p.stderr
    assert "PMIU" not in p.stderr, "a run helper tried to join the MPI job"
    saved = tmp_path / "out" / "abort-rank1.txt"
    assert "injected fault in the worker loop" in saved.read_text()
    assert time.monotonic() - t0 < 60
