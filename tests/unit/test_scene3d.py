"""Scene(dimension=...): 3D physics (box, Enskog rate, tau), validation, serialisation, campaign key."""

import math

import numpy as np
import pytest

from solver.scene import MAX_PACKING_FRACTION, MAX_PACKING_FRACTION_3D, Scene, contact_value, enskog_rate
from study.spec import parse_spec

SPEC = """
[scene]
n_particles = 10000
equilibrate = 100
[grid]
seed = [0, 1]
{extra}
[sampling]
tau_min = 0.1
tau_max = 10
samples = 8
[probes]
names = ["energy"]
"""


def test_default_dimension_is_2_and_2d_is_unchanged():
    s = Scene(1000, packing_fraction=0.3)
    assert s.dimension == 2
    d = 1e-3
    assert s.box_length == pytest.approx(math.sqrt(1000 * math.pi * d * d / 4 / 0.3), rel=1e-15)
    assert contact_value(0.3) == contact_value(0.3, 2)
    rate = 8 * 0.3 * (1 - 7 * 0.3 / 16) / (1 - 0.3) ** 2 * s.vbar0 / (math.sqrt(math.pi) * d)
    assert 1.0 / s.t_E0 == pytest.approx(rate, rel=1e-14)
    assert s.tau_of(1.0) == pytest.approx((1 - 0.81) / (4 * s.t_E0), rel=1e-15)


def test_3d_box_holds_the_volume_fraction():
    rng = np.random.default_rng(1)
    d = rng.uniform(0.5e-3, 1.5e-3, 500)
    s = Scene(500, packing_fraction=0.2, diameters=tuple(d), dimension=3)
    L = s.box_length
    assert np.sum(np.pi * d**3 / 6) / L**3 == pytest.approx(0.2, rel=1e-14)
    mono = Scene(4000, packing_fraction=0.25, dimension=3)
    # N pi d^3 / 6 = nu L^3
    assert 4000 * math.pi * 1e-9 / 6 == pytest.approx(0.25 * mono.box_length**3, rel=1e-14)


def test_3d_contact_value_is_carnahan_starling():
    for nu in (0.05, 0.25, 0.45):
        g = contact_value(nu, 3)
        # Carnahan-Starling: Z = (1 + nu + nu^2 - nu^3) / (1 - nu)^3 = 1 + 4 nu g
        z = (1 + nu + nu**2 - nu**3) / (1 - nu) ** 3
        assert 1 + 4 * nu * g == pytest.approx(z, rel=1e-14)
    assert contact_value(0.0, 3) == 1.0


def test_3d_enskog_rate_is_the_dilute_boltzmann_rate_times_g():
    # dilute limit: omega = n pi d^2 <|v_rel|>, <|v_rel|> = 4 sqrt(T / (pi m)) for Maxwellians
    nu, vbar, d = 1e-6, 0.3, 2e-3
    n = 6 * nu / (math.pi * d**3)
    boltzmann = n * math.pi * d * d * 4 * vbar / math.sqrt(math.pi)
    assert enskog_rate(nu, vbar, d, 3) == pytest.approx(boltzmann * contact_value(nu, 3), rel=1e-14)
    # mean relative speed of two Maxwellians with sqrt(T/m) = vbar, sampled
    rng = np.random.default_rng(0)
    v = rng.normal(scale=vbar, size=(2, 400_000, 3))
    mean_rel = np.linalg.norm(v[0] - v[1], axis=1).mean()
    assert mean_rel == pytest.approx(4 * vbar / math.sqrt(math.pi), rel=5e-3)


def test_3d_tau_is_2d_times_4_over_6():
    a = Scene(1000, packing_fraction=0.25, restitution=0.8, dimension=3)
    assert a.tau_of(2.0) == pytest.approx((1 - 0.64) * 2.0 / (6 * a.t_E0), rel=1e-15)
    assert a.t_of(a.tau_of(3.0)) == pytest.approx(3.0, rel=1e-14)


