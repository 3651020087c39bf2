"""The stress sweep: deterministic survivable draws, the criterion against closed forms, the ISO
checks by hand, the sweep's files, exact replay of failing cases, resume after an interrupt, the CLI."""

from __future__ import annotations

import csv
import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.sim_support import ConstantController, IDMTestController

from scenarios.campaign import TIMING_FIELDS
from scenarios.cli import main
from scenarios.evaluate import evaluate
from scenarios.spec import (
    EgoSpec,
    EventSpec,
    RoadSpec,
    Scenario,
    VehicleSpec,
    load_scenarios,
    write_scenarios,
)
from scenarios.stress import (
    KINDS,
    Criterion,
    Preview,
    check_survivable,
    draw_case,
    draw_cases,
    draw_cases_parallel,
    emergency_stop_position,
    enters_beside,
    iso_metrics,
    outcome,
    preview,
    required_decel,
    run_stress,
)
from vehicle_models.physics import braking_distance


@pytest.fixture(autouse=True)
def _fixed_code_digest(monkeypatch):
    """Resume is tested on its own logic (a source file saved meanwhile would redo every run)."""
    monkeypatch.setattr("scenarios.campaign.plan.code_digest", lambda: "test-code")


# ------------------------------------------------------------------------------------------------
# draws and the criterion
# ------------------------------------------------------------------------------------------------
def test_draws_are_deterministic_and_do_not_depend_on_n():
    a = draw_case(3, seed=7)
    assert draw_case(3, seed=7).scenario == a.scenario
    assert draw_cases(4, seed=7)[3].scenario == a.scenario
    assert draw_case(3, seed=8).scenario != a.scenario
    assert a.scenario.title.startswith("stress 0003")


@pytest.mark.slow
def test_every_kind_is_drawn_and_every_case_meets_the_criterion():
    crit = Criterion()
    cases = draw_cases(24, seed=1)
    assert {c.kind for c in cases} == set(KINDS)
    for case in cases:
        ok, gap, ttc = check_survivable(preview(case.scenario, crit), crit)
        assert ok and gap >= crit.margin and ttc >= crit.min_ttc, case.scenario.title
        assert 0 < case.required_decel <= crit.decel
        assert case.comfort_survivable == (case.required_decel <= 3.5)
        assert ("comfort-survivable" in case.scenario.tags) == case.comfort_survivable
        assert case.kind in case.scenario.tags


@settings(max_examples=200)
@given(
    v0=st.floats(0.0, 40.0),
    decel=st.floats(0.5, 10.0),
    reaction=st.floats(0.0, 2.0),
)
def test_emergency_stop_ends_at_the_braking_distance(v0, decel, reaction):
    t = np.linspace(0.0, reaction + v0 / decel + 1.0, 400)
    x, v = emergency_stop_position(t, v0, decel, reaction)
    np.testing.assert_allclose(x[-1], braking_distance(v0, decel, reaction), rtol=1e-9, atol=1e-9)
    assert np.all(np.diff(x) >= -1e-9) and np.all(v >= 0) and np.all(np.diff(v) <= 1e-12)


def _one_vehicle_preview(gap: float, v_lead: float, v_truck: float, dt: float = 0.005) -> Preview:
    t = np.arange(0.0, 30.0, dt)
    x = (gap + 4.5 + v_lead * t)[None, :]
    return Preview(
        t=t,
        x=x,
        v=np.full_like(x, v_lead),
        a=np.zeros_like(x),
        occupies=np.ones_like(x, dtype=bool),
        length=np.array([4.5]),
        ids=np.array([1]),
        ghost_x=v_truck * t,
        ghost_v=v_truck,
        traffic_collisions=0,
    )


