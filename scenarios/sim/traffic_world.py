"""The project's traffic (:class:`scenarios.traffic.Traffic`) as a :class:`scenarios.sim.world.World`.

The truck is a body in the traffic (its drivers see and react to it); the road is the scenario's
with its map features (:func:`scenarios.spec.scenario_road`: a merge lane's end), so the traffic's
level-k drivers and the truck's predictor both know where the on-ramp ends; the grade is the
scenario's profile.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from scenarios.sim.checks import traffic_overlaps
from scenarios.sim.options import SimOptions, grade_at
from scenarios.sim.oracle import TrafficOracle
from scenarios.spec import Scenario, scenario_road
from scenarios.traffic import Body, LevelKPolicy, Traffic, build_traffic

__all__ = ["TrafficWorld", "traffic_rows"]


def traffic_rows(traffic: Traffic) -> np.ndarray:
    """The traffic's truth rows ``(n, 8)``: ``id, x, y, v, a, length, width, vy``."""
    return np.column_stack(
        (traffic.ids, traffic.x, traffic.y, traffic.v, traffic.a, traffic.length, traffic.width, traffic.vy)
    )


class TrafficWorld:
    """The scenario's traffic (evaluation seed ``seed``) for one run."""

    extra_columns: tuple[str, ...] = ()
    final_extra: Mapping[str, float] = {}

    def __init__(
        self,
        scenario: Scenario,
        seed: int,
        options: SimOptions,
        policy: LevelKPolicy | None = None,
    ) -> None:
        self.scenario = scenario
        self.options = options
        self.road = scenario_road(scenario)
        self.traffic = build_traffic(scenario, seed, config=options.traffic, policy=policy)
        self.traffic_collisions = 0
        self._seen_overlaps: set[tuple[int, int]] = set()

    @property
    def n_vehicles(self) -> int:
        return self.traffic.n

    def grade_at(self, x: float) -> float:
        return grade_at(self.scenario.grade_profile, x)

    def truth(self) -> np.ndarray:
        return traffic_rows(self.traffic)

    def bodies(self):
        t = self.traffic
        return t.ids, t.x, t.y, t.v, t.length, t.width

    def sensed(self, rows: np.ndarray, ego_x: float) -> np.ndarray:
        return rows

    def step(self, t: float, dt: float, start: Body, end: Body) -> Mapping[str, float]:
        """The traffic steps with the truck as it was at the step's start."""
        self.traffic.step(dt, start)
        overlaps = traffic_overlaps(self.traffic)
        self.traffic_collisions += len(overlaps - self._seen_overlaps)
        self._seen_overlaps |= overlaps
        return {}

    def oracle(self) -> TrafficOracle:
        return TrafficOracle(self.traffic, self.options)

    def warnings(self) -> tuple[str, ...]:
        return tuple(self.traffic.warnings)

    def extra_metrics(self, series, metrics) -> dict:
        return {}
