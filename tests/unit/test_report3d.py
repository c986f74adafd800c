"""Analyses, figures and report of a 3D campaign (spheres): a real tiny campaign end to end, and the
dimension-dependent formulas (Sonine polynomials, Maxwellian, k_c) against independent computations."""

from __future__ import annotations

import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

import study
from study.analysis.dimension import FCC_PEAKS, HCP_PEAKS, campaign_dimension, decay_prediction
from study.analysis.velocity import maxwell_speed_pdf, sonine_s2, sonine_s3, sonine_speed_pdf
from study.hydro import critical_wavenumber

PNG = b"\x89PNG\r\n\x1a\n"

TINY3 = {
    "campaign": {"name": "tiny3d", "description": "3D report test"},
    "scene": {"dimension": 3, "n_particles": 700, "packing_fraction": 0.25, "tc": 2.5e-6, "equilibrate": 20},
    "grid": {"restitution": [0.9, 0.6], "seed": {"start": 0, "count": 1}},
    "sampling": {"tau_min": 0.1, "tau_max": 20.0, "samples": 14},
    "probes": {
        "names": ["energy", "clusters", "rdf", "collision_counts", "snapshot", "velocity", "flow", "order"],
        "snapshot": {"taus": [1.0, 20.0]},
        "order": {"cutoff": 1.4, "threshold": 0.7, "min_neighbours": 7, "taus": [1.0, 20.0]},
        "flow": {"box": 3.0, "taus": [1.0, 20.0]},
    },
}


@pytest.fixture(scope="module")
def campaign3d(tmp_path_factory):
    out = tmp_path_factory.mktemp("c3d")
    study.run_campaign(TINY3, out, workers=1)
    return out


def test_a_3d_campaign_reports_in_3d(campaign3d):
    from study.report import report_campaign

    path = report_campaign(campaign3d)
    text = path.read_text()
    linked = re.findall(r"!\[[^]]*\]\(([^)]+\.png)\)", text)
    for name in (
        "fig1_snapshots_r0.9.png",
        "fig4_pair_correlation.png",
        "order_q6.png",
        "snapshots_q6_r0.6.png",
    ):
        assert name in linked
    for name in linked:
        assert (path.parent / name).read_bytes()[:8] == PNG, name
    assert "order_psi6.png" not in linked
    assert not re.search(r"\bdisks?\b", text, re.IGNORECASE)  # the text follows the dimension
    assert "spheres" in text
    assert "24 nu g(nu) vbar0" in text and "(1 - nu/2)" in text  # the 3D Enskog rate and contact value
    assert "-1.5 (prediction -d/2" in text  # decay exponent against E ~ t^(-3/2)
    assert "fcc 1.000, 1.414, 1.732, 2.000; hcp 1.000, 1.414, 1.633, 1.732, 1.915, 2.000" in text
    assert "81 - 17r" in text  # the 3D a2 theory of van Noije & Ernst
    assert "258.05" not in text  # the 2D paper's t_E^-1(0) is no reference for spheres


def test_3d_analyses_use_the_3d_theory_values(campaign3d):
    from solver.probes import sonine_a2_theory
    from study.analysis import run_analyses
    from study.ensemble import open_ensemble

    ds = open_ensemble(campaign3d)
    assert campaign_dimension(ds) == 3
    res = run_analyses(ds)
    for case, d in res["velocity"].per_case:
        assert float(d["a2_theory"]) == pytest.approx(sonine_a2_theory(case["restitution"], 3))
    for case, d in res["flow"].per_case:
        assert float(d["critical_wavenumber"]) == pytest.approx(
            critical_wavenumber(0.25, case["restitution"], 3)
        )
    assert res["order"].order_parameter == "q6"
    assert "q6_mean" in res["order"].results and "psi6_mean" not in res["order"].results
    # spheres of a gas at nu = 0.25 have few bonds of crystal order; q6 of a few random bonds is large
    q = res["order"].results["q6_mean"].values
    assert np.nanmax(q) < 1.0 and np.nanmin(q[np.isfinite(q)]) > 0.1


