/*
 * coolgas's 3D event loop transcribed line by line into C: a yardstick for the numba engine.
 *
 * It answers one question: is the 3D engine's speed limited by numba's code generation or by the
 * algorithm? It is the elastic cell loop of solver/engine.py, make_advance(dimension=3) without the
 * TC model, collapse detection, virial, last-collision times, lookahead and ranks, with the same
 * kernels in the same floating-point order: predict3 (two-pass walk, contact3 without branches,
 * _face_time / _earlier_face), tree_update (_min8), move_to3, collide3, cross3, cell_insert,
 * cell_remove. Built with -ffp-contract=off (no fused multiply-add: numba does not contract either),
 * it runs the same trajectory bit for bit, which benchmarks/bench_c_transcription.py checks after
 * every round before it reports a speed. Keep it in step with those kernels, or the check fails.
 *
 * Usage: loop3 STATE_IN STATE_OUT EVENTS
 *   STATE_IN: int64 n, nc, n_cells, n_tk, n_ti, n_off; float64 w, L; then P (n x 10 float64),
 *   Q (n x 2 float64), I (n x 8 int32), head (n_cells int32), tk (n_tk float64), ti (n_ti int32),
 *   off (n_off int64), each C-contiguous. STATE_OUT: P, Q, I, tk, ti after EVENTS events.
 *   Prints one line "events E collisions C crossings X stale S cpu_s T rate_Mps R"
 *   (process CPU time of the loop alone, without the file input and output).
 *
 * Compiled with -DSECOND_CANDIDATE it is instead a variant that is NOT the engine's algorithm (and
 * not bit for bit): each sphere also keeps its second-earliest contact from its last scan
 * (predict3_second), and a stale candidate (its partner has collided since) is replaced by that
 * second one when the second's partner has not collided either, at its pop (no rescan) or at a
 * crossing (a scan of the 9 new cells instead of all 27). After a partial scan that began without a
 * valid second, a second is kept only if it is the old first pushed down (the contacts behind the
 * old second were never stored). This is the "fewer full predictions" lever of
 * docs/performance-notes.md; its line adds "promoted P partial_after_stale S2".
 *
 * Compiled with -DHALF_CELLS it is another design, also not bit for bit: cells of at least half the
 * largest diameter (so the 125 cells within two of a sphere's hold every possible partner), an
 * occupancy bit per cell, one 64-bit word per 64 cells of a row, and a walk that visits only the
 * occupied cells of each of the 25 rows (predict3_half): about 7.5 candidates per prediction instead
 * of 13, for twice the crossings. At the start it moves every sphere to the time of the next event,
 * re-cells them, predicts all and rebuilds the event tree; its line adds "cells_per_side M".
 */
#if defined(SECOND_CANDIDATE) && defined(HALF_CELLS)
#error "loop3.c: one variant at a time (SECOND_CANDIDATE or HALF_CELLS)"
#endif
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

/* columns: P (float64, 10 per sphere), Q (float64, 2), I (int32, 8); as in solver/engine.py */
enum { X = 0, Y, VX, VY, TL, RAD, IMASS, TLAST, Z, VZ, NCOL3 };
enum { CT = 0, XT, NQ };
enum { CP = 0, CPC, XK, CELL, NXT, PRV, SPARE, CC, NI };
enum { CROSS_XP = -1, CROSS_XM = -2, CROSS_YP = -3, CROSS_YM = -4, NO_EVENT = -5, CROSS_ZP = -6, CROSS_ZM = -7 };
enum { FULL = 0 };
#define TREE_SHIFT 3

