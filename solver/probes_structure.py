"""Structure and flow probes: ``clusters`` (extended), ``flow`` and ``order``.

Same contract as :mod:`solver.probes` (which registers these classes): ``coords()``, ``variables()``,
``sample(sim, k, tau)``, ``get_state()/set_state()``, ``extra()``. The numba kernels are in
:mod:`solver.neighbours` and are imported only when one of these probes is constructed. Lengths given
as options are in units of the (mean) diameter d.

* ``clusters`` (Luding 2002, Sec. 3.3, Fig. 5): the paper's moments at cutoff S, the log-binned
  cluster-size distribution n(M), and optionally the moments at several cutoffs (sensitivity to S).
* ``flow``: the velocity field coarse-grained on boxes; flow against thermal energy, shear and sound
  spectra of the momentum density, S(k) of the density, and the vortex size.
* ``order``: bond-orientational order psi6 (crystalline cores of the paper's Fig. 3).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from solver.probe_base import Probe

#: taus at which ``flow`` and ``order`` keep per-box / per-particle fields: the snapshot probe's
#: default taus (solver.probes.PROBE_DEFAULTS["snapshot"]), so that the fields go with its positions.
SNAPSHOT_TAUS = (1.0, 15.7, 62.8, 251.0, 1000.0, 4000.0)

#: Options and defaults of the probes of this module (merged into solver.probes.PROBE_DEFAULTS).
STRUCTURE_DEFAULTS: dict[str, dict[str, Any]] = {
    # box: side of the coarse-graining boxes (d). 4 d holds ~5 disks at nu = 0.25 (enough to define a
    # local mean velocity) and stays well below the scales of the flow (the critical shear wavelength
    # of the homogeneous cooling state is tens of d at nu = 0.25, r >= 0.6).
    "flow": {"box": 4.0, "taus": SNAPSHOT_TAUS},
    # cutoff (d): between the contact peak of g(r) and the second neighbour shell at sqrt(3) d; the
    # paper's cluster cutoff is 1.1 d, 1.2 d leaves room for the rattling of disks in a crystallite.
    "order": {"cutoff": 1.2, "threshold": 0.7, "min_neighbours": 5, "taus": SNAPSHOT_TAUS},
}

#: Bins per decade of the cluster-size distribution (integer edges, see ClusterProbe).
SIZE_BINS_PER_DECADE = 10


def _wrapped_positions(positions: np.ndarray, L: float) -> np.ndarray:
    """Positions folded into [0, L) (:func:`solver.neighbours.wrapped`)."""
    from solver.neighbours import wrapped

    return wrapped(positions, L)


def _complex(re: np.ndarray, im: np.ndarray) -> np.ndarray:
    """``re + 1j * im`` assembled by copies (a third of its cost), with its bits: psi6's sums start at
    +0, so re and im are never -0, the one value where the two would differ."""
    z = np.empty(re.shape, dtype=np.complex128)
    z.real = re
    z.imag = im
    return z


def _number(probe: str, key: str, value, allowed: str, ok) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not (math.isfinite(v) and ok(v)):
        raise ValueError(f"probe option {probe}.{key} = {value!r} is invalid: allowed {allowed}")
    return v


def _taus(probe: str, value) -> np.ndarray:
    try:
        taus = np.atleast_1d(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError):
        taus = np.array([np.nan])
    if taus.ndim != 1 or not np.all(np.isfinite(taus)) or np.any(taus < 0):
        raise ValueError(
            f"probe option {probe}.taus = {value!r} is invalid: allowed a list of finite tau >= 0"
        )
    return np.unique(taus)


class _Snapshots:
    """Fields kept at requested taus: at the first sample with ``tau >= tau_s`` (the snapshot probe's
    rule, so equal taus give the same samples); NaN / fill where the run ended first."""

    def __init__(self, requested: np.ndarray, fields: Mapping[str, tuple[tuple[int, ...], np.dtype, Any]]):
        self.requested = requested
        self.tau = np.full(requested.size, np.nan)
        self.fields = {
            k: np.full((requested.size, *shape), fill, dtype=dt) for k, (shape, dt, fill) in fields.items()
        }

    _NONE = np.empty(0, dtype=np.int64)
    _next = None  # the least requested tau of the pending snapshots (inf: none), since the last change

    def due(self, tau: float) -> np.ndarray:
        """The indices of the snapshots due at ``tau`` (the caller then sets their ``tau``)."""
        t = tau * (1.0 + 1e-9)
        if self._next is None:
            pending = self.requested[np.isnan(self.tau)]
            self._next = float(pending.min(initial=math.inf))
        if t < self._next:  # none pending at or below t: the test below would find none
            return self._NONE
        self._next = None  # the caller changes tau
        return np.flatnonzero(np.isnan(self.tau) & (self.requested <= t))

    def get_state(self) -> dict[str, np.ndarray]:
        return {
            "snapshot_tau": self.tau.copy(),
            **{f"snapshot_{k}": v.copy() for k, v in self.fields.items()},
        }

    def set_state(self, state: Mapping[str, np.ndarray], name: str) -> None:
        self._next = None
        for key, cur in (("tau", self.tau), *self.fields.items()):
            new = np.asarray(state[f"snapshot_{key}"], dtype=cur.dtype)
            if new.shape != cur.shape:
                raise ValueError(
                    f"probe {name!r}: state snapshot_{key} has shape {new.shape}, expected {cur.shape}"
                )
            cur[...] = new


# ---- clusters -----------------------------------------------------------------------------------------
def size_bin_edges(n: int, per_decade: int = SIZE_BINS_PER_DECADE) -> np.ndarray:
    """Integer edges of the log bins of cluster sizes 1 .. n: bin b holds ``edges[b] <= M < edges[b+1]``.

    Single sizes 1 .. 9, then ``floor(10^(k / per_decade))`` for k >= per_decade (10, 12, 15, 19, 25,
    ... at 10 per decade) up to n, and a last edge n + 1.
    """
    kmax = int(math.ceil(per_decade * math.log10(n + 1))) + 1
    logs = np.floor(10.0 ** (np.arange(per_decade, kmax + 1) / per_decade) + 1e-9).astype(np.int64)
    e = np.unique(np.concatenate([np.arange(1, 10, dtype=np.int64), logs]))
    e = e[e <= n]
    return np.append(e, n + 1)


class ClusterProbe(Probe):
    """Clusters of the contact graph (Luding 2002, Sec. 3.3, Fig. 5).

    Disks i, j are bonded when their minimum-image distance is strictly smaller than
    ``(1 + S) (d_i + d_j) / 2`` (``S = 0.1`` in the paper); clusters are the connected components
    of the bond graph in the periodic box (kernels :func:`solver.neighbours.cluster_sizes`: a cell
    list and union-find; the same clusters as the former ``scipy.spatial.cKDTree`` +
    ``connected_components`` code, checked in tests/unit/test_neighbours.py). Single disks are
    clusters of size 1. (:meth:`cluster_sizes` returns the sizes in no particular order.)

    Option ``S``: a number (the cutoff), or a list of numbers whose **first** value is the cutoff of
    the variables below and whose values all enter the ``*_by_cutoff`` sensitivity variables (e.g.
    ``S = [0.1, 0.05, 0.2]``). A single number keeps the file layout of the paper's probe.

    Variables (sizes in particles), for the cutoff ``S`` (the first value):

    * ``mean_cluster_size`` <M>: the first moment of the number distribution n(M),
      ``<M> = sum_M M n(M) / sum_M n(M) = N / (number of clusters)`` (number average over clusters,
      our reading of the paper's "first moment, the mean cluster size <M>").
    * ``max_cluster_size`` M_max: the number of disks in the largest cluster.
    * ``weight_mean_cluster_size``: ``sum_M M^2 n(M) / N`` (the mean size of the cluster a randomly
      picked disk belongs to), the common moment of the clustering literature.
    * ``cluster_size_distribution(tau, cluster_size)``: n(M), the number of clusters of size M,
      averaged over the integer sizes of a bin (:func:`size_bin_edges`: sizes 1 .. 9 alone, then 10
      log bins per decade):
      ``n_b = (clusters with edges[b] <= M < edges[b+1]) / (edges[b+1] - edges[b])``; the bin's
      integer range is ``cluster_size_bounds`` (lower inclusive, upper exclusive), the coordinate
      ``cluster_size`` its geometric centre ``sqrt(lo (hi - 1))``. ``sum_b n_b (hi - lo)`` is the number
      of clusters.
    * with a list of S: ``mean_cluster_size_by_cutoff``, ``max_cluster_size_by_cutoff``,
      ``weight_mean_cluster_size_by_cutoff`` (tau, cutoff), coordinate ``cutoff`` = the S values.
    """

    name = "clusters"

    def __init__(self, scene, options):
        super().__init__(scene, options)
        raw = self.options["S"]
        values = list(raw) if isinstance(raw, (list, tuple, np.ndarray)) else [raw]
        if not values:
            raise ValueError("probe option clusters.S = [] is invalid: allowed S >= 0 or a list of S >= 0")
        S = []
        for v in values:
            try:
                s = float(v)
            except (TypeError, ValueError):
                s = math.nan
            if isinstance(v, bool) or not (math.isfinite(s) and s >= 0.0):
                raise ValueError(
                    f"probe option clusters.S = {raw!r} is invalid: allowed S >= 0 or a list of S >= 0"
                )
            S.append(s)
        if len(set(S)) != len(S):
            raise ValueError(f"probe option clusters.S = {raw!r} is invalid: the S values must differ")
        self._S = np.array(S)
        self._sensitivity = len(S) > 1
        self.options["S"] = tuple(S) if isinstance(raw, (list, tuple, np.ndarray)) else S[0]
        from solver import neighbours  # noqa: F401  (compiled kernels load only when asked for)

        self._L = scene.box_length
        self._d = scene.diameter_array()
        self._edges = size_bin_edges(scene.n_particles)

    @property
    def cutoff(self) -> float:
        """The cutoff S of the paper's variables (the first S value)."""
        return float(self._S[0])

    def coords(self):
        e = self._edges
        out = {
            "cluster_size": (
                np.sqrt(e[:-1] * (e[1:] - 1.0)),
                {
                    "units": "1",
                    "long_name": "cluster size M (geometric centre of a log bin of integer sizes)",
                    "bounds": "cluster_size_bounds",
                    "bins_per_decade": SIZE_BINS_PER_DECADE,
                },
            )
        }
        if self._sensitivity:
            out["cutoff"] = (
                self._S.copy(),
                {"units": "1", "long_name": "cluster cutoff S: bond if r < (1 + S) d"},
            )
        return out

    def variables(self):
        one = {"units": "1", "cutoff_S": self.cutoff}
        f8, i4 = np.dtype("float64"), np.dtype("int32")
        out = {
            "mean_cluster_size": (
                ("tau",),
                f8,
                {**one, "long_name": "mean cluster size <M> (number average over clusters)"},
            ),
            "max_cluster_size": (("tau",), i4, {**one, "long_name": "size of the largest cluster M_max"}),
            "weight_mean_cluster_size": (
                ("tau",),
                f8,
                {**one, "long_name": "weight-average cluster size sum(M^2 n(M))/N"},
            ),
            "cluster_size_distribution": (
                ("tau", "cluster_size"),
                f8,
                {
                    **one,
                    "long_name": "number of clusters of size M, n(M), averaged over the sizes of the bin",
                },
            ),
        }
        if self._sensitivity:
            one = {"units": "1"}
            out["mean_cluster_size_by_cutoff"] = (
                ("tau", "cutoff"),
                f8,
                {**one, "long_name": "mean cluster size <M> at cutoff S"},
            )
            out["max_cluster_size_by_cutoff"] = (
                ("tau", "cutoff"),
                i4,
                {**one, "long_name": "largest cluster M_max at cutoff S"},
            )
            out["weight_mean_cluster_size_by_cutoff"] = (
                ("tau", "cutoff"),
                f8,
                {**one, "long_name": "weight-average cluster size sum(M^2 n(M))/N at cutoff S"},
            )
        return out

    def extra(self):
        e = self._edges
        return {
            "cluster_size_bounds": (
                ("cluster_size", "bounds"),
                np.column_stack([e[:-1], e[1:]]).astype(np.int64),
                {"units": "1", "long_name": "integer sizes of a bin: lower (inclusive), upper (exclusive)"},
            )
        }

    def cluster_sizes(self, positions: np.ndarray) -> np.ndarray:
        """Sizes of all clusters at the cutoff S ((n_clusters,) int64) for positions (N, 2) in m."""
        return self.cluster_sizes_all(positions)[0]

    def cluster_sizes_all(self, positions: np.ndarray) -> list[np.ndarray]:
        """Cluster sizes for every S value (list of (n_clusters,) int64), one neighbour search."""
        from solver import neighbours

        return neighbours.cluster_sizes(_wrapped_positions(positions, self._L), self._L, self._d, self._S)

    def _moments(self, sizes):
        """(<M>, M_max, sum M^2 / N) and the clusters per size bin of :func:`size_bin_edges`, from one
        pass (:func:`solver.sample_kernels.size_moments`: exact integers, so the floats of the numpy
        sums they stand for)."""
        from solver.sample_kernels import size_moments

        total, largest, squares, hist = size_moments(np.asarray(sizes, dtype=np.int64), self._edges)
        n = float(total)
        return n / sizes.size, int(largest), float(squares) / n, hist

    shares_sample_data = True

    def sample(self, sim, k, tau):
        data = self.sample_data(sim)
        sweep = self.__dict__.get("_shared_sweep")  # the order or rdf probe's sweep (solver/probes.py)
        if sweep is not None:
            all_sizes = [sweep.sizes(data)]
        else:
            all_sizes = self.cluster_sizes_all(data.positions())
        mean, mmax, wmean, counts = self._moments(all_sizes[0])
        out = {
            "mean_cluster_size": np.float64(mean),
            "max_cluster_size": np.int32(mmax),
            "weight_mean_cluster_size": np.float64(wmean),
            "cluster_size_distribution": counts / np.diff(self._edges).astype(np.float64),
        }
        if self._sensitivity:
            m = [self._moments(s) for s in all_sizes]
            out["mean_cluster_size_by_cutoff"] = np.array([a for a, _, _, _ in m])
            out["max_cluster_size_by_cutoff"] = np.array([b for _, b, _, _ in m], dtype=np.int32)
            out["weight_mean_cluster_size_by_cutoff"] = np.array([c for _, _, c, _ in m])
        return out


# ---- flow -----------------------------------------------------------------------------------------------
class FlowProbe(Probe):
    """Flow against thermal energy, and the Fourier modes of the density and momentum fields.

    Coarse graining: the box is cut into ``nb x nb`` square boxes of side ``b = L / nb`` with
    ``nb = round(L / (box d))`` (option ``box``, default 4 d; the actual side is the attribute
    ``box_side`` in d); a disk belongs to the box of its centre. Per box c: the number of disks n_c,
    mass M_c, momentum J_c and kinetic energy K_c.

    * ``flow_energy(tau)``: kinetic energy of the coarse-grained flow, ``sum_c [|J_c|^2/(2 M_c) -
      K_in,c/(n_c - 1)]`` over boxes with n_c >= 2, with ``K_in,c = K_c - |J_c|^2/(2 M_c)`` the energy
      of the motion relative to the box's mean velocity. The subtracted term removes the thermal
      noise: for independent velocities of temperature T (molecular chaos) ``|J_c|^2/(2 M_c)`` has the
      mean T (one thermal share per box, any masses) and ``K_in,c`` the mean (n_c - 1) T, so a gas
      without flow has ``flow_energy = 0`` on average (it can be slightly negative).
    * ``thermal_energy(tau) = E - flow_energy``: the rest. Both are fractions of K(0), like
      ``E = K/K(0)`` of the energy probe, so ``flow_energy + thermal_energy = E``.
    * ``flow_energy_uncorrected(tau) = sum_c |J_c|^2/(2 M_c) / K(0)``: without the noise term (it
      tends to ``E * (occupied boxes)/N`` in a gas without flow).
    * ``transverse_spectrum(tau, wavenumber)``, ``longitudinal_spectrum(tau, wavenumber)``: the
      Fourier modes ``j(k) = sum_c J_c exp(-i k.r_c)`` (``r_c`` the box centre) split into the shear
      part ``j_T = (k x j)/|k|`` and the sound part ``j_L = (k . j)/|k|``; the spectrum is the mean
      over the modes of a shell of ``N |j_T|^2 / (2 M K(0))`` (M the total mass): the energy of the
      mode in units of K(0)/N. Equipartition (molecular chaos) gives ``E/2`` for each part at every k;
      unstable shear modes (k below the critical wavenumber of the homogeneous cooling state) rise
      above it.
    * ``structure_factor(tau, wavenumber)``: ``S(k) = <|rho(k)|^2> / N``, ``rho(k) = sum_c n_c
      exp(-i k.r_c)`` (1 for an ideal gas).
    * ``vortex_length(tau)`` (d): the first zero of the transverse correlation function of the
      coarse-grained velocity ``u_c = J_c / M_c`` (occupied boxes only), ``C_T(r) = <u_y(x) u_y(x + r
      e_x)>`` averaged with ``<u_x(y) u_x(y + r e_y)>``, linearly interpolated between box
      distances; NaN if C_T stays positive up to L/2. In a gas without flow C_T(r > 0) is noise
      about 0, and the length is about one box. The transverse velocity correlation of the
      cooling gas becomes negative at a distance that grows with the vortices (van Noije, Ernst,
      Brito & Orza, Phys. Rev. Lett. 79 (1997) 411; Brito & Ernst, Europhys. Lett. 43 (1998) 497).

    Shells: ``|k| in [(s - 1/2), (s + 1/2)) 2 pi / L``, s = 1, 2, ... up to the grid's Nyquist wavenumber
    ``pi / b`` (modes beyond it, in the corners of the grid, are left out); coordinate ``wavenumber``
    = ``2 pi s d / L`` (k in units of 1/d), bounds in ``wavenumber_bounds``, modes per shell in
    ``wavenumber_modes``. Binning limit: box assignment multiplies the correlated part of a mode by
    the box form factor ``sinc(k_x b/2) sinc(k_y b/2)`` and folds in the aliases ``k + 2 pi m / b``;
    the uncorrelated (white) part is exact. The spectra are faithful for ``k b << 1`` (k d << 1/4 at
    the default box) and approximate up to the Nyquist wavenumber; S(k) near the contact peak
    (k d ~ 2 pi) is out of reach of this grid (that is g(r) of the rdf probe).

    Per-box fields at the taus of option ``taus`` (the snapshot probe's rule, first sample with
    ``tau >= tau_s``) are written at the end: ``flow_snapshot_count`` (disks per box),
    ``flow_snapshot_ux``, ``flow_snapshot_uy`` (coarse-grained velocity, m/s, NaN in empty boxes) on
    dims ``(flow_snapshot, box_y, box_x)``, and ``flow_snapshot_tau``.
    """

    name = "flow"

    def __init__(self, scene, options):
        super().__init__(scene, options)
        box = _number("flow", "box", self.options["box"], "a box side > 0 (in d)", lambda v: v > 0.0)
        L, d = scene.box_length, scene.mean_diameter
        nb = int(round(L / (box * d)))
        if nb < 2:
            raise ValueError(
                f"probe option flow.box = {box!r} (in d) is invalid for this scene: the box of side "
                f"{L / d:.4g} d holds fewer than 2 boxes per side; allowed box <= {L / (2.0 * d):.4g}"
            )
        self.options["box"] = box
        taus = _taus("flow", self.options["taus"])
        self.options["taus"] = tuple(float(t) for t in taus)
        self._L, self._d, self._nb = L, d, nb
        self._b = L / nb
        self._m = np.ascontiguousarray(scene.mass_array(), dtype=np.float64)
        self._M = float(self._m.sum())
        self._n = scene.n_particles
        # Fourier grid of rfft2 on (box_y, box_x): k_y along axis 0, k_x along axis 1 (half plane)
        dk = 2.0 * math.pi / L
        ky = dk * np.fft.fftfreq(nb, 1.0 / nb)
        kx = dk * np.arange(nb // 2 + 1)
        KX, KY = np.meshgrid(kx, ky)
        kk = np.hypot(KX, KY)
        with np.errstate(invalid="ignore", divide="ignore"):
            self._cx = np.where(kk > 0, KX / kk, 0.0)
            self._cy = np.where(kk > 0, KY / kk, 0.0)
        # weight 2 for the columns 0 < kx < Nyquist (each stands for itself and its conjugate -k)
        wgt = np.full(kk.shape, 2.0)
        wgt[:, 0] = 1.0
        if nb % 2 == 0:
            wgt[:, -1] = 1.0
        shell = np.rint(kk / dk).astype(np.int64)
        smax = int(math.floor(nb / 2 - 0.5))
        use = (kk > 0) & (kk < (smax + 0.5) * dk) & (shell >= 1)
        self._shell = np.where(use, shell - 1, smax).ravel()  # bin smax collects what is left out
        self._wgt = np.where(use, wgt, 0.0).ravel()
        self._smax = smax
        self._modes = np.bincount(self._shell, weights=self._wgt, minlength=smax + 1)[:smax]
        if np.any(self._modes == 0):  # cannot happen for nb >= 2; a guard against a wrong grid
            raise RuntimeError("flow probe: an empty wavenumber shell")
        self._k = dk * np.arange(1, smax + 1) * d
        self._snap = _Snapshots(
            taus,
            {
                "count": ((nb, nb), np.dtype("int32"), -1),
                "ux": ((nb, nb), np.dtype("float32"), np.nan),
                "uy": ((nb, nb), np.dtype("float32"), np.nan),
            },
        )

    @property
    def boxes_per_side(self) -> int:
        return self._nb

    def coords(self):
        return {
            "wavenumber": (
                self._k.copy(),
                {
                    "units": "1",
                    "long_name": "wavenumber k d of a shell (centre; shells 2 pi d / L wide)",
                    "bounds": "wavenumber_bounds",
                    "nyquist": math.pi * self._d / self._b,
                },
            )
        }

    def variables(self):
        f8 = np.dtype("float64")
        box = {"box_side": self._b / self._d, "boxes_per_side": self._nb}
        k0 = {"units": "1", **box}
        spec = {
            "units": "1",
            **box,
            "normalisation": "N <|j(k)|^2> / (2 M K(0)) per mode (shell mean); equipartition gives E/2",
        }
        return {
            "flow_energy": (
                ("tau",),
                f8,
                {
                    **k0,
                    "long_name": "kinetic energy of the coarse-grained flow / K(0), thermal noise removed",
                },
            ),
            "thermal_energy": (
                ("tau",),
                f8,
                {**k0, "long_name": "thermal kinetic energy / K(0) (E - flow_energy)"},
            ),
            "flow_energy_uncorrected": (
                ("tau",),
                f8,
                {**k0, "long_name": "sum over boxes of |J|^2/(2 M_box) / K(0) (thermal noise not removed)"},
            ),
            "transverse_spectrum": (
                ("tau", "wavenumber"),
                f8,
                {**spec, "long_name": "energy of the shear (transverse) modes of the momentum density"},
            ),
            "longitudinal_spectrum": (
                ("tau", "wavenumber"),
                f8,
                {**spec, "long_name": "energy of the sound (longitudinal) modes of the momentum density"},
            ),
            "structure_factor": (
                ("tau", "wavenumber"),
                f8,
                {"units": "1", **box, "long_name": "static structure factor S(k) of the number density"},
            ),
            "vortex_length": (
                ("tau",),
                f8,
                {**k0, "long_name": "first zero of the transverse velocity correlation function (in d)"},
            ),
        }

    shares_sample_data = True
    reads = frozenset({"positions", "velocities", "energy"})

    def fields(self, sim, data=None):
        """Per-box count, mass, momentum (2) and kinetic energy, (nb, nb) each, indexed [box_y, box_x]."""
        from solver.neighbours import box_sums

        data = self.sample_data(sim) if data is None else data
        x = data.wrapped_positions(self._L)  # _wrapped_positions of sim_positions
        v = data.velocities()
        # one pass over the particles (the bits of five numpy.bincount calls)
        return box_sums(x, v, self._m, float(self._b), int(self._nb))

    def _shell_mean(self, power):
        s = np.bincount(self._shell, weights=power.ravel() * self._wgt, minlength=self._smax + 1)
        return s[: self._smax] / self._modes

    def sample(self, sim, k, tau):
        data = self.sample_data(sim)
        cnt, mass, jx, jy, ke = self.fields(sim, data)
        E = float(data.energy())
        K0 = float(getattr(sim, "K0", 0.0)) or (float(ke.sum()) / E if E > 0 else math.nan)
        out = self.values(cnt, mass, jx, jy, ke, E, K0)
        due = self._snap.due(tau)
        if due.size:
            occ = cnt > 0
            with np.errstate(invalid="ignore", divide="ignore"):
                ux = np.where(occ, jx / mass, np.nan)
                uy = np.where(occ, jy / mass, np.nan)
            for i in due:
                self._snap.tau[i] = tau
                self._snap.fields["count"][i] = cnt
                self._snap.fields["ux"][i] = ux
                self._snap.fields["uy"][i] = uy
        return out

    def values(self, cnt, mass, jx, jy, ke, E, K0):
        """The variables of one sample (all but the snapshots) from the box fields of :meth:`fields`,
        the energy E = K / K(0) and K(0)."""
        from solver.sample_kernels import first_zero, flow_grid, flow_modes

        # per box: kcg = |J|^2 / (2 M), the flow term with the noise removed, and the fields of the
        # transforms (jx, jy, n; u_y, w along x; u_x, w along y, transposed)
        kcg, fl, f = flow_grid(cnt, mass, jx, jy, ke)
        flow = float(np.sum(fl)) / K0
        # one real transform along the last axis for all seven fields (each row's transform is the
        # one it gets alone), then along the second axis for jx, jy and n (their rfft2)
        rows = np.fft.rfft(f, axis=2)
        fx, fy, fr = np.fft.fft(rows[:3], axis=1)
        norm = self._n / (2.0 * self._M * K0)
        # the shell means of the spectra, and the power sums of the vortex correlation: the circular
        # autocorrelations along x (of u_y and w) and along y (of u_x and w), each summed over the
        # other axis, are one inverse transform of the four
        tr, lo, sf, p = flow_modes(
            fx, fy, fr, self._cx, self._cy, self._shell, self._wgt, self._modes, norm, self._n, rows[3:]
        )
        vortex = first_zero(np.fft.irfft(p, n=self._nb), self._b, self._d)
        return {
            "flow_energy": np.float64(flow),
            "thermal_energy": np.float64(E - flow),
            "flow_energy_uncorrected": np.float64(float(kcg.sum()) / K0),
            "transverse_spectrum": tr,
            "longitudinal_spectrum": lo,
            "structure_factor": sf,
            "vortex_length": np.float64(vortex),
        }

    def get_state(self):
        return self._snap.get_state()

    def set_state(self, state):
        self._snap.set_state(state, self.name)

    def extra(self):
        dk = 2.0 * math.pi * self._d / self._L
        s = np.arange(1, self._smax + 1)
        grid = ("flow_snapshot", "box_y", "box_x")
        centre = (np.arange(self._nb) + 0.5) * self._b
        return {
            "wavenumber_bounds": (
                ("wavenumber", "bounds"),
                np.column_stack([(s - 0.5) * dk, (s + 0.5) * dk]),
                {"units": "1", "long_name": "wavenumber shell k d: lower (inclusive), upper (exclusive)"},
            ),
            "wavenumber_modes": (
                ("wavenumber",),
                self._modes.copy(),
                {"units": "1", "long_name": "number of Fourier modes (k and -k counted apart) in the shell"},
            ),
            "box_centre": (
                ("box_x",),
                centre,
                {"units": "m", "long_name": "centre coordinate of a flow box"},
            ),
            "flow_snapshot_tau": (
                ("flow_snapshot",),
                self._snap.tau.copy(),
                {"units": "1", "long_name": "reduced time tau of the flow snapshot (NaN: not reached)"},
            ),
            "flow_snapshot_requested_tau": (
                ("flow_snapshot",),
                self._snap.requested.copy(),
                {"units": "1", "long_name": "requested reduced time of the flow snapshot"},
            ),
            "flow_snapshot_count": (
                grid,
                self._snap.fields["count"].copy(),
                {"units": "1", "long_name": "disks per box (-1: snapshot not reached)"},
            ),
            "flow_snapshot_ux": (
                grid,
                self._snap.fields["ux"].copy(),
                {"units": "m s-1", "long_name": "coarse-grained velocity x (NaN: empty box)"},
            ),
            "flow_snapshot_uy": (
                grid,
                self._snap.fields["uy"].copy(),
                {"units": "m s-1", "long_name": "coarse-grained velocity y (NaN: empty box)"},
            ),
        }


# ---- order ----------------------------------------------------------------------------------------------
class OrderProbe(Probe):
    """Bond-orientational order psi6 (hexatic order of the crystalline cores of Luding 2002, Fig. 3).

    ``psi6_j = (1/n_j) sum_k exp(6 i theta_jk)`` over the n_j neighbours k of disk j within
    ``cutoff`` (option, in units of the mean diameter, default 1.2; distance <= cutoff), theta_jk the
    angle of the bond (Nelson & Halperin, Phys. Rev. B 19 (1979) 2457; kernel
    :func:`solver.neighbours.bond_order`); ``psi6_j = 0`` for a disk without neighbours.

    * ``psi6_mean(tau)``: ``(1/N) sum_j |psi6_j|``, the mean local order (1 in a perfect triangular
      crystal, about 0.3-0.4 in a dense liquid, small in a dilute gas where most disks have no
      neighbour);
    * ``psi6_global(tau)``: ``|(1/N) sum_j psi6_j|``, the global orientational order (small for
      crystallites of random orientation);
    * ``crystalline_fraction(tau)``: the fraction of all N disks with ``|psi6_j| > threshold``
      (default 0.7) and ``n_j >= min_neighbours`` (default 5): disks in crystalline surroundings.

    Per-particle values at the taus of option ``taus`` (the snapshot probe's rule, so equal taus give
    the same samples as its positions) are written at the end: ``psi6_snapshot`` (|psi6|, float32)
    and ``psi6_snapshot_neighbours`` (n_j) on dims ``(order_snapshot, particle)``, and
    ``order_snapshot_tau``.
    """

    name = "order"

    def __init__(self, scene, options):
        super().__init__(scene, options)
        o = self.options
        o["cutoff"] = _number("order", "cutoff", o["cutoff"], "a cutoff > 0 (in d)", lambda v: v > 0.0)
        o["threshold"] = _number(
            "order", "threshold", o["threshold"], "0 <= threshold < 1", lambda v: 0 <= v < 1
        )
        mn = o["min_neighbours"]
        if isinstance(mn, (float, np.floating)) and float(mn).is_integer():
            mn = int(mn)
        if isinstance(mn, bool) or not isinstance(mn, (int, np.integer)) or mn < 0:
            raise ValueError(
                f"probe option order.min_neighbours = {mn!r} is invalid: allowed an integer >= 0"
            )
        o["min_neighbours"] = int(mn)
        taus = _taus("order", o["taus"])
        o["taus"] = tuple(float(t) for t in taus)
        self._L = scene.box_length
        self._rc = o["cutoff"] * scene.mean_diameter
        if self._rc >= 0.5 * self._L:
            raise ValueError(
                f"probe option order.cutoff = {o['cutoff']!r} (in d) is invalid for this scene: "
                f"allowed cutoff < L/(2 d) = {0.5 * self._L / scene.mean_diameter:.4g}"
            )
        from solver import neighbours  # noqa: F401

        n = scene.n_particles
        self._snap = _Snapshots(
            taus,
            {"psi6": ((n,), np.dtype("float32"), np.nan), "neighbours": ((n,), np.dtype("int16"), -1)},
        )

    def variables(self):
        f8 = np.dtype("float64")
        a = {"units": "1", "cutoff": self.options["cutoff"]}
        return {
            "psi6_mean": (
                ("tau",),
                f8,
                {**a, "long_name": "mean local bond-orientational order (1/N) sum |psi6_j|"},
            ),
            "psi6_global": (
                ("tau",),
                f8,
                {**a, "long_name": "global bond-orientational order |(1/N) sum psi6_j|"},
            ),
            "crystalline_fraction": (
                ("tau",),
                f8,
                {
                    **a,
                    "long_name": "fraction of disks with |psi6| > threshold and >= min_neighbours neighbours",
                    "threshold": self.options["threshold"],
                    "min_neighbours": self.options["min_neighbours"],
                },
            ),
        }

    def psi6(self, positions):
        """(psi6 (N,) complex128, neighbour counts (N,) int64) for positions (N, 2) in m."""
        from solver import neighbours

        x = _wrapped_positions(positions, self._L)
        # sorted_pairs + bond_order in one sweep (the same sums in the same order: the same bits)
        re, im, nnb = neighbours.bond_order_sweep(x, self._L, self._rc)
        return _complex(re, im), nnb

    shares_sample_data = True

    def sample(self, sim, k, tau):
        sweep = self.__dict__.get("_psi6_clusters")  # shared with the clusters probe (solver/probes.py)
        if sweep is not None:
            re, im, nnb, _ = sweep.result(self.sample_data(sim))
            psi = _complex(re, im)
        else:
            psi, nnb = self.psi6(self.sample_data(sim).positions())
        from solver.sample_kernels import count_crystalline

        a = np.abs(psi)
        n = a.size
        crystal = count_crystalline(
            a, nnb, float(self.options["threshold"]), int(self.options["min_neighbours"])
        )
        for i in self._snap.due(tau):
            self._snap.tau[i] = tau
            self._snap.fields["psi6"][i] = a
            self._snap.fields["neighbours"][i] = np.minimum(nnb, np.iinfo(np.int16).max)
        return {
            "psi6_mean": np.float64(a.sum() / n),
            "psi6_global": np.float64(abs(psi.sum()) / n),
            "crystalline_fraction": np.float64(crystal / n),
        }

    def get_state(self):
        return self._snap.get_state()

    def set_state(self, state):
        self._snap.set_state(state, self.name)

    def extra(self):
        sp = ("order_snapshot", "particle")
        return {
            "order_snapshot_tau": (
                ("order_snapshot",),
                self._snap.tau.copy(),
                {"units": "1", "long_name": "reduced time tau of the psi6 snapshot (NaN: not reached)"},
            ),
            "order_snapshot_requested_tau": (
                ("order_snapshot",),
                self._snap.requested.copy(),
                {"units": "1", "long_name": "requested reduced time of the psi6 snapshot"},
            ),
            "psi6_snapshot": (
                sp,
                self._snap.fields["psi6"].copy(),
                {"units": "1", "long_name": "|psi6| of each particle (particle order of the snapshot probe)"},
            ),
            "psi6_snapshot_neighbours": (
                sp,
                self._snap.fields["neighbours"].copy(),
                {
                    "units": "1",
                    "long_name": "neighbours within the cutoff of each particle (-1: not reached)",
                },
            ),
        }