def test_mean_energy_loss_per_collision_is_one_minus_r2_times_t():
    # the step of the tau derivation (Scene.tau_of): flux-weighted <v_n^2> = 4 T / m, so
    # <dK> = m12 (1 - r^2) <v_n^2> / 2 = (1 - r^2) T for equal masses, in 3D as in 2D
    rng = np.random.default_rng(2)
    m, T, r = 1.0, 0.04, 0.7
    for dim in (2, 3):
        v1, v2 = rng.normal(scale=math.sqrt(T / m), size=(2, 400_000, dim))
        n = rng.normal(size=(400_000, dim))
        n /= np.linalg.norm(n, axis=1)[:, None]
        vn = np.sum((v1 - v2) * n, axis=1)
        w = np.where(vn < 0, -vn, 0.0)  # collision rate of a pair is proportional to |v_n| (approaching)
        dK = 0.5 * (m / 2) * (1 - r * r) * vn**2
        assert np.sum(w * dK) / np.sum(w) == pytest.approx((1 - r * r) * T, rel=1e-2)


@pytest.mark.parametrize("bad", [1, 4, 0, -3, 2.0, 3.5, "3", True, None])
def test_bad_dimension_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match="dimension"):
        Scene(100, dimension=bad)
    with pytest.raises(ValueError, match="dimension"):
        contact_value(0.2, bad)


def test_3d_refuses_packing_fractions_above_its_initialiser_limit():
    Scene(1000, packing_fraction=MAX_PACKING_FRACTION_3D, dimension=3)
    with pytest.raises(ValueError, match="packing_fraction.*3D"):
        Scene(1000, packing_fraction=MAX_PACKING_FRACTION_3D + 0.01, dimension=3)
    assert MAX_PACKING_FRACTION_3D < MAX_PACKING_FRACTION
    Scene(1000, packing_fraction=MAX_PACKING_FRACTION_3D + 0.01)  # 2D allows it


def test_to_dict_from_dict_round_trip_and_old_dicts_are_2d():
    s = Scene(300, packing_fraction=0.2, dimension=3, masses=tuple(np.linspace(1, 2, 300)))
    d = s.to_dict()
    assert d["dimension"] == 3
    assert Scene.from_dict(d) == s
    d2 = Scene(300).to_dict()
    del d2["dimension"]  # a dict written before scenes had a dimension
    assert Scene.from_dict(d2).dimension == 2
    assert Scene.from_dict(d2) == Scene(300)


def test_2d_run_ids_are_those_before_dimension_existed():
    # the ids of SPEC's two runs computed at commit d8e8ad5, before Scene had a dimension
    before = [
        "f73aa7f96cf868f22198ad71ea8f2e8733d321996ba13906cdc6ef8220a98dbc",
        "f4169c0d66358013c1b1e502ae19902e9516e0f10386632b7e2055037028d3d1",
    ]
    spec = parse_spec(SPEC.format(extra=""), check_probes=False)
    assert [r.run_id for r in spec.runs] == before
    explicit = parse_spec(SPEC.format(extra="dimension = [2]"), check_probes=False)
    assert [r.run_id for r in explicit.runs] == before


def test_dimension_is_a_grid_key_and_3d_ids_differ():
    spec = parse_spec(SPEC.format(extra="dimension = [2, 3]"), check_probes=False)
    assert sorted(r.scene().dimension for r in spec.runs) == [2, 2, 3, 3]
    assert len({r.run_id for r in spec.runs}) == 4
    with pytest.raises(ValueError, match="integer"):
        parse_spec(SPEC.format(extra="dimension = [2.5]"), check_probes=False)


def test_run_files_get_the_dimension_attribute_in_2d_too():
    from study.io import scene_attrs

    assert scene_attrs(Scene(100))["dimension"] == 2
    assert scene_attrs(Scene(100, dimension=3))["dimension"] == 3


def test_expected_cost_follows_the_3d_tau():
    spec = parse_spec(SPEC.format(extra="dimension = [2, 3]"), check_probes=False)
    c2 = {r.params["seed"]: r for r in spec.runs if r.params["dimension"] == 2}
    c3 = {r.params["seed"]: r for r in spec.runs if r.params["dimension"] == 3}
    # the same runs but for the Haff term, 4 -> 6 collisions per particle per (1 - r^2)^-1 ln(1 + tau)
    n, r2 = 10000, 1 - 0.9**2
    extra = n * 2.0 / r2 * math.log1p(10.0)
    assert c3[0].expected_cost() - c2[0].expected_cost() == pytest.approx(extra, rel=1e-12)
