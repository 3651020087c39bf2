"""The options of a closed-loop run (:class:`SimOptions`) and the road grade along a scenario.

Both worlds (the project's traffic, :mod:`scenarios.sim.traffic_world`, and SUMO's,
:mod:`scenarios.sumo`) run under the same options; the limits the loop applies to every run
(:data:`MAX_COMMAND`, :data:`LEADER_RANGE`, :data:`ORACLE_CHECK_HORIZON`) live here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from scenarios.perception import FaultSpec, PerceptionConfig
from scenarios.traffic import TrafficConfig
from vehicle_models.config import require
from vehicle_models.truck import TruckParams

__all__ = ["LEADER_RANGE", "MAX_COMMAND", "ORACLE_CHECK_HORIZON", "SimOptions", "grade_at"]

ORACLE_CHECK_HORIZON = 5.0  # s, the look-ahead whose error is reported as oracle_future_err_m
MAX_COMMAND = (-12.0, 6.0)  # m/s², a finite command outside this is absurd: recorded and clipped
LEADER_RANGE = 250.0  # m, a vehicle farther ahead is not "the leader" for the safety metrics


@dataclass(frozen=True)
class SimOptions:
    """Options of a run (SI). ``duration``/``distance`` override the scenario's (tests use short runs)."""

    dt: float = 0.05  # s, control period
    plant_substep: float = 0.01  # s, truck integration step
    duration: float | None = None  # s
    distance: float | None = None  # m
    oracle_horizon: float = 6.0  # s, ≥ the MPC horizon (5 s); sampled beyond it at constant speed
    oracle_refresh: float = 0.5  # s
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    faults: tuple[FaultSpec, ...] = ()
    fallback_decel: float = 3.0  # m/s², the simulator's safe braking when the controller fails
    timeout_hold_cycles: int = 2  # a late command holds the previous one this many cycles, then brakes
    stop_on_collision: bool = True
    record_traffic: bool = False  # keep every vehicle's true trajectory in RunResult.traffic
    truck: TruckParams = field(default_factory=TruckParams)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)

    def __post_init__(self) -> None:
        require(math.isfinite(self.dt) and 0.001 <= self.dt <= 1.0, "SimOptions", "dt", "in [0.001, 1] s")
        steps = self.dt / self.plant_substep
        require(
            self.plant_substep > 0 and abs(steps - round(steps)) < 1e-6,
            "SimOptions",
            "plant_substep",
            "a positive divisor of dt",
        )
        for name in ("duration", "distance"):
            value = getattr(self, name)
            if value is not None:
                require(math.isfinite(value) and value > 0, "SimOptions", name, "positive")
        require(self.oracle_horizon > 0 and self.oracle_refresh > 0, "SimOptions", "oracle_*", "positive")
        require(0 < self.fallback_decel <= 10, "SimOptions", "fallback_decel", "in (0, 10] m/s²")
        require(self.timeout_hold_cycles >= 0, "SimOptions", "timeout_hold_cycles", "≥ 0")
        object.__setattr__(self, "faults", tuple(self.faults))


def grade_at(profile: tuple[tuple[float, float], ...], x: float) -> float:
    """Road grade (rad) at position ``x`` (m) of a piecewise-linear profile, constant beyond its ends."""
    if not profile:
        return 0.0
    if len(profile) == 1:
        return profile[0][1]
    pos = [p for p, _ in profile]
    return float(np.interp(x, pos, [g for _, g in profile]))
