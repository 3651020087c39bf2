"""A simulated driver who truly plays level k: the predictor's belief about it converges to k.

The simulated world: the subject (vehicle 2) re-plans every decision interval with
:func:`prediction.levelk.best_response` at its level and executes the first maneuver with the
maneuver models; every other vehicle keeps ("no action", car following, reacting to the others).
Everything moves in one joint rollout, and the predictor sees the scene every 0.1 s.

The subject drives through three situations, twice (four seconds each, 24 s of driving in all; six
seconds apart, so that nothing carries over from one to the next but its belief). Each was chosen
(by a seeded search over random scenes) because the subject's first decision differs at levels 0, 1
and 2 there, so the measured motion can tell them apart; where levels agree the update is skipped or
shared, as eqs. 6–8 and the belief module say.
"""

import numpy as np
import pytest

from prediction.levelk import LevelKConfig, LevelKPredictor, best_response
from prediction.levelk.reward import DesiredSpeedConfig, desired_speeds
from vehicle_models.maneuvers import CarFollowingParams, Maneuver, ManeuverParams, infer_lane_change, rollout
from vehicle_models.scene import Road, Scene, VehicleState

W = 3.7
CF = CarFollowingParams(c1=1.0, c2=1.49, c_d=0.157, c_p=0.575, k_v=0.3, interaction_range=120.0)
# the driver's premise (it wants the limit; it starts from rest in acceleration), pinned since issue 9
# changed the defaults (observed desired speed, measured initial acceleration)
CFG = LevelKConfig(
    car_following=CF,
    maneuver=ManeuverParams(accel_memory=0.0),
    desired_speed=DesiredSpeedConfig(mode="limit"),
)
SUBJECT = 2

# (lanes, [(id, x, lane, v)]), speed limit 25 m/s; at level 0, 1, 2 the subject's first decision is
# keep/accelerate/right, keep/accelerate/left and left/keep/accelerate respectively
SITUATIONS = [
    (
        3,
        [
            (1, -18.2, 0, 23.9),
            (2, -19.0, 2, 24.0),
            (3, 34.8, 0, 15.2),
            (4, -8.9, 2, 23.2),
            (5, 37.6, 2, 12.8),
        ],
    ),
    (2, [(1, 25.1, 0, 17.2), (2, 15.5, 0, 19.3), (3, -24.3, 1, 16.1), (4, 9.9, 1, 17.4), (5, 40.5, 0, 14.9)]),
    (3, [(1, 39.9, 1, 20.4), (2, 7.8, 1, 18.6), (3, 17.4, 0, 18.5), (4, 30.9, 1, 22.4), (5, -29.4, 2, 19.1)]),
]


def situation(index: int, time: float) -> Scene:
    n_lanes, rows = SITUATIONS[index]
    road = Road(n_lanes, lane_width=W, speed_limit=25.0)
    return Scene(time, road, tuple(VehicleState(i, x, (lane + 0.5) * W, lane, v) for i, x, lane, v in rows))


def step_world(world: Scene, codes: list[int], duration: float) -> list[Scene]:
    """All vehicles hold their maneuver codes for ``duration`` s in one joint rollout."""
    arr, road = world.arrays(), world.road
    lc = infer_lane_change(arr.y, np.array([v.vy for v in world.vehicles]), road, CFG.lane_change_speed)
    n = int(round(duration / CFG.dt))
    res = rollout(arr.x, arr.y, arr.v, np.array(codes)[:, None], road, decision_dt=duration, joint=True,
                  length=arr.length, desired_speed=desired_speeds(arr.v, road, CFG.reward), car_following=CF,
                  maneuver=CFG.maneuver, dt=CFG.dt, n_steps=n, lane_change=lc)  # fmt: skip
    scenes = []
    for k in range(1, n + 1):
        vehicles = []
        for i, veh in enumerate(world.vehicles):
            lane = int(np.clip(np.floor(res.y[i, k] / W), 0, road.n_lanes - 1))
            vehicles.append(veh.with_(x=float(res.x[i, k]), y=float(res.y[i, k]), v=float(res.v[i, k]),
                                      lane=lane, vy=float(res.vy[i, k])))  # fmt: skip
        scenes.append(Scene(world.time + k * CFG.dt, road, tuple(vehicles)))
    return scenes


def drive(level: int, passes: int = 2, duration: float = 4.0, gap: float = 10.0):
    """The subject plays ``level`` through the situations; returns the predictor and its updates."""
    predictor = LevelKPredictor(CFG)
    credited = []
    episode = 0
    for _ in range(passes):
        for index in range(len(SITUATIONS)):
            world = situation(index, episode * gap)
            episode += 1
            predictor.predict(world, [SUBJECT])
            t_end = world.time + duration
            while world.time < t_end - 1e-9:
                first = best_response(world, SUBJECT, level, CFG).first
                codes = [int(Maneuver.from_label(first)) if v.id == SUBJECT else 0 for v in world.vehicles]
                scenes = step_world(world, codes, CFG.policies.decision_dt)
                for scene in scenes[1::2]:  # observed every 0.1 s
                    predictor.predict(scene, [SUBJECT])
                    credited += [u.levels_credited for u in predictor.last_updates if u.vehicle_id == SUBJECT]
                world = scenes[-1]
    return predictor, credited


@pytest.mark.parametrize("level", [0, 1, 2])
def test_belief_converges_to_the_level_the_driver_plays(level):
    predictor, credited = drive(level)
    belief = predictor.belief(SUBJECT)
    others = [p for k, p in belief.items() if k != level]
    assert max(belief, key=belief.get) == level
    assert belief[level] > 0.7
    assert belief[level] > 2.5 * max(others)
    informative = [c for c in credited if c]
    assert len(informative) >= 4
    # the true level is among the credited ones at every informative update
    assert all(level in c for c in informative)


def test_prior_is_uniform_before_evidence():
    predictor = LevelKPredictor(CFG)
    predictor.predict(situation(0, 0.0), [SUBJECT])
    assert predictor.belief(SUBJECT) == pytest.approx({0: 1 / 3, 1: 1 / 3, 2: 1 / 3})
