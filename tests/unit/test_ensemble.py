"""Ensemble merge (study/ensemble.py): per-run files -> one Dataset along `realization`."""

import numpy as np
import pytest
import xarray as xr
from test_ensemble_synthetic import TAU, write_synthetic_campaign

from study.ensemble import index_realizations, merge_campaign, open_ensemble


def test_merge_writes_ensemble_identical_to_open_ensemble(tmp_path):
    write_synthetic_campaign(tmp_path, restitutions=(0.9, 0.6), seeds=(0, 1, 2))
    ens = open_ensemble(tmp_path)
    assert ens.sizes["realization"] == 6
    assert list(ens["restitution"].values) == [0.6] * 3 + [0.9] * 3  # sorted by parameters
    path = merge_campaign(tmp_path)
    assert path == tmp_path / "ensemble.nc"
    with xr.open_dataset(path) as back:
        back = back.load()
    # the file's history records the merge (one line; the in-memory ensemble's records open_ensemble)
    assert back.attrs["history"].endswith(": study merge: 6 run files into ensemble.nc")
    assert "\n" not in back.attrs["history"]
    for ds in (back, ens):
        ds.attrs.pop("history")
    # netCDF stores no MultiIndex: the file holds the plain coordinates, indexed again on open
    fresh = open_ensemble(tmp_path, indexed=False)
    fresh.attrs.pop("history")
    xr.testing.assert_identical(back, fresh)
    xr.testing.assert_identical(index_realizations(back), ens)


def test_realization_coords_unstack_to_parameter_hypercube(tmp_path):
    write_synthetic_campaign(tmp_path, restitutions=(0.9, 0.6), seeds=(0, 1, 2))
    ens = open_ensemble(tmp_path)
    for k in ("restitution", "n_particles", "packing_fraction", "seed", "run_id", "t_E0"):
        assert ens[k].dims == ("realization",)
    cube = ens.set_index(realization=["restitution", "n_particles", "packing_fraction", "seed"]).unstack(
        "realization"
    )
    assert dict(cube["energy"].sizes) == {
        "tau": TAU.size,
        "restitution": 2,
        "n_particles": 1,
        "packing_fraction": 1,
        "seed": 3,
    }
    one = cube["energy"].sel(restitution=0.6, seed=1).squeeze()
    ref = ens["energy"].isel(realization=1)
    np.testing.assert_array_equal(one.values, ref.values)


def test_per_particle_snapshots_stay_in_run_files(tmp_path):
    write_synthetic_campaign(tmp_path, restitutions=(0.9,), seeds=(0, 1), snapshot=True)
    ens = open_ensemble(tmp_path)
    assert not any(k.startswith("snapshot") for k in ens.variables)
    assert "particle" not in ens.dims


def test_merge_refuses_mismatched_tau_grids_naming_the_runs(tmp_path):
    write_synthetic_campaign(tmp_path, restitutions=(0.9,), seeds=(0, 1))
    odd = write_synthetic_campaign(tmp_path, restitutions=(0.6,), seeds=(5,), tau=TAU[:-3])[0]
    with pytest.raises(ValueError, match="tau grid") as exc:
        merge_campaign(tmp_path)
    msg = str(exc.value)
    assert odd.stem in msg and "r090s000" in msg and "47 tau values" in msg
    assert not (tmp_path / "ensemble.nc").exists()


def test_merge_refuses_runs_with_different_probes(tmp_path):
    write_synthetic_campaign(tmp_path, restitutions=(0.9,), seeds=(0,))
    write_synthetic_campaign(tmp_path, restitutions=(0.6,), seeds=(0,), probes=("energy",))
    with pytest.raises(ValueError, match="variables/probes") as exc:
        open_ensemble(tmp_path)
    assert "tau grid" not in str(exc.value) and "g('tau', 'separation')" in str(exc.value)


def test_incomplete_and_partial_files_are_not_realizations(tmp_path):
    import netCDF4

    paths = write_synthetic_campaign(tmp_path, restitutions=(0.9,), seeds=(0, 1, 2))
    with netCDF4.Dataset(paths[1], "a") as f:
        f.setncattr("complete", np.int8(0))
    (tmp_path / "runs" / f"{paths[2].name}.host.123.part").write_bytes(b"garbage")
    ens = open_ensemble(tmp_path)
    assert list(ens["seed"].values) == [0, 2]
    assert paths[1].name in ens.attrs["skipped_incomplete_files"]


def test_no_finished_runs_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="runs"):
        open_ensemble(tmp_path)
    (tmp_path / "runs").mkdir()
    with pytest.raises(FileNotFoundError, match="no finished run"):
        open_ensemble(tmp_path)


def test_campaign_over_n_merges_without_the_size_dependent_bins(tmp_path, capfd):
    """n(M) is binned up to N, so runs of different N cannot share its coordinate: the ensemble of a
    campaign over N leaves it out (with a note) and keeps everything else; the run files keep it."""
    import study

    spec = {
        "campaign": {"name": "sizes"},
        "scene": {"n_particles": 300, "restitution": 0.8, "equilibrate": 20},
        "grid": {"n_particles": [300, 1200]},
        "sampling": {"tau_min": 0.1, "tau_max": 5.0, "samples": 4},
        "probes": {"names": ["energy", "clusters"]},
    }
    study.run_campaign(spec, tmp_path / "c", workers=1, quiet=True)
    ens = open_ensemble(tmp_path / "c")
    assert "cluster_size_distribution" not in ens and "cluster_size" not in ens.dims
    assert ens.sizes["realization"] == 2 and "energy" in ens and "mean_cluster_size" in ens
    assert "cluster_size_distribution left out of the ensemble" in capfd.readouterr().err
    import netCDF4

    for path in (tmp_path / "c" / "runs").glob("*.nc"):
        with netCDF4.Dataset(path) as f:
            assert "cluster_size_distribution" in f.variables
