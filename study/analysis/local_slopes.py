"""Local exponent alpha(tau) = -d ln E / d ln tau of the energy decay and its plateau (S. Luding,
C. R. Physique 3 (2002) 153-161, Sec. 3.1: the paper fits one power law, exponents -0.920, -0.927,
-0.941 for r = 0.9, 0.8, 0.6, +-0.002; the local exponent shows over which range, if any, that holds).

The computation is :mod:`study.slopes` (smoothing, seed errors, plateau criterion: see its docstring);
this module runs it per case of a campaign ensemble.
"""

from __future__ import annotations

import math

import numpy as np

from study.analysis.base import Analysis, computed_property, result
from study.analysis.dimension import campaign_dimension, prediction_text
from study.analysis.tables import PAPER, format_value
from study.slopes import (
    DEFAULT_MIN_POINTS,
    DEFAULT_PLATEAU_K,
    DEFAULT_WIDTH,
    LocalSlopes,
    Plateau,
    ensemble_local_slopes,
    find_plateau,
)

_DECADE = math.log(10.0)

#: long_name of each variable (all dimensionless: units "1").
_LONG_NAMES = {
    "alpha": "local exponent -d ln E / d ln tau of each realization",
    "alpha_mean": "mean over realizations of the local exponent",
    "alpha_err": "standard error over realizations of alpha_mean",
    "alpha_n_seeds": "realizations with a local exponent at this tau",
    "alpha_ens": "local exponent -d ln <E> / d ln tau of the ensemble-mean energy",
    "alpha_ens_err": "delete-one-seed jackknife error of alpha_ens",
    "smoothing_width": "full width of the local-slope window in ln tau",
    "plateau_found": "1 if a plateau of alpha(tau) was found, else 0",
    "plateau_tau_min": "first window centre of the plateau",
    "plateau_tau_max": "last window centre of the plateau",
    "plateau_alpha": "mean local exponent over the plateau",
    "plateau_alpha_err": "delete-one-seed jackknife error of plateau_alpha",
    "plateau_spread": "largest |alpha_mean - plateau_alpha| in the plateau",
    "plateau_n_points": "tau samples in the plateau",
    "plateau_k": "plateau tolerance in seed errors",
    "plateau_min_span": "least span of a plateau in ln tau",
}


