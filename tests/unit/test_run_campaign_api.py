"""The Python campaign API: ``study.run_campaign(spec, out, workers=N)`` on local processes (no MPI),
``CampaignSpec.from_dict``, ``study run --workers N``, ``Catalogue.to_dataframe``.

A campaign run on local workers must give the same run files as the coordinator's serial path
(tools/compare_runs.py, bit for bit), the same catalogue, and the same resume; an exception or Ctrl-C
in the coordinating process must leave no worker behind and a campaign that resumes to the same files.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import study
from study import catalogue as cat
from study import io as study_io
from study import layout
from study.coordinator import LocalCoordinator, SerialComm, run_local
from study.coordinator import run_campaign as run_collective
from study.spec import CampaignSpec, SpecError, as_spec, load_spec, tomllib

ROOT = Path(__file__).resolve().parents[2]
COMPARE = ROOT / "tools" / "compare_runs.py"

TINY = {
    "campaign": {"name": "tiny", "description": "API test"},
    "scene": {"n_particles": 300, "packing_fraction": 0.25, "tc": 1e-5, "equilibrate": 20},
    "grid": {"restitution": [0.9, 0.6], "seed": {"start": 0, "count": 2}},
    "sampling": {"tau_min": 0.1, "tau_max": 20.0, "samples": 12},
    "probes": {"names": ["energy"]},
}

TINY_TOML = """
[campaign]
name = "tiny"
description = "API test"

[scene]
n_particles = 300
packing_fraction = 0.25
tc = 1e-5
equilibrate = 20

[grid]
restitution = [0.9, 0.6]
seed = { start = 0, count = 2 }

[sampling]
tau_min = 0.1
tau_max = 20.0
samples = 12

[probes]
names = ["energy"]
"""


def _identical(a: Path, b: Path, *ignore: str) -> subprocess.CompletedProcess:
    args = [sys.executable, str(COMPARE), str(a), str(b)]
    for name in ignore:
        args += ["--ignore-attr", name]
    return subprocess.run(args, capture_output=True, text=True)


def _serial_reference(spec, directory: Path) -> None:
    """The same campaign by the coordinator's one-process path (no helper processes)."""
    res = run_collective(spec, directory, comm=SerialComm(), in_process=True, show_progress=False)
    assert res.exit_code == 0


def _all_run_files_complete(directory: Path) -> None:
    for p in layout.run_files(directory):
        assert study_io.read_run_record(p, directory) is not None, (
            f"{p.name} under a final name but incomplete"
        )


# ---- the spec from Python objects -------------------------------------------------------------------
def test_from_dict_gives_the_campaign_of_the_same_toml():
    a = CampaignSpec.from_dict(TINY)
    b = CampaignSpec.from_toml(TINY_TOML)
    assert [r.run_id for r in a.runs] == [r.run_id for r in b.runs]
    assert len(a.runs) == 4 and a.name == "tiny" and a.sampling == b.sampling
    # its text is a spec file of the same campaign (it is copied to DIR/campaign.toml)
    assert tomllib.loads(a.text) == TINY
    assert [r.run_id for r in CampaignSpec.from_toml(a.text).runs] == [r.run_id for r in a.runs]


def test_from_dict_takes_numpy_values_and_nested_tables():
    d = {
        **TINY,
        "grid": {"restitution": np.array([0.9, 0.6]), "seed": {"start": np.int64(0), "count": 2}},
        "probes": {"names": ["energy", "snapshot"], "snapshot": {"taus": (1.0, 10.0)}},
        "runs": [{"restitution": 0.8, "seed": np.int32(7)}],
    }
    spec = CampaignSpec.from_dict(d)
    assert len(spec.runs) == 5
    assert spec.runs[-1].label == "runs[0]" and spec.runs[-1].params["seed"] == 7
    assert spec.probe_options["snapshot"]["taus"] == [1.0, 10.0]


