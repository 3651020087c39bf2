"""Maneuver-model features the level-k game needs: lane changes in progress, prefix sharing."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle_models.maneuvers import (
    LaneChangeState,
    Maneuver,
    ManeuverParams,
    OtherTracks,
    infer_lane_change,
    quintic_profile,
    rollout,
    rollout_kernel,
)
from vehicle_models.scene import Road

ROAD = Road(3, lane_width=3.7)
W = 3.7


@given(tau=st.floats(0.02, 0.98), direction=st.sampled_from([1, -1]), start=st.sampled_from([0, 1, 2]))
def test_infer_lane_change_inverts_the_quintic(tau, direction, start):
    y_from = (start + 0.5) * W
    y_to = y_from + direction * W
    if not ROAD.has_lane(start + direction):
        return
    s, ds = quintic_profile(tau)
    y = y_from + (y_to - y_from) * float(s)
    vy = (y_to - y_from) * float(ds) / 4.5
    if abs(vy) <= 0.25:
        return  # too slow to count as a lane change
    lc = infer_lane_change([y], [vy], ROAD)
    assert lc.tau0[0] == pytest.approx(tau, abs=1e-6)
    assert lc.y_from[0] == pytest.approx(y_from) and lc.y_to[0] == pytest.approx(y_to)


def test_infer_lane_change_ignores_slow_drift_and_road_edges():
    lc = infer_lane_change([1.85, 9.5, 1.0], [0.1, 1.0, -1.0], ROAD)
    assert np.all(np.isnan(lc.tau0))  # too slow; toward a 4th lane; toward the right edge
    with pytest.raises(ValueError, match="min_lateral_speed"):
        infer_lane_change([1.0], [1.0], ROAD, min_lateral_speed=0.0)


def _infer_lane_change_numpy(y, vy, road, min_lateral_speed=0.25):
    """The array form infer_lane_change had before its compiled kernel (the reference)."""
    y = np.atleast_1d(np.asarray(y, dtype=float))
    vy = np.broadcast_to(np.asarray(vy, dtype=float), y.shape)
    w = road.lane_width
    below = np.floor(y / w - 0.5)
    at_centre = np.isclose(y, (below + 0.5) * w, atol=1e-9)
    left = vy > min_lateral_speed
    right = vy < -min_lateral_speed
    from_idx = np.where(left, below, np.where(at_centre, below, below + 1.0))
    to_idx = np.where(left, from_idx + 1.0, from_idx - 1.0)
    valid = (left | right) & (to_idx >= 0) & (to_idx < road.n_lanes) & (from_idx >= -1)
    y_from = (from_idx + 0.5) * w
    y_to = (to_idx + 0.5) * w
    frac = np.clip((y - y_from) / np.where(valid, y_to - y_from, 1.0), 0.0, 1.0)
    lo, hi = np.zeros(frac.shape), np.ones(frac.shape)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        t2 = mid * mid
        below_f = t2 * mid * (10.0 - 15.0 * mid + 6.0 * t2) < frac
        lo, hi = np.where(below_f, mid, lo), np.where(below_f, hi, mid)
    tau0 = 0.5 * (lo + hi)
    valid &= tau0 < 1.0 - 1e-9
    nan = np.full(y.shape, np.nan)
    return np.where(valid, tau0, nan), np.where(valid, y_from, nan), np.where(valid, y_to, nan)


@given(
    y=st.lists(
        st.one_of(
            st.floats(-2.0, 13.0, allow_nan=False),
            st.sampled_from([0.5 * W, 1.5 * W, 2.5 * W, 1.5 * W + 1e-10, 0.0, -0.0, float("nan")]),
        ),
        min_size=1,
        max_size=8,
    ),
    vy=st.lists(
        st.one_of(st.floats(-3.0, 3.0), st.sampled_from([0.25, -0.25, 0.2500001, float("nan")])),
        min_size=8,
        max_size=8,
    ),
    min_speed=st.sampled_from([0.25, 0.1, 1.0]),
)
def test_infer_lane_change_kernel_gives_the_array_forms_numbers(y, vy, min_speed):
    """The compiled kernel behind infer_lane_change repeats the array computation it replaced bit for
    bit, lane centres, road edges, NaN and a 2-D input included."""
    vy = vy[: len(y)]
    lc = infer_lane_change(y, vy, ROAD, min_speed)
    ref = _infer_lane_change_numpy(y, vy, ROAD, min_speed)
    for got, want in zip((lc.tau0, lc.y_from, lc.y_to), ref, strict=True):
        np.testing.assert_array_equal(got, want)
    two = infer_lane_change(np.array([y, y]), np.array([vy, vy]), ROAD, min_speed)
    assert two.tau0.shape == (2, len(y))
    np.testing.assert_array_equal(two.tau0[1], ref[0])


def test_rollout_resumed_mid_lane_change_matches_the_uninterrupted_one():
    mp = ManeuverParams(lane_change_duration=4.5)
    full = rollout([0.0], [0.5 * W], [20.0], [[Maneuver.LEFT]], ROAD, maneuver=mp, n_steps=100)
    k = 30  # resume after 1.5 s
    lc = infer_lane_change(full.y[:, k], full.vy[:, k], ROAD)
    assert lc.tau0[0] == pytest.approx(1.5 / 4.5, abs=1e-6)
    part = rollout(full.x[:, k], full.y[:, k], full.v[:, k], [[Maneuver.KEEP]], ROAD, maneuver=mp, n_steps=70,
                   lane_change=lc)  # fmt: skip
    np.testing.assert_allclose(part.y[0], full.y[0, k:], atol=1e-6)
    np.testing.assert_allclose(part.vy[0, 1:], full.vy[0, k + 1 :], atol=1e-6)
    assert part.lane[0, -1] == 1


def test_lane_change_in_progress_ignores_new_lane_change_decisions():
    lc = LaneChangeState(tau0=np.array([0.5]), y_from=np.array([0.5 * W]), y_to=np.array([1.5 * W]))
    res = rollout([0.0], [W], [20.0], [[Maneuver.RIGHT, 0, 0, 0, 0]], ROAD, lane_change=lc)
    assert res.y[0, -1] == pytest.approx(1.5 * W)  # the right decision at t = 0 was ignored


def _kernel_run(start, parent, x0, y0, v0, dec, tracks, excl, lc, a0=None, blend=(0.0, 0.0), chain=False):
    n_c, T = x0.size, 100
    out = [np.empty((n_c, T + 1)) for _ in range(5)]
    lanes = np.empty((n_c, T + 1), dtype=np.int64)
    a0 = np.zeros(n_c) if a0 is None else a0
    rollout_kernel(
        x0, y0, v0, v0 + 3.0, np.full(n_c, 4.5), dec, 20, tracks.x, tracks.lane, tracks.v, tracks.length,
        excl, False, 1.0, 1.49, 0.157, 0.575, 0.3, 120.0, 2.0, 4.0, 1.0, 1.0, 4.5, W, 0.05, T, *out, lanes,
        lc.tau0, lc.y_from, lc.y_to, start, parent, a0, blend[0], blend[1], chain,
    )  # fmt: skip
    return out, lanes


@pytest.mark.parametrize("features", ["plain", "accel_memory_and_chaining"])
def test_prefix_sharing_is_exact(features):
    """Candidates that copy their parent's prefix give bit-identical rollouts (also with the measured
    initial acceleration blended in and lane changes chained)."""
    rng = np.random.default_rng(0)
    n_veh, n_pol = 4, 6
    pol = np.array(
        [[0, 0, 0, 0, 0], [3, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 4, 0, 0], [0, 0, 0, 2, 0], [0, 3, 3, 0, 0]]
    )
    first_nonkeep = np.array([0, 0, 1, 2, 3, 1])
    owner = np.repeat(np.arange(n_veh), n_pol)
    dec = np.ascontiguousarray(np.tile(pol, (n_veh, 1)), dtype=np.int64)
    xv, yv, vv = rng.uniform(0, 80, n_veh), (rng.integers(0, 3, n_veh) + 0.5) * W, rng.uniform(15, 25, n_veh)
    yv[1] += 1.0  # vehicle 1 mid lane change
    lc_v = infer_lane_change(yv, np.array([0.0, 1.0, 0.0, 0.0]), ROAD)
    lc = lc_v.take(owner)
    t = np.arange(101) * 0.05
    tracks = OtherTracks(
        x=rng.uniform(0, 100, (n_veh, 1)) + 20.0 * t,
        lane=np.repeat(rng.integers(0, 3, (n_veh, 1)), 101, axis=1).astype(np.int64),
        v=np.full((n_veh, 101), 20.0),
        length=np.full(n_veh, 4.5),
    )
    excl = np.zeros((owner.size, n_veh), dtype=bool)
    excl[np.arange(owner.size), owner] = True
    args = (xv[owner], yv[owner], vv[owner], dec, tracks, excl, lc)
    extra = {}
    if features != "plain":
        a_meas = rng.uniform(-3.0, 1.5, n_veh)
        blend = ManeuverParams(accel_memory=1.5).accel_blend(0.05)
        extra = {"a0": a_meas[owner], "blend": blend, "chain": True}
    zeros = np.zeros(owner.size, dtype=np.int64)
    a, la = _kernel_run(zeros, zeros, *args, **extra)
    start = np.tile(first_nonkeep * 20, n_veh).astype(np.int64)
    parent = (owner * n_pol).astype(np.int64)
    b, lb = _kernel_run(start, parent, *args, **extra)
    for u, w in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, w)
    np.testing.assert_array_equal(la, lb)


def test_independent_and_joint_paths_agree():
    """The non-joint rollout (candidate by candidate) and the joint one (all candidates step by step)
    are the same dynamics: a joint rollout of one candidate against fixed tracks equals that
    candidate's row of a batched non-joint rollout."""
    rng = np.random.default_rng(4)
    n, m = 12, 5
    t = np.arange(101) * 0.05
    tracks = OtherTracks(
        x=rng.uniform(0, 120, (m, 1)) + rng.uniform(12, 28, (m, 1)) * t,
        lane=np.repeat(rng.integers(0, 3, (m, 1)), 101, axis=1),
        v=np.full((m, 101), 20.0),
        length=np.full(m, 4.5),
    )
    x0, v0 = rng.uniform(0, 100, n), rng.uniform(5, 30, n)
    y0 = (rng.integers(0, 3, n) + 0.5) * W
    dec = rng.integers(0, 5, (n, 5))
    batch = rollout(x0, y0, v0, dec, ROAD, others=tracks, desired_speed=v0 + 2.0)
    for c in range(n):
        one = rollout(
            x0[c : c + 1], y0[c : c + 1], v0[c : c + 1], dec[c : c + 1], ROAD, others=tracks, joint=True,
            desired_speed=v0[c : c + 1] + 2.0,
        )  # fmt: skip
        np.testing.assert_array_equal(one.x[0], batch.x[c])
        np.testing.assert_array_equal(one.y[0], batch.y[c])
        np.testing.assert_array_equal(one.lane[0], batch.lane[c])


