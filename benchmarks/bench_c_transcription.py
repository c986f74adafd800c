"""The 3D event loop against its own line-by-line C transcription: is numba or the algorithm the limit?

::

    python benchmarks/bench_c_transcription.py                      # N = 1e4, nu = 0.25, 8 rounds
    python benchmarks/bench_c_transcription.py --n 100000 --rounds 6
    python benchmarks/bench_c_transcription.py --cc "python -m ziglang cc" --json   # clang (ziglang)
    python benchmarks/bench_c_transcription.py --variant second-candidate --variant half-cells

``benchmarks/c/loop3.c`` is the elastic 3D cell loop of ``solver/engine.py`` (``make_advance`` with
``dimension=3``: ``predict3``, ``tree_update``, ``move_to3``, ``collide3``, ``cross3``, the cell
lists) written out in C with the same operations in the same order. The script compiles it
(``--cc``, a command, default ``$CC`` or ``gcc``; ``--cflags`` plus ``-ffp-contract=off``, since a
fused multiply-add would change the bits, and numba does not contract), builds one equilibrated elastic
state, and then, for each round, writes the state to a file, runs ``--events`` events with the
numba loop (called directly, without synchronisations) and with the C program from the same state,
in alternating order, and compares the two final states (P, Q, I and the event tree) bit for bit.
A round whose states differ stops the script with exit code 1 and no speed: the transcription no
longer matches the engine. The numba loop runs without the upcoming-event lookahead (the C program
has none; from N = 30000 on the engine's own runs use it, results do not depend on it).

``--variant NAME`` (repeatable) also builds a variant of loop3.c that is not the engine's algorithm
and not bit for bit, runs it from the same state in each round and reports its speed over the plain
C program's: ``second-candidate`` (each sphere keeps its second-earliest contact, which replaces a
candidate gone stale: fewer full predictions) and ``half-cells`` (cells of half a diameter, the 125
around a sphere walked by occupancy bits: fewer candidates, twice the crossings). A variant must keep
the elastic gas's kinetic energy (relative change <= 1e-9) and leave no overlapping pair (its end
state is put into a scratch ``Simulation`` with ``set_state``, which refuses overlaps beyond 1e-12 of
a diameter; exit code 1 otherwise); its collisions per unit of simulated time are printed against
the transcription's (the same gas: they agree to a few 0.1 %).

Printed: per round both rates (collisions per CPU-second; the C program times its loop alone) and
the ratio numba / C; then the median ratio and its quartiles. Needs a C compiler; not a test
(pytest does not collect it; tests/unit/test_c_transcription.py checks it on a small box).
Results: docs/performance-notes.md, session 19.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SOURCE = REPO / "benchmarks" / "c" / "loop3.c"


def _compile(cc: str, cflags: str, dest: Path, name: str = "loop3", defines: tuple[str, ...] = ()) -> Path:
    words = shlex.split(cc)
    exe = shutil.which(words[0]) if words else None
    if exe is None:
        raise SystemExit(f"bench_c_transcription: C compiler {cc!r} not found (set --cc or $CC)")
    out = dest / name
    cmd = [
        exe,
        *words[1:],
        *shlex.split(cflags),
        "-ffp-contract=off",
        *defines,
        "-o",
        str(out),
        str(SOURCE),
        "-lm",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"bench_c_transcription: {' '.join(cmd)} failed:\n{res.stderr}")
    return out


def _run_c(exe: Path, state_in: Path, state_out: Path, events: int) -> dict[str, float]:
    """One run of the compiled loop: its printed fields ("events", "rate_Mps", ...) as numbers."""
    res = subprocess.run(
        [str(exe), str(state_in), str(state_out), str(events)], capture_output=True, text=True
    )
    if res.returncode != 0:
        raise SystemExit(f"bench_c_transcription: {exe.name} failed: {res.stderr.strip()}")
    f = res.stdout.split()
    return {k: float(v) for k, v in zip(f[0::2], f[1::2])}


def _dump(sim, path: Path) -> None:
    """The loop's state in loop3.c's input format (header, then the arrays, C order)."""
    arrays = (
        (sim.P, np.float64),
        (sim.Q, np.float64),
        (sim.I, np.int32),
        (sim.head, np.int32),
        (sim.tk, np.float64),
        (sim.ti, np.int32),
        (sim.toff, np.int64),
    )
    with open(path, "wb") as f:
        hdr = [sim.scene.n_particles, sim.nc, sim.head.size, sim.tk.size, sim.ti.size, sim.toff.size]
        np.array(hdr, dtype=np.int64).tofile(f)
        np.array([sim.w, sim.L], dtype=np.float64).tofile(f)
        for a, dt in arrays:
            np.ascontiguousarray(a, dtype=dt).tofile(f)


def _read_out(sim, path: Path) -> dict[str, np.ndarray]:
    out = {}
    with open(path, "rb") as f:
        for name, dt in (
            ("P", np.float64),
            ("Q", np.float64),
            ("I", np.int32),
            ("tk", np.float64),
            ("ti", np.int32),
        ):
            ref = getattr(sim, name)
            out[name] = np.fromfile(f, dtype=dt, count=ref.size).reshape(ref.shape)
    return out


def _same_bytes(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit equal (a -0.0 for a 0.0, or another NaN, is a difference)."""
    return np.array_equal(np.ascontiguousarray(a).view(np.uint8), np.ascontiguousarray(b).view(np.uint8))


