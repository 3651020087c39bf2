"""Fault injection end to end with the product's controllers: solver failure and timeout, a neighbour
vanishing and reappearing, NaN and absurd values, realistic sensor noise, perception latency. The loop
keeps running, the fallback is used where it must be, and every fault is in the run's metrics."""

from __future__ import annotations

import collections

import numpy as np
import pytest

from acc_mpc import make_controller
from scenarios.perception import FaultSpec, PerceptionConfig
from scenarios.sim import SimOptions, run_scenario
from scenarios.spec import (
    EgoSpec,
    EventSpec,
    RoadSpec,
    Scenario,
    VehicleSpec,
    load_scenarios,
    write_scenarios,
)
from scenarios.stress import REALISTIC_SENSOR

DT = 0.05


def _following(duration: float = 8.0, **kw) -> Scenario:
    """The truck follows a car 40 m ahead that brakes at 3 m/s² for 2 s at t = 4 s; a car beside."""
    base = dict(
        title="following",
        description="fault injection test",
        distance=5000.0,
        duration=duration,
        road=RoadSpec(n_lanes=3),
        ego=EgoSpec(lane=1, speed=20.0, set_speed=20.0),
        vehicles=(
            VehicleSpec(id=1, lane=1, x=44.5, v=20.0, lane_changes=False),
            VehicleSpec(id=2, lane=2, x=20.0, v=21.0, lane_changes=False),
        ),
        events=(EventSpec(time=4.0, vehicle=1, kind="brake", decel=3.0, duration=2.0),),
    )
    base.update(kw)
    return Scenario(**base)


def _cut_in(duration: float = 9.0) -> Scenario:
    return Scenario(
        title="cut-in",
        description="a car cuts in 25 m ahead over 3 s from t = 1 s",
        distance=5000.0,
        duration=duration,
        road=RoadSpec(n_lanes=3),
        ego=EgoSpec(lane=1, speed=22.0, set_speed=22.0),
        vehicles=(VehicleSpec(id=3, lane=2, x=30.0, v=20.0, desired_speed=20.0, lane_changes=False),),
        events=(EventSpec(time=1.0, vehicle=3, kind="lane_change", direction="right", duration=3.0),),
    )


