"""Road map features filled by the loaders (issue 9): CommonRoad lanelet adjacency/successors, NGSIM
auxiliary and ramp lanes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.data_synth import DT, make_track

from prediction.data.commonroad import CommonRoadOptions, load_commonroad_xml
from prediction.data.ngsim import NgsimOptions, load_ngsim_csv, write_ngsim_csv
from prediction.data.packaging import package, read_ego_sample
from prediction.data.tracks import TrackSet
from vehicle_models.scene import LaneNumbering, Road


def test_commonroad_on_ramp_joins_and_aux_lane_exits(shared_data):
    cr = shared_data / "commonroad_us101"
    ramp = load_commonroad_xml(cr / "USA_US101-10_1_T-1.xml").road
    # lanelet 4 runs alone (the on-ramp) until its successor 30 gains a left neighbour
    assert ramp.n_lanes == 6 and math.isfinite(ramp.lane_start(0))
    assert all(math.isinf(ramp.lane_start(k)) for k in range(1, 6)) and not ramp.exits
    off = load_commonroad_xml(shared_data / "commonroad" / "USA_US101-3_3_T-1.xml")
    road = off.road
    # lanelet 23 (the auxiliary lane, lane 0) loses its neighbour where it becomes lanelet 22: an exit
    assert [e.name for e in road.exits] == ["lanelet 22"] and road.exits[0].lanes == (0,)
    assert road.lane_end(0) == pytest.approx(road.exits[0].position)
    assert all(math.isinf(road.lane_end(k)) for k in range(1, 6))
    assert any("map features" in n for n in off.notes)
    plain = load_commonroad_xml(cr / "USA_US101-2_1_T-1.xml").road
    assert not plain.has_features
    assert not load_commonroad_xml(
        cr / "USA_US101-10_1_T-1.xml", CommonRoadOptions(map_features=False)
    ).road.has_features


def test_featured_road_survives_packaging(shared_data, tmp_path):
    ts = load_commonroad_xml(shared_data / "commonroad" / "USA_US101-3_3_T-1.xml")
    index = package([ts], tmp_path)
    first = index["sets"][0]["files"][0]
    sample = read_ego_sample(tmp_path / first)
    assert sample.road == ts.road and sample.road.exits


def _ramp_trackset() -> TrackSet:
    """A 3-lane NGSIM-numbered road plus an on-ramp (label 4) that ends 120 m into a 300 m section:
    ramp vehicles start in it and merge left; main-lane vehicles cover the whole section."""
    road = Road(4, lane_width=3.6576, speed_limit=29.0, numbering=LaneNumbering.LEFT_IS_ONE)
    tracks = []
    for i in range(6):  # main lanes: internal 1–3, all along the section
        tracks.append(make_track(10 + i, n=260, x0=float(i * 12), v0=12.0, lane0=1 + i % 3, road=road))
    for i in range(4):  # ramp (internal 0) from x = 0, merging at about 60–110 m
        tracks.append(make_track(30 + i, n=200, x0=float(i * 8), v0=11.0, lane0=0, lane_change_at=3.0 + i,
                                 to_lane=1, lc_duration=3.0, road=road))  # fmt: skip
    return TrackSet(road, tuple(tracks), DT, "synthetic ramp")


def test_ngsim_ramp_lane_extent_from_the_data(tmp_path):
    path = write_ngsim_csv(_ramp_trackset(), tmp_path / "ramp.csv")
    ts = load_ngsim_csv(path)
    road = ts.road
    assert road.n_lanes == 4
    # the ramp (label 4 = internal 0) ends where its vehicles were last seen in it, well inside the section
    end = road.lane_end(0)
    x_in_ramp = np.concatenate([tr.x[tr.lane == 0] for tr in ts.tracks])
    assert math.isfinite(end) and end == pytest.approx(np.percentile(x_in_ramp, 99), abs=1e-6)
    assert end < max(tr.x.max() for tr in ts.tracks) - 10.0
    assert all(math.isinf(road.lane_end(k)) for k in range(1, 4))
    assert any("lane 4 ends" in n for n in ts.notes)
    assert not load_ngsim_csv(path, NgsimOptions(lane_extents=False)).road.has_features


def test_ngsim_coifman_main_lanes_have_no_features(shared_data):
    ts = load_ngsim_csv(shared_data / "ngsim_i80_coifman" / "trajectories.csv")
    assert ts.road.n_lanes == 6 and not ts.road.has_features  # lanes 1–6 cover the whole section
    assert any("lane label(s) 9" in n for n in ts.notes)  # lane 9 is still dropped (see ngsim.py)


def test_ngsim_off_ramp_lane_starts_inside_and_is_an_exit(tmp_path):
    road = Road(4, lane_width=3.6576, speed_limit=29.0, numbering=LaneNumbering.LEFT_IS_ONE)
    tracks = [
        make_track(10 + i, n=260, x0=float(i * 12), v0=12.0, lane0=1 + i % 3, road=road) for i in range(6)
    ]
    # exiting vehicles: from lane 1 into the off-ramp (internal 0) at 8–11 s, their tracks end in it
    for i in range(4):
        tracks.append(make_track(30 + i, n=180, x0=float(i * 8), v0=12.0, lane0=1, lane_change_at=8.0 + i,
                                 to_lane=0, lc_duration=3.0, road=road))  # fmt: skip
    path = write_ngsim_csv(TrackSet(road, tuple(tracks), DT, "synthetic off-ramp"), tmp_path / "off.csv")
    got = load_ngsim_csv(path).road
    assert math.isfinite(got.lane_start(0)) and got.lane_start(0) > 50.0
    assert [e.name for e in got.exits] == ["lane 4 exit"] and got.exits[0].lanes == (0,)
    assert math.isinf(got.lane_end(0))  # it runs to the section's end, where it leaves the road
