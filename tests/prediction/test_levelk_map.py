"""Map features in the level-k game (issue 9): lanes that end or join, exits. Mandatory lane changes
must emerge from the reward's road rule, before the lane ends (never after)."""

import dataclasses
import math

import numpy as np
import pytest

from prediction.levelk import LevelKConfig, lane_bounds_of, predict_scene, solve_levels
from prediction.levelk.reward import RewardConfig, horizon_values, state_rewards
from vehicle_models.maneuvers import CarFollowingParams, ManeuverParams, rollout
from vehicle_models.scene import Exit, Road, Scene, VehicleState

W = 3.7
INF = math.inf
WIDTH = 1.8
# dynamics pinned (as in test_levelk.py) so that recalibrating the defaults does not change the scenes
CFG = LevelKConfig(
    car_following=CarFollowingParams(c1=1.0, c2=1.49, c_d=0.157, c_p=0.575, k_v=0.3, interaction_range=120.0),
    maneuver=ManeuverParams(lane_change_duration=4.5),
)


def car(vid, x, lane, v):
    return VehicleState(vid, float(x), (lane + 0.5) * W, lane, float(v))


def body_in_lane(traj, lane):
    """``(T,)`` where any part of a 1.8 m wide body on ``traj`` is in ``lane``."""
    lo, hi = traj.y - 0.5 * WIDTH, traj.y + 0.5 * WIDTH
    return (np.floor(lo / W) <= lane) & (np.floor(hi / W) >= lane)


def x_when_out_of(traj, lane):
    """Front-bumper position when the body has fully left ``lane`` for good (inf: never)."""
    inside = body_in_lane(traj, lane)
    if inside[-1]:
        return INF
    last = np.flatnonzero(inside)
    return float(traj.x[last[-1] + 1]) if last.size else float(traj.x[0])


# ------------------------------------------------------------------------------------------------
# the road rule itself
# ------------------------------------------------------------------------------------------------
def test_road_rule_counts_an_ending_lane_past_its_end_and_the_gore():
    road = Road(2, lane_width=W, lane_starts=(50.0, -INF), lane_ends=(100.0, INF))
    x = np.array([[40.0, 90.0, 99.0, 101.0, 120.0, 40.0, 60.0]])
    y = np.array([[0.5 * W, 0.5 * W, 0.5 * W, 0.5 * W, 1.5 * W, W, W]])  # the last two straddle the marking
    zeros = np.zeros_like(x)
    none = np.zeros((0, x.shape[1]))
    terms = state_rewards(x, y, zeros + 20.0, zeros, 4.5, WIDTH, 25.0, none, none, none, np.zeros(0),
                          np.zeros(0), road, RewardConfig())  # fmt: skip
    # in lane 0 before its end: fine (also before it joins: the ramp itself is a road); past its end: not
    # in lane 1: fine; on the marking before the ramp has joined (the gore): not; after: fine
    np.testing.assert_array_equal(terms["Ro"][0], [0, 0, 0, -1, 0, -1, 0])
    # an exit-bound vehicle: its exit lane does not end, every other lane ends at the exit
    exit_road = Road(2, lane_width=W, exits=(Exit("off", 100.0, (0,)),))
    xs = np.array([[120.0, 120.0]])
    ys = np.array([[0.5 * W, 1.5 * W]])
    z2 = np.zeros_like(xs)
    n2 = np.zeros((0, 2))
    bound = state_rewards(xs, ys, z2 + 20, z2, 4.5, WIDTH, 25.0, n2, n2, n2, np.zeros(0), np.zeros(0),
                          exit_road, RewardConfig(), lane_bounds=exit_road.lane_bounds("off"))  # fmt: skip
    through = state_rewards(xs, ys, z2 + 20, z2, 4.5, WIDTH, 25.0, n2, n2, n2, np.zeros(0), np.zeros(0),
                            exit_road, RewardConfig())  # fmt: skip
    np.testing.assert_array_equal(bound["Ro"][0], [0, -1])
    np.testing.assert_array_equal(through["Ro"][0], [0, 0])


