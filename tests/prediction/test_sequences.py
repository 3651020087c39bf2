"""Maneuver sequences (issue 9): labels of recorded tracks, the level-k predicted sequences, and the
sequence metrics."""

import numpy as np
import pytest

from prediction.data.labels import (
    PATTERNS,
    SequenceConfig,
    lateral_pattern,
    pattern_class,
    sequence_tokens,
)
from vehicle_models.maneuvers import MANEUVER_LABELS, Maneuver

K, A, D, L, R = (int(m) for m in (Maneuver.KEEP, Maneuver.ACCELERATE, Maneuver.DECELERATE, Maneuver.LEFT,
                                  Maneuver.RIGHT))  # fmt: skip
DT = 0.1


def track(duration, lanes_at, v=20.0, accel=None):
    """A hand-made track at 10 Hz: ``lanes_at`` = [(from time s, lane), …]; constant speed ``v`` or
    a speed profile ``accel(t)`` (m/s²) integrated."""
    t = np.round(np.arange(0.0, duration + 1e-9, DT), 10)
    lane = np.zeros(t.size, dtype=np.int64)
    for t0, ln in lanes_at:
        lane[t >= t0 - 1e-9] = ln
    if accel is None:
        x = v * t
    else:
        a = np.array([accel(tt) for tt in t])
        speed = v + np.concatenate([[0.0], np.cumsum(a[:-1] * DT)])
        x = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * DT)])
    return t, x, lane


def at(t, time):
    return int(np.argmin(np.abs(t - time)))


def test_double_lane_change_left_left():
    t, x, lane = track(12.0, [(0.0, 0), (3.0, 1), (5.5, 2)])
    tok5 = sequence_tokens(t, x, lane, 5)
    assert list(tok5[at(t, 1.0)]) == [K, L, K, K, L]  # crossings at 3.0 s (interval 2) and 5.5 s (5)
    assert lateral_pattern(tok5[at(t, 1.0)]) == (L, L)
    assert PATTERNS[pattern_class(tok5[at(t, 1.0)])] == "double lane change"
    tok3 = sequence_tokens(t, x, lane, 3)
    assert list(tok3[at(t, 1.0)]) == [K, L, K]  # at 3 s only the first crossing is inside
    assert PATTERNS[pattern_class(tok3[at(t, 1.0)])] == "single lane change"
    assert PATTERNS[pattern_class(tok3[at(t, 6.0)])] == "no lane change"
    # a crossing exactly at an interval's end belongs to that interval: (2, 3] holds 3.0
    assert list(sequence_tokens(t, x, lane, 2)[at(t, 1.0)]) == [K, L]


def test_out_and_back_is_a_double_lane_change_and_flicker_is_not():
    t, x, lane = track(12.0, [(0.0, 1), (3.0, 2), (5.0, 1)])
    tok = sequence_tokens(t, x, lane, 5)
    assert lateral_pattern(tok[at(t, 0.5)]) == (L, R)
    # a lane label that flickers for 0.5 s (less than the 1 s hold) is no crossing
    t, x, lane = track(12.0, [(0.0, 1), (3.0, 2), (3.5, 1)])
    tok = sequence_tokens(t, x, lane, 5)
    assert lateral_pattern(tok[at(t, 0.5)]) == ()


def test_longitudinal_tokens_and_unknown_intervals():
    # keep for 3 s, then brake at 1 m/s² for 2 s, then keep
    t, x, lane = track(12.0, [(0.0, 0)], v=20.0, accel=lambda tt: -1.0 if 3.0 <= tt < 5.0 else 0.0)
    tok = sequence_tokens(t, x, lane, 5, SequenceConfig(accel_threshold=1.0 / 3.0))
    assert list(tok[at(t, 2.0)]) == [K, D, D, K, K]
    t2, x2, lane2 = track(12.0, [(0.0, 0)], v=10.0, accel=lambda tt: 1.0 if tt < 6.0 else 0.0)
    assert list(sequence_tokens(t2, x2, lane2, 3)[at(t2, 2.0)]) == [A, A, A]
    # near the end of the track the intervals past its end are unknown
    end = sequence_tokens(t, x, lane, 5)[at(t, 9.0)]
    assert list(end[:2]) == [K, K] and list(end[3:]) == [-1, -1]


