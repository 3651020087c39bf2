"""Co-simulation with SUMO (scenarios.sumo): frame conversion, generated network, every controller in a
short co-simulation, SUMO's cut-ins reaching the predictor's beliefs, both fuel figures, the SUMO
suite, the CLI — and, without SUMO, the message that says how to install it."""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from scenarios.controllers import ControllerSpec, build_controller
from scenarios.sim import SimOptions
from scenarios.spec import EgoSpec, EventSpec, MergeSpec, RoadSpec, Scenario, VehicleSpec
from scenarios.sumo import sumo_available, sumo_fuel_to
from vehicle_models import units
from vehicle_models.config import ConfigError

needs_sumo = pytest.mark.skipif(
    not sumo_available(), reason='Eclipse SUMO is not installed (pip install "levelk-acc[sumo]")'
)
CONTROLLERS = ("cth", "mpc-cv", "mpc-levelk", "mpc-oracle")
LANE_W = 3.7


def _cut_in(duration: float = 22.0, distance: float = 360.0) -> Scenario:
    """A lead at 60 m; a faster car in the left lane 5 m ahead of the truck's front cuts in over 3 s."""
    return Scenario(
        title="sumo cut-in",
        description="scripted cut-in in SUMO",
        distance=distance,
        duration=duration,
        road=RoadSpec(n_lanes=3, lane_width=LANE_W, speed_limit=27.8),
        ego=EgoSpec(lane=1, speed=21.0, set_speed=23.0),
        vehicles=(
            VehicleSpec(id=1, lane=1, x=60.0, v=21.0, desired_speed=21.0, lane_changes=False),
            VehicleSpec(id=2, lane=2, x=5.0, v=24.0, desired_speed=24.0),
        ),
        events=(EventSpec(time=4.0, vehicle=2, kind="lane_change", direction="right", duration=3.0),),
    )


def _levelk_spec() -> ControllerSpec:
    return ControllerSpec("mpc-levelk", model=None)  # level-k predictor alone (no fusion model to train)


# ------------------------------------------------------------------------------------------------
# without SUMO installed too
# ------------------------------------------------------------------------------------------------
def test_sumo_fuel_integral_closed_form():
    t = np.arange(0.0, 1.0001, 0.05)
    rate = np.full(t.size, 2.0)  # g/s over each step
    rate[-1] = np.nan  # the final sample has no step after it
    np.testing.assert_allclose(sumo_fuel_to(t, rate, 0.5), 1.0, rtol=1e-12)
    np.testing.assert_allclose(sumo_fuel_to(t, rate, 0.525), 1.05, rtol=1e-12)  # half a step pro rata
    np.testing.assert_allclose(sumo_fuel_to(t, rate, 5.0), 2.0, rtol=1e-12)  # no further than the data


