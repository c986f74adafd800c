"""What the 2D prediction's cost per scanned disk is made of (issue 15, the cluster regime).

::

    python benchmarks/bench_predict2.py                      # N = 1e4 states, 5 interleaved rounds
    python benchmarks/bench_predict2.py --n 99856 --rounds 3  # the campaign's N (states made once, long)
    python benchmarks/bench_predict2.py --serial --orders random   # the tables of the notes
    python benchmarks/bench_predict2.py --json

States: the cached ``jobs/luding2002.toml`` states of ``benchmarks/profile_workload.py`` (r = 0.9 and
0.6 at tau = 1, 100, 1000; made once into ``~/.cache/coolgas-profile`` if missing) and a homogeneous
elastic state at nu = 0.25 (``Scene(n, packing_fraction=0.25)``, 20 collisions per disk after set-up).
Each state is frozen at its next event time ``t`` and every disk's event is predicted from it with
``kind = FULL``, in row order and in a random order (the event loop predicts at random places), by
kernels that do a growing part of the work:

- ``predict``: ``solver.engine.predict``'s code, called (not inlined; crossing time, the 9-cell walk, the
  pair arithmetic and its branches, the stores);
- ``47d795b``: the prediction as it was in 47d795b (not inlined, the candidate stored in a branch);
- ``inlined``: ``predict`` inlined by numba into the sweep (no call);
- ``fused``: the walk, the row loads and the pair arithmetic in one loop, without the crossing time
  and the stores; ``fused-sel``: the same with the tests as selects;
- ``walk``: the cell of i, the 9 cell heads and the list walk ``k = I[k, NXT]``, summing the ids;
- ``walk+rows``: the walk and the six loads of each candidate's P row (x, y, vx, vy, tl, radius),
  summed per column, no pair arithmetic;
- ``arith``: the pair arithmetic and its branches exactly as in ``predict`` (``b < 0``, the
  ``dist < -2 b best`` pre-test, ``disc > 0``, ``s < best``) on the candidates gathered beforehand (not
  timed) into one contiguous buffer, in scan order: no list walk, no random loads;
- ``arith-sel``: the same arithmetic on the same buffer without branches (every candidate's s computed,
  the tests as selects), so ``arith - arith-sel`` bounds what the branches cost.

CPU time (``time.process_time``) per full prediction of all N disks, as ns per disk, the median of
interleaved rounds (every kernel once per state per round); ``--serial`` puts an ``lfence`` between
two disks (latency, as in the event loop, instead of throughput: without it one disk's prediction
overlaps the next one's). Also per state: the mean candidates per prediction (other disks in the
9 cells), the shares of candidates passing ``b < 0``, the pre-test and ``disc > 0``, and the
running-best updates per prediction. Timings are ratios on a shared machine:
compare kernels within a row, not rows across runs. Not a test: pytest does not collect it.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

from solver import engine as E  # noqa: E402

X, Y, VX, VY, TL, RAD = E.X, E.Y, E.VX, E.VY, E.TL, E.RAD
CELL, NXT = E.CELL, E.NXT
JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy", boundscheck=False)


@intrinsic
def lfence(typingctx):
    """``lfence``: later instructions start only when every earlier one has completed, so that one
    disk's prediction does not overlap the next one's (``--serial``: latency, as in the event loop,
    where each prediction waits for the event before it, instead of throughput)."""

    def codegen(context, builder, signature, args):
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse2.lfence"
        )
        builder.call(fn, [])
        return context.get_dummy_value()

    return types.void(), codegen


#: ``predict`` compiled as a called function: ``solver.engine.predict`` is ``inline="always"``, so a
#: sweep calling it would inline it; this copy keeps the call, whose cost ``predict - inlined`` shows
predict_called = njit(**JIT)(E.predict.py_func)


@njit(**JIT)
def k_predict(P, Q, I, t, nc, w, L, head, order, sweeps, serial):
    acc = 0.0
    for _ in range(sweeps):
        for q in range(order.shape[0]):
            if serial:
                lfence()
            acc += predict_called(P, Q, I, order[q], t, E.FULL, nc, w, L, head)
    return acc


#: ``predict`` inlined by numba into the sweep (no call: no reference counts of its array arguments)
predict_inline = njit(inline="always", **JIT)(E.predict.py_func)


@njit(**JIT)
def k_predict_inline(P, Q, I, t, nc, w, L, head, order, sweeps, serial):
    acc = 0.0
    for _ in range(sweeps):
        for q in range(order.shape[0]):
            if serial:
                lfence()
            acc += predict_inline(P, Q, I, order[q], t, E.FULL, nc, w, L, head)
    return acc


def _predict_branch_stores():
    """``predict`` as in 47d795b: the candidate stored only when one was found (a branch), which left
    numba an incref/decref pair of Q and I per call; None if ``predict``'s source no longer matches."""
    import inspect
    import textwrap

    src = textwrap.dedent(inspect.getsource(E.predict.py_func))
    src = "\n".join(line for line in src.splitlines() if not line.startswith("@njit"))
    new = src.split("    # the candidate stored unconditionally")
    if len(new) != 2:
        return None
    old = (
        new[0]
        + "    if bp >= 0:\n        Q[i, CT] = t + best\n        I[i, CP] = bp\n        I[i, CPC] = bpc\n"
        + "    return min(Q[i, CT], Q[i, XT])\n"
    )
    ns = dict(vars(E))
    exec(old, ns)
    return njit(**{**JIT, "cache": False})(ns["predict"])


