"""Numba kernels of the sample probes in three dimensions (the 2D kernels are :mod:`solver.neighbours`).

The same design as the 2D kernels: every kernel takes positions wrapped into ``[0, L)^3`` (``(N, 3)``
float64, m) and builds its own cell list with a counting sort (:func:`cell_list3`, O(N)): ``nc^3``
cubic cells of side ``L / nc >= cutoff``, the particles of a cell contiguous and in increasing index
order. Pairs are visited once each with the half stencil of 14 cells (the own cell and 13 of its 26
neighbours, :data:`_S3`); with fewer than 3 cells per side (where the stencil would visit a cell pair
twice) every pair of cells is visited once directly. The decisions use the same floating-point
expressions as the 2D kernels, with the third coordinate added:

* clusters: minimum image ``dx -= L * rint(dx / L)``, ``dx^2 + dy^2 + dz^2 < cut^2`` (strict);
* pair counts: scipy's periodic distance (``dx`` wrapped by +-L when ``|dx| > L/2``) and
  ``edge[b-1]^2 < r^2 <= edge[b]^2`` (``cKDTree.count_neighbors(cumulative=False)``), so the counts
  are the same integers as ``cKDTree(boxsize=L)`` in 3D (tests/unit/test_probes3d.py).

Bond order in 3D is Steinhardt's q6 (:func:`q6_vectors`, :func:`q6_bonds`) in place of the 2D psi6.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from solver.jitconf import JIT

#: Cells of the pair searches hold about this many particles on average when the cutoff allows.
CELL_OCCUPANCY = 1.0


@njit(**JIT)
def cell_list3(x, L, side):
    """Counting sort of wrapped positions (N, 3) into ``nc^3`` cells of side ``L / nc >= side``.

    Returns ``(nc, start, order)``: the particles of cell ``c = (cz * nc + cy) * nc + cx`` are
    ``order[start[c]:start[c + 1]]`` (increasing index).
    """
    n = x.shape[0]
    nc = max(1, int(L / side))
    if nc > 1290:  # nc^3 cells must fit memory; a cutoff this small is a bug
        nc = 1290
    w = L / nc
    cell = np.empty(n, dtype=np.int64)
    start = np.zeros(nc * nc * nc + 1, dtype=np.int64)
    for i in range(n):
        cx = min(max(int(x[i, 0] / w), 0), nc - 1)
        cy = min(max(int(x[i, 1] / w), 0), nc - 1)
        cz = min(max(int(x[i, 2] / w), 0), nc - 1)
        c = (cz * nc + cy) * nc + cx
        cell[i] = c
        start[c + 1] += 1
    for c in range(nc * nc * nc):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cell[i]
        order[fill[c]] = i
        fill[c] += 1
    return nc, start, order


def _half_stencil() -> np.ndarray:
    """The own cell and the 13 neighbour offsets (dx, dy, dz) that come first in lexicographic
    order of (dz, dy, dx) > (0, 0, 0): with its mirror image every neighbour pair is covered once."""
    out = [(0, 0, 0)]
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if (dz, dy, dx) > (0, 0, 0):
                    out.append((dx, dy, dz))
    return np.array(out, dtype=np.int64)


_S3 = _half_stencil()
assert _S3.shape == (14, 3)


@njit(**JIT)
def _neighbour_cell(cx, cy, cz, s, nc):
    """Cell index of stencil entry s from cell (cx, cy, cz), periodic (needs nc >= 3)."""
    nx = cx + _S3[s, 0]
    ny = cy + _S3[s, 1]
    nz = cz + _S3[s, 2]
    if nx >= nc:
        nx -= nc
    elif nx < 0:
        nx += nc
    if ny >= nc:
        ny -= nc
    elif ny < 0:
        ny += nc
    if nz >= nc:
        nz -= nc
    elif nz < 0:
        nz += nc
    return (nz * nc + ny) * nc + nx


@njit(**JIT)
def _min_image(d, L, hb):
    """``d - L rint(d / L)`` (as :func:`solver.neighbours._min_image`)."""
    if -hb < d < hb:
        return d
    return d - L * np.rint(d / L)


@njit(**JIT)
def _sorted_copy(x, order):
    n = x.shape[0]
    xs = np.empty(n)
    ys = np.empty(n)
    zs = np.empty(n)
    for a in range(n):
        p = order[a]
        xs[a] = x[p, 0]
        ys[a] = x[p, 1]
        zs[a] = x[p, 2]
    return xs, ys, zs


@njit(**JIT)
def sorted_pairs3(x, L, rcut):
    """Pairs within ``rcut`` (distance ``<= rcut``) in cell order: ``(order, a, b, dx, dy, dz)``.

    ``order[a]`` is the particle at position a of the cell list (cells of side >= rcut holding about
    :data:`CELL_OCCUPANCY` particles); ``dx, dy, dz`` the minimum-image displacement
    ``x_q - x_p - L rint((x_q - x_p) / L)`` from ``p = order[a]`` to ``q = order[b]``. Needs
    ``rcut < L / 2``. The 3D form of :func:`solver.neighbours.sorted_pairs`.
    """
    n = x.shape[0]
    side = max(rcut, (CELL_OCCUPANCY * L * L * L / max(n, 1)) ** (1.0 / 3.0))
    nc, start, order = cell_list3(x, L, side)
    xs, ys, zs = _sorted_copy(x, order)
    cap = max(16, 4 * n)
    while True:
        pa = np.empty(cap, dtype=np.int64)
        pb = np.empty(cap, dtype=np.int64)
        pd = np.empty((cap, 3))
        m = _fill_pairs3(xs, ys, zs, nc, start, L, rcut, pa, pb, pd)
        if m >= 0:
            return order, pa[:m], pb[:m], pd[:m, 0].copy(), pd[:m, 1].copy(), pd[:m, 2].copy()
        cap *= 4


@njit(**JIT)
def _fill_pairs3(xs, ys, zs, nc, start, L, rcut, pa, pb, pd):
    """The pairs of :func:`sorted_pairs3` into the given arrays; their number, or -1 if they do not fit."""
    r2 = rcut * rcut
    hb = 0.5 * L
    cap = pa.shape[0]
    ncell = nc * nc * nc
    m = 0
    for cz in range(nc):
        for cy in range(nc):
            for cx in range(nc):
                c = (cz * nc + cy) * nc + cx
                for s in range(14 if nc >= 3 else ncell):
                    if nc >= 3:
                        c2 = _neighbour_cell(cx, cy, cz, s, nc)
                    else:  # 1 or 2 cells a side: every cell pair (c, c2) with c <= c2 once
                        c2 = s
                        if c2 < c:
                            continue
                    own = c2 == c
                    for a in range(start[c], start[c + 1]):
                        xa = xs[a]
                        ya = ys[a]
                        za = zs[a]
                        b0 = a + 1 if own else start[c2]
                        for b in range(b0, start[c2 + 1]):
                            ex = _min_image(xs[b] - xa, L, hb)
                            ey = _min_image(ys[b] - ya, L, hb)
                            ez = _min_image(zs[b] - za, L, hb)
                            if ex * ex + ey * ey + ez * ez <= r2:
                                if m == cap:
                                    return -1
                                pa[m] = a
                                pb[m] = b
                                pd[m, 0] = ex
                                pd[m, 1] = ey
                                pd[m, 2] = ez
                                m += 1
    return m


@njit(**JIT)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@njit(**JIT)
def cluster_labels3(n, pi, pj, pdx, pdy, pdz, diam, poly, S):
    """Connected components of the contact graph in 3D, one labelling per cutoff ``S[s]``: pair (i, j)
    is a bond when ``dx^2 + dy^2 + dz^2 < cut^2``, ``cut = (1 + S) (d_i + d_j)/2`` (Luding 2002,
    Sec. 3.3, with spheres for disks). Same numbering and labels as
    :func:`solver.neighbours.cluster_labels`."""
    ns = S.shape[0]
    labels = np.empty((ns, n), dtype=np.int64)
    parent = np.empty(n, dtype=np.int64)
    for s in range(ns):
        for i in range(n):
            parent[i] = i
        f = 1.0 + S[s]
        for k in range(pi.shape[0]):
            i = pi[k]
            j = pj[k]
            if poly:
                cut = f * (0.5 * (diam[i] + diam[j]))
            else:
                cut = f * diam[0]
            if pdx[k] * pdx[k] + pdy[k] * pdy[k] + pdz[k] * pdz[k] < cut * cut:
                ri = _find(parent, i)
                rj = _find(parent, j)
                if ri != rj:
                    if ri < rj:
                        parent[rj] = ri
                    else:
                        parent[ri] = rj
        nxt = 0
        for i in range(n):
            r = _find(parent, i)
            if r == i:
                labels[s, i] = nxt
                nxt += 1
            else:
                labels[s, i] = labels[s, r]
    return labels


def cluster_sizes3(x, L, diam, S):
    """Cluster sizes for each cutoff in 3D: a list of ``(n_clusters,)`` int64 arrays (no particular order).

    ``x`` (N, 3) wrapped positions (m), ``diam`` (N,) diameters (m), ``S`` a sequence of cutoffs >= 0.
    """
    S = np.asarray(S, dtype=np.float64).ravel()
    diam = np.ascontiguousarray(diam, dtype=np.float64)
    poly = bool(np.ptp(diam) > 0.0)
    rcut = (1.0 + float(S.max())) * float(diam.max())
    order, a, b, dx, dy, dz = sorted_pairs3(np.ascontiguousarray(x, dtype=np.float64), float(L), rcut)
    labels = cluster_labels3(x.shape[0], a, b, dx, dy, dz, diam[order] if poly else diam[:1], poly, S)
    return [np.bincount(lab) for lab in labels]


@njit(**JIT)
def pair_counts3(x, L, edges):
    """Unordered pairs per separation bin in 3D: ``counts[b]`` pairs with ``edges[b] < r <= edges[b+1]``
    (``r`` scipy's periodic distance, compared as ``r^2`` against ``edges^2``). Needs
    ``edges[-1] < L / 2``. The 3D form of :func:`solver.neighbours.pair_counts`."""
    n = x.shape[0]
    nb = edges.shape[0] - 1
    e2 = edges * edges
    lo2 = e2[0]
    hi2 = e2[nb]
    e0 = edges[0]
    inv_dr = nb / (edges[nb] - edges[0])
    hb = 0.5 * L
    counts = np.zeros(nb, dtype=np.int64)
    nc, start, order = cell_list3(x, L, edges[nb])
    ncell = nc * nc * nc
    xs, ys, zs = _sorted_copy(x, order)
    buf = np.empty(n)
    for cz in range(nc):
        for cy in range(nc):
            for cx in range(nc):
                c = (cz * nc + cy) * nc + cx
                for s in range(14 if nc >= 3 else ncell):
                    if nc >= 3:
                        c2 = _neighbour_cell(cx, cy, cz, s, nc)
                    else:
                        c2 = s
                        if c2 < c:
                            continue
                    end = start[c2 + 1]
                    for a in range(start[c], start[c + 1]):
                        xa = xs[a]
                        ya = ys[a]
                        za = zs[a]
                        b0 = a + 1 if c2 == c else start[c2]
                        m = end - b0
                        for k in range(m):
                            dx = xs[b0 + k] - xa
                            dy = ys[b0 + k] - ya
                            dz = zs[b0 + k] - za
                            dx = dx + L if dx < -hb else (dx - L if dx > hb else dx)
                            dy = dy + L if dy < -hb else (dy - L if dy > hb else dy)
                            dz = dz + L if dz < -hb else (dz - L if dz > hb else dz)
                            buf[k] = dx * dx + dy * dy + dz * dz
                        for k in range(m):
                            r2 = buf[k]
                            if r2 > lo2 and r2 <= hi2:
                                b = int((math.sqrt(r2) - e0) * inv_dr)
                                if b > nb - 1:
                                    b = nb - 1
                                elif b < 0:
                                    b = 0
                                while e2[b] >= r2:
                                    b -= 1
                                while e2[b + 1] < r2:
                                    b += 1
                                counts[b] += 1
    return counts


# ---- Steinhardt bond order q6 -------------------------------------------------------------------------
def _q6_norms() -> np.ndarray:
    """``K_6m = sqrt(13/(4 pi) (6 - m)!/(6 + m)!)``, m = 0..6: the normalisation of Y_6^m."""
    return np.array(
        [math.sqrt(13.0 / (4.0 * math.pi) * math.factorial(6 - m) / math.factorial(6 + m)) for m in range(7)]
    )


_K6 = _q6_norms()


@njit(**JIT)
def _y6(dx, dy, dz, r2, out_re, out_im):
    """``Y_6^m`` of the direction (dx, dy, dz) for m = 0..6 into ``out_re, out_im`` (m < 0 follow from
    ``Y_6^-m = (-1)^m conj(Y_6^m)``).

    ``Y_6^m = K_6m (d^m P_6 / dz^m)(cos theta) (sin theta e^{i phi})^m`` (Condon-Shortley phase
    ``(-1)^m`` included), with ``sin theta e^{i phi} = (dx + i dy)/r``: no trigonometric functions."""
    r = math.sqrt(r2)
    z = dz / r
    z2 = z * z
    # derivatives of P_6(z) = (231 z^6 - 315 z^4 + 105 z^2 - 5)/16
    p0 = (((231.0 * z2 - 315.0) * z2 + 105.0) * z2 - 5.0) / 16.0
    p1 = ((1386.0 * z2 - 1260.0) * z2 + 210.0) * z / 16.0
    p2 = ((6930.0 * z2 - 3780.0) * z2 + 210.0) / 16.0
    p3 = (27720.0 * z2 - 7560.0) * z / 16.0
    p4 = (83160.0 * z2 - 7560.0) / 16.0
    p5 = 166320.0 * z / 16.0
    p6 = 10395.0
    ux = dx / r
    uy = dy / r
    wr = 1.0  # (sin theta e^{i phi})^m
    wi = 0.0
    for m in range(7):
        if m == 0:
            p = p0
        elif m == 1:
            p = p1
        elif m == 2:
            p = p2
        elif m == 3:
            p = p3
        elif m == 4:
            p = p4
        elif m == 5:
            p = p5
        else:
            p = p6
        f = _K6[m] * p * (1.0 if m % 2 == 0 else -1.0)
        out_re[m] = f * wr
        out_im[m] = f * wi
        t = wr * ux - wi * uy
        wi = wr * uy + wi * ux
        wr = t


@njit(**JIT)
def q6_vectors(order, pa, pb, pdx, pdy, pdz, rcut):
    """Steinhardt's local ``q_6m(i) = (1/n_i) sum_j Y_6^m(r_ij)`` over the ``n_i`` neighbours within
    ``rcut`` (distance ``<= rcut``), from the pairs of :func:`sorted_pairs3`.

    P. J. Steinhardt, D. R. Nelson and M. Ronchetti, Phys. Rev. B 28 (1983) 784, Eq. (1.2) with the
    average over the bonds of one particle (the local form of ten Wolde, Ruiz-Montero & Frenkel,
    Faraday Discuss. 104 (1996) 93). l = 6 is even, so the bond j -> i gives the same Y_6^m as i -> j.
    Returns ``(re, im, nnb)`` in particle order: ``re, im`` ((n, 7) float64, m = 0..6; 0 without
    neighbours), ``nnb`` ((n,) int64) the neighbour counts.
    """
    n = order.shape[0]
    sre = np.zeros((n, 7))
    sim = np.zeros((n, 7))
    snb = np.zeros(n, dtype=np.int64)
    yr = np.empty(7)
    yi = np.empty(7)
    r2c = rcut * rcut
    for k in range(pa.shape[0]):
        dx = pdx[k]
        dy = pdy[k]
        dz = pdz[k]
        r2 = dx * dx + dy * dy + dz * dz
        if r2 > r2c or r2 == 0.0:
            continue
        _y6(dx, dy, dz, r2, yr, yi)
        i = pa[k]
        j = pb[k]
        for m in range(7):
            sre[i, m] += yr[m]
            sim[i, m] += yi[m]
            sre[j, m] += yr[m]
            sim[j, m] += yi[m]
        snb[i] += 1
        snb[j] += 1
    re = np.zeros((n, 7))
    im = np.zeros((n, 7))
    nnb = np.zeros(n, dtype=np.int64)
    for a in range(n):
        p = order[a]
        nnb[p] = snb[a]
        if snb[a] > 0:
            for m in range(7):
                re[p, m] = sre[a, m] / snb[a]
                im[p, m] = sim[a, m] / snb[a]
    return re, im, nnb


@njit(**JIT)
def q6_local(re, im):
    """``q6(i) = sqrt(4 pi / 13 sum_{m=-6}^{6} |q_6m(i)|^2)`` ((n,) float64) from :func:`q6_vectors`
    (Steinhardt et al. 1983, Eq. (1.3)); the m < 0 terms equal the m > 0 ones in modulus."""
    n = re.shape[0]
    out = np.empty(n)
    c = 4.0 * math.pi / 13.0
    for i in range(n):
        s = re[i, 0] * re[i, 0] + im[i, 0] * im[i, 0]
        for m in range(1, 7):
            s += 2.0 * (re[i, m] * re[i, m] + im[i, m] * im[i, m])
        out[i] = math.sqrt(c * s)
    return out


@njit(**JIT)
def q6_bonds(order, pa, pb, pdx, pdy, pdz, rcut, re, im, threshold):
    """Solid-like bonds per particle ((n,) int64, particle order): neighbours j within ``rcut`` with
    the normalised product ``d6(i, j) = sum_m q_6m(i) q_6m(j)* / (|q_6(i)| |q_6(j)|) > threshold``
    (ten Wolde, Ruiz-Montero & Frenkel 1996; ``|q_6(i)|^2 = sum_m |q_6m(i)|^2``; the sum over m is real).
    ``re, im`` from :func:`q6_vectors` (particle order)."""
    n = order.shape[0]
    norm = np.zeros(n)
    for p in range(n):
        s = re[p, 0] * re[p, 0] + im[p, 0] * im[p, 0]
        for m in range(1, 7):
            s += 2.0 * (re[p, m] * re[p, m] + im[p, m] * im[p, m])
        norm[p] = math.sqrt(s)
    bonds = np.zeros(n, dtype=np.int64)
    r2c = rcut * rcut
    for k in range(pa.shape[0]):
        r2 = pdx[k] * pdx[k] + pdy[k] * pdy[k] + pdz[k] * pdz[k]
        if r2 > r2c or r2 == 0.0:
            continue
        i = order[pa[k]]
        j = order[pb[k]]
        if norm[i] == 0.0 or norm[j] == 0.0:
            continue
        s = re[i, 0] * re[j, 0] + im[i, 0] * im[j, 0]
        for m in range(1, 7):
            s += 2.0 * (re[i, m] * re[j, m] + im[i, m] * im[j, m])
        if s / (norm[i] * norm[j]) > threshold:
            bonds[i] += 1
            bonds[j] += 1
    return bonds


# ---- the scipy implementations these kernels agree with (reference for tests) --------------------------
def ckdtree_pair_counts3(x, L, edges):
    """Unordered pair counts per bin by ``cKDTree.count_neighbors`` in 3D (the test reference)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(x, boxsize=L)
    counts = tree.count_neighbors(tree, edges, cumulative=False)
    return np.asarray(counts[1:], dtype=np.int64) // 2
