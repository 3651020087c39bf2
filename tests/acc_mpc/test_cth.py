"""The constant-time-gap baseline's gains: closed-loop and string stability, checked with python-control.

The truck's command acts through a 0.1 s dead time (Padé, order 3) and a 0.4 s lag; string stability
is ``|Γ(jω)| ≤ 1`` at all frequencies for the gap-error transfer of identical followers.
"""

from __future__ import annotations

import numpy as np
import pytest

from acc_mpc.baselines import CTHConfig, cth_gap_error_transfer, design_cth_gains, string_stability_peak
from vehicle_models.truck import TruckParams

TRUCK = TruckParams()


def _gamma(kp: float, kv: float, h: float, lag: float = TRUCK.actuator_lag, dead: float = TRUCK.dead_time):
    return cth_gap_error_transfer(kp, kv, h, lag, dead)


def test_default_gains_are_string_stable_with_lag_and_dead_time():
    cfg = CTHConfig()
    gamma = _gamma(cfg.kp, cfg.kv, cfg.time_gap)
    assert string_stability_peak(gamma) <= 1.0 + 1e-6
    # Γ(0) = 1: the gap error passes unchanged at very low frequency, it is never amplified
    assert abs(gamma(1e-6j)) == pytest.approx(1.0, abs=1e-6)
    poles = np.asarray(gamma.poles())
    assert np.all(poles.real < 0)  # closed loop stable
    own = poles[np.abs(poles) < 10]  # the truck's poles (Padé poles are far left)
    assert np.min(-own.real / np.abs(own)) >= 0.5  # well damped


def test_string_instability_is_detected_for_too_short_a_gap():
    cfg = CTHConfig()
    # h below 2·(lag + dead time) = 1 s: the same gains amplify gap errors along a string
    assert string_stability_peak(_gamma(cfg.kp, cfg.kv, 0.6)) > 1.05
    # and the truck's lag and dead time matter: stiffer gains that are string stable for an ideal
    # vehicle amplify gap errors on this truck
    assert string_stability_peak(_gamma(0.6, 1.0, 1.0, lag=0.0, dead=0.0)) <= 1.0 + 1e-6
    assert string_stability_peak(_gamma(0.6, 1.0, 1.0)) > 1.02


def test_design_returns_string_stable_gains_and_refuses_impossible_gaps():
    kp, kv, peak = design_cth_gains(
        1.8,
        TRUCK.actuator_lag,
        TRUCK.dead_time,
        kp_grid=np.array([0.1, 0.2, 0.28]),
        kv_grid=np.array([0.35, 0.6]),
    )
    assert peak <= 1.0 + 1e-6
    assert string_stability_peak(_gamma(kp, kv, 1.8)) <= 1.0 + 1e-6
    # the defaults are the design's result on its full grid (see acc_mpc/baselines.py)
    assert (kp, kv) == (CTHConfig().kp, CTHConfig().kv)
    with pytest.raises(ValueError, match="string-stable"):
        design_cth_gains(
            0.5, TRUCK.actuator_lag, TRUCK.dead_time, kp_grid=np.array([0.2]), kv_grid=np.array([0.5])
        )


# --- the production-like behaviour (acc_mpc/baselines.py docstring) -------------------------------
def _obs(lead_x: float, lead_v: float, ego_v: float, lead_a: float = 0.0, grade: float = 0.0):
    from vehicle_models.roles import Observation
    from vehicle_models.scene import Road, Scene, VehicleState

    road = Road(n_lanes=2, speed_limit=27.0)
    ego = VehicleState(0, 0.0, road.lane_center(0), 0, ego_v, 0.0, 16.5, 2.6)
    vehicles = [ego]
    if lead_x is not None:
        vehicles.append(VehicleState(1, lead_x, road.lane_center(0), 0, lead_v, lead_a))
    return Observation(Scene(time=0.0, road=road, vehicles=tuple(vehicles), ego_id=0), 25.0, grade=grade)


