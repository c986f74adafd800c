"""Numba kernels for the per-sample reads of the simulation and the small probes' arithmetic.

Each kernel replaces a chain of numpy calls (each a pass over the data with a temporary) by one pass,
and computes every value with the same floating-point operations in the same order as the numpy code
it replaces, so the results are bit for bit those of that code (checked in
tests/unit/test_sample_kernels.py against the numpy expressions). Where the numpy code ends in a
reduction over many terms (``np.sum`` adds pairwise, in blocks whose size depends on numpy's
version), the kernel writes the terms and the caller keeps the numpy reduction; short ones (the
flow probe's power sums over one axis of its grid: row by row along a non-contiguous axis, pairwise
along a contiguous one, :func:`_pairwise_sum`) are made in the kernel.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from solver.jitconf import JIT


@njit(**JIT)
def fold(p, L):
    """A coordinate folded into the box as ``Simulation.positions`` folds it, ``p % L`` (Python's
    ``%``: fmod with the sign of L, as ``np.mod``), skipped for ``p`` in ``(0, L)``, where the
    remainder is ``p`` exactly; ``L <= 0`` (velocities) leaves ``p`` as it is."""
    if L > 0.0 and not (0.0 < p < L):
        return p % L
    return p


@njit(**JIT)
def since(c, c0):
    """The collisions since a counter read ``c0`` now reads ``c`` (int64 values of int32 counters that
    wrap around): the difference modulo 2^32."""
    return (np.int64(c) - np.int64(c0)) & 0xFFFFFFFF


@njit(**JIT)
def kinetic_terms(P, rank, ranked, cvx, cvy, cvz, cim):
    """``(v_x^2 + v_y^2 [+ v_z^2]) / P[:, cim]`` of every row of ``P`` ((N,) float64), row i at
    position ``rank[i]`` when ``ranked`` (else at i); ``cvz < 0`` in 2D. ``0.5 * np.sum`` of it is
    :meth:`solver.Simulation.kinetic_energy`: the terms of ``(P[:, VX] ** 2 + P[:, VY] ** 2) /
    P[:, IMASS]`` of the rows in rank order (numpy's ``x ** 2`` is ``x * x``)."""
    n = P.shape[0]
    out = np.empty(n)
    for i in range(n):
        vx = P[i, cvx]
        vy = P[i, cvy]
        e = vx * vx + vy * vy
        if cvz >= 0:
            vz = P[i, cvz]
            e = e + vz * vz
        out[rank[i] if ranked else i] = e / P[i, cim]
    return out


@njit(**JIT)
def counts_since(I, col, c0, ids):
    """Collisions of each particle since the counters were ``c0`` ((N,) int64, particle order): the
    int32 counters ``I[:, col]`` wrap around, so the count is their difference modulo 2^32 (the
    integers of ``(I[:, col] - c0).astype(np.uint32).astype(np.int64)`` scattered by ``ids``)."""
    n = ids.shape[0]
    out = np.empty(n, dtype=np.int64)
    for k in range(n):
        out[ids[k]] = since(I[k, col], c0[k])
    return out


@njit(**JIT)
def count_histogram(counts, start, table, edges):
    """Histogram ((len(edges) - 1,) int64) of the counts since ``start``, ``(counts - start) mod
    2^32`` (both (N,) int64): bin b holds ``edges[b] <= C < edges[b + 1]``, found by ``table[C]``
    below the table's size and by bisection above it (the bins of
    :meth:`solver.probes.CollisionCountProbe.histogram`). Counts at or beyond ``edges[-1]`` (none
    with the probe's edges, which end at 2^32) are left out."""
    nbin = edges.shape[0] - 1
    hist = np.zeros(nbin, dtype=np.int64)
    nt = table.shape[0]
    for i in range(counts.shape[0]):
        c = since(counts[i], start[i])
        if c < nt:
            b = np.int64(table[c])
        else:
            b = np.int64(np.searchsorted(edges, c, side="right")) - 1
        if b < nbin:
            hist[b] += 1
    return hist


@njit(**JIT)
def flow_grid(cnt, mass, jx, jy, ke):
    """The per-box terms of the ``flow`` probe from its box sums (``(nb, nb)`` each,
    :func:`solver.neighbours.box_sums`), with the operations of the numpy code in
    :class:`solver.probes_structure.FlowProbe`:

    * ``kcg = 0.5 * (jx^2 + jy^2) / mass`` where a box is occupied, else 0 (the flow energy of a box);
    * ``fl = kcg - (ke - kcg) / (cnt - 1)`` where ``cnt >= 2``, else 0 (noise removed);
    * ``fields`` (7, nb, nb): ``jx, jy, cnt`` (float), ``u_y, w`` for the transforms along x and
      ``u_x^T, w^T`` for those along y (``u = j / mass`` and ``w = 1`` where occupied, 0 elsewhere;
      transposed so that one transform along the last axis serves both directions).

    Returns ``(kcg, fl, fields)``."""
    nb = cnt.shape[0]
    kcg = np.zeros((nb, nb))
    fl = np.zeros((nb, nb))
    f = np.zeros((7, nb, nb))
    for iy in range(nb):
        for ix in range(nb):
            c = cnt[iy, ix]
            gx = jx[iy, ix]
            gy = jy[iy, ix]
            f[0, iy, ix] = gx
            f[1, iy, ix] = gy
            f[2, iy, ix] = np.float64(c)
            if c > 0:
                m = mass[iy, ix]
                k = 0.5 * (gx * gx + gy * gy) / m
                kcg[iy, ix] = k
                if c >= 2:
                    fl[iy, ix] = k - (ke[iy, ix] - k) / np.float64(c - 1)
                f[3, iy, ix] = gy / m
                f[4, iy, ix] = 1.0
                f[5, ix, iy] = gx / m
                f[6, ix, iy] = 1.0
    return kcg, fl, f


@njit(**JIT)
def flow_spectra(fx, fy, fr, cx, cy, shell, wgt, nbins):
    """The shell sums of the ``flow`` probe's spectra from the Fourier modes ``fx, fy, fr`` (the
    momentum and number density transforms, ``(nb, nb // 2 + 1)`` complex): ``(3, nbins)`` sums of
    ``|j_T|^2``, ``|j_L|^2`` and ``|rho|^2`` times the mode weight over the shells, as
    ``np.bincount(shell, weights=power.ravel() * wgt)`` adds them (in mode order), with ``j_L = cx
    fx + cy fy`` and ``j_T = cx fy - cy fx`` computed as numpy multiplies a float array by a complex
    one (the float as ``cx + 0i``)."""
    out = np.zeros((3, nbins))
    nky, nkx = fx.shape
    for iy in range(nky):
        for ix in range(nkx):
            q = iy * nkx + ix
            a = cx[iy, ix]
            b = cy[iy, ix]
            xr = fx[iy, ix].real
            xi = fx[iy, ix].imag
            yr = fy[iy, ix].real
            yi = fy[iy, ix].imag
            # (a + 0i)(x) = (a xr - 0 xi) + (a xi + 0 xr) i, as numpy's complex product
            axr = a * xr - 0.0 * xi
            axi = a * xi + 0.0 * xr
            ayr = a * yr - 0.0 * yi
            ayi = a * yi + 0.0 * yr
            bxr = b * xr - 0.0 * xi
            bxi = b * xi + 0.0 * xr
            byr = b * yr - 0.0 * yi
            byi = b * yi + 0.0 * yr
            lr = axr + byr
            li = axi + byi
            tr = ayr - bxr
            ti = ayi - bxi
            s = shell[q]
            g = wgt[q]
            out[0, s] += (tr * tr + ti * ti) * g
            out[1, s] += (lr * lr + li * li) * g
            rr = fr[iy, ix].real
            ri = fr[iy, ix].imag
            out[2, s] += (rr * rr + ri * ri) * g
    return out


@njit(**JIT)
def size_moments(sizes, edges):
    """One pass over cluster sizes ((n_clusters,) int64 >= 1): ``(total, largest, sum of squares,
    hist)``, all integers, ``hist[b]`` the clusters with ``edges[b] <= M < edges[b + 1]`` (the
    integers of ``np.add.reduceat(np.bincount(sizes, minlength=edges[-1]), edges[:-1])`` for sizes
    below ``edges[-1]``; a size outside the edges is left out of ``hist``). The sum of squares is
    exact, and so is its float for ``N^2 < 2^53``, as numpy's float sum of the squares is."""
    nb = edges.shape[0] - 1
    hist = np.zeros(nb, dtype=np.int64)
    total = 0
    largest = 0
    squares = 0
    for i in range(sizes.shape[0]):
        s = sizes[i]
        total += s
        squares += s * s
        if s > largest:
            largest = s
        b = np.int64(np.searchsorted(edges, s, side="right")) - 1
        if 0 <= b < nb:
            hist[b] += 1
    return total, largest, squares, hist


@njit(**JIT)
def count_crystalline(a, nnb, threshold, min_neighbours):
    """The number of disks with ``a > threshold`` and ``nnb >= min_neighbours`` (``np.count_nonzero``
    of the two tests, in one pass)."""
    c = 0
    for i in range(a.shape[0]):
        if a[i] > threshold and nnb[i] >= min_neighbours:
            c += 1
    return c


@njit(**JIT)
def read_rows(P, ids, rank, ranked, I, c0, L, cols, want_pos, want_vel, want_ke, want_counts):
    """The reads of one 2D sample in one pass over the engine's rows (``P``, and ``I`` for the counts),
    each a C-contiguous array in particle order (size 0 when not wanted); ``cols`` = ``(X, VX, VY,
    IMASS, CC)``, the columns of :mod:`solver.engine` (``Y = X + 1``):

    * ``pos`` (N, 2): :func:`solver.neighbours.gather_rows` ``(P, ids, X, L)`` (``Simulation.positions``);
    * ``vel`` (N, 2): ``gather_rows(P, ids, VX, 0.0)`` (``Simulation.velocities``);
    * ``terms`` (N,): :func:`kinetic_terms` ``(P, rank, ranked, VX, VY, -1, IMASS)`` (in rank order);
    * ``counts`` (N,) int64: :func:`counts_since` ``(I, CC, c0, ids)`` (``Simulation.collision_counts``);
    * ``inside``: whether every position is in ``[0, L)`` (the test of
      :func:`solver.neighbours.wrapped`, which then returns the positions as they are).

    Every value is computed with the operations of the kernel it stands for, so the bits are theirs."""
    n = P.shape[0]
    pos = np.empty((n if want_pos else 0, 2))
    vel = np.empty((n if want_vel else 0, 2))
    terms = np.empty(n if want_ke else 0)
    counts = np.empty(n if want_counts else 0, dtype=np.int64)
    cx, cvx, cvy, cim, ccc = cols
    inside = n > 0
    for i in range(n):
        j = ids[i]
        if want_pos:
            for c in range(2):
                p = fold(P[i, cx + c], L)
                if not (p >= 0.0 and p < L):
                    inside = False
                pos[j, c] = p
        if want_vel or want_ke:
            vx = P[i, cvx]
            vy = P[i, cvy]
            if want_vel:
                vel[j, 0] = vx
                vel[j, 1] = vy
            if want_ke:
                terms[rank[i] if ranked else i] = (vx * vx + vy * vy) / P[i, cim]
        if want_counts:
            counts[j] = since(I[i, ccc], c0[i])
    return pos, vel, terms, counts, inside


@njit(**JIT)
def _pairwise_sum(a):
    """``np.sum`` of the contiguous (n,) doubles ``a`` with its bits, for n <= 8192 (numpy before 2.3
    adds longer arrays in blocks of 8192): numpy starts the sum at its identity, +0, and adds the
    pairwise sum of the terms (below 8 terms one after the other from -0; up to 128 eight partial
    sums, combined ``((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))``, then the rest one after the
    other; above 128 the two halves, split at a multiple of 8)."""
    return 0.0 + _pairwise(a, 0, a.shape[0])


@njit(**JIT)
def _pairwise_block(a, start, n):
    """numpy's pairwise sum of the at most 128 terms ``a[start:start + n]`` (see :func:`_pairwise_sum`)."""
    if n < 8:
        res = -0.0
        for i in range(n):
            res += a[start + i]
        return res
    r0 = a[start]
    r1 = a[start + 1]
    r2 = a[start + 2]
    r3 = a[start + 3]
    r4 = a[start + 4]
    r5 = a[start + 5]
    r6 = a[start + 6]
    r7 = a[start + 7]
    m = n - n % 8
    for i in range(8, m, 8):
        k = start + i
        r0 += a[k]
        r1 += a[k + 1]
        r2 += a[k + 2]
        r3 += a[k + 3]
        r4 += a[k + 4]
        r5 += a[k + 5]
        r6 += a[k + 6]
        r7 += a[k + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(m, n):
        res += a[start + i]
    return res


@njit(**JIT)
def _pairwise(a, start, n):
    """numpy's pairwise sum (see :func:`_pairwise_sum`): its recursion (``left + right`` of the two
    halves down to blocks of 128) walked with a stack of frames, as numba's on-disk cache does not
    keep recursive functions safely."""
    if n <= 128:
        return _pairwise_block(a, start, n)
    fs = np.empty(64, dtype=np.int64)  # frame: first term, terms, phase (0 new, 1 left pending,
    fn = np.empty(64, dtype=np.int64)  # 2 right pending) and the left half's sum
    fp = np.empty(64, dtype=np.int64)
    fl = np.empty(64)
    d = 0
    fs[0] = start
    fn[0] = n
    fp[0] = 0
    val = 0.0
    have = False  # val is the sum of the frame just finished, for frame d
    while True:
        if have:
            if d < 0:
                return val
            if fp[d] == 1:  # the left half is done: the right half next
                fl[d] = val
                fp[d] = 2
                n2 = fn[d] // 2
                n2 -= n2 % 8
                fs[d + 1] = fs[d] + n2
                fn[d + 1] = fn[d] - n2
                fp[d + 1] = 0
                d += 1
                have = False
            else:
                val = fl[d] + val
                d -= 1
            continue
        if fn[d] <= 128:
            val = _pairwise_block(a, fs[d], fn[d])
            d -= 1
            have = True
            continue
        fp[d] = 1
        n2 = fn[d] // 2
        n2 -= n2 % 8
        fs[d + 1] = fs[d]
        fn[d + 1] = n2
        fp[d + 1] = 0
        d += 1


@njit(**JIT)
def flow_modes(fx, fy, fr, cx, cy, shell, wgt, modes, norm, n, rows):
    """The ``flow`` probe's spectra and the power sums of its vortex correlation, from the Fourier modes
    ``fx, fy, fr`` of the 2D transforms and ``rows``, the transforms along the last axis of ``u_y, w``
    and ``u_x^T, w^T`` ((4, nb, nb // 2 + 1)), with the operations of the numpy code they replace:

    * the shell sums of :func:`flow_spectra` (``len(modes) + 1`` shells, the last one the modes left
      out), then ``norm * (sums[0] / modes)``, ``norm * (sums[1] / modes)`` and ``(sums[2] / modes) /
      n`` for the shells of ``modes``;
    * ``p`` (4, nb // 2 + 1): ``np.sum(|rows[0:2]|^2, axis=1)`` (the rows one after the other, as numpy
      reduces a non-contiguous axis) and ``np.sum(|rows[2:4]|^2 transposed, axis=2)`` (numpy's
      pairwise sum of each contiguous row), the ``|z|^2`` as ``z.real ** 2 + z.imag ** 2``.

    Returns ``(transverse, longitudinal, structure_factor, p)``."""
    smax = modes.shape[0]
    sums = flow_spectra(fx, fy, fr, cx, cy, shell, wgt, smax + 1)
    tr = np.empty(smax)
    lo = np.empty(smax)
    sf = np.empty(smax)
    nf = np.float64(n)
    for s in range(smax):
        tr[s] = norm * (sums[0, s] / modes[s])
        lo[s] = norm * (sums[1, s] / modes[s])
        sf[s] = (sums[2, s] / modes[s]) / nf
    _, nr, nk = rows.shape
    p = np.empty((4, nk))
    for i in range(2):  # along x: the rows one after the other
        for k in range(nk):
            z = rows[i, 0, k]
            p[i, k] = z.real * z.real + z.imag * z.imag
        for j in range(1, nr):
            for k in range(nk):
                z = rows[i, j, k]
                p[i, k] += z.real * z.real + z.imag * z.imag
    col = np.empty(nr)
    for i in range(2, 4):  # along y: each column's pairwise sum
        for k in range(nk):
            for j in range(nr):
                z = rows[i, j, k]
                col[j] = z.real * z.real + z.imag * z.imag
            p[i, k] = _pairwise_sum(col)
    return tr, lo, sf, p


@njit(**JIT)
def first_zero(c4, b, d):
    """The ``flow`` probe's vortex length from the inverse transforms ``c4`` (4, nb) of the power sums
    (``c_uy, c_w_x, c_ux, c_w_y``): with ``c = (c_uy + c_ux) / (c_w_x + c_w_y)`` over the distances
    ``0 .. nb // 2``, the first ``r >= 1`` with ``c[r] <= 0`` linearly interpolated, ``r0 = r - 1 +
    c[r - 1] / (c[r - 1] - c[r])``, then ``r0 * b / d`` (the box side b and the diameter d); NaN if
    none."""
    half = c4.shape[1] // 2 + 1
    prev = (c4[0, 0] + c4[2, 0]) / (c4[1, 0] + c4[3, 0])
    for r in range(1, half):
        c = (c4[0, r] + c4[2, r]) / (c4[1, r] + c4[3, r])
        if c <= 0.0:
            r0 = r - 1 + prev / (prev - c)
            return r0 * b / d
        prev = c
    return np.nan
