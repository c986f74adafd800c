"""Numba kernels for the sample probes: neighbour search on a per-sample cell list.

Every kernel takes positions already wrapped into ``[0, L)`` (``(N, 2)`` float64, m) and builds its
own cell list with a counting sort (:func:`cell_list`, O(N)): cells of side ``L / nc >= cutoff``,
particles of a cell contiguous and in increasing index order. Pairs are visited once each, with the
half stencil (own cell, then the cells at offsets (1, 0), (-1, 1), (0, 1), (1, 1)); with fewer than
3 cells per side (the stencil would visit a cell pair twice) every pair of cells is visited once
directly. The pair search for psi6 (:func:`sorted_pairs`, summed in the same sweep by
:func:`bond_order_sweep`) works in the cell order and uses cells of about one particle (never smaller
than the cutoff). The rdf (:func:`pair_counts`), the clusters of one cutoff (:func:`_cluster_roots`,
union-find inside the sweep) and psi6 (:func:`bond_order_sweep`) visit the same cell pairs as
contiguous row ranges of the cell-sorted arrays, each range with its periodic image (no wrap per
distance; for every pair within the cutoff the same floating-point operation as the wrap); the
rdf's and the clusters' results are integers (the visiting order does not matter), psi6 sums are
floating-point and the ranges meet them in the order of the pair list. The engine's own cell lists
(:mod:`solver.engine`) are not reused: they are linked lists in the engine's internal row order
with cells of one to three diameters, too small for ``rdf`` (5 d) and slower to walk than the
sorted arrays here; a counting sort costs a few per cent of a probe.

The decisions are made with the same floating-point arithmetic as the scipy code they replace
(kept as :func:`ckdtree_cluster_sizes` and :func:`ckdtree_pair_counts`, the reference of the tests
and of ``benchmarks/bench_probe_kernels.py``), so cluster sizes and pair counts are the same integers:

* clusters: minimum image ``dx -= L * rint(dx / L)``, ``dx^2 + dy^2 < cut^2`` (strict);
* pair counts: scipy's periodic distance (``dx`` wrapped by +-L when ``|dx| > L/2``) and
  ``edge[b-1]^2 < r^2 <= edge[b]^2`` (``cKDTree.count_neighbors(cumulative=False)``).

freud-analysis (3.4, one thread) was measured against these kernels with
``benchmarks/bench_probe_kernels.py --freud`` on cooled states: it is slower for clusters, RDF and
psi6 at N = 1e4 and 1e5, and it works in single precision, so its cutoff decisions can differ from
the float64 ones of the paper's probes. It is not a dependency.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit
from numba.core import cgutils, types
from numba.extending import intrinsic

from solver.jitconf import JIT
from solver.sample_kernels import fold


def wrapped(positions, L):
    """Positions folded into [0, L) (float64): the input itself when it is inside already (a
    simulation's positions are), else ``np.mod`` with ``x == L`` from round-off set to 0 (as
    ``solver.probes._wrapped_positions``). The check costs a tenth of ``np.mod`` at N = 1e6."""
    x = np.asarray(positions, dtype=np.float64)
    if x.size and float(x.min()) >= 0.0 and float(x.max()) < L:
        return x
    x = np.mod(x, L)
    x[x >= L] = 0.0
    return x


@njit(**JIT)
def gather_rows(P, ids, c0, L):
    """``out[ids[i]] = P[i, c0:c0 + 2]`` ((N, 2) float64, particle order), folded ``% L`` when
    ``L > 0``: the bits of ``Simulation.positions`` (``P[:, X:Y+1] % L`` scattered by ``ids``) and of
    ``Simulation.velocities`` (``L = 0``) at a tenth of their cost. A coordinate already in ``(0, L)``
    is its own remainder (``x % L == x`` exactly there); the others (``0``, ``-0``, outside) take
    Python's ``%`` (fmod with the sign of ``L``, as ``np.mod``)."""
    n = P.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        j = ids[i]
        for c in range(2):
            out[j, c] = fold(P[i, c0 + c], L)
    return out


@njit(**JIT)
def gather_rows3(P, ids, c0, c2, L):
    """:func:`gather_rows` for spheres: ``out[ids[i]] = (P[i, c0], P[i, c0 + 1], P[i, c2])`` ((N, 3)
    float64, particle order), folded ``% L`` when ``L > 0``: the bits of the 3D
    ``Simulation.positions`` (``P[:, [X, Y, Z]] % L`` scattered by ``ids``, ``c0 = X, c2 = Z``) and
    ``Simulation.velocities`` (``c0 = VX, c2 = VZ``, ``L = 0``). The folding is :func:`gather_rows`'
    (a coordinate in ``(0, L)`` is its own remainder, the others take Python's ``%``, as
    ``np.mod``)."""
    n = P.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        j = ids[i]
        for c in range(3):
            out[j, c] = fold(P[i, c0 + c] if c < 2 else P[i, c2], L)
    return out


@njit(**JIT)
def cell_list(x, L, side):
    """Counting sort of wrapped positions into ``nc x nc`` cells of side ``L / nc >= side``.

    Returns ``(nc, start, order)``: the particles of cell ``c = cy * nc + cx`` are
    ``order[start[c]:start[c + 1]]`` (increasing index).
    """
    n = x.shape[0]
    nc = max(1, int(L / side))
    if nc > 46340:  # nc^2 must fit the int64 cell index comfortably; a cutoff this small is a bug
        nc = 46340
    w = L / nc
    cell = np.empty(n, dtype=np.int64)
    start = np.zeros(nc * nc + 1, dtype=np.int64)
    for i in range(n):
        cx = int(x[i, 0] / w)
        cy = int(x[i, 1] / w)
        if cx >= nc:
            cx = nc - 1
        if cy >= nc:
            cy = nc - 1
        if cx < 0:
            cx = 0
        if cy < 0:
            cy = 0
        c = cy * nc + cx
        cell[i] = c
        start[c + 1] += 1
    for c in range(nc * nc):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cell[i]
        order[fill[c]] = i
        fill[c] += 1
    return nc, start, order


# half stencil: the own cell and 4 of the 8 neighbours, so every cell pair is visited once
_SX = np.array([0, 1, -1, 0, 1], dtype=np.int64)
_SY = np.array([0, 0, 1, 1, 1], dtype=np.int64)


#: Cells of the pair searches hold about this many particles on average when the cutoff allows (side
#: >= cutoff always): fewer, larger cells cost fewer empty-cell visits than cells of one cutoff.
CELL_OCCUPANCY = 1.0


@njit(**JIT)
def _min_image(d, L, hb):
    """``d - L rint(d / L)`` (the clusters probe's minimum image), computed as that expression; the
    shortcut for ``|d| < L/2``, where ``rint(d / L)`` is 0, gives the same bits."""
    if -hb < d < hb:
        return d
    return d - L * np.rint(d / L)


@njit(**JIT)
def sorted_pairs(x, L, rcut):
    """Pairs within ``rcut`` (distance ``<= rcut``; a superset filter, callers decide with their own
    strict test) in cell order: ``(order, a, b, dx, dy)``, where ``order[a]`` is the particle of
    position a of the cell list (cells of side >= rcut holding about :data:`CELL_OCCUPANCY`
    particles), ``dx, dy`` the minimum-image displacement ``x_q - x_p - L rint((x_q - x_p) / L)``
    from ``p = order[a]`` to ``q = order[b]``. Indices in cell order keep the memory accesses of the
    callers local (a cluster or a crystallite lies in a few neighbouring cells). Needs
    ``rcut < L / 2``.

    The displacement from q to p is exactly ``-(dx, dy)`` (subtraction and rint are odd), so a
    decision on ``dx^2 + dy^2`` does not depend on the orientation of the pair.
    """
    n = x.shape[0]
    side = max(rcut, math.sqrt(CELL_OCCUPANCY * L * L / max(n, 1)))
    nc, start, order = cell_list(x, L, side)
    xs = np.empty(n)
    ys = np.empty(n)
    for a in range(n):
        xs[a] = x[order[a], 0]
        ys[a] = x[order[a], 1]
    cap = max(16, 2 * n)
    while True:
        pa = np.empty(cap, dtype=np.int64)
        pb = np.empty(cap, dtype=np.int64)
        pdx = np.empty(cap)
        pdy = np.empty(cap)
        m = _fill_pairs(xs, ys, nc, start, L, rcut, pa, pb, pdx, pdy)
        if m >= 0:
            return order, pa[:m], pb[:m], pdx[:m], pdy[:m]
        cap *= 4  # more pairs than room: start again with more (dense packings, large cutoffs)


