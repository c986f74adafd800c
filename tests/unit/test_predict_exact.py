"""The 2D prediction (``solver.engine.predict``) against a plain-Python transcription of its scalar
algorithm, bit for bit, on adversarial states.

The transcription does the same IEEE operations in the same order (Python floats are doubles,
``math.sqrt`` is correctly rounded), so the candidate time, partner, partner counter, crossing time
and direction and the returned event time must be the same bits: a change of ``predict`` that is
meant to be exact (docs/performance-notes.md, session 12: the stores of the candidate) is checked
here against the algorithm rather than against its own earlier code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver import Scene, Simulation
from solver import engine as E


def _predict_py(P, Q, I, i, t, kind, nc, w, L, head):
    """The scalar prediction of ``solver.engine.predict`` in Python (writes Q[i], I[i] like it)."""
    c = int(I[i, E.CELL])
    cx, cy = c % nc, c // nc
    dtl = t - P[i, E.TL]
    xi = P[i, E.X] + P[i, E.VX] * dtl
    yi = P[i, E.Y] + P[i, E.VY] * dtl
    vxi, vyi = P[i, E.VX], P[i, E.VY]
    tx, kx = math.inf, E.NO_EVENT
    if vxi > 0.0:
        tx, kx = ((cx + 1) * w - xi) / vxi, E.CROSS_XP
    elif vxi < 0.0:
        tx, kx = (cx * w - xi) / vxi, E.CROSS_XM
    if vyi > 0.0:
        s = ((cy + 1) * w - yi) / vyi
        if s < tx:
            tx, kx = s, E.CROSS_YP
    elif vyi < 0.0:
        s = (cy * w - yi) / vyi
        if s < tx:
            tx, kx = s, E.CROSS_YM
    tx = max(tx, 0.0)
    Q[i, E.XT] = t + tx
    I[i, E.XK] = kx
    x0, x1, y0, y1 = cx - 1, cx + 1, cy - 1, cy + 1
    best = math.inf
    j = int(I[i, E.CP])
    if kind != E.FULL and nc >= 4 and j >= 0 and I[j, E.CC] == I[i, E.CPC]:
        best = Q[i, E.CT] - t
        if kind == E.CROSS_XP:
            x0 = x1
        elif kind == E.CROSS_XM:
            x1 = x0
        elif kind == E.CROSS_YP:
            y0 = y1
        else:
            y1 = y0
    else:
        Q[i, E.CT] = math.inf
        I[i, E.CP] = -1
        I[i, E.CPC] = 0
    ri = P[i, E.RAD]
    bp, bpc = -1, 0
    for ny in range(y0, y1 + 1):
        my, sy = ny, 0.0
        if my < 0:
            my, sy = my + nc, -L
        elif my >= nc:
            my, sy = my - nc, L
        for nx in range(x0, x1 + 1):
            mx, sx = nx, 0.0
            if mx < 0:
                mx, sx = mx + nc, -L
            elif mx >= nc:
                mx, sx = mx - nc, L
            k = int(head[my * nc + mx])
            while k >= 0:
                if k != i:
                    dtk = t - P[k, E.TL]
                    dx = P[k, E.X] + P[k, E.VX] * dtk + sx - xi
                    dy = P[k, E.Y] + P[k, E.VY] * dtk + sy - yi
                    dvx = P[k, E.VX] - vxi
                    dvy = P[k, E.VY] - vyi
                    b = dx * dvx + dy * dvy
                    if b < 0.0:
                        sig = ri + P[k, E.RAD]
                        dist = dx * dx + dy * dy - sig * sig
                        if dist < -2.0 * b * best:
                            v2 = dvx * dvx + dvy * dvy
                            disc = b * b - v2 * dist
                            if disc > 0.0:
                                s = 0.0 if dist <= 0.0 else dist / (-b + math.sqrt(disc))
                                if s < best:
                                    best, bp, bpc = s, k, int(I[k, E.CC])
                k = int(I[k, E.NXT])
    if bp >= 0:
        Q[i, E.CT] = t + best
        I[i, E.CP] = bp
        I[i, E.CPC] = bpc
    return min(Q[i, E.CT], Q[i, E.XT])


def _state(pos, vel, rad, L, nc, tl=None, rng=None):
    """Engine arrays (P, Q, I, head, w) of disks at ``pos`` with ``vel`` and radii ``rad`` in a box of
    side L with nc cells a side (positions wrapped into [0, L))."""
    n = len(pos)
    P = np.zeros((n, E.NCOL))
    P[:, [E.X, E.Y]] = np.mod(pos, L)
    P[:, [E.VX, E.VY]] = vel
    P[:, E.RAD] = rad
    P[:, E.IMASS] = 1.0
    if tl is not None:
        P[:, E.TL] = tl
    Q = np.full((n, E.NQ), math.inf)
    I = np.zeros((n, E.NI), dtype=E.INDEX)
    I[:, E.CP] = -1
    if rng is not None:
        I[:, E.CC] = rng.integers(0, 5, n)
    head = np.empty(nc * nc, dtype=E.INDEX)
    w = L / nc
    E.build_cells(P, I, nc, w, head)
    return P, Q, I, head, w


def _check_all(P, Q, I, head, nc, w, L, t):
    """predict against _predict_py for every disk: a full scan, then every crossing kind with the
    stored candidate valid (when there is one) and made stale."""
    n = P.shape[0]
    for i in range(n):
        Qa, Ia, Qb, Ib = Q.copy(), I.copy(), Q.copy(), I.copy()
        ea = E.predict(P, Qa, Ia, i, t, E.FULL, nc, w, L, head)
        eb = _predict_py(P, Qb, Ib, i, t, E.FULL, nc, w, L, head)
        assert ea == eb or (math.isnan(ea) and math.isnan(eb)), (i, ea, eb)
        np.testing.assert_array_equal(Qa[i], Qb[i])
        np.testing.assert_array_equal(Ia[i], Ib[i])
        for kind in (E.CROSS_XP, E.CROSS_XM, E.CROSS_YP, E.CROSS_YM):
            for stale in (False, True):
                Q2, I2 = Qa.copy(), Ia.copy()
                if stale and I2[i, E.CP] >= 0:
                    I2[i, E.CPC] -= 1
                Q3, I3 = Q2.copy(), I2.copy()
                ea = E.predict(P, Q2, I2, i, t, kind, nc, w, L, head)
                eb = _predict_py(P, Q3, I3, i, t, kind, nc, w, L, head)
                assert ea == eb, (i, kind, stale, ea, eb)
                np.testing.assert_array_equal(Q2[i], Q3[i])
                np.testing.assert_array_equal(I2[i], I3[i])


@pytest.mark.parametrize("nc", [3, 4, 5])
def test_touching_disks_on_cell_edges_and_corners(nc):
    """Disks exactly on cell edges, corners and the box edge, touching (gap 0) and approaching, or
    overlapping by rounding; boxes of 3-5 cells (below 4 the crossing scan is a full one)."""
    rng = np.random.default_rng(nc)
    d = 1.0
    L = nc * 1.25 * d
    w = L / nc
    pos, vel = [], []
    for cx in range(nc):
        for cy in range(nc):
            pos.append((cx * w, cy * w))  # a corner of four cells
            pos.append((cx * w + d, cy * w))  # touching it along x (centre distance d)
            vel.append((0.3, -0.2))
            vel.append((-0.4, 0.1))
    pos.append((L - 1e-15, 0.5 * w))  # just inside the box edge, touching its image across it
    vel.append((0.2, 0.0))
    pos.append((d - 1e-15, 0.5 * w))  # the image partner, overlapping by rounding
    vel.append((-0.3, 0.0))
    pos = np.array(pos)
    vel = np.array(vel)
    P, Q, I, head, w = _state(pos, vel, 0.5 * d, L, nc, rng=rng)
    _check_all(P, Q, I, head, nc, w, L, 0.0)


@pytest.mark.parametrize("seed", [0, 1])
def test_dense_mixture_with_local_clocks(seed):
    """A dense binary mixture (radii 0.5 and 0.3, packing ~0.55, disks at different local times)
    and a cluster of many disks in few cells; the prediction at a common later time."""
    rng = np.random.default_rng(seed)
    sc = Scene(n_particles=300, packing_fraction=0.5, seed=seed)
    sim = Simulation(sc)
    sim.advance_collisions(3000)
    P = sim.P.copy()
    small = rng.random(P.shape[0]) < 0.4
    P[small, E.RAD] *= 0.6
    P[:, E.TL] = -rng.random(P.shape[0]) * 1e-3
    t = 0.0
    pos = P[:, [E.X, E.Y]] + P[:, [E.VX, E.VY]] * P[:, [E.TL]]  # at t = 0 the disks are where sim had them
    P2, Q, I, head, w = _state(pos, P[:, [E.VX, E.VY]], P[:, E.RAD], sim.L, sim.nc, tl=P[:, E.TL], rng=rng)
    _check_all(P2, Q, I, head, sim.nc, w, sim.L, t)


def test_cooling_clusters():
    """A cooled, clustered state (r = 0.6, TC model off, many disks per cell) at its next event time."""
    sim = Simulation(Scene(n_particles=400, packing_fraction=0.25, restitution=0.6, tc=1e-4, seed=3))
    sim.advance_collisions(400 * 60)
    t = float(sim.tk[sim.toff[-2]])
    _check_all(sim.P, sim.Q.copy(), sim.I.copy(), sim.head, sim.nc, sim.w, sim.L, t)


def test_zero_velocity_components_disks_at_rest_and_on_faces():
    """Velocity components of 0 and -0 (no face ahead on that axis: the crossing time's selects,
    session 17), disks at rest (no crossing at all) and disks on cell faces."""
    rng = np.random.default_rng(7)
    nc, d = 5, 1.0
    L = nc * 1.25 * d
    w = L / nc
    pos = rng.random((40, 2)) * L
    pos[:8, 0] = rng.integers(0, nc, 8) * w  # on an x face
    pos[8:12, 1] = rng.integers(0, nc, 4) * w  # on a y face
    vel = rng.normal(size=(40, 2))
    vel[:6, 0] = 0.0
    vel[6:12, 1] = -0.0
    vel[12:16] = 0.0  # at rest
    P, Q, I, head, w = _state(pos, vel, 0.3 * d, L, nc, rng=rng)
    _check_all(P, Q, I, head, nc, w, L, 0.0)
    for i in range(12, 16):
        assert E.predict(P, Q, I, i, 0.0, E.FULL, nc, w, L, head) >= 0.0
        assert Q[i, E.XT] == math.inf and I[i, E.XK] == E.NO_EVENT