@pytest.mark.slow
def test_measured_acceleration_is_the_initial_condition_and_fades():
    """With ``accel_memory`` τ a rollout starts at the measured acceleration and relaxes toward the
    model's: a free car braking at −3 m/s² keeps braking at first, w(t) = e^(−t/τ)."""
    mp = ManeuverParams(accel_memory=1.5)
    res = rollout([0.0], [0.5 * W], [25.0], [[Maneuver.KEEP]], ROAD, maneuver=mp, initial_acceleration=[-3.0])
    plain = rollout([0.0], [0.5 * W], [25.0], [[Maneuver.KEEP]], ROAD, maneuver=mp)  # a_meas = 0
    assert res.a[0, 0] == pytest.approx(-3.0)
    # closed form for a free car at its desired speed (model acceleration k_v·(v0 − v) ≈ 0 at first):
    # the speed after 1 s is close to 25 − 3·τ·(1 − e^(−1/τ))
    expected = 25.0 - 3.0 * 1.5 * (1.0 - np.exp(-1.0 / 1.5))
    assert res.v[0, 20] == pytest.approx(expected, abs=0.15)
    assert res.v[0, -1] < plain.v[0, -1] - 1.5  # then the speed-keeping term brings it back up
    assert abs(res.a[0, -1]) < 0.6  # faded: the model's speed-keeping term takes over
    off = rollout([0.0], [0.5 * W], [25.0], [[Maneuver.KEEP]], ROAD, initial_acceleration=[-3.0],
                  maneuver=ManeuverParams(accel_memory=0.0))  # fmt: skip
    np.testing.assert_array_equal(off.v, plain.v)  # accel_memory = 0: the measurement is not used
    unknown = rollout([0.0], [0.5 * W], [25.0], [[Maneuver.KEEP]], ROAD)  # default memory, no measurement
    np.testing.assert_array_equal(unknown.v, plain.v)


