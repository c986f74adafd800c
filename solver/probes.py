"""Sample probes: what a run measures at its sample times.

A probe is a small object that the runner (``study/``) calls at every sample time of a run. Which
probes a run carries is chosen per run; a probe that is not asked for is never constructed, so it
costs nothing (scipy is imported only by the probes that need it, inside their constructors).

Physics (S. Luding, C. R. Physique 3 (2002) 153-161):

* ``energy``: ``E = K(t)/K(0)`` (Sec. 3.1, compared with Haff's law Eq. (3)) and the fraction of
  the collisions of each sample interval that the TC model made elastic (Sec. 2.3).
* ``clusters``: cluster-size moments (Sec. 3.3, Fig. 5). Two disks belong to the same cluster when
  their centre distance is smaller than ``(1 + S) (d_i + d_j)/2`` with the paper's cut-off
  ``S = 0.1``; clusters are the connected components of that contact graph in the periodic box.
* ``rdf``: pair correlation ``g(r/d)`` (Sec. 3.2, Fig. 4).
* ``collision_counts``: histogram of per-particle collision numbers C in a counting window (the
  interval since the previous sample, or a window of fixed length before each sample), i.e. the
  P(C) of Sec. 3.4 (Eqs. (4)-(5), Fig. 6), times the number of particles, in bins that cover every
  possible count.
* ``snapshot``: positions and per-particle collision rates ``t_n^-1`` at chosen tau (Fig. 1).
* ``velocity``: the Sonine coefficients a2, a3 and the distribution P(c) of the reduced speed
  c = |v - u| / v_T (beyond the paper; compared with the kinetic theory of the homogeneous cooling
  state, van Noije & Ernst, Granular Matter 1 (1998) 57).

Interface (a contract, see docs/api.md#solverprobes-what-a-run-measures)::

    probes = make_probes(["energy", "clusters"], scene, {"clusters": {"S": 0.1}})
    for p in probes:
        p.name, p.bookkeeping, p.options   # str, frozenset of engine flags, resolved options
        p.coords()       # {coord: (1-D array, attrs)}
        p.variables()    # {var: (dims starting with "tau", numpy dtype, attrs)}
        p.sample(sim, k, tau)  # {var: array of sample k without the tau dimension}
        p.get_state(); p.set_state(state)   # {key: numpy array}: probe memory for resume
        p.extra()        # {var: (dims, array, attrs)}: non-tau variables, written at the end
        p.window_start(t_prev, t_next)  # None, or a time in (t_prev, t_next) to stop at, where
        p.open_window(sim)              # ... the runner calls this (counting windows of fixed length)

``options`` maps a probe name to a dict of that probe's options (see :data:`PROBE_DEFAULTS`);
unknown probe names or option keys are errors naming the key.

A new probe is a :class:`Probe` subclass with a ``name``, added to :data:`PROBE_NAMES`, to
:data:`PROBE_DEFAULTS` (its options) and to ``_PROBE_CLASSES`` (its class).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from solver.probe_base import Probe, share_sample_data
from solver.probes_structure import STRUCTURE_DEFAULTS, ClusterProbe, FlowProbe, OrderProbe

PROBE_NAMES = ("energy", "clusters", "rdf", "collision_counts", "snapshot", "velocity", "flow", "order")

#: Options of each probe and their defaults (lengths are in units of the diameter d).
PROBE_DEFAULTS: dict[str, dict[str, Any]] = {
    "energy": {},
    # Sec. 3.3: "cut-off distance delta < (1 + S) d, with an arbitrary cut-off parameter S = 0.1".
    "clusters": {"S": 0.1},
    # Histogram bin edges r_min, r_min + dr, ..., r_max (in d); `separation` holds the bin centres.
    # Edges on multiples of dr put the hard-disk contact r = d on an edge, so the first bin above
    # contact is a full bin (its g is the contact value).
    "rdf": {"r_min": 0.5, "r_max": 5.0, "dr": 0.02},
    # bins: "adaptive" (unit bins, then bins half a Poisson standard deviation wide, sqrt(C)/2, up
    # to C = 2^16, then 8 log-spaced bins per octave up to 2^32: every possible count has a bin) or
    # "unit" (C = 0, 1, ..., count_max - 1). count_max: None, or the lower edge of an overflow bin
    # [count_max, 2^32) (required for "unit"). window: "interval" (since the previous sample) or
    # "fixed" (a window of length dt in s, or dtau in tau, ending at each sample).
    "collision_counts": {
        "bins": "adaptive",
        "count_max": None,
        "window": "interval",
        "dt": None,
        "dtau": None,
    },
    # 15.7 and 62.8 are tau values the paper quotes for its Fig. 1/Fig. 6 (Sec. 3.4); the others
    # are our choice, spanning homogeneous cooling, cluster growth and the system-size regime.
    # window: the collision rate of a snapshot at tau_s is averaged from tau = window * tau_s on.
    "snapshot": {"taus": (1.0, 15.7, 62.8, 251.0, 1000.0, 4000.0), "window": 0.5},
    # P(c) of the reduced speed c in bins [0, dc), [dc, 2 dc), ..., up to c_max
    "velocity": {"c_max": 6.0, "dc": 0.1},
    **STRUCTURE_DEFAULTS,  # flow, order (solver/probes_structure.py)
}


def _wrapped_positions(positions: np.ndarray, L: float) -> np.ndarray:
    """Positions folded into [0, L) exactly (cKDTree(boxsize=L) rejects x == L from round-off).

    Positions strictly inside (0, L) already (a simulation's are) are their own remainders and are
    returned as they are (``np.mod`` would give the same bits at ten times the cost of the check)."""
    x = np.asarray(positions, dtype=np.float64)
    if x.size and float(x.min()) > 0.0 and float(x.max()) < L:
        return x
    x = np.mod(x, L)
    x[x >= L] = 0.0
    return x


class EnergyProbe(Probe):
    """Normalised kinetic energy ``E = K(t)/K(0)`` (Luding 2002, Sec. 3.1, Eq. (3)) and the
    fraction of collisions made elastic by the TC model (Sec. 2.3).

    ``tc_elastic_fraction[k]`` is ``(n_TC(t_k) - n_TC(t_{k-1})) / (n(t_k) - n(t_{k-1}))``, with n
    the pair collisions and n_TC those the TC model made elastic (the time since the last collision
    of one of the two disks was at most tc; ``Simulation.elastic_collisions``): NaN at the first
    sample (no interval) and for an interval without collisions. The paper claims this stays small
    ("only a very small number of particles will be affected by the TC model", Sec. 3).
    """

    name = "energy"

    def __init__(self, scene, options):
        super().__init__(scene, options)
        self._prev = None  # (collisions, elastic collisions) at the previous sample

    def variables(self):
        return {
            "energy": (
                ("tau",),
                np.dtype("float64"),
                {"units": "1", "long_name": "kinetic energy K(t)/K(0)"},
            ),
            "tc_elastic_fraction": (
                ("tau",),
                np.dtype("float64"),
                {
                    "units": "1",
                    "long_name": "fraction of the collisions since the previous sample made elastic "
                    "by the TC model",
                    "comment": "NaN at the first sample and for an interval without collisions",
                },
            ),
        }

    shares_sample_data = True
    reads = frozenset({"energy"})

    def sample(self, sim, k, tau):
        now = (int(sim.collisions), int(sim.elastic_collisions))
        frac = math.nan
        if self._prev is not None and now[0] > self._prev[0]:
            frac = (now[1] - self._prev[1]) / (now[0] - self._prev[0])
        self._prev = now
        energy = self.sample_data(sim).energy()
        return {"energy": np.float64(energy), "tc_elastic_fraction": np.float64(frac)}

    def get_state(self):
        if self._prev is None:
            return {}
        return {"prev_collisions": np.array(self._prev, dtype=np.int64)}

    def set_state(self, state):
        unknown = sorted(set(state) - {"prev_collisions"})
        if unknown:
            raise ValueError(f"probe 'energy': unknown state keys {unknown}")
        if "prev_collisions" in state:
            c = np.asarray(state["prev_collisions"], dtype=np.int64).ravel()
            if c.shape != (2,):
                raise ValueError(f"probe 'energy': state prev_collisions has shape {c.shape}, expected (2,)")
            self._prev = (int(c[0]), int(c[1]))
        else:
            self._prev = None


class PairCorrelationProbe(Probe):
    """Pair correlation function ``g(r/d)`` (Luding 2002, Sec. 3.2, Fig. 4).

    Pairs are counted in bins of the minimum-image separation (edges ``r_min, r_min + dr, ...,
    r_max`` in units of the mean diameter d; coordinate ``separation`` = bin centres) with a
    cell-list kernel (:func:`solver.neighbours.pair_counts`), and normalised by the ideal-gas count
    of the same bin, ``N (N - 1) / 2 * pi (r_hi^2 - r_lo^2) / L^2``. Requires ``r_max d < L / 2``.
    """

    name = "rdf"

    def __init__(self, scene, options):
        super().__init__(scene, options)
        r_min, r_max, dr = (float(self.options[k]) for k in ("r_min", "r_max", "dr"))
        if not (0.0 <= r_min < r_max and dr > 0.0):
            raise ValueError(
                f"probe options rdf.r_min = {r_min}, rdf.r_max = {r_max}, rdf.dr = {dr} "
                "are invalid: allowed 0 <= r_min < r_max, dr > 0"
            )
        nbin = int(round((r_max - r_min) / dr))
        if nbin < 1 or not math.isclose(r_min + nbin * dr, r_max, rel_tol=1e-9, abs_tol=1e-12):
            raise ValueError(
                f"probe option rdf.dr = {dr} does not divide r_max - r_min = "
                f"{r_max - r_min}: choose dr so that (r_max - r_min)/dr is an integer"
            )
        self._d = scene.mean_diameter
        self._L = scene.box_length
        if r_max * self._d >= 0.5 * self._L:
            raise ValueError(
                f"probe option rdf.r_max = {r_max} (in d) is invalid for this scene: "
                f"allowed r_max < L/(2 d) = {0.5 * self._L / self._d:.4g}"
            )
        self.options.update(r_min=r_min, r_max=r_max, dr=dr)
        self._edges = r_min + dr * np.arange(nbin + 1)
        self._edges[-1] = r_max
        from solver import neighbours  # noqa: F401  (compiled kernels load only when asked for)

        n = scene.n_particles
        shell = math.pi * np.diff(self._edges**2) * self._d**2
        self._ideal = 0.5 * n * (n - 1) * shell / self._L**2

    @property
    def edges(self) -> np.ndarray:
        """Bin edges ((n_bins + 1,) float64, in d)."""
        return self._edges.copy()

    def coords(self):
        centres = 0.5 * (self._edges[1:] + self._edges[:-1])
        return {
            "separation": (
                centres,
                {
                    "units": "1",
                    "long_name": "pair separation r/d (bin centre)",
                    "bounds": "separation_bounds",
                    "bin_width": self.options["dr"],
                    "bin_edges_first_last": [self._edges[0], self._edges[-1]],
                },
            )
        }

    def extra(self):
        """The bin edges as CF bounds (lower, upper) of ``separation``."""
        bounds = np.stack([self._edges[:-1], self._edges[1:]], axis=1)
        return {
            "separation_bounds": (
                ("separation", "nv"),
                bounds,
                {"long_name": "pair separation bin edges r/d"},
            )
        }

    def variables(self):
        return {
            "g": (
                ("tau", "separation"),
                np.dtype("float64"),
                {"units": "1", "long_name": "pair correlation function g(r/d)"},
            )
        }

    def pair_correlation(self, positions: np.ndarray) -> np.ndarray:
        """g in each bin ((n_bins,) float64) for positions (N, 2) in m."""
        from solver.neighbours import pair_counts, wrapped

        x = wrapped(positions, self._L)
        # unordered pairs with edges[b] < distance <= edges[b+1] (cell-list kernel; the same integers
        # as the former cKDTree.count_neighbors, tests/unit/test_neighbours.py)
        counts = pair_counts(x, self._L, self._edges * self._d)
        return counts.astype(np.float64) / self._ideal

    shares_sample_data = True

    def sample(self, sim, k, tau):
        data = self.sample_data(sim)
        sweep = self.__dict__.get("_rdf_clusters")
        if sweep is not None:  # the pair counts of the sweep shared with the clusters probe
            return {"g": sweep.result(data)[0].astype(np.float64) / self._ideal}
        return {"g": self.pair_correlation(data.positions())}


class _IntervalCounts:
    """Per-particle collision counts and the time at the previous sample (the snapshot probe's
    memory: the start of a rate window that opens at the previous sample)."""

    def __init__(self, n: int):
        self.prev_counts = np.zeros(n, dtype=np.int64)
        self.prev_t = 0.0

    def advance(self, sim, counts: np.ndarray) -> None:
        """Move on to this sample: keep (a copy of) its ``counts`` ((N,) int64) and ``sim.t``."""
        self.prev_counts = counts.copy()
        self.prev_t = float(sim.t)

    def get_state(self) -> dict[str, np.ndarray]:
        return {"prev_counts": self.prev_counts.copy(), "prev_t": np.array([self.prev_t])}

    def set_state(self, state: Mapping[str, np.ndarray], name: str) -> None:
        c = np.asarray(state["prev_counts"], dtype=np.int64)
        if c.shape != self.prev_counts.shape:
            raise ValueError(
                f"probe {name!r}: state prev_counts has shape {c.shape}, expected {self.prev_counts.shape}"
            )
        self.prev_counts = c.copy()
        self.prev_t = float(np.asarray(state["prev_t"]).ravel()[0])


#: Upper edge of the last collision-count bin: the engine's per-particle counters are 32-bit, so a
#: count in one window is at most 2^32 - 1 and every possible count has a bin.
COUNT_TOP = 2**32
#: Where the adaptive count bins turn from sqrt(C)/2 wide to log-spaced (8 per octave).
COUNT_LOG_FROM = 2**16
COUNT_BINS_PER_OCTAVE = 8


def adaptive_count_edges(count_max: int | None = None) -> np.ndarray:
    """Integer bin edges (int64, increasing, first 0, last :data:`COUNT_TOP`) of the adaptive bins.

    Bin b holds the counts ``edges[b] <= C < edges[b + 1]``. Widths: ``max(1, floor(sqrt(C)/2))``
    up to :data:`COUNT_LOG_FROM` (unit bins for C < 16; everywhere about half the standard deviation
    sqrt(C) of a Poisson distribution with mean C, so that Eq. (4) is resolved at any mean count),
    then :data:`COUNT_BINS_PER_OCTAVE` log-spaced bins per factor 2 (about 9 % wide, for the
    power-law tail of Eq. (5)) up to :data:`COUNT_TOP`. With ``count_max``, the edges stop at the
    last edge below ``count_max``, ``count_max`` itself is an edge and the last bin
    ``[count_max, 2^32)`` is the overflow bin.
    """
    edges = [0]
    e = 0
    while e < COUNT_LOG_FROM:
        e += max(1, math.isqrt(e) // 2)
        edges.append(e)
    ratio = 2.0 ** (1.0 / COUNT_BINS_PER_OCTAVE)
    while e < COUNT_TOP:
        e = min(COUNT_TOP, max(e + 1, int(round(e * ratio))))
        edges.append(e)
    out = np.asarray(edges, dtype=np.int64)
    if count_max is not None:
        out = np.concatenate([out[out < count_max], [count_max, COUNT_TOP]])
    return out


class CollisionCountProbe(Probe):
    """Histogram of per-particle collision numbers C in a counting window (Luding 2002, Sec. 3.4).

    ``collision_count_histogram[k, b]`` is the number of particles that took part in
    ``count_bounds[b, 0] <= C < count_bounds[b, 1]`` collisions in the window ending at sample k;
    ``P(C)`` of Eqs. (4)-(5) summed over the bin is this divided by N. The coordinate ``count`` is
    the lower edge of each bin (for unit bins: C itself), ``count_bounds`` (CF bounds, dims
    ``count, nv``) holds both edges. Needs the engine's ``"counts"`` bookkeeping.

    Bins (option ``bins``):

    * ``"adaptive"`` (default): unit bins for C < 16, then bins about half a Poisson standard
      deviation wide (``floor(sqrt(C)/2)``) up to C = 2^16, then 8 log-spaced bins per octave up to
      2^32, beyond the largest count the 32-bit counters can hold, so nothing is ever cut
      (:func:`adaptive_count_edges`; about 1150 bins). The choice for the fits of Eq. (4) against
      Eq. (5): a binned likelihood with bin probabilities summed exactly over the integers of each
      bin is exact for both models, and bins of width w around a Poisson mean lambda lose a fraction
      of about ``w^2 / (12 lambda)`` of the Fisher information on lambda (Sheppard), 2 % at
      w = sqrt(lambda)/2 at every lambda up to 2^16; log-spaced bins alone (relative width q) would
      lose ``q^2 lambda / 12``, 60 % for q = 9 % at the late-time mean counts of the paper's
      campaign (lambda ~ 1e3), and fixed unit bins must be cut somewhere. The power-law tail of
      Eq. (5), P ~ C^-2, varies on the scale C itself, which the 9 % bins resolve.
    * ``"unit"``: C = 0, 1, ..., count_max - 1 (the layout of earlier files).

    ``count_max`` (optional for adaptive, required for unit): the last bin is the overflow bin
    ``[count_max, 2^32)``; its fraction of the particles is written as
    ``collision_count_overflow_fraction`` (only when there is an overflow bin).

    Window (option ``window``): ``"interval"`` (default) counts in ``(t[k-1], t[k]]`` (``t[-1] =
    0``), a window that grows with tau on a log-spaced grid; ``"fixed"`` counts in ``(t[k] - dt,
    t[k]]`` with ``dt`` in s, or ``dtau`` in tau (``dt = 4 t_E(0) dtau / (1 - r^2)``), independent
    of tau (the paper: "using smaller time-intervals ... leads to reasonable agreement" with
    Eq. (4)). The runner stops the simulation at ``t[k] - dt`` for it (:meth:`window_start`);
    where the sample interval is shorter than dt the window is the interval. The window length
    actually used is ``collision_count_window`` (s; 0 at the first sample).
    """

    name = "collision_counts"
    bookkeeping = frozenset({"counts"})

    def __init__(self, scene, options):
        super().__init__(scene, options)
        o = self.options
        bins = o["bins"]
        if bins not in ("adaptive", "unit"):
            raise ValueError(
                f"probe option collision_counts.bins = {bins!r} is invalid: allowed 'adaptive' or 'unit'"
            )
        cmax = o["count_max"]
        if cmax is not None:
            if isinstance(cmax, (float, np.floating)) and float(cmax).is_integer():
                cmax = int(cmax)  # e.g. 2000.0 from a canonicalised spec
            if isinstance(cmax, bool) or not isinstance(cmax, (int, np.integer)) or not 1 <= cmax < COUNT_TOP:
                raise ValueError(
                    f"probe option collision_counts.count_max = {cmax!r} is invalid: allowed an integer "
                    f">= 1 and < 2^32 (or no count_max)"
                )
            cmax = int(cmax)
        elif bins == "unit":
            raise ValueError("probe option collision_counts.count_max is required for bins = 'unit'")
        o["count_max"] = cmax
        window = o["window"]
        if window not in ("interval", "fixed"):
            raise ValueError(
                f"probe option collision_counts.window = {window!r} is invalid: allowed 'interval' or 'fixed'"
            )
        self._dt = None
        given = {k: o[k] for k in ("dt", "dtau") if o[k] is not None}
        if window == "fixed":
            if len(given) != 1:
                raise ValueError(
                    "probe options collision_counts.dt / dtau: window = 'fixed' needs exactly one of "
                    f"dt (s) or dtau (tau), got {given or 'neither'}"
                )
            ((key, value),) = given.items()
            try:
                value = float(value)
            except (TypeError, ValueError):
                value = math.nan
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"probe option collision_counts.{key} = {o[key]!r} is invalid: allowed a number > 0"
                )
            o[key] = value
            if key == "dtau":
                if not scene.restitution < 1.0:
                    raise ValueError(
                        "probe option collision_counts.dtau needs restitution < 1 (tau is undefined for "
                        "elastic scenes): give dt in s"
                    )
                self._dt = float(scene.t_of(value))
            else:
                self._dt = value
        elif given:
            raise ValueError(
                f"probe option(s) collision_counts.{', '.join(given)} need window = 'fixed' "
                "(window = 'interval')"
            )
        if bins == "unit":
            self._edges = np.concatenate([np.arange(cmax + 1, dtype=np.int64), [COUNT_TOP]])
        else:
            self._edges = adaptive_count_edges(cmax)
        self._overflow = cmax is not None
        # bin of each count below the table's size by lookup, the rest by bisection
        n_table = int(min(self._edges[-2], COUNT_LOG_FROM)) + 1
        self._table = (np.searchsorted(self._edges, np.arange(n_table), side="right") - 1).astype(np.int32)
        n = scene.n_particles
        self._start_counts = np.zeros(n, dtype=np.int64)
        self._start_t = 0.0

    @property
    def edges(self) -> np.ndarray:
        """Bin edges ((n_bins + 1,) int64): bin b holds ``edges[b] <= C < edges[b + 1]``."""
        return self._edges.copy()

    def coords(self):
        return {
            "count": (
                self._edges[:-1].copy(),
                {
                    "units": "1",
                    "long_name": "collisions per particle in the counting window C (lower bin edge)",
                    "bounds": "count_bounds",
                    "binning": self.options["bins"],
                    "comment": "bin b holds count_bounds[b, 0] <= C < count_bounds[b, 1]"
                    + ("; the last bin is the overflow bin C >= count_max" if self._overflow else ""),
                },
            )
        }

    def variables(self):
        out = {
            "collision_count_histogram": (
                ("tau", "count"),
                np.dtype("int32"),
                {
                    "units": "1",
                    "long_name": "number of particles with C collisions in the counting window (per bin)",
                    "window": self.options["window"],
                },
            ),
            "collision_count_window": (
                ("tau",),
                np.dtype("float64"),
                {"units": "s", "long_name": "length of the collision-counting window ending at the sample"},
            ),
        }
        if self._overflow:
            out["collision_count_overflow_fraction"] = (
                ("tau",),
                np.dtype("float64"),
                {
                    "units": "1",
                    "long_name": "fraction of the particles in the overflow bin C >= count_max",
                    "count_max": self.options["count_max"],
                },
            )
        return out

    def histogram(self, delta: np.ndarray) -> np.ndarray:
        """Histogram ((n_bins,) int64) of per-particle counts ``delta`` (int64, 0 <= delta < 2^32)."""
        from solver.sample_kernels import count_histogram

        delta = np.asarray(delta, dtype=np.int64)
        return count_histogram(delta, np.zeros_like(delta), self._table, self._edges)

    def window_start(self, t_prev, t_next):
        if self._dt is None:
            return None
        t0 = float(t_next) - self._dt
        return t0 if t0 > float(t_prev) else None

    def open_window(self, sim):
        self._start_counts = np.asarray(sim.collision_counts, dtype=np.int64).copy()
        self._start_t = float(sim.t)

    shares_sample_data = True
    reads = frozenset({"counts"})

    def sample(self, sim, k, tau):
        from solver.sample_kernels import count_histogram

        counts = self.sample_data(sim).collision_counts()  # read once per sample (also by snapshot)
        # the engine's counters are 32-bit: a difference modulo 2^32 is the count; binned in the
        # same pass (solver.sample_kernels.count_histogram)
        window = float(sim.t) - self._start_t
        hist = count_histogram(counts, self._start_counts, self._table, self._edges)
        self._start_counts = counts.copy()
        self._start_t = float(sim.t)
        out = {
            "collision_count_histogram": hist.astype(np.int32),
            "collision_count_window": np.float64(window),
        }
        if self._overflow:
            out["collision_count_overflow_fraction"] = np.float64(hist[-1] / max(1, counts.size))
        return out

    def extra(self):
        bounds = np.stack([self._edges[:-1], self._edges[1:]], axis=1)
        return {
            "count_bounds": (
                ("count", "nv"),
                bounds,
                {"units": "1", "long_name": "collision-count bin edges: lower (included), upper (excluded)"},
            )
        }

    def get_state(self):
        return {"prev_counts": self._start_counts.copy(), "prev_t": np.array([self._start_t])}

    def set_state(self, state):
        c = np.asarray(state["prev_counts"], dtype=np.int64)
        if c.shape != self._start_counts.shape:
            raise ValueError(
                f"probe {self.name!r}: state prev_counts has shape {c.shape}, "
                f"expected {self._start_counts.shape}"
            )
        self._start_counts = c.copy()
        self._start_t = float(np.asarray(state["prev_t"]).ravel()[0])


class SnapshotProbe(Probe):
    """Positions and per-particle collision rates at chosen tau (Luding 2002, Fig. 1).

    A snapshot for a requested ``tau_s`` is taken at the first sample with ``tau >= tau_s`` (the
    actual tau is stored in ``snapshot_tau``; NaN where the run ended first, so the ``snapshot``
    dimension always has one entry per requested value). The rate ``t_n^-1`` (s^-1) is each
    particle's number of collisions in the window before the snapshot divided by its length; the
    window starts at the first sample with ``tau >= window * tau_s`` (option ``window``, default
    0.5: the last factor 2 in tau, long enough for several collisions per particle) or, when that
    is the snapshot's own sample, at the previous sample. NaN for a zero-length window. The window
    actually used is stored in ``snapshot_window_tau``. Needs the ``"counts"`` bookkeeping.
    Positions and rates are stored as float32.
    """

    name = "snapshot"
    bookkeeping = frozenset({"counts"})

    def __init__(self, scene, options):
        super().__init__(scene, options)
        taus = np.atleast_1d(np.asarray(self.options["taus"], dtype=np.float64))
        if taus.ndim != 1 or not np.all(np.isfinite(taus)) or np.any(taus < 0):
            raise ValueError(
                f"probe option snapshot.taus = {self.options['taus']!r} is invalid: "
                "allowed a list of finite tau >= 0"
            )
        window = float(self.options["window"])
        if not (0.0 <= window < 1.0):
            raise ValueError(
                f"probe option snapshot.window = {window!r} is invalid: allowed "
                "0 <= window < 1 (fraction of tau_s where the rate window starts)"
            )
        taus = np.unique(taus)
        self.options["taus"] = tuple(float(t) for t in taus)
        self.options["window"] = window
        n, s = scene.n_particles, taus.size
        self._requested = taus
        self._memory = _IntervalCounts(n)
        self._start_counts = np.zeros((s, n), dtype=np.int64)
        self._start_t = np.full(s, np.nan)
        self._start_tau = np.full(s, np.nan)
        self._tau = np.full(s, np.nan)
        self._window_tau = np.full(s, np.nan)
        self._x = np.full((s, n), np.nan, dtype=np.float32)
        self._y = np.full((s, n), np.nan, dtype=np.float32)
        self._rate = np.full((s, n), np.nan, dtype=np.float32)

    def variables(self):
        return {}

    shares_sample_data = True
    reads = frozenset({"counts"})  # the positions only at a snapshot

    def sample(self, sim, k, tau):
        return self._sample(sim, self.sample_data(sim), tau)

    def _sample(self, sim, data, tau):
        """:meth:`sample` with this sample's shared arrays ``data`` (read only when a snapshot is due)."""
        prev_counts, prev_t, prev_tau = self._memory.prev_counts, self._memory.prev_t, self._prev_tau
        counts = data.collision_counts()
        t = float(sim.t)
        tol = 1.0 + 1e-9
        if self._next is None:
            self._next = self._thresholds()
        if not tau * tol < self._next:  # a snapshot due or a window to open (else the tests find none)
            self._next = None  # the state changes below: the thresholds again at the next sample
            pending = np.isnan(self._tau)
            due = pending & (self._requested <= tau * tol)
            if np.any(due):
                pos = _wrapped_positions(data.positions(), self.scene.box_length)
                for i in np.flatnonzero(due):
                    if np.isfinite(self._start_t[i]):
                        c0, t0, tau0 = self._start_counts[i], self._start_t[i], self._start_tau[i]
                    else:
                        c0, t0, tau0 = prev_counts, prev_t, prev_tau
                    dt = t - t0
                    self._rate[i] = (counts - c0) / dt if dt > 0.0 else np.nan
                    self._tau[i] = tau
                    self._window_tau[i] = tau0
                    self._x[i] = pos[:, 0]
                    self._y[i] = pos[:, 1]
            opens = self.options["window"] * self._requested <= tau * tol
            start = pending & ~due & np.isnan(self._start_t) & opens
            for i in np.flatnonzero(start):
                self._start_counts[i] = counts
                self._start_t[i] = t
                self._start_tau[i] = tau
        self._memory.advance(sim, counts)
        self._prev_tau = tau
        return {}

    _prev_tau = 0.0
    _next = None  # the least value of tau * tol at which a snapshot is due or a window opens

    def _thresholds(self) -> float:
        """The least of the values that ``tau * tol`` is compared with in :meth:`_sample`: the
        requested taus of pending snapshots and ``window * tau_s`` of those whose window has not
        opened (inf if none): below it, a sample only moves the memory on."""
        pending = np.isnan(self._tau)
        due = self._requested[pending]
        start = (self.options["window"] * self._requested)[pending & np.isnan(self._start_t)]
        return float(min(due.min(initial=math.inf), start.min(initial=math.inf)))

    _STATE = ("start_counts", "start_t", "start_tau", "tau", "window_tau", "x", "y", "rate")

    def get_state(self):
        out = {**self._memory.get_state(), "prev_tau": np.array([self._prev_tau])}
        out.update({key: getattr(self, "_" + key).copy() for key in self._STATE})
        return out

    def set_state(self, state):
        self._next = None
        self._memory.set_state(state, self.name)
        self._prev_tau = float(np.asarray(state["prev_tau"]).ravel()[0])
        for key in self._STATE:
            cur = getattr(self, "_" + key)
            new = np.asarray(state[key], dtype=cur.dtype)
            if new.shape != cur.shape:
                raise ValueError(f"probe 'snapshot': state {key} has shape {new.shape}, expected {cur.shape}")
            setattr(self, "_" + key, new.copy())

    def extra(self):
        sp = ("snapshot", "particle")
        return {
            "snapshot_tau": (
                ("snapshot",),
                self._tau.copy(),
                {"units": "1", "long_name": "reduced time tau of the snapshot (NaN: not reached)"},
            ),
            "snapshot_requested_tau": (
                ("snapshot",),
                self._requested.copy(),
                {"units": "1", "long_name": "requested reduced time of the snapshot"},
            ),
            "snapshot_window_tau": (
                ("snapshot",),
                self._window_tau.copy(),
                {"units": "1", "long_name": "tau where the collision-rate window of the snapshot starts"},
            ),
            "snapshot_x": (sp, self._x.copy(), {"units": "m", "long_name": "x position"}),
            "snapshot_y": (sp, self._y.copy(), {"units": "m", "long_name": "y position"}),
            "snapshot_rate": (
                sp,
                self._rate.copy(),
                {
                    "units": "s-1",
                    "long_name": "per-particle collision rate t_n^-1 over the window "
                    "before the snapshot (from snapshot_window_tau to snapshot_tau)",
                },
            ),
        }


def sonine_a2_theory(r: float, d: int = 2) -> float:
    """a2 of the homogeneous cooling state in the first Sonine approximation, in d dimensions:

    ``a2 = 16 (1 - r)(1 - 2 r^2) / (9 + 24 d + (8 d - 41) r + 30 r^2 (1 - r))``

    (T. P. C. van Noije and M. H. Ernst, Granular Matter 1 (1998) 57, their linear approximation;
    N. V. Brilliantov and T. Poeschel, Kinetic Theory of Granular Gases, Oxford 2004). In 2D:
    -0.0269 at r = 0.9, -0.0219 at 0.8, +0.0387 at 0.6 (sign change at r = 1/sqrt(2)).
    """
    r = float(r)
    return (
        16.0
        * (1.0 - r)
        * (1.0 - 2.0 * r * r)
        / (9.0 + 24.0 * d + (8.0 * d - 41.0) * r + 30.0 * r * r * (1.0 - r))
    )


@functools.lru_cache(maxsize=1)
def _velocity_kernel():
    """numba kernel: (v (N, 2), m (N,), 1/dc, hist) -> (<c^4>, <c^6>, count with c >= c_max), hist filled.

    Passes over the particles: mass-weighted mean velocity u, thermal energy sum m |v - u|^2 (its
    terms kept), then c^2 = N m |v - u|^2 / sum(...) and its moments, then the histogram of |c| in
    bins of width dc (apart, so that the moments' chains of additions do not wait for the square
    roots: 0.77x the time of one pass doing both). Returns (nan, nan, -1) when the thermal energy is
    not positive."""
    from numba import njit

    from solver.jitconf import JIT

    @njit(**JIT)
    def kernel(v, m, inv_dc, hist):
        n = v.shape[0]
        sx = 0.0
        sy = 0.0
        sm = 0.0
        for i in range(n):
            mi = m[i]
            sx += mi * v[i, 0]
            sy += mi * v[i, 1]
            sm += mi
        if n == 0:
            return math.nan, math.nan, -1
        ux = sx / sm
        uy = sy / sm
        e = np.empty(n)  # m |v - u|^2, then c^2: computed once (the same products as recomputed)
        total = 0.0
        for i in range(n):
            wx = v[i, 0] - ux
            wy = v[i, 1] - uy
            t = m[i] * (wx * wx + wy * wy)
            e[i] = t
            total += t
        if not total > 0.0:
            return math.nan, math.nan, -1
        scale = n / total
        s2 = 0.0
        s3 = 0.0
        for i in range(n):  # the two sums' chains apart from the histogram's square roots
            x = e[i] * scale
            e[i] = x
            s2 += x * x
            s3 += x * x * x
        over = 0
        nb = hist.size
        for i in range(n):
            b = int(math.sqrt(e[i]) * inv_dc)
            if b < nb:
                hist[b] += 1
            else:
                over += 1
        return s2 / n, s3 / n, over

    return kernel


class VelocityProbe(Probe):
    """Velocity distribution: Sonine coefficients a2, a3 and the reduced-speed distribution P(c).

    Beyond the paper (issue: how does the velocity distribution depart from a Maxwellian?). With
    u the mean velocity (the total momentum is zero from the start and conserved by collisions, so
    u vanishes up to round-off; it is subtracted anyway), w_i = v_i - u, the granular temperature T
    from the thermal energy, ``(d/2) N T = sum_i m_i |w_i|^2 / 2`` (d = 2, k_B = 1: T = K_th / N),
    and the thermal speed ``v_T,i^2 = 2 T / m_i``, the reduced velocity is ``c_i = w_i / v_T,i``;
    so ``<c^2> = d/2 = 1`` exactly. The distribution of c is expanded in Sonine polynomials
    (generalised Laguerre polynomials ``L_p^(d/2 - 1)``; in 2D the ordinary Laguerre polynomials):

        f(c) = phi(c) [1 + a2 S2(c^2) + a3 S3(c^2) + ...],  phi(c) = pi^(-d/2) exp(-c^2),
        S2(x) = x^2/2 - (d + 2) x/2 + d (d + 2)/8,
        S3(x) = -x^3/6 + (d + 4) x^2/4 - (d + 2)(d + 4) x/8 + d (d + 2)(d + 4)/48.

    The S_p are orthogonal with weight phi, and in 2D ``<S_p^2>_phi = 1``, so ``a_p = <S_p(c^2)>``:

        a2 = <c^4>/2 - 1                      i.e.  <c^4> = 2 (1 + a2),
        a3 = -<c^6>/6 + 3 <c^4>/2 - 2         i.e.  <c^6> = 6 (1 + 3 a2 - a3)

    (van Noije & Ernst, Granular Matter 1 (1998) 57; Brilliantov & Poeschel, Kinetic Theory of
    Granular Gases (2004); in 3D the same definitions give <c^4> = 15/4 (1 + a2) and <c^6> =
    105/8 (1 + 3 a2 - a3)). The averages are over the N particles of one sample; for a sample of an
    elastic gas, whose total energy and momentum are fixed, a2 = -2/(d N) + O(N^-2) (the
    microcanonical marginal), not 0. For polydisperse masses the reduced velocity uses each
    particle's own mass (the Sonine coefficients of the mixture's distribution of c, not per species).

    ``velocity_distribution[k, b]`` is the density of the reduced speed |c| in bin b, ``counts /
    (N dc)``, on bins ``[b dc, (b + 1) dc)`` up to ``c_max`` (coordinate ``reduced_speed`` = bin
    centres, CF bounds ``reduced_speed_bounds``); the Maxwellian is ``P(c) = 2 c exp(-c^2)``, the
    Sonine form ``2 c exp(-c^2) [1 + a2 S2(c^2) + a3 S3(c^2)]``. The fraction with |c| >= c_max is
    ``velocity_distribution_overflow``.
    """

    name = "velocity"

    def __init__(self, scene, options):
        super().__init__(scene, options)
        c_max, dc = float(self.options["c_max"]), float(self.options["dc"])
        if not (math.isfinite(c_max) and math.isfinite(dc) and 0.0 < dc < c_max):
            raise ValueError(
                f"probe options velocity.c_max = {c_max}, velocity.dc = {dc} are invalid: "
                "allowed 0 < dc < c_max"
            )
        nbin = int(round(c_max / dc))
        if not math.isclose(nbin * dc, c_max, rel_tol=1e-9):
            raise ValueError(
                f"probe option velocity.dc = {dc} does not divide c_max = {c_max}: choose dc so that "
                "c_max/dc is an integer"
            )
        self.options.update(c_max=c_max, dc=dc)
        self._nbin = nbin
        self._edges = dc * np.arange(nbin + 1)
        self._edges[-1] = c_max
        self._m = np.ascontiguousarray(scene.mass_array(), dtype=np.float64)
        self._kernel = _velocity_kernel()  # compiled (or loaded from numba's cache) only when asked for

    def coords(self):
        centres = 0.5 * (self._edges[1:] + self._edges[:-1])
        return {
            "reduced_speed": (
                centres,
                {
                    "units": "1",
                    "long_name": "reduced speed c = |v - u| / v_T (bin centre)",
                    "bounds": "reduced_speed_bounds",
                    "bin_width": self.options["dc"],
                },
            )
        }

    def variables(self):
        one = {"units": "1"}
        return {
            "sonine_a2": (
                ("tau",),
                np.dtype("float64"),
                {**one, "long_name": "second Sonine coefficient a2 = <c^4>/2 - 1 (2D)"},
            ),
            "sonine_a3": (
                ("tau",),
                np.dtype("float64"),
                {**one, "long_name": "third Sonine coefficient a3 = -<c^6>/6 + 3<c^4>/2 - 2 (2D)"},
            ),
            "velocity_distribution": (
                ("tau", "reduced_speed"),
                np.dtype("float64"),
                {**one, "long_name": "probability density P(c) of the reduced speed c"},
            ),
            "velocity_distribution_overflow": (
                ("tau",),
                np.dtype("float64"),
                {**one, "long_name": "fraction of the particles with reduced speed c >= c_max"},
            ),
        }

    def reduced_speed_squared(self, velocities: np.ndarray) -> np.ndarray:
        """c^2 of every particle ((N,) float64) for velocities (N, 2) in m/s; mean exactly 1."""
        v = np.asarray(velocities, dtype=np.float64)
        m = self._m
        w = v - (m[:, None] * v).sum(axis=0) / m.sum()
        e = m * np.einsum("ij,ij->i", w, w)
        total = float(e.sum())
        if not total > 0.0:
            return np.full(e.shape, np.nan)
        return e * (e.size / total)

    shares_sample_data = True
    reads = frozenset({"velocities"})

    def sample(self, sim, k, tau):
        v = self.sample_data(sim).velocities()
        hist = np.zeros(self._nbin, dtype=np.int64)
        m2, m3, over = self._kernel(v, self._m, 1.0 / self.options["dc"], hist)
        n = v.shape[0]
        if over < 0:  # no thermal energy (all particles at rest, or no particles)
            return {
                "sonine_a2": np.float64(np.nan),
                "sonine_a3": np.float64(np.nan),
                "velocity_distribution": np.full(self._nbin, np.nan),
                "velocity_distribution_overflow": np.float64(np.nan),
            }
        return {
            "sonine_a2": np.float64(0.5 * m2 - 1.0),
            "sonine_a3": np.float64(-m3 / 6.0 + 1.5 * m2 - 2.0),
            "velocity_distribution": hist / (n * self.options["dc"]),
            "velocity_distribution_overflow": np.float64(over / n),
        }

    def extra(self):
        bounds = np.stack([self._edges[:-1], self._edges[1:]], axis=1)
        return {
            "reduced_speed_bounds": (
                ("reduced_speed", "nv"),
                bounds,
                {"units": "1", "long_name": "reduced-speed bin edges"},
            )
        }


_PROBE_CLASSES = {
    c.name: c
    for c in (
        EnergyProbe,
        ClusterProbe,
        PairCorrelationProbe,
        CollisionCountProbe,
        SnapshotProbe,
        VelocityProbe,
        FlowProbe,
        OrderProbe,
    )
}
assert tuple(_PROBE_CLASSES) == PROBE_NAMES


def resolve_options(names: Sequence[str], options: Mapping[str, Mapping[str, Any]] | None) -> dict:
    """Defaults merged with ``options`` for the probes ``names``; unknown names/keys raise ValueError."""
    options = {} if options is None else options
    for pname in list(names) + list(options):
        if pname not in _PROBE_CLASSES:
            raise ValueError(f"unknown probe {pname!r}; known probes: {', '.join(PROBE_NAMES)}")
    for pname, given in options.items():
        unknown = sorted(set(given or {}) - set(PROBE_DEFAULTS[pname]))
        if unknown:
            allowed = ", ".join(PROBE_DEFAULTS[pname]) or "none"
            raise ValueError(
                f"unknown option(s) {', '.join(unknown)} for probe {pname!r}; allowed: {allowed}"
            )
    return {pname: {**PROBE_DEFAULTS[pname], **(options.get(pname) or {})} for pname in names}


def make_probes(
    names: Sequence[str], scene, options: Mapping[str, Mapping[str, Any]] | None = None
) -> list[Probe]:
    """Build the probes ``names`` (in that order, duplicates are an error) for ``scene``.

    Parameters
    ----------
    names : sequence of str
        Probe names from :data:`PROBE_NAMES`.
    scene : solver.Scene
        The run's scene (box length, diameters, N). For ``scene.dimension == 3`` the probes are the
        3D forms of :mod:`solver.probes3d`; a probe without one raises ValueError naming it.
    options : dict, optional
        ``{probe_name: {option: value}}`` overriding :data:`PROBE_DEFAULTS`; options of probes not
        in ``names`` are validated and ignored.
    """
    names = [str(n) for n in names]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"probe(s) {', '.join(dup)} requested more than once")
    resolved = resolve_options(names, options)
    if getattr(scene, "dimension", 2) != 2:
        # 3D: the probes of solver/probes3d.py; a probe without a 3D form is refused by name
        from solver.probes3d import check_dimension, forms_3d

        classes = forms_3d(_PROBE_CLASSES)
        check_dimension(names, scene, classes)
        probes = [classes[n](scene, resolved[n]) for n in names]
    else:
        probes = [_PROBE_CLASSES[n](scene, resolved[n]) for n in names]
    share_sample_data(probes)  # positions and velocities read once per sample (solver/probe_base.py)
    _share_sweeps(probes)
    return probes


