"""The analyses of a campaign: which ones run (:data:`ANALYSES`), with which options, and the file
``DIR/analysis.nc`` that holds their results.

To add an analysis, write its module (a subclass of :class:`study.analysis.base.Analysis`) and register
it with one line in :data:`ANALYSES`; it then runs whenever the ensemble has the variables it requires,
its results join ``analysis.nc`` (variables prefixed by its name) and its rows join the table.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

from solver.atomic import atomic_path
from study import layout
from study.analysis.base import Analysis
from study.analysis.cluster_sizes import ClusterSizes
from study.analysis.clusters import ClusterGrowth
from study.analysis.collision_counts import CollisionCountDistribution
from study.analysis.decay import DecayExponent
from study.analysis.dimension import campaign_dimension
from study.analysis.finite_size import DEFAULT_WINDOWS, FiniteSize
from study.analysis.flow import FlowEnergy
from study.analysis.haff import HaffComparison
from study.analysis.local_slopes import LocalExponent
from study.analysis.order import BondOrder
from study.analysis.pair_correlation import PairCorrelation
from study.analysis.tables import format_table, realization_counts, summary_rows
from study.analysis.tc_fraction import TCElasticFraction
from study.analysis.velocity import VelocityDistribution
from study.analysis.window_maps import FitWindowMap

ANALYSIS_FILE = layout.ANALYSIS_FILE


@dataclasses.dataclass(frozen=True)
class AnalysisOptions:
    """Options of the campaign's analyses (the ``[analysis]`` table of the spec, see
    :meth:`from_table`)."""

    #: Haff departure threshold (relative deviation from Eq. (3)) of 'haff' and of the decay window.
    threshold: float = 0.05
    #: Threshold of the second Haff comparison, 'haff_strong'.
    strong_threshold: float = 0.5
    #: (tau_min, tau_max) of the energy-decay fit; None: the rule of DecayExponent.
    decay_window: tuple[float, float] | None = None
    #: Full width of the local-slope smoothing window in decades of tau ('slopes'; study.slopes).
    slope_width_decades: float = 0.5
    #: Plateau tolerance of 'slopes' in pooled seed errors (study.slopes.find_plateau).
    plateau_k: float = 3.0
    #: Window edges in tau of 'windows'; None: 1-2-4 per decade from tau = 1 to the last tau with data.
    window_edges: tuple[float, ...] | None = None

    @property
    def slope_width(self) -> float:
        """The smoothing width in ln tau (study.slopes' unit)."""
        return self.slope_width_decades * math.log(10.0)

    @classmethod
    def from_table(cls, table: dict) -> AnalysisOptions:
        """Options from a validated ``[analysis]`` table (its ``haff_threshold`` is ``threshold``)."""
        kw = {"threshold": table["haff_threshold"]} if "haff_threshold" in table else {}
        keys = ("strong_threshold", "decay_window", "slope_width_decades", "plateau_k", "window_edges")
        kw.update({k: table[k] for k in keys if k in table})
        return cls(**kw)


#: name -> factory of the analysis from the options, in the order of analysis.nc and of the table.
#: An analysis runs when the ensemble has every variable it requires.
ANALYSES: dict[str, Callable[[AnalysisOptions], Analysis]] = {
    "haff": lambda o: HaffComparison(threshold=o.threshold),
    "haff_strong": lambda o: HaffComparison(threshold=o.strong_threshold),
    "decay": lambda o: DecayExponent(*(o.decay_window or (None, None)), threshold=o.threshold),
    "clusters": lambda o: ClusterGrowth(),
    "rdf": lambda o: PairCorrelation(),
    "pc": lambda o: CollisionCountDistribution(),
    "slopes": lambda o: LocalExponent(width=o.slope_width, k=o.plateau_k),
    "windows": lambda o: FitWindowMap(edges=o.window_edges, threshold=o.threshold),
    "cluster_sizes": lambda o: ClusterSizes(),
    "flow": lambda o: FlowEnergy(threshold=o.threshold),
    "order": lambda o: BondOrder(),
    "tc_elastic": lambda o: TCElasticFraction(),
    "velocity": lambda o: VelocityDistribution(),
    "finite_size": lambda o: FiniteSize(
        windows=(o.decay_window,) + tuple(w for w in DEFAULT_WINDOWS if w != tuple(o.decay_window))
        if o.decay_window
        else DEFAULT_WINDOWS,
        width=o.slope_width,
    ),
}


#: CF attributes of analysis.nc, in one place (the analyses' modules set what they know; this table
#: completes it, so that every variable has ``units`` and ``long_name``; see :func:`cf_attributes`).
#: Variables of these analyses whose unit is "1" (dimensionless) but that their module leaves without
#: ``units``: energies are in K(0), rates in t_E(0)^-1, times are reduced times tau, lengths in d.
DIMENSIONLESS: dict[str, tuple[str, ...]] = {
    "haff": (
        "energy_mean",
        "energy_sem",
        "energy_haff",
        "energy_deviation",
        "n_realizations",
        "departure_tau",
        "departure_tau_spread",
        "rate_mean",
        "rate_sem",
        "rate_haff",
        "rate_sqrt_energy",
        "rate_departure_tau",
    ),
    "decay": (
        "exponent",
        "exponent_err",
        "fit_err",
        "intercept",
        "tau_window_min",
        "tau_window_max",
        "n_points",
        "n_seeds",
        "exponent_realizations",
    ),
    "clusters": tuple(
        f"{q}{s}"
        for q in ("mean_size", "max_size")
        for s in ("", "_std", "_sem", "_initial", "_peak", "_peak_tau")
    ),
    "rdf": ("g_mean", "g_sem", "peaks", "late_peaks", "late_tau"),
}
DIMENSIONLESS["haff_strong"] = DIMENSIONLESS["haff"]
#: Attributes that replace the module's (a unit string that is not UDUNITS, a vaguer long name).
OVERRIDES: dict[str, dict[str, str]] = {
    "rdf_peaks": {"units": "1", "long_name": "positions of the first peaks of g, in units of the diameter d"},
    "rdf_late_peaks": {"long_name": "positions of the first peaks of g at the last tau with data, in d"},
}
#: The analyses' own coordinates that their modules leave without attributes.
COORD_ATTRS: dict[str, dict[str, str]] = {
    "seed_index": {"units": "1", "long_name": "index of a realization (seed) within its case"},
    "g_tau": {"units": "1", "long_name": "reduced time tau of the g(r/d) curves"},
    "peak": {"units": "1", "long_name": "peak of g: 1 (first), 2, 3"},
}


def analysis_options(directory) -> dict:
    """The ``[analysis]`` table of ``directory/campaign.toml`` (empty if none), validated."""
    path = Path(directory) / layout.SPEC_COPY
    if not path.exists():
        return {}
    from study.spec import tomllib, validate_analysis_options

    with open(path, "rb") as f:
        table = tomllib.load(f).get("analysis", {})
    return validate_analysis_options(table, source=str(path))


def run_analyses(ds, options: AnalysisOptions | None = None, **kw) -> dict[str, Analysis]:
    """All analyses of :data:`ANALYSES` that the ensemble's variables allow, computed: name -> object.

    ``options`` (or its fields as keywords): ``threshold`` and ``strong_threshold``, the Haff departure
    thresholds (the second is reported as 'haff_strong'); ``decay_window``, (tau_min, tau_max) of the
    energy-decay fit, else its rule; ``slope_width_decades`` and ``plateau_k`` of the local slopes
    ('slopes'); ``window_edges`` of the window map ('windows'). An ensemble that mixes 2D and 3D runs
    is refused (:func:`study.analysis.dimension.campaign_dimension` names the runs of each).
    """
    campaign_dimension(ds)
    if options is None:
        fields = {f.name for f in dataclasses.fields(AnalysisOptions)}
        unknown = sorted(set(kw) - fields)
        if unknown:
            raise ValueError(
                f"run_analyses: unknown option(s) {', '.join(unknown)}; allowed: {', '.join(sorted(fields))}"
            )
        options = AnalysisOptions(**kw)
    elif kw:
        raise ValueError(f"run_analyses: give either options or keywords, not both ({', '.join(kw)})")
    out: dict[str, Analysis] = {}
    for name, build in ANALYSES.items():
        obj = build(options)
        if not obj.missing(ds):
            out[name] = obj.compute(ds)
    return out


def run_campaign_analyses(ds, directory) -> dict[str, Analysis]:
    """:func:`run_analyses` with the options of the campaign's ``[analysis]`` table."""
    return run_analyses(ds, AnalysisOptions.from_table(analysis_options(directory)))


def analysis_dataset(results: dict[str, Analysis], ensemble=None):
    """One Dataset of all results, variables prefixed by the analysis name (``haff_energy_mean``).

    Every variable keeps the attributes its analysis gives it, completed by :func:`cf_attributes`
    (with the ensemble the results come from, if given: its coordinates' attributes and bounds)."""
    import xarray as xr

    parts = []
    for name, obj in results.items():
        r = obj.results
        parts.append(r.rename({v: f"{name}_{v}" for v in r.data_vars}))
    # the global attributes are replaced by the file's own; the variables' are set below
    ds = xr.merge(parts, compat="override", join="outer", combine_attrs="drop_conflicts")
    ds.attrs = {}
    for name, obj in results.items():  # each analysis's own units / long_name
        r = obj.results
        for v in r.data_vars:
            ds[f"{name}_{v}"].attrs = dict(r[v].attrs)
        for c in r.coords:
            if c != "tau" and r[c].attrs:  # its own coordinates (flow_tau, wavenumber, ...)
                ds[c].attrs = dict(r[c].attrs)
    ds = cf_attributes(ds, results, ensemble)
    ds.attrs.update(
        {
            "Conventions": layout.CONVENTIONS,
            "title": "coolgas analysis against Luding, C. R. Physique 3 (2002) 153-161",
            "analyses": ", ".join(results),
        }
    )
    history = ensemble.attrs.get("history") if ensemble is not None else None
    if history:
        ds.attrs["history"] = str(history)
    return ds


def cf_attributes(ds, results: dict[str, Analysis], ensemble=None):
    """Complete the CF attributes of an analysis dataset (the one rule for all analyses).

    * case coordinates: those of the realization coordinates (:data:`study.ensemble.PARAMETER_ATTRS`);
    * coordinates shared with the ensemble (``tau``, ``separation``, ``count``, ``reduced_speed``,
      ``wavenumber``, ``cluster_size``, ...; same values): the ensemble's attributes where the
      analysis gives none, and the ensemble's CF bounds variable (``bounds`` attribute, Sec. 7.1);
    * :data:`COORD_ATTRS`, :data:`DIMENSIONLESS` (units "1") fill in what is missing;
      :data:`OVERRIDES` replace.
    """
    from study.ensemble import PARAMETER_ATTRS

    for name, attrs in PARAMETER_ATTRS.items():
        if name in ds.coords:
            ds[name].attrs = {**attrs, **ds[name].attrs}
    for name, attrs in COORD_ATTRS.items():
        if name in ds.coords:
            ds[name].attrs = {**attrs, **ds[name].attrs}
    for analysis, names in DIMENSIONLESS.items():
        if analysis in results:
            for local in names:
                full = f"{analysis}_{local}"
                if full in ds.variables and "units" not in ds[full].attrs:
                    ds[full].attrs["units"] = "1"
    for name, attrs in OVERRIDES.items():
        if name in ds.variables:
            ds[name].attrs.update(attrs)
    if ensemble is not None:
        import numpy as np

        for name in list(ds.coords):
            if name not in ensemble.coords or name in PARAMETER_ATTRS or ds[name].ndim != 1:
                continue
            ens = ensemble[name]
            if ens.dims != ds[name].dims or not np.array_equal(ens.values, ds[name].values):
                continue
            own = {k: v for k, v in ens.attrs.items() if k not in ("bounds", "coordinates")}
            ds[name].attrs = {**own, **ds[name].attrs}
            bounds = ens.attrs.get("bounds")
            if bounds and bounds in ensemble.variables and "realization" not in ensemble[bounds].dims:
                ds[bounds] = ensemble[bounds].variable.copy()
                ds[name].attrs["bounds"] = bounds
    return ds


def write_analysis(results: dict[str, Analysis], path, ensemble=None, program: str = "study analyze") -> Path:
    """Write :func:`analysis_dataset` atomically to ``path`` (:func:`solver.atomic.atomic_path`).

    ``history``: the lines of the ``analysis.nc`` it replaces (or else those of the ensemble), then
    a line for this analysis by ``program``."""
    from study.io import append_history, bounds_names, file_history

    path = Path(path)
    ds = analysis_dataset(results, ensemble)
    previous = file_history(path) or ds.attrs.get("history", "")
    ds.attrs["history"] = append_history(previous, f"{program}: {', '.join(results)} into {path.name}")
    for v in ds.variables.values():
        v.encoding = {}
    encoding = {name: {"_FillValue": None} for name in bounds_names(ds.variables) if name in ds.variables}
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
    return path


def analyze_campaign(directory) -> tuple[Path, str]:
    """Analyse the finished runs in ``directory``: write ``directory/analysis.nc`` and return
    ``(path, table_text)`` with our numbers beside the paper's."""
    from study.ensemble import open_ensemble

    directory = Path(directory)
    ds = open_ensemble(directory)
    results = run_campaign_analyses(ds, directory)
    out = write_analysis(results, directory / ANALYSIS_FILE, ensemble=ds)
    table = format_table(summary_rows(results), counts=realization_counts(ds))
    return out, table
