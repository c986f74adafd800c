"""The Markdown of ``study bench`` (``tables.md`` and its standard output): a header naming the machine,
then one section per benchmark."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .config import QUANTITIES


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return f"{int(x):,}".replace(",", " ") if abs(int(x)) >= 10_000 else str(int(x))
    x = float(x)
    if not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return f"{x:.{digits}g}"


def _rate(x: float) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x / 1e6:.3f} M"


def _pct(x: float | None, digits: int = 2) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{100.0 * x:.{digits}g} %" if abs(x) < 1 else f"{100.0 * x:.0f} %"


def markdown_table(headers: list[str], rows: list[list[Any]]) -> str:
    """A GitHub-flavoured Markdown table (numbers right-aligned)."""
    cells = [[_fmt(c) for c in r] for r in rows]
    width = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    numeric = [all(_looks_numeric(r[i]) for r in cells) and bool(cells) for i in range(len(headers))]
    out = [
        "| " + " | ".join(h.ljust(w) for h, w in zip(headers, width)) + " |",
        "|"
        + "|".join(("-" * (w + 1) + ":") if num else ("-" * (w + 2)) for w, num in zip(width, numeric))
        + "|",
    ]
    for r in cells:
        out.append(
            "| "
            + " | ".join(c.rjust(w) if num else c.ljust(w) for c, w, num in zip(r, width, numeric))
            + " |"
        )
    return "\n".join(out)


def _looks_numeric(s: str) -> bool:
    s = s.replace(" ", "").replace("%", "").replace("M", "").replace("x", "")
    try:
        float(s)
        return True
    except ValueError:
        return s in ("-", "nan", "inf")


# ---- header ----------------------------------------------------------------------------------------
def format_header(meta: dict) -> str:
    la = meta.get("load_average_start")
    la_end = meta.get("load_average_end")
    lines = [
        f"coolgas `study bench --{meta['mode']}`" if meta["mode"] != "full" else "coolgas `study bench`",
        f"date: {meta['date']}; machine: {meta['cpu']}, {meta['cores']} cores"
        + (f", {meta['memory_gb']:.1f} GB" if meta.get("memory_gb") else "")
        + f"; host {meta['host']}",
        (
            f"software: python {meta['python']}, numpy {meta['numpy']}, numba {meta['numba']}, "
            f"coolgas {meta['coolgas']} ({meta['git_commit']})"
        ),
        "load average (1, 5, 15 min): start "
        + (", ".join(f"{x:.2f}" for x in la) if la else "-")
        + ("; end " + ", ".join(f"{x:.2f}" for x in la_end) if la_end else "")
        + (f"; bench wall time {meta['wall_s']:.0f} s" if meta.get("wall_s") else ""),
    ]
    return "\n".join(lines)


# ---- 1. speed and compile --------------------------------------------------------------------------
_SPEED_HEADERS = [
    "sweep",
    "N",
    "nu",
    "r",
    "tc (s)",
    "collisions/s",
    "timed collisions",
    "crossings/coll",
    "set-up (s)",
    "state B/particle",
    "RSS growth B/particle",
    "peak RSS (MB)",
]

_COMPILE_HEADERS = [
    "",
    "import solver (s)",
    "first Simulation (s)",
    "first elastic loop (s)",
    "first r < 1 loop (s)",
    "whole process (s)",
]


def _speed_line(r: dict) -> list:
    return [
        r["sweep"],
        r["n_particles"],
        r["packing_fraction"],
        r["restitution"],
        r["tc"],
        _rate(r["collisions_per_s"]),
        f"{r['collisions']} x {r['repeats']}" if r["repeats"] > 1 else r["collisions"],
        r["crossings_per_collision"],
        r["setup_s"],
        r["bytes_per_particle"],
        r["rss_growth_per_particle"] if r["n_particles"] >= 30_000 else None,
        r["peak_rss_mb"],
    ]


def format_speed(speed: dict, compile_: dict | None) -> str:
    dim = speed.get("dimension", 2)
    what = "" if dim == 2 else ", hard spheres (3D)"
    out = [f"### 1. Engine speed (pair collisions per second of the event loop{what})\n"]
    out.append(markdown_table(_SPEED_HEADERS, [_speed_line(r) for r in speed["rows"]]))
    out.append(
        "\nr = 0.8 rows cool from t = 0 for the timed collisions (TC model, tc = 1e-5 s); "
        "'x k': median of k runs with different seeds. RSS growth is shown for N >= 3e4 only."
    )
    if compile_:
        out.append("\n#### Compilation and start-up (a fresh process; N = 1000)\n")
        body = [
            [
                phase if phase == "cached" else "empty cache (compile)",
                r["import_s"],
                r["setup_s"],
                r["elastic_loop_s"],
                r["inelastic_loop_s"],
                r["process_s"],
            ]
            for phase, r in compile_.items()
        ]
        out.append(markdown_table(_COMPILE_HEADERS, body))
    return "\n".join(out)


# ---- 2. run time against error ---------------------------------------------------------------------
_ERROR_FAMILIES = (
    ("haff", ["haff_energy", "haff_energy_theory"], "r = 0.99: Haff-regime energy"),
    ("cluster", ["decay_exponent", "mean_cluster_size", "pc_chi"], "r = 0.9: cluster regime"),
)
_KNOB_ORDER = {"N": 0, "seeds": 1, "samples/decade": 2, "tc": 3, "equilibrate": 4}


def _references_table(error: dict) -> str:
    rows = []
    for q, ref in error["references"].items():
        if q == "haff_energy_theory":
            continue
        shown = (
            "E/Haff = " + ", ".join(f"{x:.4f}" for x in ref["value_over_theory"])
            if q == "haff_energy"
            else _fmt(ref["value"], 4)
        )
        rows.append(
            [
                q,
                QUANTITIES[q],
                ref["n_particles"],
                ref["seeds"],
                shown,
                _pct(ref["sem_relative"]),
                ref["wall_s"],
            ]
        )
    hdr = ["quantity", "definition", "N", "seeds", "value", "its own error (jackknife)", "wall (s)"]
    return markdown_table(hdr, rows)


def _family_table(error: dict, fam: str, qs: list[str]) -> str | None:
    """One family's settings, one column per quantity: error (value); None without rows."""
    rows = sorted(
        (r for r in error["rows"] if r["family"] == fam),
        key=lambda r: (
            _KNOB_ORDER.get(r["knob"], 9),
            r["n_particles"],
            r["tc"],
            r["equilibrate"],
            r["samples_per_decade"] or 0,
            r["seeds"],
        ),
    )
    if not rows:
        return None
    hdr = ["vary", "N", "seeds", "samples/decade", "tc (s)", "equil.", "wall (s)"]
    hdr += [f"{q} (value)" if i == 0 and fam == "haff" else q for i, q in enumerate(qs)]
    body = []
    for r in rows:
        line = [
            r["knob"],
            r["n_particles"],
            r["seeds"],
            r["samples_per_decade"],
            r["tc"],
            r["equilibrate"],
            r["wall_s"],
        ]
        for q in qs:
            if r.get("collapsed") and not math.isfinite(r["errors"][q]):
                line.append(f"collapse ({r['collapsed']} runs)")
            else:
                line.append(f"{_pct(r['errors'][q])} ({_fmt(r['values'][q], 4)})")
        body.append(line)
    return markdown_table(hdr, body)


