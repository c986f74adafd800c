"""The 3D prediction (solver.engine.predict3) gives, bit for bit, the (time, partner, crossing) of the
one-pass scan written out in Python: the same cells in the same order (27, or the 9 of the new layer
after a crossing with a valid candidate), each cell's list from its head, the same IEEE operations
per pair and the same tests (b < 0, ``dist < -2 b best`` with the running best, disc > 0,
``s < best``, first in scan order on ties). Python floats are IEEE doubles and the kernels are
compiled without fast-math, so any change of the kernel's order or arithmetic (eight lanes, a
different walk, prefetching) that is not exact shows here, on adversarial states: touching and
overlapping-by-rounding spheres, spheres on cell faces, edges and corners, boxes of 3 and 4 cells,
a size mixture."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver import Scene, Simulation
from solver import engine as E


def _reference(P, Q, I, i, t, kind, nc, w, L, head):
    """predict3 in Python on copies of the rows: returns (Q[i], I[i]) as predict3 leaves them."""
    Q = Q.copy()
    I = I.copy()
    c = int(I[i, E.CELL])
    cx, cy, cz = c % nc, (c // nc) % nc, c // (nc * nc)
    p = [float(v) for v in P[i]]
    dtl = t - p[E.TL]
    xi = p[E.X] + p[E.VX] * dtl
    yi = p[E.Y] + p[E.VY] * dtl
    zi = p[E.Z] + p[E.VZ] * dtl
    vxi, vyi, vzi = p[E.VX], p[E.VY], p[E.VZ]
    tx, kx = math.inf, E.NO_EVENT
    for v, pos, cc, kp, km in (
        (vxi, xi, cx, E.CROSS_XP, E.CROSS_XM),
        (vyi, yi, cy, E.CROSS_YP, E.CROSS_YM),
        (vzi, zi, cz, E.CROSS_ZP, E.CROSS_ZM),
    ):
        if v > 0.0:
            s, k = ((cc + 1) * w - pos) / v, kp
        elif v < 0.0:
            s, k = (cc * w - pos) / v, km
        else:
            continue
        if kp == E.CROSS_XP:  # the x face sets tx unconditionally
            tx, kx = s, k
        elif s < tx:
            tx, kx = s, k
    if tx < 0.0:
        tx = 0.0
    Q[i, E.XT] = t + tx
    I[i, E.XK] = kx
    lo, hi = [cx - 1, cy - 1, cz - 1], [cx + 1, cy + 1, cz + 1]
    best = math.inf
    j = int(I[i, E.CP])
    if kind != E.FULL and nc >= 4 and j >= 0 and I[j, E.CC] == I[i, E.CPC]:
        best = float(Q[i, E.CT]) - t
        ax = {E.CROSS_XP: 0, E.CROSS_XM: 0, E.CROSS_YP: 1, E.CROSS_YM: 1, E.CROSS_ZP: 2, E.CROSS_ZM: 2}[kind]
        if kind in (E.CROSS_XP, E.CROSS_YP, E.CROSS_ZP):
            lo[ax] = hi[ax]
        else:
            hi[ax] = lo[ax]
    else:
        Q[i, E.CT] = math.inf
        I[i, E.CP] = -1
        I[i, E.CPC] = 0
    ri = p[E.RAD]
    bp, bpc = -1, 0

    def wrap(n):
        if n < 0:
            return n + nc, -L
        if n >= nc:
            return n - nc, L
        return n, 0.0

    for nz in range(lo[2], hi[2] + 1):
        mz, sz = wrap(nz)
        for ny in range(lo[1], hi[1] + 1):
            my, sy = wrap(ny)
            for nx in range(lo[0], hi[0] + 1):
                mx, sx = wrap(nx)
                k = int(head[(mz * nc + my) * nc + mx])
                while k >= 0:
                    if k != i:
                        q = [float(v) for v in P[k]]
                        dtk = t - q[E.TL]
                        dx = q[E.X] + q[E.VX] * dtk + sx - xi
                        dy = q[E.Y] + q[E.VY] * dtk + sy - yi
                        dz = q[E.Z] + q[E.VZ] * dtk + sz - zi
                        dvx, dvy, dvz = q[E.VX] - vxi, q[E.VY] - vyi, q[E.VZ] - vzi
                        b = dx * dvx + dy * dvy + dz * dvz
                        if b < 0.0:
                            sig = ri + q[E.RAD]
                            dist = dx * dx + dy * dy + dz * dz - sig * sig
                            if dist < -2.0 * b * best:
                                v2 = dvx * dvx + dvy * dvy + dvz * dvz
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
    return Q[i], I[i]


def _check_all(sim, t, kinds=(E.FULL,)):
    """Every sphere, every kind: predict3 on copies against the reference; returns the pairs seen."""
    found = 0
    sk, ss = E.predict3_scratch()
    for kind in kinds:
        for i in range(sim.P.shape[0]):
            Q, I = sim.Q.copy(), sim.I.copy()
            sk[:] = -9  # scratch left by another sphere's walk must not matter
            ss[:] = np.nan
            E.predict3(sim.P, Q, I, i, t, kind, sim.nc, sim.w, sim.L, sim.head, sk, ss)
            q_ref, i_ref = _reference(sim.P, sim.Q, sim.I, i, t, kind, sim.nc, sim.w, sim.L, sim.head)
            assert np.array_equal(Q[i], q_ref), (kind, i, Q[i], q_ref)
            assert np.array_equal(I[i], i_ref), (kind, i, I[i], i_ref)
            found += I[i, E.CP] >= 0
    return found


CROSSINGS = (E.CROSS_XP, E.CROSS_XM, E.CROSS_YP, E.CROSS_YM, E.CROSS_ZP, E.CROSS_ZM)


@pytest.mark.parametrize(
    "n, nu, mixture, nc",
    [
        (20, 0.25, False, 3),
        (40, 0.25, False, 4),
        (150, 0.25, False, 6),
        (108, 0.35, False, 5),
        (120, 0.25, True, 5),
    ],
)
def test_predict3_matches_the_one_pass_scan_on_run_states(n, nu, mixture, nc):
    """Run states (boxes of 3 to 6 cells a side, a 2:1 size mixture), predicted at the latest row
    time (the rows' own times differ after a run), FULL and after each crossing."""
    kw = {"diameters": tuple(1e-3 if k % 2 else 0.5e-3 for k in range(n))} if mixture else {}
    sim = Simulation(
        Scene(n_particles=n, packing_fraction=nu, dimension=3, seed=3, **kw), neighbour_list=False
    )
    assert sim.nc == nc
    sim.advance_collisions(3 * n)
    t = float(np.max(sim.P[:, E.TL]))
    assert _check_all(sim, t, (E.FULL, *CROSSINGS)) > 0


def test_predict3_matches_on_faces_edges_corners_touching_and_overlapping_spheres():
    """A cubic lattice with spacing exactly one cell (spheres on cell corners), spheres on faces and
    edges, touching pairs (distance sigma in binary) and pairs overlapping by rounding, all moving
    but one, and velocity components of 0 and -0 (the crossing time's selects, session 17)."""
    sim = Simulation(Scene(n_particles=64, packing_fraction=0.05, dimension=3, seed=1), cell_factor=1.0)
    nc, w, L = sim.nc, sim.w, sim.L
    d = sim.scene.diameter
    rng = np.random.default_rng(5)
    pos = []
    for a in range(4):
        for b in range(4):
            for c in range(4):
                p = np.array([a, b, c], dtype=float) * (L / 4)
                if (a + b + c) % 3 == 1:
                    p[0] += 0.5 * w  # on an edge (y and z on cell borders)
                elif (a + b + c) % 3 == 2:
                    p[:2] += 0.5 * w  # on a face (z on a cell border)
                pos.append(p)
    pos = np.array(pos)
    pos[1] = pos[0] + np.array([d, 0.0, 0.0])  # touching
    pos[5] = pos[4] + np.array([0.0, d * (1 - 1e-15), 0.0])  # overlapping by rounding
    pos[9] = pos[8] + np.array([d, d, d]) / math.sqrt(3.0)  # touching along the diagonal, rounded
    vel = rng.normal(size=(64, 3))
    vel[1] = -vel[0]
    vel[5] = -vel[4]
    # velocity components of zero and minus zero (no face ahead on that axis) and a sphere at rest
    vel[12, 0] = 0.0
    vel[13, 1] = -0.0
    vel[14, 1:] = 0.0
    vel[15] = 0.0
    P = sim.P
    rows = np.argsort(sim.ids)
    P[rows, E.X], P[rows, E.Y], P[rows, E.Z] = (pos[:, 0] % L, pos[:, 1] % L, pos[:, 2] % L)
    P[rows, E.VX], P[rows, E.VY], P[rows, E.VZ] = vel[:, 0], vel[:, 1], vel[:, 2]
    P[:, E.TL] = 0.0
    E.build_cells(P, sim.I, nc, w, sim.head)
    E.predict_all(P, sim.Q, sim.I, 0.0, nc, w, L, sim.head, sim.tk, sim.ti, sim.toff, sim._rank_arg)
    assert _check_all(sim, 0.0, (E.FULL, *CROSSINGS)) > 0
    assert _check_all(sim, 1e-3 * d, (E.FULL,)) > 0
    at_rest = rows[15]
    assert sim.Q[at_rest, E.XT] == math.inf and sim.I[at_rest, E.XK] == E.NO_EVENT
    assert sim.I[rows[14], E.XK] in (E.CROSS_XP, E.CROSS_XM)  # moving along x only
