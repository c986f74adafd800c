"""Flow against thermal energy, the shear and sound spectra, and the shear instability of the
homogeneous cooling state (probe ``flow``, :class:`solver.probes_structure.FlowProbe`)."""

from __future__ import annotations

import math

import numpy as np

from solver.scene import haff_energy
from study.analysis.base import Analysis, result
from study.analysis.curves import choose_taus, persistent_crossing
from study.analysis.dimension import campaign_dimension
from study.analysis.tables import format_value
from study.hydro import critical_wavelength, critical_wavenumber
from study.stats import nanmean, sem

#: tau values of the spectra (nearest samples within the data).
SPECTRUM_TAUS = (1.0, 10.0, 100.0, 1000.0)


def _at(tau: np.ndarray, y: np.ndarray, t: float) -> float:
    """y at tau = t, linear in log tau between the finite samples with tau > 0 (NaN outside)."""
    ok = np.isfinite(y) & (tau > 0)
    if not (math.isfinite(t) and t > 0 and ok.sum() >= 2):
        return math.nan
    lt = np.log(tau[ok])
    if not lt[0] <= math.log(t) <= lt[-1]:
        return math.nan
    return float(np.interp(math.log(t), lt, y[ok]))


class FlowEnergy(Analysis):
    """Flow energy against thermal energy, spectra, and the early departure from Haff's law.

    Per case, over the realizations (ensemble mean and standard error):

    * ``flow_energy`` and ``thermal_energy`` (fractions of K(0), ``flow + thermal = E``) beside E and
      Haff's law ``E_Haff = (1 + tau)^-2`` (Luding 2002, Eq. (3));
    * the ensemble-mean transverse (shear) and longitudinal (sound) spectra at a few tau, also in units
      of equipartition, ``spectrum / (E/2)`` (1 for a gas without flow), and S(k); for spheres (3D
      runs) equipartition is ``2E/3`` for the two shear components and ``E/3`` for sound
      (:class:`solver.probes3d.FlowProbe3`);
    * the critical wavenumber k_c d and wavelength lambda_c / d of the shear instability of the
      homogeneous cooling state (:func:`study.hydro.critical_wavenumber`);
    * the test of the early departure: at the tau where ``|<E>/E_Haff - 1|`` first exceeds
      ``threshold`` for good (:func:`persistent_crossing`, as :class:`HaffComparison`), the excess
      ``<E>/E_Haff - 1``, the flow energy ``<flow>/E_Haff`` and the thermal excess
      ``<thermal>/E_Haff - 1``. If the departure were flow energy, the flow term would equal the
      excess and the thermal excess would be ~0.
    """

    requires = {
        "energy": "energy",
        "flow_energy": "flow",
        "thermal_energy": "flow",
        "transverse_spectrum": "flow",
        "longitudinal_spectrum": "flow",
        "structure_factor": "flow",
    }
    keep_attributes = True

    flow_mean = result("flow_mean", "Ensemble-mean flow_energy(tau) per case.")
    thermal_mean = result("thermal_mean", "Ensemble-mean thermal_energy(tau) per case.")
    critical_wavenumber = result("critical_wavenumber", "k_c d of the shear instability per case.")
    departure_tau = result("departure_tau", "tau of the persistent departure from Haff's law per case.")

    def __init__(self, threshold: float = 0.05, taus=None):
        if not threshold > 0:
            raise ValueError(f"FlowEnergy.threshold = {threshold!r} is invalid: allowed > 0")
        self.threshold = float(threshold)
        self.taus = None if taus is None else tuple(float(t) for t in taus)

    @property
    def dimension(self) -> int:
        """The campaign's dimension (2 or 3), set by prepare()."""
        return getattr(self, "_dimension", 2)

    def prepare(self, ds):
        shared = super().prepare(ds)
        self._dimension = campaign_dimension(ds)
        shared.haff = haff_energy(shared.tau)
        T = np.asarray(ds["transverse_spectrum"].transpose("realization", "tau", "wavenumber").values)
        finite = np.isfinite(T).any(axis=(0, 2))
        shared.pick = choose_taus(shared.tau, finite, self.taus, 4, defaults=SPECTRUM_TAUS)
        shared.k = np.asarray(ds["wavenumber"].values, dtype=float)
        return shared

    def compute_case(self, case, sub, shared):
        import xarray as xr

        tau, haff, pick = shared.tau, shared.haff, shared.pick

        def series(v):
            return np.asarray(sub[v].transpose("realization", "tau").values, dtype=float)

        E, F, Th = series("energy"), series("flow_energy"), series("thermal_energy")
        Em, Fm, Tm = nanmean(E), nanmean(F), nanmean(Th)
        dev = Em / haff - 1.0
        dep = persistent_crossing(tau, np.abs(dev), self.threshold)
        nu = float(sub["packing_fraction"].values[0])
        r = float(sub["restitution"].values[0])
        dim = self.dimension
        kc, lc = critical_wavenumber(nu, r, dim), critical_wavelength(nu, r, dim)
        one = {"units": "1"}
        data = {
            "energy_mean": ("tau", Em, {**one, "long_name": "ensemble-mean E = K/K(0)"}),
            "energy_haff": ("tau", haff, {**one, "long_name": "Haff's law (1 + tau)^-2, Eq. (3)"}),
            "flow_mean": ("tau", Fm, {**one, "long_name": "ensemble-mean flow energy / K(0)"}),
            "flow_sem": ("tau", sem(F), {**one, "long_name": "standard error of the flow energy"}),
            "thermal_mean": ("tau", Tm, {**one, "long_name": "ensemble-mean thermal energy / K(0)"}),
            "thermal_sem": ("tau", sem(Th), {**one, "long_name": "standard error of the thermal energy"}),
            "excess": ("tau", dev, {**one, "long_name": "<E>/E_Haff - 1"}),
            "flow_over_haff": ("tau", Fm / haff, {**one, "long_name": "<flow energy>/E_Haff"}),
            "thermal_excess": ("tau", Tm / haff - 1.0, {**one, "long_name": "<thermal energy>/E_Haff - 1"}),
            "departure_tau": (
                (),
                dep,
                {
                    **one,
                    "long_name": "tau from which |<E>/E_Haff - 1| > threshold persistently",
                    "threshold": self.threshold,
                },
            ),
            "excess_at_departure": (
                (),
                _at(tau, dev, dep),
                {**one, "long_name": "<E>/E_Haff - 1 at the departure tau"},
            ),
            "flow_at_departure": (
                (),
                _at(tau, Fm / haff, dep),
                {**one, "long_name": "<flow energy>/E_Haff at the departure tau"},
            ),
            "thermal_excess_at_departure": (
                (),
                _at(tau, Tm / haff - 1.0, dep),
                {**one, "long_name": "<thermal energy>/E_Haff - 1 at the departure tau"},
            ),
            "critical_wavenumber": (
                (),
                kc,
                {
                    **one,
                    "long_name": "critical wavenumber k_c d of the HCS shear instability (study.hydro)",
                },
            ),
            "critical_wavelength": (
                (),
                lc,
                {**one, "long_name": "critical wavelength lambda_c / d = 2 pi / (k_c d)"},
            ),
        }
        dims = ("flow_tau", "wavenumber")
        half = Em[pick][:, None] / 2.0
        # equipartition per mode (solver/probes3d.py): E/2 each in 2D; 2E/3 (shear), E/3 (sound) in 3D
        share = {"transverse": half, "longitudinal": half}
        if dim == 3:
            share = {"transverse": Em[pick][:, None] * (2.0 / 3.0), "longitudinal": Em[pick][:, None] / 3.0}
        for v, short, what in (
            ("transverse_spectrum", "transverse", "shear (transverse) spectrum"),
            ("longitudinal_spectrum", "longitudinal", "sound (longitudinal) spectrum"),
            ("structure_factor", "structure_factor", "static structure factor S(k)"),
        ):
            X = np.asarray(sub[v].transpose("realization", "tau", "wavenumber").values, dtype=float)[:, pick]
            m = nanmean(X)
            data[short] = (dims, m, {**one, "long_name": f"ensemble-mean {what} at the flow_tau"})
            if short != "structure_factor":
                data[f"{short}_equipartition"] = (
                    dims,
                    m / share[short],
                    {
                        **one,
                        "long_name": f"{what} / ({'<E>/2' if dim == 2 else 'its 3D share of <E>'}): "
                        "mode energy in units of equipartition",
                    },
                )
        coords = {
            "tau": tau,
            "flow_tau": ("flow_tau", tau[pick], {"units": "1", "long_name": "tau of the spectra"}),
            "wavenumber": ("wavenumber", shared.k, {"units": "1", "long_name": "wavenumber k d"}),
        }
        return xr.Dataset(data, coords=coords)

    def summary_rows(self, case):
        def v(name, spec=".3g"):
            return format_value(self.case_value(name, case), spec)

        return [
            (
                "shear instability k_c d (lambda_c / d)",
                f"{v('critical_wavenumber')} ({v('critical_wavelength')})",
                "linear hydrodynamics (study/hydro.py)",
            ),
            (
                f"at the Haff departure tau = {v('departure_tau')}: E/E_Haff - 1, flow/E_Haff, "
                "thermal/E_Haff - 1",
                f"{v('excess_at_departure', '.3f')}, {v('flow_at_departure', '.3f')}, "
                f"{v('thermal_excess_at_departure', '.3f')}",
                "README: 'flow energy' (not measured)",
            ),
        ]
