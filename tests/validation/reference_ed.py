"""Brute-force event-driven reference for a few hundred hard disks or spheres (independent of ``solver``).

Obviously correct rather than fast: one global clock; at every step the contact time of *every*
pair (minimum image, O(N^2) numpy) is recomputed from scratch, everybody is advanced to the earliest
contact and that pair collides by Luding 2002, Eqs. (1)-(2) with general masses and diameters:

    n = (r1 - r2) / |r1 - r2|,  v_c^(n) = (v1 - v2) . n,  m12 = m1 m2 / (m1 + m2),
    dP = -m12 (1 + r) v_c^(n) n,   v1' = v1 + dP / m1,   v2' = v2 - dP / m2.

TC model (Luding 2002, Sec. 2.3): the collision is elastic (r = 1) when either partner's time since
its own last collision is <= tc (no previous collision counts as infinitely long ago).

Minimum image is exact here: a step of length dt is only taken when ``dt * max|v_i - v_j| <
L/2 - d_max``, so any pair that touches within the step is closer than L/2 now and its minimum image is
the image that touches (checked; otherwise :class:`ReferenceError` is raised).

The same code serves D = 2 (disks, periodic square) and D = 3 (spheres, periodic cube): the dimension
is the number of columns of ``positions``; nothing in the algebra above depends on it.

Nothing here imports :mod:`solver`; it shares no code with the engine.
"""

from __future__ import annotations

import math

import numpy as np


def _rowdot(a, b):
    """Row-wise dot products of two (M, D) arrays: sum_k a[:, k] b[:, k] (3-4x faster than einsum here)."""
    p = a * b
    s = p[:, 0] + p[:, 1]
    for k in range(2, p.shape[1]):
        s += p[:, k]
    return s


class ReferenceError(RuntimeError):
    """The brute-force reference cannot take a provably correct step."""


