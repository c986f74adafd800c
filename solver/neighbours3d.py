"""Numba kernels of the sample probes in three dimensions (the 2D kernels are :mod:`solver.neighbours`).

The same design as the 2D kernels: every kernel takes positions wrapped into ``[0, L)^3`` (``(N, 3)``
float64, m) and builds its own cell list with a counting sort (:func:`cell_list3`, O(N)): ``nc^3``
cubic cells of side ``L / nc``, the particles of a cell contiguous and in increasing index order.
The sweeps of the probes (:func:`pair_counts3`, :func:`cluster_sizes3`, :func:`q6_sweep`) visit the
forward half of each particle's neighbourhood as contiguous row ranges of the cell-sorted arrays
(:func:`_forward_rows`, :func:`_row_ranges`), each range with its periodic image (no wrap per
distance): the rdf on cells of ``r_max / RDF_SPLIT3`` with rows trimmed to the sphere of r_max and
branch-free binning, the clusters with a union-find per cutoff inside the sweep, q6 in the order of
the half stencil of 14 cells (:data:`_S3`, the order of the pair list :func:`sorted_pairs3`, so its
floating-point sums keep their bits). No pair list is written, except the (few) bonds of q6.
With fewer than ``2 k + 1`` cells per side the kernels fall back to the half stencil (with fewer than
3, where it would visit a cell pair twice, every pair of cells once) or the pair list. The
decisions use the same floating-point expressions as the 2D kernels, with the third coordinate added:

* clusters: minimum image ``dx -= L * rint(dx / L)``, ``dx^2 + dy^2 + dz^2 < cut^2`` (strict);
* pair counts: scipy's periodic distance (``dx`` wrapped by +-L when ``|dx| > L/2``) and
  ``edge[b-1]^2 < r^2 <= edge[b]^2`` (``cKDTree.count_neighbors(cumulative=False)``), so the counts
  are the same integers as ``cKDTree(boxsize=L)`` in 3D (tests/unit/test_probes3d.py).

The image of a range gives the same floating-point operation as these for every pair within the
cutoff (:func:`_row_ranges`); tests/unit/test_probe_cost3d.py checks every fast path against the
formulation it replaced. Bond order in 3D is Steinhardt's q6 (:func:`q6_vectors`, :func:`q6_bonds`)
in place of the 2D psi6.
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
    One cell sweep with a union-find per cutoff (:func:`_cluster_roots3`); in a box of fewer than 3
    cells a side, one pair search at the largest cutoff (:func:`sorted_pairs3`) and a labelling per
    cutoff (:func:`cluster_labels3`). Both find the same bonds, hence the same clusters.
    """
    S = np.asarray(S, dtype=np.float64).ravel()
    diam = np.ascontiguousarray(diam, dtype=np.float64)
    poly = bool(np.ptp(diam) > 0.0)
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.shape[0] > 0:
        sizes, counts = _cluster_roots3(x, float(L), diam if poly else diam[:1], poly, 1.0 + S)
        if counts.size:
            return np.split(sizes, np.cumsum(counts)[:-1])
    return _cluster_sizes3_listed(x, L, diam, S)


def _cluster_sizes3_listed(x, L, diam, S):
    """:func:`cluster_sizes3` by the pair list of :func:`sorted_pairs3` and :func:`cluster_labels3`."""
    S = np.asarray(S, dtype=np.float64).ravel()
    diam = np.ascontiguousarray(diam, dtype=np.float64)
    poly = bool(np.ptp(diam) > 0.0)
    rcut = (1.0 + float(S.max())) * float(diam.max())
    order, a, b, dx, dy, dz = sorted_pairs3(np.ascontiguousarray(x, dtype=np.float64), float(L), rcut)
    labels = cluster_labels3(x.shape[0], a, b, dx, dy, dz, diam[order] if poly else diam[:1], poly, S)
    return [np.bincount(lab) for lab in labels]


@njit(**JIT)
def _pair_counts3_stencil(x, L, edges):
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


