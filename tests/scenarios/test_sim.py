"""Closed-loop simulator: collisions, faults, determinism, the oracle's future, traffic and perception."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.sim_support import BrokenController, ConstantController, IDMTestController, OracleTestController

from scenarios.perception import FaultSpec, Perception, PerceptionConfig, vehicle_state_prechecked
from scenarios.sim import SimOptions, grade_at, run_scenario
from scenarios.spec import EgoSpec, EventSpec, RandomTrafficSpec, RoadSpec, Scenario, VehicleSpec
from scenarios.traffic import Body, build_traffic
from scenarios.traffic.kernels import idm as _idm
from vehicle_models.drivers import IDMParams, idm_acceleration
from vehicle_models.scene import Road, VehicleState


def _scenario(vehicles=(), events=(), **kw) -> Scenario:
    base = dict(
        title="t",
        description="d",
        distance=400.0,
        duration=30.0,
        road=RoadSpec(n_lanes=3),
        ego=EgoSpec(lane=1, speed=20.0, set_speed=25.0),
        vehicles=tuple(vehicles),
        events=tuple(events),
    )
    base.update(kw)
    return Scenario(**base)


def test_forced_collision_is_detected_and_stops_the_run():
    # a stopped car 40 m ahead, the truck keeps accelerating: it must hit it (front impact)
    sc = _scenario([VehicleSpec(id=1, lane=1, x=45.0, v=0.0, desired_speed=0.1, lane_changes=False)])
    r = run_scenario(sc, ConstantController(accel=0.5))
    m = r.metrics
    assert m["collision"] and m["status"] == "collision" and m["collision_kind"] == "front"
    assert m["collision_vehicle"] == 1
    assert not m["fuel_valid"]
    # 40 m at ~20 m/s: about 2 s; the run stopped there
    assert 1.5 < m["collision_time_s"] < 2.6
    assert r.series["t"][-1] == pytest.approx(m["collision_time_s"], abs=0.06)
    assert m["min_gap_m"] <= 0.5
    assert m["min_ttc_s"] < 0.2


def test_no_collision_for_a_following_controller_and_deterministic():
    sc = _scenario(
        [VehicleSpec(id=1, lane=1, x=45.0, v=20.0, lane_changes=False)],
        [EventSpec(time=3.0, vehicle=1, kind="brake", decel=5.0, duration=2.0)],
        random_traffic=RandomTrafficSpec(n_vehicles=6),
        seed=3,
    )
    a = run_scenario(sc, IDMTestController(), options=SimOptions(duration=12.0))
    b = run_scenario(sc, IDMTestController(), options=SimOptions(duration=12.0))
    assert not a.metrics["collision"]
    for key in ("x", "v", "a", "gap"):
        np.testing.assert_array_equal(a.series[key], b.series[key])
    assert a.metrics["fuel_g"] == b.metrics["fuel_g"]
    # the brake event happened: the leader dropped to 10 m/s
    assert np.nanmin(a.series["lead_v"]) == pytest.approx(10.0, abs=0.3)


def test_broken_controller_never_crashes_the_loop():
    sc = _scenario([VehicleSpec(id=1, lane=1, x=60.0, v=20.0, lane_changes=False)])
    r = run_scenario(sc, BrokenController(), options=SimOptions(duration=3.0))
    kinds = {f.kind for f in r.faults}
    assert {"controller_error", "command_out_of_range"} <= kinds
    assert r.metrics["faults"] > 0 and r.metrics["fallbacks"] > 0
    assert np.all(np.isfinite(r.series["a_cmd"][:-1]))
    # exceptions and non-Commands are replaced by the simulator's safe braking
    cmd = r.series["a_cmd"][:-1]
    assert np.min(cmd) == pytest.approx(-SimOptions().fallback_decel)
    assert np.max(cmd) <= 6.0  # the absurd 1e6 was clipped


def test_injected_controller_faults():
    sc = _scenario([VehicleSpec(id=1, lane=1, x=60.0, v=20.0, lane_changes=False)])
    faults = (
        FaultSpec(kind="controller_error", start=1.0, end=1.2),
        FaultSpec(kind="controller_timeout", start=2.0, end=2.5),
    )
    ctrl = IDMTestController()
    r = run_scenario(sc, ctrl, options=SimOptions(duration=4.0, faults=faults))
    t = r.series["t"]
    err = [f for f in r.faults if f.kind == "controller_error"]
    late = [f for f in r.faults if f.kind == "controller_timeout"]
    assert len(err) == 4 and all(1.0 <= f.time < 1.2 + 1e-9 for f in err)
    assert len(late) == 10
    cmd = r.series["a_cmd"]
    in_err = (t >= 1.0) & (t < 1.2 - 1e-9)
    assert np.all(cmd[in_err] == -SimOptions().fallback_decel)
    # a late command: the previous one is held for two cycles, then the safe braking
    k0 = int(np.flatnonzero(t >= 2.0 - 1e-9)[0])
    assert cmd[k0] == cmd[k0 - 1] and cmd[k0 + 1] == cmd[k0 - 1]
    assert cmd[k0 + 2] == -SimOptions().fallback_decel
    assert r.series["fallback"].sum() == 14


def test_perception_faults_are_recorded_and_the_loop_goes_on():
    sc = _scenario(
        [
            VehicleSpec(id=1, lane=1, x=60.0, v=20.0, lane_changes=False),
            VehicleSpec(id=2, lane=2, x=30.0, v=21.0),
        ]
    )
    faults = (
        FaultSpec(kind="dropout", start=0.5, end=1.0, vehicle=1),
        FaultSpec(kind="nan", start=1.0, end=1.5, vehicle=1, field="x"),
        FaultSpec(kind="absurd", start=1.5, end=2.0, vehicle=2, field="v", value=500.0),
        FaultSpec(kind="latency", start=2.0, end=3.0, value=4),
    )
    opts = SimOptions(
        duration=4.0, faults=faults, perception=PerceptionConfig(position_noise=0.3, speed_noise=0.2)
    )
    r = run_scenario(sc, IDMTestController(), options=opts)
    kinds = {}
    for f in r.faults:
        kinds[f.kind] = kinds.get(f.kind, 0) + 1
    assert kinds == {"dropout": 10, "perception_invalid": 10, "perception_implausible": 10, "latency": 20}
    assert not r.metrics["collision"] and r.completed is False
    assert "dropout:10" in r.metrics["fault_kinds"]


def test_perception_latency_noise_and_range():
    road = Road(n_lanes=3)
    ego = VehicleState(id=0, x=0.0, y=5.55, lane=1, v=20.0, length=16.5, width=2.6)

    def rows(x):
        return np.array([[1, x, 5.55, 20.0, 0.0, 4.5, 1.8, 0.0], [2, 500.0, 5.55, 20.0, 0.0, 4.5, 1.8, 0.0]])

    p = Perception(road, PerceptionConfig(latency_cycles=2))
    seen = [p.measure(k * 0.05, ego, rows(50.0 + k))[0] for k in range(5)]
    # two cycles late; vehicle 2 is beyond the 200 m range
    assert [s.vehicle(1).x for s in seen] == [50.0, 50.0, 50.0, 51.0, 52.0]
    assert all(2 not in s for s in seen)
    noisy = Perception(road, PerceptionConfig(position_noise=0.5), seed=1)
    xs = np.array([noisy.measure(0.0, ego, rows(50.0))[0].vehicle(1).x for _ in range(400)])
    assert abs(xs.mean() - 50.0) < 0.1 and 0.4 < xs.std() < 0.6


def test_prechecked_state_equals_the_validated_one():
    a = vehicle_state_prechecked(3, 1.5, 2.0, 0, 10.0, -0.5, 4.5, 1.8, 0.2)
    b = VehicleState(id=3, x=1.5, y=2.0, lane=0, v=10.0, a=-0.5, length=4.5, width=1.8, vy=0.2)
    assert a == b and hash(a) == hash(b)


def test_oracle_future_is_the_future_that_happens():
    sc = _scenario(
        [
            VehicleSpec(id=1, lane=1, x=60.0, v=20.0, lane_changes=False),
            VehicleSpec(id=2, lane=2, x=30.0, v=22.0, desired_speed=22.0),
        ],
        [
            EventSpec(time=2.0, vehicle=1, kind="brake", decel=3.0, duration=2.0),
            EventSpec(time=3.0, vehicle=2, kind="lane_change", direction="right", duration=3.0),
        ],
    )
    ctrl = OracleTestController()
    r = run_scenario(sc, ctrl, options=SimOptions(duration=10.0, record_traffic=True))
    assert r.metrics["oracle_future_err_m"] == pytest.approx(0.0, abs=1e-9)
    _t0, future = ctrl.futures[0]
    for vid in (1, 2):
        rec = r.traffic[vid]
        x_pred, y_pred, _ = future[vid].sample(rec["t"][rec["t"] <= 6.0])
        np.testing.assert_allclose(x_pred, rec["x"][rec["t"] <= 6.0], atol=1e-9)
        np.testing.assert_allclose(y_pred, rec["y"][rec["t"] <= 6.0], atol=1e-9)


def test_non_oracle_gets_no_future():
    seen = []

    class Spy(IDMTestController):
        def step(self, obs):
            seen.append(obs.true_future)
            return super().step(obs)

    run_scenario(
        _scenario([VehicleSpec(id=1, lane=1, x=60.0, v=20.0)]), Spy(), options=SimOptions(duration=1.0)
    )
    assert seen and all(f is None for f in seen)


def test_perceived_scene_hides_the_internals():
    scenes = []

    class Spy(IDMTestController):
        def step(self, obs):
            scenes.append(obs.scene)
            return super().step(obs)

    sc = _scenario(
        [VehicleSpec(id=1, lane=1, x=60.0, v=20.0, driver="idm"), VehicleSpec(id=2, lane=0, x=-300.0, v=20.0)]
    )
    run_scenario(sc, Spy(), options=SimOptions(duration=0.5))
    scene = scenes[0]
    assert scene.ego_id == 0 and scene.ego.length == 16.5
    assert 1 in scene and 2 not in scene  # vehicle 2 is beyond the 80 m rear range
    assert set(vars(scene.vehicle(1))) == {"id", "x", "y", "lane", "v", "a", "length", "width", "vy"}


def test_scripted_lane_change_and_grade():
    sc = _scenario(
        [VehicleSpec(id=1, lane=2, x=40.0, v=20.0)],
        [EventSpec(time=1.0, vehicle=1, kind="lane_change", direction="right", duration=4.0)],
        grade_profile=((0.0, 0.0), (100.0, 0.02)),
    )
    r = run_scenario(sc, IDMTestController(), options=SimOptions(duration=8.0, record_traffic=True))
    y = r.traffic[1]["y"]
    assert y[0] == pytest.approx(2.5 * 3.7) and y[-1] == pytest.approx(1.5 * 3.7)
    assert grade_at(sc.grade_profile, 50.0) == pytest.approx(0.01)
    assert grade_at(sc.grade_profile, 1e4) == pytest.approx(0.02)
    assert r.series["grade"][-1] == pytest.approx(0.02)


@settings(max_examples=200)
@given(
    v=st.floats(0.0, 40.0),
    gap=st.one_of(st.floats(-5.0, 300.0), st.just(math.inf)),
    v_lead=st.floats(0.0, 40.0),
    v0=st.floats(1.0, 40.0),
    T=st.floats(0.5, 3.0),
    a=st.floats(0.3, 3.0),
    b=st.floats(0.5, 4.0),
)
def test_compiled_idm_matches_the_driver_model(v, gap, v_lead, v0, T, a, b):
    ref = idm_acceleration(v, gap, v_lead, IDMParams(b_max=8.0), v0=v0, time_gap=T, a_max=a, b_comf=b, s0=2.0)
    got = _idm(v, gap, v_lead, v0, T, a, b, 2.0, 4.0, 8.0)
    assert got == pytest.approx(ref, rel=1e-12, abs=1e-12)


def test_mobil_overtakes_a_slow_vehicle_and_traffic_never_crashes():
    sc = _scenario(
        [
            VehicleSpec(id=1, lane=0, x=150.0, v=15.0, desired_speed=15.0, lane_changes=False),
            VehicleSpec(id=2, lane=0, x=90.0, v=25.0, desired_speed=28.0),
        ],
        random_traffic=RandomTrafficSpec(n_vehicles=10, lanes=(0, 2)),
        seed=5,
    )
    traffic = build_traffic(sc, 0)
    body = Body(0.0, 5.55, 20.0, 0.0, 16.5, 2.6, 25.0)
    lanes = []
    for _ in range(400):
        traffic.step(0.05, body)
        body = Body(body.x + 1.0, body.y, 20.0, 0.0, 16.5, 2.6, 25.0)
        lanes.append(int(traffic.lane[traffic.row(2)]))
    assert 1 in lanes  # the faster car left the slow one's lane
    assert np.all(traffic.v >= 0) and np.all(np.isfinite(traffic.x))


def test_level_k_drivers_follow_their_policy():
    calls = []

    def policy(scene, vehicle_id, level, desired_speed=None):
        calls.append((vehicle_id, level))
        return "left" if scene.time < 0.5 else "keep"

    sc = _scenario([VehicleSpec(id=1, lane=0, x=50.0, v=20.0, driver="level1")])
    traffic = build_traffic(sc, 0, policy=policy)
    body = Body(0.0, 5.55, 20.0, 0.0, 16.5, 2.6, 25.0)
    for _ in range(120):
        traffic.step(0.05, body)
    assert calls[0] == (1, 1) and len(calls) == 6  # once per 1 s decision interval
    assert traffic.lane[0] == 1  # it changed left as its policy said


def test_a_failing_level_k_policy_keeps_the_lane():
    def policy(scene, vehicle_id, level, desired_speed=None):
        raise RuntimeError("game failed")

    sc = _scenario([VehicleSpec(id=1, lane=0, x=50.0, v=20.0, driver="level0")])
    r = run_scenario(sc, IDMTestController(), options=SimOptions(duration=2.0), policy=policy)
    assert not r.metrics["collision"] and any("game failed" in w for w in r.warnings)


def test_replay_of_recorded_pair(shared_data):
    from scenarios.traffic import replay_scenarios

    scs = replay_scenarios(shared_data, n=1)
    assert len(scs) == 1
    sc = scs[0]
    r = run_scenario(sc, IDMTestController(), options=SimOptions(duration=10.0, record_traffic=True))
    from scenarios.traffic import replay_pair

    rec = replay_pair(sc.replay)
    leader = r.traffic[1]
    x_rec = np.interp(leader["t"], rec["t"], rec["x_l"] - rec["x_f"][0])
    np.testing.assert_allclose(leader["x"], x_rec, atol=1e-9)
    assert r.series["v"][0] == pytest.approx(rec["v_f"][0])


def test_batched_level_k_decisions_equal_one_call_each():
    pytest.importorskip("prediction.levelk")
    from scenarios.traffic import levelk_policy

    policy = levelk_policy()
    sc = _scenario(random_traffic=RandomTrafficSpec(n_vehicles=7, level_mix=(0.0, 1.0, 1.0, 1.0)), seed=2)
    traffic = build_traffic(sc, 0, policy=policy)
    body = Body(0.0, 5.55, 20.0, 0.0, 16.5, 2.6, 25.0)
    for _ in range(30):
        traffic.step(0.05, body)
    scene = traffic._scene_for_policy(body)
    desired = {int(v): float(s) for v, s in zip(traffic.ids, traffic.v0, strict=True)}
    requests = [(int(v), int(k)) for v, k in zip(traffic.ids, traffic.kind, strict=True)]
    batch = policy.decide_all(scene, requests, desired)
    assert batch == {vid: policy(scene, vid, lvl, desired) for vid, lvl in requests}
