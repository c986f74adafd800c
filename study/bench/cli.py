"""``study bench``: the driver that runs the chosen sections, and the command line that writes
``bench.json``, ``tables.md`` and ``pareto.png`` (each atomically) into a directory it never
overwrites."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from solver.atomic import atomic_write_text

from .config import MODES, SECTIONS, Log
from .engine import bench_compile, bench_speed
from .error import bench_error
from .machine import load_average, machine_info
from .pareto import plot_pareto
from .probes import bench_probes
from .tables import format_all

#: Files of a result directory; a directory holding any of the first two is never written into.
RESULT_FILES = ("bench.json", "tables.md", "pareto.png")


def run_bench(
    mode: str = "quick",
    sections=SECTIONS,
    out: Path | None = None,
    log: Log | None = None,
    dimension: int = 2,
) -> dict:
    """Run the benchmark sections of ``mode`` and return the result document (JSON-able).

    ``dimension = 3`` runs the speed section with hard spheres; the other sections are 2D."""
    cfg = MODES[mode]
    t0 = time.perf_counter()

    def _log(msg: str) -> None:
        if log is not None:
            log(f"[{time.perf_counter() - t0:7.1f} s] {msg}")

    meta = machine_info()
    meta["mode"] = mode
    meta["sections"] = list(sections)
    meta["dimension"] = dimension
    result: dict[str, Any] = {"meta": meta, "config": cfg}
    if "compile" in sections:
        result["compile"] = bench_compile(cfg, _log)
    if "speed" in sections:
        result["speed"] = bench_speed(cfg, _log, dimension)
    if "probes" in sections:
        result["probes"] = bench_probes(cfg, _log)
    if "error" in sections:
        result["error"] = bench_error(cfg, _log)
        if out is not None:
            result["error"]["plot"] = str(plot_pareto(result["error"], out / "pareto.png"))
    meta["load_average_end"] = load_average()
    meta["wall_s"] = time.perf_counter() - t0
    return result


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays as Python numbers and lists, non-finite floats as None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="study bench",
        description="coolgas benchmarks: engine speed, run time against error, "
        "cost of probes (docs/benchmarks.md).",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="a minute-long version with small sizes")
    g.add_argument("--smoke", action="store_true", help=argparse.SUPPRESS)  # seconds; for tests
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON document on stdout instead of the tables",
    )
    p.add_argument(
        "--sections",
        default=",".join(SECTIONS),
        help=f"comma-separated subset of {','.join(SECTIONS)} (default: all)",
    )
    p.add_argument(
        "--out",
        help="directory for bench.json, tables.md and pareto.png "
        "(default: ./study-bench-<mode>-<date>; never overwritten)",
    )
    p.add_argument(
        "--dimension",
        type=int,
        choices=(2, 3),
        default=2,
        help="the speed section with disks (2, default) or spheres (3); the other sections are 2D",
    )
    p.add_argument("-q", "--no-progress", action="store_true", help="no progress lines on stderr")
    return p


def _default_out(mode: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path(f"study-bench-{mode}-{stamp}")


def _sections(text: str) -> tuple[tuple[str, ...], str | None]:
    """The sections of ``--sections``, and the problem with them (None when they are good)."""
    sections = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [s for s in sections if s not in SECTIONS]
    if bad or not sections:
        return sections, (
            f"--sections {text!r}: unknown section(s) {', '.join(bad) or '(none given)'}; "
            f"allowed: {', '.join(SECTIONS)}"
        )
    return sections, None


def _make_out(out: Path) -> str | None:
    """Create the result directory; the problem when it holds results, is a file or cannot be made."""
    if out.exists() and (
        not out.is_dir() or any(out.glob(RESULT_FILES[0])) or any(out.glob(RESULT_FILES[1]))
    ):
        return (
            f"--out {out}: already holds benchmark results (or is a file); "
            "choose another directory so nothing is overwritten"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"--out {out}: cannot create the directory: {exc.strerror or exc}"
    return None


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``study bench`` (returns the exit code: 0 ok, 2 bad usage, 1 failure)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse already printed the problem (or --help)
        return int(exc.code or 0)
    mode = "quick" if args.quick else "smoke" if args.smoke else "full"
    sections, problem = _sections(args.sections)
    out = Path(args.out) if args.out else _default_out(mode)
    if problem is None:
        problem = _make_out(out)
    if problem is not None:
        print(f"study bench: {problem}", file=sys.stderr)
        return 2
    log = None if args.no_progress else (lambda msg: print(msg, file=sys.stderr, flush=True))
    try:
        result = run_bench(mode, sections, out, log, args.dimension)
    except KeyboardInterrupt:
        print("study bench: interrupted", file=sys.stderr)
        return 130
    doc = jsonable(result)
    text = format_all(result)
    atomic_write_text(out / "bench.json", json.dumps(doc, indent=1) + "\n")
    atomic_write_text(out / "tables.md", text)
    print(json.dumps(doc) if args.json else text)
    if log:
        written = RESULT_FILES if "error" in sections else RESULT_FILES[:2]
        log(f"study bench: results in {out}/ ({', '.join(written)})")
    return 0