typedef int32_t idx;
static double *P, *Q, *tk;
static idx *I, *head, *ti;
static int64_t *off;
static int64_t n, nc, noff;
static double w, L;
static double dissipated;
#ifdef HALF_CELLS
#define STENCIL 125
static uint64_t *occ;  /* occupancy: row r = cz nc + cy, word cx / 64, bit cx % 64 */
static int64_t words;  /* words per row, one of them padding */
#else
#define STENCIL 27
#endif
static idx sk[STENCIL];
static double ss[STENCIL][3];
#ifdef SECOND_CANDIDATE
static double *Q2;                   /* second-earliest contact time of each sphere */
static idx *I2;                      /* its partner and the partner's collision count then */
static int64_t n_promoted, n_partial2;
#endif

/* _pick and _min8: the first smallest of 8 keys, by selects */
static inline void pick(double vl, int il, double vr, int ir, double *v, int *ix) {
    int right = vr < vl;
    *v = right ? vr : vl;
    *ix = right ? ir : il;
}

static inline void min8(const double *t, double *km, int *c) {
    double a, b, e, g;
    int ia, ib, ie, ig;
    pick(t[0], 0, t[1], 1, &a, &ia);
    pick(t[2], 2, t[3], 3, &b, &ib);
    pick(t[4], 4, t[5], 5, &e, &ie);
    pick(t[6], 6, t[7], 7, &g, &ig);
    pick(a, ia, b, ib, &a, &ia);
    pick(e, ie, g, ig, &e, &ie);
    pick(a, ia, e, ie, km, c);
}

/* tree_update without ranks: set leaf i, replay its path until a node does not change */
static inline void tree_update(uint64_t i, double key) {
    tk[i] = key;
    uint64_t o1 = (uint64_t)off[1], p = i;
    for (int64_t lev = 1; lev < noff - 1; lev++) {
        p >>= TREE_SHIFT;
        uint64_t b = (uint64_t)off[lev - 1] + (p << TREE_SHIFT);
        double km;
        int c;
        min8(tk + b, &km, &c);
        idx wi = lev == 1 ? (idx)(b + c) : ti[b + c - o1];
        uint64_t node = (uint64_t)off[lev] + p;
        if (tk[node] == km && ti[node - o1] == wi) return;
        tk[node] = km;
        ti[node - o1] = wi;
    }
}

/* _face_time and _earlier_face */
static inline double face_time(int64_t c, double x, double v) {
    int64_t f = v > 0.0 ? c + 1 : c;
    double s = ((double)f * w - x) / v;
    return v != 0.0 ? s : INFINITY;
}

static inline void earlier_face(double *tx, int *kx, int64_t c, double x, double v, int kp, int km) {
    double s = face_time(c, x, v);
    int sooner = s < *tx;
    *kx = sooner ? (v > 0.0 ? kp : km) : *kx;
    *tx = sooner ? s : *tx;
}

/* A sphere as a prediction sees it: its position at the prediction's time t and its velocity */
typedef struct {
    double x, y, z, vx, vy, vz, r;
    int64_t cx, cy, cz;
} probe;

/* The first part of every prediction: sphere i at time t, its cell and its next face crossing */
static inline probe predict_start(int64_t i, double t) {
    double *Pi = P + i * NCOL3;
    idx *Ii = I + i * NI;
    int64_t c = Ii[CELL];
    probe s;
    s.cx = c % nc;
    s.cy = (c / nc) % nc;
    s.cz = c / (nc * nc);
    double dtl = t - Pi[TL];
    s.x = Pi[X] + Pi[VX] * dtl;
    s.y = Pi[Y] + Pi[VY] * dtl;
    s.z = Pi[Z] + Pi[VZ] * dtl;
    s.vx = Pi[VX];
    s.vy = Pi[VY];
    s.vz = Pi[VZ];
    s.r = Pi[RAD];
    double tx = face_time(s.cx, s.x, s.vx);
    int kx = s.vx > 0.0 ? CROSS_XP : (s.vx < 0.0 ? CROSS_XM : NO_EVENT);
    earlier_face(&tx, &kx, s.cy, s.y, s.vy, CROSS_YP, CROSS_YM);
    earlier_face(&tx, &kx, s.cz, s.z, s.vz, CROSS_ZP, CROSS_ZM);
    tx = tx < 0.0 ? 0.0 : tx;
    Q[i * NQ + XT] = t + tx;
    Ii[XK] = kx;
    return s;
}

