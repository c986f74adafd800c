"""Ensemble: the finished per-run files of a campaign, merged along ``realization``.

``open_ensemble(dir)`` reads every complete ``dir/runs/<run_id>.nc`` (global attribute
``complete = 1``, written by :func:`study.io.write_run`; others are skipped and listed in the
attribute ``skipped_incomplete_files``) into memory (no dask: each file
is opened, loaded and closed, then the runs are concatenated) and returns one ``xarray.Dataset``
with dimension ``realization``. The run parameters are coordinates on that dimension
(``restitution``, ``n_particles``, ``packing_fraction``, ``dimension``, ``seed`` and the other scalar
scene fields, ``run_id``, ``t_E0``), and the realizations are indexed by them (a ``pandas.MultiIndex`` on
``realization``, :func:`index_realizations`), so that::

    ds.sel(restitution=0.9)                  # the runs with r = 0.9
    ds.sel(restitution=0.9, seed=1)          # one run
    ds.sel(dimension=3)                      # the runs of spheres (2: disks)
    ds.groupby("restitution").mean()         # ensemble means per r
    ds.unstack("realization")                # the parameter hypercube
    ds.run_id                                # the run ids, still along realization

work as an xarray user expects. ``merge_campaign(dir)`` writes the same dataset to
``dir/ensemble.nc`` (atomically, :func:`solver.atomic.atomic_path`) with the parameters as plain
coordinates (netCDF cannot store a MultiIndex); ``index_realizations(xr.open_dataset(path))``
indexes it again.

Runs must agree on the tau grid, the variables (probes) and the non-tau coordinates
(``separation``, ``count``); otherwise a ``ValueError`` names the runs of each group — runs are never
aligned silently. Per-particle variables (the snapshot probe's ``snapshot_*`` on dimensions
``snapshot``/``particle``) stay in the run files: they differ in size between runs and are pictures,
not ensemble statistics (the report reads them from the run files).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from solver.atomic import atomic_path
from study import layout

#: Realization coordinates that must be present in every run file (global attributes).
REQUIRED_PARAMETERS = ("restitution", "n_particles", "packing_fraction", "seed")
#: Realization coordinates with the value a run file gets when it lacks the attribute: ``dimension``
#: (files written before scenes had a dimension are 2D).
DEFAULTED_PARAMETERS = {"dimension": 2}
#: Further scalar global attributes copied onto ``realization`` when present.
OPTIONAL_PARAMETERS = ("tc", "diameter", "mass", "vbar0", "t_E0", "equilibrate")
#: Dimensions of per-particle data that are left in the run files.
PER_RUN_DIMS = ("particle", "snapshot")
#: Dimensions whose coordinate follows N (the log bins of n(M) end at N): runs of different N cannot
#: share them, so a campaign over N leaves their variables out of the ensemble (they stay in the files).
SIZE_DEPENDENT_DIMS = ("cluster_size",)
ENSEMBLE_FILE = layout.ENSEMBLE_FILE

#: CF attributes of the realization coordinates (run parameters; the case coordinates of
#: analysis.nc use them too). Units are UDUNITS strings; "1": dimensionless.
PARAMETER_ATTRS: dict[str, dict[str, str]] = {
    "restitution": {"units": "1", "long_name": "coefficient of normal restitution r, Eq. (2)"},
    "n_particles": {"units": "1", "long_name": "number of disks N"},
    "packing_fraction": {"units": "1", "long_name": "area (packing) fraction nu"},
    "dimension": {"units": "1", "long_name": "dimension of the scene: 2 (disks) or 3 (spheres)"},
    "seed": {"units": "1", "long_name": "seed of the initial state"},
    "run_id": {"long_name": "run id: sha256 of the run identity (the run file's name)"},
    "tc": {"units": "s", "long_name": "contact duration tc of the TC model (0: off)"},
    "diameter": {"units": "m", "long_name": "disk diameter d (the mean diameter of a polydisperse scene)"},
    "mass": {"units": "kg", "long_name": "disk mass m"},
    "vbar0": {"units": "m s-1", "long_name": "initial velocity scale sqrt(K/(N m))"},
    "t_E0": {"units": "s", "long_name": "initial Enskog collision time t_E(0)"},
    "equilibrate": {"units": "1", "long_name": "elastic collisions per particle before t = 0"},
}


def _run_files(directory: Path) -> list[Path]:
    if not layout.runs_dir(directory).is_dir():
        raise FileNotFoundError(f"no {layout.RUNS_DIR}/ directory in campaign directory {directory}")
    return layout.run_files(directory)  # never the temporary files of an atomic write


def _load_run(path: Path):
    import xarray as xr

    with xr.open_dataset(path, engine="netcdf4") as ds:
        ds = ds.load()
    return ds


def _realization_coords(ds, path: Path) -> dict:
    out = {}
    for name in REQUIRED_PARAMETERS:
        if name not in ds.attrs:
            raise ValueError(f"run file {path} lacks the global attribute {name!r}")
        out[name] = ds.attrs[name]
    for name, default in DEFAULTED_PARAMETERS.items():
        out[name] = ds.attrs.get(name, default)
    for name in OPTIONAL_PARAMETERS:
        v = ds.attrs.get(name)
        if v is not None and np.ndim(v) == 0 and not isinstance(v, str):
            out[name] = v
    out["run_id"] = str(ds.attrs.get("run_id", path.stem))
    out["n_particles"] = int(out["n_particles"])
    out["seed"] = int(out["seed"])
    dim = np.asarray(out["dimension"]).ravel()
    if dim.size != 1 or dim[0] not in (2, 3):
        raise ValueError(f"run file {path} has dimension = {dim.tolist()}; expected 2 or 3")
    out["dimension"] = int(dim[0])
    for name in ("restitution", "packing_fraction"):
        out[name] = float(out[name])
    return out


def _signature(ds) -> tuple:
    """What must agree between runs: the tau grid, non-tau coordinates, the variables and their dims."""
    tau = np.asarray(ds["tau"].values, dtype=np.float64) if "tau" in ds.coords else None
    coords = tuple(
        sorted(
            (k, tuple(np.asarray(v.values).tolist()))
            for k, v in ds.coords.items()
            if k != "tau" and v.ndim == 1 and k in ds.dims
        )
    )
    variables = tuple(sorted((k, v.dims) for k, v in ds.data_vars.items()))
    return (None if tau is None else tuple(tau.tolist())), coords, variables


def _describe(sig: tuple, parts: Sequence[int]) -> str:
    tau, coords, variables = sig
    out = []
    if 0 in parts:
        if tau is None:
            out.append("no tau coordinate")
        elif len(tau) == 0:
            out.append("an empty tau grid")
        else:
            out.append(f"{len(tau)} tau values {tau[0]:.6g}..{tau[-1]:.6g}")
    if 1 in parts:
        out.append(
            ", ".join(f"{k}[{len(v)}] {v[0]:.6g}..{v[-1]:.6g}" if len(v) else f"{k}[0]" for k, v in coords)
            or "no other coordinates"
        )
    if 2 in parts:
        out.append("variables " + ", ".join(f"{k}{tuple(d)}" for k, d in variables))
    return "; ".join(out)


def _drop_size_dependent(loaded: list[tuple[dict, object]]) -> list[tuple[dict, object]]:
    """Without the variables on a :data:`SIZE_DEPENDENT_DIMS` dimension (and its coordinate and
    bounds) when the runs do not share its coordinate, as in a campaign over N; a note on stderr
    names them. Runs that share it are returned unchanged."""
    import sys

    for dim in SIZE_DEPENDENT_DIMS:
        values = {
            tuple(np.asarray(ds[dim].values).tolist()) if dim in ds.coords else None for _, ds in loaded
        }
        if len(values) <= 1:
            continue
        names: set[str] = set()
        out = []
        for p, ds in loaded:
            drop = [k for k, v in ds.variables.items() if dim in v.dims]
            names.update(k for k in drop if k != dim)
            out.append((p, ds.drop_vars(drop)))
        loaded = out
        print(
            f"study: the runs differ in their {dim} bins (they follow N): "
            f"{', '.join(sorted(names))} left out of the ensemble (each run file keeps them)",
            file=sys.stderr,
        )
    return loaded


def _check_consistent(runs: list[tuple[str, object]]) -> None:
    groups: dict[tuple, list[str]] = {}
    for run_id, ds in runs:
        groups.setdefault(_signature(ds), []).append(run_id)
    if len(groups) <= 1:
        return
    items = sorted(groups.items(), key=lambda kv: -len(kv[1]))
    sigs = [s for s, _ in items]
    labels = ("tau grid", "coordinates (separation/count)", "variables/probes")
    parts = [p for p in range(3) if len({s[p] for s in sigs}) > 1]
    lines = [
        f"runs disagree on {' and '.join(labels[p] for p in parts)}; they cannot be merged into one ensemble:"
    ]
    for sig, ids in items:
        shown = ", ".join(ids[:8]) + (f", ... ({len(ids)} runs)" if len(ids) > 8 else "")
        lines.append(f"  {len(ids)} run(s) [{shown}]: {_describe(sig, parts)}")
    raise ValueError("\n".join(lines))


def _load_runs(directory: Path) -> tuple[list[tuple[dict, object]], list[str], list[str]]:
    """The finished runs of this schema version as ``(realization coordinates, dataset)``; the names
    of the incomplete files and of the files of another schema version, left out."""
    from study import io as study_io
    from study import runid

    loaded, skipped, other_version = [], [], []
    for path in _run_files(directory):
        ds = _load_run(path)
        if not study_io.is_complete(ds):
            skipped.append(path.name)
            continue
        version = ds.attrs.get("schema_version")
        if version is not None and int(np.asarray(version).ravel()[0]) != runid.SCHEMA_VERSION:
            # another coolgas version's run (other run identity): never mixed into this ensemble
            other_version.append(path.name)
            continue
        params = _realization_coords(ds, path)
        drop = [k for k, v in ds.variables.items() if set(v.dims) & set(PER_RUN_DIMS)]
        ds = ds.drop_vars(drop)
        for v in ds.variables.values():
            v.encoding = {}
        loaded.append((params, ds))
    if other_version:
        import sys

        print(
            f"study: {len(other_version)} run file(s) of another schema version (not "
            f"{runid.SCHEMA_VERSION}) left out of the ensemble: {', '.join(other_version[:5])}"
            + (" ..." if len(other_version) > 5 else ""),
            file=sys.stderr,
        )
    if not loaded:
        raise FileNotFoundError(
            f"no finished run files of schema version {runid.SCHEMA_VERSION} in {layout.runs_dir(directory)}"
        )
    return loaded, skipped, other_version


#: Realization coordinates that are levels of the realization index whenever present, in this order
#: (``seed`` last); the :data:`OPTIONAL_PARAMETERS` that vary in the ensemble join before ``seed``.
INDEX_LEVELS = ("restitution", "n_particles", "packing_fraction", "dimension")
#: Parameters that never join the index: derived from the others (t_E0 from the scene).
NOT_INDEXED = ("t_E0",)


def index_levels(ds) -> list[str]:
    """The realization coordinates that index the realizations of ``ds``: restitution, n_particles,
    packing_fraction, dimension (so that ``ds.sel(dimension=3)`` works in every ensemble), the other
    scene parameters that vary (tc, diameter, ...; the case keys of
    :mod:`study.analysis`), then seed; ``run_id`` last if these do not tell every realization apart."""
    levels = [k for k in INDEX_LEVELS if k in ds.coords]
    for k in OPTIONAL_PARAMETERS:
        if k in ds.coords and k not in NOT_INDEXED and np.unique(np.asarray(ds[k].values)).size > 1:
            levels.append(k)
    if "seed" in ds.coords:
        levels.append("seed")
    keys = list(zip(*(np.asarray(ds[k].values).tolist() for k in levels)))
    if len(set(keys)) < len(keys) and "run_id" in ds.coords:
        levels.append("run_id")
    return levels


def index_realizations(ds):
    """``ds`` with its realizations indexed by their parameters: one ``pandas.MultiIndex`` on
    ``realization`` whose levels (:func:`index_levels`) stay coordinates of their own names, so that
    ``ds.sel(restitution=0.9)``, ``ds.sel(restitution=0.9, seed=1)``, ``ds.groupby("restitution")``
    and ``ds.unstack("realization")`` (the parameter hypercube) work. ``run_id`` stays a coordinate.

    Also for a dataset read from ``ensemble.nc`` (netCDF cannot store a MultiIndex: the file has the
    plain coordinates). A dataset that is indexed already is returned as it is.
    """
    from xarray.indexes import PandasMultiIndex

    if "realization" in ds.indexes:
        return ds
    return ds.set_xindex(index_levels(ds), PandasMultiIndex)


def open_ensemble(directory, *, indexed: bool = True) -> xarray.Dataset:  # noqa: F821
    """All finished runs of the campaign in ``directory`` as one Dataset along ``realization``.

    Parameters
    ----------
    directory : str or Path
        Campaign output directory holding ``runs/<run_id>.nc``.
    indexed : bool
        Index the realizations by their parameters (:func:`index_realizations`; default). Without
        it the parameters are plain coordinates, as in ``ensemble.nc``.

    Returns
    -------
    xarray.Dataset
        In memory; dims ``realization``, ``tau`` (+ ``separation``, ``count``); realization
        coordinates ``restitution``, ``n_particles``, ``packing_fraction``, ``dimension`` (2 for files
        without it), ``seed``, ``run_id`` and the other scalar scene fields present in the files.
        Realizations are sorted by (restitution, n_particles, packing_fraction, seed, run_id). With
        *indexed*, ``realization`` is a MultiIndex of the parameters (``ds.sel(restitution=0.9)``,
        ``ds.groupby("restitution").mean()``).

    Raises
    ------
    FileNotFoundError
        No ``runs/`` directory or no finished run in it.
    ValueError
        Runs with different tau grids, coordinates or variables (the message names the runs).
    """
    import xarray as xr

    directory = Path(directory)
    loaded, skipped, other_version = _load_runs(directory)
    order = ("restitution", "n_particles", "packing_fraction", "seed", "run_id")
    loaded.sort(key=lambda pd: tuple(pd[0][k] for k in order))
    loaded = _drop_size_dependent(loaded)
    bounds = _shared_bounds(loaded)
    loaded = [(p, ds.drop_vars([b for b in bounds if b in ds.variables])) for p, ds in loaded]
    _check_consistent([(p["run_id"], ds) for p, ds in loaded])

    names = sorted(set().union(*(p.keys() for p, _ in loaded)))
    coords = {}
    for name in names:
        vals = [p.get(name, np.nan) for p, _ in loaded]
        coords[name] = ("realization", np.asarray(vals), dict(PARAMETER_ATTRS.get(name, {})))
    ens = xr.concat(
        [ds for _, ds in loaded],
        dim="realization",
        data_vars="all",
        coords="different",
        compat="equals",
        join="exact",
        combine_attrs="drop_conflicts",
    )
    ens = ens.assign_coords(coords)
    for name, (coord, var) in bounds.items():
        ens[name] = var
        ens[coord].attrs["bounds"] = name
    for v in ens.data_vars.values():  # files of earlier versions put bounds on a data variable
        if v.attrs.get("bounds") in bounds and v.attrs["bounds"] not in {c for c, _ in bounds.values()}:
            v.attrs.pop("bounds")
    from study.io import history_line

    ens.attrs.update(
        {
            "Conventions": layout.CONVENTIONS,
            "title": "coolgas ensemble: finished runs of one campaign along `realization`",
            "source_directory": str(directory.resolve()),
            "n_realizations": len(loaded),
            "skipped_incomplete_files": ", ".join(skipped),
            "skipped_other_version_files": ", ".join(other_version),
            "history": history_line(
                f"study.ensemble.open_ensemble: {len(loaded)} run files of {layout.RUNS_DIR}/ "
                "(the history of each run is in its file)"
            ),
        }
    )
    for k in ("run_id", "seed", "complete", *[k for k in names if k in ens.attrs]):
        ens.attrs.pop(k, None)
    return index_realizations(ens) if indexed else ens


def _shared_bounds(loaded: list[tuple[dict, object]]) -> dict:
    """The CF bounds variables of the runs' coordinates (``count_bounds``, ...) as
    ``{name: (coordinate, variable)}``, once: they belong to coordinates that every run shares
    (:func:`_check_consistent`), so they carry no ``realization``. Runs written before a coordinate
    had its bounds (``separation_bounds``) merge with newer ones; runs whose bounds differ are
    refused, naming them."""
    names: dict[str, str] = {}
    for _, ds in loaded:
        for coord, v in ds.coords.items():
            bounds = v.attrs.get("bounds")
            if bounds and bounds in ds.variables:
                names[str(bounds)] = str(coord)
    out = {}
    for name, coord in sorted(names.items()):
        having = [(p, ds) for p, ds in loaded if name in ds.variables]
        first, ref = having[0]
        for params, ds in having[1:]:
            if not np.array_equal(np.asarray(ds[name].values), np.asarray(ref[name].values)):
                raise ValueError(
                    f"runs disagree on the bin bounds {name!r} (run {first['run_id']} and run "
                    f"{params['run_id']}); they cannot be merged into one ensemble"
                )
        var = ref[name].variable.copy()
        var.attrs = {k: v for k, v in var.attrs.items() if k != "units"}  # CF Sec. 7.1 (older files)
        var.encoding = {}
        out[name] = (coord, var)
    return out


def ensemble_encoding(ens) -> dict:
    """netCDF encoding of an ensemble: compression; the run ids as CF character arrays (readers
    without netCDF-4 strings, CF checkers); no ``_FillValue`` on bounds variables (CF Sec. 7.1)."""
    from study.io import bounds_names

    encoding = {k: {"zlib": True, "complevel": 4} for k, v in ens.data_vars.items() if v.dtype.kind in "fiu"}
    for name in bounds_names(ens.variables):
        if name in ens.variables:
            encoding.setdefault(name, {})["_FillValue"] = None
    if "run_id" in ens.variables:
        encoding["run_id"] = {"dtype": "S1"}
    return encoding


def merge_campaign(directory) -> Path:
    """Write :func:`open_ensemble` of ``directory`` to ``directory/ensemble.nc``; return its path.

    The file's ``history`` keeps the lines of the ``ensemble.nc`` it replaces and adds this merge."""
    from study.io import append_history, file_history

    directory = Path(directory)
    ens = open_ensemble(directory, indexed=False)  # netCDF stores no MultiIndex: plain coordinates
    out = directory / layout.ENSEMBLE_FILE
    ens.attrs["history"] = append_history(
        file_history(out), f"study merge: {ens.attrs['n_realizations']} run files into {out.name}"
    )
    encoding = ensemble_encoding(ens)
    with atomic_path(out) as tmp:
        ens.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
    return out