predict_old = _predict_branch_stores()


@njit(**{**JIT, "cache": False})
def k_predict_old(P, Q, I, t, nc, w, L, head, order, sweeps, serial):
    acc = 0.0
    for _ in range(sweeps):
        for q in range(order.shape[0]):
            if serial:
                lfence()
            acc += predict_old(P, Q, I, order[q], t, E.FULL, nc, w, L, head)
    return acc


@njit(**JIT)
def k_walk(P, I, nc, head, order, sweeps, serial):
    acc = 0
    for _ in range(sweeps):
        for q in range(order.shape[0]):
            if serial:
                lfence()
            i = order[q]
            c = I[i, CELL]
            cx = c % nc
            cy = c // nc
            for ny in range(cy - 1, cy + 2):
                my = ny
                if my < 0:
                    my += nc
                elif my >= nc:
                    my -= nc
                for nx in range(cx - 1, cx + 2):
                    mx = nx
                    if mx < 0:
                        mx += nc
                    elif mx >= nc:
                        mx -= nc
                    k = head[my * nc + mx]
                    while k >= 0:
                        if k != i:
                            acc += k
                        k = I[k, NXT]
    return float(acc)


@njit(**JIT)
def k_walk_rows(P, I, nc, L, head, order, sweeps, serial):
    ax = ay = avx = avy = atl = ar = 0.0
    for _ in range(sweeps):
        for q in range(order.shape[0]):
            if serial:
                lfence()
            i = order[q]
            c = I[i, CELL]
            cx = c % nc
            cy = c // nc
            for ny in range(cy - 1, cy + 2):
                my = ny
                if my < 0:
                    my += nc
                elif my >= nc:
                    my -= nc
                for nx in range(cx - 1, cx + 2):
                    mx = nx
                    if mx < 0:
                        mx += nc
                    elif mx >= nc:
                        mx -= nc
                    k = head[my * nc + mx]
                    while k >= 0:
                        if k != i:
                            ax += P[k, X]
                            ay += P[k, Y]
                            avx += P[k, VX]
                            avy += P[k, VY]
                            atl += P[k, TL]
                            ar += P[k, RAD]
                        k = I[k, NXT]
    return ax + ay + avx + avy + atl + ar


@njit(**JIT)
def gather(P, I, nc, L, head, order):
    """The candidates of every disk (in ``order``, scan order within): rows (x, y, vx, vy, tl, radius,
    sx, sy), the per-disk rows (x, y, vx, vy, tl, radius) and the offsets ``start``."""
    n = order.shape[0]
    start = np.zeros(n + 1, dtype=np.int64)
    m = 0
    for q in range(n):  # count
        i = order[q]
        c = I[i, CELL]
        cx = c % nc
        cy = c // nc
        for ny in range(cy - 1, cy + 2):
            my = (ny + nc) % nc
            for nx in range(cx - 1, cx + 2):
                mx = (nx + nc) % nc
                k = head[my * nc + mx]
                while k >= 0:
                    if k != i:
                        m += 1
                    k = I[k, NXT]
        start[q + 1] = m
    cand = np.empty((m, 8))
    own = np.empty((n, 6))
    m = 0
    for q in range(n):
        i = order[q]
        for col in range(6):
            own[q, col] = P[i, col]
        c = I[i, CELL]
        cx = c % nc
        cy = c // nc
        for ny in range(cy - 1, cy + 2):
            sy = 0.0
            my = ny
            if my < 0:
                my += nc
                sy = -L
            elif my >= nc:
                my -= nc
                sy = L
            for nx in range(cx - 1, cx + 2):
                sx = 0.0
                mx = nx
                if mx < 0:
                    mx += nc
                    sx = -L
                elif mx >= nc:
                    mx -= nc
                    sx = L
                k = head[my * nc + mx]
                while k >= 0:
                    if k != i:
                        for col in range(6):
                            cand[m, col] = P[k, col]
                        cand[m, 6] = sx
                        cand[m, 7] = sy
                        m += 1
                    k = I[k, NXT]
    return cand, own, start


