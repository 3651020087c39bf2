"""Level-k game (Algorithm 1), quantal response, target prediction (eqs. 3–4), predictor API."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from prediction.levelk import (
    LevelKConfig,
    LevelKPredictor,
    best_response,
    default_targets,
    load_config,
    neighbourhood,
    plan_games,
    predict_scene,
    predict_targets,
    solve_levels,
)
from prediction.levelk.policies import PolicyFamily, build_policies
from prediction.levelk.reward import DesiredSpeedConfig, desired_speeds, horizon_values
from vehicle_models.config import ConfigError
from vehicle_models.maneuvers import (
    MANEUVER_LABELS,
    CarFollowingParams,
    Maneuver,
    ManeuverParams,
    OtherTracks,
    rollout,
)
from vehicle_models.roles import Predictor, lane_occupancy
from vehicle_models.scene import Road, Scene, VehicleState

W = 3.7
# Dynamics pinned for the behaviour tests (the project's calibrated car-following values when these
# scenes were designed), so that recalibrating the defaults does not silently change what they test.
CF = CarFollowingParams(c1=1.0, c2=1.49, c_d=0.157, c_p=0.575, k_v=0.3, interaction_range=120.0)
MP = ManeuverParams(lane_change_duration=4.5, accel_shift=1.0, decel_shift=1.0, accel_memory=0.0)
# The scenes below state their drivers' intent through the speed limit (the seed's reading: everybody
# wants the limit) and start from rest in acceleration; since issue 9 the defaults estimate desired
# speeds from observed motion and start rollouts from the measured acceleration, so the premise is
# pinned here (tests/prediction/test_levelk_quality.py covers the new defaults).
CFG = LevelKConfig(car_following=CF, maneuver=MP, desired_speed=DesiredSpeedConfig(mode="limit"))


def car(vid, x, lane, v, **kw):
    return VehicleState(vid, float(x), (lane + 0.5) * W, lane, float(v), **kw)


def two_car_scene():
    """The seed's scene: A (1) in the left lane wants to move right in front of B (2). Its motive is
    made explicit by a slow vehicle (3) ahead of it in the left lane. A's rear is 2 m ahead of B's
    front, both at 22 m/s, below the 25 m/s limit."""
    road = Road(2, lane_width=W, speed_limit=25.0)
    return Scene(0.0, road, (car(1, 6.5, 1, 22.0), car(2, 0.0, 0, 22.0), car(3, 45.0, 1, 12.0)))


def first_in_lane(traj, width, lane, road):
    occ = lane_occupancy(traj, width, lane, road)
    return float(traj.t[np.argmax(occ)]) if occ.any() else np.inf


# ------------------------------------------------------------------------------------------------
# the seed's two-car scene
# ------------------------------------------------------------------------------------------------
def test_seed_two_car_scene_level0_cuts_in_level1_waits():
    sc = two_car_scene()
    sol = solve_levels(sc, CFG)
    a0, a1 = sol.policy_of(1, 0), sol.policy_of(1, 1)
    # level-0 A assumes B keeps: it starts the lane change at once and is across the marking into
    # B's lane within 2 s
    assert a0.first == "right"
    t_cut0 = first_in_lane(a0.trajectory, 1.8, 0, sc.road)
    assert t_cut0 <= 2.0
    # level-0 B assumes A stays in its lane: it accelerates toward the speed limit
    assert sol.policy_of(2, 0).first == "accelerate"
    # level-1 A expects that accelerating B: it does not cut in now; it enters B's lane later, if at all
    assert a1.first != "right"
    assert first_in_lane(a1.trajectory, 1.8, 0, sc.road) > t_cut0 + 1.0


def test_seed_two_car_scene_level1_b_yields_to_level0_a():
    sc = two_car_scene()
    sol = solve_levels(sc, CFG)
    a0 = sol.policy_of(1, 0).trajectory
    b0, b1 = sol.policy_of(2, 0), sol.policy_of(2, 1)
    assert b1.first != "accelerate"
    in_lane = lane_occupancy(a0, 1.8, 0, sc.road)
    gap0 = (a0.x - 4.5 - b0.trajectory.x)[in_lane]
    gap1 = (a0.x - 4.5 - b1.trajectory.x)[in_lane]
    assert gap1.min() > gap0.min() + 1.0  # B at level 1 leaves A more room than at level 0
    assert gap1.min() > 0.0  # and no collision with the cutting-in A
    k3 = 60  # 3 s
    assert b1.trajectory.v[k3] < b0.trajectory.v[k3] - 1.0


# ------------------------------------------------------------------------------------------------
# lane changes: free vs blocked adjacent lane
# ------------------------------------------------------------------------------------------------
def slow_leader_scene(blocked: bool):
    road = Road(2, lane_width=W, speed_limit=30.0)
    vehicles = [car(1, 0.0, 0, 25.0), car(2, 40.0, 0, 18.0)]
    if blocked:  # a dense platoon in the left lane: 5.5 m gaps from 60 m behind to 80 m ahead
        vehicles += [car(10 + k, -60.0 + 10.0 * k, 1, 25.0) for k in range(15)]
    return Scene(0.0, road, tuple(vehicles))


def test_free_adjacent_lane_and_slow_leader_predicts_lane_change():
    tp = predict_scene(slow_leader_scene(False), [1], CFG).targets[1]
    assert tp.most_likely == "left"
    assert tp.maneuver_probabilities["left"] > 0.5


def test_blocked_adjacent_lane_predicts_no_lane_change():
    tp = predict_scene(slow_leader_scene(True), [1], CFG).targets[1]
    assert tp.most_likely != "left"
    assert tp.maneuver_probabilities["left"] < 0.05
    sol = solve_levels(neighbourhood(slow_leader_scene(True), 1, CFG), CFG)
    for k in range(3):
        assert sol.policy_of(1, k).maneuver != "left"


def test_free_vehicle_keeps_its_lane():
    road = Road(3, lane_width=W, speed_limit=30.0)
    tp = predict_scene(Scene(0.0, road, (car(1, 0.0, 1, 30.0),)), [1], CFG).targets[1]
    assert tp.most_likely == "keep"
    assert tp.maneuver_probabilities["left"] + tp.maneuver_probabilities["right"] < 0.1


# ------------------------------------------------------------------------------------------------
# invariants on random scenes
# ------------------------------------------------------------------------------------------------
@st.composite
def random_scenes(draw, max_vehicles=6):
    n_lanes = draw(st.integers(1, 4))
    road = Road(n_lanes, lane_width=W, speed_limit=draw(st.sampled_from([20.0, 25.0, 30.0])))
    n = draw(st.integers(1, max_vehicles))
    vehicles = []
    for i in range(n):
        lane = draw(st.integers(0, n_lanes - 1))
        x = draw(st.floats(-80.0, 80.0, allow_nan=False))
        v = draw(st.floats(0.0, 35.0, allow_nan=False))
        length = draw(st.sampled_from([4.5, 4.5, 16.5]))
        vehicles.append(VehicleState(i, x, (lane + 0.5) * W, lane, v, length=length))
    ego = draw(st.one_of(st.none(), st.integers(0, n - 1)))
    return Scene(draw(st.floats(0.0, 100.0)), road, tuple(vehicles), ego_id=ego)


@settings(max_examples=25)
@given(scene=random_scenes(), seed=st.integers(0, 1000))
def test_probabilities_sum_to_one_and_hypotheses_are_few(scene, seed):
    rng = np.random.default_rng(seed)
    beliefs = {vid: rng.dirichlet(np.ones(3)) for vid in scene.ids}
    pred, sols = predict_targets(scene, list(scene.ids), CFG, beliefs=beliefs)
    assert set(pred.targets) == set(scene.ids)
    for _vid, tp in pred.targets.items():
        assert sum(tp.maneuver_probabilities.values()) == pytest.approx(1.0, abs=1e-9)
        assert all(p >= 0 for p in tp.maneuver_probabilities.values())
        assert 1 <= len(tp.hypotheses) <= CFG.max_hypotheses
        assert sum(h.probability for h in tp.hypotheses) <= 1.0 + 1e-9
        for h in tp.hypotheses:
            assert h.probability == pytest.approx(tp.maneuver_probabilities[h.maneuver])
        assert sum(tp.belief.values()) == pytest.approx(1.0)
    for sol in sols:
        for i in range(len(sol.scene)):
            s, e = sol.first[i], sol.first[i + 1]
            np.testing.assert_allclose(sol.probabilities[:, s:e].sum(axis=1), 1.0, atol=1e-9)
            np.testing.assert_allclose(sol.maneuver_probabilities[:, i].sum(axis=1), 1.0, atol=1e-9)
            # the maneuver probabilities are the policy probabilities summed per label
            for k in range(sol.best.shape[0]):
                by_label = np.bincount(sol.labels[k, s:e], sol.probabilities[k, s:e], minlength=5)
                np.testing.assert_allclose(by_label, sol.maneuver_probabilities[k, i], atol=1e-9)


@settings(max_examples=20)
@given(scene=random_scenes())
def test_no_predicted_policy_leaves_the_road(scene):
    sol = solve_levels(scene, CFG)
    for vid in scene.ids:
        width = scene.vehicle(vid).width
        for k in range(sol.best.shape[0]):
            traj = sol.policy_of(vid, k).trajectory
            assert np.all(scene.road.on_road(traj.y, width)), (vid, k, sol.policy_of(vid, k).decisions)
        for h in sol.target_prediction(vid).hypotheses:
            if h.probability > 0.01:
                assert np.all(scene.road.on_road(h.trajectory.y, width))


def test_deterministic():
    sc = slow_leader_scene(True)
    s1, s2 = solve_levels(sc, CFG), solve_levels(sc, CFG)
    for name in ("x", "y", "v", "values", "probabilities", "labels", "best"):
        np.testing.assert_array_equal(getattr(s1, name), getattr(s2, name))
    p1, p2 = LevelKPredictor(CFG), LevelKPredictor(CFG)
    for t in range(3):
        scene = sc.replace_vehicles(sc.vehicles, time=float(t))
        a, b = p1.predict(scene, [1, 12]), p2.predict(scene, [1, 12])
        for vid in (1, 12):
            assert a.targets[vid].maneuver_probabilities == b.targets[vid].maneuver_probabilities
            np.testing.assert_array_equal(
                a.targets[vid].hypotheses[0].trajectory.x, b.targets[vid].hypotheses[0].trajectory.x
            )


def _tracks_repeat(sol, level):
    """Whether the tracks ``level`` plays against are exactly those ``level − 1`` played against."""

    def tracks(k):
        if k == 0:
            return sol.keep_x, sol.keep_y, sol.keep_v
        b = sol.best[k - 1]
        return sol.x[k - 1][b], sol.y[k - 1][b], sol.v[k - 1][b]

    return all(np.array_equal(a, b) for a, b in zip(tracks(level), tracks(level - 1), strict=True))


@settings(max_examples=30, deadline=None)
@given(scene=random_scenes(max_vehicles=5))
def test_fixed_point_levels_are_copied_with_the_same_numbers(scene):
    """A level whose tracks repeat the level below is copied, not recomputed: the solution is the one
    computed level by level, bit for bit."""
    import prediction.levelk.kernels.game as lk

    cfg = dataclasses.replace(CFG, levels=3)
    fast = solve_levels(scene, cfg)
    lk.REUSE_FIXED_POINT = False
    try:
        slow = solve_levels(scene, cfg)
    finally:
        lk.REUSE_FIXED_POINT = True
    names = ("x", "y", "v", "lane", "values", "probabilities", "labels", "maneuver_probabilities", "best")
    for name in names:
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)


def test_fixed_point_levels_occur():
    """The copy above is exercised: with a free adjacent lane, and with two vehicles far apart, levels
    2 and 3 play against the tracks of level 1 (in the seed's scene, where A and B interact, no level
    repeats)."""
    road = Road(3, lane_width=W, speed_limit=30.0)
    apart = Scene(0.0, road, (car(1, 0.0, 0, 25.0), car(2, 300.0, 2, 25.0)))
    for sc in (slow_leader_scene(False), apart):
        sol = solve_levels(sc, dataclasses.replace(CFG, levels=3))
        assert [_tracks_repeat(sol, k) for k in (1, 2, 3)] == [False, True, True]
    sol = solve_levels(two_car_scene(), dataclasses.replace(CFG, levels=3))
    assert not any(_tracks_repeat(sol, k) for k in (1, 2, 3))


def _setup_numpy(scene, cfg, v_des, vy):
    """The NumPy form of solve_levels' set-up before its compiled kernel (the reference)."""
    from vehicle_models.maneuvers import infer_lane_change

    arr, road = scene.arrays(), scene.road
    ps = build_policies(cfg.policies, cfg.horizon)
    if cfg.lane_change_offset > 0:
        off = arr.y - (np.floor(arr.y / road.lane_width) + 0.5) * road.lane_width
        vy = np.where(np.sign(vy) * off >= cfg.lane_change_offset, vy, 0.0)
    lc = infer_lane_change(arr.y, vy, road, cfg.lane_change_speed)
    a_init = np.clip(arr.a, -cfg.car_following.max_decel, cfg.car_following.max_accel)
    steps_per_dec = int(round(cfg.policies.decision_dt / cfg.dt))
    lane0 = np.floor(arr.y / road.lane_width).astype(int)
    allowed = np.ones((len(scene), len(ps)), dtype=bool)
    if cfg.policies.prune_off_road:
        cap = 2 if cfg.maneuver.chain_lane_changes else 1
        reach_l, reach_r = np.minimum(ps.reach_left, cap), np.minimum(ps.reach_right, cap)
        allowed &= ~((reach_l[None, :] > 0) & (lane0[:, None] + reach_l[None, :] >= road.n_lanes))
        allowed &= ~((reach_r[None, :] > 0) & (lane0[:, None] - reach_r[None, :] < 0))
    if scene.ego_id is not None and not cfg.ego_plays:
        allowed[scene.index_of(scene.ego_id), 1:] = False
    allowed[:, 0] = True
    owner, policy = np.nonzero(allowed)
    first = np.zeros(len(scene) + 1, dtype=np.int64)
    np.cumsum(allowed.sum(axis=1), out=first[1:])
    veh = np.stack([arr.x, arr.y, arr.v, v_des, arr.length, arr.width, lc.tau0, lc.y_from, lc.y_to, a_init])
    start = ps.first_decision[policy] * steps_per_dec
    return veh, owner, policy, first, start, ps.decisions[policy], ps.intent[policy], first[owner]


