"""The controller factory, the simple predictors and the constant-time-gap baseline in closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acc_mpc import (
    ConstantVelocityPredictor,
    CTHConfig,
    CTHController,
    MPCConfig,
    PredictiveMPC,
    make_controller,
)
from acc_mpc.harness import (
    ScriptedScenario,
    ScriptedVehicle,
    corrected_fuel,
    run_closed_loop,
    standard_scenarios,
)
from acc_mpc.ocp import discretisation
from acc_mpc.predictors import oracle_hypotheses, vehicles_in_ego_lane
from vehicle_models.roles import Controller, Observation, Predictor, Trajectory
from vehicle_models.scene import Road, Scene, VehicleState
from vehicle_models.truck import TruckParams

ROAD = Road(n_lanes=2, speed_limit=27.0)
TRUCK = TruckParams()


def _scene(*others: VehicleState, ego_v: float = 20.0, t: float = 0.0) -> Scene:
    ego = VehicleState(0, 0.0, ROAD.lane_center(0), 0, ego_v, 0.0, 16.5, 2.6)
    return Scene(time=t, road=ROAD, vehicles=(ego, *others), ego_id=0)


def _car(vid: int, x: float, lane: int, v: float, y: float | None = None) -> VehicleState:
    return VehicleState(vid, x, ROAD.lane_center(lane) if y is None else y, lane, v)


# --- factory -------------------------------------------------------------------------------------
@pytest.mark.slow
def test_factory_builds_every_controller_with_the_role():
    for name in ("cth", "mpc-cv", "mpc-oracle"):
        ctrl = make_controller(name)
        assert isinstance(ctrl, Controller) and ctrl.name == name
    lk = make_controller("mpc-levelk", predictor=ConstantVelocityPredictor())
    assert lk.name == "mpc-levelk" and not lk.needs_true_future
    assert make_controller("mpc-oracle").needs_true_future
    tuned = make_controller("mpc-cv", time_gap=2.0, solver="ipopt")
    assert tuned.config.time_gap == 2.0 and tuned.mpc.solver_name == "ipopt"
    assert make_controller("cth", time_gap=2.2).config.time_gap == 2.2
    assert make_controller("mpc-cv", config=MPCConfig(n_steps=12)).config.n_steps == 12


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: make_controller("pid"), "unknown controller"),
        (lambda: make_controller("mpc-levelk"), "needs a predictor"),
        (lambda: make_controller("cth", predictor=ConstantVelocityPredictor()), "takes no predictor"),
        (lambda: make_controller("mpc-cv", horizon_s=4.0), "unknown option"),
        (lambda: make_controller("cth", kp_gain=1.0), "unknown option"),
        (lambda: make_controller("mpc-cv", time_gap=0.5), "time_gap"),
        (lambda: make_controller("mpc-cv", solver="magic"), "solver"),
        (lambda: PredictiveMPC(object()), "lacks reset"),
    ],
)
def test_factory_errors_are_clear(call, message):
    with pytest.raises(ValueError, match=message):
        call()


# --- predictors ----------------------------------------------------------------------------------
def test_constant_velocity_predictor_gives_the_lead_only():
    pred = ConstantVelocityPredictor()
    assert isinstance(pred, Predictor)
    scene = _scene(_car(1, 60.0, 0, 18.0), _car(2, 30.0, 1, 25.0), _car(3, 120.0, 0, 22.0))
    out = pred.predict(scene)
    assert list(out.targets) == [1]
    (hyp,) = out.hypotheses()
    assert hyp.probability == 1.0 and hyp.in_ego_lane.all()
    np.testing.assert_allclose(np.diff(hyp.trajectory.x) / np.diff(hyp.trajectory.t), 18.0)
    assert pred.predict(_scene(_car(2, 30.0, 1, 25.0))).targets == {}


def test_lane_occupancy_decides_the_lead():
    # a car straddling the marking (its lane field says 1) already occupies the ego lane
    straddling = _car(2, 40.0, 1, 20.0, y=ROAD.lane_width + 0.5)
    assert [v.id for v in vehicles_in_ego_lane(_scene(straddling))] == [2]
    assert vehicles_in_ego_lane(_scene(_car(2, 40.0, 1, 20.0))) == []
    assert vehicles_in_ego_lane(_scene(_car(4, -20.0, 0, 30.0))) == []  # behind: not a lead


def test_oracle_hypotheses_use_the_true_lateral_path():
    t = np.arange(0.0, 6.01, 0.1)
    y = np.where(t < 2.0, ROAD.lane_center(1), ROAD.lane_center(0))
    cut_in = Trajectory(t, 50.0 + 20.0 * t, y, np.full(t.size, 20.0), np.where(t < 2.0, 1, 0))
    stays = Trajectory(
        t, 30.0 + 25.0 * t, np.full(t.size, ROAD.lane_center(1)), np.full(t.size, 25.0), np.ones(t.size, int)
    )
    scene = _scene(_car(2, 50.0, 1, 20.0), _car(3, 30.0, 1, 25.0))
    hyps = oracle_hypotheses(scene, {2: cut_in, 3: stays, 0: stays})
    assert [h.vehicle_id for h in hyps] == [2]
    np.testing.assert_array_equal(hyps[0].in_ego_lane, t >= 2.0)
    assert hyps[0].probability == 1.0


# --- the constant-time-gap baseline ------------------------------------------------------------------
def test_cth_free_road_tracks_set_speed_within_limits():
    sc = ScriptedScenario("free", 60.0, 25.0, 18.0, (), ROAD)
    res = run_closed_loop(make_controller("cth"), sc)
    np.testing.assert_allclose(res.v[res.t > 50], 25.0, atol=0.1)
    assert np.all(res.a_cmd <= TRUCK.max_acceleration(res.v) + 1e-9)
    assert np.max(np.abs(np.diff(res.a_cmd))) <= CTHConfig().comfort.jerk_low_speed * sc.dt + 1e-9


def test_cth_follows_and_brakes_without_collision():
    scs = {s.title: s for s in standard_scenarios()}
    sc = ScriptedScenario("approach", 45.0, 25.0, 23.0, (ScriptedVehicle(1, 74.5, 20.0, 0),), ROAD)
    res = run_closed_loop(make_controller("cth"), sc)
    np.testing.assert_allclose(res.gap[res.t > 35], 5.0 + 1.8 * 20.0, atol=0.5)
    brake = run_closed_loop(make_controller("cth"), scs["lead-brakes-3"])
    assert brake.metrics["collision"] == 0.0 and brake.metrics["min_gap_m"] > 2.0


def test_cth_emergency_override_and_bad_input():
    ctrl = CTHController()
    close = _scene(_car(1, 12.0, 0, 10.0), ego_v=25.0)  # 7.5 m gap, closing at 15 m/s
    cmd = ctrl.step(Observation(close, set_speed=25.0))
    assert cmd.info["emergency"] == 1.0 and cmd.accel < -CTHConfig().comfort.decel(25.0)
    ctrl.reset()
    bad = ctrl.step(Observation(close, set_speed=math.nan))
    assert bad.fallback is not None and bad.fallback.startswith("bad input") and bad.accel < 0


# --- dead-time compensation -----------------------------------------------------------------------
def test_plan_starts_one_dead_time_ahead_with_the_commands_sent():
    ctrl = make_controller("mpc-cv")
    ctrl._commands.extend([0.5, -1.0])  # the last two commands (0.05 s each) are still in the pipe
    t_ahead, state = ctrl._predict_start(0.0, 20.0, 0.2, 0.05)
    assert t_ahead == pytest.approx(TRUCK.dead_time)
    a_mat, b_vec = discretisation(0.05, TRUCK.actuator_lag)
    expected = np.array([0.0, 20.0, 0.2])
    for u in (0.5, -1.0):
        expected = a_mat @ expected + b_vec * u
    np.testing.assert_allclose(state, expected, atol=1e-12)
    off = make_controller("mpc-cv", compensate_dead_time=False)
    assert off._predict_start(0.0, 20.0, 0.2, 0.05)[0] == 0.0


def test_corrected_fuel_uses_the_kinetic_energy_difference():
    sc = ScriptedScenario("free", 5.0, 25.0, 20.0, (), ROAD)
    res = run_closed_loop(make_controller("cth"), sc)
    ref = run_closed_loop(make_controller("cth"), ScriptedScenario("free", 5.0, 25.0, 21.0, (), ROAD))
    dke = 0.5 * TRUCK.mass * (ref.metrics["final_speed"] ** 2 - res.metrics["final_speed"] ** 2)
    assert corrected_fuel(res, ref) == pytest.approx(res.metrics["fuel_g"] + dke / (0.40 * 42.8e6) * 1000.0)


def test_mpc_nofuel_is_mpc_cv_without_the_fuel_terms():
    from acc_mpc.baselines import without_fuel

    nofuel = make_controller("mpc-nofuel", time_gap=2.0)
    assert nofuel.name == "mpc-nofuel" and isinstance(nofuel, Controller)
    w = nofuel.config.weights
    assert (w.fuel, w.terminal_energy, w.brake_energy) == (0.0, 0.0, 0.0)
    assert nofuel.config.time_gap == 2.0 and w.speed == MPCConfig().weights.speed > 0  # tracking kept
    assert without_fuel(MPCConfig(time_gap=2.0)) == nofuel.config
    # without the fuel cost it does not coast: behind a lead oscillating in speed it burns more fuel
    sc = {s.title: s for s in standard_scenarios()}["lead-oscillates"]
    fuel = {n: run_closed_loop(make_controller(n), sc).metrics["fuel_g"] for n in ("mpc-cv", "mpc-nofuel")}
    assert fuel["mpc-nofuel"] > 1.02 * fuel["mpc-cv"]