@pytest.mark.parametrize(
    "change, message",
    [
        ({"scene": {**TINY["scene"], "tc": None}}, "scene.tc: None has no TOML form"),
        ({"scene": {**TINY["scene"], "tc": object()}}, "scene.tc: a object has no TOML form"),
        ({"scene": {**TINY["scene"], 3: 1.0}}, "keys must be strings"),
        ({"scene": {**TINY["scene"], "n_particels": 10}}, "scene.n_particels: unknown key"),
        ({"sampling": {"tau_min": 0.1, "tau_max": float("nan"), "samples": 12}}, "sampling.tau_max"),
    ],
)
def test_from_dict_bad_values_name_the_key(change, message):
    with pytest.raises(SpecError, match=message.replace(".", r"\.").replace("(", r"\(")):
        CampaignSpec.from_dict({**TINY, **change})


def test_from_dict_of_a_non_mapping_is_a_spec_error():
    with pytest.raises(SpecError, match="must be a mapping"):
        CampaignSpec.from_dict([("scene", {})])


def test_as_spec_takes_a_path_toml_text_a_dict_or_a_spec(tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY_TOML)
    ids = [r.run_id for r in load_spec(f).runs]
    for source in (f, str(f), TINY_TOML, TINY, load_spec(f)):
        assert [r.run_id for r in as_spec(source).runs] == ids
    with pytest.raises(SpecError, match="cannot read campaign spec"):
        as_spec(str(tmp_path / "missing.toml"))
    with pytest.raises(TypeError, match="path, TOML text, a dict"):
        as_spec(42)