def test_unconfirmed_crossing_is_unknown():
    t, x, lane = track(6.0, [(0.0, 0), (5.5, 1)])  # the track ends 0.5 s after the crossing
    tok = sequence_tokens(t, x, lane, 3)
    assert tok[at(t, 3.0), 2] == -1


def test_sequence_config_validation():
    with pytest.raises(ValueError, match="interval_s"):
        SequenceConfig(interval_s=0.0)
    with pytest.raises(ValueError, match="whole number"):
        SequenceConfig(interval_s=2.0).n_intervals(3.0)
    assert SequenceConfig().n_intervals(5.0) == 5


# ------------------------------------------------------------------------------------------------
# level-k predicted sequences
# ------------------------------------------------------------------------------------------------
def _double_config():
    from prediction.levelk import LevelKConfig
    from prediction.levelk.policies import PolicyFamily
    from vehicle_models.maneuvers import ManeuverParams

    return LevelKConfig(
        policies=PolicyFamily(double_lane_changes=True), maneuver=ManeuverParams(chain_lane_changes=True)
    )


def _exit_scene(position):
    from vehicle_models.scene import Exit, Road, Scene, VehicleState

    road = Road(3, lane_width=3.7, speed_limit=25.0, exits=(Exit("off", position, (0,)),))
    return Scene(0.0, road, (VehicleState(1, 0.0, 2.5 * 3.7, 2, 18.0),))


def test_levelk_predicts_a_double_lane_change_to_reach_an_exit():
    """Two lanes from its exit 95 m ahead, an exit-bound car's predicted sequence is a double lane
    change to the right (chained, both markings crossed within the horizon); through traffic, or
    the same car with the exit out of reach of the horizon, changes no lane."""
    from prediction.levelk import LevelKPredictor, predict_scene

    cfg = _double_config()
    sc = _exit_scene(95.0)
    tp = predict_scene(sc, [1], cfg, destinations={1: "off"}).targets[1]
    assert [c for c in tp.sequence if c in ("left", "right")] == ["right", "right"]
    assert tp.hypotheses[0].trajectory.lane[-1] == 0
    assert [c for c in predict_scene(sc, [1], cfg).targets[1].sequence if c in ("left", "right")] == []
    far = predict_scene(_exit_scene(200.0), [1], cfg, destinations={1: "off"}).targets[1]
    assert "right" not in far.sequence
    # the online predictor keeps the whole distribution; its most probable entry is the sequence
    pred = LevelKPredictor(cfg)
    out = pred.predict(sc, [1], destinations={1: "off"}).targets[1]
    codes, probs = pred.last_sequences[1]
    assert probs[0] == probs.max() and probs.sum() == pytest.approx(1.0)
    assert tuple(MANEUVER_LABELS[c] for c in codes[0]) == out.sequence


def test_levelk_tokens_are_the_labels_of_its_own_rollouts():
    """The predictor's tokens of a rollout are what sequence_tokens reads from the same trajectory
    taken as a recorded track (lateral tokens exactly; longitudinal ones away from the threshold)."""
    from prediction.levelk import solve_levels

    sol = solve_levels(_exit_scene(95.0), _double_config(), destinations={1: "off"})
    i = sol.row(1)
    cands = np.arange(sol.first[i], sol.first[i + 1])
    tokens = sol.candidate_tokens(cands)
    checked = 0
    for lev in range(tokens.shape[0]):
        for k, c in enumerate(cands):
            tr = sol.trajectory(lev, c)
            t = np.round(tr.t - tr.t[0], 6)
            ref = sequence_tokens(t, tr.x, tr.lane, 5, SequenceConfig(min_hold_s=0.0))[0]
            got = tokens[lev, k]
            lat = np.isin(ref, (L, R)) | np.isin(got, (L, R))
            np.testing.assert_array_equal(got[lat], ref[lat])
            v = tr.v
            dv = v[20::20] - v[:-1:20]
            clear = ~lat & (np.abs(np.abs(dv) - 1.0 / 3.0) > 0.05)
            np.testing.assert_array_equal(got[clear], ref[clear])
            checked += 1
    assert checked >= 20