@njit(**JIT)
def _fill_pairs(xs, ys, nc, start, L, rcut, pa, pb, pdx, pdy):
    """The pairs of :func:`sorted_pairs` into the given arrays; their number, or -1 if they do not fit."""
    r2 = rcut * rcut
    hb = 0.5 * L
    cap = pa.shape[0]
    m = 0
    for cy in range(nc):
        for cx in range(nc):
            c = cy * nc + cx
            for s in range(5 if nc >= 3 else 9):
                if nc >= 3:
                    ny = cy + _SY[s]
                    nx = cx + _SX[s]
                    if ny >= nc:
                        ny -= nc
                    if nx >= nc:
                        nx -= nc
                    if nx < 0:
                        nx += nc
                    c2 = ny * nc + nx
                else:  # 1 or 2 cells a side: visit every cell pair (c, c2) with c <= c2 once
                    c2 = s
                    if c2 >= nc * nc or c2 < c:
                        continue
                own = c2 == c
                for a in range(start[c], start[c + 1]):
                    xa = xs[a]
                    ya = ys[a]
                    b0 = a + 1 if own else start[c2]
                    for b in range(b0, start[c2 + 1]):
                        ex = _min_image(xs[b] - xa, L, hb)
                        ey = _min_image(ys[b] - ya, L, hb)
                        if ex * ex + ey * ey <= r2:
                            if m == cap:
                                return -1
                            pa[m] = a
                            pb[m] = b
                            pdx[m] = ex
                            pdy[m] = ey
                            m += 1
    return m


def close_pairs(x, L, rcut):
    """All pairs ``i < j`` (particle indices) within ``rcut``: ``(i, j, dx, dy)``, ``dx, dy`` the
    minimum-image displacement from i to j, ``x_j - x_i - L rint((x_j - x_i) / L)`` (see
    :func:`sorted_pairs`)."""
    order, a, b, dx, dy = sorted_pairs(np.ascontiguousarray(x, dtype=np.float64), float(L), float(rcut))
    p, q = order[a], order[b]
    swap = p > q
    return np.where(swap, q, p), np.where(swap, p, q), np.where(swap, -dx, dx), np.where(swap, -dy, dy)


@njit(**JIT)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@njit(inline="always", **JIT)
def _join(parent, i, j):
    """Union of the trees of i and j; the smaller root stays (so ``parent[i] <= i`` always)."""
    ri = _find(parent, np.int64(i))
    rj = _find(parent, np.int64(j))
    if ri != rj:
        if ri < rj:
            parent[rj] = ri
        else:
            parent[ri] = rj


@njit(**JIT)
def cluster_labels(n, pi, pj, pdx, pdy, diam, poly, S):
    """Connected components of the contact graph, one labelling per cutoff ``S[s]``.

    Pair (i, j) is a bond for cutoff S when ``dx^2 + dy^2 < cut^2`` with
    ``cut = (1 + S) (d_i + d_j)/2`` (``(1 + S) d`` for equal disks; Luding 2002, Sec. 3.3).
    ``pi, pj`` index any numbering of the n disks (particle indices, or the cell-list positions of
    :func:`sorted_pairs`, with ``diam`` in the same numbering; ``diam[0]`` alone is read when not
    ``poly``). Returns ``labels`` ((len(S), n) int64): cluster numbers 0, 1, ... in the order of
    each cluster's smallest index (the labelling of ``scipy.sparse.csgraph.connected_components``).
    """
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
            if pdx[k] * pdx[k] + pdy[k] * pdy[k] < cut * cut:
                _join(parent, i, j)
        nxt = 0
        for i in range(n):
            r = _find(parent, i)
            if r == i:
                labels[s, i] = nxt
                nxt += 1
            else:
                labels[s, i] = labels[s, r]  # the root is the smallest index: labelled already
    return labels


#: Cells of the fused cluster search hold about this many particles (side >= the cutoff always).
CLUSTER_CELL_OCCUPANCY = 0.7


@njit(**JIT)
def _cluster_roots(x, L, diam, poly, f):
    """Union-find over the bonds of cutoff factor ``f = 1 + S`` found in one cell sweep, no pair list.

    The bond test is :func:`cluster_labels`' (``dx^2 + dy^2 < cut^2``, minimum image of
    :func:`_min_image`, ``cut = f (d_i + d_j)/2`` or ``f d``); cells of side ``>= f max(d)`` holding
    about :data:`CLUSTER_CELL_OCCUPANCY` particles, each particle against the later particles of its
    own cell and the next cell of its row, and the three cells of the next row, as contiguous ranges
    of the cell-sorted arrays (every cell pair once). Returns the cluster size of every cluster
    ((n_clusters,) int64, in the order of each cluster's first particle in cell order), or an empty
    array when the box has fewer than 3 cells a side (the caller then uses :func:`sorted_pairs`)."""
    n = x.shape[0]
    dmax = diam[0]
    for i in range(diam.shape[0]):
        dmax = max(dmax, diam[i])
    rcut = f * dmax
    side = max(rcut, math.sqrt(CLUSTER_CELL_OCCUPANCY * L * L / max(n, 1)))
    if int(L / side) < 3:
        return np.empty(0, dtype=np.int64)
    nc, start, order = cell_list(x, L, side)
    xs = np.empty(n)
    ys = np.empty(n)
    ds = np.empty(n if poly else 1)
    for a in range(n):
        xs[a] = x[order[a], 0]
        ys[a] = x[order[a], 1]
        if poly:
            ds[a] = diam[order[a]]
    if not poly:
        ds[0] = diam[0]
    cut0 = f * ds[0]
    cut02 = cut0 * cut0
    parent = np.arange(n)
    rlo = np.empty(4, dtype=np.int64)
    rhi = np.empty(4, dtype=np.int64)
    # the periodic image of each range: for a pair within the cutoff, that of _min_image (the same
    # operation, d + L, d - L or d; any other image is farther than L - 2 w >= w >= the cutoff)
    rsx = np.empty(4)
    rsy = np.empty(4)
    rdy = np.empty(4, dtype=np.int64)
    for cy in range(nc):
        row = cy * nc
        for cx in range(nc):
            c = row + cx
            nr, own_end = _row_ranges(start, cx, cy, nc, 1, L, rlo, rhi, rsx, rsy, rdy)
            for a in range(start[c], start[c + 1]):
                xa = xs[a]
                ya = ys[a]
                for q in range(-1, nr):
                    if q < 0:
                        b0 = a + 1
                        b1 = own_end
                        sx = 0.0
                        sy_ = 0.0
                    else:
                        b0 = rlo[q]
                        b1 = rhi[q]
                        sx = rsx[q]
                        sy_ = rsy[q]
                    for b in range(b0, b1):
                        ex = (xs[b] - xa) + sx
                        ey = (ys[b] - ya) + sy_
                        r2 = ex * ex + ey * ey
                        if poly:
                            cut = f * (0.5 * (ds[a] + ds[b]))
                            bond = r2 < cut * cut
                        else:
                            bond = r2 < cut02
                        if bond:
                            _join(parent, a, b)
    return _root_sizes(parent)


@njit(**JIT)
def _root_sizes(parent):
    """The size of every tree of a union-find forest ((n_trees,) int64, in the order of the roots).

    Needs ``parent[i] <= i`` (the forests of :func:`_find` with the smaller root kept, as every
    union here does): then one pass in index order finds each root from the root of ``parent[i]``,
    found before it, without a search (and leaves every ``parent[i]`` pointing at its root)."""
    n = parent.shape[0]
    size = np.zeros(n, dtype=np.int64)
    for i in range(n):  # parent[i] <= i: the root of parent[i] < i is known already
        r = parent[parent[i]]
        parent[i] = r
        size[r] += 1
    m = 0
    for i in range(n):
        if size[i] > 0:
            m += 1
    out = np.empty(m, dtype=np.int64)
    m = 0
    for i in range(n):
        if size[i] > 0:
            out[m] = size[i]
            m += 1
    return out


def cluster_sizes(x, L, diam, S):
    """Cluster sizes for each cutoff: a list of ``(n_clusters,)`` int64 arrays, in no particular order.

    ``x`` (N, 2) wrapped positions (m), ``diam`` (N,) diameters (m), ``S`` a sequence of cutoffs >= 0.
    One cutoff: one fused cell sweep with union-find (:func:`_cluster_roots`); several cutoffs (or
    a box of fewer than 3 cells a side): one pair search at the largest cutoff
    (:func:`sorted_pairs`) and a labelling per cutoff (:func:`cluster_labels`). Both find the same
    bonds, hence the same clusters.
    """
    S = np.asarray(S, dtype=np.float64).ravel()
    diam = np.ascontiguousarray(diam, dtype=np.float64)
    poly = bool(np.ptp(diam) > 0.0)
    x = np.ascontiguousarray(x, dtype=np.float64)
    if S.size == 1 and x.shape[0] > 0:
        sizes = _cluster_roots(x, float(L), diam if poly else diam[:1], poly, 1.0 + float(S[0]))
        if sizes.size:
            return [sizes]
    rcut = (1.0 + float(S.max())) * float(diam.max())
    order, a, b, dx, dy = sorted_pairs(np.ascontiguousarray(x, dtype=np.float64), float(L), rcut)
    labels = cluster_labels(x.shape[0], a, b, dx, dy, diam[order] if poly else diam[:1], poly, S)
    return [np.bincount(lab) for lab in labels]


