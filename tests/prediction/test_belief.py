"""Belief over driver levels (eqs. 6–8)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from prediction.levelk.belief import (
    BeliefConfig,
    BeliefTracker,
    level_distances,
    level_spread,
    update_belief,
)
from vehicle_models.scene import Road, Scene, VehicleState


def test_update_moves_delta_to_closest_level_and_renormalises():
    cfg = BeliefConfig(delta=1.0, floor=0.0)
    p, credited = update_belief(np.array([0.5, 0.3, 0.2]), np.array([2.0, 0.1, 3.0]), spread=3.0, config=cfg)
    assert credited == (1,)
    # (0.5, 0.3 + 1, 0.2) / 2
    np.testing.assert_allclose(p, [0.25, 0.65, 0.1])


def test_skipped_when_levels_agree():
    cfg = BeliefConfig(agree_tol=0.5)
    p0 = np.array([0.2, 0.5, 0.3])
    p, credited = update_belief(p0, np.array([0.1, 0.2, 0.3]), spread=0.4, config=cfg)
    assert credited == ()
    np.testing.assert_array_equal(p, p0)


def test_ties_share_delta_in_proportion():
    cfg = BeliefConfig(delta=1.0, floor=0.0, agree_tol=0.5)
    p, credited = update_belief(np.full(3, 1 / 3), np.array([0.1, 0.3, 5.0]), spread=5.0, config=cfg)
    assert credited == (0, 1)
    np.testing.assert_allclose(p, [(1 / 3 + 0.5) / 2, (1 / 3 + 0.5) / 2, (1 / 3) / 2])
    # the tied levels keep their ratio (0.6 : 0.2 = 3 : 1)
    p, _ = update_belief(np.array([0.6, 0.2, 0.2]), np.array([0.1, 0.3, 5.0]), spread=5.0, config=cfg)
    np.testing.assert_allclose(p, [(0.6 + 0.75) / 2, (0.2 + 0.25) / 2, 0.2 / 2])
    assert p[0] / p[1] == pytest.approx(3.0)


def test_floor_keeps_every_level_above_zero():
    cfg = BeliefConfig(delta=1.0, floor=0.02)
    p = np.full(3, 1 / 3)
    for _ in range(200):
        p, _ = update_belief(p, np.array([0.0, 9.0, 9.0]), spread=9.0, config=cfg)
    assert p.min() >= 0.02 - 1e-12
    # fixed point of p = f + (1 − 3f)·(p + 1)/2: p = (1 − f)/(1 + 3f)
    assert p[0] == pytest.approx((1 - 0.02) / (1 + 3 * 0.02), abs=1e-9)
    assert p.sum() == pytest.approx(1.0)


@given(
    p=st.lists(st.floats(0.01, 1.0), min_size=2, max_size=5),
    d=st.lists(st.floats(0.0, 50.0), min_size=5, max_size=5),
    spread=st.floats(0.0, 50.0),
    delta=st.floats(0.01, 5.0),
)
def test_belief_stays_a_distribution(p, d, spread, delta):
    p = np.array(p) / np.sum(p)
    cfg = BeliefConfig(delta=delta)
    new, _ = update_belief(p, np.array(d[: p.size]), spread, cfg)
    assert new.sum() == pytest.approx(1.0)
    assert np.all(new >= 0)


def test_distances_and_spread():
    cfg = BeliefConfig(sigma_x=1.0, sigma_y=0.1, sigma_v=0.2)
    pred = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.1, 0.2]])
    d = level_distances(pred, np.zeros(3), cfg)
    np.testing.assert_allclose(d, [0.0, 1.0, np.sqrt(2.0)])
    assert level_spread(pred, cfg) == pytest.approx(np.sqrt(3.0))


def test_bad_input():
    with pytest.raises(ValueError, match="delta"):
        BeliefConfig(delta=0.0)
    with pytest.raises(ValueError, match="floor"):
        BeliefConfig(floor=0.5)
    with pytest.raises(ValueError, match="finite"):
        update_belief(np.full(3, 1 / 3), np.array([np.nan, 0.0, 1.0]), 2.0, BeliefConfig())
    with pytest.raises(ValueError, match="must be"):
        update_belief(np.full(3, 1 / 3), np.array([0.0, 1.0]), 2.0, BeliefConfig())


ROAD = Road(2, lane_width=3.7)


def _scene(t, x, y, v):
    return Scene(t, ROAD, (VehicleState(1, x, y, int(y // 3.7), v),))


def _anchor_levels(tracker, t0):
    """Three levels for vehicle 1: keep (y const), left (y drifts up), accelerate (v rises)."""
    t = t0 + np.arange(101) * 0.05
    tau = t - t0
    states = np.empty((3, 3, 101))
    states[:, 0] = 20.0 * tau  # x
    states[:, 1] = 1.85
    states[:, 2] = 20.0
    states[1, 1] = 1.85 + 0.5 * tau  # level 1 moves sideways
    states[2, 2] = 20.0 + tau  # level 2 speeds up
    state = np.array([0.0, 1.85, 20.0, 25.0, 4.5, np.nan, np.nan, np.nan])
    tracker.anchor(1, t0, state, np.zeros((3, 5), dtype=np.int64), t, states)


def test_tracker_anchor_mode_credits_the_level_that_matches():
    tracker = BeliefTracker(3, BeliefConfig(mode="anchor", update_interval=1.0))
    tracker.observe(_scene(0.0, 0.0, 1.85, 20.0))
    _anchor_levels(tracker, 0.0)
    assert tracker.observe(_scene(0.5, 10.0, 1.85 + 0.25, 20.0)) == []  # too early: not compared
    ups = tracker.observe(_scene(1.0, 20.0, 1.85 + 0.5, 20.0))  # moved sideways like level 1
    assert len(ups) == 1 and ups[0].levels_credited == (1,)
    assert int(np.argmax(tracker.belief(1))) == 1
    assert tracker.needs_anchor(1)  # compared: a new anchor is wanted


def test_tracker_drops_stale_anchors_and_forgets():
    cfg = BeliefConfig(mode="anchor", update_interval=1.0, max_anchor_age=2.0, forget_after=3.0)
    tracker = BeliefTracker(3, cfg)
    tracker.observe(_scene(0.0, 0.0, 1.85, 20.0))
    _anchor_levels(tracker, 0.0)
    assert tracker.observe(_scene(2.5, 50.0, 1.85, 20.0)) == []  # older than max_anchor_age
    assert tracker.needs_anchor(1)
    tracker._belief[1] = np.array([0.8, 0.1, 0.1])
    tracker.observe(Scene(7.0, ROAD, (VehicleState(2, 0.0, 1.85, 0, 20.0),)))  # vehicle 1 unseen 4.5 s
    np.testing.assert_allclose(tracker.belief(1), np.full(3, 1 / 3))


@pytest.mark.slow
def test_tracker_hindsight_mode_resimulates_decisions():
    """In hindsight mode the levels' decisions are re-simulated: a vehicle that really kept its
    lane and speed on an empty road matches the level whose decision was keep (code 0), not the one
    that changed lanes (code 3) or accelerated (code 1)."""
    tracker = BeliefTracker(3, BeliefConfig(update_interval=1.0))
    tracker.observe(_scene(0.0, 0.0, 1.85, 20.0))
    t = np.arange(101) * 0.05
    decisions = np.array([[3, 0, 0, 0, 0], [0, 0, 0, 0, 0], [1, 0, 0, 0, 0]])
    state = np.array([0.0, 1.85, 20.0, 20.0, 4.5, np.nan, np.nan, np.nan])
    tracker.anchor(1, 0.0, state, decisions, t, np.zeros((3, 3, 101)))
    for k in range(1, 11):
        ups = tracker.observe(_scene(0.1 * k, 2.0 * k, 1.85, 20.0))
    assert len(ups) == 1 and ups[0].levels_credited == (1,)
    assert ups[0].distances[1] == pytest.approx(0.0, abs=1e-9)
