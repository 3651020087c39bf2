"""The level-k predictor on real-world-like situations (issue 9): desired speed from observed motion,
the measured acceleration as the rollouts' initial condition, lane changes only with a real incentive."""

from __future__ import annotations

import dataclasses

import pytest

from prediction.levelk import LevelKConfig, LevelKPredictor, predict_scene
from prediction.levelk.reward import DesiredSpeedConfig
from vehicle_models.maneuvers import ManeuverParams
from vehicle_models.scene import Road, Scene, VehicleState

W = 3.7
ROAD = Road(3, lane_width=W, speed_limit=25.0)
DEFAULT = LevelKConfig()
# the seed's reading, as the predictor was before issue 9: drivers want the limit, no acceleration memory
LIMIT = dataclasses.replace(
    DEFAULT,
    desired_speed=DesiredSpeedConfig(mode="limit"),
    maneuver=dataclasses.replace(DEFAULT.maneuver, accel_memory=0.0),
    lateral_speed_window=0.0,
)


def car(vid, x, lane, v, **kw):
    return VehicleState(vid, float(x), (lane + 0.5) * W, lane, float(v), **kw)


def truck(x, lane, v):
    return VehicleState(0, float(x), (lane + 0.5) * W, lane, float(v), length=16.5, width=2.55)


def replay(predictor, scenes):
    out = None
    for sc in scenes:
        out = predictor.predict(sc, [1])
    return out.targets[1]


def steady(v, n=20, dt=0.5, lane=1, **kw):
    """A car at constant speed ``v`` for ``n`` scenes (history for the observed desired speed)."""
    return [Scene(k * dt, ROAD, (car(1, v * k * dt, lane, v, **kw),)) for k in range(n)]


def test_braking_lead_is_predicted_to_decelerate_not_accelerate():
    """The MPC engineer's case: a lead braking at −3 m/s² was predicted to accelerate (p = 0.98)."""
    scene = Scene(0.0, ROAD, (truck(0.0, 1, 20.0), car(1, 40.0, 1, 20.0, a=-3.0)), ego_id=0)
    tp = LevelKPredictor().predict(scene).targets[1]
    p = tp.maneuver_probabilities
    assert p["accelerate"] < 0.05
    assert p["decelerate"] > 0.5 and tp.most_likely == "decelerate"
    traj = tp.hypotheses[0].trajectory
    assert traj.v[20] < 19.0 and traj.v[40] < 18.0  # still braking over the first seconds
    # the same scene read as before issue 9 (limit desired speed, no acceleration memory): accelerate
    old = predict_scene(scene, [1], LIMIT).targets[1]
    assert old.most_likely == "accelerate"


def test_a_steady_car_below_the_limit_keeps_its_speed():
    """Observed desired speed: a car that has driven 15 m/s for 10 s on a 25 m/s road keeps 15 m/s;
    with the limit as its desired speed it was predicted to accelerate."""
    tp = replay(LevelKPredictor(), steady(15.0))
    # keep wins, but accelerate keeps 0.43: the 0.5 m/s margin of the desired speed pushes the
    # accelerate policy's rollout past the +1 m/s label threshold (the limit reading: 0.96)
    assert tp.most_likely == "keep" and tp.maneuver_probabilities["accelerate"] < 0.5
    old = replay(LevelKPredictor(LIMIT), steady(15.0))
    assert old.most_likely == "accelerate" and old.maneuver_probabilities["accelerate"] > 0.9


def test_a_car_that_slowed_down_recovers_and_one_behind_a_faster_flow_follows_it():
    """The observed desired speed holds what a driver showed recently (it slowed from 20 to 15 m/s:
    it speeds up again) and its lane's flow (a faster leader ahead: it closes up)."""
    scenes = [Scene(k * 0.5, ROAD, (car(1, 10.0 * k, 1, 20.0 if k < 10 else 15.0),)) for k in range(16)]
    assert replay(LevelKPredictor(), scenes).most_likely == "accelerate"
    # a car at 15 m/s with a leader at 22 m/s pulling away, 40 m ahead in the last scene (within the
    # 60 m flow distance): the flow ahead says it can go faster
    flow = [
        Scene(k * 0.5, ROAD, (car(1, 7.5 * k, 1, 15.0), car(2, 15.0 + 11.0 * k, 1, 22.0))) for k in range(8)
    ]
    assert replay(LevelKPredictor(), flow).most_likely == "accelerate"
    # the same leader beyond the flow distance (70 m): the car's own 15 m/s is all that is known
    far = [
        Scene(k * 0.5, ROAD, (car(1, 7.5 * k, 1, 15.0), car(2, 45.0 + 11.0 * k, 1, 22.0))) for k in range(8)
    ]
    assert replay(LevelKPredictor(), far).most_likely == "keep"


def test_lateral_jitter_does_not_start_phantom_lane_changes():
    """Recorded lateral positions wander by a few decimetres: a one-step lateral speed of ±0.6 m/s
    from ±3 cm jitter at 10 Hz must not read as a lane change in progress (the smoothed lateral speed
    over ``lateral_speed_window`` does not); with the scene's one-step vy alone it does. The window is
    off by default: on the real data's training splits it cost more (later detection of real lane
    changes) than it saved (docs/study.md)."""
    scenes = []
    y_prev = 1.5 * W
    for k in range(30):
        y = 1.5 * W + (0.03 if k % 2 else -0.03)
        vy = (y - y_prev) / 0.1
        y_prev = y
        scenes.append(Scene(k * 0.1, ROAD, (VehicleState(1, 25.0 * k * 0.1, y, 1, 25.0, vy=vy),)))
    assert abs(scenes[-1].vehicle(1).vy) > 0.25
    smoothed = dataclasses.replace(DEFAULT, lateral_speed_window=1.0)
    p = replay(LevelKPredictor(smoothed), scenes).maneuver_probabilities
    assert p["left"] + p["right"] < 0.1
    one_step = dataclasses.replace(DEFAULT, lateral_speed_window=0.0)
    q = replay(LevelKPredictor(one_step), scenes).maneuver_probabilities
    assert q["left"] + q["right"] > 0.5


def test_a_real_lane_change_in_progress_is_still_continued():
    """A vehicle really moving sideways at 1 m/s for a second is predicted to finish its lane change."""
    scenes = [
        Scene(k * 0.1, ROAD, (VehicleState(1, 25.0 * k * 0.1, 1.5 * W + 0.1 * k, 1, 25.0, vy=1.0),))
        for k in range(11)
    ]
    tp = replay(LevelKPredictor(), scenes)
    assert tp.most_likely == "left" and tp.maneuver_probabilities["left"] > 0.9


@pytest.mark.parametrize("memory", [0.0, 2.0])
def test_acceleration_memory_is_configurable(memory):
    cfg = dataclasses.replace(DEFAULT, maneuver=dataclasses.replace(DEFAULT.maneuver, accel_memory=memory))
    sc = Scene(0.0, ROAD, (car(1, 0.0, 1, 20.0, a=-3.0),))
    tp = predict_scene(sc, [1], cfg).targets[1]
    v1 = tp.hypotheses[0].trajectory.v[20]
    if memory == 0.0:
        assert v1 > 19.5  # the measured braking is ignored
    else:
        assert v1 < 19.0  # 18.7 after 1 s: still braking (the blend alone would give 17.6)
    assert ManeuverParams(accel_memory=memory).accel_blend(0.05)[0] == (1.0 if memory else 0.0)
