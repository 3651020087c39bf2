"""The README's promises: its two fresh-machine commands are the ones CI and users run, and its
plug-in example runs as written and does what it says."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _blocks(lang: str) -> list[str]:
    """The fenced code blocks of the README whose info string is ``lang`` ("" for plain fences)."""
    out, current, info = [], None, ""
    for line in README.splitlines():
        if line.startswith("```"):
            if current is None:
                current, info = [], line[3:].strip()
            else:
                if info == lang:
                    out.append("\n".join(current) + "\n")
                current = None
        elif current is not None:
            current.append(line)
    return out


def test_the_test_command_is_the_one_ci_runs():
    test_cmd = next(b.strip() for b in _blocks("bash") if "pytest" in b)
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert test_cmd in ci.splitlines()


def test_the_main_command_runs_the_evaluation():
    main_cmd = _blocks("bash")[0].strip()
    assert main_cmd.startswith("python3 -m venv .venv && .venv/bin/pip install . && ")
    assert ".venv/bin/levelk-acc evaluate" in main_cmd


def test_the_plug_in_example_runs_and_both_controllers_finish(tmp_path):
    (code,) = [b for b in _blocks("python") if "class SimpleACC" in b]
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    out = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=300, check=False
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == ["simple-acc", "mpc-keep-or-brake"]
    for ln in lines:
        fuel = float(ln.split()[1])
        assert 50.0 < fuel < 1000.0 and " ok," in ln, ln
    assert lines[1].endswith("fallback cycles 0"), lines[1]  # the plugged-in predictor was used


def test_the_scene_file_example_is_valid_and_predicts_the_cut_in(tmp_path):
    from prediction.data.scene_io import load_scene
    from prediction.levelk import LevelKPredictor

    (doc,) = [b for b in _blocks("json") if '"levelk-acc/scene"' in b]
    path = tmp_path / "scene.json"
    path.write_text(doc, encoding="utf-8")
    sf = load_scene(path)
    pred = LevelKPredictor().predict(sf.scene, sf.targets)
    target = pred.targets[1]
    assert abs(sum(target.maneuver_probabilities.values()) - 1.0) < 1e-9
    assert target.most_likely == "right"  # drifting toward the truck's lane 30 m ahead of it
    assert any(h.enters_ego_lane_at is not None for h in target.hypotheses)


def test_the_worked_example_shows_what_predict_prints(capsys):
    """The README's worked example is real output: ``levelk-acc predict`` on the example scene prints
    the same maneuver probabilities, sequences and hypotheses."""
    import json

    from scenarios.cli import main

    shown = next(json.loads(b) for b in _blocks("") if b.lstrip().startswith('{"time"'))
    assert main(["predict", str(ROOT / "examples" / "scene_two_car.json"), "--no-trajectories"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert [t["id"] for t in printed["targets"]] == [t["id"] for t in shown["targets"]]
    for got, want in zip(printed["targets"], shown["targets"], strict=True):
        assert got["most_likely"] == want["most_likely"] and got["sequence"] == want["sequence"]
        for label, p in want["maneuver_probabilities"].items():
            assert abs(got["maneuver_probabilities"][label] - p) < 1e-3, (got["id"], label)
        assert [(h["maneuver"], round(h["probability"], 3)) for h in got["hypotheses"]] == [
            (h["maneuver"], round(h["probability"], 3)) for h in want["hypotheses"]
        ]