class _RdfClusterSweep:
    """One sweep per sample for the 2D ``rdf`` and ``clusters`` probes of one :func:`make_probes`
    list (:func:`solver.neighbours.pair_counts_and_cluster_sizes`): the rdf's cell sweep also joins
    the clusters, whose bonds (within ``(1 + S) d``) are among the distances the rdf computes. The
    pair counts are the integers of :func:`solver.neighbours.pair_counts` and the cluster sizes
    those of :func:`solver.neighbours.cluster_sizes` (in another order; the clusters probe's
    variables do not depend on it), so both probes write the bits they write alone."""

    def __init__(self, L, edges, diam, S):
        self.L, self.edges, self.diam, self.S = L, edges, diam, S

    def result(self, data):
        """(pair counts, cluster sizes) of this sample (computed once, kept in ``data``)."""
        from solver.neighbours import pair_counts_and_cluster_sizes

        return data.shared(
            self,
            lambda: pair_counts_and_cluster_sizes(
                data.wrapped_positions(self.L), self.L, self.edges, self.diam, self.S
            ),
        )

    def sizes(self, data):
        return self.result(data)[1]


class _Psi6ClusterSweep:
    """One sweep per sample for the 2D ``order`` and ``clusters`` probes of one :func:`make_probes`
    list (:func:`solver.neighbours.psi6_and_cluster_sizes`): psi6's pair sweep also joins the
    clusters, whose bonds (within ``(1 + S) d <= `` the psi6 cutoff) are among the pairs it meets.
    psi6 has the bits of :func:`solver.neighbours.bond_order_sweep` and the clusters are those of
    :func:`solver.neighbours.cluster_sizes`, so both probes write the bits they write alone; the rdf
    probe then counts its pairs alone (without the bonds, its sweep is cheaper)."""

    def __init__(self, L, rc, diam, S):
        self.L, self.rc, self.diam, self.S = L, rc, diam, S

    def result(self, data):
        """(re, im, nnb, cluster sizes) of this sample (computed once, kept in ``data``)."""
        from solver.neighbours import psi6_and_cluster_sizes

        x = data.wrapped_positions(self.L)
        return data.shared(self, lambda: psi6_and_cluster_sizes(x, self.L, self.rc, self.diam, self.S))

    def sizes(self, data):
        return self.result(data)[3]


