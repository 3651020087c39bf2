"""NGSIM and CommonRoad loaders: round trips, unit conversion, assumptions, one test per error path."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from support.data_synth import ROAD, make_track, make_trackset

from prediction.data.commonroad import load_commonroad_xml
from prediction.data.ngsim import NgsimOptions, load_ngsim_csv, load_ngsim_csv_all, write_ngsim_csv
from prediction.data.tracks import Track, TrackSet
from prediction.guards import DataFormatError, check_xml_safe, inside
from vehicle_models import units

COIFMAN = "ngsim_i80_coifman/trajectories.csv"


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


# --- synthetic NGSIM-format data ----------------------------------------------------------------
def test_full_column_round_trip(tmp_path):
    ts = make_trackset(seed=1)
    path = write_ngsim_csv(ts, tmp_path / "full.csv")
    back = load_ngsim_csv(path)
    assert back.road.n_lanes == ts.road.n_lanes
    assert back.ids == ts.ids
    for a, b in zip(ts.tracks, back.tracks, strict=True):
        np.testing.assert_allclose(b.t, a.t, atol=1e-9)
        np.testing.assert_allclose(b.x, a.x, atol=1e-9)  # m
        np.testing.assert_allclose(b.y, a.y, atol=1e-9)  # m
        np.testing.assert_allclose(b.v, a.v, atol=1e-9)  # m/s
        np.testing.assert_array_equal(b.lane, a.lane)
        assert b.length == pytest.approx(a.length, abs=1e-9)
    # full columns: nothing had to be assumed
    assert not any("assumed" in n or "Local_X" in n for n in back.notes)


def test_fast_and_checking_readers_agree(tmp_path, monkeypatch):
    import prediction.data.ngsim as ngsim

    path = write_ngsim_csv(make_trackset(seed=5), tmp_path / "f.csv")
    fast = load_ngsim_csv(path)
    monkeypatch.setattr(ngsim, "_fast_table", lambda p, o: None)
    assert load_ngsim_csv(path).equals(fast)


def test_feet_are_converted_once(tmp_path):
    text = (
        "Vehicle_ID,Frame_ID,Local_Y,Lane_ID,v_Vel,v_Length\n1,1,100.0,1,50.0,15.0\n1,2,105.0,1,50.0,15.0\n"
    )
    ts = load_ngsim_csv(_write(tmp_path / "ft.csv", text))
    tr = ts.track(1)
    assert tr.x[0] == pytest.approx(100.0 * units.FOOT)  # 30.48 m
    assert tr.v[0] == pytest.approx(50.0 * units.FOOT)  # 15.24 m/s
    assert tr.length == pytest.approx(15.0 * units.FOOT)
    assert tr.t[1] - tr.t[0] == pytest.approx(0.1)
    metric = load_ngsim_csv(_write(tmp_path / "m.csv", text), NgsimOptions(units="m"))
    assert metric.track(1).x[0] == pytest.approx(100.0)


def test_minimal_subset_fills_documented_assumptions(tmp_path):
    rows = ["Vehicle_ID,Frame_ID,Local_Y,Lane_ID"]
    for f in range(1, 31):
        rows.append(f"7,{f},{100 + 3.0 * f},2")
        rows.append(f"8,{f},{150 + 3.0 * f},1")
    ts = load_ngsim_csv(_write(tmp_path / "min.csv", "\n".join(rows) + "\n"))
    tr = ts.track(7)
    assert ts.road.n_lanes == 2
    assert tr.lane[0] == 0  # NGSIM 2 of 2 = rightmost = internal 0
    assert ts.track(8).lane[0] == 1
    np.testing.assert_allclose(tr.y, ts.road.lane_center(0))  # lane centre assumed
    assert tr.length == 4.5 and tr.width == 1.8
    np.testing.assert_allclose(tr.v[1:], 3.0 * units.FOOT / 0.1)  # backward differences, m/s
    joined = " ".join(ts.notes)
    for word in ("Local_X", "v_Length", "v_Width", "v_Vel", "v_Acc"):
        assert word in joined


def test_lane_nine_is_dropped_and_reported(tmp_path):
    rows = ["Vehicle_ID,Frame_ID,Local_Y,Lane_ID"]
    rows += [f"1,{f},{10 + f},6" for f in range(1, 11)]
    rows += [f"2,{f},{20 + f},9" for f in range(1, 11)]
    ts = load_ngsim_csv(_write(tmp_path / "l9.csv", "\n".join(rows) + "\n"))
    assert ts.ids == (1,)
    assert ts.road.n_lanes == 6
    assert any("lane label(s) 9" in n for n in ts.notes)


def test_gaps_are_interpolated_or_split(tmp_path):
    frames = [*range(1, 11), *range(13, 21), *range(60, 70)]  # 0.2 s gap (fill) and 4 s gap (split)
    rows = ["Vehicle_ID,Frame_ID,Local_Y,Lane_ID"] + [f"5,{f},{2.0 * f},1" for f in frames]
    ts = load_ngsim_csv(_write(tmp_path / "gap.csv", "\n".join(rows) + "\n"))
    assert len(ts) == 2
    first = ts.track(5)
    assert len(first) == 20  # frames 1–20 with 11, 12 filled
    np.testing.assert_allclose(first.x[10], 2.0 * 11 * units.FOOT)
    assert any("interpolation" in n for n in ts.notes) and any("split" in n for n in ts.notes)


def test_several_locations_split(tmp_path):
    text = (
        "Vehicle_ID,Frame_ID,Local_Y,Lane_ID,Location\n"
        "1,1,1,1,us-101\n1,2,2,1,us-101\n1,1,5,2,i-80\n1,2,6,2,i-80\n"
    )
    path = _write(tmp_path / "loc.csv", text)
    sets = load_ngsim_csv_all(path)
    assert sorted(s.provenance["location"] for s in sets) == ["i-80", "us-101"]
    with pytest.raises(DataFormatError, match="several locations"):
        load_ngsim_csv(path)
    assert load_ngsim_csv(path, NgsimOptions(location="i-80")).road.n_lanes == 2


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("Vehicle_ID,Frame_ID,Local_Y\n1,1,2\n", r"line 1: missing required column\(s\) Lane_ID"),
        (
            "Vehicle_ID,Frame_ID,Local_Y,Lane_ID\n1,1,abc,1\n",
            r"line 2: column local_y: 'abc' is not a number",
        ),
        ("Vehicle_ID,Frame_ID,Local_Y,Lane_ID\n1,1,2,1\n1,2,nan,1\n", r"line 3: .*not a finite number"),
        ("Vehicle_ID,Frame_ID,Local_Y,Lane_ID\n1,1,2,1\n1,2,3\n", r"line 3: 3 fields, the header has 4"),
        (
            "Vehicle_ID,Frame_ID,Local_Y,Lane_ID\n1,2,2,1\n1,1,3,1\n",
            r"line 3: frame 1 of vehicle 1 comes after",
        ),
        ("Vehicle_ID,Frame_ID,Local_Y,Lane_ID\n1,1,2,1\n1,1,3,1\n", r"line 3: .*conflicting duplicate"),
        (
            "Vehicle_ID,Frame_ID,Local_Y,Lane_ID\n1,1.5,2,1\n",
            r"line 2: column Frame_ID: 1.5 is not an integer",
        ),
        ("Vehicle_ID,Frame_ID,Local_Y,Lane_ID\n", r"no data rows"),
        ("", r"line 1: empty file"),
        (
            "Vehicle_ID,Frame_ID,Local_Y,Lane_ID,v_Length\n1,1,2,1,-3\n",
            r"line 2: column v_Length: -3.0 is not",
        ),
    ],
)
def test_malformed_ngsim_names_file_line_and_problem(tmp_path, text, match):
    path = _write(tmp_path / "bad.csv", text)
    with pytest.raises(DataFormatError, match=match) as err:
        load_ngsim_csv(path)
    assert str(path) in str(err.value)


def test_absurd_vehicle_count_refused(tmp_path, monkeypatch):
    import prediction.data.ngsim as ngsim

    monkeypatch.setattr(ngsim, "MAX_VEHICLES_PER_SCENE", 2)
    text = "Vehicle_ID,Frame_ID,Local_Y,Lane_ID\n1,1,2,1\n2,1,30,1\n3,1,60,1\n"
    with pytest.raises(DataFormatError, match="3 vehicles in one frame, above the limit of 2"):
        load_ngsim_csv(_write(tmp_path / "many.csv", text))


def test_identical_duplicates_dropped(tmp_path):
    text = "Vehicle_ID,Frame_ID,Local_Y,Lane_ID\n1,1,2,1\n1,1,2,1\n1,2,3,1\n"
    ts = load_ngsim_csv(_write(tmp_path / "dup.csv", text))
    assert len(ts.track(1)) == 2 and any("duplicate" in n for n in ts.notes)


def test_unknown_units_and_size_limit(tmp_path):
    with pytest.raises(ValueError, match="unknown units 'furlong'"):
        NgsimOptions(units="furlong")
    path = _write(tmp_path / "big.csv", "Vehicle_ID,Frame_ID,Local_Y,Lane_ID\n" + "1,1,2,1\n" * 100)
    with pytest.raises(DataFormatError, match="larger than the 100-byte input limit"):
        load_ngsim_csv(path, NgsimOptions(max_bytes=100))
    with pytest.raises(DataFormatError, match="cannot read"):
        load_ngsim_csv(tmp_path / "absent.csv")


def test_trackset_validation_and_scene():
    tr = make_track(1, n=30)
    with pytest.raises(ValueError, match="duplicate vehicle id 1"):
        TrackSet(ROAD, (tr, tr), 0.1)
    with pytest.raises(ValueError, match="step of"):
        TrackSet(ROAD, (tr,), 0.2)
    with pytest.raises(ValueError, match="lane 5"):
        TrackSet(ROAD, (Track(2, [0.0], [0.0], [1.0], [1.0], [0.0], [5]),), 0.1)
    with pytest.raises(ValueError, match="strictly increasing"):
        Track(3, [0.0, 0.0], [0, 1], [0, 0], [1, 1], [0, 0], [0, 0])
    ts = TrackSet(ROAD, (tr, make_track(2, n=10, t0=1.0, x0=50.0)), 0.1)
    scene = ts.scene_at(1.5)
    assert set(scene.ids) == {1, 2}
    assert ts.scene_at(0.5).ids == (1,)
    assert scene.vehicle(1).x == pytest.approx(tr.x[15])


# --- real NGSIM slice -----------------------------------------------------------------------------
@pytest.mark.data
def test_coifman_slice_round_trip(shared_data, tmp_path):
    src = shared_data / COIFMAN
    with src.open() as fh:
        head = list(itertools.islice(fh, 3001))
    path = _write(tmp_path / "slice.csv", "".join(head))
    ts = load_ngsim_csv(path)
    assert 6 == ts.road.n_lanes
    assert sum(len(t) for t in ts) == 3000 - sum(1 for line in head[1:] if line.rstrip().split(",")[5] == "9")
    first = head[1].split(",")
    tr = ts.track(int(first[0]))
    assert tr.x[0] == pytest.approx(float(first[2]) * units.FOOT)
    assert tr.v[0] == pytest.approx(float(first[3]) * units.FOOT)
    back = load_ngsim_csv(write_ngsim_csv(ts, tmp_path / "again.csv"))
    for a, b in zip(ts.tracks, back.tracks, strict=True):
        np.testing.assert_allclose(b.x, a.x, atol=1e-9)
        np.testing.assert_array_equal(b.lane, a.lane)


# --- CommonRoad -----------------------------------------------------------------------------------
@pytest.mark.data
def test_commonroad_highway_scene(shared_data):
    ts = load_commonroad_xml(shared_data / "commonroad_us101" / "USA_US101-1_1_T-1.xml")
    assert ts.dt == pytest.approx(0.1)
    assert ts.road.n_lanes >= 5 and 3.0 < ts.road.lane_width < 4.0
    for tr in ts.tracks:
        assert np.all(np.diff(tr.x) > 0)  # everyone drives along +x
        # lateral position agrees with the lanelet lane within the lane width
        off = tr.y - ts.road.lane_center(tr.lane)
        assert np.all(np.abs(off) < ts.road.lane_width)
        assert np.all(np.abs(np.diff(tr.x) / ts.dt - tr.v[1:]) < 3.0)  # m/s: speed consistent with motion


def _commonroad_text(shared_data) -> str:
    return (shared_data / "commonroad_us101" / "USA_US101-1_1_T-1.xml").read_text()


@pytest.mark.data
def test_commonroad_malformed_elements(shared_data, tmp_path):
    text = _commonroad_text(shared_data)
    bad = text.replace("<x>8.746</x>", "<x>abc</x>", 1)
    with pytest.raises(DataFormatError, match="not a readable CommonRoad scenario") as err:
        load_commonroad_xml(_write(tmp_path / "bad.xml", bad))
    assert "bad.xml" in str(err.value)
    # a trajectory state without a velocity: the reader's message, with the file, is passed on
    start = text.index("<trajectory>", text.index('<obstacle id="484">'))
    v0, v1 = text.index("<velocity>", start), text.index("</velocity>", start) + len("</velocity>")
    with pytest.raises(DataFormatError, match=r"not a readable CommonRoad scenario: .*state"):
        load_commonroad_xml(_write(tmp_path / "novel.xml", text[:v0] + text[v1:]))
    with pytest.raises(DataFormatError, match="not well-formed XML"):
        load_commonroad_xml(_write(tmp_path / "cut.xml", text[: len(text) // 2]))
    with pytest.raises(DataFormatError, match="not an XML document"):
        load_commonroad_xml(_write(tmp_path / "csv.xml", "a,b\n1,2\n"))


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
]>
<commonRoad timeStepSize="0.1">&lol3;</commonRoad>
"""
XXE = """<?xml version="1.0"?>
<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>
<commonRoad timeStepSize="0.1">&x;</commonRoad>
"""


@pytest.mark.parametrize("text", [BILLION_LAUGHS, XXE], ids=["billion-laughs", "external-entity"])
def test_xml_bombs_refused(tmp_path, text):
    path = _write(tmp_path / "bomb.xml", text)
    with pytest.raises(DataFormatError, match="DOCTYPE declaration is refused"):
        check_xml_safe(path)
    with pytest.raises(DataFormatError, match="refused"):
        load_commonroad_xml(path)


def test_xml_size_limit_and_output_escape(tmp_path):
    path = _write(tmp_path / "x.xml", "<commonRoad>" + " " * 2000 + "</commonRoad>")
    with pytest.raises(DataFormatError, match="input limit"):
        check_xml_safe(path, max_bytes=1000)
    with pytest.raises(ValueError, match="escapes the output folder"):
        inside(tmp_path, "../elsewhere.json")
    assert inside(tmp_path, "a/b.json") == (tmp_path / "a" / "b.json").resolve()