@settings(max_examples=40, deadline=None)
@given(
    scene=random_scenes(max_vehicles=7),
    vy=st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7),
    a=st.lists(st.floats(-9.0, 5.0), min_size=7, max_size=7),
    dy=st.lists(st.floats(-1.8, 1.8), min_size=7, max_size=7),
    offset=st.sampled_from([0.0, 0.3]),
    prune=st.booleans(),
    chain=st.booleans(),
    ego_plays=st.booleans(),
    double=st.booleans(),
)
def test_setup_kernel_gives_the_numpy_forms_numbers(
    scene, vy, a, dy, offset, prune, chain, ego_plays, double
):
    """solve_levels' compiled set-up (candidates, pruning, lane changes in progress, clipped
    accelerations) gives the arrays of the NumPy form it replaced, bit for bit."""
    from prediction.levelk.kernels import setup_kernel as _setup_kernel

    vehicles = tuple(
        dataclasses.replace(veh, y=veh.y + dy[i], vy=vy[i], a=a[i]) for i, veh in enumerate(scene.vehicles)
    )
    scene = scene.replace_vehicles(vehicles)
    cfg = dataclasses.replace(
        CFG,
        lane_change_offset=offset,
        ego_plays=ego_plays,
        policies=dataclasses.replace(CFG.policies, prune_off_road=prune, double_lane_changes=double),
        maneuver=dataclasses.replace(CFG.maneuver, chain_lane_changes=chain),
    )
    arr, road = scene.arrays(), scene.road
    ps = build_policies(cfg.policies, cfg.horizon)
    v_des = arr.v + 1.0
    vy_arr = np.array([veh.vy for veh in scene.vehicles])
    ego_row = scene.index_of(scene.ego_id) if scene.ego_id is not None and not cfg.ego_plays else -1
    got = _setup_kernel(
        arr.x, arr.y, arr.v, v_des, arr.length, arr.width, arr.a, vy_arr, road.lane_width, road.n_lanes,
        cfg.lane_change_offset, cfg.lane_change_speed, cfg.car_following.max_decel,
        cfg.car_following.max_accel, cfg.policies.prune_off_road, 2 if cfg.maneuver.chain_lane_changes else 1,
        ps.reach_left, ps.reach_right, ps.first_decision, ps.decisions, ps.intent, ego_row,
        int(round(cfg.policies.decision_dt / cfg.dt)),
    )  # fmt: skip
    want = _setup_numpy(scene, cfg, v_des, vy_arr)
    for name, g, w in zip(("veh", "owner", "policy", "first", "start", "decisions", "intent", "parent"),
                          got, want, strict=True):  # fmt: skip
        np.testing.assert_array_equal(g, w, err_msg=name)


