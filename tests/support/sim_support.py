"""Test controllers for the simulator tests (not a product controller; the product's are in acc_mpc).

``IDMTestController`` is a plain IDM follower of the perceived leader in the truck's lane: enough to
drive every scenario without the MPC, so the simulator is tested on its own. ``ConstantController``
commands a fixed acceleration (hand-computable runs); ``BrokenController`` misbehaves on purpose.
"""

from __future__ import annotations

import math

from vehicle_models.drivers import IDMParams, idm_acceleration
from vehicle_models.roles import OCCUPANCY_OVERLAP, Command, Observation
from vehicle_models.scene import lane_overlap


def perceived_leader(obs: Observation):
    """The nearest perceived vehicle ahead whose body overlaps the truck's lane by > 0.3 m."""
    scene = obs.scene
    ego = scene.ego
    best = None
    for veh in scene.others:
        if veh.x <= ego.x:
            continue
        occupies = float(lane_overlap(veh.y, veh.width, ego.lane, scene.road)) > OCCUPANCY_OVERLAP
        if occupies and (best is None or veh.x < best.x):
            best = veh
    return best


class IDMTestController:
    name = "idm-test"
    needs_true_future = False

    def __init__(self, time_gap: float = 1.8) -> None:
        self.params = IDMParams(time_gap=time_gap, a_max=1.0, b_comf=2.0, s0=4.0, b_max=5.0)
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def step(self, obs: Observation) -> Command:
        self.calls += 1
        ego = obs.scene.ego
        lead = perceived_leader(obs)
        gap = math.inf if lead is None else lead.x - lead.length - ego.x
        v_lead = ego.v if lead is None else lead.v
        a = float(idm_acceleration(ego.v, gap, v_lead, self.params, v0=obs.set_speed))
        return Command(accel=a, solve_ms=0.01, predict_ms=math.nan)


class OracleTestController(IDMTestController):
    """IDM on the oracle's true future (checks the simulator hands a future that matches reality)."""

    name = "oracle-test"
    needs_true_future = True

    def __init__(self) -> None:
        super().__init__()
        self.futures = []

    def step(self, obs: Observation) -> Command:
        assert obs.true_future is not None
        self.futures.append((obs.scene.time, dict(obs.true_future)))
        return super().step(obs)


class ConstantController:
    name = "constant"
    needs_true_future = False

    def __init__(self, accel: float = 0.0) -> None:
        self.accel = accel

    def reset(self) -> None:
        pass

    def step(self, obs: Observation) -> Command:
        return Command(accel=self.accel, solve_ms=1.0, predict_ms=2.0)


class BrokenController:
    """Raises on some cycles, returns garbage on others."""

    name = "broken"
    needs_true_future = False

    def __init__(self) -> None:
        self.k = 0

    def reset(self) -> None:
        self.k = 0

    def step(self, obs: Observation):
        self.k += 1
        if self.k % 3 == 0:
            raise RuntimeError("solver exploded")
        if self.k % 3 == 1:
            return float("nan")  # not a Command
        return Command(accel=1e6)


def make_test_controller(spec):
    """Factory used by the evaluation tests (picklable by reference): a ControllerSpec or a name."""
    name = getattr(spec, "name", spec)
    if name in ("cth", "idm-test"):
        c = IDMTestController(time_gap=1.8)
    elif name == "mpc-cv":
        c = IDMTestController(time_gap=1.5)
    elif name == "mpc-oracle":
        c = OracleTestController()
    elif name == "broken":
        return BrokenController()
    else:
        c = IDMTestController(time_gap=1.6)
    c.name = name
    return c