# ---- row ranges: the 2D kernels' design in 3D ------------------------------------------------------------
@njit(**JIT)
def _forward_rows(k, w, rmax):
    """The rows of cells a particle meets in the forward half space, cells of side ``w`` searched up to
    ``k`` cells each way: ``(dy, dz, kx)`` per row, ``kx`` the largest |dx| of a cell of that row whose
    nearest point is within ``rmax`` (``kx = -1``: the row is left out). Rows in the order of
    :data:`_S3` (``dz`` then ``dy`` increasing; the own row ``dy = dz = 0`` first, its cells
    ``dx = 0 .. kx`` only); the cells of a row are ``cx - kx .. cx + kx``.

    A cell at offset ``(dx, dy, dz)`` has its nearest point at ``w sqrt(sum max(|d| - 1, 0)^2)``; with
    ``rmax <= k w`` every cell at ``|d| <= k`` that can hold a pair within ``rmax`` is kept."""
    nrow = 1 + k + k * (2 * k + 1)
    rows = np.empty((nrow, 3), dtype=np.int64)
    r2 = rmax * rmax
    m = 0
    for dz in range(0, k + 1):
        for dy in range(-k, k + 1):
            if dz == 0 and dy < 0:
                continue
            gy = max(abs(dy) - 1, 0) * w
            gz = max(abs(dz) - 1, 0) * w
            kx = -1
            for dx in range(0, k + 1):
                gx = max(dx - 1, 0) * w
                if gx * gx + gy * gy + gz * gz <= r2:
                    kx = dx
            rows[m, 0] = dy
            rows[m, 1] = dz
            rows[m, 2] = kx
            m += 1
    return rows


@njit(**JIT)
def _row_ranges(start, nc, cx, cy, cz, rows, L, rlo, rhi, sh):
    """The ranges ``[rlo[q], rhi[q])`` of the cell-sorted arrays met by the particles of cell
    ``(cx, cy, cz)`` (needs ``nc >= 2 k + 1``), and ``own_end``: the own cell and the cells after it in
    its row end there (a particle ``a`` meets ``a + 1 .. own_end`` first). Cells in stencil order:
    rows as :func:`_forward_rows`, within a row ``dx`` increasing (a wrapped cell in its place), so
    with ``k = 1`` the particles of every cell are met in the order of the half stencil :data:`_S3`.

    ``sh[q]`` is the periodic image of range q: ``(sx, sy, sz)`` in ``{-L, 0, L}``, ``+L`` where the
    row or cell wrapped past the upper face (the partner's coordinate is smaller by L), ``-L`` past
    the lower one. For a pair within ``k w`` (w the cell side) ``x_b - x_a + s`` is the minimum image
    that ``d - L rint(d / L)`` or a wrap by ``L`` when ``|d| > L/2`` gives (the same floating-point
    operation: ``d + L``, ``d - L`` or ``d``): with ``nc >= 2k + 1`` every other image is farther than
    ``L - (k + 1) w >= k w``. Returns ``(nr, own_end)``."""
    nr = 0
    row = (cz * nc + cy) * nc
    kx = rows[0, 2]
    if cx + kx < nc:
        own_end = start[row + cx + kx + 1]
    else:
        own_end = start[row + nc]
        rlo[nr] = start[row]
        rhi[nr] = start[row + cx + kx - nc + 1]
        sh[nr, 0] = L
        sh[nr, 1] = 0.0
        sh[nr, 2] = 0.0
        nr += 1
    for q in range(1, rows.shape[0]):
        kx = rows[q, 2]
        if kx < 0:
            continue
        ny = cy + rows[q, 0]
        nz = cz + rows[q, 1]
        sy = 0.0
        sz = 0.0
        if ny >= nc:
            ny -= nc
            sy = L
        elif ny < 0:
            ny += nc
            sy = -L
        if nz >= nc:
            nz -= nc
            sz = L
        r0 = (nz * nc + ny) * nc
        lo = cx - kx
        hi = cx + kx
        if lo < 0:  # cells lo + nc .. nc - 1, then 0 .. hi
            rlo[nr] = start[r0 + lo + nc]
            rhi[nr] = start[r0 + nc]
            sh[nr, 0] = -L
            sh[nr, 1] = sy
            sh[nr, 2] = sz
            nr += 1
            rlo[nr] = start[r0]
            rhi[nr] = start[r0 + hi + 1]
            sh[nr, 0] = 0.0
            sh[nr, 1] = sy
            sh[nr, 2] = sz
            nr += 1
        elif hi >= nc:  # cells lo .. nc - 1, then 0 .. hi - nc
            rlo[nr] = start[r0 + lo]
            rhi[nr] = start[r0 + nc]
            sh[nr, 0] = 0.0
            sh[nr, 1] = sy
            sh[nr, 2] = sz
            nr += 1
            rlo[nr] = start[r0]
            rhi[nr] = start[r0 + hi - nc + 1]
            sh[nr, 0] = L
            sh[nr, 1] = sy
            sh[nr, 2] = sz
            nr += 1
        else:
            rlo[nr] = start[r0 + lo]
            rhi[nr] = start[r0 + hi + 1]
            sh[nr, 0] = 0.0
            sh[nr, 1] = sy
            sh[nr, 2] = sz
            nr += 1
    return nr, own_end