# ------------------------------------------------------------------------------------------------
# Algorithm 1 against an independent computation with the public rollout and reward
# ------------------------------------------------------------------------------------------------
def test_levels_are_best_responses_to_the_level_below():
    sc = two_car_scene()
    sol = solve_levels(sc, CFG)
    arr = sc.arrays()
    v_des = desired_speeds(arr.v, sc.road, CFG.reward)
    ps = build_policies(CFG.policies, CFG.horizon)
    keep = rollout(arr.x, arr.y, arr.v, np.zeros((len(sc), 1), dtype=int), sc.road, joint=True,
                   length=arr.length, desired_speed=v_des, car_following=CF, maneuver=MP)  # fmt: skip
    np.testing.assert_allclose(sol.keep_x, keep.x, atol=1e-9)
    for level in range(3):
        if level == 0:
            ox, oy, ov, olane = keep.x, keep.y, keep.v, keep.lane
        else:
            best = [sol.policy_of(vid, level - 1).trajectory for vid in sc.ids]
            ox, oy, ov, olane = (np.stack([getattr(tr, f) for tr in best]) for f in ("x", "y", "v", "lane"))
        for i, _vid in enumerate(sc.ids):
            s, e = sol.first[i], sol.first[i + 1]
            dec = ps.decisions[sol.policy[s:e]]
            n = e - s
            excl = np.zeros((n, len(sc)), dtype=bool)
            excl[:, i] = True
            res = rollout(np.full(n, arr.x[i]), np.full(n, arr.y[i]), np.full(n, arr.v[i]), dec, sc.road,
                          others=OtherTracks(ox, olane, ov, arr.length), exclude=excl,
                          length=np.full(n, arr.length[i]), desired_speed=np.full(n, v_des[i]),
                          car_following=CF, maneuver=MP)  # fmt: skip
            np.testing.assert_allclose(sol.x[level, s:e], res.x, atol=1e-9)
            values = horizon_values(res.x, res.y, res.v, res.a, np.full(n, i), np.full(n, arr.length[i]),
                                    np.full(n, arr.width[i]), np.full(n, v_des[i]), ox, oy, ov, arr.length,
                                    arr.width, sc.road, CFG.reward)  # fmt: skip
            np.testing.assert_allclose(sol.values[level, s:e], values, atol=1e-9)
            assert sol.best[level, i] == s + int(np.argmax(values))


