"""The base class of every probe (the interface is documented in :mod:`solver.probes`)."""

from __future__ import annotations

import math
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


#: The reads a probe can declare (:attr:`Probe.reads`), in the order of ``Simulation.sample_reads``.
READS = ("positions", "velocities", "energy", "counts")


def _state_key(sim) -> tuple:
    """What changes whenever a simulation advances: its time and collision count."""
    return (float(getattr(sim, "t", math.nan)), int(getattr(sim, "collisions", -1)))


class SampleData:
    """The arrays of one sample that several probes read, each read from the simulation once:
    :func:`sim_positions`, :func:`sim_velocities`, the positions folded into [0, L) by
    :func:`solver.neighbours.wrapped`, ``sim.energy()``, ``sim.collision_counts`` and the results of
    kernels shared by two probes (:meth:`shared`). The probes only read them (never write into
    them), so a probe sees the bits it would read itself."""

    __slots__ = ("sim", "key", "_pos", "_vel", "_wrapped", "_energy", "_counts", "_memo", "_inside")

    def __init__(self, sim, wants: frozenset | None = None):
        self.sim = sim
        self.key = _state_key(sim)
        self._pos = self._vel = self._energy = self._counts = None
        self._wrapped: dict[float, np.ndarray] = {}
        self._memo: dict = {}
        self._inside = None  # the box side L when the positions are known to be in [0, L)
        if wants:
            self._read_together(wants)

    def _read_together(self, wants: frozenset) -> None:
        """The reads ``wants`` (:attr:`Probe.reads` of the probes sharing this sample) in one pass over
        the simulation's rows (``sim.sample_reads``, a 2D :class:`solver.Simulation`; the same bits
        as the properties); nothing for other objects, whose reads are then made one at a time."""
        reads = getattr(self.sim, "sample_reads", None)
        got = None if reads is None else reads(*(k in wants for k in READS))
        if got is None:
            return
        pos, vel, energy, counts, inside = got
        if pos is not None:
            self._pos = pos
            if inside:
                self._inside = float(self.sim.L)
        if vel is not None:
            self._vel = vel
        if energy is not None:
            self._energy = energy
        if counts is not None:
            self._counts = counts

    def collision_counts(self) -> np.ndarray:
        """``sim.collision_counts`` as an (N,) int64 array (``np.asarray(..., dtype=np.int64)``)."""
        if self._counts is None:
            self._counts = np.asarray(self.sim.collision_counts, dtype=np.int64)
        return self._counts

    def shared(self, key, compute):
        """``compute()``, called once per sample for a ``key`` (a hashable object of the probes that
        share the result, e.g. one kernel call that gives two probes their values)."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    def energy(self):
        """``sim.energy()`` (E = K / K(0), Luding 2002, Eq. (3)), as the simulation returns it."""
        if self._energy is None:
            self._energy = self.sim.energy()
        return self._energy

    def positions(self) -> np.ndarray:
        if self._pos is None:
            self._pos = sim_positions(self.sim)
        return self._pos

    def velocities(self) -> np.ndarray:
        if self._vel is None:
            self._vel = sim_velocities(self.sim)
        return self._vel

    def wrapped_positions(self, L: float) -> np.ndarray:
        """:func:`solver.neighbours.wrapped` of :meth:`positions` (contiguous float64): the positions
        themselves when the read found them all in ``[0, L)`` already (``wrapped``'s own test)."""
        x = self._wrapped.get(L)
        if x is None:
            x = self.positions()
            if self._inside != L:
                from solver.neighbours import wrapped

                x = np.ascontiguousarray(wrapped(x, L))
            self._wrapped[L] = x
        return x


class SampleCache:
    """One :class:`SampleData` shared by the probes of a sample (given to the probes of one
    :func:`solver.probes.make_probes` list).

    The probes of a run are sampled one after the other at each sample; the first of them that reads
    shared data (the ``leader``) starts a new :class:`SampleData` at every sample, and the others reuse
    it while the simulation is the same object at the same time and collision count (a probe sampled
    on its own, or on another simulation, reads afresh)."""

    __slots__ = ("leader", "data", "wants")

    def __init__(self):
        self.leader = None
        self.data: SampleData | None = None
        self.wants: frozenset = frozenset()  # the union of the sharing probes' reads

    def get(self, probe, sim) -> SampleData:
        d = self.data
        if probe is self.leader or d is None or d.sim is not sim or d.key != _state_key(sim):
            d = self.data = SampleData(sim, self.wants or None)
        return d


def share_sample_data(probes) -> None:
    """Give the probes one :class:`SampleCache`, led by the first of them that reads shared data; the
    reads they declare (:attr:`Probe.reads`) are made in one pass at each sample."""
    cache = SampleCache()
    for p in probes:
        if p.shares_sample_data:
            if cache.leader is None:
                cache.leader = p
            p._sample_cache = cache
            cache.wants = cache.wants | frozenset(p.reads)


class Probe:
    """Base class: a probe that needs no bookkeeping, has no memory and no extra variables."""

    name: str = ""
    bookkeeping: frozenset = frozenset()
    #: True for a probe whose :meth:`sample` reads :meth:`sample_data` (positions, velocities).
    shares_sample_data: bool = False
    #: What :meth:`sample` usually reads of :meth:`sample_data` (names of :data:`READS`): a probe list
    #: makes the reads of all its probes in one pass over the rows. Only a hint: a read not declared
    #: is made on its own when asked for, with the same bits.
    reads: frozenset = frozenset({"positions"})

    def sample_data(self, sim) -> SampleData:
        """This sample's shared arrays (:class:`SampleData`); call it once, at the start of
        :meth:`sample`. Without a shared cache (a probe made on its own) every call reads afresh."""
        cache = self.__dict__.get("_sample_cache")
        if cache is None:
            return SampleData(sim)
        return cache.get(self, sim)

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
