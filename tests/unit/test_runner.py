"""One run (study/runner.py) and its netCDF file (study/io.py), with the real engine at tiny N."""

import dataclasses
import os

import numpy as np
import pytest

from solver import Scene
from study import catalogue as cat
from study import io as study_io
from study import layout
from study.coordinator import RunExecutor
from study.runner import execute_run, run_safely
from study.spec import Stop, parse_spec

SPEC = """
[campaign]
name = "unit"
[scene]
n_particles = 200
equilibrate = 10
[grid]
restitution = [0.8]
[[runs]]
packing_fraction = 0.95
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
    return parse_spec(SPEC, "unit.toml").runs


@pytest.fixture()
def campaign(tmp_path):
    (tmp_path / "runs").mkdir()
    return tmp_path


def variables(directory, run):
    return study_io.read_run(cat.run_file(directory, run.run_id))


def test_run_file_follows_the_data_contract(runs, campaign):
    run = runs[0]
    rec = execute_run(run, campaign)
    assert rec.status == "done" and rec.stop_reason == "tau_max" and not rec.skipped
    path = cat.run_file(campaign, run.run_id)
    assert rec.path == f"runs/{run.run_id}.nc" and path.exists()
    assert sorted(os.listdir(campaign / "runs")) == [path.name]  # no .part, no checkpoint left
    d = study_io.read_run(path)
    v, a, va = d["variables"], d["attrs"], d["var_attrs"]
    scene = run.scene()
    tau = run.tau_grid()
    np.testing.assert_array_equal(v["tau"], tau)
    np.testing.assert_allclose(v["t"], scene.t_of(tau), rtol=1e-12)
    assert d["dims"]["g"] == ("tau", "separation") and d["dims"]["collision_count_histogram"] == (
        "tau",
        "count",
    )
    for name in (
        "t",
        "energy",
        "collisions",
        "collision_rate",
        "mean_cluster_size",
        "max_cluster_size",
    ):
        assert d["dims"][name] == ("tau",), name
        assert "units" in va[name] and "long_name" in va[name], name
    assert v["energy"][0] == 1.0 and np.all(np.diff(v["energy"]) < 0)
    assert v["collisions"][0] == 0 and np.all(np.diff(v["collisions"]) > 0)
    assert np.isnan(v["collision_rate"][0]) and np.all(v["collision_rate"][1:] > 0)
    # collision rate: 2 dC / (N dt), per particle
    k = 3
    expect = 2 * (v["collisions"][k] - v["collisions"][k - 1]) / (200 * (v["t"][k] - v["t"][k - 1]))
    assert v["collision_rate"][k] == pytest.approx(expect)
    assert np.all(v["collision_count_histogram"].sum(axis=1) == 200)
    assert v["snapshot_x"].shape == (2, 200)
    # global attributes: every Scene field, run id, t_E0, provenance, CF
    for field, value in scene.to_dict().items():
        if value is None:
            assert field not in a
        else:
            assert a[field] == value, field
    assert a["polydisperse"] == 0
    assert a["run_id"] == run.run_id and a["t_E0"] == pytest.approx(scene.t_E0)
    assert a["Conventions"] == "CF-1.8" and "history" in a and a["complete"] == 1
    for key in (
        "coolgas_version",
        "git_commit",
        "numpy_version",
        "numba_version",
        "mpi4py_version",
        "netCDF4_version",
        "host",
        "rank",
        "wall_time",
        "collisions_per_second",
    ):
        assert key in a, key
    assert a["equilibrate"] == 10.0 and a["samples_done"] == len(tau)
    assert study_io.is_complete(path)
    summary = study_io.read_run_summary(path)
    assert summary["final_collisions"] == v["collisions"][-1] == rec.collisions


def test_finished_run_is_skipped_not_redone(runs, campaign):
    run = runs[0]
    execute_run(run, campaign)
    path = cat.run_file(campaign, run.run_id)
    before = path.stat()
    rec = execute_run(run, campaign)
    assert rec.skipped and rec.status == "done"
    assert path.stat().st_mtime_ns == before.st_mtime_ns and path.stat().st_ino == before.st_ino


class Interrupt(Exception):
    pass


def test_resume_from_checkpoint_equals_uninterrupted_run(runs, tmp_path):
    run = dataclasses.replace(runs[0], checkpoint_interval=0.0)
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    for d in (ref, cut):
        (d / "runs").mkdir(parents=True)
    execute_run(runs[0], ref)  # no checkpoints at all (interval 1e9)

    def stop_at_4(d):
        if d.k == 4:
            raise Interrupt

    with pytest.raises(Interrupt):
        execute_run(run, cut, progress=stop_at_4)
    assert cat.checkpoint_file(cut, run.run_id).exists()
    assert not cat.run_file(cut, run.run_id).exists()
    rec = execute_run(run, cut)
    assert rec.resumed == 1
    a, b = variables(ref, run)["variables"], variables(cut, run)["variables"]
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert not cat.checkpoint_file(cut, run.run_id).exists()


def test_unusable_checkpoint_starts_over(runs, campaign, capsys):
    run = runs[0]
    cat.checkpoint_file(campaign, run.run_id).write_bytes(b"not hdf5")
    rec = execute_run(run, campaign)
    assert rec.status == "done" and rec.resumed == 0
    assert "unusable" in capsys.readouterr().err


def test_collision_budget_ends_the_run_early(runs, campaign):
    run = dataclasses.replace(runs[0], stop=Stop(collisions=50))
    rec = execute_run(run, campaign)
    assert rec.stop_reason == "collisions"
    v = variables(campaign, run)
    assert v["attrs"]["stop_reason"] == "collisions"
    n = v["attrs"]["samples_done"]
    assert 1 < n < len(run.tau_grid())
    assert np.all(np.isnan(v["variables"]["energy"][n:])) and np.all(v["variables"]["collisions"][n:] == -1)


def test_impossible_scene_gives_a_failure_record_and_file(runs, campaign):
    bad = runs[1]
    rec = run_safely(bad, campaign, rank=3, host="h")
    assert rec.status == "failed" and rec.rank == 3
    assert "Scene.packing_fraction = 0.95 is invalid" in rec.error and "Traceback" in rec.error
    assert cat.failure_file(campaign, bad.run_id).exists()
    assert not cat.run_file(campaign, bad.run_id).exists()


def test_io_round_trip_is_identical(tmp_path):
    tau = np.array([0.0, 0.5, 1.0])
    g = np.arange(6.0).reshape(3, 2)
    counts = np.array([[1, 2], [3, -1], [5, 6]], dtype=np.int32)
    path = study_io.write_run(
        tmp_path / "x.nc",
        coords={
            "tau": (tau, {"units": "1", "long_name": "tau"}),
            "separation": (np.array([1.0, 1.5]), {"units": "1", "long_name": "r/d"}),
        },
        variables={
            "g": (("tau", "separation"), g, {"units": "1", "long_name": "g"}),
            "h": (("tau", "count"), counts, {"units": "1", "long_name": "h"}),
            "e": (("tau",), np.array([1.0, np.nan, 0.25]), {"units": "1", "long_name": "E"}),
        },
        attrs={
            "n_particles": 7,
            "restitution": 0.9,
            "omitted": None,
            "flag": True,
            "diameters": np.array([1e-3, 2e-3]),
        },
    )
    d = study_io.read_run(path)
    np.testing.assert_array_equal(d["variables"]["g"], g)
    np.testing.assert_array_equal(d["variables"]["h"], counts)
    np.testing.assert_array_equal(d["variables"]["e"], [1.0, np.nan, 0.25])
    assert d["attrs"]["n_particles"] == 7 and d["attrs"]["restitution"] == 0.9
    assert "omitted" not in d["attrs"] and d["attrs"]["flag"] == 1
    assert "diameters" not in d["attrs"]  # per-particle data: a variable on `particle` (CF)
    np.testing.assert_array_equal(d["variables"]["diameters"], [1e-3, 2e-3])
    assert d["dims"]["diameters"] == ("particle",)
    assert not list(tmp_path.glob("*.part"))


def test_polydisperse_scene_attributes():
    mono = study_io.scene_attrs(Scene(4, packing_fraction=0.1))
    assert "diameters" not in mono and "masses" not in mono and mono["polydisperse"] == 0
    poly = study_io.scene_attrs(Scene(3, packing_fraction=0.1, diameters=(1e-3, 1e-3, 2e-3)))
    np.testing.assert_array_equal(poly["diameters"], [1e-3, 1e-3, 2e-3])
    assert poly["polydisperse"] == 1 and "masses" not in poly


def test_is_complete_accepts_open_datasets(runs, campaign):
    import xarray as xr

    execute_run(runs[0], campaign)
    path = cat.run_file(campaign, runs[0].run_id)
    with xr.open_dataset(path) as ds:
        assert study_io.is_complete(ds)
    assert not study_io.is_complete(campaign / "runs" / "missing.nc")


def test_helper_process_runs_and_survives_a_crashing_run(runs, campaign, monkeypatch):
    monkeypatch.setenv("COOLGAS_TEST_CRASH_LABEL", runs[1].label)
    ex = RunExecutor(campaign, 0, "host")
    try:
        ex.submit(runs[1], 1)
        msgs = []
        while ex.busy:
            msgs += ex.poll(0.5)
        ((kind, rec),) = [m for m in msgs if m[0] == "result"]
        assert rec.status == "failed" and "died" in rec.error and "exit code 17" in rec.error
        ex.submit(runs[0], 1)  # a fresh helper process is started
        msgs = []
        while ex.busy:
            msgs += ex.poll(0.5)
        assert msgs[-1][0] == "result" and msgs[-1][1].status == "done"
        assert any(kind == "progress" for kind, _ in msgs)
    finally:
        ex.close()


def _interrupted_at_4(run, directory):
    """Run with a checkpoint at every sample and stop it at sample 4 (as a crash would)."""

    def stop_at_4(d):
        if d.k == 4:
            raise Interrupt

    with pytest.raises(Interrupt):
        execute_run(run, directory, progress=stop_at_4)
    return cat.checkpoint_file(directory, run.run_id)


def _as_previous_version(ckpt):
    """Rewrite a checkpoint's bookkeeping under the previous version's ``runner:*`` keys."""
    from solver import Simulation
    from study.runner import BOOKKEEPING_KEY, Bookkeeping

    sim = Simulation.from_checkpoint(ckpt)
    extra = dict(sim.checkpoint_extra)
    bk = Bookkeeping.from_extra(extra)
    del extra[BOOKKEEPING_KEY]
    extra["runner:run_id"] = np.frombuffer(bk.run_id.encode(), dtype=np.uint8).copy()
    extra["runner:k"] = np.array([bk.k], dtype=np.int64)
    extra["runner:accounting"] = np.array(
        [bk.wall_before, bk.equilibration_wall_time, bk.probe_wall_time, bk.advance_wall_time, bk.start_time]
    )
    extra["runner:equilibration_collisions"] = np.array([bk.equilibration_collisions], dtype=np.int64)
    extra["runner:resumed"] = np.array([bk.resumed], dtype=np.int64)
    sim.save_checkpoint(ckpt, extra=extra)
    return bk


def test_a_checkpoint_of_the_previous_version_resumes_bit_for_bit(runs, tmp_path):
    run = dataclasses.replace(runs[0], checkpoint_interval=0.0)
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    for d in (ref, cut):
        (d / "runs").mkdir(parents=True)
    execute_run(runs[0], ref)
    bk = _as_previous_version(_interrupted_at_4(run, cut))
    assert bk.k == 3 and bk.resumed == 0  # the checkpoint after sample 3 (sample 4 never finished)
    rec = execute_run(run, cut)
    assert rec.resumed == 1 and rec.samples_done == len(run.tau_grid())
    a, b = variables(ref, run), variables(cut, run)
    assert a["variables"].keys() == b["variables"].keys()
    for name in a["variables"]:
        np.testing.assert_array_equal(a["variables"][name], b["variables"][name], err_msg=name)
    # the bookkeeping came through: equilibration counted once, the first start kept, wall time summed
    assert b["attrs"]["equilibration_collisions"] == a["attrs"]["equilibration_collisions"]
    assert b["attrs"]["start_time"] == bk.start_time and rec.start_time == bk.start_time
    assert b["attrs"]["equilibration_wall_time"] == bk.equilibration_wall_time
    assert b["attrs"]["wall_time"] > bk.wall_before


def test_bookkeeping_round_trips_through_the_checkpoint_and_checks_its_run(runs, tmp_path):
    from solver import Simulation
    from study.runner import Bookkeeping

    run = dataclasses.replace(runs[0], checkpoint_interval=0.0)
    (tmp_path / "runs").mkdir()
    ckpt = _interrupted_at_4(run, tmp_path)
    bk = Bookkeeping.from_extra(Simulation.from_checkpoint(ckpt).checkpoint_extra)
    assert bk.run_id == run.run_id and bk.equilibration_collisions == 10 * 200 // 2
    assert 0 < bk.equilibration_wall_time <= bk.wall_before and bk.probe_wall_time > 0
    assert Bookkeeping.from_extra(bk.to_extra()) == bk
    with pytest.raises(ValueError, match="no run bookkeeping"):
        Bookkeeping.from_extra({"series:t": np.zeros(3)})
    # a checkpoint of another run is not resumed: the run starts over (and is still correct)
    other = dataclasses.replace(bk, run_id="0" * 64)
    sim = Simulation.from_checkpoint(ckpt)
    sim.save_checkpoint(ckpt, extra={**sim.checkpoint_extra, **other.to_extra()})
    rec = execute_run(run, tmp_path)
    assert rec.resumed == 0 and rec.status == "done"


def test_a_failed_write_leaves_no_run_file_and_no_temporary(runs, campaign, monkeypatch):
    from solver.atomic import is_temporary

    run = runs[0]

    def broken(tmp, *args, **kwargs):
        tmp.write_bytes(b"half a netCDF file")
        raise OSError("disk full")

    monkeypatch.setattr(study_io, "_write_dataset", broken)
    rec = run_safely(run, campaign)
    assert rec.status == "failed" and "disk full" in rec.error
    names = os.listdir(campaign / "runs")
    assert not cat.run_file(campaign, run.run_id).exists() and not any(is_temporary(n) for n in names)
    assert cat.scan_runs(campaign)[run.run_id].status == "failed"  # the failure record, not a run


def test_a_failed_checkpoint_keeps_the_previous_one(runs, tmp_path):
    from solver import Simulation
    from solver.atomic import is_temporary

    run = dataclasses.replace(runs[0], checkpoint_interval=0.0)
    (tmp_path / "runs").mkdir()
    ckpt = _interrupted_at_4(run, tmp_path)
    before = ckpt.read_bytes()
    sim = Simulation.from_checkpoint(ckpt)
    with pytest.raises(TypeError):
        sim.save_checkpoint(ckpt, extra={"bad": np.array([object()])})  # h5py cannot store objects
    assert ckpt.read_bytes() == before
    assert not [p for p in (tmp_path / "runs").iterdir() if is_temporary(p)]


def test_stale_temporaries_are_cleaned_and_never_taken_for_runs(runs, campaign):
    from solver.atomic import temp_path
    from study.coordinator import clean_stale_temporaries

    run = runs[0]
    execute_run(run, campaign)
    final = cat.run_file(campaign, run.run_id)
    stale = [
        temp_path(final),  # this version's temporaries
        temp_path(cat.checkpoint_file(campaign, runs[1].run_id)),
        temp_path(cat.failure_file(campaign, runs[1].run_id)),
        final.with_name(f"{runs[1].run_id}.nc.host.99.part"),  # the previous version's
        final.with_name(f"{runs[1].run_id}.ckpt.h5.tmp"),
        final.with_name(f"{runs[1].run_id}.failed.json.99.tmp"),
    ]
    for p in stale:
        p.write_bytes(final.read_bytes())  # a complete-looking run file under a temporary name
    assert set(cat.scan_runs(campaign)) == {run.run_id}
    assert [p.name for p in layout.run_files(campaign)] == [final.name]
    clean_stale_temporaries(campaign)
    assert os.listdir(campaign / "runs") == [final.name]


def test_run_safely_is_execute_run_with_failures_as_records(runs, campaign):
    """run_safely takes execute_run's arguments (should_stop too) and returns what it returns; only an
    exception becomes a failure record. A run stopped before it began gives the same pending record
    as the helper process's (study.runner.interrupted_record), and leaves the directory untouched."""
    from study.runner import INTERRUPTED, interrupted_record

    good = runs[0]
    rec = run_safely(good, campaign, rank=2, host="h", attempt=4, should_stop=lambda: True)
    assert rec.status == "pending" and rec.stop_reason == INTERRUPTED
    assert os.listdir(campaign / "runs") == []
    same = interrupted_record(good, attempt=4, host="h", rank=2, end_time=rec.end_time)
    assert rec == same
    again = execute_run(good, campaign, rank=2, host="h", attempt=4, should_stop=lambda: True)
    assert dataclasses.replace(again, end_time=None) == dataclasses.replace(rec, end_time=None)
    done = run_safely(good, campaign, rank=2, host="h")
    assert done.status == "done" and done.rank == 2
    assert execute_run(good, campaign).skipped  # the file run_safely wrote is the run's file
