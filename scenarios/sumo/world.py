"""SUMO's traffic as a :class:`scenarios.sim.world.World` for the one loop (:mod:`scenarios.sim.loop`).

Each 50 ms cycle (SUMO's step length is the control period)
    1. **Truth** from SUMO: every vehicle's ``getPosition`` (the front bumper's centre in network
       coordinates, lateral offset of a lane change included), speed, acceleration, length, width; the
       lateral speed is the change of ``y`` over the step; converted by the run's
       :class:`~scenarios.sumo.network.SumoFrame`.
    2. Perception, controller and plant are the loop's, as in the project's simulator; the sensors are
       handed only the vehicles within 400 m of the truck.
    3. **Step**: the scripted events are applied, the truck in SUMO is set to the plant's state
       (``moveToXY`` to the plant's position and ``setSpeed`` to its speed, with speed mode 0 and
       lane-change mode 0 — SUMO's own car following of the truck is off and both simulators drive the
       *same* truck; only the traffic differs), ``simulationStep``; each step checks that SUMO's truck
       is where the plant is (``sumo_position_error_m``) and reads SUMO's fuel rate for the truck
       (``traci.vehicle.getFuelConsumption``, mg/s over the last step: the ``sumo_fuel_rate`` column,
       integrated by :func:`sumo_fuel_to` into ``sumo_fuel_g``). Collisions of the truck are checked
       geometrically by the loop (SUMO's ``--collision.action warn`` only reports its own, which are
       counted as the traffic's).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from scenarios.sim.options import SimOptions, grade_at
from scenarios.spec import Scenario
from scenarios.sumo.backend import SumoError
from scenarios.sumo.demand import Demand, format_number
from scenarios.sumo.events import SumoEvents
from scenarios.sumo.network import SumoFrame, SumoNetwork
from scenarios.sumo.options import MG_PER_G, SPEED_MODE_OFF, TRUCK_ID, SumoOptions
from scenarios.sumo.oracle import SumoIds, SumoOracle
from scenarios.traffic import Body
from vehicle_models.scene import Road

__all__ = ["SENSED_RADIUS", "SumoWorld", "insert_truck_native", "read_truth", "sumo_fuel_to", "sumo_road"]

SENSED_RADIUS = 400.0  # m, the vehicles farther from the truck are not handed to its sensors at all


def read_truth(
    api: Any,
    ids: SumoIds,
    frame: SumoFrame,
    sizes: dict[str, tuple[float, float]],
    y_prev: dict[int, float],
    dt: float,
):
    """Every traffic vehicle's project state: ``(rows (n, 8): id, x, y, v, a, length, width, vy;
    {sumo id: project id})``. The truck is excluded."""
    sids = [s for s in api.vehicle.getIDList() if s != TRUCK_ID]
    n = len(sids)
    rows = np.empty((n, 8))
    for i, sid in enumerate(sids):
        xn, yn = api.vehicle.getPosition(sid)
        size = sizes.get(sid)
        if size is None:
            size = sizes[sid] = (float(api.vehicle.getLength(sid)), float(api.vehicle.getWidth(sid)))
        vid = ids.of(sid)
        x, y = float(xn) - frame.x_origin, float(yn) - frame.y_right
        vy = (y - y_prev[vid]) / dt if vid in y_prev else 0.0
        y_prev[vid] = y
        rows[i] = (
            vid,
            x,
            y,
            api.vehicle.getSpeed(sid),
            api.vehicle.getAcceleration(sid),
            size[0],
            size[1],
            vy,
        )
    return rows, sids


def insert_truck_native(
    api: Any, network: SumoNetwork, scenario: Scenario, sumo_options: SumoOptions, truck_length: float
) -> float:
    """Insert the truck into the warmed-up native traffic at the clearest spot of its lane near
    ``native_insert_at``; returns its network x (front bumper). Vehicles closer than
    ``native_gap`` to the chosen spot are removed (recorded by the caller as a warning)."""
    frame = network.frame
    lane = scenario.ego.lane
    lo = sumo_options.native_insert_at - 150.0
    hi = sumo_options.native_insert_at + 150.0
    occupied = []
    for sid in api.vehicle.getIDList():
        xn, yn = api.vehicle.getPosition(sid)
        _, y = frame.to_project(xn, yn)
        half = 0.5 * api.vehicle.getWidth(sid)
        lane_lo, lane_hi = lane * frame.lane_width, (lane + 1) * frame.lane_width
        if min(y + half, lane_hi) - max(y - half, lane_lo) > 0.0:
            occupied.append((float(xn) - api.vehicle.getLength(sid), float(xn), sid))
    occupied.sort()
    best_x, best_clear = sumo_options.native_insert_at, -math.inf
    for x in np.arange(lo, hi, 2.0):
        ahead = min([rear - x for rear, _, _ in occupied if rear >= x - 1e-9] + [1e9])
        behind = min([(x - truck_length) - front for _, front, _ in occupied if front <= x] + [1e9])
        clear = min(ahead, behind)
        if any(rear < x and front > x - truck_length for rear, front, _ in occupied):
            clear = -1.0
        if clear > best_clear:
            best_x, best_clear = float(x), clear
    gap = sumo_options.native_gap
    for rear, front, sid in occupied:
        if rear < best_x + gap and front > best_x - truck_length - gap:
            api.vehicle.remove(sid)
    edge = network.edge_at(best_x)
    route = network.route_from(best_x)
    api.route.add("truck_route", list(route))
    api.vehicle.add(
        TRUCK_ID,
        "truck_route",
        typeID="truck",
        departLane=str(frame.sumo_index(edge, lane)),
        departPos=format_number(best_x - network.edge_start[edge]),
        departSpeed=format_number(scenario.ego.speed),
    )
    # SUMO's insertion check may still refuse the spot (a fast follower, a slow leader); moving the
    # pending vehicle there inserts it regardless, as the record vehicles' insertionChecks="none" does
    xn, yn = best_x, frame.y_right + frame.lane_center_y(lane)
    api.vehicle.setSpeedMode(TRUCK_ID, SPEED_MODE_OFF)
    api.vehicle.moveToXY(TRUCK_ID, edge, frame.sumo_index(edge, lane), xn, yn, keepRoute=1)
    api.vehicle.setSpeed(TRUCK_ID, scenario.ego.speed)
    return best_x


def sumo_fuel_to(t: np.ndarray, rate: np.ndarray, t_end: float) -> float:
    """SUMO's fuel (g) over ``[t[0], t[0] + t_end]``: ``rate[k]`` (g/s) is the rate over the step from
    ``t[k]`` to ``t[k+1]`` (what ``getFuelConsumption`` reports after that step), the last step counted
    pro rata. NaN rates (the final sample) count as nothing."""
    t = np.asarray(t, dtype=float)
    rate = np.nan_to_num(np.asarray(rate, dtype=float))
    if t.size < 2:
        return 0.0
    end = t[0] + t_end
    lo = t[:-1]
    hi = t[1:]
    covered = np.clip(np.minimum(hi, end) - lo, 0.0, None)
    return float(np.sum(rate[:-1] * covered))


def sumo_road(scenario: Scenario, network: SumoNetwork, frame: SumoFrame) -> Road:
    """The road the truck is told in SUMO, in the run's frame: the scenario's road with its merge lane
    ending where the generated network drops it (``network.merge_x − frame.x_origin``: in SUMO-native
    traffic the truck's start, the frame's origin, is chosen at run time)."""
    rs = scenario.road
    ends: tuple[float, ...] = ()
    if scenario.merge is not None and network.merge_x is not None:
        end = network.merge_x - frame.x_origin
        ends = tuple(end if k == scenario.merge.lane else math.inf for k in range(rs.n_lanes))
    return Road(n_lanes=rs.n_lanes, lane_width=rs.lane_width, speed_limit=rs.speed_limit, lane_ends=ends)


class SumoWorld:
    """A running SUMO (``api``, after the truck's insertion and the frame's origin are set) for one
    run of ``scenario``; ``oracle`` the look-ahead when the controller needs the true future."""

    extra_columns: tuple[str, ...] = ("sumo_fuel_rate",)
    final_extra: Mapping[str, float] = {"sumo_fuel_rate": math.nan}

    def __init__(
        self,
        scenario: Scenario,
        api: Any,
        backend: str,
        network: SumoNetwork,
        frame: SumoFrame,
        demand: Demand,
        options: SimOptions,
        sumo_options: SumoOptions,
        oracle: SumoOracle | None,
        warnings: list[str],
    ) -> None:
        self.scenario = scenario
        self.api = api
        self.backend = backend
        self.frame = frame
        self.sumo_options = sumo_options
        self.dt = options.dt
        self.road = sumo_road(scenario, network, frame)
        self.events = SumoEvents(
            scenario.events, scenario.road.speed_limit, scenario.road.lane_width, demand.speed_factor
        )
        self.ids = SumoIds()
        self._sizes: dict[str, tuple[float, float]] = {}
        self._y_prev: dict[int, float] = {}
        self._warnings = warnings
        self._oracle = oracle
        if oracle is not None:
            oracle.attach(api, self.events, demand.lc_off, self.ids, frame)
        self.traffic_collisions = 0
        self._seen_sumo_collisions: set[tuple[str, str]] = set()
        self.position_error = 0.0
        self.speed_error = 0.0
        self._seen_vehicles: set[int] = set()
        self._read()

    def _read(self) -> None:
        self.rows, self.sids = read_truth(self.api, self.ids, self.frame, self._sizes, self._y_prev, self.dt)
        self._seen_vehicles.update(int(v) for v in self.rows[:, 0])

    @property
    def n_vehicles(self) -> int:
        return len(self._seen_vehicles)

    def grade_at(self, x: float) -> float:
        """The scenario's grade (the plant's and the controller's; SUMO's own network is flat)."""
        return grade_at(self.scenario.grade_profile, x)

    def truth(self) -> np.ndarray:
        return self.rows

    def bodies(self):
        r = self.rows.T
        return r[0], r[1], r[2], r[3], r[5], r[6]

    def sensed(self, rows: np.ndarray, ego_x: float) -> np.ndarray:
        near = np.abs(rows[:, 1] - ego_x) < SENSED_RADIUS if rows.size else np.zeros(0, dtype=bool)
        return rows[near]

    def step(self, t: float, dt: float, start: Body, end: Body) -> Mapping[str, float]:
        """Events, the truck set to the plant's state at the step's end, ``simulationStep``, truth."""
        api, frame = self.api, self.frame
        present = set(self.sids) | {TRUCK_ID}
        self.events.apply(api, t, dt, present, frame)
        xn, yn = frame.to_sumo(end.x, end.y)
        api.vehicle.moveToXY(TRUCK_ID, "", -1, xn, yn, keepRoute=1)
        api.vehicle.setSpeed(TRUCK_ID, max(end.v, 0.0))
        api.simulationStep()
        if TRUCK_ID not in api.vehicle.getIDList():
            raise SumoError(f"the truck left SUMO's network at t = {t + dt:.2f} s (x = {end.x:.1f} m)")
        sumo_x = float(api.vehicle.getPosition(TRUCK_ID)[0]) - frame.x_origin
        self.position_error = max(self.position_error, abs(sumo_x - end.x))
        self.speed_error = max(self.speed_error, abs(float(api.vehicle.getSpeed(TRUCK_ID)) - max(end.v, 0.0)))
        fuel_rate = float(api.vehicle.getFuelConsumption(TRUCK_ID)) / MG_PER_G  # mg/s → g/s
        self._read()
        for c in api.simulation.getCollisions():
            pair = (str(c.collider), str(c.victim))
            if TRUCK_ID not in pair and pair not in self._seen_sumo_collisions:
                self._seen_sumo_collisions.add(pair)
                self.traffic_collisions += 1
        return {"sumo_fuel_rate": fuel_rate}

    def oracle(self) -> SumoOracle:
        if self._oracle is None:
            raise RuntimeError("SumoWorld: the run was started without the oracle's look-ahead")
        return self._oracle

    def warnings(self) -> tuple[str, ...]:
        out = list(self._warnings)
        if self.position_error > 0.05:
            out.append(f"SUMO's truck was up to {self.position_error:.3f} m from the plant's position")
        return tuple(out)

    def extra_metrics(self, series: Mapping[str, np.ndarray], metrics: Mapping[str, object]) -> dict:
        """SUMO's fuel for the truck up to the distance, its emission class, how far SUMO's truck was
        from the plant's, the backend and the oracle's wall time."""
        return {
            "sumo_fuel_g": sumo_fuel_to(
                series["t"],
                series["sumo_fuel_rate"],
                float(metrics["travel_time_s"]),  # type: ignore[arg-type]
            ),
            "sumo_emission_class": self.sumo_options.emission_class,
            "sumo_position_error_m": self.position_error,
            "sumo_speed_error_mps": self.speed_error,
            "sumo_backend": self.backend,
            "sumo_oracle_wall_s": self._oracle.wall_s if self._oracle is not None else math.nan,
        }
