"""Causal features, labels on hand-made tracks, per-vehicle packaging."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from support.data_synth import DT, ROAD, make_track, make_trackset

from prediction.data.dataset import build_samples
from prediction.data.features import (
    FEATURE_NAMES,
    NEIGHBOURHOOD_LENGTH,
    NEIGHBOURHOOD_WIDTH,
    FeatureConfig,
    causal_savgol,
    latest_motion_features,
    motion_features,
    neighbourhood,
    track_features,
)
from prediction.data.labels import LabelConfig, label_samples, lane_change_events
from prediction.data.packaging import ego_samples, package, read_ego_sample
from prediction.data.tracks import Track, TrackSet
from prediction.guards import DataFormatError
from vehicle_models.maneuvers import Maneuver

CFG = FeatureConfig()
F = {name: i for i, name in enumerate(FEATURE_NAMES)}


# --- causal filter --------------------------------------------------------------------------------
@given(i=st.integers(min_value=0, max_value=79), seed=st.integers(0, 1000))
def test_causal_filter_uses_no_future_sample(i, seed):
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.normal(10.0, 1.0, 80)) * DT
    y = rng.normal(0.0, 0.3, 80) + 5.0
    lane = np.ones(80, dtype=int)
    t = np.arange(80) * DT
    f1, v1 = motion_features(t, x, y, lane, ROAD, CFG)
    x2, y2, lane2 = x.copy(), y.copy(), lane.copy()
    x2[i + 1 :] += rng.normal(0, 50.0, 79 - i)  # change every later sample wildly
    y2[i + 1 :] += 3.0
    lane2[i + 1 :] = 2
    f2, v2 = motion_features(t, x2, y2, lane2, ROAD, CFG)
    np.testing.assert_array_equal(f1[: i + 1], f2[: i + 1])
    np.testing.assert_array_equal(v1[: i + 1], v2[: i + 1])


def test_causal_savgol_is_exact_on_a_parabola():
    t = np.arange(60) * DT
    x = 3.0 + 12.0 * t + 0.4 * t**2  # m; v = 12 + 0.8 t m/s; a = 0.8 m/s²
    v = causal_savgol(x, CFG, 1)
    a = causal_savgol(x, CFG, 2)
    ok = ~np.isnan(v)
    assert not ok[: CFG.min_samples - 1].any() and ok[CFG.min_samples - 1 :].all()
    np.testing.assert_allclose(v[ok], 12.0 + 0.8 * t[ok], atol=1e-8)  # m/s
    np.testing.assert_allclose(a[ok], 0.8, atol=1e-7)  # m/s²


def test_centred_filter_would_leak():
    """The reason for the causal filter: a centred Savitzky–Golay estimate moves when the future does."""
    from scipy.signal import savgol_filter

    x = np.linspace(0, 10, 50)
    x2 = x.copy()
    x2[30:] += 5.0
    assert savgol_filter(x, 21, 2)[25] != savgol_filter(x2, 21, 2)[25]
    assert causal_savgol(x, CFG)[25] == causal_savgol(x2, CFG)[25]


def test_lateral_features_see_a_lane_change_coming():
    tr = make_track(1, n=150, lane0=0, lane_change_at=5.0, to_lane=1)
    _, feats, valid = track_features(tr, ROAD, CFG)
    k = int(round(6.0 / DT))  # 1 s into the manoeuvre, before the crossing (at 7 s)
    assert tr.lane[k] == 0 and valid[k]
    assert feats[k, F["vy"]] > 0.2  # m/s, leftwards
    assert feats[k, F["lanes_left"]] == 2 and feats[k, F["lanes_right"]] == 0
    assert feats[20, F["t_in_lane"]] == pytest.approx(2.0)


def test_resampled_track_gives_same_features():
    """Simulated traffic logged at 0.05 s reads as the same 0.1 s features."""
    t = np.arange(401) * 0.05
    x = 10.0 * t + 0.1 * t**2
    y = 5.0 + 0.2 * np.sin(t)
    lane = np.ones(t.size, dtype=int)
    fine = Track(1, t, x, y, np.gradient(x, t), np.zeros_like(t), lane)
    coarse = Track(1, t[::2], x[::2], y[::2], fine.v[::2], fine.a[::2], lane[::2])
    t_f, f_f, v_f = track_features(fine, ROAD, CFG)
    t_c, f_c, v_c = track_features(coarse, ROAD, CFG)
    np.testing.assert_allclose(t_f, t_c, atol=1e-9)
    np.testing.assert_array_equal(v_f, v_c)
    np.testing.assert_allclose(f_f[v_f], f_c[v_c], atol=1e-9)


def test_neighbourhood_window_is_150_by_30_ft():
    assert NEIGHBOURHOOD_LENGTH == pytest.approx(45.72) and NEIGHBOURHOOD_WIDTH == pytest.approx(9.144)
    ts = TrackSet(
        ROAD,
        (
            make_track(1, n=5, x0=100.0, lane0=1),
            make_track(2, n=5, x0=122.0, lane0=2),  # 22 m ahead, next lane: inside
            make_track(3, n=5, x0=124.0, lane0=1),  # 24 m ahead: outside
            make_track(4, n=5, x0=90.0, lane0=0),  # behind, other side: inside
        ),
        DT,
    )
    assert set(neighbourhood(ts.scene_at(0.0), 1).ids) == {1, 2, 4}


# --- labels ----------------------------------------------------------------------------------------
def _lane_track(lanes, dt=DT):
    lanes = np.asarray(lanes)
    t = np.arange(lanes.size) * dt
    return t, 10.0 * t, lanes


def test_lane_change_label_within_horizon():
    t, x, lane = _lane_track([1] * 50 + [2] * 50)
    lab = label_samples(t, x, lane, LabelConfig(horizon_s=3.0))
    assert lab.code[20] == Maneuver.LEFT  # crossing (t = 5.0 s) exactly 3.0 s ahead: in (t, t + 3]
    assert lab.code[21] == Maneuver.LEFT and lab.code[49] == Maneuver.LEFT
    assert lab.code[19] == Maneuver.KEEP  # 3.1 s ahead
    assert lab.code[50] == Maneuver.KEEP  # already in the new lane
    assert lab.time_to_crossing[45] == pytest.approx(0.5)
    right = label_samples(*_lane_track([2] * 50 + [1] * 50), LabelConfig(horizon_s=1.0))
    assert right.code[45] == Maneuver.RIGHT and right.code[39] == Maneuver.KEEP


def test_flicker_is_filtered_and_hold_required():
    # 0.5 s in lane 2 and back: flicker, no lane change
    t, x, lane = _lane_track([1] * 40 + [2] * 5 + [1] * 60)
    assert lane_change_events(t, lane) == []
    lab = label_samples(t, x, lane, LabelConfig())
    assert not np.any(lab.code >= 3)
    # a flicker before the real change: the crossing is the start of the held run
    t, x, lane = _lane_track([1] * 40 + [2] * 3 + [1] * 3 + [2] * 60)
    ev = lane_change_events(t, lane)
    assert len(ev) == 1 and ev[0].time == pytest.approx(4.6) and ev[0].label == "left"
    # the track ends 0.5 s after the crossing: hold not confirmed → those samples have no label
    t, x, lane = _lane_track([1] * 60 + [2] * 5)
    lab = label_samples(t, x, lane, LabelConfig(horizon_s=1.0))
    assert np.all(lab.code[51:60] == -1)


def test_speed_change_labels_and_threshold():
    tr = make_track(1, n=150, v0=10.0, accel=1.0, accel_from=5.0)  # +3 m/s over 3 s once accelerating
    lab = label_samples(tr.t, tr.x, tr.lane, LabelConfig(horizon_s=3.0))
    assert lab.code[10] == Maneuver.KEEP  # 1 s: constant speed through 4 s
    assert lab.code[60] == Maneuver.ACCELERATE
    assert lab.delta_v[60] == pytest.approx(3.0, abs=0.1)  # m/s
    assert np.all(lab.code[-29:] == -1)  # horizon beyond the end
    strict = label_samples(tr.t, tr.x, tr.lane, LabelConfig(horizon_s=3.0, speed_threshold=3.5))
    assert strict.code[60] == Maneuver.KEEP
    dec = make_track(2, n=150, v0=15.0, accel=-1.0, accel_from=2.0)
    assert label_samples(dec.t, dec.x, dec.lane, LabelConfig(horizon_s=2.0)).code[40] == Maneuver.DECELERATE
    with pytest.raises(ValueError, match="horizon_s"):
        LabelConfig(horizon_s=3600.0)


def test_samples_split_by_time_and_weights():
    ts = make_trackset(seed=3)
    s = build_samples([ts], stride_s=0.5)
    assert len(s) > 100
    assert np.all(np.isin(np.unique(s.y), range(5)))
    early = build_samples([ts], stride_s=0.5, time_range=(0.0, 23.0))
    assert set(np.unique(early.vehicle_id)) <= {tr.vehicle_id for tr in ts.tracks if tr.end <= 23.0}
    dense = build_samples([ts], stride_s=0.5, dense_lane_changes=True)
    assert (dense.y >= 3).sum() > (s.y >= 3).sum()
    assert dense.weight[dense.y >= 3].sum() == pytest.approx((s.y >= 3).sum(), rel=0.3)


# --- packaging --------------------------------------------------------------------------------------
def test_package_round_trip_is_lossless(tmp_path):
    ts = make_trackset(seed=2, n_vehicles=6)
    lonely = make_track(999, n=40, x0=5000.0, t0=0.0)  # nobody near: explicit empty neighbour sets
    ts = TrackSet(ts.road, (*ts.tracks, lonely), ts.dt, ts.source, ts.provenance, ts.notes)
    index = package([ts], tmp_path)
    assert index["sets"][0]["n_vehicles"] == 7
    written = {s.track.vehicle_id: s for s in ego_samples(ts)}
    for rel in index["sets"][0]["files"]:
        back = read_ego_sample(tmp_path / rel)
        assert back.equals(written[back.track.vehicle_id])
        assert back.track.equals(ts.track(back.track.vehicle_id))
    doc = json.loads((tmp_path / "synthetic" / "vehicle_999.json").read_text())
    assert doc["neighbours"] == [[]] * 40
    assert read_ego_sample(tmp_path / "synthetic" / "vehicle_999.json").neighbours == ((),) * 40
    twice = package([ts, ts], tmp_path / "twice")  # same source twice: separate folders
    assert [s["files"][0].split("/")[0] for s in twice["sets"]] == ["synthetic", "synthetic_2"]
    # neighbours agree with the scene window
    some = written[ts.tracks[0].vehicle_id]
    k = len(some.track) // 2
    scene = ts.scene_at(float(some.track.t[k]))
    assert {n["id"] for n in some.neighbours[k]} == set(neighbourhood(scene, some.track.vehicle_id).ids) - {
        some.track.vehicle_id
    }


def test_bad_sample_files(tmp_path):
    (tmp_path / "a.json").write_text("{not json")
    with pytest.raises(DataFormatError, match="not valid JSON"):
        read_ego_sample(tmp_path / "a.json")
    (tmp_path / "b.json").write_text(json.dumps({"schema": "other"}))
    with pytest.raises(DataFormatError, match="not a levelk-acc-ego-sample file"):
        read_ego_sample(tmp_path / "b.json")
    ts = make_trackset(seed=4, n_vehicles=2)
    index = package([ts], tmp_path / "p")
    path = tmp_path / "p" / index["sets"][0]["files"][0]
    doc = json.loads(path.read_text())
    doc["neighbours"] = doc["neighbours"][:-1]
    path.write_text(json.dumps(doc))
    with pytest.raises(DataFormatError, match="one entry per sample"):
        read_ego_sample(path)


@given(
    n=st.integers(1, 50),
    seed=st.integers(0, 10_000),
    cfg=st.sampled_from(
        [FeatureConfig(), FeatureConfig(window_s=1.0, polyorder=3, min_history_s=0.5), FeatureConfig(dt=0.05)]
    ),
)
def test_latest_row_alone_equals_the_last_row(n, seed, cfg):
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.uniform(0.0, 3.0, n))
    y = 1.85 + np.cumsum(rng.normal(0.0, 0.3, n))
    lane = np.clip(np.floor(y / ROAD.lane_width), 0, ROAD.n_lanes - 1).astype(int)
    feats, valid = motion_features(np.arange(n) * cfg.dt, x, y, lane, ROAD, cfg)
    row = latest_motion_features(x, y, lane, ROAD, cfg)
    assert (row is not None) == bool(valid[-1])
    if row is not None:
        np.testing.assert_array_equal(row, feats[-1])  # the same arithmetic, bit for bit
