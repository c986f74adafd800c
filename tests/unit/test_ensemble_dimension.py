"""``dimension`` as a realization coordinate of the ensemble.

Every run's ``dimension`` (the run file's attribute; 2 for files written before it existed) is a
coordinate on ``realization`` and a level of its index, so ``open_ensemble(dir).sel(dimension=3)``
takes the spheres; the analysis reads it (``campaign_dimension``) and refuses a campaign that mixes
2D and 3D runs, naming the runs of each dimension.
"""

from __future__ import annotations

import shutil

import netCDF4
import numpy as np
import pytest
import xarray as xr
from test_ensemble_synthetic import write_synthetic_campaign

from study.analysis import run_analyses
from study.analysis.campaign import analyze_campaign
from study.analysis.dimension import campaign_dimension
from study.ensemble import PARAMETER_ATTRS, index_realizations, merge_campaign, open_ensemble


def _as_3d(path, run_id):
    """A copy of the run file ``path`` under ``run_id`` that says it is a run of spheres."""
    twin = path.with_name(f"{run_id}.nc")
    shutil.copy(path, twin)
    with netCDF4.Dataset(twin, "a") as f:
        f.run_id = run_id
        f.dimension = np.int64(3)
    return twin


def test_dimension_is_a_realization_coordinate_and_old_files_are_2d(tmp_path):
    paths = write_synthetic_campaign(tmp_path, restitutions=(0.9,), seeds=(0, 1, 2), probes=("energy",))
    with netCDF4.Dataset(paths[0], "a") as f:  # a file written before scenes had a dimension
        f.delncattr("dimension")
    with netCDF4.Dataset(paths[1]) as f:
        assert int(f.getncattr("dimension")) == 2
    ds = open_ensemble(tmp_path)
    assert "dimension" in ds.indexes["realization"].names
    assert ds["dimension"].values.tolist() == [2, 2, 2]
    assert ds["dimension"].attrs == PARAMETER_ATTRS["dimension"]
    assert "dimension" not in ds.attrs  # a coordinate, like the other run parameters
    assert ds.sel(dimension=2).sizes["realization"] == 3
    with pytest.raises(KeyError):
        ds.sel(dimension=3)
    assert campaign_dimension(ds) == 2


def test_a_campaign_of_2d_and_3d_runs_merges_and_selects_but_is_not_analysed_whole(tmp_path):
    paths = write_synthetic_campaign(tmp_path, restitutions=(0.9,), seeds=(0, 1, 2), probes=("energy",))
    threes = sorted(_as_3d(p, "3" * 63 + str(i)).stem for i, p in enumerate(paths[:2]))
    ds = open_ensemble(tmp_path)
    assert sorted(ds["dimension"].values.tolist()) == [2, 2, 2, 3, 3]
    spheres = ds.sel(dimension=3)
    assert sorted(spheres["run_id"].values.tolist()) == threes
    disks = ds.sel(dimension=2)
    assert sorted(disks["run_id"].values.tolist()) == sorted(p.stem for p in paths)
    # the selections keep the data of their runs
    flat = open_ensemble(tmp_path, indexed=False)
    mask = flat["dimension"].values == 3
    np.testing.assert_array_equal(
        spheres.sortby("run_id")["energy"].values,
        flat.isel(realization=np.flatnonzero(mask)).sortby("run_id")["energy"].values,
    )
    # the whole campaign is refused, and the message names the runs of each dimension
    with pytest.raises(ValueError, match="mixes runs of dimension") as err:
        run_analyses(ds)
    for rid in [*threes, *(p.stem for p in paths)]:
        assert rid in str(err.value)
    with pytest.raises(ValueError, match=threes[0]):
        analyze_campaign(tmp_path)
    # one dimension at a time is analysed
    assert campaign_dimension(disks) == 2
    assert "haff" in run_analyses(disks)
    # ensemble.nc keeps the coordinate; indexed again, sel(dimension=3) works
    with xr.open_dataset(merge_campaign(tmp_path)) as f:
        stored = f.load()
    assert stored["dimension"].attrs["long_name"] == PARAMETER_ATTRS["dimension"]["long_name"]
    again = index_realizations(stored)
    assert sorted(again.sel(dimension=3)["run_id"].values.tolist()) == threes


def test_a_run_file_of_another_dimension_value_is_refused_by_name(tmp_path):
    paths = write_synthetic_campaign(tmp_path, restitutions=(0.9,), seeds=(0,), probes=("energy",))
    with netCDF4.Dataset(paths[0], "a") as f:
        f.dimension = np.int64(4)
    with pytest.raises(ValueError, match=rf"{paths[0].name} has dimension = \[4\]"):
        open_ensemble(tmp_path)
