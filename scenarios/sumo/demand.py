"""The routes and demand of a project record (``road.rou.xml``): one vehicle and one vType per vehicle
of the record's traffic — listed *and* seeded random vehicles, drawn with the same generator and seeds
as the project's simulator, so both simulators start from the same scene — and the truck's vType.
SUMO-native demand (flows) is :mod:`scenarios.sumo.suite`'s; both build on the helpers here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from scenarios.sim.options import SimOptions
from scenarios.spec import Scenario
from scenarios.sumo.network import SumoNetwork, write_xml
from scenarios.sumo.options import TRUCK_ID, SumoOptions

__all__ = ["LEVEL_LC", "Demand", "format_number", "record_demand", "record_extent", "truck_vtype"]

# LC2013 personalities standing for the project's level-k drivers (no game is played in SUMO)
LEVEL_LC = {
    0: (2.0, 0.1, 2.0),
    1: (1.2, 0.6, 1.2),
    2: (0.8, 1.0, 0.8),
}  # lcAssertive, lcCooperative, lcSpeedGain


def format_number(value: float) -> str:
    return f"{float(value):.6g}"


def truck_vtype(parent: ET.Element, options: SimOptions, sumo_options: SumoOptions) -> None:
    tp = options.truck
    ET.SubElement(
        parent,
        "vType",
        id="truck",
        vClass="truck",
        length=format_number(tp.length),
        width=format_number(tp.width),
        minGap="0",
        accel=format_number(max(tp.max_traction_force / tp.mass, 0.1)),
        decel=format_number(tp.max_brake_decel),
        emergencyDecel=format_number(tp.max_brake_decel),
        maxSpeed="45",
        sigma="0",
        speedFactor="1",
        emissionClass=sumo_options.emission_class,
        mass=format_number(tp.mass),
        color="1,0,0",
    )


@dataclass
class Demand:
    """What the loop needs to know about the generated demand."""

    routes_file: Path
    lc_off: set[str] = field(default_factory=set)  # vehicles with laneChangeMode 0 from the start
    speed_factor: dict[str, float] = field(default_factory=dict)  # record vehicles' desired/limit
    native: bool = False


def record_demand(
    scenario: Scenario,
    seed: int,
    network: SumoNetwork,
    x_origin: float,
    folder: Path,
    options: SimOptions,
    sumo_options: SumoOptions,
) -> Demand:
    """Routes file of a project record: one vType and one vehicle per traffic vehicle, and the truck."""
    from scenarios.traffic import REPLAY_KIND, driver_table

    rng = np.random.default_rng([int(seed), int(scenario.seed)])
    rows = driver_table(scenario, rng, options.traffic, scenario.ego.speed)
    root = ET.Element("routes")
    truck_vtype(root, options, sumo_options)
    limit = scenario.road.speed_limit
    lane_w = scenario.road.lane_width
    demand = Demand(routes_file=folder / "road.rou.xml")
    scripted_lc = {e.vehicle for e in scenario.events if e.kind == "lane_change"}
    vehicles = []
    for r in rows:
        if r["kind"] == REPLAY_KIND:
            raise ValueError(
                "SUMO co-simulation: replay scenarios have no SUMO driver (the leader is recorded)"
            )
        vid = f"v{int(r['id'])}"
        assertive, cooperative, speed_gain = LEVEL_LC.get(
            int(r["kind"]), (1.0, float(np.clip(2.0 * r["politeness"], 0.0, 1.0)), 1.0)
        )
        is_truck = r["length"] > 10.0
        factor = float(r["v0"]) / limit
        ET.SubElement(
            root,
            "vType",
            id=vid,
            vClass="truck" if is_truck else "passenger",
            carFollowModel="IDM",
            length=format_number(r["length"]),
            width=format_number(r["width"]),
            minGap=format_number(r["s0"]),
            accel=format_number(r["a_max"]),
            decel=format_number(r["b_comf"]),
            emergencyDecel="8",
            tau=format_number(r["time_gap"]),
            delta="4",
            speedFactor=format_number(factor),
            maxSpeed="60",
            lcAssertive=format_number(assertive),
            lcCooperative=format_number(cooperative),
            lcSpeedGain=format_number(speed_gain),
            maxSpeedLat=format_number(lane_w / float(r["lc_duration"])),
        )
        demand.speed_factor[vid] = factor
        if not r["mobil_on"] or int(r["id"]) in scripted_lc:
            demand.lc_off.add(vid)
        x_net = x_origin + float(r["x"])
        if x_net - float(r["length"]) < 1.0:
            raise ValueError(f"vehicle {r['id']} starts behind the generated road (x = {r['x']:.0f} m)")
        vehicles.append((vid, int(r["lane"]), x_net, float(r["v"])))
    vehicles.append((TRUCK_ID, scenario.ego.lane, x_origin, scenario.ego.speed))
    for n, (vid, lane, x_net, v) in enumerate(vehicles):
        route = network.route_from(x_net)
        edge = route[0]
        try:
            index = network.frame.sumo_index(edge, lane)
        except ValueError:
            raise ValueError(
                f"SUMO co-simulation: vehicle {vid} starts in lane {lane} at x = {x_net - x_origin:.0f} m, "
                "where that lane has ended"
            ) from None
        ET.SubElement(root, "route", id=f"r{n}", edges=" ".join(route))
        ET.SubElement(
            root,
            "vehicle",
            id=vid,
            type="truck" if vid == TRUCK_ID else vid,
            route=f"r{n}",
            depart="0",
            departLane=str(index),
            departPos=format_number(x_net - network.edge_start[edge]),
            departSpeed=format_number(v),
            insertionChecks="none",
        )
    write_xml(root, demand.routes_file)
    return demand


def record_extent(scenario: Scenario, options: SimOptions) -> tuple[float, float]:
    """(m behind, m ahead) of the truck's start that the record's traffic can occupy at t = 0."""
    behind = max([-v.x + v.length for v in scenario.vehicles] + [0.0])
    ahead = max([v.x for v in scenario.vehicles] + [0.0])
    rt = scenario.random_traffic
    if rt is not None and rt.n_vehicles:
        behind = max(behind, rt.behind + 20.0)
        ahead = max(ahead, rt.ahead)
    return behind + options.truck.length, ahead