class LocalExponent(Analysis):
    """alpha(tau) = -d ln E / d ln tau per realization and over the ensemble, and its plateau.

    Per case: :func:`study.slopes.ensemble_local_slopes` (box-kernel local least squares of ln E in
    ln tau of full width ``width``; the mean over seeds with its standard error, and alpha of the
    ensemble-mean E with its delete-one-seed jackknife error) and :func:`study.slopes.find_plateau`
    (the longest tau range, at least ``min_span`` in ln tau, where every alpha lies within ``k``
    pooled seed errors of their mean; value and jackknife error). Sec. 3.1 of Luding (2002) gives
    the exponent -alpha as -0.920, -0.927, -0.941 for r = 0.9, 0.8, 0.6.

    Parameters
    ----------
    width : float
        Full smoothing width in ln tau (default ln(10)/2, half a decade).
    k : float
        Plateau tolerance in units of the pooled seed error (default 3).
    min_span : float or None
        Least span of a plateau in ln tau (default: two smoothing widths).
    min_points : int
        Fewest finite samples in a smoothing window (default 3).
    """

    requires = {"energy": "energy"}

    def __init__(
        self,
        width: float = DEFAULT_WIDTH,
        k: float = DEFAULT_PLATEAU_K,
        min_span: float | None = None,
        min_points: int = DEFAULT_MIN_POINTS,
    ):
        w = float(width)
        if not (math.isfinite(w) and w > 0):
            raise ValueError(
                f"LocalExponent.width = {width!r} is invalid: allowed a finite number > 0 (ln tau)"
            )
        kk = float(k)
        if not (math.isfinite(kk) and kk > 0):
            raise ValueError(f"LocalExponent.k = {k!r} is invalid: allowed a finite number > 0")
        if min_span is not None and not (math.isfinite(float(min_span)) and float(min_span) >= 0):
            raise ValueError(
                f"LocalExponent.min_span = {min_span!r} is invalid: allowed a number >= 0 or None"
            )
        if int(min_points) < 2:
            raise ValueError(f"LocalExponent.min_points = {min_points!r} is invalid: allowed >= 2")
        self.width = w
        self.k = kk
        self.min_span = None if min_span is None else float(min_span)
        self.min_points = int(min_points)

    alpha_mean = result("alpha_mean", "Mean over seeds of alpha(tau) per case (DataArray: case dims, tau).")
    alpha_err = result("alpha_err", "Standard error over seeds of alpha_mean.")
    plateau_alpha = result("plateau_alpha", "Plateau value of alpha per case (NaN where none was found).")
    plateau_alpha_err = result("plateau_alpha_err", "Jackknife error of plateau_alpha.")

    @computed_property
    def objects(self) -> list[tuple[dict, LocalSlopes, Plateau]]:
        """``(case, LocalSlopes, Plateau)`` per case, in case order (for figures)."""
        return self.stored("objects")

    def plateau(self, case: dict) -> Plateau | None:
        """The :class:`~study.slopes.Plateau` of ``case`` (None when the case was not analysed)."""
        return next((p for c, _, p in self.objects if c == case), None)

    def method(self) -> str:
        """The smoothing and plateau criterion this object applies, in words (for reports)."""
        span = 2.0 * self.width if self.min_span is None else self.min_span
        return (
            f"box-kernel local least squares of ln E against ln tau, full width {self.width:.4g} in "
            f"ln tau ({self.width / _DECADE:.3g} decade); plateau: longest range of span >= "
            f"{span:.3g} in ln tau ({span / _DECADE:.3g} decade) with every |alpha - A| <= "
            f"{self.k:g} pooled seed errors, A the mean alpha over it, error by delete-one-seed jackknife"
        )

    @property
    def dimension(self) -> int:
        """The campaign's dimension (2 or 3), set by prepare()."""
        return getattr(self, "_dimension", 2)

    def prepare(self, ds):
        self._pending = []  # (case, LocalSlopes, Plateau), filled by compute_case, stored by finish
        self._dimension = campaign_dimension(ds)
        return super().prepare(ds)

    def compute_case(self, case, sub, shared):
        E = np.asarray(sub["energy"].transpose("realization", "tau").values, dtype=float)
        ls = ensemble_local_slopes(shared.tau, E, self.width, self.min_points)
        pl = find_plateau(ls, self.k, self.min_span)
        self._pending.append((case, ls, pl))
        out = ls.to_dataset()
        out.attrs = {}
        out["smoothing_width"] = ((), ls.width)
        for name, value in pl.as_dict().items():
            out[name] = ((), value)
        for name, var in out.data_vars.items():
            var.attrs = {"long_name": _LONG_NAMES[name], "units": "1"}
        return out

    def finish(self, ds, per_case):
        objects, self._pending = self._pending, []
        return {"objects": objects}

    def summary_rows(self, case):
        pl = self.plateau(case)
        if pl is None:
            return []
        r = case.get("restitution")
        paper = PAPER["decay_exponent"].get(round(float(r), 6)) if r is not None else None
        paper_txt = "-" if paper is None else f"{paper:.3f} +- {PAPER['decay_exponent_err']}"
        if self.dimension != 2:  # the paper's exponents are 2D
            paper_txt = prediction_text(self.dimension)
        method = f"alpha(tau) flat within {pl.k:g} s.e., smoothing {self.width / _DECADE:.2g} decade"
        if not pl.found:
            return [(f"local-slope plateau ({method})", f"none: {pl.reason}", paper_txt)]
        return [
            (f"local-slope plateau tau range ({method})", f"{pl.tau_min:.3g}-{pl.tau_max:.3g}", "-"),
            (
                "plateau exponent -alpha (jackknife error)",
                f"{format_value(pl.exponent, '.3f')} +- {format_value(pl.err, '.3f')} "
                f"(flat to {format_value(pl.spread, '.3f')})",
                paper_txt,
            ),
        ]