@njit(**JIT)
def k_arith(cand, own, start, t, sweeps, stats, serial):
    """predict's pair arithmetic and branches on the gathered candidates; ``stats`` (if len >= 4):
    candidates with b < 0, passing the pre-test, with disc > 0, running-best updates."""
    acc = 0.0
    count = stats.shape[0] >= 4
    for _ in range(sweeps):
        for q in range(own.shape[0]):
            if serial:
                lfence()
            dtl = t - own[q, TL]
            xi = own[q, X] + own[q, VX] * dtl
            yi = own[q, Y] + own[q, VY] * dtl
            vxi = own[q, VX]
            vyi = own[q, VY]
            ri = own[q, RAD]
            best = math.inf
            for m in range(start[q], start[q + 1]):
                dtk = t - cand[m, TL]
                dx = cand[m, X] + cand[m, VX] * dtk + cand[m, 6] - xi
                dy = cand[m, Y] + cand[m, VY] * dtk + cand[m, 7] - yi
                dvx = cand[m, VX] - vxi
                dvy = cand[m, VY] - vyi
                b = dx * dvx + dy * dvy
                if b < 0.0:
                    if count:
                        stats[0] += 1
                    sig = ri + cand[m, RAD]
                    dist = dx * dx + dy * dy - sig * sig
                    if dist < -2.0 * b * best:
                        if count:
                            stats[1] += 1
                        v2 = dvx * dvx + dvy * dvy
                        disc = b * b - v2 * dist
                        if disc > 0.0:
                            if count:
                                stats[2] += 1
                            if dist <= 0.0:
                                s = 0.0
                            else:
                                s = dist / (-b + math.sqrt(disc))
                            if s < best:
                                if count:
                                    stats[3] += 1
                                best = s
            if best < math.inf:
                acc += best
    return acc


@njit(**JIT)
def k_arith_select(cand, own, start, t, sweeps, serial):
    """The same arithmetic with every candidate's s computed and the tests as selects (no branches)."""
    acc = 0.0
    for _ in range(sweeps):
        for q in range(own.shape[0]):
            if serial:
                lfence()
            dtl = t - own[q, TL]
            xi = own[q, X] + own[q, VX] * dtl
            yi = own[q, Y] + own[q, VY] * dtl
            vxi = own[q, VX]
            vyi = own[q, VY]
            ri = own[q, RAD]
            best = math.inf
            for m in range(start[q], start[q + 1]):
                dtk = t - cand[m, TL]
                dx = cand[m, X] + cand[m, VX] * dtk + cand[m, 6] - xi
                dy = cand[m, Y] + cand[m, VY] * dtk + cand[m, 7] - yi
                dvx = cand[m, VX] - vxi
                dvy = cand[m, VY] - vyi
                b = dx * dvx + dy * dvy
                sig = ri + cand[m, RAD]
                dist = dx * dx + dy * dy - sig * sig
                v2 = dvx * dvx + dvy * dvy
                disc = b * b - v2 * dist
                s = dist / (-b + math.sqrt(disc))
                s = 0.0 if dist <= 0.0 else s
                ok = (b < 0.0) & (disc > 0.0) & (dist < -2.0 * b * best)
                best = s if ok & (s < best) else best
            if best < math.inf:
                acc += best
    return acc


