"""``benchmarks/bench_anchor.py --dimension 3``: the 3D anchor (Smallenburg's EDMD Cell, built outside
the repository) is run at the fcc sphere count nearest to ``--n``, in a scratch directory, and its
printed rate is read; a binary that is not that build, or fails, ends the script with a message and
exit code 1 before any coolgas run. A shell script stands in for the anchor (no timing is asserted)."""

import importlib.util
import os
import stat
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def anchor(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))  # its sibling import of bench_ab
    spec = importlib.util.spec_from_file_location("_bench_anchor", ROOT / "benchmarks" / "bench_anchor.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fake(tmp_path, body: str) -> Path:
    exe = tmp_path / "md"
    exe.write_text("#!/bin/sh\n" + body)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return exe


@pytest.mark.parametrize(("n", "expected"), [(10000, 10976), (100000, 97556), (4000, 4000), (1, 4)])
def test_the_anchor_runs_at_the_nearest_fcc_count(anchor, n, expected):
    assert anchor.edmd3_n(n) == expected  # 4 m^3: m = 14, 29, 10, 1


def test_a_3d_anchor_run_is_read_and_leaves_its_files_in_a_scratch_directory(anchor, tmp_path, monkeypatch):
    # the fake writes a file into its working directory, as EDMD writes its pressure file, and echoes
    # its arguments into the rate line
    exe = _fake(
        tmp_path, 'touch press.sph\necho "Starting"\necho "RATE $1 0.6500 M/s ($3 collisions in 3.077 s)"\n'
    )
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    got = anchor.run_edmd3(exe, 10976, 0.25, 2000000)
    assert got == {"n": 10976, "collisions": 2000000, "cpu_s": 3.077, "rate": 0.65}
    assert os.listdir(work) == []


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('echo "Simtime: 1, Collisions: 10"\n', "no 'RATE N R M/s (C collisions in T s)' line"),
        ('echo "N should be 4 * a perfect cube!"\nexit 3\n', "exited with status 3"),
    ],
)
def test_a_binary_that_is_not_the_3d_anchor_is_named(anchor, tmp_path, capsys, body, message):
    exe = _fake(tmp_path, body)
    rc = anchor.main(["--dimension", "3", "--edmd", str(exe), "--n", "1000", "--rounds", "1"])
    err = capsys.readouterr().err
    assert rc == 1 and message in err and str(exe) in err
