"""The one closed loop over the World protocol: the project's traffic is a World, and a world written
from scratch (one lead at constant speed) runs through the same loop with closed-form results."""

from __future__ import annotations

import math

import numpy as np
from support.sim_support import ConstantController

from scenarios.sim import Oracle, SimOptions, TrafficWorld, World, run_loop
from scenarios.spec import EgoSpec, RoadSpec, Scenario, VehicleSpec
from vehicle_models.roles import Trajectory
from vehicle_models.scene import Road

LANE_W = 3.7


def _scenario(**kw) -> Scenario:
    base = dict(
        title="world",
        description="d",
        distance=1000.0,
        duration=6.0,
        road=RoadSpec(n_lanes=2, lane_width=LANE_W),
        ego=EgoSpec(lane=0, speed=20.0, set_speed=22.0),
        vehicles=(VehicleSpec(id=1, lane=0, x=60.0, v=20.0, desired_speed=20.0, lane_changes=False),),
    )
    base.update(kw)
    return Scenario(**base)


class ConstantLeadWorld:
    """One car ahead in the truck's lane at constant speed; the grade a constant; an oracle that
    knows the car's future exactly."""

    extra_columns = ("lead_x",)

    def __init__(self, x0: float, v: float, grade: float = 0.0, length: float = 4.5) -> None:
        self.final_extra = {"lead_x": math.nan}
        self.road = Road(n_lanes=2, lane_width=LANE_W, speed_limit=30.0)
        self.x, self.v, self.grade, self.length = x0, v, grade, length
        self.traffic_collisions = 0
        self.n_vehicles = 1
        self.steps = 0

    def grade_at(self, x):
        return self.grade

    def truth(self):
        return np.array([[7.0, self.x, 0.5 * LANE_W, self.v, 0.0, self.length, 1.8, 0.0]])

    def bodies(self):
        r = self.truth().T
        return r[0], r[1], r[2], r[3], r[5], r[6]

    def sensed(self, rows, ego_x):
        return rows

    def step(self, t, dt, start, end):
        self.x += self.v * dt
        self.steps += 1
        return {"lead_x": self.x}

    def oracle(self):
        world = self

        class Exact:
            max_error = math.nan

            def update(self, k, t, truck, dt):
                ts = t + np.arange(0, 121) * dt
                xs = world.x + world.v * (ts - t)
                ys = np.full_like(ts, 0.5 * LANE_W)
                return {7: Trajectory(ts, xs, ys, np.full_like(ts, world.v), np.zeros(ts.size, dtype=int))}

            def verify(self, k, rows, ego_x, sensor_range):
                self.max_error = 0.0

        return Exact()

    def warnings(self):
        return ("scripted world",)

    def extra_metrics(self, series, metrics):
        return {"world_steps": self.steps}


def test_the_project_traffic_is_a_world():
    opts = SimOptions()
    world = TrafficWorld(_scenario(), 0, opts)
    assert isinstance(world, World)
    assert isinstance(world.oracle(), Oracle)
    rows = world.truth()
    assert rows.shape == (1, 8) and rows[0, 0] == 1 and rows[0, 1] == 60.0


def test_a_world_of_ones_own_runs_through_the_one_loop():
    sc = _scenario()
    world = ConstantLeadWorld(x0=60.0, v=20.0, grade=0.01)
    assert isinstance(world, World)
    res = run_loop(world, sc, ConstantController(accel=0.0), seed=0, options=SimOptions())
    s = res.series
    n = int(round(sc.duration / 0.05)) + 1
    assert s["t"].size == n and world.steps == n - 1
    # the lead's gap to the truck's front, from the world's own positions (m)
    np.testing.assert_allclose(s["gap"], 60.0 + 20.0 * s["t"] - 4.5 - s["x"], atol=1e-9)
    assert set(s["lead_id"].tolist()) == {7}
    np.testing.assert_allclose(s["lead_x"][:-1], 60.0 + 20.0 * (s["t"][:-1] + 0.05), atol=1e-9)
    assert math.isnan(s["lead_x"][-1])  # the final, state-only sample
    np.testing.assert_allclose(s["grade"], 0.01)
    np.testing.assert_allclose(res.fine["grade"], 0.01)
    m = res.metrics
    assert m["world_steps"] == n - 1 and m["status"] == "incomplete" and res.warnings == ("scripted world",)
    assert math.isnan(m["oracle_future_err_m"])  # the controller did not ask for the future


def test_the_oracle_of_a_world_of_ones_own_is_used():
    from support.sim_support import OracleTestController

    world = ConstantLeadWorld(x0=60.0, v=20.0)
    ctrl = OracleTestController()
    res = run_loop(world, _scenario(), ctrl, seed=0, options=SimOptions(duration=2.0))
    assert res.metrics["oracle_future_err_m"] == 0.0