# ---- argument checks (no process is started) ------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"workers": 0}, "workers = 0: must be an integer >= 1"),
        ({"workers": 2.0}, "workers = 2.0"),
        ({"workers": 2, "in_process": True}, "not with workers = 2"),
        ({"workers": 1, "progress": "fancy"}, "progress = 'fancy'"),
    ],
)
def test_run_local_bad_arguments(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        run_local(CampaignSpec.from_dict(TINY), tmp_path / "c", **kwargs)
    assert not (tmp_path / "c").exists()
    assert mp.active_children() == []


# ---- running on local workers -------------------------------------------------------------------
def test_run_campaign_on_two_workers_gives_the_files_of_the_serial_path(tmp_path, capfd):
    out = tmp_path / "api"
    result = study.run_campaign(TINY, out, workers=2)
    err = capfd.readouterr().err
    assert result.ok and result.exit_code == 0
    assert result.counts == {"pending": 0, "running": 0, "done": 4, "failed": 0}
    assert result.directory == out and result.workers == 2
    assert sorted(result.runs_by_rank) == [0, 1] and sum(result.runs_by_rank.values()) == 4
    assert "4/4 runs" in err  # the tqdm bar
    assert "study: tiny: 4/4 runs done" in err and "on 2 ranks" in err  # the summary line
    assert mp.active_children() == []

    # the directory is a campaign directory like any other: spec copy, catalogue, run files
    copy = load_spec(out / layout.SPEC_COPY)
    assert [r.run_id for r in copy.runs] == [r.run_id for r in CampaignSpec.from_dict(TINY).runs]
    df = result.catalogue()
    assert len(df) == 4 and set(df["status"]) == {"done"}
    assert set(df["rank"]) == {0, 1}
    assert all((out / p).is_file() for p in df["path"])
    with cat.Catalogue(out / layout.CATALOGUE_NAME, readonly=True) as c:
        assert c.meta()["ranks"] == 2
    _all_run_files_complete(out)

    ref = tmp_path / "serial"
    _serial_reference(CampaignSpec.from_dict(TINY), ref)
    cmp = _identical(ref, out)
    assert cmp.returncode == 0 and "identical" in cmp.stdout, cmp.stdout + cmp.stderr

    ds = result.open_ensemble()
    assert ds.sizes["realization"] == 4 and ds.sel(restitution=0.6).sizes["realization"] == 2

    # resume: nothing left to do, nothing run again; quiet prints no progress and no summary
    capfd.readouterr()
    again = study.run_campaign(TINY_TOML, out, workers=2, quiet=True)  # the same campaign as TOML text
    assert again.ok and again.counts["done"] == 4 and again.runs_by_rank == {}
    err = capfd.readouterr().err
    assert "study:" not in err and "runs [" not in err
    assert mp.active_children() == []


def test_an_exception_in_the_parent_stops_the_workers_and_the_campaign_resumes(tmp_path, monkeypatch):
    out = tmp_path / "boom"
    calls = []

    def boom(self, d):
        calls.append(d.run_id)
        raise RuntimeError("boom in the coordinating process")

    monkeypatch.setattr(LocalCoordinator, "on_progress", boom)
    with pytest.raises(RuntimeError, match="boom in the coordinating process"):
        study.run_campaign(TINY, out, workers=2, quiet=True)
    assert calls, "the exception came from the campaign loop"
    assert mp.active_children() == []  # no worker left running
    assert not cat.is_locked(out)
    with cat.Catalogue(out / layout.CATALOGUE_NAME, readonly=True) as c:
        df = c.to_dataframe()
    assert "running" not in set(df["status"])  # the runs in flight went back to pending
    assert (df["status"] == "pending").sum() >= 1
    _all_run_files_complete(out)

    monkeypatch.undo()
    result = study.run_campaign(TINY, out, workers=2, quiet=True)
    assert result.ok and result.counts["done"] == 4
    _all_run_files_complete(out)
    ref = tmp_path / "serial"
    _serial_reference(CampaignSpec.from_dict(TINY), ref)
    cmp = _identical(ref, out, "attempts")
    assert cmp.returncode == 0 and "identical" in cmp.stdout, cmp.stdout + cmp.stderr


# runs that last seconds, checkpointed at every sample, so that Ctrl-C lands in the middle of them
LONGER = """
[campaign]
name = "interrupted"

[scene]
n_particles = 2000
packing_fraction = 0.25
tc = 1e-5
restitution = 0.8
equilibrate = 50

[grid]
seed = { start = 0, count = 3 }

[sampling]
tau_min = 0.1
tau_max = 300.0
samples = 30

[probes]
names = ["energy"]

[checkpoint]
interval = 0
"""


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux) to list processes")
def test_ctrl_c_in_study_run_workers_leaves_no_worker_and_resumes_to_the_same_files(tmp_path):
    spec = tmp_path / "interrupted.toml"
    spec.write_text(LONGER)
    out = tmp_path / "out"
    log = tmp_path / "stderr.txt"
    cmd = [sys.executable, "-m", "study.cli", "run", str(spec), "--workers", "2", "--out", str(out)]
    with open(log, "w") as err:
        proc = subprocess.Popen([*cmd, "--no-progress"], stderr=err, stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 600
        while not layout.checkpoint_files(out):
            assert proc.poll() is None, f"ended before a checkpoint was written: {log.read_text()}"
            assert time.monotonic() < deadline, "no checkpoint within 10 minutes"
            time.sleep(0.05)
        helpers = _children(proc.pid)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log.read_text()
    assert rc == 130, text
    assert "interrupted" in text and f"--out {out}` resumes" in text
    assert len(helpers) >= 2
    t_end = time.monotonic() + 10
    while any(_alive(p) for p in helpers) and time.monotonic() < t_end:
        time.sleep(0.05)
    assert not [p for p in helpers if _alive(p)], "worker processes outlived the interrupted campaign"

    # nothing half-written is taken for done; the interrupted runs kept their checkpoints
    _all_run_files_complete(out)
    kept = {layout.run_id_of(p) for p in layout.checkpoint_files(out)}
    assert kept, "the runs in flight kept no checkpoint"
    with cat.Catalogue(out / layout.CATALOGUE_NAME, readonly=True) as c:
        before = c.to_dataframe()
    assert "running" not in set(before["status"])
    assert set(before.loc[sorted(kept), "status"]) == {"pending"}

    result = study.run_campaign(spec, out, workers=2, quiet=True)
    assert result.ok and result.counts["done"] == 3
    after = result.catalogue()
    assert (after.loc[sorted(kept), "resumed"] >= 1).all()  # continued from the checkpoints
    assert not layout.checkpoint_files(out)
    assert mp.active_children() == []

    ref = tmp_path / "serial"
    _serial_reference(load_spec(spec), ref)
    cmp = _identical(ref, out, "resumed", "attempts")
    assert cmp.returncode == 0 and "identical" in cmp.stdout, cmp.stdout + cmp.stderr


# ---- study run --workers: the command line ---------------------------------------------------------
def _cli(args, capsys):
    from study.cli import main

    try:
        code = main(args)
    except SystemExit as exc:  # argparse
        code = exc.code
    return code, capsys.readouterr().err


def test_cli_workers_and_ranks_are_exclusive_and_checked(tmp_path, capsys):
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_TOML)
    out = str(tmp_path / "o")
    code, err = _cli(["run", str(spec), "--workers", "2", "--ranks", "2", "--out", out], capsys)
    assert code == 2 and "not allowed with argument" in err
    code, err = _cli(["run", str(spec), "--workers", "0", "--out", out], capsys)
    assert code == 2 and "--workers 0: must be >= 1" in err
    code, err = _cli(["run", str(spec), "--workers", "2", "--in-process", "--out", out], capsys)
    assert code == 2 and "not with --workers 2" in err
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY_TOML.replace("samples = 12", "samples = 1"))
    code, err = _cli(["run", str(bad), "--workers", "2", "--out", out], capsys)
    assert code == 2 and "sampling.samples: must be >= 2" in err
    assert mp.active_children() == []