/* After a crossing through face `kind`: only the layer of cells that became neighbours */
static inline void narrow_to_new_layer(int kind, int64_t *x0, int64_t *x1, int64_t *y0, int64_t *y1,
                                       int64_t *z0, int64_t *z1) {
    switch (kind) {
    case CROSS_XP: *x0 = *x1; break;
    case CROSS_XM: *x1 = *x0; break;
    case CROSS_YP: *y0 = *y1; break;
    case CROSS_YM: *y1 = *y0; break;
    case CROSS_ZP: *z0 = *z1; break;
    default: *z1 = *z0;
    }
}

/* contact3: the branch-free pair test; (dx, dy, dz) partner minus sphere, (dvx, dvy, dvz) the same */
static inline int contact3(double dx, double dy, double dz, double dvx, double dvy, double dvz, double sig,
                           double best, double *s) {
    double b = dx * dvx + dy * dvy + dz * dvz;
    double dist = dx * dx + dy * dy + dz * dz - sig * sig;
    double v2 = dvx * dvx + dvy * dvy + dvz * dvz;
    double disc = b * b - v2 * dist;
    double t = dist / (-b + sqrt(disc >= 0.0 ? disc : 0.0)); /* max(disc, 0.0) */
    if (dist <= 0.0) t = 0.0;
    *s = t;
    return (b < 0.0) & (dist < -2.0 * b * best) & (disc > 0.0) & (t < best);
}

/* sphere k's contact with the probe, as contact3 sees it: k at time t, its image shifted by s[3] */
static inline int pair_test(const probe *p, idx k, double t, const double *sh, double best, double *s) {
    const double *Pk = P + (int64_t)k * NCOL3;
    double dtk = t - Pk[TL];
    double dx = Pk[X] + Pk[VX] * dtk + sh[0] - p->x;
    double dy = Pk[Y] + Pk[VY] * dtk + sh[1] - p->y;
    double dz = Pk[Z] + Pk[VZ] * dtk + sh[2] - p->z;
    return contact3(dx, dy, dz, Pk[VX] - p->vx, Pk[VY] - p->vy, Pk[VZ] - p->vz, p->r + Pk[RAD], best, s);
}

/* a cell index one layer or two outside the box wrapped in, and the image shift that goes with it */
static inline int64_t wrap(int64_t c, double *shift) {
    *shift = 0.0;
    if (c < 0) { c += nc; *shift = -L; } else if (c >= nc) { c -= nc; *shift = L; }
    return c;
}

static inline void take_cell(idx k, double sx, double sy, double sz, uint64_t *m) {
    int64_t kk = k > 0 ? k : 0; /* an empty cell prefetches row 0 */
    __builtin_prefetch(P + kk * NCOL3);
    __builtin_prefetch(P + kk * NCOL3 + NCOL3 - 1);
    __builtin_prefetch(I + kk * NI + NXT);
    sk[*m] = k;
    ss[*m][0] = sx;
    ss[*m][1] = sy;
    ss[*m][2] = sz;
}

/* pass 1 of predict3: the first sphere of each non-empty cell of x0..x1 (and y, z) and its image shift,
   compacted into sk/ss without a branch on emptiness, rows prefetched; returns their number */
static inline uint64_t first_pass(int64_t x0, int64_t x1, int64_t y0, int64_t y1, int64_t z0, int64_t z1) {
    uint64_t m = 0;
    for (int64_t nz = z0; nz <= z1; nz++) {
        double sz;
        int64_t mz = wrap(nz, &sz);
        for (int64_t ny = y0; ny <= y1; ny++) {
            double sy;
            int64_t my = wrap(ny, &sy);
            int64_t row = (mz * nc + my) * nc;
            for (int64_t nx = x0; nx <= x1; nx++) {
                double sx;
                int64_t mx = wrap(nx, &sx);
                idx k = head[(uint64_t)(row + mx)];
                take_cell(k, sx, sy, sz, &m);
                m += k >= 0 ? 1 : 0;
            }
        }
    }
    return m;
}