@pytest.mark.parametrize(
    ("gap", "v_lead", "v_truck"), [(40.0, 15.0, 25.0), (80.0, 0.0, 22.0), (20.0, 18.0, 20.0)]
)
def test_criterion_matches_the_closed_forms(gap, v_lead, v_truck):
    crit = Criterion(min_ttc=0.0)
    _, min_gap, _ = check_survivable(_one_vehicle_preview(gap, v_lead, v_truck), crit)
    # the truck closes in until it is down to the lead's speed: the relative braking distance
    expected = gap - braking_distance(v_truck - v_lead, crit.decel, crit.reaction_time)
    assert min_gap == pytest.approx(expected, abs=0.02)


def test_criterion_keeps_and_rejects_at_the_margin():
    crit = Criterion(min_ttc=0.0)
    need = braking_distance(25.0, crit.decel, crit.reaction_time) + crit.margin  # a stopped vehicle
    assert check_survivable(_one_vehicle_preview(need + 0.1, 0.0, 25.0), crit)[0]
    assert not check_survivable(_one_vehicle_preview(need - 0.1, 0.0, 25.0), crit)[0]
    # the deceleration that just makes it: v²/(2 (g − v t_r − margin))
    pv = _one_vehicle_preview(100.0, 0.0, 25.0)
    b = 25.0**2 / (2 * (100.0 - 25.0 * crit.reaction_time - crit.margin))
    assert required_decel(pv, crit) == pytest.approx(b, abs=0.02)


def test_an_unsurvivable_cut_in_is_rejected():
    sc = Scenario(
        title="too close",
        description="a slow car cuts in 3 m ahead",
        distance=5000.0,
        duration=15.0,
        road=RoadSpec(n_lanes=3),
        ego=EgoSpec(lane=1, speed=25.0, set_speed=25.0),
        vehicles=(VehicleSpec(id=1, lane=0, x=40.0, v=15.0, desired_speed=15.0, lane_changes=False),),
        events=(EventSpec(time=1.0, vehicle=1, kind="lane_change", direction="left", duration=2.0),),
    )
    crit = Criterion()
    pv = preview(sc, crit)
    ok, gap, _ = check_survivable(pv, crit)
    assert not ok and gap < crit.margin
    assert math.isinf(required_decel(pv, crit))


# ------------------------------------------------------------------------------------------------
# ISO checks
# ------------------------------------------------------------------------------------------------
def _decel_series(decel: float, v0: float, seconds: float = 3.0, dt: float = 0.05):
    t = np.arange(0.0, 6.0, dt)
    a = np.where((t >= 1.0) & (t < 1.0 + seconds), -decel, 0.0)
    v = np.maximum(v0 + np.concatenate(([0.0], np.cumsum(a[:-1] * dt))), 0.0)
    return t, v, a


def test_iso_decel_limit_by_hand():
    assert iso_metrics(*_decel_series(4.0, 30.0))["iso_decel_exceeded"]
    m = iso_metrics(*_decel_series(3.0, 30.0))
    assert not m["iso_decel_exceeded"] and m["iso_decel_2s_mps2"] == pytest.approx(3.0)
    # 4.5 m/s² from 9 m/s: below 20 m/s the limit rises toward 5 m/s² (≈ 4.2–4.6 over the window)
    assert iso_metrics(*_decel_series(4.0, 9.0, seconds=2.0))["iso_decel_exceeded"] is False
    # a 1 s pulse of 6 m/s²: its 2 s average is 3 m/s², within the limit
    assert not iso_metrics(*_decel_series(6.0, 30.0, seconds=1.0))["iso_decel_exceeded"]


def test_iso_jerk_limit_by_hand():
    dt = 0.05
    t = np.arange(0.0, 5.0, dt)
    a = -np.clip((t - 1.0) * 6.0, 0.0, 3.0)  # deceleration grows at 6 m/s³ for 0.5 s, to 3 m/s²
    m = iso_metrics(t, np.full_like(t, 25.0), a)
    assert m["iso_jerk_1s_mps3"] == pytest.approx(3.0, abs=1e-9)  # 3 m/s² gained within 1 s
    assert m["iso_jerk_exceeded"] and not m["iso_decel_exceeded"]
    assert not iso_metrics(t, np.full_like(t, 4.0), a)["iso_jerk_exceeded"]  # 5 m/s³ below 5 m/s