def test_quantal_temperature_sharpens_and_flattens():
    sc = slow_leader_scene(False)
    cold = predict_scene(sc, [1], dataclasses.replace(CFG, temperature=0.02)).targets[1]
    hot = predict_scene(sc, [1], dataclasses.replace(CFG, temperature=50.0)).targets[1]
    assert cold.maneuver_probabilities["left"] > 0.99
    assert max(hot.maneuver_probabilities.values()) < 0.5


def test_policy_aggregation_and_labelling_options():
    sc = slow_leader_scene(False)
    for agg in ("maneuver", "policy"):
        for lab in ("outcome", "policy"):
            cfg = dataclasses.replace(CFG, aggregation=agg, labelling=lab)
            tp = predict_scene(sc, [1], cfg).targets[1]
            assert sum(tp.maneuver_probabilities.values()) == pytest.approx(1.0)
            assert tp.most_likely == "left"
    # "policy" labelling counts a late lane change (crossing after the label horizon) as a lane change
    road = Road(2, lane_width=W, speed_limit=30.0)
    single = Scene(0.0, road, (car(1, 0.0, 0, 30.0),))
    sol = solve_levels(single, dataclasses.replace(CFG, labelling="policy"))
    late_left = [c for c in range(len(sol.policy)) if sol.policies.labels(int(sol.policy[c]))[3] == "left"]
    assert MANEUVER_LABELS[int(sol.labels[0, late_left[0]])] == "left"
    sol = solve_levels(single, CFG)
    assert MANEUVER_LABELS[int(sol.labels[0, late_left[0]])] == "keep"