def test_compiled_reward_equals_the_reference_with_map_features():
    """The game's compiled reward applies the same road rule as the NumPy reference."""
    rng = np.random.default_rng(3)
    road = Road(3, lane_width=W, lane_starts=(30.0, -INF, -INF), lane_ends=(90.0, INF, 150.0))
    n = 12
    dec = rng.integers(0, 5, (n, 5))
    res = rollout(rng.uniform(0, 60, n), (rng.integers(0, 3, n) + 0.5) * W, rng.uniform(10, 25, n), dec, road)
    cfg = RewardConfig()
    w = cfg.discount ** np.arange(100)
    for leave in (0.0, 2.9):  # without and with the last-exit-point rule
        got = horizon_values(res.x, res.y, res.v, res.a, np.full(n, -1), np.full(n, 4.5), np.full(n, WIDTH),
                             np.full(n, 25.0), np.zeros((0, 101)), np.zeros((0, 101)), np.zeros((0, 101)),
                             np.zeros(0), np.zeros(0), road, cfg, leave_time=leave)  # fmt: skip
        for c in range(n):
            terms = state_rewards(res.x[c, 1:], res.y[c, 1:], res.v[c, 1:], res.a[c, :-1], 4.5, WIDTH, 25.0,
                                  np.zeros((0, 100)), np.zeros((0, 100)), np.zeros((0, 100)), np.zeros(0),
                                  np.zeros(0), road, cfg, leave_time=leave)  # fmt: skip
            assert got[c] == pytest.approx(float(terms["C"][0] @ w / w.sum()), rel=1e-9, abs=1e-9)
        assert np.any(got < -50.0)  # some of the random rollouts do break the rule


def test_last_exit_point_rule():
    """A body entirely in an ending lane breaks the rule once a lane change started now could no
    longer take it out before the end (``x + v·t_out > end``); 2.9 s for a car with a 4.5 s change."""
    from prediction.levelk.reward import leave_times

    t_out = float(leave_times(np.array([WIDTH]), W, 4.5)[0])
    assert t_out == pytest.approx(2.9, abs=0.05)
    road = Road(2, lane_width=W, lane_ends=(100.0, INF))
    x = np.array([[30.0, 50.0, 60.0]])  # at 20 m/s the last exit point is 100 − 58 = 42 m
    y = np.full_like(x, 0.5 * W)
    z = np.zeros_like(x)
    none = np.zeros((0, 3))
    args = (x, y, z + 20.0, z, 4.5, WIDTH, 25.0, none, none, none, np.zeros(0), np.zeros(0), road)
    np.testing.assert_array_equal(
        state_rewards(*args, RewardConfig(), leave_time=t_out)["Ro"][0], [0, -1, -1]
    )
    off = RewardConfig(lane_end_lookahead=False)
    np.testing.assert_array_equal(state_rewards(*args, off, leave_time=t_out)["Ro"][0], [0, 0, 0])


# ------------------------------------------------------------------------------------------------
# mandatory lane changes emerge from the game
# ------------------------------------------------------------------------------------------------
def test_lane_drop_forces_the_lane_change_before_the_end():
    road = Road(2, lane_width=W, speed_limit=25.0, lane_ends=(80.0, INF))
    sc = Scene(0.0, road, (car(1, 0.0, 0, 20.0),))
    sol = solve_levels(sc, CFG)
    for k in range(3):
        traj = sol.policy_of(1, k).trajectory
        assert x_when_out_of(traj, 0) <= 80.0  # out of the ending lane before its end, not after
        assert traj.lane[-1] == 1
    tp = predict_scene(sc, [1], CFG).targets[1]
    assert x_when_out_of(tp.hypotheses[0].trajectory, 0) <= 80.0
    assert "left" in tp.sequence[:3]  # the predicted sequence crosses the marking within 3 s
    # the same driver on a road whose lane does not end keeps its lane
    plain = Scene(0.0, Road(2, lane_width=W, speed_limit=25.0), sc.vehicles)
    free = predict_scene(plain, [1], CFG).targets[1]
    assert free.maneuver_probabilities["left"] < 0.05
    assert "left" not in free.sequence


def test_on_ramp_merges_after_the_gore_and_before_the_end_behind_a_main_lane_car():
    """A car on an on-ramp (lane 0 joins at 30 m and ends at 100 m) with a car beside it in lane 1:
    it neither crosses the gore before 30 m nor stays past 100 m, and merges without hitting it."""
    road = Road(2, lane_width=W, speed_limit=25.0, lane_starts=(30.0, -INF), lane_ends=(100.0, INF))
    sc = Scene(0.0, road, (car(1, 0.0, 0, 20.0), car(2, 3.0, 1, 20.0)))
    sol = solve_levels(sc, CFG)
    for k in range(3):
        a = sol.policy_of(1, k).trajectory
        on_marking = body_in_lane(a, 0) & body_in_lane(a, 1)
        assert on_marking.any()  # it merges…
        assert a.x[np.argmax(on_marking)] >= 30.0  # …after the gore…
        assert x_when_out_of(a, 0) <= 100.0  # …and is out of the ramp before it ends
        b = sol.policy_of(2, max(k - 1, 0)).trajectory  # what A expects B to do
        in_b_lane = body_in_lane(a, 1)
        gap = np.where(in_b_lane, np.abs(b.x - a.x) - 4.5, INF)
        assert gap.min() > 0.0  # no collision with the main-lane car


