import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle_models.maneuvers import (
    CarFollowingParams,
    Maneuver,
    ManeuverParams,
    OtherTracks,
    car_following_acceleration,
    desired_gap,
    quintic_profile,
    rollout,
)
from vehicle_models.scene import Road

ROAD = Road(3, lane_width=3.7)
LANE1 = float(ROAD.lane_center(1))


def leader_track(x0, v, lane=1, n=101, dt=0.05, length=4.5):
    t = np.arange(n) * dt
    return OtherTracks(
        x=(x0 + v * t)[None, :],
        lane=np.full((1, n), lane),
        v=np.full((1, n), v),
        length=np.array([length]),
    )


def test_seed_law_closed_form():
    cf = CarFollowingParams(c1=2.0, c2=1.2, c_d=0.1, c_p=0.5)
    assert desired_gap(20.0, cf) == pytest.approx(26.0)
    # d_err = 30 − 26 = 4, Δv = 18 − 20 = −2: a = 0.1·4 + 0.5·(−2) = −0.6
    assert car_following_acceleration(30.0, 20.0, 18.0, cf) == pytest.approx(-0.6)


def test_steady_state_gap_of_car_following():
    """Behind a constant-speed leader, `keep` converges to d_ref = c1 + c2·v at the leader's speed."""
    cf = CarFollowingParams()
    v = 20.0
    n = 1200  # 60 s
    others = leader_track(60.0, v, n=n + 1)
    res = rollout(
        [0.0],
        [LANE1],
        [22.0],
        [[Maneuver.KEEP]],
        ROAD,
        others=others,
        desired_speed=[25.0],
        car_following=cf,
        n_steps=n,
    )
    gap = others.x[0, -1] - 4.5 - res.x[0, -1]
    assert res.v[0, -1] == pytest.approx(v, abs=1e-3)
    assert gap == pytest.approx(cf.c1 + cf.c2 * v, abs=0.05)


def test_keep_on_empty_road_keeps_speed():
    res = rollout([0.0, 10.0], [LANE1, LANE1 + 3.7], [25.0, 12.0], [[0], [0]], ROAD)
    np.testing.assert_allclose(res.v, np.array([[25.0], [12.0]]) * np.ones((1, 101)))
    np.testing.assert_allclose(res.x[:, -1], [125.0, 70.0])
    assert np.all(res.lane[:, -1] == [1, 2])


def test_accelerate_and_decelerate_shift_the_reference():
    mp = ManeuverParams(accel_shift=1.0, decel_shift=1.0)
    dec = [[Maneuver.ACCELERATE], [Maneuver.DECELERATE], [Maneuver.KEEP]]
    res = rollout([0.0] * 3, [LANE1] * 3, [20.0] * 3, dec, ROAD, maneuver=mp, decision_dt=1.0)
    # held for the first 1 s interval (then the last decision is held): the free-road term pulls back
    assert res.a[0, 0] == pytest.approx(1.0)
    assert res.a[1, 0] == pytest.approx(-1.0)
    assert res.v[0, 20] > 20.5 and res.v[1, 20] < 19.5 and res.v[2, 20] == pytest.approx(20.0)


def test_lane_change_ends_on_lane_centre_with_zero_lateral_speed():
    mp = ManeuverParams(lane_change_duration=4.0)
    res = rollout(
        [0.0, 0.0], [LANE1, LANE1], [20.0, 20.0], [[Maneuver.LEFT], [Maneuver.RIGHT]], ROAD, maneuver=mp
    )
    k_end = round(4.0 / 0.05)
    np.testing.assert_allclose(res.y[:, k_end], [ROAD.lane_center(2), ROAD.lane_center(0)], atol=1e-9)
    np.testing.assert_allclose(res.vy[:, k_end], 0.0, atol=1e-9)
    np.testing.assert_allclose(res.y[:, -1], res.y[:, k_end])  # stays there
    assert list(res.lane[:, -1]) == [2, 0]
    # peak lateral speed of the quintic: 1.875·W/T
    assert np.max(np.abs(res.vy[0])) == pytest.approx(1.875 * 3.7 / 4.0, rel=1e-3)
    # crossing of the marking at the midpoint of the manoeuvre
    first_in_2 = int(np.argmax(res.lane[0] == 2))
    assert first_in_2 * 0.05 == pytest.approx(2.0, abs=0.051)


