"""``benchmarks/bench_c_transcription.py``: the line-by-line C transcription of the 3D event loop
(``benchmarks/c/loop3.c``) runs the engine's trajectory bit for bit, the script reports no speed when
it does not, and its two inexact variants keep an elastic gas's energy and collisions (a variant that
misses collisions is refused).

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


def _with_source_changed(tmp_path, old, new):
    """The script, with its loop3.c replaced by a copy in which ``old`` (once in it) reads ``new``."""
    mod = _script()
    src = mod.SOURCE.read_text()
    assert src.count(old) == 1
    changed = tmp_path / "loop3.c"
    changed.write_text(src.replace(old, new))
    mod.SOURCE = changed
    return mod


def test_the_c_loop_ends_bit_for_bit_where_the_engine_does_and_the_variants_are_the_same_gas(capsys):
    # 600 spheres in a box of 6 cells a side: crossings, stale candidates, partial scans and
    # periodic images all occur within 20000 events
    args = [*SMALL, "--cc", CC, "--variant", "second-candidate", "--variant", "half-cells", "--json"]
    rc = _script().main(args)
    out = capsys.readouterr()
    assert rc == 0, out.err
    doc = json.loads(out.out)
    assert [r["round"] for r in doc["rounds"]] == [1, 2]
    assert sorted(doc["variants"]) == ["half-cells", "second-candidate"]
    for r in doc["rounds"]:
        assert r["numba"] > 0 and r["c"] > 0
        # both variants are the same elastic gas: energy kept (else rc 1), and as many collisions
        # per unit of time as the transcription within a few per cent
        for v in ("second-candidate", "half-cells"):
            assert r[v]["drift"] <= 1e-9 and abs(r[v]["collisions_per_time_ratio"] - 1.0) < 0.05
        # the second-candidate variant really replaced stale candidates (else it would be the plain
        # loop), and half-diameter cells make the spheres cross about twice as often
        assert r["second-candidate"]["promoted_per_stale"] > 0
        assert r["half-cells"]["crossings_per_collision"] > 1.0


def test_a_transcription_that_no_longer_matches_the_engine_gets_no_speed(tmp_path, capsys):
    old = "double dp = -m12 * (1.0 + r) * vn;"
    mod = _with_source_changed(tmp_path, old, "double dp = -m12 * (1.0 + r) * vn * 0.999;")
    rc = mod.main([*SMALL, "--cc", CC])
    out = capsys.readouterr()
    assert rc == 1
    assert "round 1: the C state differs from the engine's" in out.err and "no speed reported" in out.err
    assert "numba / C" not in out.out


def test_a_variant_that_misses_collisions_is_refused(tmp_path, capsys):
    # half-diameter cells walked only one cell around (27 instead of 125): partners are missed,
    # spheres pass through each other, and the overlap check must say so
    old = "x0 = p.cx - 2, x1 = p.cx + 2, y0 = p.cy - 2, y1 = p.cy + 2, z0 = p.cz - 2, z1 = p.cz + 2;"
    mod = _with_source_changed(tmp_path, old, old.replace("2", "1"))
    rc = mod.main([*SMALL, "--cc", CC, "--variant", "half-cells"])
    out = capsys.readouterr()
    assert rc == 1
    assert "the half-cells variant is wrong" in out.err and "positions overlap by" in out.err


def test_a_missing_compiler_is_named():
    with pytest.raises(SystemExit, match="C compiler 'no-such-cc-here' not found"):
        _script().main([*SMALL, "--cc", "no-such-cc-here"])