# ------------------------------------------------------------------------------------------------
# ACC use: ego, default targets, hypotheses relative to the ego lane
# ------------------------------------------------------------------------------------------------
def cut_in_scene():
    """The ego truck (0) in the right lane behind its lead (1); in the left lane, car 2 is closing on
    a slow car (3) with a faster car (4) behind it, and the ego's lane has room ahead of the truck."""
    road = Road(2, lane_width=W, speed_limit=25.0)
    return Scene(
        0.0,
        road,
        (
            car(0, 0.0, 0, 22.0, length=16.5, width=2.55),
            car(1, 70.0, 0, 22.0),
            car(2, 25.0, 1, 24.0),
            car(3, 55.0, 1, 15.0),
            car(4, -20.0, 1, 25.0),
        ),
        ego_id=0,
    )


def test_default_targets_and_cut_in_hypothesis():
    sc = cut_in_scene()
    assert default_targets(sc) == (1, 2)  # the lead and the leader in the left lane
    pred = LevelKPredictor(CFG).predict(sc)
    assert list(pred.targets) == [1, 2]
    tp = pred.targets[2]  # behind a slow car at 15 m/s, with the ego's lane free ahead of the ego
    assert tp.most_likely == "right"
    cut = next(h for h in tp.hypotheses if h.maneuver == "right")
    np.testing.assert_array_equal(cut.in_ego_lane, lane_occupancy(cut.trajectory, 1.8, 0, sc.road))
    assert cut.enters_ego_lane_at is not None and 0.5 < cut.enters_ego_lane_at < 3.0
    np.testing.assert_allclose(cut.trajectory.t, np.arange(101) * 0.05)
    # the lead is in the ego lane throughout, under every hypothesis
    assert all(h.in_ego_lane.all() for h in pred.targets[1].hypotheses)