#: The rdf's cells are ``edges[-1] / RDF_SPLIT3`` wide (at least), searched ``RDF_SPLIT3`` cells each way
#: along rows of cells trimmed to the sphere of r_max (:func:`_forward_rows`).
RDF_SPLIT3 = 3


@njit(**JIT)
def _pair_counts3_rows(x, L, edges, k):
    """:func:`pair_counts3` on cells of side ``>= edges[-1] / k`` with row ranges (needs ``nc >= 2k + 1``).

    Every distance of a range is computed first (a branch-free loop), then binned without a
    data-dependent branch: slot 0 below ``edges[0]``, ``1 + b`` for bin b, ``nb + 1`` beyond
    ``edges[-1]`` (the design of :func:`solver.neighbours.pair_counts`)."""
    n = x.shape[0]
    nb = edges.shape[0] - 1
    e2 = edges * edges
    hi2 = e2[nb]
    e0 = edges[0]
    inv_dr = nb / (edges[nb] - edges[0])
    nc, start, order = cell_list3(x, L, edges[nb] / k)
    xs, ys, zs = _sorted_copy(x, order)
    rows = _forward_rows(k, L / nc, edges[nb])
    rlo = np.empty(2 * rows.shape[0], dtype=np.int64)
    rhi = np.empty(2 * rows.shape[0], dtype=np.int64)
    sh = np.empty((2 * rows.shape[0], 3))
    buf = np.empty(n)
    ext = np.empty(nb + 3)
    ext[0] = -np.inf
    ext[1 : nb + 2] = e2
    ext[nb + 2] = np.inf
    slots = np.zeros(nb + 2, dtype=np.int64)
    for cz in range(nc):
        for cy in range(nc):
            for cx in range(nc):
                c = (cz * nc + cy) * nc + cx
                if start[c] == start[c + 1]:
                    continue
                nr, own_end = _row_ranges(start, nc, cx, cy, cz, rows, L, rlo, rhi, sh)
                for a in range(start[c], start[c + 1]):
                    xa = xs[a]
                    ya = ys[a]
                    za = zs[a]
                    m = 0
                    for q in range(-1, nr):
                        if q < 0:
                            b0 = a + 1
                            b1 = own_end
                            sx = sy = sz = 0.0
                        else:
                            b0 = rlo[q]
                            b1 = rhi[q]
                            sx = sh[q, 0]
                            sy = sh[q, 1]
                            sz = sh[q, 2]
                        for b in range(b0, b1):
                            # the image of the range (_row_ranges): scipy's wrap for every pair within
                            # edges[-1]; a farther pair is farther in any image (not counted either way)
                            dx = (xs[b] - xa) + sx
                            dy = (ys[b] - ya) + sy
                            dz = (zs[b] - za) + sz
                            r2 = dx * dx + dy * dy + dz * dz
                            buf[m] = r2
                            m += 1 if r2 <= hi2 else 0  # keep the distances within edges[-1] only
                    for j in range(m):
                        r2 = buf[j]
                        s = int((math.sqrt(r2) - e0) * inv_dr) + 1
                        s = min(max(s, 0), nb + 1)
                        while ext[s] >= r2:  # exact: r^2 against the squared edges only
                            s -= 1
                        while ext[s + 1] < r2:
                            s += 1
                        slots[s] += 1
    counts = np.empty(nb, dtype=np.int64)
    for b in range(nb):
        counts[b] = slots[b + 1]
    return counts


