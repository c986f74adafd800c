"""The energy-decay exponent against system size: is the cluster-regime slope of S. Luding,
C. R. Physique 3 (2002) 153-161, Sec. 3.1 (-0.920, -0.927, -0.941 for r = 0.9, 0.8, 0.6) a finite-size
or a finite-time effect, and does alpha = -d ln E / d ln tau tend to the d/2 = 1 of the 2D theory
(Brito & Ernst, Europhys. Lett. 43 (1998) 497; Nie, Ben-Naim & Chen, Phys. Rev. Lett. 89 (2002) 204301)?

Per case (one N, r, nu) of a campaign whose cases differ in N, :class:`FiniteSize` gives

* the box in particle diameters, ``L / d = sqrt(N pi / (4 nu))`` (monodisperse; Luding 2002, Sec. 3.1),
  and against the critical wavelength of the shear instability, ``L / lambda_c`` with
  ``lambda_c = 2 pi / k_c`` of :func:`study.hydro.critical_wavelength` (linear hydrodynamics of the
  homogeneous cooling state, Eq. (2) of :mod:`study.hydro`);
* the power-law exponent of <E> in fixed windows (:func:`study.slopes.fit_window`, the computation of
  DecayExponent, delete-one-seed jackknife error), by default the paper's [40, 1000] and [40, 400];
* the local exponent alpha(tau) of <E> (:func:`study.slopes.ensemble_local_slopes`, box kernel of
  full width ``width`` in ln tau), its minimum ``alpha_min`` at ``tau_alpha_min`` over
  ``tau >= tau_low`` -- the flattest decay of the cluster regime --, and the **steepening onset**
  ``tau_steep``: the first tau after ``tau_alpha_min`` from which alpha stays above
  ``alpha_min + delta`` at every later sample (:func:`study.analysis.curves.persistent_crossing`),
  with a delete-one-seed jackknife error of ``ln tau_steep``.

Across the cases of one r (:meth:`FiniteSize.finish`): the power ``z`` of ``tau_steep ~ L^z`` (least
squares of ln tau_steep against ln L weighted by the jackknife errors; a box-limited coarsening with a
length growing as ``tau^(1/z)`` gives this z: z = 2 for diffusive growth), and the exponent of each
window extrapolated linearly in ``d / L`` to the infinite box (two or more sizes; with two it is a
line through two points and its error is propagated from theirs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from solver.scene import Scene
from study.analysis.base import Analysis, computed_property
from study.analysis.curves import persistent_crossing
from study.analysis.tables import format_value
from study.hydro import critical_wavelength
from study.slopes import DEFAULT_MIN_FIT_POINTS, DEFAULT_MIN_POINTS, DEFAULT_WIDTH, fit_window, local_slope
from study.stats import nanmean

#: Default fit windows (tau_min, tau_max): the paper's decay window of jobs/luding2002.toml and a shorter one.
DEFAULT_WINDOWS = ((40.0, 1000.0), (40.0, 400.0))

#: The pseudo-variable :meth:`FiniteSize.missing` names when the runs do not differ in N.
NEEDS_SIZES = "n_particles (two or more sizes)"

_LONG_NAMES = {
    "box_length": "box side L in mean particle diameters",
    "lambda_c": "critical wavelength of the shear instability in particle diameters (study.hydro)",
    "box_over_lambda_c": "L / lambda_c",
    "window_start": "first tau of the fit window",
    "window_end": "last tau of the fit window",
    "window_exponent": "slope of ln <E> against ln tau in the window",
    "window_exponent_err": "delete-one-seed jackknife error of window_exponent",
    "alpha_ens": "local exponent -d ln <E> / d ln tau of the ensemble-mean energy",
    "alpha_min": "smallest alpha_ens at tau >= tau_low (the flattest decay)",
    "tau_alpha_min": "tau of alpha_min",
    "tau_steep": "steepening onset: first tau after tau_alpha_min from which alpha_ens > alpha_min + delta",
    "tau_steep_err": "delete-one-seed jackknife error of ln tau_steep (relative error of tau_steep)",
    "n_seeds": "realizations in the case",
}


def box_length_d(n_particles: float, nu: float) -> float:
    """``L / d`` of the monodisperse scene of N disks at packing fraction nu: :attr:`solver.Scene.box_length`
    (``sqrt(N pi d^2 / (4 nu))``, Luding 2002, Sec. 3.1) over the diameter."""
    scene = Scene(n_particles=int(n_particles), packing_fraction=float(nu))
    return scene.box_length / scene.diameter


def steepening_onset(tau, alpha, tau_low: float, delta: float) -> tuple[float, float, float]:
    """``(alpha_min, tau_alpha_min, tau_steep)`` of a local-exponent curve (module docstring):
    the minimum of *alpha* over ``tau >= tau_low``, and the first tau after it from which alpha stays
    above ``alpha_min + delta``; NaN when alpha never rises that far (no steepening seen)."""
    t = np.asarray(tau, dtype=float)
    a = np.asarray(alpha, dtype=float)
    sel = np.flatnonzero((t >= tau_low) & np.isfinite(a))
    if sel.size == 0:
        return math.nan, math.nan, math.nan
    i = sel[np.argmin(a[sel])]
    amin = float(a[i])
    after = slice(i, None)
    return amin, float(t[i]), persistent_crossing(t[after], a[after], amin + delta)


def format_onset(ts: float, err: float, n_seeds: int) -> str:
    """``tau_steep`` with its jackknife error for reports; says why when there is no error: one seed,
    or a delete-one-seed ensemble in which alpha does not stay above alpha_min + delta (the rise is
    then not persistent without that seed, and the jackknife is undefined)."""
    if not math.isfinite(ts):
        return "none seen"
    if math.isfinite(err):
        return f"{format_value(ts)} +- {format_value(ts * err, '.2g')}"
    if n_seeds < 2:
        return f"{format_value(ts)} (one seed: no error)"
    return f"{format_value(ts)} (no error: without one of the seeds the rise is not persistent)"


def _weighted_line(x: np.ndarray, y: np.ndarray, err: np.ndarray) -> tuple[float, float, float, float]:
    """Least squares ``y = a + b x`` (``numpy.polyfit``) with weights 1/err when every point has an
    error (covariance from the errors: with two points, the errors propagated through the line),
    else unweighted with the covariance from the scatter: ``(a, a_err, b, b_err)``."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y, err = x[ok], y[ok], err[ok]
    if x.size < 2 or np.ptp(x) == 0:
        return math.nan, math.nan, math.nan, math.nan
    if np.all(np.isfinite(err) & (err > 0)):
        (b, a), cov = np.polyfit(x, y, 1, w=1.0 / err, cov="unscaled")
    elif x.size > 2:
        (b, a), cov = np.polyfit(x, y, 1, cov=True)
    else:
        (b, a), cov = np.polyfit(x, y, 1), np.full((2, 2), np.nan)
    b_err, a_err = np.sqrt(np.diag(cov))
    return float(a), float(a_err), float(b), float(b_err)


