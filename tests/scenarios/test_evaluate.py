"""The evaluation pipeline: files written as runs finish, resume, failing runs, backends agree."""

from __future__ import annotations

import csv
import json
import math

import pytest
from support.sim_support import make_test_controller

from scenarios.campaign import TIMING_FIELDS, plan_runs, read_rows
from scenarios.evaluate import evaluate
from scenarios.sim import SimOptions
from scenarios.spec import EgoSpec, EventSpec, RoadSpec, Scenario, VehicleSpec

CONTROLLERS = ["cth", "mpc-cv", "mpc-levelk", "mpc-oracle"]


def _tiny(title: str, brake: float = 4.0) -> Scenario:
    return Scenario(
        title=title,
        description="short test scenario",
        distance=120.0,
        duration=12.0,
        road=RoadSpec(n_lanes=2),
        ego=EgoSpec(lane=0, speed=20.0, set_speed=22.0),
        vehicles=(
            VehicleSpec(id=1, lane=0, x=40.0, v=20.0, lane_changes=False),
            VehicleSpec(id=2, lane=1, x=10.0, v=21.0),
        ),
        events=(EventSpec(time=1.0, vehicle=1, kind="brake", decel=brake, duration=1.0),),
    )


SCENARIOS = [_tiny("tiny a"), _tiny("tiny b", brake=2.0)]


@pytest.fixture(autouse=True)
def _fixed_code_digest(monkeypatch):
    """Resume is tested on its own logic: a source file saved meanwhile (a shared working tree) would
    otherwise, rightly, make every run unfinished."""
    monkeypatch.setattr("scenarios.campaign.plan.code_digest", lambda: "test-code")


def failing_factory(spec):
    if spec.name == "mpc-levelk":
        raise RuntimeError("predictor model missing")
    return make_test_controller(spec)


