"""tools/compare_runs.py: strict by default; per-particle arrays that moved from a global attribute
(files of earlier versions) to a variable count as the same data; ``--data-only`` leaves out variable
attributes and bounds variables of shared coordinates, but never values; ``--by-label`` pairs files by
their catalogue label."""

import sys
from pathlib import Path

import netCDF4
import numpy as np
import pytest

from study import io as study_io

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
import compare_runs  # noqa: E402

RUN = "a" * 64
D = np.array([1e-3, 1.4e-3, 1e-3])


def _write(directory: Path, *, bounds: bool, diameters=D, energy_units="1", energy=(1.0, 0.5), run=RUN):
    path = directory / "runs" / f"{run}.nc"
    path.parent.mkdir(parents=True)
    x_attrs = {"units": "1", "long_name": "x", **({"bounds": "x_bounds"} if bounds else {})}
    variables = {"energy": (("tau",), np.array(energy), {"units": energy_units, "long_name": "E"})}
    if bounds:
        variables["x_bounds"] = (("x", "nv"), np.array([[0.0, 1.0], [1.0, 2.0]]), {"long_name": "edges"})
    study_io.write_run(
        path,
        coords={"tau": (np.array([0.0, 1.0]), {"units": "1"}), "x": (np.array([0.5, 1.5]), x_attrs)},
        variables=variables,
        attrs={"run_id": run, "diameters": diameters},
    )
    return path


def _compare(a, b, data_only=False):
    return compare_runs.compare_dirs(a, b, compare_runs.VOLATILE, data_only)


def test_diameters_as_an_attribute_and_as_a_variable_are_the_same_data(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    old = _write(a, bounds=False)
    with netCDF4.Dataset(old, "a") as ds:  # the layout of earlier versions: a global attribute
        ds.renameVariable("diameters", "unused")
        ds.setncattr("diameters", D)
    with netCDF4.Dataset(old, "a") as ds:
        assert "diameters" in ds.ncattrs()
    _write(b, bounds=False)
    with netCDF4.Dataset(b / "runs" / f"{RUN}.nc", "a") as ds:
        ds.renameVariable("diameters", "unused")  # the same extra variable on both sides
        ds.createVariable("diameters", "f8", ("particle",))[:] = D
    assert _compare(a, b) == (1, [])
    _write(c, bounds=False, diameters=D * (1 + 1e-15))
    with netCDF4.Dataset(c / "runs" / f"{RUN}.nc", "a") as ds:
        ds.renameVariable("diameters", "unused")
        ds.createVariable("diameters", "f8", ("particle",))[:] = D * (1 + 1e-15)
    n, diffs = _compare(a, c)
    assert n == 1 and any("'diameters'" in d and "values differ" in d for d in diffs), diffs


def test_data_only_leaves_out_metadata_but_not_values(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    _write(a, bounds=False)
    _write(b, bounds=True, energy_units="K(0)")
    n, strict = _compare(a, b)
    assert n == 1 and any("x_bounds' only in B" in d for d in strict)
    assert any("'energy' attribute 'units'" in d for d in strict)
    assert any("'x' attribute 'bounds'" in d for d in strict)
    assert _compare(a, b, data_only=True) == (1, [])
    _write(c, bounds=True, energy=(1.0, 0.5000000000000001))
    n, diffs = _compare(a, c, data_only=True)
    assert diffs == [f"{RUN}.nc: variable 'energy': values differ"]
    assert compare_runs.main([str(a), str(b), "--data-only"]) == 0
    assert compare_runs.main([str(a), str(b)]) == 1


def _catalogue(directory: Path, rows):
    from study.catalogue import Catalogue

    with Catalogue(directory / "catalogue.sqlite") as cat:
        for run_id, label in rows:
            cat.add(run_id, "{}", label=label)


def test_by_label_pairs_runs_whose_ids_differ(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _write(a, bounds=False)
    other = "b" * 64
    _write(b, bounds=False, energy=(1.0, 0.25), run=other)
    n, diffs = _compare(a, b)  # by run id: nothing pairs up
    assert n == 0 and len(diffs) == 2 and all("only in" in d for d in diffs)
    with pytest.raises(SystemExit, match="catalogue.sqlite"):
        compare_runs.compare_dirs(a, b, compare_runs.VOLATILE, by_label=True)
    _catalogue(a, [(RUN, "grid[0]")])
    _catalogue(b, [(other, "grid[0]"), ("c" * 64, "grid[1]")])  # grid[1] has no file yet: not paired
    n, diffs = compare_runs.compare_dirs(a, b, compare_runs.VOLATILE, by_label=True)
    assert n == 1
    assert "grid[0]: variable 'energy': values differ" in diffs
    assert any(d.startswith("grid[0]: global attribute 'run_id'") for d in diffs)
    assert compare_runs.main([str(a), str(b), "--by-label"]) == 1