def test_lane_change_off_the_road_is_not_prevented():
    res = rollout([0.0], [float(ROAD.lane_center(2))], [20.0], [[Maneuver.LEFT]], ROAD)
    assert res.lane[0, -1] == 3  # a lane the road does not have: the reward must punish it


def test_lane_change_follows_target_lane_leader():
    """During a lane change the law follows the leader in the target lane, not the current one."""
    slow_in_target = leader_track(25.0, 10.0, lane=2)
    res_lc = rollout([0.0], [LANE1], [20.0], [[Maneuver.LEFT]], ROAD, others=slow_in_target)
    res_keep = rollout([0.0], [LANE1], [20.0], [[Maneuver.KEEP]], ROAD, others=slow_in_target)
    assert res_lc.a[0, 0] < -1.0
    assert res_keep.a[0, 0] == pytest.approx(0.0)


def test_second_lane_change_waits_for_the_first():
    mp = ManeuverParams(lane_change_duration=2.0)
    res = rollout([0.0], [LANE1 - 3.7], [20.0], [[3, 3, 3, 0, 0]], ROAD, maneuver=mp, decision_dt=1.0)
    # left at 0 s (done at 2 s), the left at 1 s is ignored, the left at 2 s starts a second one
    assert res.lane[0, 40] == 1 and res.lane[0, -1] == 2


def test_joint_rollout_followers_react():
    """In a joint rollout a follower brakes for a leader that brakes."""
    x0, y0 = [50.0, 20.0], [LANE1, LANE1]
    res = rollout(
        x0, y0, [20.0, 20.0], [[Maneuver.DECELERATE], [Maneuver.KEEP]], ROAD, joint=True, decision_dt=5.0
    )
    assert res.a[1, 40] < 0
    gaps = res.x[0] - 4.5 - res.x[1]
    assert gaps.min() > 0


def test_quintic_profile():
    s, ds = quintic_profile(np.array([0.0, 0.5, 1.0, 1.5]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(ds, [0.0, 1.875, 0.0, 0.0])


def test_bad_input():
    with pytest.raises(ValueError, match="finite"):
        rollout([np.nan], [1.0], [20.0], [[0]], ROAD)
    with pytest.raises(ValueError, match="multiple of dt"):
        rollout([0.0], [1.0], [20.0], [[0]], ROAD, decision_dt=0.33)
    with pytest.raises(ValueError, match="rows"):
        rollout([0.0, 1.0], [1.0, 1.0], [20.0, 20.0], [[0]], ROAD)


@given(
    v0=st.lists(st.floats(0.0, 40.0), min_size=1, max_size=6),
    codes=st.lists(st.integers(0, 4), min_size=5, max_size=5),
)
def test_speed_never_negative_and_lateral_bounded(v0, codes):
    n = len(v0)
    dec = np.tile(np.array(codes), (n, 1))
    res = rollout(np.arange(n) * 30.0, [LANE1] * n, v0, dec, ROAD, joint=True)
    assert np.all(res.v >= 0.0)
    assert np.all(np.diff(res.x, axis=1) >= -1e-12)
    assert np.all(np.isfinite(res.y))


def test_lane_change_progress_is_the_bisection_of_the_quintic_bit_for_bit():
    """infer_lane_change's compiled bisection gives the numbers of 40 vectorised halvings on
    quintic_profile (the form it replaced)."""
    from vehicle_models.maneuvers.laws import quintic_profile
    from vehicle_models.maneuvers.laws import quintic_progress as _quintic_progress

    frac = np.concatenate([np.random.default_rng(3).uniform(0.0, 1.0, 500), [0.0, 1.0, 0.5, 1e-12]])
    lo, hi = np.zeros_like(frac), np.ones_like(frac)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        below = quintic_profile(mid)[0] < frac
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    out = np.array([_quintic_progress(f) for f in frac])
    np.testing.assert_array_equal(out, 0.5 * (lo + hi))