def test_campaign_dimension_reads_the_runs_and_refuses_a_mix():
    assert campaign_dimension(SimpleNamespace(attrs={}, coords={}, data_vars={})) == 2
    assert campaign_dimension(SimpleNamespace(attrs={"dimension": np.int64(3)}, coords={}, data_vars={})) == 3
    import xarray as xr

    mixed = xr.Dataset(coords={"dimension": ("realization", [2, 3]), "run_id": ("realization", ["a2", "b3"])})
    with pytest.raises(ValueError, match=r"dimension 2: a2; dimension 3: b3"):
        campaign_dimension(mixed)
    # the coordinate wins over an attribute (an ensemble keeps no attribute named like a coordinate)
    assert (
        campaign_dimension(xr.Dataset(coords={"dimension": ("realization", [3, 3])}, attrs={"dimension": 2}))
        == 3
    )
    with pytest.raises(ValueError, match="expected 2"):
        campaign_dimension(xr.Dataset(coords={"dimension": ("realization", [4])}))
    assert decay_prediction(3) == 1.5 and decay_prediction(2) == 1.0


@pytest.mark.parametrize("d", [2, 3])
def test_sonine_polynomials_are_orthogonal_under_the_maxwellian(d):
    c = np.linspace(0.0, 12.0, 200001)
    w = maxwell_speed_pdf(c, d)
    x = c * c

    def mean(f):
        return float(np.trapezoid(w * f, c))

    assert mean(np.ones_like(c)) == pytest.approx(1.0, abs=1e-9)
    assert mean(x) == pytest.approx(d / 2.0, abs=1e-9)  # <c^2> = d/2
    assert mean(sonine_s2(x, d)) == pytest.approx(0.0, abs=1e-9)
    assert mean(sonine_s3(x, d)) == pytest.approx(0.0, abs=1e-9)
    assert mean(sonine_s2(x, d) * sonine_s3(x, d)) == pytest.approx(0.0, abs=1e-9)
    assert mean(x * sonine_s2(x, d)) == pytest.approx(0.0, abs=1e-9)
    # a2 = <c^4>/<c^4>_M - 1 of the Sonine form, for any a2
    a2 = 0.1
    p = sonine_speed_pdf(c, a2, d=d)
    c4 = d * (d + 2) / 4.0
    assert float(np.trapezoid(p * x * x, c)) / c4 - 1.0 == pytest.approx(a2, abs=1e-9)


def test_critical_wavenumber_3d_from_the_dimensional_formula():
    # k_c^2 = rho zeta / (2 eta) with SI quantities: m = 2 kg, T = 3 J, d = 1e-3 m
    m, T, d, nu, r = 2.0, 3.0, 1e-3, 0.25, 0.8
    g = (1 - nu / 2) / (1 - nu) ** 3
    n = 6 * nu / (math.pi * d**3)
    t_E_inv = 24 * nu * g * math.sqrt(T / m) / (math.sqrt(math.pi) * d)
    zeta = (1 - r * r) * t_E_inv / 3  # E = (1 + tau)^-2, tau = (1 - r^2) t / (6 t_E)
    eta0 = 5 / (16 * d * d) * math.sqrt(m * T / math.pi)
    eta = eta0 * ((1 + 1.6 * nu * g) ** 2 / g + 768 * nu * nu * g / (25 * math.pi))
    kc = math.sqrt(n * m * zeta / (2 * eta))
    assert critical_wavenumber(nu, r, 3) == pytest.approx(kc * d, rel=1e-12)
    assert critical_wavenumber(nu, r) != pytest.approx(kc * d, rel=1e-3)  # the 2D value differs
    with pytest.raises(ValueError, match="0.7405"):
        critical_wavenumber(0.8, r, 3)


def test_crystal_peaks_are_the_fcc_and_hcp_shells():
    assert FCC_PEAKS == pytest.approx([1.0, math.sqrt(2), math.sqrt(3), 2.0])
    assert set(np.round(HCP_PEAKS, 6)) - set(np.round(FCC_PEAKS, 6)) == {
        round(math.sqrt(8 / 3), 6),
        round(math.sqrt(11 / 3), 6),
    }
