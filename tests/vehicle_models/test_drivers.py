import numpy as np
import pytest

from vehicle_models.drivers import (
    IDMParams,
    MOBILParams,
    idm_acceleration,
    idm_equilibrium_gap,
    mobil_incentive,
    sample_drivers,
)


def test_idm_free_road_and_equilibrium():
    p = IDMParams()
    assert idm_acceleration(0.0, np.inf, 0.0, p) == pytest.approx(p.a_max)
    assert idm_acceleration(p.v0, np.inf, p.v0, p) == pytest.approx(0.0, abs=1e-12)
    v = 20.0
    s_eq = idm_equilibrium_gap(v, p)
    assert idm_acceleration(v, s_eq, v, p) == pytest.approx(0.0, abs=1e-10)


def test_idm_follower_converges_to_equilibrium_gap():
    p = IDMParams()
    dt, v_lead = 0.05, 20.0
    x_l, x_f, v_f = 100.0, 0.0, 25.0
    for _ in range(int(180 / dt)):
        a = idm_acceleration(v_f, x_l - 4.5 - x_f, v_lead, p)
        v_f = max(v_f + a * dt, 0.0)
        x_f += v_f * dt
        x_l += v_lead * dt
    assert v_f == pytest.approx(v_lead, abs=1e-3)
    assert x_l - 4.5 - x_f == pytest.approx(idm_equilibrium_gap(v_lead, p), abs=0.05)


def test_idm_contact_brakes_hard_without_nan():
    a = idm_acceleration(20.0, -1.0, 10.0)
    assert np.isfinite(a) and a == pytest.approx(-IDMParams().b_max)


def test_mobil_safety_and_incentive():
    p = MOBILParams(politeness=0.0, threshold=0.2, right_bias=0.0)
    inc, safe, change = mobil_incentive(-1.0, 0.5, 0.0, -0.1, 0.0, 0.0, p)
    assert inc == pytest.approx(1.5) and safe and change
    _, safe, change = mobil_incentive(-1.0, 0.5, 0.0, -5.0, 0.0, 0.0, p)
    assert not safe and not change
    # a polite driver does not force the new follower to brake for a small gain
    _, _, change = mobil_incentive(0.0, 0.3, 0.0, -1.0, 0.0, 0.0, MOBILParams(politeness=0.5, right_bias=0.0))
    assert not change


def test_sample_drivers_is_seeded():
    a = sample_drivers(10, np.random.default_rng(3))
    b = sample_drivers(10, np.random.default_rng(3))
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert np.all(a["politeness"] <= 0.5) and np.all(a["v0"] > 0)
    assert np.std(a["v0"]) > 0
