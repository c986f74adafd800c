"""The finite-size analysis (study.analysis.FiniteSize) on synthetic ensembles with a known onset of
the late steepening and a known size dependence of the exponent."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from study.analysis import ANALYSES
from study.analysis.campaign import AnalysisOptions
from study.analysis.finite_size import NEEDS_SIZES, FiniteSize, box_length_d, format_onset, steepening_onset
from study.hydro import critical_wavelength

TAU = np.concatenate([[0.0], np.geomspace(0.01, 4000.0, 80)])
NU = 0.25


def energy_curve(tau, a, b, tau_s):
    """E = tau^-a (no Haff regime: a pure power law from tau = 1) that steepens smoothly to tau^-b after
    tau_s: ln E = -a ln tau - (b - a) softplus(ln(tau / tau_s) / 0.3) 0.3."""
    t = np.where(tau > 0, tau, 1.0)
    x = np.log(t / tau_s) / 0.3
    return np.where(tau > 0, np.exp(-a * np.log(t) - (b - a) * 0.3 * np.logaddexp(0.0, x)), 1.0)


def ensemble(
    sizes, rs=(0.9,), seeds=8, a_of_L=lambda L: 0.95, b=1.4, tau_s_of_L=lambda L: 0.01 * L**2, noise=0.002
):
    rng = np.random.default_rng(5)
    E, coords = [], {k: [] for k in ("restitution", "n_particles", "packing_fraction", "seed", "run_id")}
    for r in rs:
        for n in sizes:
            L = box_length_d(n, NU)
            for s in range(seeds):
                e = energy_curve(TAU, a_of_L(L), b, tau_s_of_L(L))
                e = e * np.exp(noise * rng.standard_normal(TAU.size))
                e[0] = 1.0
                E.append(e)
                for k, v in (
                    ("restitution", r),
                    ("n_particles", n),
                    ("packing_fraction", NU),
                    ("seed", s),
                    ("run_id", f"{r}-{n}-{s}"),
                ):
                    coords[k].append(v)
    ds = xr.Dataset({"energy": (("realization", "tau"), np.array(E))}, coords={"tau": TAU})
    return ds.assign_coords({k: ("realization", np.asarray(v)) for k, v in coords.items()})


def test_onset_of_a_single_curve_follows_the_kink():
    from study.slopes import local_slope

    for ts in (100.0, 300.0, 1000.0):
        a = local_slope(TAU, energy_curve(TAU, 0.95, 1.4, ts))
        amin, tmin, onset = steepening_onset(TAU, a, 10.0, 0.05)
        assert amin == pytest.approx(0.95, abs=0.01)
        # the smoothed slope reaches +0.05 of its 0.45 rise a fixed factor before the kink
        assert 0.3 * ts < onset < 1.5 * ts
        assert tmin < onset


def test_no_steepening_gives_nan_and_a_pure_power_law_its_exponent():
    ds = ensemble([10000, 40000], tau_s_of_L=lambda L: 1e9)
    fs = FiniteSize().compute(ds)
    for _case, d in fs.per_case:
        assert math.isnan(float(d["tau_steep"]))
        assert float(d["window_exponent"][0]) == pytest.approx(-0.95, abs=0.005)
    (tr,) = fs.trends.values()
    assert math.isnan(tr["z"])


def test_onset_scaling_with_the_box_is_recovered():
    for z_true in (2.0, 1.0):
        ds = ensemble([10000, 40000, 90000], tau_s_of_L=lambda L, z=z_true: 100.0 * (L / 177.0) ** z)
        fs = FiniteSize().compute(ds)
        (tr,) = fs.trends.values()
        assert tr["z"] == pytest.approx(z_true, abs=0.1), tr
        assert np.isfinite(tr["z_err"]) and tr["z_err"] < 0.1
        ts = [float(d["tau_steep"]) for _, d in sorted(fs.per_case, key=lambda cd: cd[0]["n_particles"])]
        assert ts == sorted(ts)


def test_size_dependent_exponent_extrapolates_to_the_infinite_box():
    # exponent a(L) = 1 - 10 / L: 0.944 at N = 1e4, 0.972 at 4e4; no steepening before tau = 1e9
    ds = ensemble([10000, 40000], a_of_L=lambda L: 1.0 - 10.0 / L, tau_s_of_L=lambda L: 1e9)
    fs = FiniteSize(windows=[(40.0, 1000.0)]).compute(ds)
    (tr,) = fs.trends.values()
    (ext,) = tr["extrapolated"]
    assert ext["exponent_inf"] == pytest.approx(-1.0, abs=0.003)
    for case, d in fs.per_case:
        L = box_length_d(case["n_particles"], NU)
        assert float(d["box_length"]) == pytest.approx(L)
        assert float(d["box_over_lambda_c"]) == pytest.approx(L / critical_wavelength(NU, 0.9))
        assert float(d["window_exponent"][0]) == pytest.approx(-(1.0 - 10.0 / L), abs=0.003)


def test_needs_two_sizes_and_is_left_out_otherwise():
    ds = ensemble([10000])
    fs = FiniteSize()
    assert NEEDS_SIZES in fs.missing(ds)
    with pytest.raises(ValueError, match="differ in n_particles.*only N = \\[10000\\]"):
        fs.compute(ds)
    with pytest.raises(ValueError, match="needs the variable 'energy'"):
        fs.compute(ds.drop_vars("energy"))
    assert "finite_size" in ANALYSES
    assert not ANALYSES["finite_size"](AnalysisOptions()).missing(ensemble([10000, 40000]))


def test_decay_window_option_comes_first():
    fs = ANALYSES["finite_size"](AnalysisOptions(decay_window=(20.0, 500.0)))
    assert fs.windows[0] == (20.0, 500.0) and len(fs.windows) == 3
    fs = ANALYSES["finite_size"](AnalysisOptions(decay_window=(40.0, 1000.0)))
    assert fs.windows == ((40.0, 1000.0), (40.0, 400.0))


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"windows": [(10.0, 5.0)]}, "0 < tau_min < tau_max"),
        ({"windows": [(10.0,)]}, "not a pair"),
        ({"windows": []}, "is empty"),
        ({"delta": -0.1}, "delta"),
        ({"tau_low": float("nan")}, "tau_low"),
    ],
)
def test_bad_parameters_are_clear_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        FiniteSize(**kw)


def test_figure_and_report_section(tmp_path):
    from study.report import FINITE_SIZE_FIGURE, finite_size_section

    ds = ensemble([10000, 40000], rs=(0.9, 0.6), seeds=4)
    fs = FiniteSize().compute(ds)
    figures: list = []
    lines = finite_size_section({"finite_size": fs}, tmp_path, figures)
    assert (tmp_path / FINITE_SIZE_FIGURE).stat().st_size > 10_000
    text = "\n".join(lines)
    assert "## Exponent against system size" in text
    # one row per (r, N) and one trend row per r
    assert text.count("| 0.9 | ") == 3 and text.count("| 0.6 | ") == 3
    assert "tau_steep ~ L^z" in text
    assert finite_size_section({}, tmp_path, []) == []


def test_cases_are_sorted_once_r_falling_then_n_rising():
    """by_size (the report's table and the figure) and the trends are in one order: r falling, then N
    rising, whatever the order of the realizations."""
    ds = ensemble([40000, 10000, 90000], rs=(0.6, 0.9), seeds=3, tau_s_of_L=lambda L: 1e9)
    ds = ds.isel(realization=np.random.default_rng(1).permutation(ds.sizes["realization"]))
    fs = FiniteSize(windows=[(40.0, 1000.0)]).compute(ds)
    order = [(float(c["restitution"]), int(c["n_particles"])) for c, _ in fs.by_size]
    assert order == [(0.9, 10000), (0.9, 40000), (0.9, 90000), (0.6, 10000), (0.6, 40000), (0.6, 90000)]
    assert sorted(map(id, (d for _, d in fs.by_size))) == sorted(map(id, (d for _, d in fs.per_case)))
    assert list(fs.trends) == [(0.9, NU), (0.6, NU)]
    for (r, _nu), tr in fs.trends.items():
        assert tr["n_particles"] == [10000, 40000, 90000]
        assert tr["box_length"] == [float(d["box_length"]) for c, d in fs.by_size if c["restitution"] == r]


def test_onset_without_an_error_says_why():
    # a case of one seed has no jackknife; with several seeds a NaN error means that a delete-one-seed
    # ensemble shows no persistent rise (the 99856 case of jobs/finite_size/large/report.md)
    assert format_onset(207.0, 0.1, 4) == "207 +- 21"
    assert format_onset(207.0, math.nan, 1) == "207 (one seed: no error)"
    assert "not persistent" in format_onset(207.0, math.nan, 4)
    assert format_onset(math.nan, math.nan, 4) == "none seen"
    ds = ensemble([10000, 40000], seeds=1)
    fs = FiniteSize().compute(ds)
    for case, d in fs.per_case:
        assert math.isfinite(float(d["tau_steep"])) and math.isnan(float(d["tau_steep_err"]))
        (onset, _amin) = fs.summary_rows(case)
        assert onset[1].endswith("(one seed: no error)")
