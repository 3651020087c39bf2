"""Emergency braking outside the optimisation: a lead braking harder than the MPC's safety rows
assume (7.8 m/s² against 5 m/s²) in a case the stress sweep's criterion calls survivable (full
braking at 5 m/s² after 0.55 s keeps 2 m). Without the override the comfort-limited plan brakes too
late (stress case 25 of seed 0 collided for every MPC controller); with it, no collision."""

from __future__ import annotations

import pytest

from acc_mpc import make_controller
from acc_mpc.config import MPCConfig
from acc_mpc.mpc import emergency_decel
from scenarios.sim import run_scenario
from scenarios.spec import EgoSpec, EventSpec, RoadSpec, Scenario, VehicleSpec
from vehicle_models.scene import VehicleState


def _hard_brake() -> Scenario:
    return Scenario(
        title="lead brakes at 7.8 m/s²",
        description="stress case 25 of seed 0, reduced to the truck and its lead",
        distance=5000.0,
        duration=14.0,
        road=RoadSpec(n_lanes=3, speed_limit=27.0),
        ego=EgoSpec(lane=1, speed=25.08, set_speed=25.0),
        vehicles=(VehicleSpec(id=1, lane=1, x=58.07, v=25.09, lane_changes=False),),
        events=(EventSpec(time=3.24, vehicle=1, kind="brake", decel=7.83, duration=5.64),),
    )


@pytest.mark.parametrize("on", [False, True])
def test_a_lead_braking_beyond_the_plan_is_survived_only_with_emergency_braking(on):
    ctrl = make_controller("mpc-cv", emergency_braking=on)
    run = run_scenario(_hard_brake(), ctrl)
    assert (run.collision is None) == on, run.collision
    if on:
        assert run.metrics["min_gap_m"] > 0.5


def test_emergency_decel_by_hand():
    cfg = MPCConfig()
    ego = VehicleState(0, 0.0, 5.55, 1, 25.0, length=16.5, width=2.55)
    calm = VehicleState(1, 60.0, 5.55, 1, 25.0, a=0.0)
    assert emergency_decel(ego, [calm], cfg) < cfg.comfort.decel(25.0)  # a lead at speed: no emergency
    braking = calm.with_(a=-7.8)
    room = 60.0 - 4.5 + 25.0**2 / (2 * 7.8) - cfg.safety_margin - 25.0 * cfg.safety_reaction_time
    expected = min(25.0**2 / (2 * room), cfg.ego_safe_decel)
    assert emergency_decel(ego, [braking], cfg) == pytest.approx(expected)
    stopped = VehicleState(1, 30.0, 5.55, 1, 0.0)  # a stopped car 30 m ahead: full braking
    assert emergency_decel(ego, [stopped], cfg) == cfg.ego_safe_decel
    assert emergency_decel(ego, [], cfg) == 0.0
    assert emergency_decel(ego.with_(v=0.0), [stopped], cfg) == 0.0  # standing still: nothing to brake