class BruteForceED:
    """Global-clock O(N^2) event-driven hard disks (D = 2) or spheres (D = 3) in a periodic box.

    Parameters
    ----------
    positions, velocities : (N, D) numpy.ndarray, D = 2 or 3
        Initial state (m, m/s); positions are wrapped into [0, L).
    diameters, masses : (N,) numpy.ndarray
        Particle diameters (m) and masses (kg).
    box_length : float
        Side L of the periodic square (D = 2) or cubic (D = 3) box (m).
    restitution : float
        Normal coefficient of restitution r (Eq. (2)).
    tc : float
        TC-model contact duration (s); 0 switches the TC model off.
    last_collision_times : (N,) numpy.ndarray, optional
        Time of each particle's previous collision (s, -inf for none), relative to t = 0.
    """

    def __init__(
        self,
        positions,
        velocities,
        diameters,
        masses,
        box_length,
        restitution=1.0,
        tc=0.0,
        last_collision_times=None,
    ):
        self.x = np.array(positions, dtype=np.float64) % box_length
        self.v = np.array(velocities, dtype=np.float64)
        self.d = np.array(diameters, dtype=np.float64)
        self.m = np.array(masses, dtype=np.float64)
        n = len(self.x)
        dim = self.x.shape[1] if self.x.ndim == 2 else 0
        if dim not in (2, 3) or self.v.shape != (n, dim) or self.d.shape != (n,) or self.m.shape != (n,):
            raise ValueError("positions/velocities must be (N, D) with D = 2 or 3, diameters/masses (N,)")
        self.dimension = dim
        self.L = float(box_length)
        self.r = float(restitution)
        self.tc = float(tc)
        self.t = 0.0
        self.collisions = 0
        self.elastic_collisions = 0  # collisions made elastic by the TC model
        self.dissipated = 0.0  # J, summed collision by collision
        self.virial_sum = 0.0  # sum of sigma_ij |dP_ij|
        self.counts = np.zeros(n, dtype=np.int64)
        self.last = (
            np.full(n, -np.inf)
            if last_collision_times is None
            else np.array(last_collision_times, dtype=np.float64)
        )
        iu, ju = np.triu_indices(n, k=1)
        self._i, self._j = iu, ju
        self._sigma = 0.5 * (self.d[iu] + self.d[ju])
        self._dmax = float(self.d.max())
        self.log: list[tuple[float, int, int]] = []  # (t, i, j) of every collision
        overlap = self.min_gap()
        if overlap < -1e-12 * self._dmax:
            raise ValueError(f"initial state overlaps: smallest gap {overlap:.3e} m")

    # ---- geometry -----------------------------------------------------------------------
    def _pair_separations(self):
        # np.take rather than fancy indexing: the same rows, ~5x faster for (N, D) arrays
        dr = np.take(self.x, self._i, axis=0) - np.take(self.x, self._j, axis=0)
        dr -= self.L * np.round(dr / self.L)  # minimum image
        dv = np.take(self.v, self._i, axis=0) - np.take(self.v, self._j, axis=0)
        return dr, dv

    def min_gap(self) -> float:
        """Smallest surface gap |r_ij| - sigma_ij over all pairs (m); negative is an overlap."""
        dr, _ = self._pair_separations()
        return float(np.min(np.sqrt(_rowdot(dr, dr)) - self._sigma))

    def _next_contact(self):
        """(dt, pair index) of the earliest contact of approaching pairs from the current state."""
        dr, dv = self._pair_separations()
        b = _rowdot(dr, dv)
        vv = _rowdot(dv, dv)
        rr = _rowdot(dr, dr)
        s2 = self._sigma * self._sigma
        disc = b * b - vv * (rr - s2)
        ok = (b < 0.0) & (disc > 0.0)
        dt = np.full(len(b), np.inf)
        # root of |dr + dv t| = sigma, entering; written as (rr - s2) / (-b + sqrt(disc)) for accuracy
        dt[ok] = (rr[ok] - s2[ok]) / (-b[ok] + np.sqrt(disc[ok]))
        dt = np.maximum(dt, 0.0)  # rounding overlap of an approaching pair: collide now
        k = int(np.argmin(dt))
        if not math.isfinite(dt[k]):
            return math.inf, -1
        vmax = float(np.sqrt(np.max(_rowdot(self.v, self.v))))
        if dt[k] * 2.0 * vmax >= 0.5 * self.L - self._dmax:
            raise ReferenceError(
                f"step dt = {dt[k]:.3e} s too long for the minimum image (box L = {self.L:.3e} m)"
            )
        return float(dt[k]), k

    # ---- dynamics -----------------------------------------------------------------------
    def _collide(self, i: int, j: int):
        dr = self.x[i] - self.x[j]
        dr -= self.L * np.round(dr / self.L)
        sigma = float(np.linalg.norm(dr))
        n = dr / sigma
        vn = float(np.dot(self.v[i] - self.v[j], n))
        r = self.r
        if self.tc > 0.0 and (self.t - self.last[i] <= self.tc or self.t - self.last[j] <= self.tc):
            r = 1.0
            if self.r < 1.0:
                self.elastic_collisions += 1
        m1, m2 = self.m[i], self.m[j]
        m12 = m1 * m2 / (m1 + m2)
        dP = -m12 * (1.0 + r) * vn * n  # Eq. (2)
        self.v[i] = self.v[i] + dP / m1  # Eq. (1)
        self.v[j] = self.v[j] - dP / m2
        self.dissipated += 0.5 * m12 * (1.0 - r * r) * vn * vn
        self.virial_sum += sigma * float(np.linalg.norm(dP))
        self.last[i] = self.last[j] = self.t
        self.counts[i] += 1
        self.counts[j] += 1
        self.collisions += 1
        self.log.append((self.t, i, j))

    def _drift(self, dt: float):
        self.x += self.v * dt
        self.x %= self.L
        self.t += dt

    def step(self) -> bool:
        """Advance to the next collision and perform it; False if no pair will ever collide."""
        dt, k = self._next_contact()
        if k < 0:
            return False
        self._drift(dt)
        self._collide(int(self._i[k]), int(self._j[k]))
        return True

    def run_collisions(self, n: int) -> None:
        """Perform exactly ``n`` more collisions."""
        for _ in range(int(n)):
            if not self.step():
                raise ReferenceError("no further collision (all pairs separating)")

    def advance_to(self, t_stop: float) -> int:
        """Perform every collision before ``t_stop`` and drift to ``t_stop``; returns collisions done."""
        c0 = self.collisions
        while True:
            dt, k = self._next_contact()
            if k < 0 or self.t + dt > t_stop:
                break
            self._drift(dt)
            self._collide(int(self._i[k]), int(self._j[k]))
        self._drift(max(t_stop - self.t, 0.0))
        self.t = float(t_stop)
        return self.collisions - c0

    # ---- observables --------------------------------------------------------------------
    def kinetic_energy(self) -> float:
        """K = sum m v^2 / 2 (J)."""
        return 0.5 * float(np.sum(self.m * _rowdot(self.v, self.v)))

    def momentum(self) -> np.ndarray:
        """Total momentum (kg m/s), shape (D,)."""
        return (self.m[:, None] * self.v).sum(axis=0)
