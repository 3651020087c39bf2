"""Closed-loop fingerprints (scenarios/fingerprint.py): the same run gives the same fingerprint, a
different one does not, the metrics and the evaluation's figures are part of it, and the comparison
names what differs."""

import json
import math

import pytest

from scenarios import fingerprint as fp


def test_a_run_fingerprints_the_same_twice_and_differently_when_it_changes():
    pytest.importorskip("acc_mpc")
    a = fp.fingerprint_run("project", 0, "mpc-cv", 2.0)
    b = fp.fingerprint_run("project", 0, "mpc-cv", 2.0)
    assert a == b and a["steps"] == 41 and len(a["sha256"]) == 64
    longer = fp.fingerprint_run("project", 0, "mpc-cv", 2.5)
    assert longer["sha256"] != a["sha256"]
    other = fp.fingerprint_run("project", 1, "mpc-cv", 2.0)
    assert other["scenario"] != a["scenario"] and other["sha256"] != a["sha256"]
    base = fp.fingerprint_run("project", 0, "cth", 2.0)
    assert base["controller"] == "cth" and base["sha256"] != a["sha256"]


def test_a_run_carries_its_metrics_without_timings():
    a = fp.fingerprint_run("project", 0, "cth", 2.0)
    m = a["metrics"]
    assert m["controller"] == "cth" and m["status"] in ("ok", "incomplete") and "fuel_g" in m
    assert not (set(m) & fp.TIMING_KEYS)
    assert math.isfinite(m["fuel_g"]) and m["fuel_g"] > 0


def test_the_evaluation_record_covers_the_kinetic_energy_correction_and_summary():
    runs = [fp.fingerprint_run("project", 0, c, 2.0) for c in ("cth", "mpc-cv")]
    for r in runs:  # 2 s runs do not complete: count them as complete so they have fuel figures
        r["metrics"].update(status="ok", completed=True, fuel_valid=True)
    rec = fp.evaluation_record(runs)
    assert rec["scenario"] == "(evaluation)" and rec["steps"] == 2
    summary = rec["metrics"]["summary"]["summary"]
    assert set(summary) == {"cth", "mpc-cv"}
    assert not any(k.startswith("solve_ms") for entry in summary.values() for k in entry)
    assert math.isfinite(summary["mpc-cv"]["fuel_saving_vs_cth_pct"])
    # a changed final speed changes the KE-corrected fuel, so the evaluation record must change
    changed = [dict(r, metrics=dict(r["metrics"])) for r in runs]
    changed[1]["metrics"]["v_end_mps"] = changed[1]["metrics"]["v_end_mps"] + 1.0
    assert fp.evaluation_record(changed)["sha256"] != rec["sha256"]


def test_compare_names_the_runs_that_differ_with_their_metrics_and_exits_1(tmp_path, monkeypatch, capsys):
    run = {"scenario": "s", "controller": "mpc-cv", "steps": 3, "sha256": "aa", "metrics": {"fuel_g": 1.0}}
    assert fp.compare([run], [dict(run)]) == []
    changed = dict(run, sha256="bb", metrics={"fuel_g": 2.0})
    assert fp.compare([run], [changed]) == ["s / mpc-cv: differs", "    fuel_g: 1.0 -> 2.0"]
    assert fp.compare([run], []) == ["s / mpc-cv: only in the earlier file"]
    sumo = dict(run, simulator="sumo")
    assert fp.compare([run], [run, sumo]) == ["s / mpc-cv (SUMO): only in the new file"]
    before = tmp_path / "before.json"
    before.write_text(json.dumps([run]))
    monkeypatch.setattr(fp, "fingerprints", lambda seconds, workers, sumo: [changed])
    assert fp.main([str(tmp_path / "after.json"), "--compare", str(before)]) == 1
    out = capsys.readouterr().out
    assert "differs" in out and "0 of 1 identical" in out
    monkeypatch.setattr(fp, "fingerprints", lambda seconds, workers, sumo: [dict(run)])
    assert fp.main([str(tmp_path / "after.json"), "--compare", str(before)]) == 0
    assert fp.main([str(tmp_path / "x.json"), "--compare", str(tmp_path / "missing.json")]) == 2
    (tmp_path / "bad.json").write_text('{"not": "a list"}')
    assert fp.main([str(tmp_path / "x.json"), "--compare", str(tmp_path / "bad.json")]) == 2
    assert "not a fingerprint file" in capsys.readouterr().err


def test_fingerprint_is_a_levelk_acc_command():
    from scenarios.cli import build_parser

    args = build_parser().parse_args(["fingerprint", "out.json", "--compare", "old.json", "--seconds", "5"])
    assert args.func is fp.run and args.seconds == 5.0 and str(args.compare) == "old.json"
    assert build_parser().parse_args(["fingerprint", "o.json"]).seconds is None
