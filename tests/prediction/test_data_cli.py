"""The data commands end to end on synthetic NGSIM-format data: package, train, predict-eval, calibrate."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support.data_synth import make_trackset

from prediction.data.ngsim import write_ngsim_csv
from scenarios.cli import main


@pytest.fixture(scope="module")
def ngsim_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("ngsim")
    return [
        write_ngsim_csv(make_trackset(seed=s, n_vehicles=14, source=f"s{s}"), d / f"s{s}.csv")
        for s in range(3)
    ]


def test_package_command(ngsim_files, tmp_path, capsys):
    assert main(["package", str(ngsim_files[0]), "--out", str(tmp_path / "pkg")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["files"] == 14
    index = json.loads((tmp_path / "pkg" / "index.json").read_text())
    assert len(index["sets"][0]["files"]) == 14


def test_train_and_predict_eval_commands(ngsim_files, tmp_path, capsys):
    model = tmp_path / "m.model"
    args = ["train", "--data", *map(str, ngsim_files[:2]), "--model", str(model), "--quick", "--no-levelk"]
    assert main(args) == 0
    trained = json.loads(capsys.readouterr().out)
    assert trained["method"] == "svm" and trained["n_samples"] > 50
    out = tmp_path / "eval"
    assert (
        main(
            [
                "predict-eval",
                "--model",
                str(model),
                "--data",
                str(ngsim_files[2]),
                "--out",
                str(out),
                "--no-levelk",
            ]
        )
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("svm", "levelk", "fused", "n_samples", "class_counts", "horizon_s", "sources"):
        assert key in metrics
    for key in (
        "accuracy",
        "balanced_accuracy",
        "macro_f1",
        "per_class",
        "confusion",
        "lc_recall_by_time_to_crossing",
    ):
        assert metrics["svm"][key] is not None
    assert "mean_detection_lead_s" in metrics["fused"]
    assert metrics["levelk"]["available"] is False
    assert sum(metrics["class_counts"].values()) == metrics["n_samples"]
    assert np.asarray(metrics["svm"]["confusion"]).sum() == metrics["n_samples"]
    assert (out / "report.md").read_text().startswith("# Maneuver prediction evaluation")
    assert (out / "confusion.png").stat().st_size > 1000 and (
        out / "lc_recall_vs_time_to_crossing.png"
    ).exists()


def test_commands_refuse_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("Vehicle_ID,Frame_ID\n1,1\n")
    assert main(["train", "--data", str(bad), "--model", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing required column" in err
    (tmp_path / "x.txt").write_text("hello")
    assert main(["package", str(tmp_path / "x.txt"), "--out", str(tmp_path / "o")]) == 2
    assert "unknown data format" in capsys.readouterr().err
    assert main(["predict-eval", "--model", str(bad), "--data", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "not a levelk-acc model file" in capsys.readouterr().err
    assert main(["train", "--data", str(bad), "--model", "m", "--time-range", "5:1"]) == 2


@pytest.mark.slow
def test_calibrate_command(tmp_path, capsys):
    rng = np.random.default_rng(0)
    rows = ["pair_id,time,local_y,v_vel,preceding_local_y,preceding_length,preceding_vel"]
    for p in range(4):
        x, v, xl, vl = 0.0, 8.0, 25.0, 8.0
        for k in range(120):
            rows.append(f"p{p},{k * 0.1:.1f},{x:.4f},{v:.4f},{xl:.4f},4.5,{vl:.4f}")
            vl = max(vl + rng.normal(0, 0.1), 1.0)
            xl += vl * 0.1
            a = 0.2 * (xl - 4.5 - x - (2.0 + 1.2 * v)) + 0.5 * (vl - v)
            v = max(v + a * 0.1, 0.0)
            x += v * 0.1
    path = tmp_path / "pairs.csv"
    path.write_text("\n".join(rows) + "\n")
    out = tmp_path / "params.toml"
    assert main(["calibrate", "--pairs", str(path), "--out", str(out), "--test-fraction", "0.25"]) == 0
    res = json.loads(capsys.readouterr().out)
    rmse = res["spacing_rmse"]
    assert rmse["seed_law"]["test_rmse_m"] < rmse["constant_speed"]["test_rmse_m"]
    assert "[car_following]" in out.read_text()