#: The cells of the rdf + clusters sweep (:func:`_rdf_sweep`; and of the rdf alone in a box of 2.5 to
#: 3 r_max) are ``edges[-1] / RDF_SPLIT`` wide (at least), searched ``RDF_SPLIT`` cells each way:
#: the cells visited cover ``(2k + 1)^2 / (2 k^2)`` r_max^2 per particle, 4.5 at k = 1, 3.1 at k = 2,
#: against the half disc's 1.57 (fewer distances for nothing; measured in docs/benchmarks.md).
RDF_SPLIT = 2

#: The rdf alone (:func:`pair_counts`) has cells of ``edges[-1] / RDF_ALONE_SPLIT``: its distances
#: are computed eight at a time (:func:`_r2_pack8`), so that fewer and longer row ranges (4.5
#: r_max^2 of area per particle at k = 1 against 3.1 at k = 2) cost less than the distances they
#: add; the bins (the same number at any k) are then most of the sweep (docs/performance-notes.md,
#: session 11).
RDF_ALONE_SPLIT = 1


def _compiles_avx512() -> bool:
    """Whether numba compiles for a CPU with AVX-512: the features numba compiles for and keys its
    cache on (``NUMBA_CPU_FEATURES``, else the host's less any AVX that ``NUMBA_ENABLE_AVX`` turns
    off). There the eight-lane compress store is one instruction; without it LLVM expands it lane by
    lane, and the eight-lane sweep was 1.3x *slower* than the scalar one (AVX2, measured in
    docs/performance-notes.md, session 11)."""
    from numba.core import codegen, config

    features = config.CPU_FEATURES
    if features is None:
        features = codegen.get_host_cpu_features()
    return "+avx512f" in features.split(",")


#: :func:`pair_counts` through the eight-lane sweep (:func:`_rdf_alone_sweep`), else the scalar one.
RDF_EIGHT_LANES = _compiles_avx512()

#: Unsigned zero and one for the indices of the rdf sweep's inner loops: numba indexes an array with a
#: signed integer through a negative-index fix-up (a sign test, a mask and an add per access; the
#: compiler cannot prove the compaction counters non-negative), with an unsigned one directly. The
#: sweep is about 20 % faster (docs/performance-notes.md, session 9); the indices are the same.
U0 = np.uint64(0)
U1 = np.uint64(1)