def _cheapest_table(error: dict) -> str:
    hdr = ["quantity", "target", "N", "seeds", "samples/decade", "tc (s)", "equil.", "wall (s)", "error"]
    body = [
        [
            c["quantity"],
            _pct(c["target"]) if c["reached"] else f"{_pct(c['target'])}: not reached; best",
            c["n_particles"],
            c["seeds"],
            c["samples_per_decade"],
            c["tc"],
            c["equilibrate"],
            c["wall_s"],
            _pct(c["error"]),
        ]
        for c in error["cheapest"]
        if c.get("n_particles")
    ]
    return markdown_table(hdr, body)


def format_error(error: dict) -> str:
    out = ["### 2. Run time against error\n", "References (other seeds than the settings'):\n"]
    out.append(_references_table(error))
    out.append(
        "\nError = RMS over disjoint seed groups of |value/reference - 1| (Haff: also RMS over "
        "tau = 1..5); wall = run time (set-up, equilibration, cooling, probes) of the runs of "
        "one group. One knob at a time around the base (tc = 1e-5 s, 50 elastic collisions "
        "per particle before t = 0, nu = 0.25, 10 samples per decade).\n"
    )
    for fam, qs, title in _ERROR_FAMILIES:
        table = _family_table(error, fam, qs)
        if table is not None:
            out += [f"{title}:\n", table, ""]
    out.append("#### Cheapest settings that reach a target error\n")
    out.append(_cheapest_table(error))
    if error.get("plot"):
        out.append(f"\nPlot (error against wall time, Pareto front): {error['plot']}")
    return "\n".join(out)