def test_a_cut_in_that_pulls_away_is_not_braked_for():
    from acc_mpc.baselines import CTHController

    # 10 m gap (0.4 s) at 24 m/s: far inside the 1.8 s time gap
    opening = CTHController().step(_obs(14.5, 26.5, 24.0))  # the lead is 2.5 m/s faster
    assert opening.info["emergency"] == 0.0 and opening.accel >= 0.0
    legacy = CTHController(CTHConfig(saturation_min_gap=1.0, opening_speed=1e9, ka=0.0))
    assert legacy.step(_obs(14.5, 26.5, 24.0)).accel < -0.1  # the old baseline braked here
    # at the same gap and equal speeds the spacing term still brakes, limited to gap_accel_limit
    same = CTHController().step(_obs(14.5, 24.0, 24.0))
    assert -CTHConfig().gap_accel_limit - 1e-9 <= same.accel < -0.05


def test_lead_acceleration_feed_forward_is_string_stable_and_acts():
    from acc_mpc.baselines import CTHController, design_cth_feedforward

    cfg = CTHConfig()
    ka_max = design_cth_feedforward(cfg.kp, cfg.kv, cfg.time_gap, TRUCK.actuator_lag, TRUCK.dead_time)
    assert ka_max == pytest.approx(0.85) and 0 < cfg.ka <= ka_max / 2 + 1e-12
    gamma = cth_gap_error_transfer(
        cfg.kp, cfg.kv, cfg.time_gap, TRUCK.actuator_lag, TRUCK.dead_time, ka=cfg.ka
    )
    assert string_stability_peak(gamma) <= 1.0 + 1e-6
    too_much = cth_gap_error_transfer(
        cfg.kp, cfg.kv, cfg.time_gap, TRUCK.actuator_lag, TRUCK.dead_time, ka=1.2
    )
    assert string_stability_peak(too_much) > 1.01
    # at the desired gap and equal speeds, a braking lead is answered at once by ka·a_lead
    gap = cfg.standstill_gap + cfg.time_gap * 20.0
    calm = CTHController().step(_obs(gap + 4.5, 20.0, 20.0))
    braking = CTHController().step(_obs(gap + 4.5, 20.0, 20.0, lead_a=-2.0))
    assert braking.accel == pytest.approx(calm.accel - cfg.ka * 2.0, abs=1e-9)


def test_above_the_set_speed_it_coasts_within_the_allowance_and_brakes_beyond():
    from acc_mpc.baselines import CTHController

    cfg = CTHConfig()
    coast = -float(TRUCK.resistance_force(25.5, -0.02)) / TRUCK.effective_mass  # > 0 on a 2 % descent
    inside = CTHController().step(_obs(None, 0.0, 25.5, grade=-0.02))
    assert inside.accel == pytest.approx(min(coast, TRUCK.max_acceleration(25.5, -0.02)), abs=1e-9)
    beyond = CTHController().step(_obs(None, 0.0, 25.0 + cfg.overspeed + 0.5, grade=-0.02))
    assert beyond.accel == pytest.approx(-cfg.ks * (cfg.overspeed + 0.5), abs=1e-9)
    no_band = CTHController(CTHConfig(overspeed=0.0)).step(_obs(None, 0.0, 25.5, grade=-0.02))
    assert no_band.accel == pytest.approx(-cfg.ks * 0.5, abs=1e-9)


def test_the_mpcs_emergency_rule_brakes_for_a_lead_braking_hard():
    from acc_mpc.baselines import CTHController
    from acc_mpc.config import MPCConfig
    from acc_mpc.mpc import EMERGENCY_MARGIN, emergency_decel

    # 30 m gap at equal speeds 25 m/s, the lead braking at 6 m/s²: no closing speed yet, so the
    # kinematic override sees nothing; the MPCs' rule does
    obs = _obs(34.5, 25.0, 25.0, lead_a=-6.0)
    need = emergency_decel(obs.scene.ego, [obs.scene.vehicles[1]], MPCConfig())
    assert need > CTHConfig().comfort.decel(25.0)
    cmd = CTHController().step(obs)
    assert cmd.info["emergency"] == 1.0
    assert cmd.accel == pytest.approx(-min(need * EMERGENCY_MARGIN, TRUCK.max_brake_decel), abs=1e-9)
    off = CTHController(CTHConfig(emergency_braking=False)).step(obs)
    assert off.info["emergency"] == 0.0 and off.accel > cmd.accel