def _share_sweeps(probes) -> None:
    """Give a 2D ``clusters`` probe of one cutoff the sweep of another probe, where one serves both:
    the ``order`` probe's (:class:`_Psi6ClusterSweep`, when its cutoff holds the bonds:
    :func:`solver.neighbours.psi6_sweep_takes_clusters`), else the ``rdf`` probe's
    (:class:`_RdfClusterSweep`, :func:`solver.neighbours.rdf_sweep_takes_clusters`), except where the
    rdf alone has the eight-lane sweep (:data:`solver.neighbours.RDF_EIGHT_LANES`): there the two
    kernels apart cost less than the fused sweep (3.3 against 5.1 ms at N = 1e4, docs/performance-notes.md,
    session 11)."""
    clu = [p for p in probes if type(p) is ClusterProbe and len(p._S) == 1]
    if not (clu and hasattr(clu[0], "_sample_cache")):
        return
    c = clu[0]
    n, d_max = c.scene.n_particles, float(np.max(c._d))
    order = [p for p in probes if type(p) is OrderProbe]
    if order:
        from solver.neighbours import psi6_sweep_takes_clusters  # (the kernels load only when asked for)

        o = order[0]
        if psi6_sweep_takes_clusters(n, o._L, o._rc, d_max, c.cutoff):
            o._psi6_clusters = c._shared_sweep = _Psi6ClusterSweep(o._L, o._rc, c._d, c.cutoff)
            return
    from solver import neighbours

    rdf = [p for p in probes if type(p) is PairCorrelationProbe]
    if not rdf or neighbours.RDF_EIGHT_LANES:
        return
    r = rdf[0]
    edges = r._edges * r._d
    if neighbours.rdf_sweep_takes_clusters(n, r._L, float(edges[-1]), d_max, c.cutoff):
        r._rdf_clusters = c._shared_sweep = _RdfClusterSweep(r._L, edges, c._d, c.cutoff)


