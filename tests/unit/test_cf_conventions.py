"""CF conventions (CF-1.8) of the three netCDF files of a real small campaign: a run file, ensemble.nc
and analysis.nc.

The campaign is that of tests/unit/test_data_format.py (N = 200, every probe, two restitutions, two
values of tc, two seeds) plus its one-run polydisperse campaign; it is merged and analysed twice (so
that ``history`` must grow). The CF checker is ``cfchecker`` (the test extra; it checks units with
the UDUNITS-2 C library, which scripts/install-udunits.sh installs, and skips with the reason where
either is missing). Its standard-name, area-type and region tables would be downloaded at each run;
no file here uses a ``standard_name``, ``area_type`` or region, so empty tables are given (a
``standard_name`` that appeared would be reported as unknown: the check stays strict).

One message of cfchecker 4.1.0 is accepted, for the two int64 bounds variables only (``count_bounds``,
``cluster_size_bounds``; the test checks that the variable concerned has integer bounds): "boundary
variable with non-numeric data type". Its numeric test knows the type codes 'i', 'f' and 'd' only (it
would flag short and byte too). The netCDF-4 type int64 (collision counts, their bin edges up to 2^32)
is listed by CF from version 1.9 on; the files declare CF-1.8, the newest version this checker knows,
and this is their one departure from it (docs/data-format.md). Every other ERROR or WARN fails the
test. The checker's output is printed (``-s``).

Besides the checker, the points it does not see are checked directly: units and long names on every
variable of analysis.nc and on the realization coordinates, bounds that contain their coordinate and
tile its range, per-particle arrays as variables (and files of earlier versions still read), history
appended, the provenance of the run files.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest
from test_data_format import MAIN_SPEC, _poly_spec

from study import cli
from study import io as study_io

#: Libraries whose version every run file records (issue: every library that affects results).
PROVENANCE = (
    "coolgas_version",
    "git_commit",
    "numpy_version",
    "numba_version",
    "llvmlite_version",
    "scipy_version",
    "xarray_version",
    "netCDF4_version",
    "h5py_version",
    "mpi4py_version",
    "mpi_library_version",
    "netcdf_library_version",
    "hdf5_library_version",
)
#: Binned coordinates and their bounds variables (run files, ensemble.nc, analysis.nc).
BINNED = {
    "separation": "separation_bounds",
    "count": "count_bounds",
    "reduced_speed": "reduced_speed_bounds",
    "wavenumber": "wavenumber_bounds",
    "cluster_size": "cluster_size_bounds",
}
INT64_BOUNDS_MESSAGE = "boundary variable with non-numeric data type"


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    base = tmp_path_factory.mktemp("cf")
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("COOLGAS_MPI", "0")
        for name, spec in (("main", MAIN_SPEC), ("poly", _poly_spec())):
            path = base / f"{name}.toml"
            path.write_text(spec)
            out[name] = base / name
            assert cli.main(["run", str(path), "--out", str(out[name]), "--in-process", "--no-progress"]) == 0
        for _ in range(2):  # twice: the second merge and analysis append to the history
            assert cli.main(["merge", str(out["main"])]) == 0
            assert cli.main(["analyze", str(out["main"])]) == 0
    return out


def _files(campaign) -> dict[str, Path]:
    main = campaign["main"]
    return {
        "run file": sorted((main / "runs").glob("*.nc"))[0],
        "polydisperse run file": sorted((campaign["poly"] / "runs").glob("*.nc"))[0],
        "ensemble.nc": main / "ensemble.nc",
        "analysis.nc": main / "analysis.nc",
    }


def _open(path):
    import netCDF4

    ds = netCDF4.Dataset(path)
    ds.set_auto_mask(False)
    return ds


# ---- the CF checker -----------------------------------------------------------------------------
def _cfchecker():
    """The cfchecker module, or skip with the reason (not installed; no UDUNITS-2 library)."""
    try:
        from cfchecker import cfchecks
    except ImportError as exc:
        pytest.skip(f"cfchecker is not installed (pip install '.[test]'): {exc}")
    except OSError as exc:  # cfunits loads libudunits2 at import
        pytest.skip(
            "cfchecker needs the UDUNITS-2 C library (bash scripts/install-udunits.sh, as .ci/run "
            f"does): {exc}"
        )
    return cfchecks


def _empty_tables(tmp_path: Path) -> dict[str, str]:
    tables = {
        "cfStandardNamesXML": ("standard_name_table", "last_modified"),
        "cfAreaTypesXML": ("area_type_table", "date"),
        "cfRegionNamesXML": ("standardized_region_list", "date"),
    }
    out = {}
    for key, (root, date) in tables.items():
        path = tmp_path / f"{root}.xml"
        body = f"<version_number>0</version_number><{date}>none</{date}>"
        path.write_text(f'<?xml version="1.0"?>\n<{root}>{body}</{root}>\n')
        out[key] = str(path)
    return out


def _integer_bounds(path: Path, var: str) -> bool:
    with _open(path) as ds:
        bounds = getattr(ds.variables[var], "bounds", None)
        return bounds in ds.variables and ds.variables[bounds].dtype.kind in "iu"


def test_cf_checker_passes_on_a_run_file_the_ensemble_and_the_analysis(campaign, tmp_path, capsys):
    cfchecks = _cfchecker()
    checker = cfchecks.CFChecker(
        version=cfchecks.CFVersion((1, 8)), silent=False, debug=False, **_empty_tables(tmp_path)
    )
    problems, accepted, transcript = [], [], []
    for what, path in _files(campaign).items():
        with _open(path) as ds:
            assert ds.getncattr("Conventions") == "CF-1.8", what
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            checker.checker(str(path))
        results = checker.results
        counts = checker.get_counts(results)
        transcript.append(f"== {what}: {path.name}\n" + _summary(buf.getvalue()))
        scopes = [("global", results["global"])] + list(results["variables"].items())
        for var, cats in scopes:
            for cat in ("FATAL", "ERROR", "WARN"):
                for msg in cats.get(cat, []):
                    if (
                        cat == "ERROR"
                        and msg.endswith(INT64_BOUNDS_MESSAGE)
                        and var != "global"
                        and _integer_bounds(path, var)
                    ):
                        accepted.append(f"{what}: {var}: {msg}")
                        continue
                    problems.append(f"{what}: {cat}: {var}: {msg}")
        transcript.append(f"   counts {dict(counts)}")
    with capsys.disabled():
        print("\n" + "\n".join(transcript))
        print("accepted (int64 bounds: a CF-1.9 data type; cfchecker 4.1.0 knows CF up to 1.8):")
        print("\n".join(f"   {a}" for a in accepted) or "   none")
    assert not problems, "\n".join(problems)
    # the exemption is for the two integer bounds only, in each file that has them
    assert {a.split(": ")[1] for a in accepted} <= {"count", "cluster_size"}


def _summary(text: str) -> str:
    """The checker's output without its per-variable separators: version lines and messages."""
    keep = [
        ln for ln in text.splitlines() if ln.strip() and not ln.startswith(("---", "Checking variable", "=="))
    ]
    return "\n".join(f"   {ln}" for ln in keep)


