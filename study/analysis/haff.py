"""E(tau) against Haff's law, Eq. (3), and the normalised collision rate against sqrt(E) (S. Luding,
C. R. Physique 3 (2002) 153-161, Sec. 3.1, Fig. 2)."""

from __future__ import annotations

import math

import numpy as np

from solver.scene import enskog_rate, haff_energy
from study.analysis.base import Analysis, result
from study.analysis.curves import persistent_crossing
from study.analysis.dimension import campaign_dimension
from study.analysis.tables import PAPER, format_value
from study.stats import count_finite, nanmean, nanstd, sem


def interval_mean_haff_rate(tau: np.ndarray) -> np.ndarray:
    """Mean of the Haff collision rate ``t_E(0)/t_n = 1/(1 + tau)`` over each sample interval.

    ``collision_rate`` is the mean rate since the previous sample (the runner's definition), so it is
    compared with the interval mean ``ln((1 + tau_k)/(1 + tau_{k-1})) / (tau_k - tau_{k-1})``
    (tau_{-1} = 0) of the homogeneous-cooling rate sqrt(E_Haff) = 1/(1 + tau), Eq. (3), not with its
    end-point value.
    """
    tau = np.asarray(tau, dtype=float)
    prev = np.concatenate([[0.0], tau[:-1]])
    dt = tau - prev
    with np.errstate(invalid="ignore", divide="ignore"):
        m = (np.log1p(tau) - np.log1p(prev)) / dt
    return np.where(dt > 0, m, 1.0 / (1.0 + tau))


def initial_collision_time(sub) -> float:
    """t_E(0) of a case in s: the run files' ``t_E0``, else the Enskog rate of the scene (Sec. 3.1)."""
    if "t_E0" in sub.coords:
        v = np.asarray(sub["t_E0"].values, dtype=float)
        if np.all(np.isfinite(v)):
            return float(v[0])
    nu = float(sub["packing_fraction"].values[0])
    vbar = float(sub["vbar0"].values[0]) if "vbar0" in sub.coords else 0.1444
    d = float(sub["diameter"].values[0]) if "diameter" in sub.coords else 1e-3
    return 1.0 / enskog_rate(nu, vbar, d)