/* pass 2: the pair test over the lists of the m cells in sk/ss; the earliest contact below best */
static inline void second_pass(int64_t i, const probe *p, double t, uint64_t m, double *best, idx *bp, idx *bpc) {
    for (uint64_t q = 0; q < m; q++) {
        idx k = sk[q];
        while (k >= 0) {
            double s;
            int take = pair_test(p, k, t, ss[q], *best, &s);
            idx kc = I[(int64_t)k * NI + CC];
            if (take & (k != i)) {
                *best = s;
                *bp = k;
                *bpc = kc;
            }
            k = I[(int64_t)k * NI + NXT];
        }
    }
}

/* the end of predict3: the candidate stored (the old one again when none was found), the event time */
static inline double predict_end(int64_t i, double t, double best, idx bp, idx bpc) {
    double *Qi = Q + i * NQ;
    idx *Ii = I + i * NI;
    double ct;
    if (bp < 0) {
        bp = Ii[CP];
        bpc = Ii[CPC];
        ct = Qi[CT];
    } else {
        ct = t + best;
    }
    Qi[CT] = ct;
    Ii[CP] = bp;
    Ii[CPC] = bpc;
    return ct < Qi[XT] ? ct : Qi[XT];
}

/* predict3: the next face crossing and the earliest contact in the 27 (after a crossing 9) cells */
static inline double predict3(int64_t i, double t, int kind) {
    probe p = predict_start(i, t);
    idx *Ii = I + i * NI;
    int64_t x0 = p.cx - 1, x1 = p.cx + 1, y0 = p.cy - 1, y1 = p.cy + 1, z0 = p.cz - 1, z1 = p.cz + 1;
    double best = INFINITY;
    idx j = Ii[CP];
    if (kind != FULL && nc >= 4 && j >= 0 && I[(int64_t)j * NI + CC] == Ii[CPC]) {
        best = Q[i * NQ + CT] - t;
        narrow_to_new_layer(kind, &x0, &x1, &y0, &y1, &z0, &z1);
    } else {
        Q[i * NQ + CT] = INFINITY;
        Ii[CP] = -1;
        Ii[CPC] = 0;
    }
    uint64_t m = first_pass(x0, x1, y0, y1, z0, z1);
    idx bp = -1, bpc = 0;
    second_pass(i, &p, t, m, &best, &bp, &bpc);
    return predict_end(i, t, best, bp, bpc);
}