# ---- what the checker does not see --------------------------------------------------------------
def _is_bounds(ds, name: str) -> bool:
    return any(getattr(v, "bounds", None) == name for v in ds.variables.values())


def test_every_variable_of_the_analysis_has_units_and_a_long_name(campaign):
    with _open(campaign["main"] / "analysis.nc") as ds:
        missing = []
        for name, v in ds.variables.items():
            attrs = set(v.ncattrs())
            if "long_name" not in attrs:
                missing.append(f"{name}: no long_name")
            if _is_bounds(ds, name):
                assert "units" not in attrs and "_FillValue" not in attrs, name  # CF Sec. 7.1
            elif "units" not in attrs:
                missing.append(f"{name}: no units")
            elif not re.fullmatch(r"[0-9A-Za-z .\-^*/]+", str(v.getncattr("units"))) or "(" in str(
                v.getncattr("units")
            ):
                missing.append(f"{name}: units {v.getncattr('units')!r} is not a plain UDUNITS string")
        assert not missing, "\n".join(missing)
        assert ds.variables["rdf_peaks"].getncattr("units") == "1"


def test_realization_coordinates_carry_units_and_long_names(campaign):
    from study.ensemble import PARAMETER_ATTRS

    with _open(campaign["main"] / "ensemble.nc") as ds:
        for name in ("restitution", "n_particles", "packing_fraction", "seed", "tc", "t_E0", "run_id"):
            v = ds.variables[name]
            assert v.dimensions[0] == "realization", name
            assert v.getncattr("long_name") == PARAMETER_ATTRS[name]["long_name"], name
            if name != "run_id":
                assert v.getncattr("units") == PARAMETER_ATTRS[name]["units"], name
        assert ds.variables["tc"].getncattr("units") == "s"
    with _open(campaign["main"] / "analysis.nc") as ds:
        for name in ("restitution", "tc"):  # case coordinates: the same attributes
            assert ds.variables[name].getncattr("units") == PARAMETER_ATTRS[name]["units"]


