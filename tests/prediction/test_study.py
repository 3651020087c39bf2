"""``levelk-acc study`` on a small synthetic set, and the sequence metrics (issue 9)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from support.data_synth import DT, ROAD, make_trackset

from prediction.data.ngsim import write_ngsim_csv
from prediction.data.tracks import Track, TrackSet
from prediction.evaluate import sequence_metrics
from scenarios.cli import main
from vehicle_models.maneuvers import quintic_profile

K, A, D, L, R = 0, 1, 2, 3, 4


def _double_lane_change_track(vid: int, t0: float = 0.0) -> Track:
    """Lane 0 → 1 → 2 (two quintic changes 3 s apart, 4 s each) at 12 m/s."""
    n = 220
    t = t0 + np.arange(n) * DT
    rel = t - t0
    w = ROAD.lane_width
    y = 0.5 * w + w * quintic_profile((rel - 6.0) / 4.0)[0] + w * quintic_profile((rel - 9.0) / 4.0)[0]
    v = np.full(n, 12.0)
    return Track(vid, t, 12.0 * rel, y, v, np.zeros(n), np.clip(ROAD.lane_of(y), 0, 2), 4.5, 1.8)


@pytest.fixture(scope="module")
def synth_csv(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    files = []
    for s in range(2):
        base = make_trackset(seed=s, n_vehicles=10, source=f"s{s}")
        tracks = (*base.tracks, _double_lane_change_track(900, t0=1.0))
        ts = TrackSet(base.road, tracks, base.dt, base.source, base.provenance, base.notes)
        files.append(write_ngsim_csv(ts, d / f"s{s}.csv"))
    return files


def test_sequence_metrics_counts_recall_precision():
    observed = np.array([[K, L, K], [K, L, L], [L, R, K], [K, K, K], [K, K, -1]])
    predicted = np.array([[K, L, A], [K, L, K], [L, R, K], [R, K, K], [K, K, K]])
    m = sequence_metrics(predicted, observed)
    assert m["n_samples"] == 4  # the sample with an unknown observed token is left out
    rows = m["patterns"]
    assert rows["double lane change"] == {"count": 2, "predicted": 1, "recall": 0.5, "precision": 1.0}
    assert rows["single lane change"]["count"] == 1 and rows["single lane change"]["recall"] == 1.0
    # three predicted single lane changes: one right (L), one where a double happened, one (R) where
    # nothing happened
    assert rows["single lane change"]["precision"] == pytest.approx(1 / 3)
    assert rows["no lane change"] == {"count": 1, "predicted": 0, "recall": 0.0, "precision": None}
    assert m["sequence_accuracy"] == pytest.approx(1 / 4)
    assert m["token_accuracy"] == pytest.approx(9 / 12)


@pytest.mark.slow
def test_study_command_on_a_small_synthetic_set(synth_csv, tmp_path, capsys):
    out = tmp_path / "study"
    args = ["study", "all", "--data", str(synth_csv[0]), "--quick", "--stride", "1.0", "--out", str(out)]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary["recommendations"]) == {"belief", "depth", "neighbours"}
    with (out / "belief.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4  # 2 priors × 2 steps in the quick grid
    assert {r["delta"] for r in rows} == {"0.3", "1.0"}
    for r in rows:
        assert 0.0 <= float(r["accuracy"]) <= 1.0 and 0.0 < float(r["confidence"]) <= 1.0
    depth = json.loads((out / "depth.json").read_text())
    assert [r["levels"] for r in depth["rows"]] == [1, 2]
    assert all(r["bench_cpu_p50_ms"] > 0 for r in depth["rows"])
    assert depth["recommendation"]["setting"]["levels"] in (1, 2)
    assert depth["header"]["levelk_acc_version"] and depth["header"]["date"]
    for name in ("belief", "depth", "neighbours"):
        assert (out / f"{name}.png").stat().st_size > 0
        assert "Recommendation" in (out / f"{name}.md").read_text()


def test_study_sequences_on_a_small_synthetic_set(synth_csv, tmp_path, capsys):
    model = tmp_path / "m.model"
    assert main(["train", "--data", str(synth_csv[0]), "--model", str(model), "--quick", "--no-levelk"]) == 0
    capsys.readouterr()
    out = tmp_path / "seq"
    args = ["study", "sequences", "--model", str(model), "--train-data", str(synth_csv[0]), "--data",
            str(synth_csv[1]), "--stride", "0.5", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    doc = json.loads((out / "sequences.json").read_text())
    res = doc["result"]
    assert set(res["by_horizon"]) == {"3", "5"}
    for row in res["by_horizon"].values():
        assert set(row) == {"svm", "levelk", "fused"}
        for m in row.values():
            assert set(m["patterns"]) == {"no lane change", "single lane change", "double lane change"}
    # the double lane change of vehicle 900 (crossings 3 s apart) is a row of its own at 5 s
    assert res["by_horizon"]["5"]["svm"]["patterns"]["double lane change"]["count"] >= 1
    assert res["by_horizon"]["3"]["svm"]["n_intervals"] == 3
    assert "double LC" in (out / "sequences.md").read_text()


def test_study_errors(synth_csv, tmp_path, capsys):
    assert main(["study", "sequences", "--data", str(synth_csv[0]), "--out", str(tmp_path)]) == 2
    assert "needs --model" in capsys.readouterr().err