def test_ego_is_not_a_player_unless_asked():
    sc = cut_in_scene()
    sol = solve_levels(sc, CFG)
    assert sol.first[1] - sol.first[0] == 1  # the ego has only "no action"
    assert sol.policy_of(0, 2).decisions == ("keep",) * 5
    sol = solve_levels(sc, dataclasses.replace(CFG, ego_plays=True))
    assert sol.first[1] - sol.first[0] > 1
    pol = best_response(sc, 0, 1, CFG)  # the ego's own best response is computed when asked
    assert pol.level == 1 and len(pol.decisions) == 5


def test_predictor_protocol_and_reset():
    pr = LevelKPredictor()
    assert isinstance(pr, Predictor)
    sc = cut_in_scene()
    pr.predict(sc)
    pr.predict(sc.replace_vehicles(sc.vehicles, time=1.0))
    assert len(pr.last_updates) == len(sc)  # every vehicle of the game had an anchor
    pr.reset()
    assert pr.belief(2) == pytest.approx({0: 1 / 3, 1: 1 / 3, 2: 1 / 3})


def test_lane_change_in_progress_is_continued():
    road = Road(2, lane_width=W, speed_limit=25.0)
    # half-way from lane 1 to lane 0, moving right at 1.2 m/s
    mover = VehicleState(1, 20.0, W, 0, 22.0, vy=-1.2)
    sc = Scene(0.0, road, (car(0, 0.0, 0, 22.0), mover))
    sol = solve_levels(sc, CFG)
    for k in range(3):
        traj = sol.policy_of(1, k).trajectory
        assert traj.y[-1] == pytest.approx(0.5 * W, abs=1e-6)  # ends on the centre of lane 0
    # the "no action" candidate of a vehicle moving sideways continues the change; not moving, it
    # stays where it is (and its best response leaves the marking it straddles)
    keep_row = int(sol.first[1])
    assert sol.y[0, keep_row, -1] == pytest.approx(0.5 * W, abs=1e-6)
    still = solve_levels(Scene(0.0, road, (car(0, 0.0, 0, 22.0), mover.with_(vy=0.0))), CFG)
    np.testing.assert_allclose(still.y[0, int(still.first[1])], W)
    assert still.policy_of(1, 0).maneuver in ("left", "right")


