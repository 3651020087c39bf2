"""Scene files, ``levelk-acc predict`` and ``levelk-acc bench predict``."""

import json
from pathlib import Path

import pytest

from prediction.data.scene_io import (
    MAX_VEHICLES,
    SceneFileError,
    load_scene,
    prediction_to_mapping,
    save_scene,
    scene_from_mapping,
    scene_to_mapping,
)
from scenarios.cli import main
from vehicle_models.scene import Exit, Road, Scene, VehicleState

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def doc(**overrides):
    d = {
        "road": {"n_lanes": 2, "lane_width": 3.7, "speed_limit": 25.0},
        "ego_id": 0,
        "vehicles": [
            {"id": 0, "x": 0.0, "lane": 0, "v": 22.0, "length": 16.5, "width": 2.55},
            {"id": 1, "x": 30.0, "lane": 1, "v": 20.0},
        ],
    }
    d.update(overrides)
    return d


def test_round_trip(tmp_path):
    sc = Scene(
        3.5,
        Road(3, lane_width=3.5, speed_limit=27.0),
        (
            VehicleState(0, 0.0, 1.75, 0, 22.0, length=16.5, width=2.55),
            VehicleState(4, 30.0, 5.0, 1, 20.0, vy=0.3),
        ),
        ego_id=0,
    )
    path = tmp_path / "s.json"
    save_scene(path, sc, targets=[4])
    back = load_scene(path)
    assert back.scene == sc and back.targets == (4,)
    assert scene_from_mapping(scene_to_mapping(sc)).scene == sc


def test_lane_or_y_and_external_numbering():
    d = doc(road={"n_lanes": 3, "numbering": "left_is_one"})
    d["vehicles"] = [{"id": 0, "x": 0.0, "lane": 1, "v": 20.0}, {"id": 1, "x": 20.0, "y": 1.0, "v": 20.0}]
    d["ego_id"] = None
    sc = scene_from_mapping(d).scene
    assert sc.vehicle(0).lane == 2 and sc.vehicle(0).y == pytest.approx(2.5 * 3.7)  # NGSIM's 1 = leftmost
    assert sc.vehicle(1).lane == 0 and sc.ego_id is None


def _car(i):
    return {"id": i, "x": 10.0 * i, "lane": 0, "v": 1.0}


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d["vehicles"][1].update(v=-1.0), r"vehicles\[1\]\.v: must be ≥ 0"),
        (lambda d: d["vehicles"][1].update(speed=3.0), r"vehicles\[1\]: unknown key.*'speed'"),
        (lambda d: d["vehicles"][1].update(id=0), r"vehicles\[1\]\.id: duplicate"),
        (lambda d: d["vehicles"][1].update(lane=5), r"vehicles\[1\]\.lane"),
        (lambda d: d["vehicles"][1].update(x="far"), r"vehicles\[1\]\.x: must be a number"),
        (lambda d: d["vehicles"][1].pop("lane"), r"vehicles\[1\]: needs 'lane' or 'y'"),
        (lambda d: d["vehicles"][1].update(y=20.0), r"vehicles\[1\]\.y: .* not in lane"),
        (lambda d: d["vehicles"][1].update(length=0.0), r"vehicles\[1\]\.length: must be positive"),
        (lambda d: d.update(ego_id=7), r"ego_id: vehicle 7"),
        (lambda d: d.update(targets=[9]), r"targets\[0\]: vehicle 9"),
        (lambda d: d.update(road={"lane_width": 3.7}), r"road\.n_lanes: is required"),
        (lambda d: d.update(road={"n_lanes": 2, "numbering": "sideways"}), r"road\.numbering"),
        (lambda d: d.update(format="other"), r"format"),
        (lambda d: d.update(extra=1), r"top level: unknown key"),
        (lambda d: d.update(vehicles={}), r"vehicles: is required and must be an array"),
        (lambda d: d.update(vehicles=[_car(i) for i in range(MAX_VEHICLES + 1)]), r"at most"),
    ],
)  # fmt: skip
def test_invalid_documents_name_the_field(change, match):
    d = doc()
    change(d)
    with pytest.raises(SceneFileError, match=match):
        scene_from_mapping(d, "bad.json")


def test_file_errors_name_the_file(tmp_path):
    nan = tmp_path / "nan.json"
    nan.write_text('{"road": {"n_lanes": 2}, "vehicles": [{"id": 0, "x": NaN, "lane": 0, "v": 1.0}]}')
    with pytest.raises(SceneFileError, match=r"nan\.json: not valid JSON.*NaN"):
        load_scene(nan)
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    with pytest.raises(SceneFileError, match=r"broken\.json: not valid JSON"):
        load_scene(broken)
    with pytest.raises(SceneFileError, match="cannot read"):
        load_scene(tmp_path / "missing.json")
    big = tmp_path / "big.json"
    big.write_text(" " * 2000)
    with pytest.raises(SceneFileError, match="larger than"):
        load_scene(big, max_bytes=1000)


def test_predict_command_prints_the_prediction(capsys):
    assert main(["predict", str(EXAMPLES / "scene_cut_in.json"), "--every", "20"]) == 0
    out = json.loads(capsys.readouterr().out)
    ids = [t["id"] for t in out["targets"]]
    assert ids == [1, 2]
    cut_in = out["targets"][1]
    assert cut_in["most_likely"] == "right"
    assert sum(cut_in["maneuver_probabilities"].values()) == pytest.approx(1.0, abs=1e-3)
    hyp = cut_in["hypotheses"][0]
    assert hyp["maneuver"] == "right" and 0.0 < hyp["enters_ego_lane_at"] < 3.0
    assert hyp["trajectory"]["t"] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]


