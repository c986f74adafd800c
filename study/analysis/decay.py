"""Power law of the energy in the cluster-growth regime (S. Luding, C. R. Physique 3 (2002) 153-161,
Sec. 3.1: exponents -0.920, -0.927, -0.941 for r = 0.9, 0.8, 0.6, +-0.002, in 2D; the clustering regime
is predicted to decay as E ~ t^(-d/2), t^(-3/2) for spheres: Brito & Ernst, Europhys. Lett. 43 (1998)
497; Nie, Ben-Naim & Chen, Phys. Rev. Lett. 89 (2002) 204301)."""

from __future__ import annotations

import math

import numpy as np

from solver.scene import haff_energy
from study.analysis.base import Analysis, computed_property, result
from study.analysis.curves import persistent_crossing
from study.analysis.dimension import campaign_dimension, prediction_text
from study.analysis.tables import PAPER, format_value
from study.stats import nanmean, ols_slope


class DecayExponent(Analysis):
    """Power-law exponent of the ensemble-mean energy in the cluster-growth regime (Sec. 3.1).

    Fits ``log <E> = c + exponent * log tau`` by least squares over a window of the shared tau grid
    (the paper's best fits: -0.920, -0.927, -0.941 for r = 0.9, 0.8, 0.6, errors +-0.002).

    Window rule (each end overridable): from ``start_factor`` (3) times the Haff-departure tau of
    :class:`~study.analysis.haff.HaffComparison` (``threshold``, Eq. (3)) to ``end_fraction`` (1/10)
    of the largest tau with data — i.e. well inside the cluster-growth regime and before the clusters
    reach system size at the end of the run. Fewer than ``min_points`` samples in the window give NaN.

    Error bar ``exponent_err``: delete-one-seed jackknife of the fitted slope of the ensemble mean,
    ``sqrt((n-1)/n * sum_i (a_(i) - a_(.))^2)``, i.e. the spread across seeds (NaN for one seed).
    ``fit_err`` is the least-squares standard error of the slope of the mean curve (closer to
    what the paper's +-0.002 most likely is) and ``exponent_realizations`` the single-seed fits.
    """

    requires = {"energy": "energy"}

    @property
    def dimension(self) -> int:
        """The campaign's dimension (2 or 3), set by prepare()."""
        return getattr(self, "_dimension", 2)

    def __init__(
        self,
        tau_min: float | None = None,
        tau_max: float | None = None,
        threshold: float = 0.05,
        start_factor: float = 3.0,
        end_fraction: float = 0.1,
        min_points: int = 4,
    ):
        self.tau_min = tau_min
        self.tau_max = tau_max
        self.threshold = float(threshold)
        self.start_factor = float(start_factor)
        self.end_fraction = float(end_fraction)
        self.min_points = int(min_points)

    exponent = result(
        "exponent", "Fitted exponent (negative, e.g. -0.92) per case (DataArray over case dims)."
    )
    exponent_err = result("exponent_err", "Jackknife error of the exponent over seeds per case.")
    fit_err = result("fit_err")

    @computed_property
    def tau_window(self):
        """(tau_window_min, tau_window_max) per case."""
        return self.results["tau_window_min"], self.results["tau_window_max"]

    def window_rule(self) -> str:
        """The fit-window rule this object applies, in words (for reports: it follows the options)."""
        if self.tau_min is None:
            lo = (
                f"{self.start_factor:g}x the Haff departure (|<E>/E_Haff - 1| > "
                f"{100 * self.threshold:g} % from then on)"
            )
        else:
            lo = f"tau = {self.tau_min:g}"
        hi = f"{self.end_fraction:g} of the last tau" if self.tau_max is None else f"tau = {self.tau_max:g}"
        return f"from {lo} to {hi}"

    def prepare(self, ds):
        self._dimension = campaign_dimension(ds)
        return super().prepare(ds)

    def _window(self, tau, Em) -> tuple[float, float]:
        lo, hi = self.tau_min, self.tau_max
        if lo is None:
            dep = persistent_crossing(tau, np.abs(Em / haff_energy(tau) - 1.0), self.threshold)
            lo = self.start_factor * dep
        if hi is None:
            ok = np.isfinite(Em)
            hi = self.end_fraction * float(tau[ok][-1]) if ok.any() else math.nan
        return float(lo), float(hi)

    def _fit(self, tau, E, mask) -> tuple[float, float, float]:
        if mask.sum() < self.min_points:
            return math.nan, math.nan, math.nan
        with np.errstate(divide="ignore", invalid="ignore"):
            return ols_slope(np.log(tau[mask]), np.log(E[mask]))

    def compute_case(self, case, sub, shared):
        import xarray as xr

        tau = shared.tau
        E = np.asarray(sub["energy"].transpose("realization", "tau").values, dtype=float)
        Em = nanmean(E)
        lo, hi = self._window(tau, Em)
        valid = (tau >= lo) & (tau <= hi) & (tau > 0)
        mask = valid & np.isfinite(Em) & (Em > 0)
        slope, icpt, fit_err = self._fit(tau, Em, mask)
        n = E.shape[0]
        jack = np.full(n, np.nan)
        single = np.full(n, np.nan)
        if n > 1 and math.isfinite(slope):
            for i in range(n):
                Ei = nanmean(np.delete(E, i, axis=0))
                jack[i] = self._fit(tau, Ei, valid & np.isfinite(Ei) & (Ei > 0))[0]
        for i in range(n):
            single[i] = self._fit(tau, E[i], valid & np.isfinite(E[i]) & (E[i] > 0))[0]
        if n > 1 and np.all(np.isfinite(jack)):
            err = float(math.sqrt((n - 1) / n * np.sum((jack - jack.mean()) ** 2)))
        else:
            err = math.nan
        data = {
            "exponent": ((), slope, {"long_name": "slope of log <E> vs log tau in the window"}),
            "exponent_err": ((), err, {"long_name": "delete-one-seed jackknife error of exponent"}),
            "fit_err": ((), fit_err, {"long_name": "least-squares standard error of the slope"}),
            "intercept": ((), icpt, {"long_name": "log <E> at tau = 1 of the fit"}),
            "tau_window_min": ((), lo, {"long_name": "lower end of the fit window"}),
            "tau_window_max": ((), hi, {"long_name": "upper end of the fit window"}),
            "n_points": ((), int(mask.sum()), {"long_name": "samples in the fit window"}),
            "n_seeds": ((), n, {"long_name": "realizations"}),
            "exponent_realizations": (
                "seed_index",
                single,
                {"long_name": "exponent fitted to each realization"},
            ),
        }
        return xr.Dataset(data, coords={"seed_index": np.arange(n)})

    def summary_rows(self, case):
        a, e, fe = (self.case_value(v, case) for v in ("exponent", "exponent_err", "fit_err"))
        lo, hi = self.case_value("tau_window_min", case), self.case_value("tau_window_max", case)
        r = case.get("restitution")
        paper = PAPER["decay_exponent"].get(round(float(r), 6)) if r is not None else None
        ref = "-" if paper is None else f"{paper:.3f} +- {PAPER['decay_exponent_err']}"
        if self.dimension != 2:  # the paper's exponents are 2D
            ref = prediction_text(self.dimension)
        return [
            (
                f"decay exponent (tau {format_value(lo)}-{format_value(hi)})",
                f"{format_value(a, '.3f')} +- {format_value(e, '.3f')} (fit {format_value(fe, '.3f')})",
                ref,
            )
        ]
