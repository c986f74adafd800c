"""Shared helpers of the physics validation tests (tests/validation/)."""

from __future__ import annotations

import math

import numpy as np
from reference_ed import BruteForceED
from scipy.spatial import cKDTree


def wrapped(pos: np.ndarray, L: float) -> np.ndarray:
    """Positions folded into [0, L) exactly (x % L can round to L, which cKDTree rejects)."""
    p = np.mod(pos, L)
    return np.where(p >= L, p - L, p)


def min_gap_kdtree(positions: np.ndarray, diameters: np.ndarray, L: float) -> float:
    """Smallest surface gap |r_ij| - (d_i + d_j)/2 of close pairs (m), periodic, 2D or 3D; +inf if none.

    Uses a periodic cKDTree; only pairs closer than 1.01 largest diameters are examined, which contains
    every overlapping and every touching pair.
    """
    tree = cKDTree(wrapped(positions, L), boxsize=L)
    pairs = tree.query_pairs(r=1.01 * float(np.max(diameters)), output_type="ndarray")
    if len(pairs) == 0:
        return math.inf
    i, j = pairs[:, 0], pairs[:, 1]
    dr = positions[i] - positions[j]
    dr -= L * np.round(dr / L)
    dist = np.hypot(dr[:, 0], dr[:, 1]) if dr.shape[1] == 2 else np.sqrt(np.einsum("ij,ij->i", dr, dr))
    return float(np.min(dist - 0.5 * (diameters[i] + diameters[j])))


def periodic_diff(a: np.ndarray, b: np.ndarray, L: float) -> np.ndarray:
    """a - b folded into [-L/2, L/2)."""
    d = a - b
    return d - L * np.round(d / L)


def reference_from_sim(sim, scene) -> BruteForceED:
    """Brute-force reference started from the engine's current state (same time origin)."""
    last = None
    if scene.tc > 0 and scene.restitution < 1:
        last = sim.last_collision_times - sim.t
    return BruteForceED(
        sim.positions,
        sim.velocities,
        sim.diameters,
        sim.masses,
        scene.box_length,
        restitution=scene.restitution,
        tc=scene.tc,
        last_collision_times=last,
    )


def block_mean_se(values: np.ndarray, weights: np.ndarray | None = None) -> tuple[float, float]:
    """Weighted mean of block values and its standard error from the block-to-block scatter."""
    v = np.asarray(values, float)
    w = np.ones_like(v) if weights is None else np.asarray(weights, float)
    mean = float(np.sum(w * v) / np.sum(w))
    n = len(v)
    if n < 2:
        return mean, math.inf
    var = float(np.sum(w * (v - mean) ** 2) / np.sum(w)) * n / (n - 1)
    return mean, math.sqrt(var / n)