#ifdef SECOND_CANDIDATE
/* predict3 keeping the two earliest contacts; the second is promoted where the first went stale */
static inline double predict3_second(int64_t i, double t, int kind) {
    probe p = predict_start(i, t);
    double *Qi = Q + i * NQ;
    idx *Ii = I + i * NI;
    int64_t x0 = p.cx - 1, x1 = p.cx + 1, y0 = p.cy - 1, y1 = p.cy + 1, z0 = p.cz - 1, z1 = p.cz + 1;
    double best = INFINITY, best2 = INFINITY;
    idx bp = -1, bpc = 0, bp2 = -1, bpc2 = 0, j = Ii[CP], j2 = I2[2 * i], old_first = -1;
    int ok1 = j >= 0 && I[(int64_t)j * NI + CC] == Ii[CPC];
    int ok2 = j2 >= 0 && I[(int64_t)j2 * NI + CC] == I2[2 * i + 1];
    if (kind != FULL && nc >= 4 && !ok1 && ok2) { /* the first went stale: the second takes its place */
        Qi[CT] = Q2[i];
        Ii[CP] = j2;
        Ii[CPC] = I2[2 * i + 1];
        ok1 = 1;
        ok2 = 0;
        n_partial2++;
    }
    int partial = kind != FULL && nc >= 4 && ok1;
    if (partial) {
        best = Qi[CT] - t;
        bp = old_first = Ii[CP];
        bpc = Ii[CPC];
        if (ok2) {
            best2 = Q2[i] - t;
            bp2 = j2;
            bpc2 = I2[2 * i + 1];
        }
        narrow_to_new_layer(kind, &x0, &x1, &y0, &y1, &z0, &z1);
    }
    uint64_t m = first_pass(x0, x1, y0, y1, z0, z1);
    for (uint64_t q = 0; q < m; q++) {
        idx k = sk[q];
        while (k >= 0) {
            double s;
            /* the cut and the test against the second: a pair may beat the second, not the first */
            int take = pair_test(&p, k, t, ss[q], best2, &s);
            idx kc = I[(int64_t)k * NI + CC];
            if (take & (k != i)) {
                if (s < best) {
                    best2 = best; bp2 = bp; bpc2 = bpc;
                    best = s; bp = k; bpc = kc;
                } else {
                    best2 = s; bp2 = k; bpc2 = kc;
                }
            }
            k = I[(int64_t)k * NI + NXT];
        }
    }
    /* after a partial scan without a valid second, a second from the new cells is not known to be
       the earliest left: contacts found before it (third and later) were not kept. Only the old
       first, pushed down by a new first, is. */
    if (partial && !ok2 && bp2 != old_first) bp2 = -1;
    double ct = bp >= 0 ? t + best : INFINITY;
    Qi[CT] = ct;
    Ii[CP] = bp;
    Ii[CPC] = bpc;
    Q2[i] = bp2 >= 0 ? t + best2 : INFINITY;
    I2[2 * i] = bp2;
    I2[2 * i + 1] = bpc2;
    return ct < Qi[XT] ? ct : Qi[XT];
}
#define PREDICT predict3_second
#elif defined(HALF_CELLS)
static inline void occ_set(int64_t c) { occ[(c / nc) * words + ((c % nc) >> 6)] |= 1ull << ((c % nc) & 63); }
static inline void occ_clear(int64_t c) { occ[(c / nc) * words + ((c % nc) >> 6)] &= ~(1ull << ((c % nc) & 63)); }

/* the occupancy bits of cells x0..x1 (0 <= x0 <= x1 < nc, at most 5) of row r, lowest bit x0 */
static inline uint64_t occ_window(int64_t r, int64_t x0, int64_t x1) {
    const uint64_t *o = occ + r * words;
    int64_t q = x0 >> 6, sh = x0 & 63;
    uint64_t v = o[q] >> sh;
    if (sh) v |= o[q + 1] << (64 - sh);
    return v & ((1ull << (x1 - x0 + 1)) - 1);
}

/* predict3 on half-diameter cells: 125 cells (after a crossing the new layer of 25), occupied ones only */
static inline double predict3_half(int64_t i, double t, int kind) {
    probe p = predict_start(i, t);
    idx *Ii = I + i * NI;
    int64_t x0 = p.cx - 2, x1 = p.cx + 2, y0 = p.cy - 2, y1 = p.cy + 2, z0 = p.cz - 2, z1 = p.cz + 2;
    double best = INFINITY;
    idx j = Ii[CP];
    if (kind != FULL && j >= 0 && I[(int64_t)j * NI + CC] == Ii[CPC]) {
        best = Q[i * NQ + CT] - t;
        narrow_to_new_layer(kind, &x0, &x1, &y0, &y1, &z0, &z1);
    } else {
        Q[i * NQ + CT] = INFINITY;
        Ii[CP] = -1;
        Ii[CPC] = 0;
    }
    uint64_t m = 0;
    for (int64_t nz = z0; nz <= z1; nz++) {
        double sz;
        int64_t mz = wrap(nz, &sz);
        for (int64_t ny = y0; ny <= y1; ny++) {
            double sy;
            int64_t my = wrap(ny, &sy);
            int64_t r = mz * nc + my, row = r * nc;
            if (x0 >= 0 && x1 < nc) {
                uint64_t bits = occ_window(r, x0, x1);
                while (bits) {
                    int b = __builtin_ctzll(bits);
                    bits &= bits - 1;
                    take_cell(head[row + x0 + b], 0.0, sy, sz, &m);
                    m++;
                }
            } else {
                for (int64_t nx = x0; nx <= x1; nx++) {
                    double sx;
                    int64_t mx = wrap(nx, &sx);
                    idx k = head[row + mx];
                    if (k >= 0) take_cell(k, sx, sy, sz, &m), m++;
                }
            }
        }
    }
    idx bp = -1, bpc = 0;
    second_pass(i, &p, t, m, &best, &bp, &bpc);
    return predict_end(i, t, best, bp, bpc);
}
#define PREDICT predict3_half
#else
#define PREDICT predict3
#endif

