"""The base class of every probe (the interface is documented in :mod:`solver.probes`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np


def _fast_rows(sim):
    """``(P, ids, engine)`` of a :class:`solver.Simulation` whose rows the probes may read directly,
    else None (any other object with ``positions`` / ``velocities``, e.g. a test double)."""
    from solver import engine
    from solver.simulation import Simulation

    if type(sim) is not Simulation:
        return None
    P = getattr(sim, "P", None)
    if not (
        isinstance(P, np.ndarray) and P.ndim == 2 and P.shape[1] == engine.NCOL and P.dtype == np.float64
    ):
        return None
    return P, sim.ids, engine


def sim_positions(sim) -> np.ndarray:
    """``sim.positions`` ((N, 2) float64, wrapped into [0, L), particle order), bit for bit, without
    its temporaries (:func:`solver.neighbours.gather_rows`: a tenth of the cost at N = 1e4)."""
    rows = _fast_rows(sim)
    if rows is None:
        return np.ascontiguousarray(sim.positions, dtype=np.float64)
    from solver.neighbours import gather_rows

    P, ids, E = rows
    return gather_rows(P, ids, E.X, float(sim.L))


def sim_velocities(sim) -> np.ndarray:
    """``sim.velocities`` ((N, 2) float64, particle order), bit for bit (see :func:`sim_positions`)."""
    rows = _fast_rows(sim)
    if rows is None:
        return np.ascontiguousarray(sim.velocities, dtype=np.float64)
    from solver.neighbours import gather_rows

    P, ids, E = rows
    return gather_rows(P, ids, E.VX, 0.0)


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
