"""Velocity statistics beyond the paper: the Sonine coefficients a2, a3 of the distribution of the
reduced velocity c = v / v_T and the reduced-speed distribution P(c), against the kinetic theory of
the homogeneous cooling state in 2D or 3D (T. P. C. van Noije and M. H. Ernst, Granular Matter 1 (1998)
57). The Sonine polynomials and the Maxwellian depend on the dimension d (default 2)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from solver.probes import sonine_a2_theory
from study.analysis.base import Analysis, result
from study.analysis.curves import DEFAULT_TAUS, choose_taus
from study.analysis.dimension import campaign_dimension
from study.analysis.tables import format_value
from study.stats import count_finite, nanmean, sem

#: Default tau range of the homogeneous-regime averages of a2 and a3: from tau = 0.5 (the initial
#: Maxwellian has relaxed: a2 relaxes within a few collision times, and t_0 = 4 t_E(0)/(1 - r^2) is
#: 6 to 21 collision times for r = 0.6 to 0.9) to tau = 5 (the homogeneous regime: the paper's Haff
#: departure is at tau ~ 10-40).
HOMOGENEOUS_WINDOW = (0.5, 5.0)


def sonine_s2(x, d: int = 2):
    """Second Sonine polynomial ``S2(x) = x^2/2 - (d + 2) x/2 + d (d + 2)/8`` (x = c^2; the generalised
    Laguerre polynomial L_2^(d/2 - 1)): in 2D ``x^2/2 - 2 x + 1``, in 3D ``x^2/2 - 5 x/2 + 15/8``."""
    x = np.asarray(x, dtype=float)
    if d == 2:
        return 0.5 * x * x - 2.0 * x + 1.0
    return 0.5 * x * x - 0.5 * (d + 2) * x + d * (d + 2) / 8.0


def sonine_s3(x, d: int = 2):
    """Third Sonine polynomial ``S3(x) = -x^3/6 + (d + 4) x^2/4 - (d + 2)(d + 4) x/8 + d (d + 2)(d + 4)/48``
    (x = c^2; L_3^(d/2 - 1)): in 2D ``-x^3/6 + 3 x^2/2 - 3 x + 1``."""
    x = np.asarray(x, dtype=float)
    if d == 2:
        return -(x**3) / 6.0 + 1.5 * x * x - 3.0 * x + 1.0
    return -(x**3) / 6.0 + 0.25 * (d + 4) * x * x - (d + 2) * (d + 4) * x / 8.0 + d * (d + 2) * (d + 4) / 48.0


def maxwell_speed_pdf(c, d: int = 2):
    """The Maxwellian of the reduced speed, ``P(c) = 2 c^(d-1) exp(-c^2) / Gamma(d/2)`` (normalised on
    c >= 0): ``2 c exp(-c^2)`` in 2D, ``4 c^2 exp(-c^2) / sqrt(pi)`` in 3D."""
    c = np.asarray(c, dtype=float)
    if d == 2:
        return 2.0 * c * np.exp(-c * c)
    return 2.0 * c ** (d - 1) * np.exp(-c * c) / math.gamma(d / 2.0)


def sonine_speed_pdf(c, a2: float, a3: float = 0.0, d: int = 2):
    """The Sonine expansion of the speed distribution, ``P_M(c) [1 + a2 S2(c^2) + a3 S3(c^2)]`` with
    the Maxwellian of :func:`maxwell_speed_pdf` (van Noije & Ernst 1998; normalised, with
    <c^2> = d/2, for any a2, a3)."""
    c = np.asarray(c, dtype=float)
    x = c * c
    return maxwell_speed_pdf(c, d) * (1.0 + a2 * sonine_s2(x, d) + a3 * sonine_s3(x, d))


class VelocityDistribution(Analysis):
    """Sonine coefficients a2(tau), a3(tau) and P(c) per case, against the homogeneous cooling state.

    ``a2_mean``, ``a3_mean``: ensemble means over the seeds at each tau, with their standard errors.
    ``a2_homogeneous``, ``a3_homogeneous``: the homogeneous-regime values, each seed's mean over the
    samples with ``tau_window[0] <= tau <= tau_window[1]``, then the mean over the seeds (error: the
    standard error over the seeds, since samples of one run are correlated). ``a2_theory`` is
    :func:`solver.probes.sonine_a2_theory` (van Noije & Ernst 1998, first Sonine approximation, d the
    campaign's dimension, :func:`study.analysis.dimension.campaign_dimension`) at the case's
    restitution; ``a2_deviation`` = (a2_homogeneous - a2_theory) / a2_homogeneous_sem.
    The first Sonine approximation takes a3 = 0.

    ``distribution``: the ensemble-mean P(c) at chosen tau (coordinate ``velocity_tau``), to compare
    with the Maxwellian ``2 c exp(-c^2)`` and its first Sonine correction (:func:`sonine_speed_pdf`).

    Parameters
    ----------
    tau_window : (float, float)
        tau range of the homogeneous-regime averages (default :data:`HOMOGENEOUS_WINDOW`).
    taus : sequence of float, optional
        tau values of the P(c) curves (nearest samples); default
        :data:`~study.analysis.curves.DEFAULT_TAUS` within the data.
    n_taus : int
        Number of log-spaced P(c) curves when fewer than two default taus are inside the data.
    """

    requires = {"sonine_a2": "velocity", "sonine_a3": "velocity", "velocity_distribution": "velocity"}
    keep_attributes = True  # units and long_name reach analysis.nc

    @property
    def dimension(self) -> int:
        """The campaign's dimension (2 or 3), set by prepare()."""
        return getattr(self, "_dimension", 2)

    def __init__(
        self,
        tau_window: tuple[float, float] = HOMOGENEOUS_WINDOW,
        taus: Sequence[float] | None = None,
        n_taus: int = 4,
    ):
        lo, hi = (float(x) for x in tau_window)
        if not (0.0 <= lo < hi):
            raise ValueError(
                f"VelocityDistribution: tau_window = {tau_window!r} is invalid: allowed 0 <= lo < hi"
            )
        self.tau_window = (lo, hi)
        self.taus = None if taus is None else tuple(float(t) for t in taus)
        self.n_taus = int(n_taus)

    a2 = result("a2_mean", "Seed-mean a2 (case dims, tau).")
    a3 = result("a3_mean", "Seed-mean a3 (case dims, tau).")
    a2_homogeneous = result("a2_homogeneous", "a2 averaged over tau_window, then over seeds (case dims).")
    a2_theory = result("a2_theory", "van Noije & Ernst (1998) a2 at the case's restitution (case dims).")

    def prepare(self, ds):
        shared = super().prepare(ds)
        a2 = np.asarray(ds["sonine_a2"].transpose("realization", "tau").values, dtype=float)
        shared.picks = choose_taus(
            shared.tau, np.isfinite(a2).any(axis=0), self.taus, self.n_taus, DEFAULT_TAUS
        )
        shared.speed = np.asarray(ds["reduced_speed"].values, dtype=float)
        lo, hi = self.tau_window
        shared.window = (shared.tau >= lo) & (shared.tau <= hi)
        shared.dimension = campaign_dimension(ds)
        self._dimension = shared.dimension
        return shared

    def compute_case(self, case, sub, shared):
        import xarray as xr

        A2 = np.asarray(sub["sonine_a2"].transpose("realization", "tau").values, dtype=float)
        A3 = np.asarray(sub["sonine_a3"].transpose("realization", "tau").values, dtype=float)
        P = np.asarray(
            sub["velocity_distribution"].transpose("realization", "tau", "reduced_speed").values, dtype=float
        )
        w = shared.window
        hom = {}
        for name, A in (("a2", A2), ("a3", A3)):
            per_seed = nanmean(A[:, w], axis=1) if w.any() else np.full(A.shape[0], np.nan)
            hom[name] = (float(nanmean(per_seed)), float(sem(per_seed)), int(count_finite(per_seed)))
        dim = shared.dimension
        theory = sonine_a2_theory(float(case["restitution"]), dim) if "restitution" in case else math.nan
        a2h, a2s, n_seeds = hom["a2"]
        with np.errstate(invalid="ignore", divide="ignore"):
            dev = (a2h - theory) / a2s if a2s > 0 else math.nan
        one = {"units": "1"}
        lo, hi = self.tau_window
        win = f" over {lo:g} <= tau <= {hi:g}, then over the seeds"
        data = {
            "a2_mean": ("tau", nanmean(A2), {**one, "long_name": "Sonine coefficient a2, seed mean"}),
            "a2_sem": ("tau", sem(A2), {**one, "long_name": "standard error of the seed mean of a2"}),
            "a3_mean": ("tau", nanmean(A3), {**one, "long_name": "Sonine coefficient a3, seed mean"}),
            "a3_sem": ("tau", sem(A3), {**one, "long_name": "standard error of the seed mean of a3"}),
            "a2_homogeneous": ((), a2h, {**one, "long_name": "a2 averaged" + win}),
            "a2_homogeneous_sem": (
                (),
                a2s,
                {**one, "long_name": "standard error over the seeds of a2_homogeneous"},
            ),
            "a3_homogeneous": ((), hom["a3"][0], {**one, "long_name": "a3 averaged" + win}),
            "a3_homogeneous_sem": (
                (),
                hom["a3"][1],
                {**one, "long_name": "standard error over the seeds of a3_homogeneous"},
            ),
            "a2_theory": (
                (),
                theory,
                {
                    **one,
                    "long_name": f"a2 of the homogeneous cooling state, van Noije & Ernst (1998), {dim}D",
                },
            ),
            "a2_deviation": (
                (),
                dev,
                {**one, "long_name": "(a2_homogeneous - a2_theory) / a2_homogeneous_sem"},
            ),
            "tau_window_min": ((), lo, {**one, "long_name": "lower tau of the homogeneous-regime average"}),
            "tau_window_max": ((), hi, {**one, "long_name": "upper tau of the homogeneous-regime average"}),
            "n_window_samples": ((), int(w.sum()), {**one, "long_name": "samples in the tau window"}),
            "n_window_seeds": ((), n_seeds, {**one, "long_name": "seeds with data in the tau window"}),
            "distribution": (
                ("velocity_tau", "reduced_speed"),
                nanmean(P[:, shared.picks, :], axis=0),
                {**one, "long_name": "ensemble-mean probability density P(c) of the reduced speed"},
            ),
        }
        if "velocity_distribution_overflow" in sub:
            O = np.asarray(
                sub["velocity_distribution_overflow"].transpose("realization", "tau").values, float
            )
            data["distribution_overflow"] = (
                ("velocity_tau",),
                nanmean(O[:, shared.picks], axis=0),
                {**one, "long_name": "ensemble-mean fraction with c >= c_max"},
            )
        coords = {
            "tau": shared.tau,
            "velocity_tau": (
                "velocity_tau",
                shared.tau[shared.picks],
                {**one, "long_name": "tau of the P(c) curves (nearest samples)"},
            ),
            "reduced_speed": (
                "reduced_speed",
                shared.speed,
                {**one, "long_name": "reduced speed c = |v - u| / v_T (bin centre)"},
            ),
        }
        return xr.Dataset(data, coords=coords)

    def summary_rows(self, case):
        d = dict((tuple(c.items()), x) for c, x in self.per_case).get(tuple(case.items()))
        if d is None:
            return []
        lo, hi = self.tau_window
        rng = f"{lo:g} <= tau <= {hi:g}"

        def pm(v):
            return f"{format_value(d[v].values, '.3f')} +- {format_value(d[v + '_sem'].values, '.1g')}"

        return [
            (
                f"Sonine a2 ({rng})",
                pm("a2_homogeneous"),
                f"{format_value(d['a2_theory'].values, '.4f')} (vNE98)",
            ),
            (f"Sonine a3 ({rng})", pm("a3_homogeneous"), "0 (first Sonine approx.)"),
        ]
