"""Indexed ensembles: ``study.open_ensemble(dir)`` indexes the realizations by their parameters.

The selections and group means of the indexed dataset are checked against the same operations done
by hand with numpy masks on the plain (unindexed) ensemble; ``ensemble.nc`` keeps plain coordinates.
"""

from __future__ import annotations

import shutil

import netCDF4
import numpy as np
import pandas as pd
import pytest
import xarray as xr
from test_ensemble_synthetic import write_synthetic_campaign

import study
from study.ensemble import index_levels, index_realizations, merge_campaign, open_ensemble

R = (0.9, 0.6)
SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("indexed")
    write_synthetic_campaign(d, restitutions=R, seeds=SEEDS, probes=("energy",))
    return d


def test_study_open_ensemble_is_indexed_by_the_parameters(campaign):
    ds = study.open_ensemble(campaign)
    assert isinstance(ds.indexes["realization"], pd.MultiIndex)
    assert list(ds.indexes["realization"].names) == [
        "restitution",
        "n_particles",
        "packing_fraction",
        "dimension",
        "seed",
    ]
    # the run ids stay available, one per realization
    ids = [p.stem for p in sorted((campaign / "runs").glob("*.nc"))]
    assert sorted(ds["run_id"].values.tolist()) == ids
    assert ds["run_id"].dims == ("realization",)


def test_sel_on_a_parameter_takes_the_runs_with_that_value(campaign):
    ds = open_ensemble(campaign)
    flat = open_ensemble(campaign, indexed=False)
    for r in R:
        sub = ds.sel(restitution=r)
        mask = flat["restitution"].values == r
        assert sub.sizes["realization"] == mask.sum() == len(SEEDS)
        np.testing.assert_array_equal(sub["energy"].values, flat["energy"].values[mask])
        assert sorted(sub["run_id"].values.tolist()) == sorted(flat["run_id"].values[mask].tolist())
        assert float(sub["restitution"]) == r  # a scalar coordinate after selecting it
    one = ds.sel(restitution=0.6, seed=2)
    assert one.sizes["realization"] == 1
    [rid] = one["run_id"].values.tolist()
    assert rid.startswith("r060s002")
    with pytest.raises(KeyError):
        ds.sel(restitution=0.75)


def test_groupby_parameter_mean_is_the_mean_over_its_seeds(campaign):
    ds = open_ensemble(campaign)
    flat = open_ensemble(campaign, indexed=False)
    means = ds.groupby("restitution").mean()
    assert sorted(means["restitution"].values.tolist()) == sorted(R)
    for r in R:
        by_hand = flat["energy"].values[flat["restitution"].values == r].mean(axis=0)
        np.testing.assert_allclose(means["energy"].sel(restitution=r).values, by_hand, rtol=1e-14)


def test_unstack_gives_the_parameter_hypercube(campaign):
    cube = open_ensemble(campaign).unstack("realization")
    assert cube["energy"].sizes["restitution"] == len(R)
    assert cube["energy"].sizes["seed"] == len(SEEDS)
    flat = open_ensemble(campaign, indexed=False)
    for i in range(flat.sizes["realization"]):
        r, s = float(flat["restitution"][i]), int(flat["seed"][i])
        got = cube["energy"].sel(restitution=r, seed=s).squeeze(drop=True).values
        np.testing.assert_array_equal(got, flat["energy"].values[i])


def test_ensemble_nc_keeps_plain_coordinates_and_indexes_again(campaign):
    path = merge_campaign(campaign)
    with xr.open_dataset(path) as f:
        stored = f.load()
    assert "realization" not in stored.indexes  # netCDF holds no MultiIndex
    flat = open_ensemble(campaign, indexed=False)
    for k in ("restitution", "seed", "run_id", "energy"):
        np.testing.assert_array_equal(stored[k].values, flat[k].values)
    again = index_realizations(stored)
    np.testing.assert_array_equal(
        again.sel(restitution=0.9)["energy"].values,
        open_ensemble(campaign).sel(restitution=0.9)["energy"].values,
    )
    assert index_realizations(again) is again  # indexed already: unchanged


def test_duplicate_parameters_add_run_id_to_the_index(tmp_path):
    # two files with the same (r, N, nu, seed) but other run ids: run_id tells them apart
    paths = write_synthetic_campaign(tmp_path, restitutions=(0.9,), seeds=(0, 1), probes=("energy",))
    twin = paths[0].with_name("f" * 64 + ".nc")
    shutil.copy(paths[0], twin)
    with netCDF4.Dataset(twin, "a") as f:
        f.run_id = "f" * 64
    flat = open_ensemble(tmp_path, indexed=False)
    assert index_levels(flat)[-1] == "run_id"
    ds = open_ensemble(tmp_path)
    assert ds.sel(seed=0).sizes["realization"] == 2
    assert ds.sel(seed=0, run_id="f" * 64).sizes["realization"] == 1


def test_varying_scene_parameter_joins_the_index(tmp_path):
    write_synthetic_campaign(tmp_path / "a", restitutions=(0.9,), seeds=(0,), probes=("energy",))
    write_synthetic_campaign(tmp_path / "a", restitutions=(0.6,), seeds=(0,), probes=("energy",))
    flat = open_ensemble(tmp_path / "a", indexed=False)
    # vbar0 is the same in every run: not a level; restitution varies: a level
    levels = index_levels(flat)
    assert "vbar0" not in levels and "t_E0" not in levels
    assert levels[0] == "restitution" and levels[-1] == "seed"
    varied = flat.assign_coords(vbar0=("realization", np.array([0.1, 0.2])))
    assert index_levels(varied) == [
        "restitution",
        "n_particles",
        "packing_fraction",
        "dimension",
        "vbar0",
        "seed",
    ]