class Recording:
    """Wraps a controller and keeps every Command's fallback reason (None when the plan was solved)."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.needs_true_future = inner.needs_true_future
        self.reasons: list[str | None] = []

    def reset(self):
        self.inner.reset()
        self.reasons = []

    def step(self, obs):
        cmd = self.inner.step(obs)
        self.reasons.append(cmd.fallback)
        return cmd

    def __getattr__(self, name):  # fail_next / set_time_limit reach the real controller
        return getattr(self.inner, name)


def _kinds(result) -> collections.Counter:
    return collections.Counter(f.kind for f in result.faults)


def _window(result, start: float, end: float) -> np.ndarray:
    t = result.series["t"][:-1]
    return (t >= start - 1e-9) & (t < end - 1e-9)


def test_solver_failure_uses_the_mpc_fallback_and_the_loop_goes_on():
    ctrl = Recording(make_controller("mpc-cv"))
    opts = SimOptions(faults=(FaultSpec("solver_failure", 2.0, 3.0),))
    r = run_scenario(_following(), ctrl, options=opts)
    inside = _window(r, 2.0, 3.0)
    assert inside.sum() == 20
    reasons = np.array(ctrl.reasons, dtype=object)
    assert all("injected solver failure" in s for s in reasons[inside])
    # a recent solved plan exists: the MPC flies it (shifted) rather than braking blind
    assert "shifted previous plan" in reasons[inside][0]
    assert not any(s is not None and "injected" in s for s in reasons[~inside])
    assert r.series["fallback"][:-1][inside].all()
    assert _kinds(r)["solver_failure"] == 20 and "solver_failure:20" in r.metrics["fault_kinds"]
    assert not r.metrics["collision"] and r.series["t"][-1] == pytest.approx(8.0)


def test_solver_timeout_goes_through_the_solvers_own_time_limit_and_is_restored():
    inner = make_controller("mpc-cv")
    ctrl = Recording(inner)
    opts = SimOptions(faults=(FaultSpec("solver_timeout", 1.0, 1.5, value=0.001),))
    r = run_scenario(_following(duration=4.0), ctrl, options=opts)
    inside = _window(r, 1.0, 1.5)
    reasons = np.array(ctrl.reasons, dtype=object)
    assert all("timeout" in s for s in reasons[inside])  # the solver's own check: "timeout (x ms > …)"
    assert _kinds(r)["solver_timeout"] == inside.sum() == 10
    after = _window(r, 1.6, 4.0)
    assert not any(s is not None and "timeout" in s for s in reasons[after])
    assert inner.mpc.solver.time_limit_ms is None  # the configured limit is back


def test_random_solver_failures_are_seeded():
    def run(seed):
        ctrl = Recording(make_controller("mpc-cv"))
        opts = SimOptions(duration=3.0, faults=(FaultSpec("solver_random_failure", 0.5, 2.5, value=0.5),))
        r = run_scenario(_following(), ctrl, seed=seed, options=opts)
        return [s is not None and "random" in s for s in ctrl.reasons], r

    a, ra = run(0)
    b, _ = run(0)
    c, _ = run(1)
    assert a == b and a != c
    assert 5 <= sum(a) <= 35  # about half of the 40 cycles in the window
    assert _kinds(ra)["solver_random_failure"] == sum(a)


def test_solver_faults_do_not_apply_to_a_controller_without_a_solver():
    opts = SimOptions(duration=3.0, faults=(FaultSpec("solver_failure", 0.5, 2.0),))
    r = run_scenario(_following(), make_controller("cth"), options=opts)
    assert r.metrics["fallbacks"] == 0
    (rec,) = [f for f in r.faults if f.kind == "solver_failure"]
    assert "not applied" in rec.detail


def test_controller_error_and_timeout_with_the_mpc():
    faults = (FaultSpec("controller_error", 1.0, 1.5), FaultSpec("controller_timeout", 2.0, 2.3))
    r = run_scenario(_following(duration=4.0), make_controller("mpc-cv"), options=SimOptions(faults=faults))
    k = _kinds(r)
    assert k["controller_error"] == 10 and k["controller_timeout"] == 6
    cmd = r.series["a_cmd"][:-1]
    assert np.all(cmd[_window(r, 1.0, 1.5)] == -SimOptions().fallback_decel)
    assert r.metrics["fallbacks"] >= 16 and not r.metrics["collision"]


@pytest.mark.parametrize("name", ["mpc-cv", "mpc-levelk"])
def test_a_neighbour_vanishing_during_its_cut_in_and_reappearing(name):
    if name == "mpc-levelk":
        from scenarios.controllers import make_levelk_predictor

        ctrl = make_controller(name, predictor=make_levelk_predictor(None))
    else:
        ctrl = make_controller(name)
    opts = SimOptions(faults=(FaultSpec("dropout", 1.5, 2.5, vehicle=3),))
    r = run_scenario(_cut_in(), ctrl, options=opts)
    assert _kinds(r)["dropout"] == 20
    n = r.series["n_perceived"][:-1]
    assert np.all(n[_window(r, 1.5, 2.5)] == 0) and np.all(n[_window(r, 2.5, 9.0)] == 1)
    assert not r.metrics["collision"] and r.metrics["min_gap_m"] > 2.0
    assert r.series["t"][-1] == pytest.approx(9.0)


@pytest.mark.parametrize(
    ("spec", "kind"),
    [
        (FaultSpec("nan", 4.0, 4.5, vehicle=1, field="x"), "perception_invalid"),
        (FaultSpec("nan", 4.0, 4.5, vehicle=1, field="vy"), "perception_invalid"),
        (FaultSpec("absurd", 4.0, 4.5, vehicle=1, field="v", value=500.0), "perception_implausible"),
        (FaultSpec("absurd", 4.0, 4.5, vehicle=1, field="a", value=-80.0), "perception_implausible"),
    ],
)
def test_nan_and_absurd_values_are_dropped_and_recorded(spec, kind):
    r = run_scenario(_following(), make_controller("mpc-cv"), options=SimOptions(faults=(spec,)))
    assert _kinds(r)[kind] == 10
    assert not r.metrics["collision"] and r.series["t"][-1] == pytest.approx(8.0)


def test_an_absurd_position_that_passes_plausibility_is_survived():
    # x = 10 km ahead is finite and plausible in speed: the lead seems to vanish beyond sensor range
    spec = FaultSpec("absurd", 4.0, 4.6, vehicle=1, field="x", value=1e4)
    r = run_scenario(_following(), make_controller("mpc-cv"), options=SimOptions(faults=(spec,)))
    assert not r.metrics["collision"] and r.metrics["min_gap_m"] > 5.0


@pytest.mark.parametrize("name", ["mpc-cv", "mpc-levelk"])
def test_realistic_sensor_noise(name):
    if name == "mpc-levelk":
        from scenarios.controllers import make_levelk_predictor

        ctrl = make_controller(name, predictor=make_levelk_predictor(None))
    else:
        ctrl = make_controller(name)
    r = run_scenario(_cut_in(), ctrl, options=SimOptions(perception=REALISTIC_SENSOR))
    assert not r.metrics["collision"] and r.metrics["min_gap_m"] > 2.0
    assert np.all(np.isfinite(r.series["a_cmd"][:-1]))


@pytest.mark.parametrize("cycles", [1, 4])
def test_perception_latency_of_several_cycles(cycles):
    opts = SimOptions(perception=PerceptionConfig(latency_cycles=cycles))
    r = run_scenario(_following(duration=7.0), make_controller("mpc-cv"), options=opts)
    assert not r.metrics["collision"] and r.metrics["min_gap_m"] > 5.0
    extra = SimOptions(faults=(FaultSpec("latency", 4.0, 5.0, value=cycles + 2),))
    r2 = run_scenario(_following(duration=7.0), make_controller("mpc-cv"), options=extra)
    assert _kinds(r2)["latency"] == 20 and not r2.metrics["collision"]


def test_faults_and_sensor_in_a_scenario_file_replay_exactly(tmp_path):
    faults = (
        FaultSpec("solver_failure", 2.0, 2.5),
        FaultSpec("dropout", 3.0, 3.5, vehicle=1),
        FaultSpec("nan", 4.0, 4.2, vehicle=1, field="v"),
    )
    sensor = PerceptionConfig(position_noise=0.25, speed_noise=0.15, latency_cycles=1)
    sc = _following(duration=6.0, faults=faults, perception=sensor)
    (back,) = load_scenarios(write_scenarios(tmp_path / "case.toml", [sc]))
    assert back == sc
    from_file = run_scenario(back, make_controller("mpc-cv"))
    from_options = run_scenario(
        _following(duration=6.0),
        make_controller("mpc-cv"),
        options=SimOptions(faults=faults, perception=sensor),
    )
    np.testing.assert_array_equal(from_file.series["a_cmd"], from_options.series["a_cmd"])
    assert from_file.metrics["fault_kinds"] == from_options.metrics["fault_kinds"]
    assert {"solver_failure", "dropout", "perception_invalid"} <= set(_kinds(from_file))