static inline void move_to3(int64_t i, double t) {
    double *p = P + i * NCOL3, dt = t - p[TL];
    p[X] += p[VX] * dt;
    p[Y] += p[VY] * dt;
    p[Z] += p[VZ] * dt;
    p[TL] = t;
}

/* collide3: Eq. (1)-(2) of Luding 2002 with the 3D contact normal */
static inline void collide3(int64_t i, int64_t j, double r) {
    double *a = P + i * NCOL3, *b = P + j * NCOL3;
    double dx = a[X] - b[X], dy = a[Y] - b[Y], dz = a[Z] - b[Z];
    dx -= L * floor(dx / L + 0.5);
    dy -= L * floor(dy / L + 0.5);
    dz -= L * floor(dz / L + 0.5);
    double dist = sqrt(dx * dx + dy * dy + dz * dz);
    double nx = dx / dist, ny = dy / dist, nz = dz / dist;
    double vn = (a[VX] - b[VX]) * nx + (a[VY] - b[VY]) * ny + (a[VZ] - b[VZ]) * nz;
    if (vn >= 0.0) return;
    double mi = a[IMASS], mj = b[IMASS], m12 = 1.0 / (mi + mj);
    double dp = -m12 * (1.0 + r) * vn;
    a[VX] += dp * mi * nx;
    a[VY] += dp * mi * ny;
    a[VZ] += dp * mi * nz;
    b[VX] -= dp * mj * nx;
    b[VY] -= dp * mj * ny;
    b[VZ] -= dp * mj * nz;
    dissipated += 0.5 * m12 * (1.0 - r * r) * vn * vn; /* the engine's F_DISSIPATED sum: the same work */
}

static inline void cell_remove(int64_t i) {
    idx c = I[i * NI + CELL], p = I[i * NI + PRV], nx = I[i * NI + NXT];
    if (p >= 0) I[(int64_t)p * NI + NXT] = nx; else head[c] = nx;
    if (nx >= 0) I[(int64_t)nx * NI + PRV] = p;
#ifdef HALF_CELLS
    if (head[c] < 0) occ_clear(c);
#endif
}

static inline void cell_insert(int64_t i, int64_t c) {
    I[i * NI + CELL] = (idx)c;
    idx h = head[c];
    I[i * NI + NXT] = h;
    I[i * NI + PRV] = -1;
    if (h >= 0) I[(int64_t)h * NI + PRV] = (idx)i;
    head[c] = (idx)i;
#ifdef HALF_CELLS
    occ_set(c);
#endif
}