def test_without_sumo_the_option_says_how_to_install(monkeypatch, capsys, tmp_path):
    from scenarios.cli import main

    monkeypatch.setattr("scenarios.sumo.backend.sumo_binary", lambda name: None)
    status = main(["evaluate", "--simulator", "sumo", "--controllers", "cth", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert status == 2
    assert 'pip install "levelk-acc[sumo]"' in err
    assert "Traceback" not in err


def test_without_sumo_the_stress_option_says_how_to_install(monkeypatch, capsys, tmp_path):
    from scenarios.cli import main

    monkeypatch.setattr("scenarios.sumo.backend.sumo_binary", lambda name: None)
    status = main(
        ["stress", "--n", "2", "--simulator", "sumo", "--controllers", "cth", "--out", str(tmp_path)]
    )
    err = capsys.readouterr().err
    assert status == 2
    assert 'pip install "levelk-acc[sumo]"' in err
    assert "Traceback" not in err
    assert not (tmp_path / "runs").exists()  # refused before drawing or running anything


def test_sumo_suite_file_is_strict(tmp_path):
    from scenarios.sumo.suite import load_sumo_scenarios, load_sumo_suite

    suite = load_sumo_suite()
    assert len(suite) >= 3
    assert any(sc.sumo is not None for sc in suite) and any(sc.sumo is None for sc in suite)
    assert all(60.0 <= sc.duration <= 150.0 for sc in suite)
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[[scenario]]\ntitle = "x"\ndescription = "d"\ndistance = 100.0\nduration = 20.0\n'
        "road = { n_lanes = 2 }\nego = { lane = 0, speed = 20.0, set_speed = 22.0 }\n"
        "  [scenario.sumo]\n  flow_per_lane = 900.0\n  sigmaa = [0.1, 0.5]\n",
        encoding="utf-8",
    )
    with pytest.raises(ConfigError, match="sigmaa"):
        load_sumo_scenarios(bad)
    bad.write_text(
        '[[scenario]]\ntitle = "x"\ndescription = "d"\ndistance = 100.0\nduration = 20.0\n'
        "road = { n_lanes = 2 }\nego = { lane = 0, speed = 20.0, set_speed = 22.0 }\n"
        "  [scenario.sumo]\n  flow_per_lane = 900.0\n  sigma = [0.8, 0.2]\n",
        encoding="utf-8",
    )
    with pytest.raises(ConfigError, match="sigma"):
        load_sumo_scenarios(bad)


# ------------------------------------------------------------------------------------------------
# with SUMO
# ------------------------------------------------------------------------------------------------
@needs_sumo
@pytest.mark.parametrize("merge_lane", [None, 0, 2])
def test_network_frame_lanes(tmp_path, merge_lane):
    from scenarios.sumo import build_network

    merge = None if merge_lane is None else (merge_lane, 600.0)
    net = build_network(3, LANE_W, 27.8, 1500.0, tmp_path, merge)
    frame = net.frame
    # lanes spread to the right of the edge line: the road's right edge is -3 lane widths
    np.testing.assert_allclose(frame.y_right, -3 * LANE_W, atol=1e-6)
    first = net.edges[0]
    assert [frame.sumo_index(first, lane) for lane in range(3)] == [0, 1, 2]  # SUMO 0 = rightmost, too
    if merge_lane is not None:
        after = net.edges[1]
        kept = [lane for lane in range(3) if lane != merge_lane]
        # after a lane drop on the right SUMO's indices shift; the project's lanes do not
        assert [frame.sumo_index(after, lane) for lane in kept] == [0, 1]
        with pytest.raises(ValueError):
            frame.sumo_index(after, merge_lane)
    # every lane of the file, internal ones included, sits on the project's lane grid
    assert set(frame.lane_of.values()) <= {0, 1, 2}
    x, y = frame.to_sumo(12.5, frame.lane_center_y(1))
    back = frame.to_project(x, y)
    np.testing.assert_allclose(back, (12.5, 1.5 * LANE_W), atol=1e-12)


@needs_sumo
def test_merge_of_a_middle_lane_is_refused(tmp_path):
    from scenarios.sumo import build_network

    with pytest.raises(ValueError, match="rightmost"):
        build_network(3, LANE_W, 27.8, 1500.0, tmp_path, (1, 600.0))


@needs_sumo
def test_record_starts_as_in_the_project_simulator():
    """At t = 0 SUMO's vehicles are where the record puts them, in the record's lanes."""
    from scenarios.sumo import run_sumo_scenario

    sc = _cut_in(duration=1.0, distance=300.0)
    res = run_sumo_scenario(
        sc, build_controller(ControllerSpec("cth")), options=SimOptions(record_traffic=True)
    )
    assert res.traffic is not None
    for spec in sc.vehicles:
        rec = res.traffic[spec.id]
        np.testing.assert_allclose(rec["x"][0], spec.x, atol=1e-6)  # m, front bumper relative to the truck's
        np.testing.assert_allclose(rec["y"][0], (spec.lane + 0.5) * LANE_W, atol=1e-6)  # m
        np.testing.assert_allclose(rec["v"][0], spec.v, atol=1e-6)  # m/s


@pytest.mark.slow
@needs_sumo
@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_controller_in_a_short_cosimulation(name):
    from scenarios.sumo import TRUCK_EMISSION_CLASS, run_sumo_scenario

    spec = _levelk_spec() if name == "mpc-levelk" else ControllerSpec(name)
    res = run_sumo_scenario(_cut_in(), build_controller(spec), options=SimOptions(record_traffic=True))
    m = res.metrics
    assert m["status"] == "ok", m
    # SUMO's truck is the plant's truck: same position and speed after every step
    assert m["sumo_position_error_m"] < 1e-6
    assert m["sumo_speed_error_mps"] < 1e-6
    assert m["sumo_emission_class"] == TRUCK_EMISSION_CLASS
    # the car really cut in: it ends in the truck's lane, ahead of it
    car = res.traffic[2]
    assert car["y"][0] > 2 * LANE_W and LANE_W < car["y"][-1] < 2 * LANE_W
    assert car["x"][-1] > res.series["x"][car["x"].size - 1]
    assert 2 in set(res.series["lead_id"].tolist())  # the cut-in car became the truck's leader
    # both fuel figures finite and plausible for a loaded truck around 75–85 km/h
    l_circles = float(units.l_per_100km(m["fuel_g"], m["distance_m"]))
    l_hbefa = float(units.l_per_100km(m["sumo_fuel_g"], m["distance_m"]))
    assert math.isfinite(l_circles) and 15.0 < l_circles < 90.0
    assert math.isfinite(l_hbefa) and 10.0 < l_hbefa < 90.0
    assert np.all(np.isfinite(res.series["sumo_fuel_rate"][:-1]))
    assert np.all(res.series["sumo_fuel_rate"][:-1] >= 0.0)
    assert np.mean(res.series["n_perceived"][:-1]) >= 1.5  # the lead and the cut-in car are perceived
    if name == "mpc-oracle":
        # record drivers (SUMO's IDM) are deterministic: the look-ahead matches what happens
        assert m["oracle_future_err_m"] < 2.0
    else:
        assert math.isnan(m["oracle_future_err_m"])


@needs_sumo
def test_truck_follows_its_commands():
    """A controller commanding a fixed acceleration profile: SUMO's truck moves as the plant does, and
    the plant (lag, dead time) tracks the command."""
    from scenarios.sumo import run_sumo_scenario
    from vehicle_models.roles import Command

    class Profile:
        name = "profile"
        needs_true_future = False

        def reset(self):
            pass

        def step(self, obs):
            return Command(accel=0.2 if obs.scene.time < 6.0 else -1.0)

    sc = _cut_in(duration=12.0, distance=2000.0)
    res = run_sumo_scenario(sc, Profile())
    s = res.series
    assert res.metrics["sumo_position_error_m"] < 1e-6
    late = (s["t"] > 4.0) & (s["t"] < 6.0)
    np.testing.assert_allclose(s["a"][late], 0.2, atol=0.05)  # m/s², after the 0.4 s lag has settled
    late = (s["t"] > 9.0) & (s["t"] < 11.9)
    np.testing.assert_allclose(s["a"][late], -1.0, atol=0.05)


def _levelk_of(controller):
    """The level-k predictor inside an mpc-levelk controller (through fusion or periodic wrappers)."""
    p = controller.predictor
    for _ in range(5):
        if hasattr(p, "beliefs") and hasattr(p, "last_updates"):
            return p
        p = getattr(p, "levelk", None) or getattr(p, "predictor", None)
    raise AssertionError(f"no level-k predictor in {controller.predictor!r}")


def _log_belief_updates(controller) -> list:
    """Wrap the mpc-levelk controller's level-k predictor so every belief update is kept."""
    predictor = _levelk_of(controller)
    predict = predictor.predict
    log: list = []

    def logged(scene, targets=None, **kw):
        out = predict(scene, targets, **kw)
        log.extend(predictor.last_updates)
        return out

    predictor.predict = logged
    return log


def _cut_ins(res, ego_lane: int, within: float = 100.0) -> dict[int, float]:
    """Vehicles whose centre entered the truck's lane less than ``within`` m ahead of it: id → time."""
    out: dict[int, float] = {}
    ego_x = res.series["x"]
    for vid, rec in res.traffic.items():
        lane = np.floor(rec["y"] / LANE_W)
        for k in range(1, rec["x"].size):
            if lane[k] == ego_lane and lane[k - 1] != ego_lane and 0 < rec["x"][k] - ego_x[k] < within:
                out.setdefault(vid, float(rec["t"][k]))
    return out


@needs_sumo
def test_sumo_lane_change_model_cuts_in_and_reaches_the_predictor():
    """A car stuck behind a slow truck in the right lane overtakes into the truck's lane by SUMO's own
    lane-change model (LC2013, no script); the level-k predictor tracks it (belief updates computed)."""
    from scenarios.sumo import run_sumo_scenario

    sc = Scenario(
        title="sumo natural cut-in",
        description="LC2013 overtakes into the truck's lane",
        distance=2000.0,
        duration=12.0,
        road=RoadSpec(n_lanes=2, lane_width=LANE_W, speed_limit=27.8),
        ego=EgoSpec(lane=1, speed=21.0, set_speed=22.0),
        vehicles=(
            VehicleSpec(id=1, lane=1, x=230.0, v=21.0, desired_speed=21.0, lane_changes=False),
            VehicleSpec(
                id=2, lane=0, x=140.0, v=13.0, desired_speed=13.0, lane_changes=False, length=16.5, width=2.6
            ),
            VehicleSpec(id=3, lane=0, x=50.0, v=21.0, desired_speed=27.0, driver="level0"),
        ),
    )
    controller = build_controller(_levelk_spec())
    log = _log_belief_updates(controller)
    res = run_sumo_scenario(sc, controller, options=SimOptions(record_traffic=True))
    assert res.collision is None  # the run is time-limited (12 s), not distance-limited
    cut = _cut_ins(res, ego_lane=1)
    assert 3 in cut, "SUMO's car did not change into the truck's lane ahead of it"
    assert any(u.vehicle_id == 3 and u.time > cut[3] for u in log)  # still predicted after the cut-in
    assert sum(1 for u in log if u.vehicle_id == 3) >= 5


@pytest.mark.slow
@needs_sumo
def test_sumo_cut_ins_move_the_level_k_beliefs():
    """Dense SUMO-native traffic with assertive lane changers: vehicles cut in ahead of the truck and
    the level-k belief over the level of at least one of them moves off uniform."""
    from scenarios.sumo import run_sumo_scenario
    from scenarios.sumo.suite import load_sumo_suite

    sc = next(s for s in load_sumo_suite() if s.title == "SUMO: dense traffic, assertive lane changers")
    controller = build_controller(_levelk_spec())
    log = _log_belief_updates(controller)
    res = run_sumo_scenario(sc, controller, options=SimOptions(record_traffic=True, duration=14.0))
    assert res.collision is None
    cut = _cut_ins(res, ego_lane=sc.ego.lane)
    assert cut, "no SUMO vehicle cut in ahead of the truck"
    moved = {u.vehicle_id for u in log if max(u.belief) - min(u.belief) > 0.05}
    assert moved & set(cut), (cut, moved)
    assert all(abs(sum(u.belief) - 1.0) < 1e-9 for u in log)


@needs_sumo
def test_native_sumo_traffic_runs():
    from scenarios.sumo import run_sumo_scenario
    from scenarios.sumo.suite import SumoDemand, SumoScenario

    sc = SumoScenario(
        title="sumo native tiny",
        description="flows and a vTypeDistribution",
        distance=300.0,
        duration=18.0,
        road=RoadSpec(n_lanes=2, lane_width=LANE_W, speed_limit=27.8),
        ego=EgoSpec(lane=0, speed=20.0, set_speed=22.0),
        merge=MergeSpec(lane=1, end=250.0),
        sumo=SumoDemand(flow_per_lane=1400.0, ramp_flow=500.0, warmup=45.0, n_types=6),
    )
    res = run_sumo_scenario(sc, build_controller(ControllerSpec("cth")))
    m = res.metrics
    assert m["status"] == "ok", m
    assert m["n_vehicles"] >= 5
    assert np.mean(res.series["n_perceived"][:-1]) >= 1.0
    assert m["sumo_position_error_m"] < 1e-6
    assert math.isfinite(m["sumo_fuel_g"]) and m["sumo_fuel_g"] > 0
    assert 10.0 < float(units.l_per_100km(m["fuel_g"], m["distance_m"])) < 90.0


@needs_sumo
def test_cli_evaluate_sumo_reports_both_fuel_models(tmp_path, capsys):
    from scenarios.cli import main
    from scenarios.spec import write_scenarios

    path = write_scenarios(tmp_path / "one.toml", [_cut_in(duration=14.0, distance=250.0)])
    out = tmp_path / "out"
    status = main(
        ["evaluate", "--simulator", "sumo", "--scenario", str(path), "--controllers", "cth,mpc-cv",
         "--out", str(out), "--no-progress", "--set", "mpc-cv.time_gap=2.0"]
    )  # fmt: skip
    printed = capsys.readouterr().out
    assert status == 0
    assert "HBEFA4 L/100 km" in printed and "CIRCLES L/100 km" in printed
    doc = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert doc["provenance"]["controller_options"] == {"mpc-cv": {"time_gap": 2.0}}  # --set reaches SUMO runs
    summary = doc["sumo"]["summary"]
    assert summary["cth"]["project_fuel_l_per_100km"] > 0 and summary["cth"]["sumo_fuel_l_per_100km"] > 0
    # a short run: the kinetic-energy correction (against cth's final speed) can dominate mpc-cv's figure
    base = summary["cth"]["sumo_fuel_corr_g_total"]
    mine = summary["mpc-cv"]["sumo_fuel_corr_g_total"]
    np.testing.assert_allclose(
        summary["mpc-cv"]["sumo_saving_vs_cth_pct"], 100 * (1 - mine / base), rtol=1e-9
    )
    assert doc["sumo"]["emission_class"].startswith("HBEFA4/")
    with (out / "results.csv").open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert {"sumo_fuel_g", "sumo_fuel_saving_vs_cth_pct"} <= set(rows[0])
    assert "Fuel by two models" in (out / "report.md").read_text(encoding="utf-8")
    assert "Fuel by two models" in (out / "report.html").read_text(encoding="utf-8")


@needs_sumo
def test_traci_backend_gives_the_libsumo_result():
    """The traci fallback (a sumo process over a socket) runs the same simulation as libsumo."""
    from scenarios.sumo import SumoOptions, run_sumo_scenario

    pytest.importorskip("libsumo", reason="libsumo not importable: nothing to compare the fallback with")
    sc = _cut_in(duration=8.0, distance=150.0)
    runs = {
        backend: run_sumo_scenario(
            sc, build_controller(ControllerSpec("cth")), sumo_options=SumoOptions(backend=backend)
        )
        for backend in ("libsumo", "traci")
    }
    assert runs["traci"].metrics["sumo_backend"] == "traci"
    assert runs["libsumo"].metrics["sumo_backend"] == "libsumo"
    for key in ("x", "v", "gap", "sumo_fuel_rate"):
        np.testing.assert_allclose(runs["traci"].series[key], runs["libsumo"].series[key], atol=1e-9)


@needs_sumo
def test_stress_sweep_in_sumo_and_its_failures_replay(tmp_path):
    """`levelk-acc stress --simulator sumo`: the same drawn cases (the scripted cut-in, brake or cut-out
    applied in SUMO), every run recorded, the stress.json saying which simulator; a failing case's
    file replays in SUMO with the same outcome."""
    from scenarios.evaluate import evaluate
    from scenarios.spec import load_scenarios
    from scenarios.stress import run_stress

    # cases 5-7 of seed 0 are braking leads (tests/scenarios/test_stress.py pins the draw);
    # mpc-cv never brakes
    def factory(spec):
        if spec.name == "mpc-cv":
            from support.sim_support import ConstantController

            ctrl = ConstantController(accel=0.0)
            ctrl.name = spec.name
            return ctrl
        return build_controller(spec)

    res = run_stress(3, 0, ("cth", "mpc-cv"), tmp_path / "s", start=5, simulator="sumo", factory=factory)
    doc = json.loads((tmp_path / "s" / "stress.json").read_text())
    assert doc["simulator"] == "sumo" and doc["runs_finished"] == 6
    assert res.table["cth"]["collisions"] == 0 and res.table["cth"]["errors"] == 0
    assert res.table["mpc-cv"]["collisions"] >= 1  # SUMO's lead really brakes as the case says
    with (tmp_path / "s" / "failures" / "index.csv").open() as fh:
        hit = next(
            r for r in csv.DictReader(fh) if r["controller"] == "mpc-cv" and r["outcome"] == "collision"
        )
    row = next(r for r in res.rows if r["controller"] == "mpc-cv" and str(r["index"]) == hit["index"])
    scenarios = load_scenarios(tmp_path / "s" / "failures" / hit["file"])
    again = evaluate(scenarios, ["mpc-cv"], tmp_path / "r", factory=factory, report=False, simulator="sumo")
    assert again.rows[0]["status"] == "collision"
    assert again.rows[0]["collision_time_s"] == row["collision_time_s"]


@needs_sumo
def test_a_records_own_faults_apply_in_sumo_and_the_time_limit_is_restored():
    """A stress case's file carries its faults; SUMO runs them as the project's simulator does —
    perception faults through the shared Perception, solver faults through the MPC's own hooks — and
    a solver time limit still in force when the run ends is given back."""
    import dataclasses

    from scenarios.perception import FaultSpec
    from scenarios.sumo import run_sumo_scenario

    faults = (FaultSpec("dropout", 1.0, 2.0, vehicle=1), FaultSpec("solver_timeout", 3.0, 99.0, value=0.001))
    sc = dataclasses.replace(_cut_in(duration=5.0, distance=150.0), faults=faults)
    inner = build_controller(ControllerSpec("mpc-cv"))
    res = run_sumo_scenario(sc, inner)
    kinds = {f.kind for f in res.faults}
    assert {"dropout", "solver_timeout"} <= kinds, kinds
    assert inner.mpc.solver.time_limit_ms is None  # the run ended inside the window: restored


class _Recorder:
    """A cth controller that keeps every observation it is given (the road and grade the truck is told)."""

    def __init__(self):
        self.inner = build_controller(ControllerSpec("cth"))
        self.name = "cth"
        self.needs_true_future = False
        self.observations: list = []

    def reset(self):
        self.inner.reset()
        self.observations.clear()

    def step(self, obs):
        self.observations.append(obs)
        return self.inner.step(obs)


@needs_sumo
def test_sumo_tells_the_truck_the_merge_lane_end():
    """In SUMO, as in the project's simulator, the truck's perception (and so its predictor) is told
    where the ramp lane ends, in the run's own frame."""
    from scenarios.sumo import run_sumo_scenario
    from scenarios.sumo.suite import SumoDemand, SumoScenario

    # a record: the truck starts at the record's x = 0, so the lane end is the record's own
    sc = dataclasses.replace(_cut_in(duration=3.0, distance=150.0), merge=MergeSpec(lane=0, end=400.0))
    rec = _Recorder()
    res = run_sumo_scenario(sc, rec)
    assert res.collision is None
    road = rec.observations[0].scene.road
    np.testing.assert_allclose(road.lane_ends[0], 400.0, atol=1e-6)
    assert math.isinf(road.lane_ends[1]) and math.isinf(road.lane_ends[2])

    # SUMO-native traffic: the truck's start is chosen at run time, the lane end moves with it
    native = SumoScenario(
        title="sumo native merge",
        description="flows and a lane drop",
        distance=200.0,
        duration=2.0,
        road=RoadSpec(n_lanes=2, lane_width=LANE_W, speed_limit=27.8),
        ego=EgoSpec(lane=1, speed=20.0, set_speed=22.0),
        merge=MergeSpec(lane=0, end=600.0),
        sumo=SumoDemand(flow_per_lane=900.0, ramp_flow=300.0, warmup=20.0, n_types=4),
    )
    rec = _Recorder()
    res = run_sumo_scenario(native, rec)
    assert res.collision is None
    end = rec.observations[0].scene.road.lane_ends[0]
    # the truck joins within ±150 m of SumoOptions.native_insert_at, the lane ends 600 m past that point
    assert 600.0 - 150.0 - 1e-6 <= end <= 600.0 + 150.0 + 1e-6
    assert math.isinf(rec.observations[0].scene.road.lane_ends[1])


@needs_sumo
def test_sumo_drives_the_truck_on_the_scenarios_grade():
    """The controller and the plant get the scenario's grade at the truck's position, as in the
    project's simulator (SUMO's own network stays flat: only its HBEFA fuel figure ignores the grade)."""
    from scenarios.sim import grade_at
    from scenarios.sumo import run_sumo_scenario

    sc = dataclasses.replace(_cut_in(duration=3.0, distance=150.0), grade_profile=((0.0, 0.0), (100.0, 0.02)))
    rec = _Recorder()
    res = run_sumo_scenario(sc, rec)
    assert res.collision is None
    for obs in rec.observations:
        np.testing.assert_allclose(obs.grade, grade_at(sc.grade_profile, obs.scene.ego.x), atol=1e-12)
    # each 10 ms plant substep integrates on the grade where it starts
    fine = res.fine
    np.testing.assert_allclose(fine["grade"][1:], [grade_at(sc.grade_profile, x) for x in fine["x"][:-1]])
    assert res.series["grade"][-1] > 0.0