def pair_counts(x, L, edges):
    """Unordered pairs per separation bin: ``counts[b]`` pairs with ``edges[b] < r <= edges[b+1]``.

    ``edges`` (m, increasing); ``r`` is scipy's periodic distance (a coordinate difference beyond
    ``L/2`` in magnitude is wrapped by ``L``), compared as ``r^2`` against ``edges^2`` like
    ``cKDTree.count_neighbors``. Needs ``edges[-1] < L / 2``.

    Cells of side ``>= edges[-1] / RDF_ALONE_SPLIT``; each particle meets the later particles of its
    own row of cells up to ``RDF_ALONE_SPLIT`` cells on, and the ``2 RDF_ALONE_SPLIT + 1`` cells of
    each of the next ``RDF_ALONE_SPLIT`` rows, as contiguous ranges of the cell-sorted arrays (every
    cell pair once; :func:`_rdf_alone_sweep`, the squared distances eight at a time). Boxes with
    fewer than ``2 RDF_ALONE_SPLIT + 1`` such cells a side take cells of ``edges[-1] / RDF_SPLIT``
    (``2 RDF_SPLIT + 1`` a side), smaller ones the half stencil on cells of side ``edges[-1]``
    (:func:`_pair_counts_stencil`). Without AVX-512 (:data:`RDF_EIGHT_LANES` false) the scalar sweep
    :func:`_pair_counts_rows` on cells of ``edges[-1] / RDF_SPLIT``. The counts are integers: any
    visiting order gives the same ones. (A Python function: it reads :data:`RDF_EIGHT_LANES` at each
    call, where a compiled one would keep in numba's cache the value it was compiled with.)
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    edges = np.ascontiguousarray(edges, dtype=np.float64)
    L = float(L)
    r_max = float(edges[-1])
    if RDF_EIGHT_LANES:
        for k in (RDF_ALONE_SPLIT, RDF_SPLIT):  # a box of 2.5 to 3 r_max: the finer cells
            if int(L / (r_max / k)) >= 2 * k + 1:
                return _rdf_alone_sweep(x, L, edges, k)
    elif int(L / (r_max / RDF_SPLIT)) >= 2 * RDF_SPLIT + 1:
        return _pair_counts_rows(x, L, edges, RDF_SPLIT)
    return _pair_counts_stencil(x, L, edges)


def pair_counts_and_cluster_sizes(x, L, edges, diam, S):
    """:func:`pair_counts` ``(x, L, edges)`` and :func:`cluster_sizes` ``(x, L, diam, [S])[0]`` from one
    sweep (the rdf's, :func:`_rdf_sweep`), or None where that sweep cannot give both: a cluster
    cutoff ``(1 + S) max(d)`` beyond ``edges[-1]``, or a box of fewer than ``2 RDF_SPLIT + 1`` rdf
    cells a side (the caller then calls the two functions). The counts are those of
    :func:`pair_counts` and the clusters those of :func:`cluster_sizes` (the same bonds; the sizes
    in another order, which :func:`cluster_sizes` does not promise either)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    edges = np.ascontiguousarray(edges, dtype=np.float64)
    diam = np.ascontiguousarray(diam, dtype=np.float64)
    if not rdf_sweep_takes_clusters(x.shape[0], L, float(edges[-1]), float(diam.max()), S):
        return None
    poly = bool(np.ptp(diam) > 0.0)
    return _rdf_sweep(x, float(L), edges, RDF_SPLIT, diam if poly else diam[:1], poly, 1.0 + float(S))


def rdf_sweep_takes_clusters(n, L, r_max, d_max, S) -> bool:
    """Whether :func:`pair_counts_and_cluster_sizes` can give both results for ``n`` particles of
    largest diameter ``d_max`` in a box of side ``L``, rdf edges up to ``r_max`` (m) and cutoff ``S``:
    the cluster cutoff within ``r_max`` and the rdf's row ranges (``2 RDF_SPLIT + 1`` cells a side)."""
    k = RDF_SPLIT
    return n > 0 and (1.0 + float(S)) * float(d_max) <= float(r_max) and int(L / (r_max / k)) >= 2 * k + 1


@njit(**JIT)
def _pair_counts_rows(x, L, edges, k):
    """:func:`pair_counts` on cells of side ``>= edges[-1] / k`` with row ranges (needs ``nc >= 2k + 1``)."""
    return _rdf_sweep(x, L, edges, k, np.empty(1), False, 0.0)[0]


#: The rdf sweep's table over r^2 has cells of the smallest spacing of the squared edges (so that a
#: cell holds at most one edge and one comparison corrects the table's guess), at most
#: ``RDF_TABLE_PER_BIN`` cells per bin (a fine grid from r = 0 would be large; the comparisons keep
#: the bins exact with any cell size). Measured in docs/performance-notes.md (session 9).
RDF_TABLE_PER_BIN = 8


@njit(**JIT)
def _r2_slot_table(ext, hi2):
    """``(tab, inv_h, exact)``: ``tab[t]`` is the slot (``ext[s] < r^2 <= ext[s + 1]``) of the smallest
    ``r^2 >= 0`` with ``uint64(r^2 * inv_h) == t`` (computed in floating point, as the sweep computes
    it), for ``t`` up to ``hi2 * inv_h`` (``ext`` the squared edges between -inf and +inf, ``hi2`` the
    last edge squared). ``exact``: every table cell holds at most one edge, so that the slot of any
    ``r^2`` of cell t is ``tab[t]`` or, past that edge, the next (one comparison); else the caller
    corrects by comparisons with ``ext`` until exact."""
    nb = ext.shape[0] - 3
    gap = np.inf
    for b in range(2, nb + 2):
        gap = min(gap, ext[b] - ext[b - 1])
    inv_h = min(1.0 / gap, (RDF_TABLE_PER_BIN * nb + 64) / hi2)
    ntab = int(hi2 * inv_h) + 3
    tab = np.empty(ntab, dtype=np.uint64)
    exact = True
    s = 0
    prev = 0
    for t in range(ntab):
        # the slot of the first r^2 of cell t (the smallest double with r^2 * inv_h >= t) counts the
        # edges below it, the edges e with e * inv_h < t (the product is monotone in e)
        while s < nb + 1 and ext[s + 1] * inv_h < t:
            s += 1
        tab[t] = s
        if t > 0 and s > prev + 1:  # cell t - 1 may hold two edges: not exact with one comparison
            exact = False
        prev = s
    return tab, inv_h, exact


@njit(**JIT)
def _slot_tables(e2):
    """The bins of the rdf sweeps over the squared edges ``e2`` (nb + 1,): ``ext`` (the squared edges
    between -inf and +inf: slot s holds ``ext[s] < r^2 <= ext[s + 1]``, 0 for r <= edges[0], 1 + b for
    bin b, nb + 1 beyond), ``slots`` (zeros), the table over r^2 ``tab, inv_h, exact``
    (:func:`_r2_slot_table`) and ``tedge[t] = ext[tab[t] + 1]``, the edge above each table cell's
    first slot (:func:`_bin_r2`)."""
    nb = e2.shape[0] - 1
    ext = np.empty(nb + 3)
    ext[0] = -np.inf
    ext[1 : nb + 2] = e2
    ext[nb + 2] = np.inf
    slots = np.zeros(nb + 2, dtype=np.int64)
    tab, inv_h, exact = _r2_slot_table(ext, e2[nb])
    tedge = np.empty(tab.shape[0])
    for t in range(tab.shape[0]):
        tedge[t] = ext[tab[t] + U1]
    return ext, slots, tab, tedge, inv_h, exact


@njit(inline="always", **JIT)
def _bin_r2(buf, m, tab, tedge, inv_h, ext, exact, slots):
    """Adds the slots of ``buf[:m]`` (squared distances ``0 <= r^2 <= hi2``) to ``slots`` (slot s holds
    ``ext[s] < r^2 <= ext[s + 1]``): the table's guess ``tab[t]`` (:func:`_r2_slot_table`), one step
    past the edge ``tedge[t] = ext[tab[t] + 1]`` (loaded beside the guess, not after it; the same
    slot as ``ext[tab[t] + 1]`` after it), then, where the table is not ``exact``, the comparisons
    with the squared edges until exact (s >= 1 while ``ext[s] >= r^2``, as ``ext[0] = -inf``: the
    unsigned s never goes below 0)."""
    for j in range(m):
        r2 = buf[j]
        t = np.uint64(r2 * inv_h)
        s = tab[t]
        s += U1 if tedge[t] < r2 else U0  # at most one edge in a table cell: done
        if not exact:
            while ext[s] >= r2:
                s -= U1
            while ext[s + U1] < r2:
                s += U1
        slots[s] += 1


@njit(inline="always", **JIT)
def _row_ranges(start, cx, cy, nc, k, L, rlo, rhi, rsx, rsy, rdy):
    """The row ranges of cell ``(cx, cy)`` for the rdf sweeps (:func:`_rdf_sweep`,
    :func:`_rdf_alone_sweep`): ``[rlo[q], rhi[q])`` of the cell-sorted arrays, image ``(rsx[q],
    rsy[q])`` and row offset ``rdy[q]`` for ``q < nr``: the own row's cells past the own one up to
    ``cx + k`` beyond the box's edge (the own row's first range, from the own cell on, ends at
    ``own_end`` and is the caller's), then rows ``cy + 1 .. cy + k``, cells ``cx - k .. cx + k``, a
    range split where it wraps. Returns ``(nr, own_end)``."""
    row = cy * nc
    nr = 0
    # own row: cells cx .. cx + k (the own cell from a + 1 on: the caller)
    if cx + k < nc:
        own_end = start[row + cx + k + 1]
    else:
        own_end = start[row + nc]
        rlo[nr] = start[row]
        rhi[nr] = start[row + cx + k - nc + 1]
        rsx[nr] = L
        rsy[nr] = 0.0
        rdy[nr] = 0
        nr += 1
    # rows cy + 1 .. cy + k: cells cx - k .. cx + k
    for dy in range(1, k + 1):
        ny = cy + dy
        sy = 0.0
        if ny >= nc:
            ny -= nc
            sy = L
        r0 = ny * nc
        lo = cx - k
        hi = cx + k
        if lo < 0:
            rlo[nr] = start[r0 + lo + nc]
            rhi[nr] = start[r0 + nc]
            rsx[nr] = -L
            rsy[nr] = sy
            rdy[nr] = dy
            nr += 1
            lo = 0
        if hi >= nc:
            rlo[nr] = start[r0]
            rhi[nr] = start[r0 + hi - nc + 1]
            rsx[nr] = L
            rsy[nr] = sy
            rdy[nr] = dy
            nr += 1
            hi = nc - 1
        rlo[nr] = start[r0 + lo]
        rhi[nr] = start[r0 + hi + 1]
        rsx[nr] = 0.0
        rsy[nr] = sy
        rdy[nr] = dy
        nr += 1
    return nr, own_end


@njit(**JIT)
def _rdf_sweep(x, L, edges, k, diam, poly, f):
    """The scalar row-range sweep of the rdf (with ``f = 0``, what :func:`_rdf_alone_sweep` computes
    eight partners at a time: the tests' reference); with ``f > 0`` it also joins the clusters of cutoff
    factor ``f = 1 + S`` (union-find), for :func:`pair_counts_and_cluster_sizes`.

    Returns ``(counts, sizes)``: the pair counts, and the cluster sizes ((n_clusters,) int64, in the
    order of each cluster's first particle in cell order; empty without ``f > 0``). The bond test is
    :func:`_cluster_roots`' (``r^2 < cut^2``, ``cut = f (d_a + d_b)/2`` when ``poly``, else ``f d``,
    ``diam`` (N,) in particle order or ``diam[:1]``) on the squared distances the rdf computes
    (``dx = (x_b - x_a) + s_x`` with the range's image, as there); needs ``f max(d) <= edges[-1]``,
    so that every bond is among the distances the rdf keeps, and every pair is visited once: the
    bonds, hence the clusters, are those of :func:`_cluster_roots`.

    The particles of a cell go two at a time through the same ranges (one load of a partner for two
    distances); the bonds are compacted only in the rows of cells that can hold one; the inner loops
    index with unsigned integers (:data:`U0`); a distance's bin comes from a table over r^2
    (:func:`_r2_slot_table`, no square root), checked against the squared edges (one comparison
    where the table holds one edge per cell at most, the rdf's even grid). The union-find
    keeps the smaller root, so the roots, hence the sizes and their order, do not depend on the
    order of the joins."""
    n = x.shape[0]
    nb = edges.shape[0] - 1
    e2 = edges * edges
    hi2 = e2[nb]
    counts = np.zeros(nb, dtype=np.int64)
    nc, start, order = cell_list(x, L, edges[nb] / k)
    xs = np.empty(n)
    ys = np.empty(n)
    for a in range(n):
        xs[a] = x[order[a], 0]
        ys[a] = x[order[a], 1]
    buf = np.empty(2 * n + 2)
    fuse = f > 0.0
    bbuf = np.empty(n if fuse else 1, dtype=np.int64)
    dbuf = np.empty(n if fuse else 1)
    bbuf2 = np.empty(n if fuse else 1, dtype=np.int64)
    dbuf2 = np.empty(n if fuse else 1)
    parent = np.arange(n if fuse else 0)
    ds = np.empty(n if fuse and poly else 1)
    if fuse and poly:
        dmax = 0.0
        for a in range(n):
            ds[a] = diam[order[a]]
            dmax = max(dmax, ds[a])
        cut0 = f * dmax  # the largest cutoff: a superset of the bonds, each tested with its own
    else:
        ds[0] = diam[0]
        cut0 = f * ds[0]
    cut02 = cut0 * cut0
    ext, slots, tab, tedge, inv_h, exact = _slot_tables(e2)
    # ranges [rlo, rhi) of the cell-sorted arrays met by every particle of a cell (the own row's
    # first range starts after the particle itself and is handled apart)
    rlo = np.empty(2 * k + 2, dtype=np.int64)
    rhi = np.empty(2 * k + 2, dtype=np.int64)
    # the periodic image of each range, (sx, sy) in {-L, 0, L}: for a pair within edges[-1] it is the
    # image of scipy's wrap (|d| > L/2: d -+ L), the same floating-point operation (d + L, d - L or
    # d); every other image is farther than L - (k + 1) w >= k w >= edges[-1] (w the cell side)
    rsx = np.empty(2 * k + 2)
    rsy = np.empty(2 * k + 2)
    rdy = np.empty(2 * k + 2, dtype=np.int64)  # the row offset of each range
    # only the rows up to kb cells on can hold a bond (|floor(u) - floor(v)| <= floor(|u - v|) + 1
    # for the cell coordinates u = y / w, with a margin for the rounding of the division): the
    # other ranges skip the compaction of the bonds (with cells of 2.5 d and a cutoff of 1.1 d, the
    # second row of five cells, 40 % of the distances)
    w = L / nc
    kb = k
    if fuse:
        kb = min(k, int(cut0 / w * (1.0 + 1e-9)) + 1)
    for cy in range(nc):
        row = cy * nc
        for cx in range(nc):
            c = row + cx
            nr, own_end = _row_ranges(start, cx, cy, nc, k, L, rlo, rhi, rsx, rsy, rdy)
            # the particles of the cell two at a time (a, a2 = a + 1): both meet the same partners
            # from a + 2 on (a2 is a's first), so one load of each partner serves two distances and
            # each range's loop runs once for two particles (a last odd one goes alone)
            a = start[c]
            a_end = start[c + 1]
            while a < a_end:
                two = a + 1 < a_end
                a2 = a + 1
                xa = xs[a]
                ya = ys[a]
                m = U0
                mb = U0
                mb2 = U0
                if two:
                    xa2 = xs[a2]
                    ya2 = ys[a2]
                    dx = (xs[a2] - xa) + 0.0  # the pair (a, a2): the own range's image (0, 0)
                    dy = (ys[a2] - ya) + 0.0
                    r2 = dx * dx + dy * dy
                    buf[m] = r2
                    m += U1 if r2 <= hi2 else U0
                    bbuf[mb] = a2
                    dbuf[mb] = r2
                    mb += U1 if (fuse and r2 < cut02) else U0
                    for q in range(-1, nr):
                        if q < 0:
                            b0 = a + 2
                            b1 = own_end
                            sx = sy = 0.0
                        else:
                            b0 = rlo[q]
                            b1 = rhi[q]
                            sx = rsx[q]
                            sy = rsy[q]
                        if b0 >= b1:
                            continue
                        # squared distances first (branch-free, unsigned indices), then the bins
                        if fuse and (q < 0 or rdy[q] <= kb):  # and the partners within the cutoff
                            for b in range(np.uint64(b0), np.uint64(b1)):
                                xb = xs[b]
                                yb = ys[b]
                                dx = (xb - xa) + sx
                                dy = (yb - ya) + sy
                                r2 = dx * dx + dy * dy
                                dx2 = (xb - xa2) + sx
                                dy2 = (yb - ya2) + sy
                                r22 = dx2 * dx2 + dy2 * dy2
                                buf[m] = r2
                                m += U1 if r2 <= hi2 else U0
                                buf[m] = r22
                                m += U1 if r22 <= hi2 else U0
                                bbuf[mb] = b
                                dbuf[mb] = r2
                                mb += U1 if r2 < cut02 else U0
                                bbuf2[mb2] = b
                                dbuf2[mb2] = r22
                                mb2 += U1 if r22 < cut02 else U0
                        else:
                            for b in range(np.uint64(b0), np.uint64(b1)):
                                xb = xs[b]
                                yb = ys[b]
                                dx = (xb - xa) + sx
                                dy = (yb - ya) + sy
                                r2 = dx * dx + dy * dy
                                dx2 = (xb - xa2) + sx
                                dy2 = (yb - ya2) + sy
                                r22 = dx2 * dx2 + dy2 * dy2
                                buf[m] = r2
                                m += U1 if r2 <= hi2 else U0
                                buf[m] = r22
                                m += U1 if r22 <= hi2 else U0
                else:
                    for q in range(-1, nr):
                        if q < 0:
                            b0 = a + 1
                            b1 = own_end
                            sx = sy = 0.0
                        else:
                            b0 = rlo[q]
                            b1 = rhi[q]
                            sx = rsx[q]
                            sy = rsy[q]
                        if fuse and (q < 0 or rdy[q] <= kb):
                            for b in range(np.uint64(b0), np.uint64(b1)):
                                dx = (xs[b] - xa) + sx
                                dy = (ys[b] - ya) + sy
                                r2 = dx * dx + dy * dy
                                buf[m] = r2
                                m += U1 if r2 <= hi2 else U0
                                bbuf[mb] = b
                                dbuf[mb] = r2
                                mb += U1 if r2 < cut02 else U0
                        else:
                            for b in range(np.uint64(b0), np.uint64(b1)):
                                dx = (xs[b] - xa) + sx
                                dy = (ys[b] - ya) + sy
                                r2 = dx * dx + dy * dy
                                buf[m] = r2
                                m += U1 if r2 <= hi2 else U0
                # every distance within edges[-1] gets its slot (NaN fails the compaction's test)
                _bin_r2(buf, m, tab, tedge, inv_h, ext, exact, slots)
                if fuse:  # the bonds of a, then of a2 (the union-find roots do not depend on it)
                    for t in range(2 if two else 1):
                        aa = a if t == 0 else a2
                        nbd = mb if t == 0 else mb2
                        bbt = bbuf if t == 0 else bbuf2
                        dbt = dbuf if t == 0 else dbuf2
                        for j in range(nbd):
                            b = bbt[j]
                            if poly:
                                cut = f * (0.5 * (ds[aa] + ds[b]))
                                bond = dbt[j] < cut * cut
                            else:
                                bond = True
                            if bond:
                                _join(parent, aa, b)
                a += 2 if two else 1
    for b in range(nb):
        counts[b] = slots[b + 1]
    if not fuse:
        return counts, np.empty(0, dtype=np.int64)
    return counts, _root_sizes(parent)


_F64X8 = ir.VectorType(ir.DoubleType(), 8)
_I64X8 = ir.VectorType(ir.IntType(64), 8)
_I1X8 = ir.VectorType(ir.IntType(1), 8)


def _splat8(builder, value, vty):
    """``value`` in the eight lanes of ``vty``."""
    i32 = ir.IntType(32)
    one = builder.insert_element(ir.Constant(vty, ir.Undefined), value, ir.Constant(i32, 0))
    zeros = ir.Constant(ir.VectorType(i32, 8), [0] * 8)
    return builder.shuffle_vector(one, ir.Constant(vty, ir.Undefined), zeros)


def _r2_pack8_codegen(n_disks):
    def codegen(context, builder, signature, args):
        xs, ys, b, nl = args[:4]
        disks = args[4 : 4 + 2 * n_disks]
        sx, sy, hi2, buf, m = args[4 + 2 * n_disks :]
        arg = signature.args
        xsa = context.make_array(arg[0])(context, builder, xs)
        ysa = context.make_array(arg[1])(context, builder, ys)
        bufa = context.make_array(arg[4 + 2 * n_disks + 3])(context, builder, buf)
        vx = builder.load(builder.bitcast(builder.gep(xsa.data, [b]), _F64X8.as_pointer()), align=8)
        vy = builder.load(builder.bitcast(builder.gep(ysa.data, [b]), _F64X8.as_pointer()), align=8)
        lanes = builder.icmp_unsigned("<", ir.Constant(_I64X8, list(range(8))), _splat8(builder, nl, _I64X8))
        vsx = _splat8(builder, sx, _F64X8)
        vsy = _splat8(builder, sy, _F64X8)
        vhi = _splat8(builder, hi2, _F64X8)
        store = cgutils.get_or_insert_function(
            builder.module,
            ir.FunctionType(ir.VoidType(), [_F64X8, ir.DoubleType().as_pointer(), _I1X8]),
            "llvm.masked.compressstore.v8f64",
        )
        i8 = ir.IntType(8)
        popcount = cgutils.get_or_insert_function(builder.module, ir.FunctionType(i8, [i8]), "llvm.ctpop.i8")
        for d in range(n_disks):
            # the scalar sweep's operations lane by lane: dx = (x_b - x_a) + s_x, r^2 = dx dx + dy dy
            dx = builder.fadd(builder.fsub(vx, _splat8(builder, disks[2 * d], _F64X8)), vsx)
            dy = builder.fadd(builder.fsub(vy, _splat8(builder, disks[2 * d + 1], _F64X8)), vsy)
            r2 = builder.fadd(builder.fmul(dx, dx), builder.fmul(dy, dy))
            keep = builder.and_(builder.fcmp_ordered("<=", r2, vhi), lanes)
            builder.call(store, [r2, builder.gep(bufa.data, [m]), keep])
            m = builder.add(m, builder.zext(builder.call(popcount, [builder.bitcast(keep, i8)]), m.type))
        return m

    return codegen


@intrinsic
def _r2_pack8(typingctx, xs, ys, b, nl, xa, ya, sx, sy, hi2, buf, m):
    """The squared distances ``r^2 <= hi2`` from ``(xa, ya)`` to the partners ``b .. b + min(nl, 8) - 1``
    (``dx = (xs[b] - xa) + sx``, ``dy = (ys[b] - ya) + sy``, ``r^2 = dx dx + dy dy``, the operations and
    bits of the scalar loop, eight lanes at a time) packed into ``buf`` from ``m`` on; returns the new
    ``m`` (uint64). Reads ``xs, ys`` up to ``b + 7`` whatever ``nl`` (the arrays carry 8 spare
    entries) and writes only the kept lanes, ``buf[m]`` up to below the new ``m``.
    ``llvm.masked.compressstore``: ``vcompresspd`` with AVX-512, a scalar expansion elsewhere."""
    return types.uint64(xs, ys, b, nl, xa, ya, sx, sy, hi2, buf, m), _r2_pack8_codegen(1)


@intrinsic
def _r2_pack8x2(typingctx, xs, ys, b, nl, xa, ya, xa2, ya2, sx, sy, hi2, buf, m):
    """:func:`_r2_pack8` for two particles against the same partners (one load of each eight)."""
    return types.uint64(xs, ys, b, nl, xa, ya, xa2, ya2, sx, sy, hi2, buf, m), _r2_pack8_codegen(2)


#: The rdf alone bins its squared distances in batches of about this many (:func:`_rdf_alone_sweep`):
#: fewer ends of the bin loop than one batch per pair of particles (0.9x; docs/performance-notes.md,
#: session 11).
RDF_BIN_BATCH = 4096


@njit(**JIT)
def _rdf_alone_sweep(x, L, edges, k):
    """:func:`_pair_counts_rows`: the row ranges, images and bins of :func:`_rdf_sweep` without the
    clusters, the squared distances of each range eight partners at a time (:func:`_r2_pack8x2`,
    :func:`_r2_pack8`: the scalar loop's operations lane by lane, so the same r^2 and the same
    ``r^2 <= edges[-1]^2`` test), the kept ones packed into a buffer that is binned
    (:func:`_bin_r2`, the table over r^2 as there) once it holds ``RDF_BIN_BATCH`` of them. The
    particles of a cell go two at a time through the same ranges."""
    n = x.shape[0]
    nb = edges.shape[0] - 1
    e2 = edges * edges
    hi2 = e2[nb]
    nc, start, order = cell_list(x, L, edges[nb] / k)
    xs = np.zeros(n + 8)  # 8 spare entries: the last eight-lane load of a range may pass n
    ys = np.zeros(n + 8)
    for a in range(n):
        xs[a] = x[order[a], 0]
        ys[a] = x[order[a], 1]
    batch = np.uint64(RDF_BIN_BATCH)
    buf = np.empty(RDF_BIN_BATCH + 2 * n + 16)  # a batch and the distances of one more pair
    m = U0
    ext, slots, tab, tedge, inv_h, exact = _slot_tables(e2)
    rlo = np.empty(2 * k + 2, dtype=np.int64)
    rhi = np.empty(2 * k + 2, dtype=np.int64)
    rsx = np.empty(2 * k + 2)
    rsy = np.empty(2 * k + 2)
    rdy = np.empty(2 * k + 2, dtype=np.int64)
    for cy in range(nc):
        row = cy * nc
        for cx in range(nc):
            c = row + cx
            nr, own_end = _row_ranges(start, cx, cy, nc, k, L, rlo, rhi, rsx, rsy, rdy)
            a = start[c]
            a_end = start[c + 1]
            while a < a_end:
                if m >= batch:
                    _bin_r2(buf, m, tab, tedge, inv_h, ext, exact, slots)
                    m = U0
                two = a + 1 < a_end
                a2 = a + 1
                xa = xs[a]
                ya = ys[a]
                if two:
                    xa2 = xs[a2]
                    ya2 = ys[a2]
                    dx = (xa2 - xa) + 0.0  # the pair (a, a2): the own range's image (0, 0)
                    dy = (ya2 - ya) + 0.0
                    r2 = dx * dx + dy * dy
                    buf[m] = r2
                    m += U1 if r2 <= hi2 else U0
                for q in range(-1, nr):
                    if q < 0:
                        b0 = a + 2 if two else a + 1
                        b1 = own_end
                        sx = sy = 0.0
                    else:
                        b0 = rlo[q]
                        b1 = rhi[q]
                        sx = rsx[q]
                        sy = rsy[q]
                    b = np.uint64(b0)
                    bend = np.uint64(b1) if b1 > b0 else b
                    if two:
                        while b < bend:
                            m = _r2_pack8x2(xs, ys, b, bend - b, xa, ya, xa2, ya2, sx, sy, hi2, buf, m)
                            b += np.uint64(8)
                    else:
                        while b < bend:
                            m = _r2_pack8(xs, ys, b, bend - b, xa, ya, sx, sy, hi2, buf, m)
                            b += np.uint64(8)
                a += 2 if two else 1
    _bin_r2(buf, m, tab, tedge, inv_h, ext, exact, slots)
    counts = np.zeros(nb, dtype=np.int64)
    for b in range(nb):
        counts[b] = slots[b + 1]
    return counts


@njit(**JIT)
def _pair_counts_stencil(x, L, edges):
    """:func:`pair_counts` with the half stencil on cells of side ``>= edges[-1]`` (any box)."""
    n = x.shape[0]
    nb = edges.shape[0] - 1
    e2 = edges * edges
    lo2 = e2[0]
    hi2 = e2[nb]
    e0 = edges[0]
    inv_dr = nb / (edges[nb] - edges[0])  # first guess of the bin (exact for equal widths)
    hb = 0.5 * L
    counts = np.zeros(nb, dtype=np.int64)
    nc, start, order = cell_list(x, L, edges[nb])
    # sorted copies: the inner loops read contiguous memory
    xs = np.empty(n)
    ys = np.empty(n)
    for a in range(n):
        xs[a] = x[order[a], 0]
        ys[a] = x[order[a], 1]
    buf = np.empty(n)
    for cy in range(nc):
        for cx in range(nc):
            c = cy * nc + cx
            for s in range(5 if nc >= 3 else 9):
                if nc >= 3:
                    ny = cy + _SY[s]
                    nx = cx + _SX[s]
                    if ny >= nc:
                        ny -= nc
                    if nx >= nc:
                        nx -= nc
                    if nx < 0:
                        nx += nc
                    c2 = ny * nc + nx
                else:  # 1 or 2 cells a side: every cell pair (c, c2) with c <= c2 once
                    c2 = s
                    if c2 >= nc * nc or c2 < c:
                        continue
                end = start[c2 + 1]
                for a in range(start[c], start[c + 1]):
                    xa = xs[a]
                    ya = ys[a]
                    b0 = a + 1 if c2 == c else start[c2]
                    m = end - b0
                    # squared distances first (a branch-free loop), then the bins
                    for k in range(m):
                        dx = xs[b0 + k] - xa
                        dy = ys[b0 + k] - ya
                        dx = dx + L if dx < -hb else (dx - L if dx > hb else dx)
                        dy = dy + L if dy < -hb else (dy - L if dy > hb else dy)
                        buf[k] = dx * dx + dy * dy
                    for k in range(m):
                        r2 = buf[k]
                        if r2 > lo2 and r2 <= hi2:
                            b = int((math.sqrt(r2) - e0) * inv_dr)
                            if b > nb - 1:
                                b = nb - 1
                            elif b < 0:
                                b = 0
                            while e2[b] >= r2:  # exact: r^2 against the squared edges only
                                b -= 1
                            while e2[b + 1] < r2:
                                b += 1
                            counts[b] += 1
    return counts


@njit(inline="always", **JIT)
def _z6(dx, dy, q2):
    """``(Re, Im)`` of exp(6 i theta) for the bond (dx, dy) with ``q2 = dx^2 + dy^2``, without
    trigonometric functions: ((dx + i dy) / r)^6 = z^6 / r^6 with z^2 = p + i w and z^4 = u + i e.
    One definition for :func:`bond_order` and the sweeps, so every one gets the same bits."""
    p = dx * dx - dy * dy
    w = 2.0 * dx * dy
    u = p * p - w * w
    e = 2.0 * p * w
    r6 = q2 * q2 * q2
    return (u * p - e * w) / r6, (u * w + e * p) / r6


@njit(**JIT)
def bond_order(order, pa, pb, pdx, pdy, rcut):
    """psi6 of every particle over its neighbours within ``rcut`` (distance ``<= rcut``), from the
    pairs of :func:`sorted_pairs` (``order, pa, pb, pdx, pdy``).

    ``psi6_j = (1/n_j) sum_k exp(6 i theta_jk)`` (Nelson & Halperin, Phys. Rev. B 19 (1979) 2457;
    Bernard & Krauth, Phys. Rev. Lett. 107 (2011) 155704, Eq. (1)), ``theta_jk`` the angle of the
    bond j -> k. Returns ``(re, im, nnb)`` per particle (particle order): real and imaginary parts
    ((n,) float64, 0 where there is no neighbour) and the neighbour count ((n,) int64).
    """
    n = order.shape[0]
    sre = np.zeros(n)
    sim = np.zeros(n)
    snb = np.zeros(n, dtype=np.int64)
    r2c = rcut * rcut
    for k in range(pa.shape[0]):
        dx = pdx[k]
        dy = pdy[k]
        r2 = dx * dx + dy * dy
        if r2 > r2c or r2 == 0.0:
            continue
        c6, s6 = _z6(dx, dy, r2)  # exp(6 i theta) = ((dx + i dy)/r)^6, without trigonometric functions
        i = pa[k]
        j = pb[k]
        # the bond j -> i is the opposite direction: exp(6 i (theta + pi)) = exp(6 i theta)
        sre[i] += c6
        sim[i] += s6
        sre[j] += c6
        sim[j] += s6
        snb[i] += 1
        snb[j] += 1
    re = np.zeros(n)
    im = np.zeros(n)
    nnb = np.zeros(n, dtype=np.int64)
    for a in range(n):
        p = order[a]
        nnb[p] = snb[a]
        if snb[a] > 0:
            re[p] = sre[a] / snb[a]
            im[p] = sim[a] / snb[a]
    return re, im, nnb


@njit(**JIT)
def box_sums(x, v, m, b, nb):
    """Per-box count, mass, momentum (x, y) and kinetic energy of the ``flow`` probe.

    Box ``(iy, ix)`` with ``ix = min(int(x / b), nb - 1)`` (the same for y); returns five ``(nb, nb)``
    arrays indexed ``[iy, ix]``: count (int64), sum m, sum m v_x, sum m v_y, sum ``(m / 2) (v_x^2 +
    v_y^2)`` (float64). Each sum adds the particles in index order with the terms computed as
    ``numpy.bincount(c, weights=...)`` computes them (``m * v_x``, ``0.5 * m * (v_x**2 + v_y**2)``), so
    the bits are those of the bincounts it replaces. The box coordinates of all particles first, in a
    loop over the flat coordinates (the divisions pipelined, not waiting for the sums), then the sums
    (0.7x the time of one loop doing both, N = 1e4)."""
    n = x.shape[0]
    xf = np.ascontiguousarray(x).reshape(2 * n)
    q = np.empty(2 * n, dtype=np.int64)
    top = nb - 1
    for j in range(2 * n):
        q[j] = min(int(xf[j] / b), top)
    cnt = np.zeros(nb * nb, dtype=np.int64)
    mass = np.zeros(nb * nb)
    jx = np.zeros(nb * nb)
    jy = np.zeros(nb * nb)
    ke = np.zeros(nb * nb)
    for i in range(n):
        k = q[2 * i + 1] * nb + q[2 * i]
        mi = m[i]
        vx = v[i, 0]
        vy = v[i, 1]
        cnt[k] += 1
        mass[k] += mi
        jx[k] += mi * vx
        jy[k] += mi * vy
        ke[k] += (0.5 * mi) * (vx * vx + vy * vy)
    s = (nb, nb)
    return cnt.reshape(s), mass.reshape(s), jx.reshape(s), jy.reshape(s), ke.reshape(s)


@njit(**JIT)
def bond_order_sweep(x, L, rcut):
    """:func:`bond_order` of :func:`sorted_pairs` ``(x, L, rcut)`` in one pass, without the pair list.

    The cells of :func:`sorted_pairs`; each disk meets the later disks of its own cell and the next
    cell of its row, then the three cells of the next row, as contiguous ranges of the cell-sorted
    arrays in the order of the half stencil (own cell, (1, 0), (-1, 1), (0, 1), (1, 1); a wrapped
    cell in its place). A sum ``psi6(j)`` only receives the bonds of disk j, and these come in the
    order of the pair list (the disks of a cell one after the other, each with its later partners in
    stencil order; a disk of another cell once per disk of this one): every sum sees the same terms
    in the same order as in :func:`bond_order`, the same bits (also with the disks of a cell taken two
    at a time, one load of a partner for two distances). Each range carries its periodic image
    ``(sx, sy)`` in ``{-L, 0, L}``: for a pair within ``rcut`` it is the image of :func:`_min_image`
    (the same operation, ``d + L``, ``d - L`` or ``d``; any other image is farther than
    ``L - 2 w >= w >= rcut``). Boxes of fewer than 3 cells a side: :func:`_bond_order_stencil_sweep`.
    Returns ``(re, im, nnb)`` as :func:`bond_order`. (The sweep is :func:`_psi6_sweep`, which can
    also join the clusters: :func:`psi6_and_cluster_sizes`.)"""
    re, im, nnb, _ = _psi6_sweep(x, L, rcut, np.empty(1), False, 0.0)
    return re, im, nnb


def psi6_sweep_takes_clusters(n, L, rcut, d_max, S) -> bool:
    """Whether :func:`psi6_and_cluster_sizes` can give the clusters of cutoff ``S`` besides psi6 for
    ``n`` disks of largest diameter ``d_max`` in a box of side ``L`` and the psi6 cutoff ``rcut``
    (m): the cluster cutoff ``(1 + S) d_max`` within ``rcut`` (every bond is then a pair the psi6
    sweep meets), and the row ranges of :func:`bond_order_sweep` (3 cells a side at least)."""
    side = max(float(rcut), math.sqrt(CELL_OCCUPANCY * L * L / max(n, 1)))
    return n > 0 and (1.0 + float(S)) * float(d_max) <= float(rcut) and int(L / side) >= 3


def psi6_and_cluster_sizes(x, L, rcut, diam, S):
    """:func:`bond_order_sweep` ``(x, L, rcut)`` and :func:`cluster_sizes` ``(x, L, diam, [S])[0]`` from
    one sweep (:func:`_psi6_sweep`): ``(re, im, nnb, sizes)``, or None where that sweep cannot give
    both (:func:`psi6_sweep_takes_clusters`; the caller then calls the two functions). psi6 has the
    bits of :func:`bond_order_sweep` (the same sums in the same order), the clusters are those of
    :func:`cluster_sizes` (the same bonds; the sizes in another order, which :func:`cluster_sizes`
    does not promise either)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    diam = np.ascontiguousarray(diam, dtype=np.float64)
    if not psi6_sweep_takes_clusters(x.shape[0], L, rcut, float(diam.max()), S):
        return None
    poly = bool(np.ptp(diam) > 0.0)
    return _psi6_sweep(x, float(L), float(rcut), diam if poly else diam[:1], poly, 1.0 + float(S))


@njit(**JIT)
def _psi6_sweep(x, L, rcut, diam, poly, f):
    """The sweep of :func:`bond_order_sweep`; with ``f > 0`` it also joins the clusters of cutoff
    factor ``f = 1 + S`` (union-find), for :func:`psi6_and_cluster_sizes`.

    Returns ``(re, im, nnb, sizes)``: psi6 as :func:`bond_order_sweep` (the same operations in the
    same order, whatever ``f``), and the cluster sizes ((n_clusters,) int64, in the order of each
    cluster's first disk in cell order; empty without ``f > 0`` or in a box of fewer than 3 cells a
    side). The bond test is :func:`_cluster_roots`' (``r^2 < cut^2``, ``cut = f (d_a + d_b)/2`` when
    ``poly``, else ``f d``, ``diam`` (N,) in particle order or ``diam[:1]``) on the squared distance
    psi6 computes (the same difference plus the same range image, which for a pair within ``rcut``
    is the minimum image); needs ``f max(d) <= rcut``, so that every bond is among the pairs the
    sweep meets (``r^2 <= rcut^2``), and every pair is met once: the bonds, hence the clusters, are
    those of :func:`_cluster_roots` (coincident disks, ``r^2 = 0``, are bonded there and here,
    though psi6 skips them)."""
    n = x.shape[0]
    side = max(rcut, math.sqrt(CELL_OCCUPANCY * L * L / max(n, 1)))
    if int(L / side) < 3:
        re, im, nnb = _bond_order_stencil_sweep(x, L, rcut)
        return re, im, nnb, np.empty(0, dtype=np.int64)
    nc, start, order = cell_list(x, L, side)
    xs = np.empty(n)
    ys = np.empty(n)
    for a in range(n):
        xs[a] = x[order[a], 0]
        ys[a] = x[order[a], 1]
    r2 = rcut * rcut
    fuse = f > 0.0
    parent = np.arange(n if fuse else 0)
    ds = np.empty(n if fuse and poly else 1)
    if fuse and poly:
        for a in range(n):
            ds[a] = diam[order[a]]
    else:
        ds[0] = diam[0]
    cut0 = f * ds[0]
    cut02 = cut0 * cut0
    sre = np.zeros(n)
    sim = np.zeros(n)
    snb = np.zeros(n, dtype=np.int64)
    rlo = np.empty(3, dtype=np.int64)
    rhi = np.empty(3, dtype=np.int64)
    rsx = np.empty(3)
    for cy in range(nc):
        row = cy * nc
        ny = cy + 1
        sy = 0.0
        if ny >= nc:
            ny = 0
            sy = L
        r0 = ny * nc
        for cx in range(nc):
            c = row + cx
            if start[c] == start[c + 1]:
                continue
            nr = 0
            if cx + 1 < nc:
                own_end = start[c + 2]
            else:  # the next cell of the row is cell 0
                own_end = start[c + 1]
                rlo[nr] = start[row]
                rhi[nr] = start[row + 1]
                rsx[nr] = L
                nr += 1
            own_ranges = nr  # ranges of the own row (image (sx, 0)); the next row's come after
            if cx == 0:  # cells nc - 1, then 0, 1
                rlo[nr] = start[r0 + nc - 1]
                rhi[nr] = start[r0 + nc]
                rsx[nr] = -L
                nr += 1
                rlo[nr] = start[r0]
                rhi[nr] = start[r0 + 2]
                rsx[nr] = 0.0
                nr += 1
            elif cx == nc - 1:  # cells nc - 2, nc - 1, then 0
                rlo[nr] = start[r0 + nc - 2]
                rhi[nr] = start[r0 + nc]
                rsx[nr] = 0.0
                nr += 1
                rlo[nr] = start[r0]
                rhi[nr] = start[r0 + 1]
                rsx[nr] = L
                nr += 1
            else:
                rlo[nr] = start[r0 + cx - 1]
                rhi[nr] = start[r0 + cx + 2]
                rsx[nr] = 0.0
                nr += 1
            # the disks of the cell two at a time (a, a2 = a + 1), a last odd one alone: both meet
            # the partners from a + 2 on in the same ranges (a2 is a's first partner). Every sum
            # still receives its terms in the order of the pair list: a's from (a, a2) on, a2's
            # from (a, a2) then its own partners in order, a partner b's from a before a2
            a = start[c]
            a_end = start[c + 1]
            while a < a_end:
                xa = xs[a]
                ya = ys[a]
                if a + 1 < a_end:
                    a2 = a + 1
                    xa2 = xs[a2]
                    ya2 = ys[a2]
                    dx = (xs[a2] - xa) + 0.0
                    dy = (ys[a2] - ya) + 0.0
                    q2 = dx * dx + dy * dy
                    if q2 <= r2:
                        if q2 != 0.0:
                            c6, s6 = _z6(dx, dy, q2)
                            sre[a] += c6
                            sim[a] += s6
                            sre[a2] += c6
                            sim[a2] += s6
                            snb[a] += 1
                            snb[a2] += 1
                        if fuse:
                            if poly:
                                cc = f * (0.5 * (ds[a] + ds[a2]))
                                bond = q2 < cc * cc
                            else:
                                bond = q2 < cut02
                            if bond:
                                _join(parent, a, a2)
                    for q in range(-1, nr):
                        if q < 0:
                            b0 = a + 2
                            b1 = own_end
                            ex = 0.0
                            ey = 0.0
                        else:
                            b0 = rlo[q]
                            b1 = rhi[q]
                            ex = rsx[q]
                            ey = 0.0 if q < own_ranges else sy
                        for b in range(np.uint64(b0), np.uint64(b1)):
                            xb = xs[b]
                            yb = ys[b]
                            dx = (xb - xa) + ex
                            dy = (yb - ya) + ey
                            q2 = dx * dx + dy * dy
                            if q2 <= r2:
                                if q2 != 0.0:
                                    c6, s6 = _z6(dx, dy, q2)
                                    sre[a] += c6
                                    sim[a] += s6
                                    sre[b] += c6
                                    sim[b] += s6
                                    snb[a] += 1
                                    snb[b] += 1
                                if fuse:
                                    if poly:
                                        cc = f * (0.5 * (ds[a] + ds[b]))
                                        bond = q2 < cc * cc
                                    else:
                                        bond = q2 < cut02
                                    if bond:
                                        _join(parent, a, b)
                            dx = (xb - xa2) + ex
                            dy = (yb - ya2) + ey
                            q2 = dx * dx + dy * dy
                            if q2 <= r2:
                                if q2 != 0.0:
                                    c6, s6 = _z6(dx, dy, q2)
                                    sre[a2] += c6
                                    sim[a2] += s6
                                    sre[b] += c6
                                    sim[b] += s6
                                    snb[a2] += 1
                                    snb[b] += 1
                                if fuse:
                                    if poly:
                                        cc = f * (0.5 * (ds[a2] + ds[b]))
                                        bond = q2 < cc * cc
                                    else:
                                        bond = q2 < cut02
                                    if bond:
                                        _join(parent, a2, b)
                    a += 2
                    continue
                for q in range(-1, nr):
                    if q < 0:
                        b0 = a + 1
                        b1 = own_end
                        ex = 0.0
                        ey = 0.0
                    else:
                        b0 = rlo[q]
                        b1 = rhi[q]
                        ex = rsx[q]
                        ey = 0.0 if q < own_ranges else sy
                    for b in range(np.uint64(b0), np.uint64(b1)):
                        dx = (xs[b] - xa) + ex
                        dy = (ys[b] - ya) + ey
                        q2 = dx * dx + dy * dy
                        if q2 <= r2:
                            if q2 != 0.0:
                                c6, s6 = _z6(dx, dy, q2)
                                sre[a] += c6
                                sim[a] += s6
                                sre[b] += c6
                                sim[b] += s6
                                snb[a] += 1
                                snb[b] += 1
                            if fuse:
                                if poly:
                                    cc = f * (0.5 * (ds[a] + ds[b]))
                                    bond = q2 < cc * cc
                                else:
                                    bond = q2 < cut02
                                if bond:
                                    _join(parent, a, b)
                a += 1
    re = np.zeros(n)
    im = np.zeros(n)
    nnb = np.zeros(n, dtype=np.int64)
    for a in range(n):
        p = order[a]
        nnb[p] = snb[a]
        if snb[a] > 0:
            re[p] = sre[a] / snb[a]
            im[p] = sim[a] / snb[a]
    if fuse:
        return re, im, nnb, _root_sizes(parent)
    return re, im, nnb, np.empty(0, dtype=np.int64)


@njit(**JIT)
def _bond_order_stencil_sweep(x, L, rcut):
    """:func:`bond_order_sweep` by the half stencil of :func:`_fill_pairs` (any box).

    The sweep of :func:`_fill_pairs` (the same cells, the same order of cells, stencil cells and
    particles) adds each bond to the sums of its two disks where the pair list would have listed
    it, so every sum sees the same terms in the same order as in :func:`bond_order`: the same bits.
    Returns ``(re, im, nnb)`` as :func:`bond_order`."""
    n = x.shape[0]
    side = max(rcut, math.sqrt(CELL_OCCUPANCY * L * L / max(n, 1)))
    nc, start, order = cell_list(x, L, side)
    xs = np.empty(n)
    ys = np.empty(n)
    for a in range(n):
        xs[a] = x[order[a], 0]
        ys[a] = x[order[a], 1]
    r2 = rcut * rcut
    hb = 0.5 * L
    sre = np.zeros(n)
    sim = np.zeros(n)
    snb = np.zeros(n, dtype=np.int64)
    for cy in range(nc):
        for cx in range(nc):
            c = cy * nc + cx
            if start[c] == start[c + 1]:
                continue
            for s in range(5 if nc >= 3 else 9):
                if nc >= 3:
                    ny = cy + _SY[s]
                    nx = cx + _SX[s]
                    if ny >= nc:
                        ny -= nc
                    if nx >= nc:
                        nx -= nc
                    if nx < 0:
                        nx += nc
                    c2 = ny * nc + nx
                else:  # 1 or 2 cells a side: every cell pair (c, c2) with c <= c2 once
                    c2 = s
                    if c2 >= nc * nc or c2 < c:
                        continue
                own = c2 == c
                for a in range(start[c], start[c + 1]):
                    xa = xs[a]
                    ya = ys[a]
                    b0 = a + 1 if own else start[c2]
                    for b in range(b0, start[c2 + 1]):
                        dx = _min_image(xs[b] - xa, L, hb)
                        dy = _min_image(ys[b] - ya, L, hb)
                        q2 = dx * dx + dy * dy
                        if q2 <= r2 and q2 != 0.0:
                            c6, s6 = _z6(dx, dy, q2)
                            sre[a] += c6
                            sim[a] += s6
                            sre[b] += c6
                            sim[b] += s6
                            snb[a] += 1
                            snb[b] += 1
    re = np.zeros(n)
    im = np.zeros(n)
    nnb = np.zeros(n, dtype=np.int64)
    for a in range(n):
        p = order[a]
        nnb[p] = snb[a]
        if snb[a] > 0:
            re[p] = sre[a] / snb[a]
            im[p] = sim[a] / snb[a]
    return re, im, nnb


# ---- the scipy implementations these kernels replace (reference for tests and benchmarks) ----------
def ckdtree_cluster_sizes(x, L, diam, S):
    """Cluster sizes by ``cKDTree.query_pairs`` + ``connected_components`` (the former ClusterProbe code)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    d = np.asarray(diam, dtype=np.float64)
    poly = bool(np.ptp(d) > 0.0)
    n = x.shape[0]
    pairs = cKDTree(x, boxsize=L).query_pairs((1.0 + S) * float(d.max()), output_type="ndarray")
    if pairs.size:
        i, j = pairs[:, 0], pairs[:, 1]
        dx = x[j] - x[i]
        dx -= L * np.round(dx / L)
        dist2 = np.einsum("ij,ij->i", dx, dx)
        cut = (1.0 + S) * (0.5 * (d[i] + d[j]) if poly else d[0])
        keep = dist2 < cut * cut
        i, j = i[keep], j[keep]
    else:
        i = j = np.empty(0, dtype=np.intp)
    graph = coo_matrix((np.ones(i.size, dtype=np.int8), (i, j)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return np.bincount(labels)


def ckdtree_pair_counts(x, L, edges):
    """Unordered pair counts per bin by ``cKDTree.count_neighbors`` (the former rdf probe code)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(x, boxsize=L)
    counts = tree.count_neighbors(tree, edges, cumulative=False)
    return np.asarray(counts[1:], dtype=np.int64) // 2