@njit(**JIT)
def pair_counts3(x, L, edges):
    """Unordered pairs per separation bin in 3D: ``counts[b]`` pairs with ``edges[b] < r <= edges[b+1]``
    (``r`` scipy's periodic distance, compared as ``r^2`` against ``edges^2``). Needs
    ``edges[-1] < L / 2``. The 3D form of :func:`solver.neighbours.pair_counts`.

    Cells of side ``>= edges[-1] / RDF_SPLIT3`` searched as contiguous row ranges of the cell-sorted
    arrays, the rows trimmed to the sphere of ``edges[-1]`` (:func:`_pair_counts3_rows`); boxes with
    fewer than ``2 RDF_SPLIT3 + 1`` such cells a side use the half stencil on cells of side
    ``edges[-1]`` (:func:`_pair_counts3_stencil`). The counts are integers: any visiting order gives
    the same ones."""
    k = RDF_SPLIT3
    if int(L / (edges[edges.shape[0] - 1] / k)) >= 2 * k + 1:
        return _pair_counts3_rows(x, L, edges, k)
    return _pair_counts3_stencil(x, L, edges)


#: Cells of the fused cluster search hold about this many spheres (side >= the cutoff always).
CLUSTER_CELL_OCCUPANCY = 0.7


@njit(**JIT)
def _cluster_roots3(x, L, diam, poly, f):
    """Union-find over the bonds of every cutoff factor ``f[s] = 1 + S[s]`` found in one cell sweep, no
    pair list: the 3D form of :func:`solver.neighbours._cluster_roots`, one parent array per cutoff.

    The bond test is :func:`cluster_labels3`' (``dx^2 + dy^2 + dz^2 < cut^2``, minimum image of
    :func:`_min_image`, ``cut = f (d_i + d_j)/2`` or ``f d``); cells of side ``>= max(f) max(d)``
    holding about :data:`CLUSTER_CELL_OCCUPANCY` spheres, each sphere against the later spheres of its
    own cell and the next one of its row, and the rows of the forward half stencil, as contiguous
    ranges of the cell-sorted arrays (:func:`_row_ranges`, ``k = 1``: every cell pair once). Returns
    ``(sizes, counts)``: the sizes of the clusters of all cutoffs one after the other, ``counts[s]`` of
    them for cutoff s; both empty when the box has fewer than 3 cells a side (the caller then uses
    :func:`sorted_pairs3`)."""
    n = x.shape[0]
    ns = f.shape[0]
    dmax = diam[0]
    for i in range(diam.shape[0]):
        dmax = max(dmax, diam[i])
    fmax = f[0]
    for s in range(ns):
        fmax = max(fmax, f[s])
    rcut = fmax * dmax
    side = max(rcut, (CLUSTER_CELL_OCCUPANCY * L * L * L / max(n, 1)) ** (1.0 / 3.0))
    if int(L / side) < 3:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    nc, start, order = cell_list3(x, L, side)
    xs, ys, zs = _sorted_copy(x, order)
    ds = np.empty(n if poly else 1)
    if poly:
        for a in range(n):
            ds[a] = diam[order[a]]
    else:
        ds[0] = diam[0]
    cut2 = np.empty(ns)
    for s in range(ns):
        cut2[s] = (f[s] * ds[0]) * (f[s] * ds[0])
    rcut2 = rcut * rcut
    parent = np.arange(ns * n)  # cutoff s: entries s n .. s n + n - 1
    rows = _forward_rows(1, L / nc, rcut)
    rlo = np.empty(2 * rows.shape[0], dtype=np.int64)
    rhi = np.empty(2 * rows.shape[0], dtype=np.int64)
    sh = np.empty((2 * rows.shape[0], 3))
    for cz in range(nc):
        for cy in range(nc):
            for cx in range(nc):
                c = (cz * nc + cy) * nc + cx
                if start[c] == start[c + 1]:
                    continue
                nr, own_end = _row_ranges(start, nc, cx, cy, cz, rows, L, rlo, rhi, sh)
                for a in range(start[c], start[c + 1]):
                    xa = xs[a]
                    ya = ys[a]
                    za = zs[a]
                    for q in range(-1, nr):
                        if q < 0:
                            b0 = a + 1
                            b1 = own_end
                            sx = sy = sz = 0.0
                        else:
                            b0 = rlo[q]
                            b1 = rhi[q]
                            sx = sh[q, 0]
                            sy = sh[q, 1]
                            sz = sh[q, 2]
                        for b in range(b0, b1):
                            # the image of the range: _min_image's for every pair within rcut
                            ex = (xs[b] - xa) + sx
                            ey = (ys[b] - ya) + sy
                            ez = (zs[b] - za) + sz
                            r2 = ex * ex + ey * ey + ez * ez
                            if r2 > rcut2:  # beyond every cutoff (each cut <= rcut)
                                continue
                            for s in range(ns):
                                if poly:
                                    cut = f[s] * (0.5 * (ds[a] + ds[b]))
                                    bond = r2 < cut * cut
                                else:
                                    bond = r2 < cut2[s]
                                if bond:
                                    ri = _find(parent, s * n + a)
                                    rj = _find(parent, s * n + b)
                                    if ri != rj:
                                        if ri < rj:
                                            parent[rj] = ri
                                        else:
                                            parent[ri] = rj
    counts = np.zeros(ns, dtype=np.int64)
    size = np.zeros(n, dtype=np.int64)
    out = np.empty(ns * n, dtype=np.int64)
    m = 0
    for s in range(ns):
        size[:] = 0
        for i in range(n):
            size[_find(parent, s * n + i) - s * n] += 1
        for i in range(n):
            if size[i] > 0:
                out[m] = size[i]
                m += 1
                counts[s] += 1
    return out[:m].copy(), counts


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


