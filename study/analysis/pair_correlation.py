"""Ensemble-mean pair correlation g(r/d) at chosen tau and its first peaks (S. Luding, C. R. Physique 3
(2002) 153-161, Sec. 3.2, Fig. 4)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from study.analysis.base import Analysis, result
from study.analysis.curves import choose_taus
from study.analysis.dimension import campaign_dimension, crystal_peaks_text
from study.analysis.tables import PAPER, format_value
from study.stats import nanmean, sem


def find_peaks_refined(
    x: np.ndarray, y: np.ndarray, n_peaks: int, prominence: float, min_distance: float
) -> np.ndarray:
    """First ``n_peaks`` peak positions of y(x) (uniform x), parabola-refined; NaN-padded."""
    from scipy.signal import find_peaks

    out = np.full(n_peaks, np.nan)
    ok = np.isfinite(y)
    if ok.sum() < 3:
        return out
    y = np.where(ok, y, 0.0)
    dx = float(x[1] - x[0])
    peaks, _ = find_peaks(y, prominence=prominence, distance=max(1, int(round(min_distance / dx))))
    for n, i in enumerate(peaks[:n_peaks]):
        shift = 0.0
        if 0 < i < y.size - 1:
            den = y[i - 1] - 2.0 * y[i] + y[i + 1]
            if den < 0:
                shift = float(np.clip(0.5 * (y[i - 1] - y[i + 1]) / den, -0.5, 0.5))
        out[n] = x[i] + shift * dx
    return out


class PairCorrelation(Analysis):
    """Ensemble-mean g(r/d) at chosen tau and the positions of its first peaks (Sec. 3.2, Fig. 4).

    Peaks are local maxima of the ensemble-mean g with prominence >= ``prominence`` and at least
    ``min_distance`` (in d) apart (``scipy.signal.find_peaks``), refined by a parabola through the
    three bins around the maximum. A triangular crystal has them at 1, sqrt(3), 2.

    Parameters
    ----------
    taus : sequence of float, optional
        tau values (nearest samples are used); default
        :data:`~study.analysis.curves.DEFAULT_TAUS` (see :func:`~study.analysis.curves.choose_taus`).
    n_taus, n_peaks : int
    prominence : float
        Minimum peak prominence in units of g (default 0.2).
    min_distance : float
        Minimum peak distance in d (default 0.15; sqrt(3) and 2 are 0.27 apart).
    """

    requires = {"g": "rdf"}

    def __init__(
        self,
        taus: Sequence[float] | None = None,
        n_taus: int = 5,
        n_peaks: int = 3,
        prominence: float = 0.2,
        min_distance: float = 0.15,
    ):
        self.taus = None if taus is None else tuple(float(t) for t in taus)
        self.n_taus = int(n_taus)
        self.n_peaks = int(n_peaks)
        self.prominence = float(prominence)
        self.min_distance = float(min_distance)

    g = result("g_mean", "Ensemble-mean g (case dims, g_tau, separation).")
    peaks = result("peaks", "First peak positions in d (case dims, g_tau, peak).")
    late_peaks = result("late_peaks", "First peak positions at the last tau with data (case dims, peak).")

    @property
    def dimension(self) -> int:
        """The campaign's dimension (2 or 3), set by prepare()."""
        return getattr(self, "_dimension", 2)

    def prepare(self, ds):
        shared = super().prepare(ds)
        self._dimension = campaign_dimension(ds)
        shared.sep = np.asarray(ds["separation"].values, dtype=float)
        g_all = ds["g"].transpose("realization", "tau", "separation").values.astype(float)
        finite = np.any(np.isfinite(g_all).all(axis=2), axis=0)
        shared.picks = choose_taus(shared.tau, finite, self.taus, self.n_taus)
        shared.last = int(np.flatnonzero(finite)[-1]) if finite.any() else -1
        return shared

    def _peaks(self, sep, g):
        return find_peaks_refined(sep, g, self.n_peaks, self.prominence, self.min_distance)

    def compute_case(self, case, sub, shared):
        import xarray as xr

        tau, sep, picks, last = shared.tau, shared.sep, shared.picks, shared.last
        G = sub["g"].transpose("realization", "tau", "separation").values.astype(float)
        gm = nanmean(G[:, picks, :], axis=0)
        peaks = np.array([self._peaks(sep, g) for g in gm]).reshape(len(picks), self.n_peaks)
        glast = nanmean(G[:, last, :], axis=0) if last >= 0 else np.full(sep.size, np.nan)
        data = {
            "g_mean": (("g_tau", "separation"), gm, {"long_name": "ensemble-mean g(r/d)"}),
            "g_sem": (("g_tau", "separation"), sem(G[:, picks, :], axis=0), {"long_name": "sem of g"}),
            "peaks": (
                ("g_tau", "peak"),
                peaks,
                {"long_name": "first peak positions of g", "units": "1 (r/d)"},
            ),
            "late_peaks": (
                ("peak",),
                self._peaks(sep, glast),
                {"long_name": "peak positions at the last tau"},
            ),
            "late_tau": ((), float(tau[last]) if last >= 0 else math.nan, {"long_name": "tau of late_peaks"}),
        }
        coords = {"g_tau": tau[picks], "separation": sep, "peak": np.arange(1, self.n_peaks + 1)}
        return xr.Dataset(data, coords=coords)

    def summary_rows(self, case):
        pk = self.case_value("late_peaks", case)
        return [
            (
                f"g(r/d) peaks at tau {format_value(self.case_value('late_tau', case))}",
                ", ".join(format_value(p, ".3f") for p in pk),
                PAPER["g_peaks"] if self.dimension == 2 else crystal_peaks_text(),
            )
        ]
