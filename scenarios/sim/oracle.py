"""The oracle's true future in the project's traffic: simulate ahead.

The traffic is deterministic (no randomness during a run; scripted events are triggered by time,
never by the truck). For a controller with ``needs_true_future`` the loop asks :class:`TrafficOracle`,
which clones the whole traffic state every :attr:`SimOptions.oracle_refresh` seconds and rolls it
forward over ``oracle_horizon + oracle_refresh`` seconds with the truck moving at constant speed, and
hands the controller each vehicle's resulting trajectory. For every vehicle whose motion does not
depend on the truck — scripted vehicles, vehicles ahead whose leaders are not the truck — this *is*
the future that then happens, exactly. The limit: decisions that react to the truck (a MOBIL driver
checking the truck's braking before cutting in ahead of it, a follower behind the truck, a level-k
driver's best response to the truck) are computed in the look-ahead for a truck at constant speed and
can differ from what happens when the truck does something else. The run measures that error
(``oracle_future_err_m``: the largest position error, over the vehicles within sensor range, of the
oracle's prediction 5 s ahead) so the report can say how exact the upper bound was. A two-pass scheme
(record, then replay the recording as fixed traffic) was rejected: the replayed traffic would no
longer react to the truck at all, which is worse than a small look-ahead error.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from scenarios.sim.options import ORACLE_CHECK_HORIZON, SimOptions
from scenarios.traffic import Body, Traffic
from vehicle_models.roles import Trajectory

__all__ = ["TrafficOracle"]


class TrafficOracle:
    """Simulate-ahead true future of ``traffic`` (module docstring): a
    :class:`scenarios.sim.world.Oracle`."""

    def __init__(self, traffic: Traffic, options: SimOptions) -> None:
        self.traffic = traffic
        self.options = options
        self.next_refresh = -math.inf
        self.future: dict[int, Trajectory] = {}
        self.checks: dict[int, dict[int, float]] = {}  # cycle index → {vehicle id: predicted x}
        self.max_error = math.nan

    def update(self, k: int, t: float, truck: Body, dt: float) -> Mapping[int, Trajectory]:
        """The true future at cycle ``k`` (time ``t``), refreshed every ``oracle_refresh`` s."""
        if t < self.next_refresh - 1e-9:
            return self.future
        traffic = self.traffic
        body = truck
        self.next_refresh = t + self.options.oracle_refresh
        n_steps = int(math.ceil((self.options.oracle_horizon + self.options.oracle_refresh) / dt))
        fork = traffic.clone()
        n = fork.n
        xs = np.empty((n, n_steps + 1))
        ys = np.empty_like(xs)
        vs = np.empty_like(xs)
        xs[:, 0], ys[:, 0], vs[:, 0] = fork.x, fork.y, fork.v
        ego_x = body.x
        for s in range(n_steps):
            fork.step(dt, Body(ego_x, body.y, body.v, 0.0, body.length, body.width, body.set_speed))
            ego_x += body.v * dt
            xs[:, s + 1], ys[:, s + 1], vs[:, s + 1] = fork.x, fork.y, fork.v
        times = t + np.arange(n_steps + 1) * dt
        lane_w = traffic.road.lane_width
        lanes = np.clip(np.floor(ys / lane_w).astype(int), 0, traffic.road.n_lanes - 1)
        self.future = {
            int(vid): Trajectory(t=times, x=xs[i], y=ys[i], v=vs[i], lane=lanes[i])
            for i, vid in enumerate(fork.ids)
        }
        check = int(round(ORACLE_CHECK_HORIZON / dt))
        if check <= n_steps:
            self.checks[k + check] = {int(vid): float(xs[i, check]) for i, vid in enumerate(fork.ids)}
        return self.future

    def verify(self, k: int, rows: np.ndarray, ego_x: float, sensor_range: tuple[float, float]) -> None:
        """Compare cycle ``k``'s truth rows with the look-ahead made for it (if any)."""
        predicted = self.checks.pop(k, None)
        if predicted is None:
            return
        for row in rows:
            vid = int(row[0])
            dx = row[1] - ego_x
            if vid in predicted and -sensor_range[1] <= dx <= sensor_range[0]:
                err = abs(predicted[vid] - row[1])
                self.max_error = err if math.isnan(self.max_error) else max(self.max_error, err)