static inline void cross3(int64_t i, int kind) {
    double *p = P + i * NCOL3;
    int64_t c = I[i * NI + CELL], cx = c % nc, cy = (c / nc) % nc, cz = c / (nc * nc);
    switch (kind) {
    case CROSS_XP: cx += 1; p[X] = cx * w; if (cx >= nc) { cx = 0; p[X] = 0.0; } break;
    case CROSS_XM: p[X] = cx * w; cx -= 1; if (cx < 0) { cx = nc - 1; p[X] = L; } break;
    case CROSS_YP: cy += 1; p[Y] = cy * w; if (cy >= nc) { cy = 0; p[Y] = 0.0; } break;
    case CROSS_YM: p[Y] = cy * w; cy -= 1; if (cy < 0) { cy = nc - 1; p[Y] = L; } break;
    case CROSS_ZP: cz += 1; p[Z] = cz * w; if (cz >= nc) { cz = 0; p[Z] = 0.0; } break;
    default: p[Z] = cz * w; cz -= 1; if (cz < 0) { cz = nc - 1; p[Z] = L; }
    }
    cell_remove(i);
    cell_insert(i, (cz * nc + cy) * nc + cx);
}

static void *read_block(FILE *f, size_t bytes, const char *what) {
    void *b = malloc(bytes ? bytes : 1);
    if (!b || fread(b, 1, bytes, f) != bytes) {
        fprintf(stderr, "loop3: cannot read %s (%zu bytes)\n", what, bytes);
        exit(2);
    }
    return b;
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: loop3 STATE_IN STATE_OUT EVENTS\n");
        return 2;
    }
    FILE *f = fopen(argv[1], "rb");
    if (!f) { perror(argv[1]); return 2; }
    int64_t hdr[6];
    double geo[2];
    if (fread(hdr, 8, 6, f) != 6 || fread(geo, 8, 2, f) != 2) { fprintf(stderr, "loop3: bad header\n"); return 2; }
    n = hdr[0]; nc = hdr[1]; noff = hdr[5];
    int64_t ncell = hdr[2], ntk = hdr[3], nti = hdr[4];
    w = geo[0]; L = geo[1];
    P = read_block(f, (size_t)(n * NCOL3) * 8, "P");
    Q = read_block(f, (size_t)(n * NQ) * 8, "Q");
    I = read_block(f, (size_t)(n * NI) * 4, "I");
    head = read_block(f, (size_t)ncell * 4, "head");
    tk = read_block(f, (size_t)ntk * 8, "tk");
    ti = read_block(f, (size_t)nti * 4, "ti");
    off = read_block(f, (size_t)noff * 8, "off");
    fclose(f);
    int64_t max_events = atoll(argv[3]), n_ev = 0, coll = 0, cross = 0, stale = 0;
    int64_t root = off[noff - 2], iroot = root - off[1];
#ifdef HALF_CELLS
    {   /* every sphere to the next event's time, then half-diameter cells, predictions and the tree */
        double tnow = tk[root], dmax = 0.0;
        for (int64_t q = 0; q < n; q++) dmax = fmax(dmax, 2.0 * P[q * NCOL3 + RAD]);
        nc = (int64_t)floor(L / (0.5 * dmax));
        if (nc < 5) { fprintf(stderr, "loop3: HALF_CELLS needs a box of at least 5 half diameters\n"); return 2; }
        w = L / (double)nc;
        words = (nc + 63) / 64 + 1;
        free(head);
        head = malloc((size_t)(nc * nc * nc) * sizeof *head);
        occ = calloc((size_t)(nc * nc * words), sizeof *occ);
        if (!head || !occ) { fprintf(stderr, "loop3: out of memory\n"); return 2; }
        for (int64_t q = 0; q < nc * nc * nc; q++) head[q] = -1;
        for (int64_t q = n - 1; q >= 0; q--) {
            double *p = P + q * NCOL3;
            move_to3(q, tnow);
            int64_t g[3];
            for (int a = 0; a < 3; a++) {
                double *x = p + (a == 0 ? X : a == 1 ? Y : Z);
                if (*x >= L) *x -= L;
                if (*x < 0.0) *x += L;
                int64_t cc = (int64_t)(*x / w);
                g[a] = cc < 0 ? 0 : (cc >= nc ? nc - 1 : cc);
            }
            cell_insert(q, (g[2] * nc + g[1]) * nc + g[0]);
        }
        for (int64_t q = 0; q < n; q++) tk[q] = predict3_half(q, tnow, FULL);
        int64_t o1 = off[1];
        for (int64_t lev = 1; lev < noff - 1; lev++)
            for (int64_t k = off[lev]; k < off[lev + 1]; k++) {
                int64_t b = off[lev - 1] + ((k - off[lev]) << TREE_SHIFT);
                if (b >= off[lev]) break;
                double km;
                int c;
                min8(tk + b, &km, &c);
                tk[k] = km;
                ti[k - o1] = lev == 1 ? (idx)(b + c) : ti[b + c - o1];
            }
    }