@njit(**JIT)
def q6_sweep(x, L, rcut, threshold):
    """:func:`q6_vectors` and :func:`q6_bonds` of :func:`sorted_pairs3` ``(x, L, rcut)`` in one cell
    sweep: ``(re, im, nnb, bonds)`` in particle order, or four empty arrays when the box has fewer
    than 3 cells a side (the caller then uses the pair list).

    The cells are those of :func:`sorted_pairs3`; each sphere meets the later spheres of its own cell
    and its row and the rows of the half stencil as contiguous ranges (:func:`_row_ranges`, ``k = 1``),
    in the order of the stencil :data:`_S3`. A sum ``q_6m(i)`` only receives the bonds of sphere i,
    and these come in the order of the pair list (the spheres of a cell one after the other, each
    with its later partners in stencil order; a sphere of another cell once per sphere of this one):
    every sum sees the same terms in the same order as in :func:`q6_vectors`, so the same bits. The
    sweep keeps the bonds (cell-order indices only); the test of :func:`q6_bonds` (symmetric in i
    and j) is then made on them, with the q_6m in cell order."""
    n = x.shape[0]
    side = max(rcut, (CELL_OCCUPANCY * L * L * L / max(n, 1)) ** (1.0 / 3.0))
    if int(L / side) < 3:
        e = np.empty((0, 7))
        return e, e.copy(), np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    nc, start, order = cell_list3(x, L, side)
    xs, ys, zs = _sorted_copy(x, order)
    rows = _forward_rows(1, L / nc, rcut)
    rlo = np.empty(2 * rows.shape[0], dtype=np.int64)
    rhi = np.empty(2 * rows.shape[0], dtype=np.int64)
    sh = np.empty((2 * rows.shape[0], 3))
    r2c = rcut * rcut
    sre = np.zeros((n, 7))
    sim = np.zeros((n, 7))
    snb = np.zeros(n, dtype=np.int64)
    yr = np.empty(7)
    yi = np.empty(7)
    pa = np.empty(max(16, 4 * n), dtype=np.int64)
    pb = np.empty(pa.shape[0], dtype=np.int64)
    npair = 0
    for cz in range(nc):
        for cy in range(nc):
            for cx in range(nc):
                c = (cz * nc + cy) * nc + cx
                if start[c] == start[c + 1]:
                    continue
                nr, own_end = _row_ranges(start, nc, cx, cy, cz, rows, L, rlo, rhi, sh)
                for a in range(start[c], start[c + 1]):
                    xa = xs[a]
                    ya = ys[a]
                    za = zs[a]
                    for q in range(-1, nr):
                        if q < 0:
                            b0 = a + 1
                            b1 = own_end
                            sx = sy = sz = 0.0
                        else:
                            b0 = rlo[q]
                            b1 = rhi[q]
                            sx = sh[q, 0]
                            sy = sh[q, 1]
                            sz = sh[q, 2]
                        for b in range(b0, b1):
                            # the image of the range: _min_image's for every pair within rcut
                            dx = (xs[b] - xa) + sx
                            dy = (ys[b] - ya) + sy
                            dz = (zs[b] - za) + sz
                            r2 = dx * dx + dy * dy + dz * dz
                            if r2 > r2c or r2 == 0.0:
                                continue
                            _y6(dx, dy, dz, r2, yr, yi)
                            for m in range(7):
                                sre[a, m] += yr[m]
                                sim[a, m] += yi[m]
                                sre[b, m] += yr[m]
                                sim[b, m] += yi[m]
                            snb[a] += 1
                            snb[b] += 1
                            if npair == pa.shape[0]:  # more bonds than room: grow
                                pa = np.concatenate((pa, np.empty_like(pa)))
                                pb = np.concatenate((pb, np.empty_like(pb)))
                            pa[npair] = a
                            pb[npair] = b
                            npair += 1
    # the q_6m (cell order) and their norms, computed as q6_vectors and q6_bonds compute them
    norm = np.zeros(n)
    for a in range(n):
        if snb[a] > 0:
            for m in range(7):
                sre[a, m] = sre[a, m] / snb[a]
                sim[a, m] = sim[a, m] / snb[a]
        s = sre[a, 0] * sre[a, 0] + sim[a, 0] * sim[a, 0]
        for m in range(1, 7):
            s += 2.0 * (sre[a, m] * sre[a, m] + sim[a, m] * sim[a, m])
        norm[a] = math.sqrt(s)
    bonds = np.zeros(n, dtype=np.int64)
    for k in range(npair):
        a = pa[k]
        b = pb[k]
        if norm[a] == 0.0 or norm[b] == 0.0:
            continue
        s = sre[a, 0] * sre[b, 0] + sim[a, 0] * sim[b, 0]
        for m in range(1, 7):
            s += 2.0 * (sre[a, m] * sre[b, m] + sim[a, m] * sim[b, m])
        if s / (norm[a] * norm[b]) > threshold:
            bonds[a] += 1
            bonds[b] += 1
    re = np.zeros((n, 7))
    im = np.zeros((n, 7))
    nnb = np.zeros(n, dtype=np.int64)
    bp = np.zeros(n, dtype=np.int64)
    for a in range(n):
        p = order[a]
        nnb[p] = snb[a]
        bp[p] = bonds[a]
        if snb[a] > 0:
            for m in range(7):
                re[p, m] = sre[a, m]
                im[p, m] = sim[a, m]
    return re, im, nnb, bp


