"""Longitudinal dynamics of a loaded Class 8 tractor-trailer: the plant the controllers drive.

The plant is deliberately richer than any controller's internal model (../shared/STYLE.md):

* resistances: aerodynamic drag ``½·ρ·Cd·A·v²``, rolling resistance ``m·g·Crr·cos θ`` and grade
  ``m·g·sin θ``;
* a drive-force limit ``F ≤ min(F_traction, P_max / v)`` (a loaded truck is power-limited: it cannot
  accelerate at 2 m/s² at highway speed), and a service-brake limit;
* first-order actuator lag ``τ`` on the longitudinal force and a pure dead time (engine and brake
  response, CAN latency);
* integrated with a fixed internal step (10 ms by default) finer than the 50 ms control cycle.

The controller commands a *net* acceleration ``a_cmd``; the truck's low-level controller converts it to
a force demand ``m_eff·a_cmd + F_resist(v, θ)``, which is clipped to what the powertrain and brakes can
deliver and then passes through the dead time and the lag.

Default parameters and where they come from (../shared/REFERENCES.md):

* ``mass = 25,104 kg`` — the CIRCLES Class 8 test mass, so the evaluation fuel model applies unchanged.
* ``cd_a = 6.0 m²`` (Cd·A range 5.5–7.8 m² for Class 8), ``crr = 0.006`` (range 0.005–0.007),
  ``air_density = 1.2 kg/m³``, rotating-mass factor 1.04 (VT-CPFM's ``1.04·m·a``).
* ``max_power = 210 kW`` at the wheels: chosen so that the feasible acceleration matches the CIRCLES
  model's ``a_max`` (0.29 vs 0.32 m/s² at 20 m/s, 0.18 vs 0.17 m/s² at 25 m/s on the flat).
* ``max_traction_force = 60 kN`` — the CIRCLES low-speed bound ``b1 = 2.42 m/s²`` times the mass.
* ``max_brake_decel = 5.0 m/s²`` — FMVSS 121 asks a loaded tractor-trailer to stop from 60 mph
  within 250 ft, an average of 4.7 m/s².
* ``actuator_lag = 0.4 s``, ``dead_time = 0.1 s`` — typical of heavy-vehicle engine and pneumatic
  brake response; the constant-time-gap string-stability rule ``h > 2·(delay + lag) = 1.0 s`` is
  met by the project's default 1.8 s time gap.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from vehicle_models.config import require
from vehicle_models.units import GRAVITY

__all__ = ["TruckParams", "TruckPlant", "TruckState"]


@dataclass(frozen=True)
class TruckParams:
    """Physical parameters of the truck (SI). See the module docstring for sources."""

    mass: float = 25_104.0  # kg
    inertia_factor: float = 1.04  # rotating-mass factor, –
    cd_a: float = 6.0  # m², drag coefficient × frontal area
    crr: float = 0.006  # –, rolling-resistance coefficient
    air_density: float = 1.2  # kg/m³
    max_power: float = 210_000.0  # W, at the wheels
    max_traction_force: float = 60_000.0  # N
    max_brake_decel: float = 5.0  # m/s², service-brake limit on the net deceleration
    actuator_lag: float = 0.4  # s, first-order time constant of the force
    dead_time: float = 0.1  # s, pure delay between command and actuator
    length: float = 16.5  # m, tractor + 53 ft trailer
    width: float = 2.6  # m
    min_power_speed: float = 1.0  # m/s, below this the power limit is evaluated at this speed

    def __post_init__(self) -> None:
        for name in (
            "mass",
            "inertia_factor",
            "cd_a",
            "air_density",
            "max_power",
            "max_traction_force",
            "max_brake_decel",
            "length",
            "width",
            "min_power_speed",
        ):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, "TruckParams", name, f"positive, got {value}")
        for name in ("crr", "actuator_lag", "dead_time"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, "TruckParams", name, f"≥ 0, got {value}")
        require(self.inertia_factor >= 1.0, "TruckParams", "inertia_factor", "≥ 1")

    @property
    def effective_mass(self) -> float:
        """Mass including rotating parts, kg."""
        return self.mass * self.inertia_factor

    def resistance_force(self, v: ArrayLike, grade: ArrayLike = 0.0):
        """Drag + rolling + grade force (N) opposing motion at speed ``v`` (m/s) on ``grade`` (rad).

        Rolling resistance fades in over the first 0.1 m/s so a stopped truck is not pushed backwards.
        """
        v = np.maximum(np.asarray(v, dtype=float), 0.0)
        grade = np.asarray(grade, dtype=float)
        drag = 0.5 * self.air_density * self.cd_a * v * v
        rolling = self.mass * GRAVITY * self.crr * np.cos(grade) * np.minimum(v / 0.1, 1.0)
        gravity = self.mass * GRAVITY * np.sin(grade)
        out = drag + rolling + gravity
        return float(out) if out.ndim == 0 else out

    def max_drive_force(self, v: ArrayLike):
        """Largest tractive force (N) at speed ``v`` (m/s): ``min(F_traction, P_max / v)``."""
        v = np.maximum(np.asarray(v, dtype=float), self.min_power_speed)
        out = np.minimum(self.max_traction_force, self.max_power / v)
        return float(out) if out.ndim == 0 else out

    def max_acceleration(self, v: ArrayLike, grade: ArrayLike = 0.0):
        """Feasible net acceleration (m/s²) at full power at speed ``v`` on ``grade``."""
        out = (np.asarray(self.max_drive_force(v)) - self.resistance_force(v, grade)) / self.effective_mass
        return float(out) if np.ndim(out) == 0 else out

    def max_deceleration(self, v: ArrayLike, grade: ArrayLike = 0.0):
        """Largest net deceleration (m/s², positive) the brakes give (the service-brake limit)."""
        v = np.asarray(v, dtype=float)
        out = np.full_like(v, self.max_brake_decel, dtype=float)
        return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class TruckState:
    """Truck state after a step: position (m), speed (m/s), net acceleration (m/s²), actuator force
    (N, positive = drive, negative = brake) and the drive power at the wheels (W)."""

    x: float
    v: float
    a: float
    force: float
    power: float


class TruckPlant:
    """The simulated truck. ``reset`` places it, ``step`` advances it by one control period.

    Parameters
    ----------
    params
        Physical parameters.
    substep
        Internal integration step, s (must divide the control period; default 10 ms).
    """

    def __init__(self, params: TruckParams | None = None, substep: float = 0.01) -> None:
        self.params = params or TruckParams()
        require(math.isfinite(substep) and substep > 0, "TruckPlant", "substep", "positive")
        self.substep = substep
        self._queue: deque[float] = deque()
        self._grade = 0.0
        self._constants_of: TruckParams | None = None
        self._trig_grade = math.nan  # never equal: the first call computes cos and sin
        self._trig = (1.0, 0.0)
        self._lag_key: tuple[float, float] | None = None
        self._lag_alpha = 1.0
        self.reset(0.0, 0.0)

    def reset(self, x: float, v: float, a: float = 0.0, grade: float = 0.0) -> TruckState:
        """Place the truck at ``x`` (m) with speed ``v`` (m/s) in steady state with acceleration
        ``a`` (m/s²): the actuator already delivers the force that ``a`` needs."""
        for name, value in (("x", x), ("v", v), ("a", a), ("grade", grade)):
            if not math.isfinite(value):
                raise ValueError(f"TruckPlant.reset: {name} must be finite, got {value}")
        if v < 0:
            raise ValueError(f"TruckPlant.reset: v must be ≥ 0, got {v}")
        p = self.params
        self._x, self._v = float(x), float(v)
        self._grade = float(grade)
        resist = self._resist(self._v, self._grade)
        self._force = self._clip_force(p.effective_mass * a + resist, self._v, resist)
        n_delay = int(round(p.dead_time / self.substep))
        self._queue = deque([self._force] * n_delay, maxlen=n_delay if n_delay else None)
        self.time = 0.0
        return self.state

    def _constants(self) -> tuple[float, float, float, float]:
        """``(½·ρ·cdA, m·g, crr, m_eff)`` of the current params (recomputed only when they change),
        each the very product :meth:`_resist` used to evaluate inline (the same numbers)."""
        p = self.params
        if self._constants_of is not p:
            self._k = (0.5 * p.air_density * p.cd_a, p.mass * GRAVITY, p.crr, p.effective_mass)
            self._constants_of = p
        return self._k

    def _resist(self, v: float, grade: float) -> float:
        """Scalar :meth:`TruckParams.resistance_force` (the plant's hot path: plain floats, no NumPy;
        the grade's cosine and sine kept while the grade stays the same)."""
        k_drag, mg, crr, _ = self._constants()
        if grade != self._trig_grade:
            self._trig = (math.cos(grade), math.sin(grade))
            self._trig_grade = grade
        cos_g, sin_g = self._trig
        v = v if v > 0.0 else 0.0
        fade = v / 0.1 if v < 0.1 else 1.0
        return k_drag * v * v + mg * (crr * cos_g * fade + sin_g)

    def _clip_force(self, demand: float, v: float, resist: float) -> float:
        p = self.params
        vp = v if v > p.min_power_speed else p.min_power_speed
        upper = min(p.max_traction_force, p.max_power / vp)
        # The brake limit is on the net deceleration; resistances add to it, so the brake force itself
        # is bounded by m·b_max minus what drag and rolling already provide.
        lower = min(-p.mass * p.max_brake_decel + resist, 0.0)
        return float(min(max(demand, lower), upper))

    @property
    def state(self) -> TruckState:
        p = self.params
        a = (self._force - self._resist(self._v, self._grade)) / p.effective_mass
        if self._v <= 0.0 and a < 0.0:
            a = 0.0  # standing still: the brakes hold, nothing pushes the truck backwards
        return TruckState(self._x, self._v, float(a), self._force, max(self._force, 0.0) * self._v)

    def step(self, a_cmd: float, dt: float, grade: float = 0.0) -> TruckState:
        """Apply the net-acceleration command ``a_cmd`` (m/s²) for ``dt`` seconds on ``grade`` (rad).

        A non-finite command is a bug in the caller and raises ``ValueError`` (the simulator turns it
        into the controller's fallback before it gets here).
        """
        if not math.isfinite(a_cmd):
            raise ValueError(f"TruckPlant.step: a_cmd must be finite, got {a_cmd}")
        if not (dt > 0):
            raise ValueError(f"TruckPlant.step: dt must be positive, got {dt}")
        p = self.params
        self._grade = float(grade)
        n = max(1, int(round(dt / self.substep)))
        h = dt / n
        if self._lag_key != (h, p.actuator_lag):  # the same substep every call: computed once
            self._lag_alpha = 1.0 - math.exp(-h / p.actuator_lag) if p.actuator_lag > 0 else 1.0
            self._lag_key = (h, p.actuator_lag)
        alpha = self._lag_alpha
        m_eff = self._constants()[3]
        for _ in range(n):
            resist = self._resist(self._v, grade)
            demand = self._clip_force(m_eff * a_cmd + resist, self._v, resist)
            if self._queue.maxlen:
                delayed = self._queue[0]
                self._queue.append(demand)  # maxlen drops the oldest
            else:
                delayed = demand
            # exact first-order lag over the substep for a piecewise-constant demand
            self._force += alpha * (delayed - self._force)
            self._force = self._clip_force(self._force, self._v, resist)
            acc = (self._force - resist) / m_eff
            v_new = self._v + acc * h
            if v_new < 0.0:
                # stops within the substep: integrate only up to the stop
                t_stop = self._v / -acc if acc < 0 else 0.0
                self._x += 0.5 * self._v * t_stop
                self._v = 0.0
            else:
                self._x += 0.5 * (self._v + v_new) * h
                self._v = v_new
        self.time += dt
        return self.state