def test_chained_lane_change_crosses_two_markings_continuously():
    """Two left decisions 1 s apart with chaining: a double lane change inside 5 s, the lateral
    position continuous and monotone, ending on the centre two lanes over; without chaining the second
    decision is ignored (one lane)."""
    mp = ManeuverParams(chain_lane_changes=True)
    y0 = 0.5 * W
    res = rollout([0.0], [y0], [20.0], [[3, 3, 0, 0, 0]], ROAD, maneuver=mp, n_steps=200)
    y = res.y[0]
    assert np.all(np.diff(y) >= -1e-9)
    step = np.diff(y)
    assert np.max(step) < 0.125  # lateral speed ≤ 2.5 m/s
    assert np.max(np.abs(np.diff(step))) < 0.005  # lateral acceleration ≤ 2 m/s²: no jump at the re-timing
    assert y[-1] == pytest.approx(y0 + 2 * W)
    crossings = np.flatnonzero(np.diff(res.lane[0]) != 0) + 1
    assert list(res.lane[0, crossings]) == [1, 2]
    assert crossings[1] * 0.05 <= 5.0  # both markings crossed within the 5 s horizon
    single = rollout([0.0], [y0], [20.0], [[3, 3, 0, 0, 0]], ROAD, n_steps=200)
    assert single.y[0, -1] == pytest.approx(y0 + W)
    # an opposite decision during the change is still ignored
    back = rollout([0.0], [y0], [20.0], [[3, 4, 0, 0, 0]], ROAD, maneuver=mp, n_steps=200)
    assert back.y[0, -1] == pytest.approx(y0 + W)
