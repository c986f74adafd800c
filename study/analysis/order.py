"""Bond-orientational order against tau: the crystalline cores of S. Luding, C. R. Physique 3 (2002)
153-161, Fig. 3, made quantitative (probe ``order``): psi6 of disks
(:class:`solver.probes_structure.OrderProbe`) or, for spheres, Steinhardt's q6 with the q6.q6 bond
criterion (:class:`solver.probes3d.OrderProbe3`)."""

from __future__ import annotations

import math

import numpy as np

from study.analysis.base import Analysis, result
from study.analysis.tables import format_value
from study.stats import nanmean, sem


class BondOrder(Analysis):
    """Ensemble mean and standard error of ``psi6_mean`` (the mean ``|psi6_j|``, Nelson & Halperin,
    Phys. Rev. B 19 (1979) 2457), ``psi6_global`` and ``crystalline_fraction`` (fraction of disks with
    ``|psi6_j| > threshold`` and at least ``min_neighbours`` neighbours within the cutoff), per case.

    The threshold, the minimum neighbour count and the cutoff are read from the attributes of the
    ensemble's ``crystalline_fraction`` (the probe options of the runs) and kept as attributes of the
    results. Summary numbers: the values at the last tau with data and the maximum of the crystalline
    fraction with its tau.

    Spheres (3D runs, variables ``q6_mean``, ``q6_global``): the same with Steinhardt's q6 (Steinhardt,
    Nelson & Ronchetti, Phys. Rev. B 28 (1983) 784) in place of psi6, results ``q6_mean``, ``q6_global``,
    and the crystalline fraction of spheres with at least ``min_neighbours`` solid-like bonds
    (q6.q6 > threshold; ten Wolde, Ruiz-Montero & Frenkel, Faraday Discuss. 104 (1996) 93).
    """

    requires = {"psi6_mean": "order", "crystalline_fraction": "order"}
    keep_attributes = True
    #: probe variable -> short name of its results
    SHORT = {"psi6_mean": "psi6_mean", "psi6_global": "psi6_global", "crystalline_fraction": "crystalline"}

    #: the same for spheres (3D runs)
    SHORT_3D = {"q6_mean": "q6_mean", "q6_global": "q6_global", "crystalline_fraction": "crystalline"}
    REQUIRES_3D = {"q6_mean": "order", "crystalline_fraction": "order"}

    @property
    def order_parameter(self) -> str:
        """ "psi6" (disks) or "q6" (spheres): set by prepare() from the variables of the ensemble."""
        return getattr(self, "_order_parameter", "psi6")

    psi6 = result("psi6_mean", "Ensemble-mean psi6_mean(tau) per case.")
    q6 = result("q6_mean", "Ensemble-mean q6_mean(tau) per case (spheres).")

    def missing(self, ds):
        if "q6_mean" in ds:
            return [v for v in self.REQUIRES_3D if v not in ds]
        return super().missing(ds)

    def check(self, ds):
        if "q6_mean" in ds:
            for var in self.missing(ds):
                raise ValueError(
                    f"{type(self).__name__} needs the variable {var!r} (written by probe 'order')"
                )
            return
        super().check(ds)

    @property
    def local_name(self) -> str:
        """The result of the mean local order: ``psi6_mean`` or ``q6_mean``."""
        return f"{self.order_parameter}_mean"

    crystalline = result("crystalline", "Ensemble-mean crystalline_fraction(tau) per case.")

    def prepare(self, ds):
        shared = super().prepare(ds)
        if "q6_mean" in ds:
            self._order_parameter = "q6"
        a = ds["crystalline_fraction"].attrs
        shared.options = {
            k: a[k] for k in ("threshold", "min_neighbours", "cutoff") if k in a and np.ndim(a[k]) == 0
        }
        self._options = dict(shared.options)
        return shared

    @property
    def options(self) -> dict:
        """``threshold``, ``min_neighbours``, ``cutoff`` of the order probe (as far as the files say)."""
        return dict(self.stored("options"))

    def finish(self, ds, per_case):
        return {"options": self._options}

    def compute_case(self, case, sub, shared):
        import xarray as xr

        tau = shared.tau
        data = {}
        for v, short in (self.SHORT_3D if self.order_parameter == "q6" else self.SHORT).items():
            if v not in sub:
                continue
            X = np.asarray(sub[v].transpose("realization", "tau").values, dtype=float)
            m = nanmean(X)
            attrs = {"units": "1", "long_name": f"ensemble mean of {v}"}
            if v == "crystalline_fraction":
                attrs.update(
                    {k: (float(x) if k != "min_neighbours" else int(x)) for k, x in shared.options.items()}
                )
            data[short] = ("tau", m, attrs)
            data[f"{short}_sem"] = ("tau", sem(X), {"units": "1", "long_name": f"standard error of {v}"})
            ok = np.flatnonzero(np.isfinite(m))
            data[f"{short}_last"] = (
                (),
                float(m[ok[-1]]) if ok.size else math.nan,
                {"units": "1", "long_name": f"ensemble mean of {v} at the last tau with data"},
            )
        m = data["crystalline"][1]
        ok = np.flatnonzero(np.isfinite(m) & (tau > 0))
        k = int(ok[np.argmax(m[ok])]) if ok.size else -1
        data["crystalline_peak"] = (
            (),
            float(m[k]) if k >= 0 else math.nan,
            {"units": "1", "long_name": "maximum of the ensemble-mean crystalline fraction"},
        )
        data["crystalline_peak_tau"] = (
            (),
            float(tau[k]) if k >= 0 else math.nan,
            {"units": "1", "long_name": "tau of that maximum"},
        )
        ok = np.flatnonzero(np.isfinite(m))
        data["last_tau"] = (
            (),
            float(tau[ok[-1]]) if ok.size else math.nan,
            {"units": "1", "long_name": "last tau with data"},
        )
        return xr.Dataset(data, coords={"tau": tau})

    def summary_rows(self, case):
        o = self.options
        if self.order_parameter == "q6":
            crit = f">= {o.get('min_neighbours', '?')} bonds with q6.q6 > {o.get('threshold', '?')}"
        else:
            crit = f"|psi6| > {o.get('threshold', '?')}, >= {o.get('min_neighbours', '?')} neighbours"
        v = self.case_value
        loc = self.local_name
        return [
            (
                f"{loc}, crystalline fraction ({crit}) at tau = {format_value(v('last_tau', case))}",
                f"{format_value(v(loc + '_last', case))}, {format_value(v('crystalline_last', case))}",
                "crystalline cores late (Fig. 3)",
            ),
            (
                "crystalline fraction: peak (tau of peak)",
                f"{format_value(v('crystalline_peak', case))} "
                f"({format_value(v('crystalline_peak_tau', case))})",
                "-",
            ),
        ]
