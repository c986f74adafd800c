"""``study bench`` (the package ``study.bench``): its Pareto front and cheapest settings, its Markdown,
the decay-exponent fit it shares with the analysis, its atomic plot, its options, and the stand-alone
scripts in ``benchmarks/``. The end-to-end run (``--smoke``) is in ``test_bad_input_cli.py``."""

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from study import bench
from study.bench.error import RunResult, _ClusterGrid
from study.bench.pareto import pareto_front

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = sorted((ROOT / "benchmarks").glob("bench_*.py"))


def test_pareto_front_keeps_only_the_points_nothing_beats_in_both():
    pts = [(4.0, 0.01), (1.0, 0.5), (2.0, 0.6), (2.0, 0.1), (3.0, 0.1), (0.5, math.nan), (5.0, 0.001)]
    # (2, 0.6) is beaten by (1, 0.5); (3, 0.1) by (2, 0.1); a NaN error never is on the front
    assert pareto_front(pts) == [1, 3, 0, 6]
    assert pareto_front([]) == []


def _row(n, wall, err_m, family="cluster"):
    return {
        "family": family,
        "knob": "N",
        "n_particles": n,
        "seeds": 1,
        "samples_per_decade": 10,
        "tc": 1e-5,
        "equilibrate": 50.0,
        "wall_s": wall,
        "groups": 1,
        "values": {"mean_cluster_size": 1.0},
        "errors": {"mean_cluster_size": err_m},
    }


def test_cheapest_settings_take_the_least_wall_time_that_reaches_each_target():
    rows = [_row(1000, 5.0, 0.02), _row(2000, 9.0, 0.005), _row(4000, 20.0, 0.004), _row(500, 1.0, math.nan)]
    got = {(c["quantity"], c["target"]): c for c in bench.cheapest_settings(rows)}
    assert got[("mean_cluster_size", 0.01)]["n_particles"] == 2000  # 4000 is also within 1 %, but dearer
    assert got[("mean_cluster_size", 0.03)]["n_particles"] == 1000
    assert all(got[("mean_cluster_size", t)]["reached"] for t in bench.TARGETS)
    # a quantity no row measures: one record per target, not reached, without a setting
    assert got[("pc_chi", 0.01)] == {"quantity": "pc_chi", "target": 0.01, "reached": False}
    unreached = bench.cheapest_settings([_row(1000, 5.0, 0.5)])
    best = [c for c in unreached if c["quantity"] == "mean_cluster_size"]
    assert [c["reached"] for c in best] == [False] * len(bench.TARGETS)
    assert all(c["error"] == 0.5 and c["n_particles"] == 1000 for c in best)


def test_markdown_table_right_aligns_numeric_columns_only():
    text = bench.markdown_table(["name", "value"], [["a", 1.5], ["bb", None], ["c", 12345]])
    lines = text.splitlines()
    assert lines[1] == "|------|-------:|"  # text column plain, numeric column right-aligned
    assert lines[2] == "| a    |    1.5 |" and lines[3] == "| bb   |      - |"
    assert lines[4] == "| c    | 12 345 |"


def _runs(tau, energies):
    z = np.zeros(tau.size)
    return [RunResult(100, s, 1e-5, 50.0, tau, e, z, z, {}) for s, e in enumerate(energies)]


def test_decay_exponent_is_the_slope_of_the_mean_energy_in_the_fit_window():
    g = _ClusterGrid()
    inside = g.fit
    # slope -2 inside the window 10^1.4 <= tau <= 10^2.4, -1 outside: the fit must see only -2
    log_e = np.where(inside, -2.0 * np.log(g.tau), -1.0 * np.log(g.tau))
    runs = _runs(g.tau, [np.exp(log_e), 3.0 * np.exp(log_e)])  # the mean of the two: 2 tau^-2
    assert g.decay_exponent(runs, g.keep(10)) == pytest.approx(-2.0, abs=1e-12)
    assert g.decay_exponent(runs, g.keep(5)) == pytest.approx(-2.0, abs=1e-12)
    # fewer than three finite samples in the window: no exponent
    nan_e = np.where(g.tau > 10**1.45, np.nan, np.exp(log_e))
    assert math.isnan(g.decay_exponent(_runs(g.tau, [nan_e]), g.keep(5)))


def test_a_failing_plot_leaves_no_file(tmp_path, monkeypatch):
    import matplotlib.figure

    def boom(self, *a, **k):
        Path(a[0]).write_bytes(b"half a png")
        raise OSError("disk full")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", boom)
    row = {**_row(1000, 5.0, 0.02), "values": dict.fromkeys(bench.QUANTITIES, 1.0)}
    row["errors"] = dict.fromkeys(bench.QUANTITIES, 0.02)  # every panel has a point (and a legend)
    error = {"rows": [row], "references": {}}
    with pytest.raises(OSError, match="disk full"):
        bench.plot_pareto(error, tmp_path / "pareto.png")
    assert list(tmp_path.iterdir()) == []


def test_jsonable_turns_numpy_and_non_finite_numbers_into_json():
    doc = bench.jsonable({"a": np.float64(math.nan), "b": (np.int64(3), np.bool_(True)), 4: np.arange(2)})
    assert doc == {"a": None, "b": [3, True], "4": [0, 1]}
    assert type(doc["b"][0]) is int


def test_the_options_of_study_bench():
    opts = {s for a in bench.build_parser()._actions for s in a.option_strings}
    assert opts == {
        "-h",
        "--help",
        "--quick",
        "--smoke",
        "--json",
        "--sections",
        "--out",
        "--dimension",
        "-q",
        "--no-progress",
    }


def test_the_benchmark_scripts_are_outside_the_tests_and_answer_help():
    assert {p.name for p in SCRIPTS} >= {
        "bench_ab.py",
        "bench_checkpoint.py",
        "bench_coordinator.py",
        "bench_engine.py",
        "bench_event_tree.py",
        "bench_memory_latency.py",
        "bench_probe_kernels.py",
        "bench_progress.py",
        "bench_resume.py",
    }
    assert not (ROOT / "tests" / "benchmarks").exists()
    for script in SCRIPTS:
        p = subprocess.run(
            [sys.executable, str(script), "--help"], capture_output=True, text=True, timeout=120
        )
        assert p.returncode == 0 and "usage:" in p.stdout, (script.name, p.stderr)


@pytest.mark.parametrize("name", ["bench_ab", "bench_event_tree"])
def test_the_scripts_that_call_git_find_the_repository(name):
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.REPO == ROOT and (mod.REPO / "pyproject.toml").is_file()