class FiniteSize(Analysis):
    """Window exponents, local-exponent minimum and steepening onset per case, and their trends with
    the box size across cases (module docstring).

    Parameters
    ----------
    windows : sequence of (tau_min, tau_max)
        Fit windows (default :data:`DEFAULT_WINDOWS`).
    width : float
        Full width of the local-slope window in ln tau (default half a decade, as 'slopes').
    tau_low : float
        Least tau of the search for the minimum of alpha (default 10: after the Haff regime).
    delta : float
        Rise of alpha above its minimum that marks the steepening (default 0.05).
    """

    requires = {"energy": "energy"}

    def __init__(
        self,
        windows: Sequence[Sequence[float]] = DEFAULT_WINDOWS,
        width: float = DEFAULT_WIDTH,
        tau_low: float = 10.0,
        delta: float = 0.05,
    ):
        wins = []
        for w in windows:
            try:
                lo, hi = (float(v) for v in w)
            except (TypeError, ValueError):
                raise ValueError(f"FiniteSize.windows: {w!r} is not a pair (tau_min, tau_max)") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ValueError(f"FiniteSize.windows: {w!r} is invalid: allowed 0 < tau_min < tau_max")
            wins.append((lo, hi))
        if not wins:
            raise ValueError("FiniteSize.windows is empty: give at least one (tau_min, tau_max)")
        for name, v in (("width", width), ("tau_low", tau_low), ("delta", delta)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"FiniteSize.{name} = {v!r} is invalid: allowed a finite number > 0")
        self.windows = tuple(wins)
        self.width = float(width)
        self.tau_low = float(tau_low)
        self.delta = float(delta)

    def method(self) -> str:
        """The definitions this object applies, in words (for reports)."""
        wins = ", ".join(f"[{lo:g}, {hi:g}]" for lo, hi in self.windows)
        return (
            f"exponents of <E> fitted in tau windows {wins} (delete-one-seed jackknife errors); alpha(tau) "
            f"of <E> by box-kernel local least squares of full width {self.width:.3g} in ln tau; alpha_min "
            f"= its minimum over tau >= {self.tau_low:g}; steepening onset tau_steep = first tau after "
            f"alpha_min from which alpha stays above alpha_min + {self.delta:g} (error: delete-one-seed "
            f"jackknife of ln tau_steep); L / lambda_c with lambda_c of the shear instability "
            f"(study/hydro.py)"
        )

    def compute_case(self, case, sub, shared):
        import xarray as xr

        tau = np.asarray(shared.tau, dtype=float)
        E = np.asarray(sub["energy"].transpose("realization", "tau").values, dtype=float)
        n = int(case["n_particles"])
        nu = float(case.get("packing_fraction", sub["packing_fraction"].values[0]))
        r = float(case["restitution"])
        L = box_length_d(n, nu)
        lam = critical_wavelength(nu, r)
        fits = [fit_window(tau, E, lo, hi, DEFAULT_MIN_FIT_POINTS) for lo, hi in self.windows]
        a_ens = local_slope(tau, nanmean(E, axis=0), self.width, DEFAULT_MIN_POINTS)
        amin, tmin, ts = steepening_onset(tau, a_ens, self.tau_low, self.delta)
        m = E.shape[0]
        ts_err = math.nan
        if m > 1 and math.isfinite(ts):
            loo = []
            for j in range(m):
                aj = local_slope(
                    tau, nanmean(np.delete(E, j, axis=0), axis=0), self.width, DEFAULT_MIN_POINTS
                )
                loo.append(steepening_onset(tau, aj, self.tau_low, self.delta)[2])
            loo = np.log(np.asarray(loo))
            if np.all(np.isfinite(loo)):
                ts_err = float(math.sqrt((m - 1) / m * np.sum((loo - loo.mean()) ** 2)))
        attrs = {k: {"long_name": v, "units": "1"} for k, v in _LONG_NAMES.items()}
        out = xr.Dataset(
            {
                "box_length": ((), L, attrs["box_length"]),
                "lambda_c": ((), lam, attrs["lambda_c"]),
                "box_over_lambda_c": ((), L / lam if lam > 0 else math.nan, attrs["box_over_lambda_c"]),
                "window_start": ("window", [w.tau_min for w in fits], attrs["window_start"]),
                "window_end": ("window", [w.tau_max for w in fits], attrs["window_end"]),
                "window_exponent": ("window", [w.exponent for w in fits], attrs["window_exponent"]),
                "window_exponent_err": ("window", [w.err for w in fits], attrs["window_exponent_err"]),
                "alpha_ens": ("tau", a_ens, attrs["alpha_ens"]),
                "alpha_min": ((), amin, attrs["alpha_min"]),
                "tau_alpha_min": ((), tmin, attrs["tau_alpha_min"]),
                "tau_steep": ((), ts, attrs["tau_steep"]),
                "tau_steep_err": ((), ts_err, attrs["tau_steep_err"]),
                "n_seeds": ((), m, attrs["n_seeds"]),
            },
            coords={"window": np.arange(len(fits)), "tau": tau},
        )
        return out

    def finish(self, ds, per_case):
        """The cases in the order of the report (:attr:`by_size`: r falling, then N rising; the one
        sort of the cases) and the trends over N per (restitution, packing fraction): ``{(r, nu):
        dict}``, r falling (then nu rising), with the sizes, the power z of tau_steep ~ L^z with its
        error, and each window's exponent extrapolated to d/L = 0."""
        by_size = sorted(per_case, key=lambda cd: (-float(cd[0]["restitution"]), int(cd[0]["n_particles"])))
        groups: dict[tuple, list] = {}
        for case, res in by_size:  # N rising within each group
            key = (float(case["restitution"]), float(case.get("packing_fraction", math.nan)))
            groups.setdefault(key, []).append((case, res))
        trends = {}
        for key in sorted(groups, key=lambda rn: (-rn[0], rn[1])):
            items = groups[key]
            L = np.array([float(res["box_length"]) for _, res in items])
            ts = np.array([float(res["tau_steep"]) for _, res in items])
            ts_err = np.array([float(res["tau_steep_err"]) for _, res in items])
            with np.errstate(divide="ignore", invalid="ignore"):
                _, _, z, z_err = _weighted_line(np.log(L), np.log(ts), ts_err)
            extrap = []
            for k in range(len(self.windows)):
                ex = np.array([float(res["window_exponent"][k]) for _, res in items])
                er = np.array([float(res["window_exponent_err"][k]) for _, res in items])
                a, a_err, b, b_err = _weighted_line(1.0 / L, ex, er)
                extrap.append({"window": self.windows[k], "exponent_inf": a, "exponent_inf_err": a_err})
            trends[key] = {
                "n_particles": [int(c["n_particles"]) for c, _ in items],
                "box_length": L.tolist(),
                "tau_steep": ts.tolist(),
                "z": z,
                "z_err": z_err,
                "extrapolated": extrap,
            }
        return {"trends": trends, "by_size": by_size}

    @computed_property
    def trends(self) -> dict:
        """Per (restitution, packing_fraction), r falling: the trends of :meth:`finish`."""
        return self.stored("trends")

    @computed_property
    def by_size(self) -> list:
        """``(case, dataset)`` of every case, r falling, then N rising: the order of the report's
        table and of the figure."""
        return self.stored("by_size")

    def missing(self, ds) -> list[str]:
        """As the base class, plus a pseudo-variable when the cases do not differ in N: the analysis
        needs two or more sizes (it is then left out of campaigns of one N)."""
        out = super().missing(ds)
        if "n_particles" not in ds.coords or np.unique(np.asarray(ds["n_particles"].values)).size < 2:
            out.append(NEEDS_SIZES)
        return out

    def check(self, ds) -> None:
        lacking = super().missing(ds)
        if lacking:
            raise ValueError(
                f"FiniteSize needs the variable {lacking[0]!r} (written by probe 'energy'; add 'energy' to "
                "the campaign's [probes] names)"
            )
        if NEEDS_SIZES in self.missing(ds):
            sizes = (
                "no n_particles coordinate"
                if "n_particles" not in ds.coords
                else f"only N = {np.unique(np.asarray(ds['n_particles'].values)).tolist()}"
            )
            raise ValueError(
                "FiniteSize needs an ensemble whose runs differ in n_particles (two or more sizes); "
                f"this one has {sizes}"
            )

    def summary_rows(self, case):
        ts = self.case_value("tau_steep", case)
        if ts is None:
            return []
        value = format_onset(
            float(ts), float(self.case_value("tau_steep_err", case)), int(self.case_value("n_seeds", case))
        )
        amin = float(self.case_value("alpha_min", case))
        return [
            (f"steepening onset tau_steep (alpha > alpha_min + {self.delta:g})", value, "-"),
            ("minimum local exponent -alpha_min", format_value(-amin, ".3f"), "-"),
        ]