#endif
#ifdef SECOND_CANDIDATE
    Q2 = malloc((size_t)n * sizeof *Q2);
    I2 = malloc((size_t)n * 2 * sizeof *I2);
    if (!Q2 || !I2) { fprintf(stderr, "loop3: out of memory\n"); return 2; }
    for (int64_t q = 0; q < n; q++) {
        Q2[q] = INFINITY;
        I2[2 * q] = -1;
        I2[2 * q + 1] = 0;
    }
#endif
    clock_t c0 = clock();
    while (n_ev < max_events) {
        int64_t i = ti[iroot];
        double t = tk[root];
        n_ev++;
        int64_t p1 = -1;
        if (Q[i * NQ + CT] <= Q[i * NQ + XT]) {
            int64_t j = I[i * NI + CP];
            if (I[j * NI + CC] != I[i * NI + CPC]) {
                stale++;
#ifdef SECOND_CANDIDATE
                int64_t j2 = I2[2 * i];
                if (j2 >= 0 && I[j2 * NI + CC] == I2[2 * i + 1]) { /* promote the second: no rescan */
                    n_promoted++;
                    Q[i * NQ + CT] = Q2[i];
                    I[i * NI + CP] = (idx)j2;
                    I[i * NI + CPC] = I2[2 * i + 1];
                    Q2[i] = INFINITY;
                    I2[2 * i] = -1;
                    double ct = Q[i * NQ + CT], xt = Q[i * NQ + XT];
                    tree_update((uint64_t)i, ct < xt ? ct : xt);
                    continue;
                }
#endif
            } else {
                move_to3(i, t);
                move_to3(j, t);
                collide3(i, j, 1.0);
                I[i * NI + CC] += 1;
                I[j * NI + CC] += 1;
                coll++;
                p1 = j;
            }
        } else {
            int kind = I[i * NI + XK];
            if (kind == NO_EVENT) break;
            cross++;
            move_to3(i, t);
            cross3(i, kind);
            tree_update((uint64_t)i, PREDICT(i, t, kind));
            continue;
        }
        for (int64_t p = i;; p = p1) {
            tree_update((uint64_t)p, PREDICT(p, t, FULL));
            if (p1 < 0 || p == p1) break;
        }
    }
    double cpu = (double)(clock() - c0) / CLOCKS_PER_SEC;
    printf("events %lld collisions %lld crossings %lld stale %lld cpu_s %.6f rate_Mps %.6f", (long long)n_ev,
           (long long)coll, (long long)cross, (long long)stale, cpu, cpu > 0 ? coll / cpu / 1e6 : 0.0);
#ifdef HALF_CELLS
    printf(" cells_per_side %lld", (long long)nc);
#endif
#ifdef SECOND_CANDIDATE
    printf(" promoted %lld partial_after_stale %lld", (long long)n_promoted, (long long)n_partial2);
#endif
    printf("\n");
    f = fopen(argv[2], "wb");
    if (!f) { perror(argv[2]); return 2; }
    fwrite(P, 8, (size_t)(n * NCOL3), f);
    fwrite(Q, 8, (size_t)(n * NQ), f);
    fwrite(I, 4, (size_t)(n * NI), f);
    fwrite(tk, 8, (size_t)ntk, f);
    fwrite(ti, 4, (size_t)nti, f);
    fclose(f);
    return 0;
}