def test_exit_bound_vehicle_reaches_its_exit_through_traffic_does_not():
    exits = (Exit("off", 80.0, (0,)),)
    road = Road(3, lane_width=W, speed_limit=25.0, lane_ends=(80.0, INF, INF), exits=exits)
    sc = Scene(0.0, road, (car(1, 0.0, 1, 20.0), car(2, 10.0, 0, 20.0)))
    bound = solve_levels(sc, CFG, destinations={1: "off"})
    through = solve_levels(sc, CFG)
    for k in range(3):
        traj = bound.policy_of(1, k).trajectory
        assert x_when_out_of(traj, 1) <= 80.0 and traj.lane[-1] == 0  # in the exit lane by the exit
        assert through.policy_of(1, k).trajectory.lane[-1] == 1  # not bound for it: stays
        # vehicle 2, already in the exit-only lane with no known destination, is taken to be exiting
        assert through.policy_of(2, k).trajectory.lane[-1] == 0
    # …unless told not to guess: then it is through traffic and must leave the exit-only lane
    guessless = solve_levels(sc, dataclasses.replace(CFG, exit_from_lane=False))
    assert x_when_out_of(guessless.policy_of(2, 0).trajectory, 0) <= 80.0
    bounds = lane_bounds_of(sc, {1: "off"})
    np.testing.assert_array_equal(bounds[0, :, 1], [INF, 80.0, 80.0])
    with pytest.raises(KeyError, match="no exit 'nowhere'"):
        lane_bounds_of(sc, {1: "nowhere"})


def test_map_features_do_not_change_a_plain_road():
    """A road with features far beyond the horizon predicts exactly as the plain road."""
    sc = Scene(0.0, Road(2, lane_width=W), (car(1, 0.0, 0, 20.0), car(2, 40.0, 0, 15.0)))
    far = Scene(0.0, Road(2, lane_width=W, lane_ends=(5000.0, INF)), sc.vehicles)
    a = predict_scene(sc, [1, 2], CFG).targets
    b = predict_scene(far, [1, 2], CFG).targets
    for vid in (1, 2):
        assert a[vid].maneuver_probabilities == b[vid].maneuver_probabilities


# ------------------------------------------------------------------------------------------------
# closed loop: the suite's on-ramp merge in front of the truck
# ------------------------------------------------------------------------------------------------
class _RecordingController:
    """IDM driving (the simulator's test controller) plus the level-k predictor every 0.5 s, recording
    for each target when its hypotheses had it enter the truck's lane (probability ≥ 0.5)."""

    name = "record-levelk"
    needs_true_future = False

    def __init__(self):
        from support.sim_support import IDMTestController

        from prediction.levelk import LevelKPredictor

        self.drive = IDMTestController()
        self.predictor = LevelKPredictor()
        self.warned: dict[int, float] = {}

    def reset(self):
        self.drive.reset()
        self.predictor.reset()
        self.warned = {}

    def step(self, obs):
        t = obs.scene.time
        if abs(2.0 * t - round(2.0 * t)) < 1e-6:
            for vid, tp in self.predictor.predict(obs.scene).targets.items():
                ego_lane = obs.scene.ego.lane
                p_in = sum(h.probability for h in tp.hypotheses if h.enters_ego_lane_at is not None)
                if obs.scene.vehicle(vid).lane != ego_lane and p_in >= 0.5:
                    self.warned.setdefault(vid, t)
        return self.drive.step(obs)


def test_suite_on_ramp_merge_is_predicted_before_the_ramp_cars_enter_the_truck_lane():
    from scenarios.sim import SimOptions, run_scenario
    from scenarios.spec import default_suite, scenario_road

    sc = next(s for s in default_suite() if s.title == "on-ramp merge ahead of the truck")
    road = scenario_road(sc)
    assert road.lane_end(0) == sc.merge.end and math.isinf(road.lane_end(1))
    ctrl = _RecordingController()
    r = run_scenario(sc, ctrl, options=SimOptions(duration=12.0, record_traffic=True))
    assert not r.metrics["collision"] and r.metrics["traffic_collisions"] == 0
    entered = {}
    for vid in (2, 3):  # the two ramp cars ahead of the truck (3 is a level-1 driver)
        tr = r.traffic[vid]
        y, x, t = (np.asarray(tr[k]) for k in ("y", "x", "t"))
        in_truck_lane = np.abs(y - 1.5 * W) < 0.5 * W + 0.5 * WIDTH - 0.3  # body overlaps lane 1 by > 0.3 m
        assert in_truck_lane.any(), f"ramp car {vid} never merged"
        k = int(np.argmax(in_truck_lane))
        entered[vid] = float(t[k])
        assert x[k] < sc.merge.end  # merged before the on-ramp ends
        assert float(x[k]) > 0.0  # in front of the truck's start
    for vid, t_in in entered.items():
        assert vid in ctrl.warned, f"the merge of car {vid} was never predicted"
        assert ctrl.warned[vid] <= t_in - 1.0  # predicted at least 1 s before the body entered the lane