#: loop3.c's variants (not the engine's algorithm, not bit for bit): option value -> (define, what)
VARIANTS = {
    "second-candidate": ("-DSECOND_CANDIDATE", "a second candidate for stale events"),
    "half-cells": ("-DHALF_CELLS", "cells of half a diameter, 125 of them walked by occupancy bits"),
}


def _variant_check(check, sim, P: np.ndarray, t: float, k0: float) -> tuple[float, str]:
    """A variant's end state put into the scratch Simulation ``check`` at time t: the relative change
    of the kinetic energy from ``k0`` (:meth:`Simulation.kinetic_energy`) and, if spheres overlap,
    :meth:`Simulation.set_state`'s refusal (beyond 1e-12 of a diameter), else ``""``."""
    from solver import engine as E

    dt = t - P[:, E.TL]
    x = np.stack(
        [P[:, E.X] + P[:, E.VX] * dt, P[:, E.Y] + P[:, E.VY] * dt, P[:, E.Z] + P[:, E.VZ] * dt], axis=1
    )
    pos, vel = np.empty_like(x), np.empty_like(x)
    pos[sim.ids] = x  # rows -> particle ids
    vel[sim.ids] = P[:, [E.VX, E.VY, E.VZ]]
    try:
        check.set_state(pos, vel)
    except ValueError as e:
        return math.nan, str(e)
    return abs(check.kinetic_energy() - k0) / k0, ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10_000, help="spheres (default 10000)")
    ap.add_argument("--packing-fraction", type=float, default=0.25)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--warm", type=float, default=2.0, help="collisions per sphere before the rounds")
    ap.add_argument("--events", type=int, default=1_000_000, help="events per round (default 1e6)")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument(
        "--cc", default=os.environ.get("CC", "gcc"), help="C compiler command (default $CC or gcc)"
    )
    ap.add_argument(
        "--cflags",
        default="-O3 -march=native",
        help='flags, e.g. --cflags="-O2 -march=native" (-ffp-contract=off is always added)',
    )
    ap.add_argument(
        "--variant",
        action="append",
        choices=sorted(VARIANTS),
        default=[],
        help="also run this variant of loop3.c (not the engine's algorithm) against the C loop; repeatable",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    a = ap.parse_args(argv)
    if a.events < 1 or a.rounds < 1 or a.warm < 0:
        ap.error("--events and --rounds must be >= 1 and --warm >= 0")
    variants = list(dict.fromkeys(a.variant))

    from solver import Scene, Simulation
    from solver import engine as E

    scene = Scene(
        n_particles=a.n, packing_fraction=a.packing_fraction, restitution=1.0, seed=a.seed, dimension=3
    )
    sim = Simulation(scene, neighbour_list=False)
    sim.lookahead = 0  # the transcription has no lookahead; results do not depend on it
    sim.advance_collisions(max(1, int(a.warm * a.n)))
    if sim._rank_arg is not None:
        raise SystemExit("bench_c_transcription: the rows were re-sorted (ranked ties): use a smaller --warm")
    kernel = sim._kernel(1.0, 0.0)
    root = int(sim.toff[-2])
    check = Simulation(scene, neighbour_list=False) if variants else None  # the variants' end states
    rows = []
    with tempfile.TemporaryDirectory(prefix="coolgas-c-") as tmp:
        tmp = Path(tmp)
        exe = _compile(a.cc, a.cflags, tmp)
        vexe = {v: _compile(a.cc, a.cflags, tmp, f"loop3_{v}", (VARIANTS[v][0],)) for v in variants}
        state_in, state_out, variant_out = tmp / "state.bin", tmp / "out.bin", tmp / "variant.bin"
        got = {}  # this round's results
        for rnd in range(a.rounds):
            _dump(sim, state_in)
            got.clear()
            got["k0"] = sim.kinetic_energy()
            got["t_start"] = t_start = float(sim.tk[root])

            def run_numba():
                c0 = int(sim.stats[E.S_COLL])
                t0 = time.process_time()
                kernel(
                    sim.P, sim.Q, sim.I, sim.nc, sim.w, sim.L, sim.head, sim.tk, sim.ti, sim.toff, 0,
                    sim.streak, sim.stats, sim.fstats, 1.0, 0.0, 1e300, a.events, 1 << 62, sim._t_ref,
                    sim.prof, None,
                )  # fmt: skip
                got["numba"] = (int(sim.stats[E.S_COLL]) - c0) / (time.process_time() - t0)

            def run_c():
                got["c"] = _run_c(exe, state_in, state_out, a.events)

            def run_variant(v):
                res = _run_c(vexe[v], state_in, variant_out, a.events)
                out = _read_out(sim, variant_out)
                t_end = float(out["tk"][root])
                # elastic: the energy stays, and no two spheres overlap
                res["drift"], res["overlap"] = _variant_check(check, sim, out["P"], t_end, got["k0"])
                res["per_time"] = res["collisions"] / (t_end - got["t_start"])
                got[v] = res

            runs = [run_numba, run_c] + [functools.partial(run_variant, v) for v in variants]
            for run in runs if rnd % 2 == 0 else runs[::-1]:
                run()
            out = _read_out(sim, state_out)
            differ = [k for k in out if not _same_bytes(out[k], getattr(sim, k))]
            if differ:
                print(
                    f"bench_c_transcription: round {rnd + 1}: the C state differs from the engine's in "
                    f"{differ}: benchmarks/c/loop3.c no longer matches solver/engine.py (or --cflags changed "
                    "its arithmetic); no speed reported",
                    file=sys.stderr,
                )
                return 1
            c_rate = got["c"]["rate_Mps"] * 1e6
            c_per_time = got["c"]["collisions"] / (float(sim.tk[root]) - t_start)
            row = dict(round=rnd + 1, numba=got["numba"], c=c_rate, ratio=got["numba"] / c_rate)
            text = (
                f"round {rnd + 1}: numba {got['numba'] / 1e6:.3f} M/s, C {c_rate / 1e6:.3f} M/s, "
                f"numba / C {row['ratio']:.3f}, states identical"
            )
            for v in variants:
                r = got[v]
                if r["overlap"] or not r["drift"] <= 1e-9:
                    why = r["overlap"] or f"it changed the kinetic energy by {r['drift']:.3g} (relative)"
                    print(
                        f"bench_c_transcription: round {rnd + 1}: the {v} variant is wrong in an elastic "
                        f"gas: {why}; no speed reported",
                        file=sys.stderr,
                    )
                    return 1
                row[v] = dict(
                    rate=r["rate_Mps"] * 1e6,
                    ratio=r["rate_Mps"] * 1e6 / c_rate,
                    collisions_per_time_ratio=r["per_time"] / c_per_time,
                    drift=r["drift"],
                    crossings_per_collision=r["crossings"] / max(r["collisions"], 1),
                )
                if v == "second-candidate":
                    row[v]["promoted_per_stale"] = r["promoted"] / max(r["stale"], 1)
                text += (
                    f"; {v} {r['rate_Mps']:.3f} M/s, / C {row[v]['ratio']:.3f} (collision rate in time "
                    f"{row[v]['collisions_per_time_ratio']:.4f} of C's, energy kept to {r['drift']:.1e}, "
                    "no overlaps)"
                )
            rows.append(row)
            if not a.json:
                print(text, flush=True)

    def med_q(vals):
        vals = list(vals)
        q = statistics.quantiles(vals, n=4) if len(vals) >= 2 else [vals[0]] * 3
        return statistics.median(vals), q[0], q[2]

    m, q1, q3 = med_q(r["ratio"] for r in rows)
    summary = dict(
        n=a.n,
        packing_fraction=a.packing_fraction,
        cc=a.cc,
        cflags=a.cflags + " -ffp-contract=off",
        events=a.events,
        median_numba=statistics.median(r["numba"] for r in rows),
        median_c=statistics.median(r["c"] for r in rows),
        median_ratio=m,
        q1=q1,
        q3=q3,
        variants={},
        rounds=rows,
    )
    for v in variants:
        vm, vq1, vq3 = med_q(r[v]["ratio"] for r in rows)
        summary["variants"][v] = dict(median_ratio=vm, q1=vq1, q3=vq3)
    if a.json:
        print(json.dumps(summary))
    else:
        print(
            f"N = {a.n}, nu = {a.packing_fraction}, {a.cc} {summary['cflags']}: "
            f"numba {summary['median_numba'] / 1e6:.3f} M/s, C {summary['median_c'] / 1e6:.3f} M/s "
            f"(medians); numba / C {m:.3f} (quartiles {q1:.3f}-{q3:.3f}); every round's final states "
            "bit for bit the same"
        )
        for v, d in summary["variants"].items():
            print(
                f"{v} ({VARIANTS[v][1]}) / C: {d['median_ratio']:.3f} (quartiles {d['q1']:.3f}-{d['q3']:.3f})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
