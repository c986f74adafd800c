"""``benchmarks/bench_c_transcription.py``: the line-by-line C transcription of the 3D event loop
(``benchmarks/c/loop3.c``) runs the engine's trajectory bit for bit, the script reports no speed when
it does not, and the inexact ``SECOND_CANDIDATE`` variant keeps an elastic gas's energy.

These guard the yardstick of docs/performance-notes.md, session 19 (no timing is asserted). They need
a C compiler (``$CC`` or gcc) and skip without one."""

import importlib.util
import json
import os
import shlex
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CC = os.environ.get("CC", "gcc")
pytestmark = pytest.mark.skipif(
    not shlex.split(CC) or shutil.which(shlex.split(CC)[0]) is None, reason=f"no C compiler {CC!r}"
)
SMALL = ["--n", "600", "--rounds", "2", "--events", "20000", "--cflags=-O1"]


def _script():
    spec = importlib.util.spec_from_file_location(
        "_bench_c_transcription", ROOT / "benchmarks" / "bench_c_transcription.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_c_loop_ends_bit_for_bit_where_the_engine_does_and_the_variant_keeps_the_energy(capsys):
    # 600 spheres in a box of 6 cells a side: crossings, stale candidates, partial scans and
    # periodic images all occur within 20000 events
    rc = _script().main([*SMALL, "--cc", CC, "--second-candidate", "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    doc = json.loads(out.out)
    assert [r["round"] for r in doc["rounds"]] == [1, 2]
    assert all(r["numba"] > 0 and r["c"] > 0 and r["variant"] > 0 for r in doc["rounds"])
    # the variant really replaced stale candidates (else it would be the transcription again)
    assert all(r["promoted_per_stale"] > 0 for r in doc["rounds"])


def test_a_transcription_that_no_longer_matches_the_engine_gets_no_speed(tmp_path, capsys):
    mod = _script()
    src = mod.SOURCE.read_text()
    old = "double dp = -m12 * (1.0 + r) * vn;"
    assert src.count(old) == 1
    changed = tmp_path / "loop3.c"
    changed.write_text(src.replace(old, "double dp = -m12 * (1.0 + r) * vn * 0.999;"))
    mod.SOURCE = changed
    rc = mod.main([*SMALL, "--cc", CC])
    out = capsys.readouterr()
    assert rc == 1
    assert "round 1: the C state differs from the engine's" in out.err and "no speed reported" in out.err
    assert "numba / C" not in out.out


def test_a_missing_compiler_is_named():
    with pytest.raises(SystemExit, match="C compiler 'no-such-cc-here' not found"):
        _script().main([*SMALL, "--cc", "no-such-cc-here"])