class HaffComparison(Analysis):
    """Ensemble E(tau) against Haff's law ``E = (1 + tau)^-2`` (Eq. (3)) and the normalised
    collision rate ``t_E(0)/t_n`` against ``sqrt(E)`` (Fig. 2).

    The departure from homogeneous cooling is the smallest tau from which the relative deviation
    ``|<E>/E_Haff - 1|`` of the ensemble-mean energy exceeds ``threshold`` at all later samples
    (:func:`persistent_crossing`, interpolated in log tau). Its spread is the standard deviation of
    the same quantity for the single realizations. The rate variables need ``collision_rate``.

    Parameters
    ----------
    threshold : float
        Relative deviation that counts as departure (default 0.05, i.e. 5 %).
    """

    requires = {"energy": "energy"}

    def __init__(self, threshold: float = 0.05):
        if not threshold > 0:
            raise ValueError(f"HaffComparison.threshold = {threshold!r} is invalid: allowed > 0")
        self.threshold = float(threshold)

    energy_mean = result("energy_mean", "Ensemble-mean E(tau) per case (DataArray: case dims, tau).")
    energy_sem = result("energy_sem")
    departure_tau = result(
        "departure_tau", "tau of departure from homogeneous cooling per case (DataArray over case dims)."
    )
    departure_tau_spread = result("departure_tau_spread")
    rate_mean = result(
        "rate_mean", "Ensemble-mean normalised collision rate t_E(0)/t_n per case (needs ``collision_rate``)."
    )
    t_E_inv0 = result("t_E_inv0", "Initial Enskog collision rate t_E(0)^-1 in s^-1 per case.")

    def prepare(self, ds):
        shared = super().prepare(ds)
        self._dimension = campaign_dimension(ds)  # tau and t_E(0) of the run files follow it (Scene)
        shared.haff = haff_energy(shared.tau)
        shared.haff_rate = interval_mean_haff_rate(shared.tau)
        return shared

    def compute_case(self, case, sub, shared):
        import xarray as xr

        tau, haff = shared.tau, shared.haff
        E = np.asarray(sub["energy"].transpose("realization", "tau").values, dtype=float)
        Em = nanmean(E)
        dev = Em / haff - 1.0
        dep = persistent_crossing(tau, np.abs(dev), self.threshold)
        dep_r = np.array([persistent_crossing(tau, np.abs(e / haff - 1.0), self.threshold) for e in E])
        t_E0 = initial_collision_time(sub)
        data = {
            "energy_mean": ("tau", Em, {"long_name": "ensemble-mean E = K/K0", "units": "1"}),
            "energy_sem": ("tau", sem(E), {"long_name": "standard error of the mean E"}),
            "energy_haff": ("tau", haff, {"long_name": "Haff's law (1 + tau)^-2, Eq. (3)"}),
            "energy_deviation": ("tau", dev, {"long_name": "<E>/E_Haff - 1"}),
            "n_realizations": ("tau", count_finite(E), {"long_name": "realizations with data"}),
            "departure_tau": (
                (),
                dep,
                {
                    "long_name": "tau from which |<E>/E_Haff - 1| > threshold persistently",
                    "threshold": self.threshold,
                },
            ),
            "departure_tau_spread": (
                (),
                float(nanstd(dep_r[None, :], axis=1)[0]) if dep_r.size > 1 else math.nan,
                {"long_name": "std of the single-realization departure tau"},
            ),
            "t_E_inv0": ((), 1.0 / t_E0, {"long_name": "initial Enskog rate t_E(0)^-1", "units": "s-1"}),
        }
        if "collision_rate" in sub:
            data.update(self._rate_variables(sub, t_E0, Em, shared))
        return xr.Dataset(data, coords={"tau": tau})

    def _rate_variables(self, sub, t_E0: float, Em: np.ndarray, shared) -> dict:
        """t_E(0)/t_n of the case against the interval mean of sqrt(E_Haff), Eq. (3) (Fig. 2, right)."""
        tau, haff_rate = shared.tau, shared.haff_rate
        R = np.asarray(sub["collision_rate"].transpose("realization", "tau").values, float)
        Rn = R * t_E0
        Rm = nanmean(Rn)
        return {
            "rate_mean": ("tau", Rm, {"long_name": "ensemble-mean t_E(0)/t_n (interval mean)"}),
            "rate_sem": ("tau", sem(Rn), {"long_name": "standard error of t_E(0)/t_n"}),
            "rate_haff": ("tau", haff_rate, {"long_name": "interval mean of sqrt(E_Haff) = 1/(1 + tau)"}),
            "rate_sqrt_energy": ("tau", np.sqrt(Em), {"long_name": "sqrt(<E>)"}),
            "rate_departure_tau": (
                (),
                persistent_crossing(tau, np.abs(Rm / haff_rate - 1.0), self.threshold),
                {"long_name": "tau from which |rate/rate_Haff - 1| > threshold persistently"},
            ),
        }

    def summary_rows(self, case):
        if getattr(self, "_dimension", 2) != 2:  # the paper's numbers are those of its 2D system
            return [
                (row[0], row[1], "- (the paper is 2D)" if i == 0 else f"{row[2]} (2D paper)")
                for i, row in enumerate(self._summary_rows_2d(case))
            ]
        return self._summary_rows_2d(case)

    def _summary_rows_2d(self, case):
        dep, spread = (self.case_value(v, case) for v in ("departure_tau", "departure_tau_spread"))
        ours = format_value(dep) + (
            f" +- {format_value(spread, '.2g')}" if format_value(spread) != "-" else ""
        )
        return [
            (
                "t_E^-1(0) [s^-1]",
                format_value(self.case_value("t_E_inv0", case), ".6g"),
                f"{PAPER['t_E_inv0']} (paper parameters)",
            ),
            (f"Haff departure tau ({100 * self.threshold:g} %)", ours, PAPER["haff_departure_tau"]),
        ]