def _stable(rows):
    """Rows without the wall-clock timing fields (those differ between any two runs)."""
    return sorted(
        ({k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows),
        key=lambda r: (r["scenario"], r["controller"]),
    )


def _same(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(_stable(a), _stable(b), strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            va, vb = ra[k], rb[k]
            if isinstance(va, float) and math.isnan(va):
                assert isinstance(vb, float) and math.isnan(vb), k
            else:
                assert va == vb, (k, va, vb)


def test_evaluate_writes_results_and_resume_skips_finished_runs(tmp_path):
    out = tmp_path / "ev"
    res = evaluate(SCENARIOS, CONTROLLERS, out, factory=make_test_controller, report=False)
    assert res.ran == 8 and res.skipped == 0
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and {r["controller"] for r in rows} == set(CONTROLLERS)
    doc = json.loads((out / "results.json").read_text())
    for name in CONTROLLERS:
        entry = doc["summary"][name]
        for key in (
            "fuel_l_per_100km",
            "fuel_saving_vs_cth_pct",
            "travel_time_delta_pct",
            "collisions",
            "min_gap_m",
            "min_ttc_s",
            "rms_jerk_mps3",
            "solve_ms_p50",
            "solve_ms_p99",
            "predict_ms_p50",
            "predict_ms_p99",
            "fallbacks",
        ):
            assert key in entry, (name, key)
    assert doc["summary"]["cth"]["fuel_saving_vs_cth_pct"] == 0.0
    assert "prediction_benefit_captured" in doc

    # an interrupted evaluation: one run's file is lost, another is corrupt
    (out / "runs" / "tiny-a__mpc-cv.json").unlink()
    (out / "runs" / "tiny-b__cth.json").write_text("{ half written")
    again = evaluate(SCENARIOS, CONTROLLERS, out, factory=make_test_controller, resume=True, report=False)
    assert again.ran == 2 and again.skipped == 6
    _same(res.rows, again.rows)
    # a changed scenario is not "finished": its runs are redone
    changed = [SCENARIOS[0], _tiny("tiny b", brake=3.0)]
    third = evaluate(changed, CONTROLLERS, out, factory=make_test_controller, resume=True, report=False)
    assert third.ran == 4 and third.skipped == 4
    # without --resume everything is redone
    fresh = evaluate(SCENARIOS, CONTROLLERS, out, factory=make_test_controller, report=False)
    assert fresh.ran == 8


def test_a_failing_run_does_not_stop_the_others(tmp_path):
    res = evaluate(SCENARIOS, CONTROLLERS, tmp_path, factory=failing_factory, report=False)
    by = {(r["scenario"], r["controller"]): r for r in res.rows}
    assert len(by) == 8
    for sc in ("tiny a", "tiny b"):
        bad = by[(sc, "mpc-levelk")]
        assert bad["status"] == "error" and "predictor model missing" in bad["error"]
        assert by[(sc, "mpc-oracle")]["status"] == "ok"
    doc = json.loads((tmp_path / "results.json").read_text())
    assert set(doc["errors"]) == {"tiny-a__mpc-levelk", "tiny-b__mpc-levelk"}
    assert "predictor model missing" in doc["errors"]["tiny-a__mpc-levelk"]
    assert doc["summary"]["mpc-levelk"]["errors"] == 2
    # the others still have their fuel figures (the failing controller has none to compare)
    assert doc["summary"]["mpc-cv"]["fuel_l_per_100km"] is not None
    assert doc["prediction_benefit_captured"] is None
    # a failed run is retried on resume
    again = evaluate(SCENARIOS, CONTROLLERS, tmp_path, factory=failing_factory, resume=True, report=False)
    assert again.ran == 2 and again.skipped == 6


@pytest.mark.slow
def test_dask_backend_gives_the_same_results_as_local(tmp_path):
    distributed = pytest.importorskip("distributed")
    local = evaluate(SCENARIOS, CONTROLLERS, tmp_path / "local", factory=make_test_controller, report=False)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster,
    ):
        remote = evaluate(
            SCENARIOS,
            CONTROLLERS,
            tmp_path / "dask",
            factory=make_test_controller,
            backend="dask",
            scheduler=cluster.scheduler_address,
            report=False,
        )
    assert remote.ran == 8
    _same(local.rows, remote.rows)
    _same(read_rows(tmp_path / "local"), read_rows(tmp_path / "dask"))


@pytest.mark.slow
def test_process_pool_gives_the_same_results_as_local(tmp_path):
    local = evaluate(SCENARIOS[:1], CONTROLLERS, tmp_path / "a", factory=make_test_controller, report=False)
    pool = evaluate(
        SCENARIOS[:1], CONTROLLERS, tmp_path / "b", factory=make_test_controller, workers=2, report=False
    )
    _same(local.rows, pool.rows)


def test_run_keys_and_digests():
    specs = plan_runs(SCENARIOS, CONTROLLERS, seed=1)
    assert [s.key for s in specs[:2]] == ["tiny-a__cth", "tiny-a__mpc-cv"]
    assert len({s.digest for s in specs}) == 8
    again = plan_runs(SCENARIOS, CONTROLLERS, seed=1)
    assert [s.digest for s in again] == [s.digest for s in specs]
    other = plan_runs(SCENARIOS, CONTROLLERS, seed=2, options=SimOptions(fallback_decel=2.5))
    assert not {s.digest for s in other} & {s.digest for s in specs}


def test_provenance_is_the_code_at_the_start(tmp_path, monkeypatch):
    """A long evaluation records the commit it started from (the tree may change while it runs), and
    when it finished."""
    import scenarios.evaluate

    events: list[str] = []
    real = scenarios.evaluate.provenance

    def recording(*args, **kwargs):
        events.append("provenance")
        return real(*args, **kwargs)

    def factory(spec):
        events.append("run")
        return make_test_controller(spec)

    monkeypatch.setattr(scenarios.evaluate, "provenance", recording)
    evaluate(SCENARIOS[:1], ["cth"], tmp_path / "ev", factory=factory, report=False)
    assert events == ["provenance", "run"]
    prov = json.loads((tmp_path / "ev" / "results.json").read_text())["provenance"]
    assert prov["finished_utc"] >= prov["date_utc"]
