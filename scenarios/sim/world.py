"""The world a closed-loop run drives the truck through: the protocol the one loop
(:func:`scenarios.sim.loop.run_loop`) is written against.

Two worlds implement it: the project's traffic (:class:`scenarios.sim.traffic_world.TrafficWorld`)
and Eclipse SUMO's (:class:`scenarios.sumo.world.SumoWorld`). A world owns the other vehicles; the
loop owns the truck (plant, perception, controller, faults, series) and tells the world where the
truck is. Positions are in the run's frame: the truck's front bumper starts at x = 0.

Truth rows
    ``(n, 8)`` float arrays, one row per vehicle: ``id, x, y, v, a, length, width, vy`` (the truck
    excluded) — what :meth:`scenarios.perception.Perception.measure` takes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np

from scenarios.traffic import Body
from vehicle_models.roles import Trajectory
from vehicle_models.scene import Road

__all__ = ["Oracle", "World"]


@runtime_checkable
class Oracle(Protocol):
    """The oracle controller's true future, and how exact it was.

    ``update(k, t, truck, dt)`` at cycle ``k`` (time ``t``, the truck's :class:`Body` now) returns
    every vehicle's future trajectory (refreshed at the world's own rate, reused in between);
    ``verify(k, rows, ego_x, sensor_range)`` compares the truth rows of cycle ``k`` with what an earlier
    look-ahead predicted for it; ``max_error`` (m, NaN before any check) is the largest error so far of
    the vehicles within ``sensor_range = (ahead, behind)`` m of the truck.
    """

    max_error: float

    def update(self, k: int, t: float, truck: Body, dt: float) -> Mapping[int, Trajectory]: ...

    def verify(self, k: int, rows: np.ndarray, ego_x: float, sensor_range: tuple[float, float]) -> None: ...


@runtime_checkable
class World(Protocol):
    """The other vehicles of a run, as the loop needs them.

    * ``road``: the road the truck's perception (and so its predictor) is told, with its map features
      (a lane that ends) in the run's frame.
    * ``grade_at(x)``: the road grade (rad) at the truck's position ``x`` (m).
    * ``truth()``: the truth rows now (module docstring); ``bodies()``: the same vehicles as arrays
      ``(ids, x, y, v, length, width)`` for :func:`scenarios.sim.checks.check_bodies`;
      ``sensed(rows, ego_x)``: the rows the truck's sensors can see at all (a world may cut far ones).
    * ``step(t, dt, start, end)``: advance from ``t`` to ``t + dt``; ``start``/``end`` are the truck at
      the step's start and end (the plant has already moved it); returns this step's values of the
      world's ``extra_columns`` (``final_extra``: their values on the final, state-only sample).
    * ``oracle()``: the true future for a controller that ``needs_true_future``.
    * ``traffic_collisions`` (new pairs of touching traffic vehicles so far), ``n_vehicles`` (vehicles
      the run has seen), ``warnings()`` and ``extra_metrics(series, metrics)`` (the world's own
      metrics, added to :func:`scenarios.metrics.run_metrics`'), read when the run ends.
    """

    road: Road
    extra_columns: tuple[str, ...]
    final_extra: Mapping[str, float]
    traffic_collisions: int
    n_vehicles: int

    def grade_at(self, x: float) -> float: ...

    def truth(self) -> np.ndarray: ...

    def bodies(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...

    def sensed(self, rows: np.ndarray, ego_x: float) -> np.ndarray: ...

    def step(self, t: float, dt: float, start: Body, end: Body) -> Mapping[str, float]: ...

    def oracle(self) -> Oracle: ...

    def warnings(self) -> tuple[str, ...]: ...

    def extra_metrics(self, series: Mapping[str, np.ndarray], metrics: Mapping[str, object]) -> dict: ...
