"""Sensor model and fault-injection records: what the perception and the fault injection are asked to do.

:class:`PerceptionConfig` is the sensor model (range, Gaussian noise, dropouts, latency, plausibility
limits); :class:`FaultSpec` a scripted fault over a time window (a vehicle vanishing, NaN or absurd
values, extra latency, a failing controller or solver); :class:`FaultRecord` a fault seen during a
run. They travel in scenario files (:mod:`scenarios.spec.io`); the sensor model that acts on them is
:class:`scenarios.perception.Perception`, the controller and solver faults are the simulator's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle_models.config import require

__all__ = [
    "CONTROLLER_FAULTS",
    "FAULT_KINDS",
    "FIELDS",
    "PERCEPTION_FAULTS",
    "SOLVER_FAULTS",
    "FaultRecord",
    "FaultSpec",
    "PerceptionConfig",
]

# Perception faults act on the object list; controller and solver faults are handled by the simulator.
PERCEPTION_FAULTS = ("dropout", "nan", "absurd", "latency")
CONTROLLER_FAULTS = ("controller_error", "controller_timeout")
# Solver faults reach inside an MPC controller (its ``fail_next`` / ``set_time_limit`` hooks): the
# controller's own fallback answers them, not the simulator's safe braking.
SOLVER_FAULTS = ("solver_failure", "solver_random_failure", "solver_timeout")
FAULT_KINDS: tuple[str, ...] = PERCEPTION_FAULTS + CONTROLLER_FAULTS + SOLVER_FAULTS
FIELDS = ("x", "y", "v", "a", "vy")


@dataclass(frozen=True)
class FaultSpec:
    """A fault injected over ``[start, end)`` s.

    ``dropout``: ``vehicle`` vanishes from perception. ``nan``: its ``field`` (x, y, v, a or vy) reads NaN.
    ``absurd``: its ``field`` reads ``value``. ``latency``: the object list is ``int(value)`` cycles
    old. ``controller_error``: the controller's step raises (the simulator's safe braking takes
    over). ``controller_timeout``: its command arrives too late to be used (the simulator holds the
    last command, then brakes). ``solver_failure``: the controller's MPC solve fails every cycle
    (``fail_next``); ``solver_random_failure``: it fails with probability ``value`` per cycle (drawn
    from the run's seed); ``solver_timeout``: the MPC's solve time limit is ``value`` ms
    (``set_time_limit``; its own timeout check rejects a slower solve). A controller without these
    hooks (``cth``) is unaffected and the fault is recorded as not applied. ``vehicle`` = -1 means
    every traffic vehicle.
    """

    kind: str
    start: float  # s
    end: float  # s
    vehicle: int = -1
    field: str = "v"
    value: float = 0.0

    def __post_init__(self) -> None:
        owner = f"FaultSpec[{self.kind}]"
        require(self.kind in FAULT_KINDS, "FaultSpec", "kind", f"one of {', '.join(FAULT_KINDS)}")
        require(math.isfinite(self.start) and math.isfinite(self.end), owner, "start/end", "finite")
        require(0 <= self.start < self.end, owner, "start/end", "0 ≤ start < end")
        require(self.field in FIELDS, owner, "field", f"one of {', '.join(FIELDS)}")
        if self.kind == "latency":
            require(1 <= self.value <= 100, owner, "value", "a latency of 1–100 cycles")
        elif self.kind == "absurd":
            require(not math.isnan(self.value), owner, "value", "a number")
        elif self.kind == "solver_random_failure":
            require(0 < self.value <= 1, owner, "value", "a failure probability in (0, 1]")
        elif self.kind == "solver_timeout":
            require(math.isfinite(self.value) and self.value > 0, owner, "value", "a time limit > 0 ms")

    def active(self, t: float) -> bool:
        return self.start <= t < self.end

    def applies_to(self, vehicle_id: int) -> bool:
        return self.vehicle < 0 or self.vehicle == vehicle_id


@dataclass(frozen=True)
class FaultRecord:
    """A fault seen during a run: time (s), kind, vehicle (-1 = none) and what happened."""

    time: float
    kind: str
    vehicle: int = -1
    detail: str = ""


@dataclass(frozen=True)
class PerceptionConfig:
    """Sensor model (SI). Defaults: an ideal sensor with a 200 m forward, 80 m rear range."""

    range_ahead: float = 200.0  # m, front bumper to front bumper
    range_behind: float = 80.0  # m
    range_lateral: float = 9.0  # m, centre to centre (about two lanes each side)
    position_noise: float = 0.0  # m, σ of the longitudinal position
    lateral_noise: float = 0.0  # m, σ of the lateral position
    speed_noise: float = 0.0  # m/s, σ
    accel_noise: float = 0.0  # m/s², σ
    lateral_speed_noise: float = 0.0  # m/s, σ
    dropout_probability: float = 0.0  # per vehicle and cycle
    latency_cycles: int = 0  # control cycles
    max_plausible_speed: float = 70.0  # m/s, above this an object is rejected
    max_plausible_accel: float = 15.0  # m/s², |a| above this an object is rejected

    def __post_init__(self) -> None:
        for name in (
            "range_ahead",
            "range_behind",
            "range_lateral",
            "max_plausible_speed",
            "max_plausible_accel",
        ):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, "PerceptionConfig", name, "positive")
        for name in ("position_noise", "lateral_noise", "speed_noise", "accel_noise", "lateral_speed_noise"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, "PerceptionConfig", name, "≥ 0")
        require(0 <= self.dropout_probability <= 1, "PerceptionConfig", "dropout_probability", "in [0, 1]")
        require(0 <= self.latency_cycles <= 100, "PerceptionConfig", "latency_cycles", "in [0, 100]")

    @property
    def noisy(self) -> bool:
        return any(
            getattr(self, n) > 0
            for n in (
                "position_noise",
                "lateral_noise",
                "speed_noise",
                "accel_noise",
                "lateral_speed_noise",
                "dropout_probability",
            )
        )