# ---- 3. probes -------------------------------------------------------------------------------------
_LOOP_HEADERS = [
    "N",
    "variant",
    "collisions/s (wall)",
    "vs bare",
    "cost",
    "spread of rounds",
    "collisions per CPU-s",
    "cost (CPU)",
]
_SAMPLE_HEADERS = [
    "N",
    "probe",
    "ms per sample",
    "us per particle",
    "= collisions",
    "= collisions per particle",
]


def _loop_line(r: dict) -> list:
    own = r["variant"] in ("bare", "solver.bench")  # no cost of their own
    return [
        r["n_particles"],
        r["variant"],
        _rate(r["collisions_per_s"]),
        f"{r['relative_to_bare']:.3f}",
        "-" if own else _pct(r["cost"]),
        _pct(r["spread"]),
        _rate(r["collisions_per_cpu_s"]),
        "-" if own else _pct(r["cpu_cost"]),
    ]


def _checks_text(ch: dict) -> str:
    return (
        f"\nN = {ch['n_particles']}: bare run / solver.bench = "
        f"{ch['bare_over_solver_bench_cpu']:.3f} in CPU time ({ch['bare_over_solver_bench']:.3f} "
        f"in wall time; required within 3 %: {'yes' if ch['bare_within_3_percent'] else 'NO'}); "
        f"all bookkeeping together costs {_pct(ch['all_bookkeeping_cpu_cost'])} of the event rate "
        f"in CPU time ({_pct(ch['all_bookkeeping_cost'])} in wall time; required <= 15 %: "
        f"{'yes' if ch['all_bookkeeping_within_15_percent'] else 'NO'}). The checks use CPU time, "
        "which other processes on the machine hardly change; on a quiet machine both agree. "
        "A probe that is not asked for is not constructed and its bookkeeping is not compiled "
        "into the loop: it costs nothing.\n"
    )


def format_probes(probes: dict) -> str:
    out = [
        "### 3. Cost of probes\n",
        (
            "In-loop bookkeeping (elastic, nu = 0.25; a bare run is "
            "sampled 20 times on a time grid, as a campaign run; 'solver.bench' is the engine's own "
            "benchmark):\n"
        ),
        markdown_table(_LOOP_HEADERS, [_loop_line(r) for r in probes["loop"]]),
        _checks_text(probes["checks"]),
        "Sample probes (one call at a sample time; state r = 0.9 at tau = 50):\n",
    ]
    body = [
        [
            r["n_particles"],
            r["probe"],
            r["ms_per_sample"],
            r["us_per_particle"],
            round(r["equivalent_collisions"]),
            r["equivalent_collisions_per_particle"],
        ]
        for r in probes["samples"]
    ]
    out.append(markdown_table(_SAMPLE_HEADERS, body))
    return "\n".join(out)


def format_all(result: dict) -> str:
    """The whole Markdown document of a result (the sections it has)."""
    parts = [format_header(result["meta"])]
    if "speed" in result:
        parts.append(format_speed(result["speed"], result.get("compile")))
    elif "compile" in result:
        parts.append(format_speed({"rows": []}, result["compile"]))
    if "error" in result:
        parts.append(format_error(result["error"]))
    if "probes" in result:
        parts.append(format_probes(result["probes"]))
    return "\n\n".join(parts) + "\n"
