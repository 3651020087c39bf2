"""The oracle's true future in SUMO: every :attr:`SimOptions.oracle_refresh` s the main simulation
saves its state (``saveState``, RNG included, full precision) and a *second* SUMO (``traci``, its own
process) loads it and runs ``oracle_horizon + oracle_refresh`` s ahead with the truck at constant
speed; the main run itself is never reloaded (SUMO's state files do not restore every lane-change
internal exactly, and a reload would perturb the oracle's own traffic). The look-ahead is therefore
SUMO's own prediction of SUMO's traffic, exact only as far as the state restores and the truck holds
its speed; with Krauss ``sigma > 0`` the drivers are random and no look-ahead can be exact. The run
measures it (``oracle_future_err_m``, as in the project's simulator). Also here: SUMO's string ids ↔
the project's integers (:class:`SumoIds`).
"""

from __future__ import annotations

import copy
import math
import time as _time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from scenarios.sim.options import ORACLE_CHECK_HORIZON, SimOptions
from scenarios.spec import EGO_ID
from scenarios.sumo.backend import SumoSim
from scenarios.sumo.events import SumoEvents
from scenarios.sumo.network import SumoFrame
from scenarios.sumo.options import LANE_CHANGE_MODE_OFF, SPEED_MODE_OFF, TRUCK_ID
from scenarios.traffic import Body
from vehicle_models.roles import Trajectory

__all__ = ["SumoIds", "SumoOracle"]


class SumoOracle:
    """True future for the oracle controller (module docstring): a :class:`scenarios.sim.world.Oracle`
    once :meth:`attach` has told it the main simulation, its events and its frame."""

    def __init__(self, args: Sequence[str], state_file: Path, options: SimOptions, radius: float) -> None:
        self.args = list(args)
        self.state_file = state_file
        self.options = options
        self.radius = float(radius)
        self.sim = SumoSim(self.args, "traci")
        self.next_refresh = -math.inf
        self.future: dict[int, Trajectory] = {}
        self.checks: dict[int, dict[int, float]] = {}
        self.max_error = math.nan
        self.wall_s = 0.0
        self._main: Any = None
        self._events: SumoEvents | None = None
        self._lc_off: set[str] = set()
        self._ids: SumoIds | None = None
        self._frame: SumoFrame | None = None

    def attach(self, main: Any, events: SumoEvents, lc_off: set[str], ids: SumoIds, frame: SumoFrame) -> None:
        """The main simulation (its TraCI ``api``), its scripted events, the vehicles whose lane changes
        are off, its id map and its frame: what each look-ahead starts from."""
        self._main, self._events, self._lc_off, self._ids, self._frame = main, events, lc_off, ids, frame

    def update(self, k: int, t: float, truck: Body, dt: float) -> Mapping[int, Trajectory]:
        """The true future at cycle ``k`` (time ``t``), refreshed every ``oracle_refresh`` s."""
        if t < self.next_refresh - 1e-9:
            return self.future
        main, truck_v, events, lc_off = self._main, truck.v, self._events, self._lc_off
        ids, frame = self._ids, self._frame
        assert main is not None and events is not None and ids is not None and frame is not None
        wall0 = _time.perf_counter()
        self.next_refresh = t + self.options.oracle_refresh
        main.simulation.saveState(str(self.state_file))
        api = self.sim.api
        # a reload with --load-state restores the RNG as well (simulation.loadState does not); over a
        # socket both take about 0.1 s per look-ahead in SUMO 1.28
        api.load([*self.args, "--load-state", str(self.state_file)])
        present = set(api.vehicle.getIDList())
        api.vehicle.setSpeedMode(TRUCK_ID, SPEED_MODE_OFF)
        api.vehicle.setLaneChangeMode(TRUCK_ID, LANE_CHANGE_MODE_OFF)
        for vid in lc_off & present:
            api.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE_OFF)
        ahead = copy.deepcopy(events)
        ahead.reapply(api, t, present, frame)
        import traci.constants as tc

        api.vehicle.subscribeContext(TRUCK_ID, tc.CMD_GET_VEHICLE_VARIABLE, self.radius, [tc.VAR_POSITION])
        start = api.vehicle.getContextSubscriptionResults(TRUCK_ID) or {}
        tracked = [vid for vid in start if vid != TRUCK_ID]
        n_steps = int(math.ceil((self.options.oracle_horizon + self.options.oracle_refresh) / dt))
        xs = np.full((len(tracked), n_steps + 1), np.nan)
        ys = np.full_like(xs, np.nan)
        row = {vid: i for i, vid in enumerate(tracked)}
        for vid, i in row.items():
            xs[i, 0], ys[i, 0] = start[vid][tc.VAR_POSITION]
        api.vehicle.setSpeed(TRUCK_ID, truck_v)  # the truck holds its speed (speed mode 0; the value stays)
        res = start
        for s in range(n_steps):
            # the vehicles around the truck are those the events can concern (one socket call less a step)
            ahead.apply(api, t + s * dt, dt, set(res), frame)
            api.simulationStep()
            res = api.vehicle.getContextSubscriptionResults(TRUCK_ID) or {}
            for vid, i in row.items():
                if vid in res:
                    xs[i, s + 1], ys[i, s + 1] = res[vid][tc.VAR_POSITION]
        times = t + np.arange(n_steps + 1) * dt
        future: dict[int, Trajectory] = {}
        check = int(round(ORACLE_CHECK_HORIZON / dt))
        predicted: dict[int, float] = {}
        for vid, i in row.items():
            ok = np.isfinite(xs[i])
            if np.count_nonzero(ok) < 2:
                continue
            px, py = frame.to_project(xs[i, ok], ys[i, ok])
            tt = times[ok]
            v = np.gradient(px, tt)
            lane = frame.project_lane_of_y(py)
            future[ids.of(vid)] = Trajectory(t=tt, x=px, y=py, v=np.maximum(v, 0.0), lane=lane)
            if check <= n_steps and ok[check]:
                predicted[ids.of(vid)] = float(px[np.flatnonzero(ok).tolist().index(check)])
        self.future = future
        if predicted:
            self.checks[k + check] = predicted
        self.wall_s += _time.perf_counter() - wall0
        return self.future

    def verify(self, k: int, rows: np.ndarray, ego_x: float, sensor_range: tuple[float, float]) -> None:
        """Compare cycle ``k``'s truth rows with the look-ahead made for it (if any)."""
        predicted = self.checks.pop(k, None)
        if predicted is None:
            return
        truth = {int(r[0]): (float(r[1]), float(r[2])) for r in rows}
        for vid, (x, _) in truth.items():
            dx = x - ego_x
            if vid in predicted and -sensor_range[1] <= dx <= sensor_range[0]:
                err = abs(predicted[vid] - x)
                self.max_error = err if math.isnan(self.max_error) else max(self.max_error, err)

    def close(self) -> None:
        self.sim.close()


class SumoIds:
    """SUMO's string ids ↔ the project's positive integers: record vehicles ``v<id>`` keep their id,
    the truck is 0, every other vehicle gets the next free integer the first time it is seen."""

    def __init__(self, start: int = 1000) -> None:
        self.map: dict[str, int] = {TRUCK_ID: EGO_ID}
        self.next = int(start)

    def of(self, sid: str) -> int:
        got = self.map.get(sid)
        if got is not None:
            return got
        if sid.startswith("v") and sid[1:].isdigit() and int(sid[1:]) > 0:
            got = int(sid[1:])
        else:
            got = self.next
            self.next += 1
        self.map[sid] = got
        return got