# ------------------------------------------------------------------------------------------------
# real-data use: neighbourhoods
# ------------------------------------------------------------------------------------------------
def test_neighbourhood_bounds_the_game():
    rng = np.random.default_rng(3)
    road = Road(4, lane_width=W, speed_limit=25.0)
    vehicles = []
    for i in range(40):
        lane = i % 4
        vehicles.append(car(i, 12.0 * (i // 4) + rng.uniform(0, 3), lane, rng.uniform(10, 20)))
    sc = Scene(0.0, road, tuple(vehicles))
    cfg = dataclasses.replace(CFG, neighbourhood=dataclasses.replace(CFG.neighbourhood, max_vehicles=6))
    sub = neighbourhood(sc, 17, cfg)
    assert len(sub) == 6 and 17 in sub
    dist = {v.id: np.hypot(v.x - sc.vehicle(17).x, 5.0 * (v.y - sc.vehicle(17).y)) for v in sc.vehicles}
    assert max(dist[v] for v in sub.ids) <= min(dist[v] for v in sc.ids if v not in sub.ids)
    games = plan_games(sc, [3, 17, 30], cfg)
    assert all(len(g[0]) <= 6 for g in games)
    pred, _ = predict_targets(sc, [17], cfg)
    alone = predict_scene(sub, [17], cfg)
    assert pred.targets[17].maneuver_probabilities == alone.targets[17].maneuver_probabilities


# ------------------------------------------------------------------------------------------------
# API for the simulator
# ------------------------------------------------------------------------------------------------
def test_best_response_api():
    sc = two_car_scene()
    pol = best_response(sc, 1, 0, CFG)
    assert pol.first == "right" and pol.decision_dt == 1.0 and pol.vehicle_id == 1
    assert pol.decisions == solve_levels(sc, CFG).policy_of(1, 0).decisions
    pol1 = best_response(sc, 1, 1, CFG)
    assert pol1.decisions == solve_levels(sc, CFG).policy_of(1, 1).decisions
    assert Maneuver.from_label(pol1.first) in list(Maneuver)
    # desired speeds a simulator knows override the default rule
    slow = best_response(sc, 2, 0, CFG, desired_speed={2: 22.0})
    assert slow.first != "accelerate"
    with pytest.raises(ValueError, match="level"):
        best_response(sc, 1, -1, CFG)
    with pytest.raises(ValueError, match="not in the scene"):
        best_response(sc, 99, 0, CFG)


# ------------------------------------------------------------------------------------------------
# bad input and edge cases
# ------------------------------------------------------------------------------------------------
def test_empty_and_single_vehicle_scenes():
    road = Road(2, lane_width=W)
    empty = Scene(0.0, road, ())
    assert predict_scene(empty).targets == {}
    assert LevelKPredictor(CFG).predict(empty).targets == {}
    with pytest.raises(ValueError, match="no vehicles"):
        solve_levels(empty, CFG)
    single = Scene(0.0, road, (car(5, 0.0, 0, 25.0),))
    tp = predict_scene(single, config=CFG).targets[5]
    assert tp.most_likely == "keep"
    ego_only = Scene(0.0, road, (car(5, 0.0, 0, 25.0),), ego_id=5)
    assert predict_scene(ego_only, config=CFG).targets == {}  # no lead, no neighbours


def test_overlapping_vehicles_give_a_defined_result():
    road = Road(2, lane_width=W)
    sc = Scene(0.0, road, (car(1, 0.0, 0, 20.0), car(2, 2.0, 0, 20.0)))  # bodies overlap by 2.5 m
    pred = predict_scene(sc, [1, 2], CFG)
    for tp in pred.targets.values():
        assert sum(tp.maneuver_probabilities.values()) == pytest.approx(1.0)
        assert all(np.isfinite(list(tp.maneuver_probabilities.values())))


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="finite"):
        VehicleState(1, float("nan"), 1.85, 0, 20.0)
    sc = two_car_scene()
    with pytest.raises(ValueError, match="vehicle 42 is not in the scene"):
        predict_scene(sc, [42], CFG)
    with pytest.raises(ValueError, match="integers"):
        predict_scene(sc, ["1"], CFG)
    with pytest.raises(ValueError, match="expected a Scene"):
        predict_scene({"vehicles": []})
    with pytest.raises(ValueError, match="belief"):
        solve_levels(sc, CFG).target_prediction(1, np.array([1.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="temperature"):
        LevelKConfig(temperature=0.0)
    with pytest.raises(ValueError, match="levels"):
        LevelKConfig(levels=9)
    with pytest.raises(ValueError, match="label_horizon"):
        LevelKConfig(label_horizon=6.0)
    with pytest.raises(ValueError, match="decision_dt"):
        LevelKConfig(policies=PolicyFamily(decision_dt=0.7))
    with pytest.raises(ValueError, match="desired_speed"):
        solve_levels(sc, CFG, desired_speed={1: -3.0})


def test_levels_configurable():
    sc = two_car_scene()
    for k in (0, 1, 3):
        sol = solve_levels(sc, dataclasses.replace(CFG, levels=k))
        assert sol.best.shape == (k + 1, 3)
        tp = sol.target_prediction(1)
        assert len(tp.belief) == k + 1


def test_policy_families():
    assert len(build_policies(PolicyFamily(), 5.0)) == 21
    assert len(build_policies(PolicyFamily(start_times=3), 5.0)) == 13
    assert len(build_policies(PolicyFamily(kind="exhaustive", depth=2), 5.0)) == 25
    assert len(build_policies(PolicyFamily(maneuvers=("left", "right")), 5.0)) == 11
    ps = build_policies(PolicyFamily(hold=2), 5.0)
    assert ps.labels(int(np.flatnonzero(ps.intent == Maneuver.ACCELERATE)[0]))[:3] == ("accelerate",) * 2 + (
        "keep",
    )
    with pytest.raises(ValueError, match="start_times"):
        build_policies(PolicyFamily(start_times=8), 5.0)
    with pytest.raises(ValueError, match="maneuvers"):
        PolicyFamily(maneuvers=("jump",))
    sol = solve_levels(
        two_car_scene(), dataclasses.replace(CFG, policies=PolicyFamily(kind="exhaustive", depth=2))
    )
    assert sol.policy_of(1, 0).first == "right"


def test_config_from_toml(tmp_path):
    path = tmp_path / "levelk.toml"
    path.write_text(
        "levels = 1\ntemperature = 0.5\n[reward]\ndiscount = 0.98\n[policies]\nstart_times = 3\n"
        "[belief]\ndelta = 0.5\n[car_following]\nc2 = 1.2\n"
    )
    cfg = load_config(path)
    assert cfg.levels == 1 and cfg.reward.discount == 0.98 and cfg.policies.start_times == 3
    assert cfg.belief.delta == 0.5 and cfg.car_following.c2 == 1.2
    path.write_text("[reward]\ndiscont = 0.9\n")
    with pytest.raises(ConfigError, match=r"levelk.toml.*discont"):
        load_config(path)
    path.write_text("temperature = -1.0\n")
    with pytest.raises(ConfigError, match="temperature"):
        load_config(path)


def test_documented_configuration_is_the_default(tmp_path):
    """The TOML block of docs/levelk.md lists every key with its default value (the car-following
    and maneuver tables belong to vehicle_models and may be recalibrated there: only their keys are
    checked)."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "levelk.md").read_text(encoding="utf-8")
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "documented.toml"
    path.write_text(block)
    documented = load_config(path)
    default = LevelKConfig()
    assert (
        dataclasses.replace(documented, car_following=default.car_following, maneuver=default.maneuver)
        == default
    )


@given(
    st.lists(st.floats(-50.0, 50.0, allow_nan=False, width=64), min_size=1, max_size=300),
    st.floats(0.0, 1.0),
)
@settings(max_examples=300, deadline=None)
def test_history_quantile_is_numpys_number(values, q):
    from prediction.levelk.history import quantile_linear as _quantile_linear

    assert _quantile_linear(values, q) == float(np.quantile(values, q))
    assert math.isnan(_quantile_linear([*values, math.nan], q))


@given(
    st.lists(
        st.tuples(st.integers(0, 3), st.sampled_from([0.0, 20.0, 20.5, 25.0]) | st.floats(0.0, 40.0)),
        min_size=1,
        max_size=120,
    )
)
@settings(max_examples=40, deadline=None)
def test_history_keeps_each_window_sorted(samples):
    """The predictor's running sorted speeds are, after every scene, the window's speeds sorted — so
    its desired-speed quantile is the one sorting the window would give (vehicles come and go)."""
    from prediction.levelk.history import quantile_linear as _quantile_linear

    cfg = LevelKConfig()  # the default "observed" desired speeds: the quantile over a window
    pred = LevelKPredictor(cfg)
    road = Road(2, lane_width=W, speed_limit=30.0)
    for k, (present, v) in enumerate(samples):
        vehicles = [car(i, 10.0 * i, i % 2, v + i) for i in range(present + 1)]
        pred._history(Scene(0.4 * k, road, tuple(vehicles)))
        assert set(pred._sorted_speeds) == set(pred._speeds)
        for vid, hist in pred._speeds.items():
            speeds = [h[1] for h in hist]
            assert pred._sorted_speeds[vid] == sorted(speeds)
            if len(speeds) > 1:
                q = cfg.desired_speed.quantile
                assert _quantile_linear(speeds, q) == _quantile_linear(pred._sorted_speeds[vid], q)