def test_binned_coordinates_have_bounds_that_contain_and_tile_them(campaign):
    files = _files(campaign)
    for what in ("run file", "ensemble.nc", "analysis.nc"):
        with _open(files[what]) as ds:
            for coord, bounds in BINNED.items():
                v = ds.variables[coord]
                assert getattr(v, "bounds", None) == bounds, f"{what}: {coord} names no bounds"
                b = np.asarray(ds.variables[bounds][...], dtype=float)
                c = np.asarray(v[...], dtype=float)
                assert b.shape == (c.size, 2), f"{what}: {bounds} {b.shape}"
                assert ds.variables[bounds].dimensions[0] == coord
                assert np.all(b[:, 0] <= c) and np.all(c <= b[:, 1]), f"{what}: {coord} outside its bins"
                assert np.all(b[:, 0] < b[:, 1]), f"{what}: {bounds}: empty bin"
                if coord != "wavenumber":  # the shells tile k; others tile their whole range
                    assert np.array_equal(b[1:, 0], b[:-1, 1]), f"{what}: {bounds} has gaps"
    with _open(files["run file"]) as run, _open(files["ensemble.nc"]) as ens:
        for bounds in BINNED.values():  # the ensemble stores the runs' bounds once, unchanged
            assert "realization" not in ens.variables[bounds].dimensions
            assert np.array_equal(ens.variables[bounds][...], run.variables[bounds][...]), bounds
            assert ens.variables[bounds].dtype == run.variables[bounds].dtype, bounds


def test_per_particle_arrays_are_variables_and_old_files_still_read(campaign, tmp_path):
    import shutil

    import netCDF4

    path = _files(campaign)["polydisperse run file"]
    i = np.arange(200)
    want_d, want_m = np.where(i % 2 == 0, 1e-3, 1.4e-3), np.where(i % 2 == 0, 1.0, 2.0)
    with _open(path) as ds:
        assert "diameters" not in ds.ncattrs() and "masses" not in ds.ncattrs()
        for name, want, unit in (("diameters", want_d, "m"), ("masses", want_m, "kg")):
            v = ds.variables[name]
            assert v.dimensions == ("particle",) and v.getncattr("units") == unit
            assert np.array_equal(v[...], want), name
            assert np.array_equal(study_io.particle_array(ds, name), want)
        assert int(ds.getncattr("polydisperse")) == 1
    with _open(_files(campaign)["run file"]) as ds:  # monodisperse: none
        assert study_io.particle_array(ds, "diameters") is None
    # a file of an earlier version: the arrays as global attributes
    old = tmp_path / path.name
    shutil.copy(path, old)
    with netCDF4.Dataset(old, "a") as ds:
        ds.renameVariable("diameters", "old_d")
        ds.setncattr("diameters", want_d)
    import xarray as xr

    with xr.open_dataset(old) as ds:
        assert np.array_equal(study_io.particle_array(ds, "diameters"), want_d)
    with pytest.raises(ValueError, match="'radii' is not a per-particle array"):
        study_io.particle_array(None, "radii")


