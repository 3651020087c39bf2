"""What the truck's sensors give the controller: an object list, not the simulator's internals.

The perceived scene holds the truck's own state (from its own sensors: exact) and, for every traffic
vehicle within sensor range, its position, lateral position, speed, acceleration and box size — never
its driver model, its level, its scripted events or its intentions. Perceived lanes are derived from
the perceived lateral position.

Imperfections, each an option, so that a controller can be tested against a realistic or failing sensor:

* Gaussian noise on longitudinal/lateral position, speed and acceleration
  (:class:`PerceptionConfig`); the noise block is drawn for *every* traffic vehicle every cycle,
  in range or not, so the noise each vehicle gets does not depend on how the controller drove.
* Random dropouts (probability per vehicle and cycle).
* Latency: the object list is ``latency_cycles`` control cycles old (the truck's own state is not).
* Scripted faults (:class:`FaultSpec`): a vehicle vanishing for a while, NaN or absurd values in a
  perceived state, extra latency over a time window.

Before the list reaches the controller a plausibility check (what an object-fusion stage does) drops
objects with non-finite values, negative or implausibly high speeds, or implausible accelerations, and
records a fault for each; small negative speeds from noise are clipped to 0. Every injected or
detected fault is returned as a :class:`FaultRecord` for the run's metrics.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

# The records live in scenarios.spec; they stay importable from here for existing code.
from scenarios.spec import (
    CONTROLLER_FAULTS,
    EGO_ID,
    FAULT_KINDS,
    FIELDS,
    PERCEPTION_FAULTS,
    SOLVER_FAULTS,
    FaultRecord,
    FaultSpec,
    PerceptionConfig,
)
from vehicle_models.scene import Road, Scene, VehicleState

__all__ = [
    "CONTROLLER_FAULTS",
    "FAULT_KINDS",
    "FIELDS",
    "PERCEPTION_FAULTS",
    "SOLVER_FAULTS",
    "FaultRecord",
    "FaultSpec",
    "Perception",
    "PerceptionConfig",
    "vehicle_state_prechecked",
]

_STATE_FIELDS = tuple(f.name for f in dataclasses.fields(VehicleState))
_FAST_FIELDS = ("id", "x", "y", "lane", "v", "a", "length", "width", "vy")


def vehicle_state_prechecked(
    vid: int, x: float, y: float, lane: int, v: float, a: float, length: float, width: float, vy: float
) -> VehicleState:
    """A :class:`VehicleState` from values the caller has already checked (finite, ``v ≥ 0``, sizes
    > 0, lane on the road), without running its validation again: building ten validated states
    per 50 ms cycle cost more than the whole traffic step. Falls back to the validating constructor
    if ``VehicleState`` ever has other fields than these."""
    if _STATE_FIELDS != _FAST_FIELDS:  # pragma: no cover - guards a future change of the scene type
        return VehicleState(id=vid, x=x, y=y, lane=lane, v=v, a=a, length=length, width=width, vy=vy)
    obj = object.__new__(VehicleState)
    obj.__dict__.update(
        id=int(vid),
        x=float(x),
        y=float(y),
        lane=int(lane),
        v=float(v),
        a=float(a),
        length=float(length),
        width=float(width),
        vy=float(vy),
    )
    return obj


class Perception:
    """The truck's object list, one :meth:`measure` per control cycle (stateful: latency buffer)."""

    def __init__(
        self,
        road: Road,
        config: PerceptionConfig | None = None,
        faults: tuple[FaultSpec, ...] = (),
        seed: int = 0,
    ) -> None:
        self.road = road
        self.config = config or PerceptionConfig()
        self.faults = tuple(f for f in faults if f.kind in PERCEPTION_FAULTS)
        self._rng = np.random.default_rng([int(seed), 0x5E45])
        max_latency = max(
            [self.config.latency_cycles] + [int(f.value) for f in self.faults if f.kind == "latency"]
        )
        self._buffer: deque[np.ndarray] = deque(maxlen=max_latency + 1)

    def measure(self, time: float, ego: VehicleState, traffic: np.ndarray) -> tuple[Scene, list[FaultRecord]]:
        """The perceived scene at ``time`` and the faults seen.

        ``traffic`` is the true traffic as a ``(n, 8)`` array of rows ``(id, x, y, v, a, length,
        width, vy)``; ``ego`` the truck's own (exact) state.
        """
        cfg = self.config
        faults: list[FaultRecord] = []
        raw = np.array(traffic, dtype=float, copy=True).reshape(-1, 8)
        n = raw.shape[0]
        if cfg.noisy and n:
            # one block per cycle for every vehicle: the noise stream does not depend on the ego
            noise = self._rng.standard_normal((n, 5))
            raw[:, 1] += cfg.position_noise * noise[:, 0]
            raw[:, 2] += cfg.lateral_noise * noise[:, 1]
            raw[:, 3] += cfg.speed_noise * noise[:, 2]
            raw[:, 4] += cfg.accel_noise * noise[:, 3]
            raw[:, 7] += cfg.lateral_speed_noise * noise[:, 4]
            if cfg.dropout_probability > 0:
                keep = self._rng.uniform(size=n) >= cfg.dropout_probability
                raw = raw[keep]
        self._buffer.append(raw)
        latency = cfg.latency_cycles
        for f in self.faults:
            if f.kind == "latency" and f.active(time):
                latency = max(latency, int(f.value))
                faults.append(FaultRecord(time, "latency", -1, f"{int(f.value)} cycles"))
        latency = min(latency, len(self._buffer) - 1)
        frame = self._buffer[-1 - latency].copy()
        for f in self.faults:
            if not f.active(time) or f.kind == "latency":
                continue
            mask = np.ones(frame.shape[0], dtype=bool) if f.vehicle < 0 else frame[:, 0] == f.vehicle
            if not np.any(mask):
                continue
            if f.kind == "dropout":
                for vid in frame[mask, 0]:
                    faults.append(FaultRecord(time, "dropout", int(vid), "vanished from perception"))
                frame = frame[~mask]
            else:
                col = (1, 2, 3, 4, 7)[FIELDS.index(f.field)]
                frame[mask, col] = math.nan if f.kind == "nan" else f.value
        vehicles = [ego]
        finite = np.isfinite(frame).all(axis=1)
        for row, ok in zip(frame.tolist(), finite.tolist(), strict=True):
            vid, x, y, v, a, length, width, vy = row
            vid = int(vid)
            if not ok:
                faults.append(FaultRecord(time, "perception_invalid", vid, "non-finite value dropped"))
                continue
            if v < -1.0 or v > cfg.max_plausible_speed or abs(a) > cfg.max_plausible_accel or length <= 0:
                faults.append(
                    FaultRecord(time, "perception_implausible", vid, f"v={v:.3g} a={a:.3g} dropped")
                )
                continue
            dx = x - ego.x
            if not (-cfg.range_behind <= dx <= cfg.range_ahead) or abs(y - ego.y) > cfg.range_lateral:
                continue
            lane = min(max(math.floor(y / self.road.lane_width), 0), self.road.n_lanes - 1)
            if width <= 0:
                faults.append(FaultRecord(time, "perception_implausible", vid, f"width={width:.3g} dropped"))
                continue
            vehicles.append(vehicle_state_prechecked(vid, x, y, lane, max(v, 0.0), a, length, width, vy))
        return Scene(time=time, road=self.road, vehicles=tuple(vehicles), ego_id=EGO_ID), faults
