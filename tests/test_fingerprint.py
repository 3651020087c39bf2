"""Closed-loop fingerprints (scenarios/fingerprint.py): the same run gives the same fingerprint, a
different one does not, and the comparison names what differs."""

import json

import pytest

from scenarios import fingerprint as fp


def test_a_run_fingerprints_the_same_twice_and_differently_when_it_changes():
    pytest.importorskip("acc_mpc")
    a = fp.fingerprint_run(0, "mpc-cv", 2.0)
    b = fp.fingerprint_run(0, "mpc-cv", 2.0)
    assert a == b and a["steps"] == 41 and len(a["sha256"]) == 64
    longer = fp.fingerprint_run(0, "mpc-cv", 2.5)
    assert longer["sha256"] != a["sha256"]
    other = fp.fingerprint_run(1, "mpc-cv", 2.0)
    assert other["scenario"] != a["scenario"] and other["sha256"] != a["sha256"]


def test_compare_names_the_runs_that_differ_and_main_exits_1(tmp_path, monkeypatch, capsys):
    run = {"scenario": "s", "controller": "mpc-cv", "steps": 3, "sha256": "aa"}
    assert fp.compare([run], [dict(run)]) == []
    assert fp.compare([run], [dict(run, sha256="bb")]) == ["s / mpc-cv: differs"]
    assert fp.compare([run], []) == ["s / mpc-cv: only in the earlier file"]
    before = tmp_path / "before.json"
    before.write_text(json.dumps([run]))
    monkeypatch.setattr(fp, "fingerprints", lambda seconds, workers: [dict(run, sha256="bb")])
    assert fp.main([str(tmp_path / "after.json"), "--compare", str(before)]) == 1
    assert "differs" in capsys.readouterr().out
    monkeypatch.setattr(fp, "fingerprints", lambda seconds, workers: [dict(run)])
    assert fp.main([str(tmp_path / "after.json"), "--compare", str(before)]) == 0
    assert fp.main([str(tmp_path / "x.json"), "--compare", str(tmp_path / "missing.json")]) == 2
    (tmp_path / "bad.json").write_text('{"not": "a list"}')
    assert fp.main([str(tmp_path / "x.json"), "--compare", str(tmp_path / "bad.json")]) == 2
    assert "not a fingerprint file" in capsys.readouterr().err


def test_fingerprint_is_a_levelk_acc_command():
    from scenarios.cli import build_parser

    args = build_parser().parse_args(["fingerprint", "out.json", "--compare", "old.json", "--seconds", "5"])
    assert args.func is fp.run and args.seconds == 5.0 and str(args.compare) == "old.json"