#: The scene of :func:`warm_up`: large enough (L = 17.7 d) for every probe's main kernel path (at
#: r_max = 5 d the rdf's row ranges need L >= 15 d on the eight-lane sweep's cells of r_max, 12.5 d on
#: the scalar sweep's of r_max / 2), small enough to cost nothing but the kernels' loading.
WARM_UP_PARTICLES = 100


def warm_up() -> float:
    """Load the numba kernels of every 2D probe (from the on-disk cache, compiling them if it is empty)
    by sampling all of :data:`PROBE_NAMES` on a small scene, twice, so that a run's first sample does
    not pay it. The runner calls it in each helper process before the first run arrives
    (``study.runner.warm_up``). Returns the seconds it took. The probes and the simulation made here
    are thrown away; nothing a later run computes depends on them."""
    import time

    from solver import Scene, Simulation

    t0 = time.perf_counter()
    scene = Scene(WARM_UP_PARTICLES, packing_fraction=0.25, restitution=0.8, tc=1e-5, seed=0)
    probes = make_probes(PROBE_NAMES, scene, {"snapshot": {"taus": [0.0]}, "order": {"taus": [0.0]}})
    sim = Simulation(scene, bookkeeping=frozenset().union(*(p.bookkeeping for p in probes)))
    sim.equilibrate(1)
    for k, tau in enumerate((0.0, 0.01)):
        if k:
            sim.advance_to(float(scene.t_of(tau)))
        for p in probes:
            p.sample(sim, k, tau)
    return time.perf_counter() - t0