def test_history_is_appended_by_merge_and_analyze(campaign):
    files = _files(campaign)
    line = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ: .+")
    with _open(files["run file"]) as ds:
        run = str(ds.getncattr("history")).splitlines()
    assert len(run) == 1 and line.fullmatch(run[0]) and "study run" in run[0]
    with _open(files["ensemble.nc"]) as ds:
        ens = str(ds.getncattr("history")).splitlines()
    assert len(ens) == 2 and all(line.fullmatch(x) and "study merge: 8 run files" in x for x in ens), ens
    with _open(files["analysis.nc"]) as ds:
        ana = str(ds.getncattr("history")).splitlines()
    # the ensemble's line, then one line per `study analyze`, earlier ones kept
    assert len(ana) == 3 and all(line.fullmatch(x) for x in ana), ana
    assert "open_ensemble" in ana[0] and ana[1].split(": ", 1)[1].startswith("study analyze: haff, ")
    assert ana[2].split(": ", 1)[1] == ana[1].split(": ", 1)[1]


def test_run_files_record_every_library_that_affects_results(campaign):
    with _open(_files(campaign)["run file"]) as ds:
        attrs = {k: str(ds.getncattr(k)) for k in ds.ncattrs()}
    for key in PROVENANCE:
        assert attrs.get(key, "").strip(), f"run file lacks {key}"
        assert attrs[key] not in ("not installed",), f"{key} = {attrs[key]!r}"
    assert attrs["mpi_library_version"] != "unknown"
    import netCDF4

    assert attrs["netcdf_library_version"] == netCDF4.__netcdf4libversion__
    assert attrs["hdf5_library_version"] == netCDF4.__hdf5libversion__
    assert attrs["numpy_version"] == np.__version__


def _old_layout(path: Path) -> None:
    """Rewrite a run file in the layout of earlier versions: no ``separation_bounds``, bounds with
    ``units``, the ``bounds`` of n(M) on the distribution instead of on ``cluster_size``."""
    import xarray as xr

    with xr.open_dataset(path, mask_and_scale=False) as ds:
        ds = ds.load()
    ds = ds.drop_vars("separation_bounds")
    del ds["separation"].attrs["bounds"]
    for name in ("count_bounds", "cluster_size_bounds", "reduced_speed_bounds", "wavenumber_bounds"):
        ds[name].attrs["units"] = "1"
    del ds["cluster_size"].attrs["bounds"]
    ds["cluster_size_distribution"].attrs["bounds"] = "cluster_size_bounds"
    tmp = path.with_name("old.tmp.nc")
    ds.to_netcdf(tmp)
    tmp.replace(path)


def test_runs_of_the_older_layout_merge_with_newer_ones(campaign, tmp_path):
    import shutil

    from study.ensemble import open_ensemble

    shutil.copytree(campaign["main"] / "runs", tmp_path / "runs")
    files = sorted((tmp_path / "runs").glob("*.nc"))
    for path in files[::2]:  # half of them, the first one among them
        _old_layout(path)
    mixed = open_ensemble(tmp_path, indexed=False)
    with _open(campaign["main"] / "ensemble.nc") as new:
        for coord, bounds in BINNED.items():
            assert mixed[coord].attrs["bounds"] == bounds
            assert mixed[bounds].dims[0] == coord and "units" not in mixed[bounds].attrs
            np.testing.assert_array_equal(mixed[bounds].values, new.variables[bounds][...])
    assert "bounds" not in mixed["cluster_size_distribution"].attrs
    for path in files[1::2]:  # every file old: there are no separation bounds to give
        _old_layout(path)
    old = open_ensemble(tmp_path, indexed=False)
    assert "separation_bounds" not in old and old["count"].attrs["bounds"] == "count_bounds"