def test_predict_command_sequence_updates_beliefs(tmp_path, capsys):
    first = load_scene(EXAMPLES / "scene_two_car.json").scene
    paths = []
    for k in range(3):  # everybody at constant speed, one scene a second
        sc = first.replace_vehicles([v.with_(x=v.x + v.v * k) for v in first.vehicles], time=float(k))
        paths.append(tmp_path / f"s{k}.json")
        save_scene(paths[-1], sc, targets=[1, 2])
    assert main(["predict", *map(str, paths), "--all", "--no-trajectories"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out) == 3 and "trajectory" not in out[0]["targets"][0]["hypotheses"][0]
    uniform = {"0": 0.3333, "1": 0.3333, "2": 0.3333}
    assert out[0]["targets"][0]["belief"] == uniform
    # one predictor across the files: the beliefs move. (Not yet at 1 s: with the observed desired
    # speed all three levels of both targets take the same first decision, so the first comparison
    # cannot tell them apart and is skipped; they differ from the second decision interval on.)
    assert out[2]["targets"][0]["belief"] != uniform


def test_predict_command_user_errors(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc(vehicles=[{"id": 0, "x": 0.0, "lane": 0, "v": -3.0}], ego_id=None)))
    assert main(["predict", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.json" in err and "vehicles[0].v" in err
    assert main(["predict", str(EXAMPLES / "scene_cut_in.json"), "--targets", "1,x"]) == 2
    assert "--targets" in capsys.readouterr().err
    assert main(["predict", str(EXAMPLES / "scene_cut_in.json"), "--targets", "77"]) == 2
    assert "vehicle 77" in capsys.readouterr().err


def test_prediction_to_mapping_validates_every():
    with pytest.raises(ValueError, match="every"):
        prediction_to_mapping(None, every=0)  # type: ignore[arg-type]


def test_bench_predict_quick(capsys):
    assert main(["bench", "predict", "--cycles", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["vehicles"] for r in out["results"]] == [2, 4, 8, 16]
    for row in out["results"]:
        assert row["cycles"] == 5 and row["p50_ms"] > 0 and row["p99_ms"] >= row["p50_ms"]
        assert row["belief_updates_per_cycle"] > 0
    assert out["results"][2]["candidates"] > out["results"][1]["candidates"]


def test_road_features_round_trip(tmp_path):
    """Lanes that start/end, per-lane limits and exits survive a scene file (labels in the road's
    numbering; no infinity in the JSON), and a vehicle's exit is kept as its destination."""
    inf = float("inf")
    road = Road(
        3,
        speed_limit=27.0,
        numbering="left_is_one",
        lane_starts=(100.0, -inf, -inf),
        lane_ends=(400.0, inf, inf),
        lane_speed_limits=(20.0, 27.0, 27.0),
        exits=(Exit("airport", 900.0, (0,)),),
    )
    sc = Scene(0.0, road, (VehicleState(1, 50.0, 1.85, 0, 18.0),))
    path = tmp_path / "merge.json"
    save_scene(path, sc, destinations={1: "airport"})
    text = path.read_text()
    assert "Infinity" not in text
    data = json.loads(text)
    assert data["road"]["lanes"] == [
        {"lane": 3, "start": 100.0, "end": 400.0, "speed_limit": 20.0},
        {"lane": 2, "speed_limit": 27.0},
        {"lane": 1, "speed_limit": 27.0},
    ]
    assert data["road"]["exits"] == [{"name": "airport", "position": 900.0, "lanes": [3]}]
    back = load_scene(path)
    assert back.scene.road == road
    assert dict(back.destinations) == {1: "airport"}
    assert scene_from_mapping(doc()).scene.road == Road(2, lane_width=3.7, speed_limit=25.0)


@pytest.mark.parametrize(
    ("road_extra", "vehicle_extra", "match"),
    [
        ({"lanes": [{"lane": 5, "end": 10.0}]}, {}, r"road.lanes\[0\].lane: lane label 5 does not exist"),
        ({"lanes": [{"lane": 0, "end": 10.0}, {"lane": 0, "start": 1.0}]}, {}, "listed twice"),
        ({"lanes": [{"lane": 0, "stop": 10.0}]}, {}, r"road.lanes\[0\]: unknown key\(s\) 'stop'"),
        ({"lanes": [{"lane": 0, "start": 50.0, "end": 10.0}]}, {}, "lane 0 starts at 50.0 m, not before"),
        ({"exits": [{"name": "a", "position": 1.0}]}, {}, r"road.exits\[0\].lanes: is required"),
        ({"exits": [{"name": "a", "position": 1.0, "lanes": [7]}]}, {}, r"exits\[0\].lanes\[0\]"),
        ({}, {"exit": "nowhere"}, r"vehicles\[1\].exit: must name one of the road's exits \(none\)"),
    ],
)
def test_invalid_road_features_name_the_field(road_extra, vehicle_extra, match):
    d = doc()
    d["road"].update(road_extra)
    d["vehicles"][1].update(vehicle_extra)
    with pytest.raises(SceneFileError, match=match):
        scene_from_mapping(d, "bad.json")