@njit(**JIT)
def k_fused(P, I, t, nc, L, head, order, sweeps, select, serial):
    """The walk, the row loads and the pair arithmetic in one loop, as in ``predict`` without the
    crossing time and the stores (inlined: no call); ``select``: the tests as selects, no branches."""
    acc = 0.0
    for _ in range(sweeps):
        for q in range(order.shape[0]):
            if serial:
                lfence()
            i = order[q]
            c = I[i, CELL]
            cx = c % nc
            cy = c // nc
            dtl = t - P[i, TL]
            xi = P[i, X] + P[i, VX] * dtl
            yi = P[i, Y] + P[i, VY] * dtl
            vxi = P[i, VX]
            vyi = P[i, VY]
            ri = P[i, RAD]
            best = math.inf
            for ny in range(cy - 1, cy + 2):
                sy = 0.0
                my = ny
                if my < 0:
                    my += nc
                    sy = -L
                elif my >= nc:
                    my -= nc
                    sy = L
                for nx in range(cx - 1, cx + 2):
                    sx = 0.0
                    mx = nx
                    if mx < 0:
                        mx += nc
                        sx = -L
                    elif mx >= nc:
                        mx -= nc
                        sx = L
                    k = head[my * nc + mx]
                    while k >= 0:
                        if k != i:
                            dtk = t - P[k, TL]
                            dx = P[k, X] + P[k, VX] * dtk + sx - xi
                            dy = P[k, Y] + P[k, VY] * dtk + sy - yi
                            dvx = P[k, VX] - vxi
                            dvy = P[k, VY] - vyi
                            b = dx * dvx + dy * dvy
                            if select:
                                sig = ri + P[k, RAD]
                                dist = dx * dx + dy * dy - sig * sig
                                v2 = dvx * dvx + dvy * dvy
                                disc = b * b - v2 * dist
                                s = dist / (-b + math.sqrt(disc))
                                s = 0.0 if dist <= 0.0 else s
                                ok = (b < 0.0) & (disc > 0.0) & (dist < -2.0 * b * best)
                                best = s if ok & (s < best) else best
                            elif b < 0.0:
                                sig = ri + P[k, RAD]
                                dist = dx * dx + dy * dy - sig * sig
                                if dist < -2.0 * b * best:
                                    v2 = dvx * dvx + dvy * dvy
                                    disc = b * b - v2 * dist
                                    if disc > 0.0:
                                        if dist <= 0.0:
                                            s = 0.0
                                        else:
                                            s = dist / (-b + math.sqrt(disc))
                                        if s < best:
                                            best = s
                        k = I[k, NXT]
            if best < math.inf:
                acc += best
    return acc


def homogeneous_state(n: int, seed: int = 1):
    from solver import Scene, Simulation

    sim = Simulation(Scene(n_particles=n, packing_fraction=0.25, seed=seed))
    sim.advance_collisions(20 * n)
    return sim


def frozen(sim):
    """(P, Q, I, head, nc, w, L, t): the state's arrays (copies of Q and I: predict writes them) and
    its next event time."""
    t = float(sim.tk[sim.toff[-2]])
    return sim.P, sim.Q.copy(), sim.I.copy(), sim.head, sim.nc, sim.w, sim.L, t


_ALL_KERNELS = (
    "predict",
    "47d795b",
    "inlined",
    "fused",
    "fused-sel",
    "walk",
    "walk+rows",
    "arith",
    "arith-sel",
)
#: "47d795b" only while predict's source still matches it (predict_old is None otherwise)
KERNELS = tuple(k for k in _ALL_KERNELS if k != "47d795b" or predict_old is not None)