# ---- the scipy implementations these kernels agree with (reference for tests) --------------------------
def ckdtree_pair_counts3(x, L, edges):
    """Unordered pair counts per bin by ``cKDTree.count_neighbors`` in 3D (the test reference)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(x, boxsize=L)
    counts = tree.count_neighbors(tree, edges, cumulative=False)
    return np.asarray(counts[1:], dtype=np.int64) // 2


@njit(**JIT)
def box_sums3(x, v, v2, m, b, nb):
    """Per-box count, mass, momentum (x, y, z) and kinetic energy of the 3D ``flow`` probe, one pass.

    Box ``(iz, iy, ix)`` with ``ix = min(int(x / b), nb - 1)`` (the same for y, z); returns six
    ``(nb, nb, nb)`` arrays indexed ``[iz, iy, ix]``: count (int64), sum m, sum m v_x, sum m v_y,
    sum m v_z, sum ``(m / 2) v2`` (float64), ``v2 = numpy.einsum('ij,ij->i', v, v)`` given (numpy
    adds the three squares in an order of its own). Each sum adds the particles in index order with
    the terms computed as the ``numpy.bincount(c, weights=...)`` calls it replaces computed them
    (``m * v_a``, ``0.5 * m * v2``), so the bits are theirs (the 3D form of
    :func:`solver.neighbours.box_sums`)."""
    n = x.shape[0]
    cnt = np.zeros((nb, nb, nb), dtype=np.int64)
    mass = np.zeros((nb, nb, nb))
    jx = np.zeros((nb, nb, nb))
    jy = np.zeros((nb, nb, nb))
    jz = np.zeros((nb, nb, nb))
    ke = np.zeros((nb, nb, nb))
    for i in range(n):
        ix = min(int(x[i, 0] / b), nb - 1)
        iy = min(int(x[i, 1] / b), nb - 1)
        iz = min(int(x[i, 2] / b), nb - 1)
        mi = m[i]
        vx = v[i, 0]
        vy = v[i, 1]
        vz = v[i, 2]
        cnt[iz, iy, ix] += 1
        mass[iz, iy, ix] += mi
        jx[iz, iy, ix] += mi * vx
        jy[iz, iy, ix] += mi * vy
        jz[iz, iy, ix] += mi * vz
        ke[iz, iy, ix] += (0.5 * mi) * v2[i]
    return cnt, mass, jx, jy, jz, ke