# ------------------------------------------------------------------------------------------------
# the sweep
# ------------------------------------------------------------------------------------------------
def sweep_factory(spec, interrupt_after: str | None = None):
    """cth: the IDM test follower; mpc-cv: never brakes (collides); mpc-oracle: cannot be built."""
    if interrupt_after is not None:
        counter = Path(interrupt_after)
        n = int(counter.read_text()) if counter.exists() else 0
        counter.write_text(str(n + 1))
        if n == 4:
            raise KeyboardInterrupt
    if spec.name == "mpc-oracle":
        raise RuntimeError("oracle unavailable in this test")
    ctrl = IDMTestController() if spec.name == "cth" else ConstantController(accel=0.0)
    ctrl.name = spec.name
    return ctrl


# seed 0, cases 5–7 are braking leads (test_draws pins the draw; a change of the draw shows here)
START, N = 5, 3
CONTROLLERS = ("cth", "mpc-cv", "mpc-oracle")


def _stable(row):
    return {k: v for k, v in row.items() if k not in TIMING_FIELDS}


def test_sweep_writes_everything_and_failures_replay_exactly(tmp_path):
    res = run_stress(N, 0, CONTROLLERS, tmp_path / "s", start=START, factory=sweep_factory)
    assert {c.kind for c in res.cases} == {"lead-brake"}
    assert res.ran == 9 and len(list((tmp_path / "s" / "runs").glob("*.json"))) == 9
    table = res.table
    assert table["cth"]["runs"] == 3 and table["cth"]["errors"] == 0
    assert table["mpc-cv"]["collisions"] >= 1  # a truck that never brakes hits a braking lead
    assert table["mpc-oracle"]["errors"] == 3  # a crashing case is reported, the others ran
    with (tmp_path / "s" / "cases.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 9
    assert all("oracle unavailable" in r["error"] for r in rows if r["controller"] == "mpc-oracle")
    doc = json.loads((tmp_path / "s" / "stress.json").read_text())
    assert doc["table"]["mpc-cv"]["collisions"] == table["mpc-cv"]["collisions"]
    assert doc["runs_finished"] == 9 and "criterion" in doc

    # every case some controller failed is a scenario file; a collision replays exactly
    with (tmp_path / "s" / "failures" / "index.csv").open() as fh:
        index = list(csv.DictReader(fh))
    collided = next(r for r in index if r["controller"] == "mpc-cv" and r["outcome"] == "collision")
    scenarios = load_scenarios(tmp_path / "s" / "failures" / collided["file"])
    stress_row = next(
        r for r in res.rows if r["controller"] == "mpc-cv" and str(r["index"]) == collided["index"]
    )
    replay = evaluate(scenarios, ["cth", "mpc-cv"], tmp_path / "replay", factory=sweep_factory, report=False)
    again = next(r for r in replay.rows if r["controller"] == "mpc-cv")
    assert again["status"] == "collision"
    assert again["collision_time_s"] == stress_row["collision_time_s"]
    assert again["min_gap_m"] == stress_row["min_gap_m"]
    cth = next(r for r in replay.rows if r["controller"] == "cth")
    cth_stress = next(
        r for r in res.rows if r["controller"] == "cth" and str(r["index"]) == collided["index"]
    )
    assert (
        cth["min_ttc_s"] == cth_stress["min_ttc_s"]
        and cth["peak_decel_mps2"] == cth_stress["peak_decel_mps2"]
    )


@pytest.mark.slow
def test_an_interrupted_sweep_resumes(tmp_path):
    clean = run_stress(N, 0, CONTROLLERS, tmp_path / "clean", start=START, factory=sweep_factory)
    out = tmp_path / "s"
    factory = functools.partial(sweep_factory, interrupt_after=str(tmp_path / "count"))
    with pytest.raises(KeyboardInterrupt):
        run_stress(N, 0, CONTROLLERS, out, start=START, factory=factory)
    assert len(list((out / "runs").glob("*.json"))) == 4  # the finished runs are on disk
    again = run_stress(N, 0, CONTROLLERS, out, start=START, factory=sweep_factory, resume=True)
    # the four finished are kept (error rows are retried: the crashing oracle ran again)
    assert again.skipped + again.ran == 9 and again.skipped >= 2
    by_clean = {r["key"]: _stable(r) for r in clean.rows}
    for r in again.rows:
        got = _stable(r)
        ref = by_clean[r["key"]]
        for k, v in ref.items():
            if isinstance(v, float) and math.isnan(v):
                assert got[k] != got[k] or got[k] in ("", None), (r["key"], k)
            else:
                assert got[k] == v or str(got[k]) == str(v), (r["key"], k, got[k], v)
    assert again.table == clean.table


def test_outcome_order():
    assert outcome({"status": "error", "collision": True}) == "error"
    assert outcome({"status": "collision", "collision": True, "near_miss": True}) == "collision"
    assert outcome({"status": "ok", "near_miss": True, "iso_jerk_exceeded": True}) == "near-miss"
    assert outcome({"status": "ok", "iso_jerk_exceeded": True}) == "iso"
    assert outcome({"status": "incomplete"}) == "ok"


# ------------------------------------------------------------------------------------------------
# the command line
# ------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_cli_stress_then_evaluate_replays_a_case_exactly(tmp_path, capsys):
    out = tmp_path / "s"
    assert (
        main(
            ["stress", "--n", "1", "--start", "5", "--controllers", "cth", "--out", str(out), "--no-progress"]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "| cth | 1 | 0 |" in printed
    with (out / "cases.csv").open() as fh:
        row = next(csv.DictReader(fh))
    # the case as a scenario file, replayed by `levelk-acc evaluate --scenario` with the real cth
    case_file = write_scenarios(tmp_path / "case.toml", [draw_case(5, 0).scenario])
    ev = tmp_path / "ev"
    assert (
        main(
            [
                "evaluate",
                "--scenario",
                str(case_file),
                "--controllers",
                "cth",
                "--out",
                str(ev),
                "--no-progress",
            ]
        )
        == 0
    )
    with (ev / "results.csv").open() as fh:
        replayed = next(csv.DictReader(fh))
    for key in ("min_gap_m", "min_ttc_s", "peak_decel_mps2", "fallbacks", "status"):
        assert replayed[key] == row[key], key


def test_cli_stress_runs_a_controller_with_other_options(tmp_path, capsys):
    """``--set`` reaches the runs (a longer time gap keeps a larger gap) and is written into
    stress.json; a wrong one is a one-line error before anything runs."""
    gaps = {}
    for label, extra in (("default", []), ("gap", ["--set", "cth.time_gap=2.5"])):
        out = tmp_path / label
        argv = [
            "stress",
            "--n",
            "1",
            "--start",
            "5",
            "--controllers",
            "cth",
            "--out",
            str(out),
            "--no-progress",
        ]
        assert main([*argv, *extra]) == 0
        with (out / "cases.csv").open() as fh:
            gaps[label] = float(next(csv.DictReader(fh))["min_gap_m"])
        doc = json.loads((out / "stress.json").read_text())
        assert doc["controller_options"] == ({"cth": {"time_gap": 2.5}} if extra else {})
    assert gaps["gap"] > gaps["default"]
    capsys.readouterr()
    argv = [
        "stress",
        "--n",
        "1",
        "--controllers",
        "cth",
        "--set",
        "mpc-cv.time_gap=2",
        "--out",
        str(tmp_path / "x"),
    ]
    assert main([*argv, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "not among the evaluated controllers" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["stress", "--n", "0"], "--n must be at least 1"),
        (["stress", "--n", "1", "--controllers", "cth,fast"], "unknown fast"),
        (["stress", "--n", "1", "--workers", "0"], "--workers must be at least 1"),
        (
            ["stress", "--n", "1", "--controllers", "mpc-levelk", "--model", "/nonexistent.model"],
            "is not a file",
        ),
    ],
)
def test_cli_stress_user_errors(argv, message, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_a_lead_that_eases_into_a_hard_stop_is_a_new_onset():
    from scenarios.stress import onsets

    pv = _one_vehicle_preview(30.0, 25.0, 25.0, dt=0.05)
    a = np.where(pv.t >= 0.5, -1.5, 0.0)
    a = np.where(pv.t >= 2.0, -7.0, a)
    v = np.maximum(25.0 + np.concatenate(([0.0], np.cumsum(a[:-1] * 0.05))), 0.0)
    a = np.where(v > 0, a, 0.0)
    x = 30.0 + 4.5 + np.concatenate(([0.0], np.cumsum(v[:-1] * 0.05)))
    pv = Preview(pv.t, x[None], v[None], a[None], pv.occupies, pv.length, pv.ids, pv.ghost_x, 25.0, 0)
    times = [round(float(pv.t[k]), 2) for k, _, _ in onsets(pv)]
    assert times[:3] == [0.0, 0.5, 2.0]  # first leader, starts braking, brakes 5.5 m/s² harder
    # judged from the escalation (the ghost has not slowed), the case is not survivable
    assert not check_survivable(pv, Criterion())[0]


@pytest.mark.slow
def test_cases_drawn_in_worker_processes_are_the_same():
    crit = Criterion()
    alone = draw_cases_parallel(range(3, 9), 5, crit, "ideal", False, workers=1)
    pooled = draw_cases_parallel(range(3, 9), 5, crit, "ideal", False, workers=2)
    assert [c.index for c in pooled] == list(range(3, 9))
    assert [c.scenario for c in pooled] == [c.scenario for c in alone]
    assert [c.params for c in pooled] == [c.params for c in alone]


def _merging_preview(x0: float, v_car: float, v0: float, ghost_v: float, t_enter: float) -> Preview:
    """One car from the next lane that starts to occupy the truck's lane at ``t_enter``."""
    t = np.arange(0.0, 10.0, 0.05)
    x = (x0 + v_car * t)[None, :]
    return Preview(
        t=t,
        x=x,
        v=np.full_like(x, v_car),
        a=np.zeros_like(x),
        occupies=(t >= t_enter)[None, :],
        length=np.array([4.5]),
        ids=np.array([2]),
        ghost_x=ghost_v * t,
        ghost_v=ghost_v,
        traffic_collisions=0,
        v0=v0,
    )


def test_a_car_merging_beside_the_truck_is_not_survivable():
    crit = Criterion()
    # 10 m ahead, 5 m/s slower, in the lane after 4 s: a truck that kept 20 m/s is beside it then
    # (front 80 m, car 70.5–75 m), although the ghost at 25.5 m/s is past it (front 102 m, rear 85.5)
    beside = _merging_preview(15.0, 15.0, 20.0, 25.5, 4.0)
    assert enters_beside(beside, crit) and not check_survivable(beside, crit)[0]
    # the same car 60 m ahead: it merges in front of both trucks
    ahead = _merging_preview(65.0, 15.0, 20.0, 25.5, 4.0)
    assert not enters_beside(ahead, crit)
    # far behind both trucks' rears (it merges behind the truck): not beside either
    behind = _merging_preview(-40.0, 15.0, 20.0, 25.5, 4.0)
    assert not enters_beside(behind, crit)


def test_a_controller_that_fails_on_its_own_is_counted(tmp_path):
    """A controller bug (an exception in step) is caught by the simulator, which brakes in its place;
    the sweep counts those runs apart from injected faults so a bug cannot hide behind the fallback."""
    from support.sim_support import BrokenController

    def factory(spec):
        ctrl = BrokenController() if spec.name == "mpc-cv" else IDMTestController()
        ctrl.name = spec.name
        return ctrl

    res = run_stress(N, 0, ("cth", "mpc-cv"), tmp_path / "s", start=START, factory=factory)
    assert res.table["mpc-cv"]["controller_failed_runs"] == N
    assert res.table["cth"]["controller_failed_runs"] == 0
    assert "runs where the controller itself failed" in (tmp_path / "s" / "summary.md").read_text()