def time_kernel(name, st, order, g, sweeps, serial=False):
    P, Q, I, head, nc, w, L, t = st
    cand, own, start = g
    c = time.process_time()
    if name == "predict":
        k_predict(P, Q, I, t, nc, w, L, head, order, sweeps, serial)
    elif name == "walk":
        k_walk(P, I, nc, head, order, sweeps, serial)
    elif name == "walk+rows":
        k_walk_rows(P, I, nc, L, head, order, sweeps, serial)
    elif name == "47d795b":
        k_predict_old(P, Q, I, t, nc, w, L, head, order, sweeps, serial)
    elif name == "inlined":
        k_predict_inline(P, Q, I, t, nc, w, L, head, order, sweeps, serial)
    elif name == "fused":
        k_fused(P, I, t, nc, L, head, order, sweeps, False, serial)
    elif name == "fused-sel":
        k_fused(P, I, t, nc, L, head, order, sweeps, True, serial)
    elif name == "arith":
        k_arith(cand, own, start, t, sweeps, np.zeros(0, dtype=np.int64), serial)
    else:
        k_arith_select(cand, own, start, t, sweeps, serial)
    return (time.process_time() - c) / (sweeps * order.shape[0]) * 1e9


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000, help="disks (10000 or the spec's 99856)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (medians)")
    ap.add_argument("--work", type=float, default=2e5, help="predictions per timing (sweeps x N)")
    ap.add_argument("--cache", type=Path, default=Path.home() / ".cache" / "coolgas-profile")
    ap.add_argument("--orders", default="row,random", help="prediction orders (row, random)")
    ap.add_argument("--no-luding", action="store_true", help="the homogeneous state only")
    ap.add_argument(
        "--serial", action="store_true", help="an lfence between two disks' predictions (latency)"
    )
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    a = ap.parse_args(argv)
    log = (
        (lambda *x: print(*x, file=sys.stderr, flush=True)) if a.json else (lambda *x: print(*x, flush=True))
    )

    from solver import Simulation

    states = []
    if not a.no_luding:
        import profile_workload as pw

        for r in pw.RESTITUTIONS:
            run = pw._run_spec(r, 0)
            scene = pw._scene(run, a.n)
            paths = pw.make_states(run, scene, pw.TAUS, a.cache, log)
            for tau in pw.TAUS:
                states.append((f"r={r:g} tau={tau:g}", Simulation.from_checkpoint(paths[tau])))
    states.append(("elastic nu=0.25", homogeneous_state(a.n)))
    orders = [o for o in a.orders.split(",") if o]
    cases = []
    for label, sim in states:
        st = frozen(sim)
        n = sim.P.shape[0]
        for o in orders:
            order = (
                np.arange(n, dtype=np.int64)
                if o == "row"
                else np.random.default_rng(0).permutation(n).astype(np.int64)
            )
            g = gather(st[0], st[2], st[4], st[6], st[3], order)
            stats = np.zeros(4, dtype=np.int64)
            k_arith(g[0], g[1], g[2], st[7], 1, stats, False)
            cases.append(
                dict(state=label, order=o, st=st, ord=order, g=g, stats=stats, t={k: [] for k in KERNELS})
            )
    sweeps = max(1, int(a.work / states[0][1].P.shape[0]))
    for c in cases:  # compile / load every kernel, warm the caches
        for k in KERNELS:
            time_kernel(k, c["st"], c["ord"], c["g"], 1, a.serial)
    for rnd in range(a.rounds):
        for c in cases:
            for k in KERNELS:
                c["t"][k].append(time_kernel(k, c["st"], c["ord"], c["g"], sweeps, a.serial))
        log(f"round {rnd + 1}/{a.rounds} done")

    rows = []
    for c in cases:
        n = c["ord"].shape[0]
        m = int(c["g"][2][-1])
        s = c["stats"]
        med = {k: statistics.median(v) for k, v in c["t"].items()}
        rows.append(
            dict(
                state=c["state"],
                order=c["order"],
                n=n,
                candidates=m / n,
                approaching=s[0] / max(m, 1),
                pretest=s[1] / max(m, 1),
                disc=s[2] / max(m, 1),
                updates=s[3] / n,
                ns_per_disk=med,
                rounds=c["t"],
            )
        )
    if a.json:
        print(json.dumps(dict(n=a.n, rounds=a.rounds, sweeps=sweeps, serial=a.serial, rows=rows), indent=1))
        return 0
    mode = "serial (lfence between disks)" if a.serial else "overlapping"
    print(f"N = {a.n}, {a.rounds} rounds, {sweeps} sweeps per timing, {mode}; ns per predicted disk (median)")
    hdr = f"{'state':<17} {'order':<6} {'cand':>5} {'b<0':>5} {'pre':>5} {'disc':>5} {'upd':>4}"
    print(hdr + "".join(f" {k:>9}" for k in KERNELS))
    for r in rows:
        line = (
            f"{r['state']:<17} {r['order']:<6} {r['candidates']:5.2f} {r['approaching']:5.2f}"
            f" {r['pretest']:5.2f} {r['disc']:5.2f} {r['updates']:4.2f}"
        )
        print(line + "".join(f" {r['ns_per_disk'][k]:9.1f}" for k in KERNELS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
