"""Where the time of a 3D prediction goes: the cell walk, the candidates' rows, or the pair arithmetic.

::

    python benchmarks/bench_predict3.py --n 10000 100000 --rounds 5

On an equilibrated elastic 3D state (nu = 0.25 by default, cells of the default side, ``--equilibrate``
collisions per sphere after set-up), one full prediction of every sphere, in row order (the engine's
Morton-sorted rows: neighbours nearby in memory) and in a random order (as events come), timed in
process CPU time per prediction, for

- ``predict3``: the prediction (``FULL``: the crossing and 27 cells; two passes since session 16),
  :func:`solver.engine.predict3_scalar` (:func:`solver.engine.predict3` in trees without it);
- ``walk``: the same 27-cell walk (cell of i, the wrapped neighbour cells and their images, head ->
  ``I[k, NXT]`` -> ...), summing the candidates' ids and images, nothing of their rows read;
- ``walk+rows``: the walk plus the loads of every candidate's row that the pair test reads (x, y, z,
  vx, vy, vz, tl, radius), summed in a tree of adds, no pair arithmetic;
- ``arith``: the crossing time and the pair arithmetic of ``predict3`` with its tests (b < 0, the
  ``dist < -2 b best`` cut, disc > 0, s < best), on the sphere's own row and its candidates' rows
  copied beforehand, in scan order, into a contiguous buffer (in chunks of ``CHUNK`` predictions that
  stay in L2; only the arithmetic is timed);
- ``lanes``: ``solver.engine.predict3_lanes`` if the tree has it (the two-pass eight-lane prediction
  of commit 08b0967, reverted: docs/performance-notes.md, session 12; it is checked to give the same
  Q and I as ``predict3`` first).

The variants run interleaved, round after round; the medians over the rounds are printed (and every
round with ``--verbose``). Also counts per prediction: candidates scanned, pairs with b < 0, pairs
past the cut, pairs with disc > 0, pairs with b < 0 and disc > 0 before the cut. Not a test:
pytest does not collect it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
from numba import njit

from solver import Scene, Simulation
from solver import engine as E
from solver.jitconf import JIT

CHUNK = 512
#: buffer row: 8 candidate columns + 3 images (+1 pad: 96 bytes); the sphere's own row: the same
#: 8 columns + its 3 cell coordinates
NG = 12


#: the prediction (predict3 itself in trees without predict3_scalar)
_SCALAR = getattr(E, "predict3_scalar", E.predict3)


def _all_of(fn):
    """A kernel that sums ``fn``'s predictions (the signature of predict3 before session 16) over
    ``order``."""

    @njit(**JIT)
    def _all(P, Q, I, order, nc, w, L, head):
        s = 0.0
        for q in range(order.shape[0]):
            s += fn(P, Q, I, order[q], 0.0, E.FULL, nc, w, L, head)
        return s

    return _all


if hasattr(E, "predict3_scratch"):  # the two-pass walk (session 16): scratch arrays from the caller

    @njit(**JIT)
    def _all_predict3(P, Q, I, order, nc, w, L, head):
        sk, ss = E.predict3_scratch()
        s = 0.0
        for q in range(order.shape[0]):
            s += _SCALAR(P, Q, I, order[q], 0.0, E.FULL, nc, w, L, head, sk, ss)
        return s

else:
    _all_predict3 = _all_of(_SCALAR)


@njit(**JIT)
def _all_walk(P, I, order, nc, w, L, head, rows):
    """The walk of predict3 (FULL); ``rows``: also load the candidates' rows."""
    acc = 0.0
    ids = 0
    nc2 = nc * nc
    for q in range(order.shape[0]):
        i = order[q]
        c = I[i, E.CELL]
        cx = c % nc
        cy = (c // nc) % nc
        cz = c // nc2
        for nz in range(cz - 1, cz + 2):
            sz = 0.0
            mz = nz
            if mz < 0:
                mz += nc
                sz = -L
            elif mz >= nc:
                mz -= nc
                sz = L
            for ny in range(cy - 1, cy + 2):
                sy = 0.0
                my = ny
                if my < 0:
                    my += nc
                    sy = -L
                elif my >= nc:
                    my -= nc
                    sy = L
                row = (mz * nc + my) * nc
                for nx in range(cx - 1, cx + 2):
                    sx = 0.0
                    mx = nx
                    if mx < 0:
                        mx += nc
                        sx = -L
                    elif mx >= nc:
                        mx -= nc
                        sx = L
                    k = head[row + mx]
                    while k >= 0:
                        if k != i:
                            ids += k
                            if rows:
                                acc += ((P[k, E.X] + P[k, E.Y]) + (P[k, E.Z] + P[k, E.VX])) + (
                                    (P[k, E.VY] + P[k, E.VZ]) + (P[k, E.TL] + P[k, E.RAD])
                                )
                            else:
                                acc += (sx + sy) + sz
                        k = I[k, E.NXT]
    return acc + ids


@njit(**JIT)
def _gather(P, I, order, q0, q1, nc, w, L, head, own, G, start):
    """Rows of spheres order[q0:q1] into ``own`` and their candidates (scan order) into ``G``."""
    m = 0
    nc2 = nc * nc
    for q in range(q0, q1):
        i = order[q]
        o = q - q0
        c = I[i, E.CELL]
        cx = c % nc
        cy = (c // nc) % nc
        cz = c // nc2
        own[o, 0] = P[i, E.X]
        own[o, 1] = P[i, E.Y]
        own[o, 2] = P[i, E.Z]
        own[o, 3] = P[i, E.VX]
        own[o, 4] = P[i, E.VY]
        own[o, 5] = P[i, E.VZ]
        own[o, 6] = P[i, E.TL]
        own[o, 7] = P[i, E.RAD]
        own[o, 8] = cx
        own[o, 9] = cy
        own[o, 10] = cz
        start[o] = m
        for nz in range(cz - 1, cz + 2):
            sz = 0.0
            mz = nz
            if mz < 0:
                mz += nc
                sz = -L
            elif mz >= nc:
                mz -= nc
                sz = L
            for ny in range(cy - 1, cy + 2):
                sy = 0.0
                my = ny
                if my < 0:
                    my += nc
                    sy = -L
                elif my >= nc:
                    my -= nc
                    sy = L
                row = (mz * nc + my) * nc
                for nx in range(cx - 1, cx + 2):
                    sx = 0.0
                    mx = nx
                    if mx < 0:
                        mx += nc
                        sx = -L
                    elif mx >= nc:
                        mx -= nc
                        sx = L
                    k = head[row + mx]
                    while k >= 0:
                        if k != i:
                            G[m, 0] = P[k, E.X]
                            G[m, 1] = P[k, E.Y]
                            G[m, 2] = P[k, E.Z]
                            G[m, 3] = P[k, E.VX]
                            G[m, 4] = P[k, E.VY]
                            G[m, 5] = P[k, E.VZ]
                            G[m, 6] = P[k, E.TL]
                            G[m, 7] = P[k, E.RAD]
                            G[m, 8] = sx
                            G[m, 9] = sy
                            G[m, 10] = sz
                            m += 1
                        k = I[k, E.NXT]
    start[q1 - q0] = m
    return m


@njit(**JIT)
def _arith(own, G, start, nq, t, w):
    """predict3's arithmetic and tests on the gathered rows."""
    total = 0.0
    for o in range(nq):
        cx = own[o, 8]
        cy = own[o, 9]
        cz = own[o, 10]
        dtl = t - own[o, 6]
        xi = own[o, 0] + own[o, 3] * dtl
        yi = own[o, 1] + own[o, 4] * dtl
        zi = own[o, 2] + own[o, 5] * dtl
        vxi = own[o, 3]
        vyi = own[o, 4]
        vzi = own[o, 5]
        tx = np.inf
        if vxi > 0.0:
            tx = ((cx + 1) * w - xi) / vxi
        elif vxi < 0.0:
            tx = (cx * w - xi) / vxi
        if vyi > 0.0:
            s = ((cy + 1) * w - yi) / vyi
            if s < tx:
                tx = s
        elif vyi < 0.0:
            s = (cy * w - yi) / vyi
            if s < tx:
                tx = s
        if vzi > 0.0:
            s = ((cz + 1) * w - zi) / vzi
            if s < tx:
                tx = s
        elif vzi < 0.0:
            s = (cz * w - zi) / vzi
            if s < tx:
                tx = s
        best = np.inf
        ri = own[o, 7]
        bp = -1
        for m in range(start[o], start[o + 1]):
            dtk = t - G[m, 6]
            dx = G[m, 0] + G[m, 3] * dtk + G[m, 8] - xi
            dy = G[m, 1] + G[m, 4] * dtk + G[m, 9] - yi
            dz = G[m, 2] + G[m, 5] * dtk + G[m, 10] - zi
            dvx = G[m, 3] - vxi
            dvy = G[m, 4] - vyi
            dvz = G[m, 5] - vzi
            b = dx * dvx + dy * dvy + dz * dvz
            if b < 0.0:
                sig = ri + G[m, 7]
                dist = dx * dx + dy * dy + dz * dz - sig * sig
                if dist < -2.0 * b * best:
                    v2 = dvx * dvx + dvy * dvy + dvz * dvz
                    disc = b * b - v2 * dist
                    if disc > 0.0:
                        if dist <= 0.0:
                            s = 0.0
                        else:
                            s = dist / (-b + np.sqrt(disc))
                        if s < best:
                            best = s
                            bp = m
        total += min(best, tx) + bp
    return total


@njit(**JIT)
def _count(own, G, start, nq, t, counts):
    """Counts of _arith's branches (not timed)."""
    for o in range(nq):
        dtl = t - own[o, 6]
        xi = own[o, 0] + own[o, 3] * dtl
        yi = own[o, 1] + own[o, 4] * dtl
        zi = own[o, 2] + own[o, 5] * dtl
        vxi = own[o, 3]
        vyi = own[o, 4]
        vzi = own[o, 5]
        best = np.inf
        ri = own[o, 7]
        for m in range(start[o], start[o + 1]):
            counts[0] += 1
            dtk = t - G[m, 6]
            dx = G[m, 0] + G[m, 3] * dtk + G[m, 8] - xi
            dy = G[m, 1] + G[m, 4] * dtk + G[m, 9] - yi
            dz = G[m, 2] + G[m, 5] * dtk + G[m, 10] - zi
            dvx = G[m, 3] - vxi
            dvy = G[m, 4] - vyi
            dvz = G[m, 5] - vzi
            b = dx * dvx + dy * dvy + dz * dvz
            if b < 0.0:
                counts[1] += 1
                sig = ri + G[m, 7]
                dist = dx * dx + dy * dy + dz * dz - sig * sig
                if b * b - (dvx * dvx + dvy * dvy + dvz * dvz) * dist > 0.0:
                    counts[4] += 1
                if dist < -2.0 * b * best:
                    counts[2] += 1
                    v2 = dvx * dvx + dvy * dvy + dvz * dvz
                    disc = b * b - v2 * dist
                    if disc > 0.0:
                        counts[3] += 1
                        s = 0.0 if dist <= 0.0 else dist / (-b + np.sqrt(disc))
                        if s < best:
                            best = s


def _lanes_kernel():
    fn = getattr(E, "predict3_lanes", None)
    return None if fn is None else _all_of(fn)


def _state(n, nu, equilibrate, seed):
    sim = Simulation(Scene(n_particles=n, packing_fraction=nu, dimension=3, seed=seed), neighbour_list=False)
    sim.advance_collisions(int(equilibrate * n / 2))
    E.synchronise(sim.P, sim.Q, 0.0, sim.tk, sim.ti, sim.toff, sim._rank_arg)  # TL = 0 everywhere
    return sim


def _time_arith(sim, order, counts=None):
    n = order.shape[0]
    own = np.empty((CHUNK, NG))
    G = np.empty((CHUNK * 64, NG))
    start = np.empty(CHUNK + 1, dtype=np.int64)
    cpu = 0.0
    acc = 0.0
    for q0 in range(0, n, CHUNK):
        q1 = min(q0 + CHUNK, n)
        m = _gather(sim.P, sim.I, order, q0, q1, sim.nc, sim.w, sim.L, sim.head, own, G, start)
        if m > G.shape[0]:
            raise RuntimeError("bench_predict3: candidate buffer too small")
        if counts is not None:
            _count(own, G, start, q1 - q0, 0.0, counts)
            continue
        c = time.process_time()
        acc += _arith(own, G, start, q1 - q0, 0.0, sim.w)
        cpu += time.process_time() - c
    return cpu, acc


def _one(n, a):
    lanes = _lanes_kernel()
    sim = _state(n, a.packing_fraction, a.equilibrate, a.seed)
    P, Q, I, nc, w, L, head = sim.P, sim.Q, sim.I, sim.nc, sim.w, sim.L, sim.head
    orders = {"row": np.arange(n, dtype=np.int64), "random": np.random.default_rng(7).permutation(n)}
    counts = np.zeros(5, dtype=np.int64)
    _time_arith(sim, orders["row"], counts)
    rec = {
        "n": n,
        "nu": a.packing_fraction,
        "nc": nc,
        "per_prediction": {
            "candidates": counts[0] / n,
            "b<0": counts[1] / n,
            "past_cut": counts[2] / n,
            "disc>0": counts[3] / n,
            "b<0,disc>0": counts[4] / n,
        },
    }
    if lanes is not None:  # the same events as the production prediction
        Q0, I0 = Q.copy(), I.copy()
        _all_predict3(P, Q0, I0, orders["random"], nc, w, L, head)
        Q1, I1 = Q.copy(), I.copy()
        lanes(P, Q1, I1, orders["random"], nc, w, L, head)
        if not (np.array_equal(Q0, Q1) and np.array_equal(I0, I1)):
            raise SystemExit("bench_predict3: predict3_lanes differs from predict3")
    variants = {
        "predict3": lambda o: _all_predict3(P, Q, I, o, nc, w, L, head),
        "walk": lambda o: _all_walk(P, I, o, nc, w, L, head, False),
        "walk+rows": lambda o: _all_walk(P, I, o, nc, w, L, head, True),
    }
    if lanes is not None:
        variants["lanes"] = lambda o: lanes(P, Q, I, o, nc, w, L, head)
    for f in variants.values():  # compile
        f(orders["row"][:10])
    _time_arith(sim, orders["row"][: 2 * CHUNK])
    times = {(v, o): [] for v in list(variants) + ["arith"] for o in orders}
    for r in range(a.rounds):
        for oname, order in orders.items():
            for v, f in variants.items():
                c = time.process_time()
                for _ in range(a.sweeps):
                    f(order)
                times[(v, oname)].append((time.process_time() - c) / (a.sweeps * n) * 1e9)
            cpu = 0.0
            for _ in range(a.sweeps):
                cpu += _time_arith(sim, order)[0]
            times[("arith", oname)].append(cpu / (a.sweeps * n) * 1e9)
        if a.verbose:
            print(
                f"N = {n} round {r + 1}: "
                + ", ".join(f"{v} {o} {t[-1]:.0f}" for (v, o), t in times.items())
                + " ns",
                flush=True,
            )
    rec["ns_per_prediction"] = {f"{v} {o}": statistics.median(t) for (v, o), t in times.items()}
    rec["rounds"] = {f"{v} {o}": [round(x, 1) for x in t] for (v, o), t in times.items()}
    if not a.json:
        pp = rec["per_prediction"]
        print(
            f"N = {n}, nu = {a.packing_fraction}, {nc}^3 cells: per prediction {pp['candidates']:.2f} "
            f"candidates, {pp['b<0']:.2f} with b < 0, {pp['past_cut']:.2f} past the cut, "
            f"{pp['disc>0']:.2f} with disc > 0 ({pp['b<0,disc>0']:.2f} with b < 0 and disc > 0 before "
            "the cut)"
        )
        for o in orders:
            print(
                f"  {o:6s} order: "
                + ", ".join(
                    f"{v} {rec['ns_per_prediction'][f'{v} {o}']:.0f}" for v in list(variants) + ["arith"]
                )
                + " ns per prediction (CPU, median of rounds)"
            )
    return rec


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--packing-fraction", type=float, default=0.25)
    ap.add_argument("--equilibrate", type=float, default=20.0, help="collisions per sphere before timing")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--sweeps", type=int, default=3, help="sweeps over all spheres per variant and round")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    out = [_one(n, a) for n in a.n]
    if a.json:
        print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
