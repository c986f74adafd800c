"""The base class of every probe (the interface is documented in :mod:`solver.probes`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np


def sim_positions(sim) -> np.ndarray:
    """``sim.positions`` as a contiguous (N, D) float64 array (no copy for a :class:`solver.Simulation`,
    whose positions are gathered from its rows by :func:`solver.neighbours.gather_rows`)."""
    return np.ascontiguousarray(sim.positions, dtype=np.float64)


def sim_velocities(sim) -> np.ndarray:
    """``sim.velocities`` as a contiguous (N, D) float64 array (see :func:`sim_positions`)."""
    return np.ascontiguousarray(sim.velocities, dtype=np.float64)


class Probe:
    """Base class: a probe that needs no bookkeeping, has no memory and no extra variables."""

    name: str = ""
    bookkeeping: frozenset = frozenset()

    def __init__(self, scene, options: Mapping[str, Any]):
        self.scene = scene
        self.options = dict(options)

    def coords(self) -> dict[str, tuple[np.ndarray, dict]]:
        return {}

    def variables(self) -> dict[str, tuple[tuple[str, ...], np.dtype, dict]]:
        raise NotImplementedError

    def sample(self, sim, k: int, tau: float) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def get_state(self) -> dict[str, np.ndarray]:
        return {}

    def set_state(self, state: Mapping[str, np.ndarray]) -> None:
        if state:
            raise ValueError(f"probe {self.name!r} keeps no state, got keys {sorted(state)}")

    def extra(self) -> dict[str, tuple[tuple[str, ...], np.ndarray, dict]]:
        return {}

    def window_start(self, t_prev: float, t_next: float) -> float | None:
        """A time in ``(t_prev, t_next)`` (s) at which the runner should stop the simulation and call
        :meth:`open_window` before the sample at ``t_next``; None (the default) for no stop.

        Only probes with a counting window of fixed length use it; a stop changes nothing in the
        physics, but the trajectory differs from a run without it at round-off level."""
        return None

    def open_window(self, sim) -> None:
        """Called at the time returned by :meth:`window_start` (all particles at that time)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.options})"