def test_cli_workers_on_a_locked_directory_exits_3(tmp_path, capsys):
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_TOML)
    out = tmp_path / "o"
    out.mkdir()
    with cat.campaign_lock(out):
        code, err = _cli(["run", str(spec), "--workers", "1", "--out", str(out)], capsys)
    assert code == 3 and "another `study run`" in err
    assert mp.active_children() == []


# ---- the catalogue as a table ------------------------------------------------------------------
def test_catalogue_to_dataframe_has_one_row_per_run_with_the_record_columns(tmp_path):
    from study.record import RunRecord

    with cat.Catalogue(tmp_path / "catalogue.sqlite") as c:
        for i in range(4):
            c.add(f"id{i}", "{}", label=f"grid[{i}]", expected_cost=10.0 * (i + 1))
        c.update("id1", status="done", rank=1, collisions=1234, wall_time=2.5, path="runs/id1.nc")
        c.update("id2", status="failed", rank=0, error="Traceback ...\nValueError: bad")
        c.update("id3", status="running", rank=1, progress=0.25)
        df = c.to_dataframe()
        assert list(df.index) == ["id0", "id1", "id2", "id3"] and df.index.name == "run_id"
        assert list(df.columns) == [n for n in RunRecord.column_names() if n != "run_id"]
        assert list(df["status"].cat.categories) == ["pending", "running", "done", "failed"]
        assert df["status"].value_counts().to_dict() == {"pending": 1, "running": 1, "done": 1, "failed": 1}
        assert df.loc["id1", "collisions"] == 1234 and df.loc["id1", "wall_time"] == 2.5
        assert df["rank"].dtype.name == "Int64" and df["rank"].isna().tolist() == [True, False, False, False]
        assert df.loc["id2", "error"].endswith("ValueError: bad")
        assert df.loc["id3", "progress"] == 0.25
        assert list(df["expected_cost"]) == [10.0, 20.0, 30.0, 40.0]
        failed = c.to_dataframe("failed")
        assert list(failed.index) == ["id2"]
        assert len(c.to_dataframe("done")) == 1
        with pytest.raises(ValueError, match="status 'finished' not in"):
            c.to_dataframe("finished")
    with cat.Catalogue(tmp_path / "catalogue.sqlite", readonly=True) as c:
        assert len(c.to_dataframe()) == 4
    empty = tmp_path / "empty.sqlite"
    with cat.Catalogue(empty) as c:
        assert c.to_dataframe().empty


def test_study_exports_the_api():
    assert callable(study.run_campaign) and study.CampaignSpec is CampaignSpec
    assert {"run_campaign", "open_ensemble", "CampaignSpec", "CampaignResult"} <= set(study.__all__)
