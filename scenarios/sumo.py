"""Co-simulation with Eclipse SUMO: the truck driven by the project's controllers in SUMO's traffic.

``levelk-acc evaluate --simulator sumo`` (and any caller of :func:`run_sumo_scenario`, which has the
signature of :func:`scenarios.simulator.run_scenario` and returns the same
:class:`~scenarios.simulator.RunResult`) replaces the project's own traffic by SUMO's: its drivers
(Krauss or IDM car following, LC2013 lane changing) and its heavy-duty emission model were written
by others, so a controller is no longer graded only against drivers built from the project's models.

What the project generates (all files in a temporary folder per run)
    * the network: a straight multi-lane highway along +x (plain node/edge/connection XML turned into
      ``road.net.xml`` by SUMO's ``netconvert``); an on-ramp merge is a lane drop (the record's
      ``merge`` lane ends at ``end``: two edges, the second without that lane; only the rightmost or
      the leftmost lane can end);
    * the routes and demand (``road.rou.xml``): for a project scenario record, one vehicle and one
      vType per vehicle of the record's traffic — listed *and* seeded random vehicles, drawn with the
      same generator and seeds as the project's simulator (:func:`scenarios.traffic._driver_table`), so
      both simulators start from the same scene; for a SUMO-native scenario
      (:mod:`scenarios.sumo_suite`) flows per lane with a ``vTypeDistribution`` of Krauss drivers whose
      ``sigma``, ``tau``, ``lcAssertive``, … are spread (no project model shapes them), simulated for a
      warm-up before the truck is inserted into a gap.

Record vehicles in SUMO
    * ``idm`` drivers → SUMO's IDM with the record's parameters (``accel = a_max``, ``decel = b_comf``,
      ``tau = time_gap``, ``minGap = s0``, ``delta = 4``) and desired speed (``speedFactor = v0 /
      speed limit``); lane changes by LC2013 with ``lcCooperative = 2·politeness``.
    * level-k drivers (``level0/1/2``) cannot exist in SUMO (no game is played): they get the same IDM
      and an LC2013 personality standing for the level: level-0 pushy (``lcAssertive`` 2,
      ``lcCooperative`` 0.1, ``lcSpeedGain`` 2), level-1 middle (1.2, 0.6, 1.2), level-2 cautious
      (0.8, 1.0, 0.8).
    * lane changes are continuous (``--lanechange.duration`` on, the lateral speed of each vehicle
      ``maxSpeedLat = lane width / its lane-change duration``; SUMO's profile is linear, not quintic);
      a vehicle without lane changes, or with scripted ones, has ``laneChangeMode 0``.
    * scripted events, by time as in the project: ``brake`` → ``setSpeed`` ramping down at ``decel``
      (speed mode 27: safe speed kept, so it brakes harder if its leader demands it, its own comfort
      deceleration ignored), released after ``duration``; ``speed`` → ``setSpeedFactor`` ramped;
      ``lane_change`` → ``changeLane`` with ``maxSpeedLat = width / duration``, whatever the gaps.
    * record vehicles are inserted with ``insertionChecks="none"``: the record's initial scene is
      honoured exactly, even where SUMO would call it unsafe.
    * replays (a recorded NGSIM leader) are refused: there is no SUMO driver in them.

Each 50 ms cycle (SUMO's step length is the control period)
    1. **Truth** from SUMO: every vehicle's ``getPosition`` (the front bumper's centre in network
       coordinates, lateral offset of a lane change included), speed, acceleration, length, width; the
       lateral speed is the change of ``y`` over the step.
    2. **Frame conversion, in one place** (:class:`SumoFrame`): project ``x`` = network ``x`` − the
       truck's network ``x`` at t = 0 (both front bumpers), project ``y`` = network ``y`` − the road's
       right edge (lanes spread to the right of the edge line, so the right edge is
       ``−n_lanes·width``), project time = SUMO time − SUMO time at the truck's t = 0; lanes from ``y``
       (0 = rightmost, as SUMO's lane index 0 on the full-width edge; after a lane drop on the right
       SUMO's index shifts by one, the project's lane does not). The frame is read from the generated
       network itself (its lane shapes, parsed with :mod:`defusedxml`).
    3. **Perception** (:class:`scenarios.perception.Perception`, the same sensor model, noise and fault
       options as the project's simulator) turns the truth into the controller's ``Scene``.
    4. **Controller** ``step`` (timed; the same safe-step rules: an exception, an absurd command, an
       injected controller fault → the simulator's safe braking).
    5. **Plant**: the project's :class:`~vehicle_models.truck.TruckPlant` (lag, dead time, power and
       brake limits) integrates the command over five 10 ms substeps, and the truck in SUMO is set to
       the plant's state: ``moveToXY`` to the plant's position and ``setSpeed`` to its speed, with
       speed mode 0 and lane-change mode 0 — SUMO's own car following of the truck is off and both
       simulators drive the *same* truck; only the traffic differs. Each cycle checks that SUMO's
       truck is where the plant is (``sumo_position_error_m``).
    6. ``simulationStep``; collisions are checked geometrically as in the project's simulator (SUMO's
       ``--collision.action warn`` only reports its own).

Fuel, twice
    The project's evaluation model (CIRCLES Class 8, :func:`scenarios.metrics.run_metrics`, over the
    plant's 10 ms samples) and SUMO's own emission model for the truck: ``emissionClass``
    :data:`TRUCK_EMISSION_CLASS` = ``HBEFA4/TT_AT_gt20-28t_Euro-VI_D-E`` (HBEFA 4.2 articulated
    tractor-trailer, 20–28 t, Euro VI D–E: the mass class of the project's 25.1 t truck; SUMO 1.28's
    default model family; the PHEMlight heavy-duty data are not shipped with the PyPI wheel).
    ``traci.vehicle.getFuelConsumption`` returns mg/s for the last step (SUMO ≥ 1.14; the wheel's
    ``emissions.volumetric-fuel`` option is off), integrated here over the steps up to the scenario
    distance (``sumo_fuel_g``). Both get the same kinetic-energy correction in the report.

The oracle's true future in SUMO
    Every :attr:`SimOptions.oracle_refresh` s the main simulation saves its state (``saveState``, RNG
    included, full precision) and a *second* SUMO (``traci``, its own process) loads it and runs
    ``oracle_horizon + oracle_refresh`` s ahead with the truck at constant speed; the main run itself
    is never reloaded (SUMO's state files do not restore every lane-change internal exactly, and a
    reload would perturb the oracle's own traffic). The look-ahead is therefore SUMO's own prediction
    of SUMO's traffic, exact only as far as the state restores and the truck holds its speed; with
    Krauss ``sigma > 0`` the drivers are random and no look-ahead can be exact. The run measures it
    (``oracle_future_err_m``, as in the project's simulator).

Headless through ``libsumo`` (in process, fast) with a ``traci`` fallback (a ``sumo`` process over a
socket); never the GUI. Install: ``pip install "levelk-acc[sumo]"``.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import importlib
import io
import itertools
import math
import os
import shutil
import subprocess
import tempfile
import time as _time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np

from scenarios.simulator import (
    ORACLE_CHECK_HORIZON,
    ControlCycle,
    RunResult,
    SimOptions,
    check_bodies,
    finish_run,
    record_contact,
    run_faults,
)
from scenarios.spec import EGO_ID, EventSpec, FaultRecord, Scenario
from vehicle_models.config import require
from vehicle_models.roles import Controller, Observation, Trajectory
from vehicle_models.scene import Road, VehicleState
from vehicle_models.truck import TruckPlant

__all__ = [
    "INSTALL_HINT",
    "TRUCK_EMISSION_CLASS",
    "SumoError",
    "SumoFrame",
    "SumoNetwork",
    "SumoNotAvailable",
    "SumoOptions",
    "build_network",
    "require_sumo",
    "run_sumo_scenario",
    "sumo_available",
    "sumo_versions",
]

INSTALL_HINT = 'pip install "levelk-acc[sumo]"  (Eclipse SUMO: eclipse-sumo, libsumo, traci, sumolib)'
TRUCK_ID = "truck"
TRUCK_EMISSION_CLASS = "HBEFA4/TT_AT_gt20-28t_Euro-VI_D-E"
SPEED_MODE_ALL_CHECKS = 31  # SUMO's default: safe speed, accel/decel limits, right of way, red lights
SPEED_MODE_HARD_BRAKE = 27  # as 31 but the vType's deceleration limit off (bit 2): a scripted hard brake
SPEED_MODE_OFF = 0  # the truck: no SUMO check at all, the plant decides
LANE_CHANGE_MODE_OFF = 0  # no autonomous lane change; TraCI requests executed whatever the gaps
LANE_CHANGE_MODE_DEFAULT = 1621  # SUMO's default (LC2013 strategic, cooperative, speed gain, keep right)
MG_PER_G = 1000.0


class SumoNotAvailable(RuntimeError):
    """SUMO's Python bindings (or its binaries) are missing; the message says how to install them."""


class SumoError(RuntimeError):
    """SUMO refused an input the project generated, or failed during a run (message names the step)."""


# ------------------------------------------------------------------------------------------------
# availability, binaries, backends
# ------------------------------------------------------------------------------------------------
def _sumo_home() -> Path | None:
    try:
        import sumo  # the eclipse-sumo wheel: binaries and data under sumo.SUMO_HOME

        return Path(sumo.SUMO_HOME)
    except ImportError:
        env = os.environ.get("SUMO_HOME")
        return Path(env) if env else None


def _binary(name: str) -> str | None:
    home = _sumo_home()
    if home is not None and (home / "bin" / name).is_file():
        return str(home / "bin" / name)
    return shutil.which(name)


def sumo_available() -> bool:
    """Whether a SUMO co-simulation can run here (``traci`` or ``libsumo``, and ``sumo`` + ``netconvert``)."""
    try:
        require_sumo()
    except SumoNotAvailable:
        return False
    return True


def require_sumo() -> None:
    """Raise :class:`SumoNotAvailable` with the install command unless SUMO can run."""
    missing = []
    try:
        importlib.import_module("traci")
    except ImportError:
        missing.append("the traci Python package")
    for name in ("sumo", "netconvert"):
        if _binary(name) is None:
            missing.append(f"the {name} binary")
    if missing:
        raise SumoNotAvailable(
            f"--simulator sumo needs Eclipse SUMO, but {', '.join(missing)} "
            f"{'is' if len(missing) == 1 else 'are'} missing; install it with: {INSTALL_HINT}"
        )


def sumo_versions() -> dict[str, str]:
    """Versions of the SUMO packages (for the report's provenance)."""
    from importlib import metadata

    out = {}
    for pkg in ("eclipse-sumo", "libsumo", "traci", "sumolib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


_CONNECTION_IDS = itertools.count()


class _Sim:
    """One running SUMO: ``api`` has the TraCI domains (``api.vehicle``, ``api.simulation``, …) whether
    it is the ``libsumo`` module (in process) or a ``traci`` connection (a ``sumo`` process)."""

    def __init__(self, args: Sequence[str], backend: str) -> None:
        binary = _binary("sumo")
        if binary is None:
            raise SumoNotAvailable(f"the sumo binary is missing; install it with: {INSTALL_HINT}")
        cmd = [binary, *args]
        self.backend = backend
        if backend == "libsumo":
            import libsumo

            libsumo.start(cmd)
            self.api: Any = libsumo
        else:
            import traci

            label = f"levelk-{os.getpid()}-{next(_CONNECTION_IDS)}"
            with contextlib.redirect_stdout(io.StringIO()):  # traci prints " Retrying in 1 seconds"
                traci.start(cmd, label=label, stdout=subprocess.DEVNULL)
            self.api = traci.getConnection(label)
        self.closed = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.api.close()
            except Exception:  # closing a simulation that already ended must not hide the run's result
                pass


def _choose_backend(requested: str) -> str:
    if requested == "traci":
        return "traci"
    try:
        importlib.import_module("libsumo")
        return "libsumo"
    except ImportError:
        if requested == "libsumo":
            raise SumoNotAvailable(f"libsumo is not importable; install it with: {INSTALL_HINT}") from None
        return "traci"


# ------------------------------------------------------------------------------------------------
# options
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SumoOptions:
    """How the co-simulation runs (SI). The defaults are those of the SUMO suite in docs/sumo.md."""

    backend: str = "auto"  # auto (libsumo, else traci) | libsumo | traci
    emission_class: str = TRUCK_EMISSION_CLASS
    upstream: float = 200.0  # m of road behind the last record vehicle behind the truck
    downstream: float = 900.0  # m of road beyond the scenario distance plus the farthest vehicle ahead
    native_insert_at: float = 1200.0  # m from the road's start where the truck joins native traffic
    native_gap: float = 30.0  # m, the least clearance ahead of the truck's front when it joins (also behind)
    oracle_radius: float = 400.0  # m around the truck whose vehicles the oracle's look-ahead follows
    keep_files: str | None = None  # folder to keep the generated SUMO files in (default: a temp folder)

    def __post_init__(self) -> None:
        require(
            self.backend in ("auto", "libsumo", "traci"), "SumoOptions", "backend", "auto, libsumo or traci"
        )
        require(self.emission_class.count("/") == 1, "SumoOptions", "emission_class", "'MODEL/CLASS'")
        for name in ("upstream", "downstream", "native_insert_at", "native_gap", "oracle_radius"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, "SumoOptions", name, "positive")


# ------------------------------------------------------------------------------------------------
# the frame: SUMO ↔ project, in one place
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SumoFrame:
    """SUMO's network coordinates, times and lanes ↔ the project's (see the module docstring).

    ``x_origin`` network x (m) of the project's x = 0 (the truck's front bumper at t = 0);
    ``y_right`` network y (m) of the road's right edge; ``time_origin`` SUMO time (s) of the project's
    t = 0; ``lane_of`` SUMO lane id → project lane (every lane of the network, internal ones too);
    ``index_of`` (edge id, project lane) → SUMO lane index on that edge.
    """

    x_origin: float
    y_right: float
    lane_width: float
    n_lanes: int
    time_origin: float
    lane_of: Mapping[str, int]
    index_of: Mapping[tuple[str, int], int]

    def to_project(self, x_net, y_net):
        """Project ``(x, y)`` (m) of network coordinates (scalars or arrays)."""
        return np.asarray(x_net, dtype=float) - self.x_origin, np.asarray(y_net, dtype=float) - self.y_right

    def to_sumo(self, x, y) -> tuple[float, float]:
        """Network ``(x, y)`` (m) of a project position."""
        return float(x) + self.x_origin, float(y) + self.y_right

    def project_time(self, t_sumo: float) -> float:
        return float(t_sumo) - self.time_origin

    def project_lane_of_y(self, y) -> np.ndarray:
        """Project lane(s) containing project lateral position(s) ``y`` (m), clipped to the road."""
        return np.clip(np.floor(np.asarray(y, dtype=float) / self.lane_width), 0, self.n_lanes - 1).astype(
            int
        )

    def lane_center_y(self, lane: int) -> float:
        """Project lateral position (m) of a lane's centre line."""
        return (lane + 0.5) * self.lane_width

    def sumo_index(self, edge: str, lane: int) -> int:
        """SUMO lane index on ``edge`` of project lane ``lane`` (``ValueError`` if the edge lacks it)."""
        try:
            return self.index_of[(edge, int(lane))]
        except KeyError:
            raise ValueError(f"edge {edge!r} has no lane for project lane {lane}") from None


@dataclass(frozen=True)
class SumoNetwork:
    """The generated network: its file, its edges in driving order with their start x (network, m),
    the merge point (network x, m; ``None`` without a lane drop) and the frame (``x_origin`` and
    ``time_origin`` still to be set)."""

    net_file: Path
    edges: tuple[str, ...]
    edge_start: Mapping[str, float]
    edge_end: Mapping[str, float]
    merge_x: float | None
    frame: SumoFrame

    def edge_at(self, x_net: float) -> str:
        """The normal edge whose span holds network x (the last one beyond the end)."""
        for e in self.edges:
            if x_net <= self.edge_end[e]:
                return e
        return self.edges[-1]

    def route_from(self, x_net: float) -> tuple[str, ...]:
        """The edges from the one holding ``x_net`` to the end of the road."""
        e = self.edge_at(x_net)
        return self.edges[self.edges.index(e) :]


def _write_xml(root: ET.Element, path: Path) -> None:
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)


def build_network(
    n_lanes: int,
    lane_width: float,
    speed_limit: float,
    length: float,
    folder: str | Path,
    merge: tuple[int, float] | None = None,
) -> SumoNetwork:
    """Write and convert (``netconvert``) a straight ``n_lanes``-lane highway of ``length`` m along +x.

    ``merge = (lane, x)``: project lane ``lane`` (0 or ``n_lanes − 1``) ends at network x ``x`` (m). The
    frame's lanes are read back from the network file (parsed with defusedxml).
    """
    from defusedxml import ElementTree as SafeET

    require(1 <= n_lanes <= 8, "build_network", "n_lanes", "in [1, 8]")
    require(math.isfinite(length) and length > 100.0, "build_network", "length", "> 100 m")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    nodes = ET.Element("nodes")
    edges = ET.Element("edges")
    cons = ET.Element("connections")
    speed = f"{speed_limit:.6g}"
    width = f"{lane_width:.6g}"

    def edge(edge_id: str, start: str, end: str, lanes: int, **extra: str) -> None:
        ET.SubElement(
            edges,
            "edge",
            id=edge_id,
            attrib={"from": start, "to": end},
            numLanes=str(lanes),
            speed=speed,
            width=width,
            spreadType="right",
            **extra,
        )

    if merge is None:
        ET.SubElement(nodes, "node", id="start", x="0", y="0")
        ET.SubElement(nodes, "node", id="end", x=f"{length:.3f}", y="0")
        edge("road", "start", "end", n_lanes)
        edge_ids: tuple[str, ...] = ("road",)
        merge_x = None
    else:
        lane, merge_x = int(merge[0]), float(merge[1])
        if n_lanes < 2:
            raise ValueError("a merge needs at least two lanes")
        if lane not in (0, n_lanes - 1):
            raise ValueError(
                f"merge lane {lane}: the SUMO network can end only the rightmost (0) or the leftmost "
                f"({n_lanes - 1}) lane"
            )
        if not (50.0 < merge_x < length - 50.0):
            raise ValueError(
                f"merge end at network x = {merge_x:.0f} m is not inside the {length:.0f} m road"
            )
        # lanes spread to the right of the edge line; when the leftmost lane ends, the second edge's
        # line moves right by one lane so its lanes stay where they were
        y_after = -lane_width if lane == n_lanes - 1 else 0.0
        ET.SubElement(nodes, "node", id="start", x="0", y="0")
        ET.SubElement(nodes, "node", id="merge", x=f"{merge_x:.3f}", y="0")
        ET.SubElement(nodes, "node", id="end", x=f"{length:.3f}", y=f"{y_after:.3f}")
        edge("ramp", "start", "merge", n_lanes)
        edge(
            "main",
            "merge",
            "end",
            n_lanes - 1,
            shape=f"{merge_x:.3f},{y_after:.3f} {length:.3f},{y_after:.3f}",
        )
        shift = 1 if lane == 0 else 0
        for i in range(n_lanes):
            if i == lane:
                continue  # the ending lane has no successor: its vehicles must change lanes
            ET.SubElement(
                cons,
                "connection",
                attrib={"from": "ramp", "to": "main"},
                fromLane=str(i),
                toLane=str(i - shift),
            )
        edge_ids = ("ramp", "main")
    nod, edg, con = folder / "road.nod.xml", folder / "road.edg.xml", folder / "road.con.xml"
    net = folder / "road.net.xml"
    _write_xml(nodes, nod)
    _write_xml(edges, edg)
    _write_xml(cons, con)
    netconvert = _binary("netconvert")
    if netconvert is None:
        raise SumoNotAvailable(f"the netconvert binary is missing; install it with: {INSTALL_HINT}")
    cmd = [
        netconvert,
        "--node-files",
        str(nod),
        "--edge-files",
        str(edg),
        "--connection-files",
        str(con),
        "--output-file",
        str(net),
        "--no-turnarounds",
        "true",
        "--offset.disable-normalization",
        "true",
        "--junctions.corner-detail",
        "0",
        "--no-warnings",
        "true",
    ]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    except (OSError, subprocess.SubprocessError) as exc:
        raise SumoError(f"netconvert could not run: {exc}") from None
    if proc.returncode != 0 or not net.is_file():
        raise SumoError(f"netconvert failed (status {proc.returncode}): {proc.stderr.strip()[-600:]}")

    # read the lanes back (defusedxml: no entities, no external references)
    root = SafeET.parse(net).getroot()
    lane_y: dict[str, float] = {}
    lane_edge: dict[str, tuple[str, int]] = {}
    edge_start: dict[str, float] = {}
    edge_end: dict[str, float] = {}
    for edge in root.iter("edge"):
        eid = edge.get("id", "")
        for ln in edge.iter("lane"):
            pts = [tuple(float(c) for c in p.split(",")[:2]) for p in ln.get("shape", "").split()]
            if not pts:
                raise SumoError(f"{net}: lane {ln.get('id')} has no shape")
            lane_y[ln.get("id", "")] = float(np.mean([p[1] for p in pts]))
            lane_edge[ln.get("id", "")] = (eid, int(ln.get("index", "0")))
            if edge.get("function") != "internal":
                edge_start[eid] = min(edge_start.get(eid, math.inf), pts[0][0])
                edge_end[eid] = max(edge_end.get(eid, -math.inf), pts[-1][0])
    first = edge_ids[0]
    first_lanes = [y for lid, y in lane_y.items() if lane_edge[lid][0] == first]
    if len(first_lanes) != n_lanes:
        raise SumoError(f"{net}: edge {first!r} has {len(first_lanes)} lanes, expected {n_lanes}")
    y_right = min(first_lanes) - 0.5 * lane_width
    lane_of: dict[str, int] = {}
    index_of: dict[tuple[str, int], int] = {}
    for lid, y in lane_y.items():
        rel = (y - y_right) / lane_width - 0.5
        lane = int(round(rel))
        if abs(rel - lane) > 0.05 or not (0 <= lane < n_lanes):
            raise SumoError(f"{net}: lane {lid} at y = {y:.2f} m is not on the project's lane grid")
        lane_of[lid] = lane
        index_of[lane_edge[lid]] = lane
    index_of = {(e, lane): idx for (e, idx), lane in index_of.items()}
    frame = SumoFrame(
        x_origin=0.0,
        y_right=y_right,
        lane_width=lane_width,
        n_lanes=n_lanes,
        time_origin=0.0,
        lane_of=lane_of,
        index_of=index_of,
    )
    return SumoNetwork(
        net_file=net,
        edges=edge_ids,
        edge_start=edge_start,
        edge_end=edge_end,
        merge_x=merge_x,
        frame=frame,
    )


# ------------------------------------------------------------------------------------------------
# demand: vehicle types, routes, vehicles
# ------------------------------------------------------------------------------------------------
# LC2013 personalities standing for the project's level-k drivers (no game is played in SUMO)
LEVEL_LC = {
    0: (2.0, 0.1, 2.0),
    1: (1.2, 0.6, 1.2),
    2: (0.8, 1.0, 0.8),
}  # lcAssertive, lcCooperative, lcSpeedGain


def _fmt(value: float) -> str:
    return f"{float(value):.6g}"


def _truck_vtype(parent: ET.Element, options: SimOptions, sumo_options: SumoOptions) -> None:
    tp = options.truck
    ET.SubElement(
        parent,
        "vType",
        id="truck",
        vClass="truck",
        length=_fmt(tp.length),
        width=_fmt(tp.width),
        minGap="0",
        accel=_fmt(max(tp.max_traction_force / tp.mass, 0.1)),
        decel=_fmt(tp.max_brake_decel),
        emergencyDecel=_fmt(tp.max_brake_decel),
        maxSpeed="45",
        sigma="0",
        speedFactor="1",
        emissionClass=sumo_options.emission_class,
        mass=_fmt(tp.mass),
        color="1,0,0",
    )


@dataclass
class _Demand:
    """What the loop needs to know about the generated demand."""

    routes_file: Path
    lc_off: set[str] = field(default_factory=set)  # vehicles with laneChangeMode 0 from the start
    speed_factor: dict[str, float] = field(default_factory=dict)  # record vehicles' desired/limit
    native: bool = False


def _record_demand(
    scenario: Scenario,
    seed: int,
    network: SumoNetwork,
    x_origin: float,
    folder: Path,
    options: SimOptions,
    sumo_options: SumoOptions,
) -> _Demand:
    """Routes file of a project record: one vType and one vehicle per traffic vehicle, and the truck."""
    from scenarios.traffic import REPLAY_KIND
    from scenarios.traffic import driver_table as _driver_table

    rng = np.random.default_rng([int(seed), int(scenario.seed)])
    rows = _driver_table(scenario, rng, options.traffic, scenario.ego.speed)
    root = ET.Element("routes")
    _truck_vtype(root, options, sumo_options)
    limit = scenario.road.speed_limit
    lane_w = scenario.road.lane_width
    demand = _Demand(routes_file=folder / "road.rou.xml")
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
            length=_fmt(r["length"]),
            width=_fmt(r["width"]),
            minGap=_fmt(r["s0"]),
            accel=_fmt(r["a_max"]),
            decel=_fmt(r["b_comf"]),
            emergencyDecel="8",
            tau=_fmt(r["time_gap"]),
            delta="4",
            speedFactor=_fmt(factor),
            maxSpeed="60",
            lcAssertive=_fmt(assertive),
            lcCooperative=_fmt(cooperative),
            lcSpeedGain=_fmt(speed_gain),
            maxSpeedLat=_fmt(lane_w / float(r["lc_duration"])),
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
            departPos=_fmt(x_net - network.edge_start[edge]),
            departSpeed=_fmt(v),
            insertionChecks="none",
        )
    _write_xml(root, demand.routes_file)
    return demand


def _record_extent(scenario: Scenario, options: SimOptions) -> tuple[float, float]:
    """(m behind, m ahead) of the truck's start that the record's traffic can occupy at t = 0."""
    behind = max([-v.x + v.length for v in scenario.vehicles] + [0.0])
    ahead = max([v.x for v in scenario.vehicles] + [0.0])
    rt = scenario.random_traffic
    if rt is not None and rt.n_vehicles:
        behind = max(behind, rt.behind + 20.0)
        ahead = max(ahead, rt.ahead)
    return behind + options.truck.length, ahead


# ------------------------------------------------------------------------------------------------
# scripted events
# ------------------------------------------------------------------------------------------------
class _Events:
    """The record's time-triggered events, applied to a running SUMO (main or the oracle's look-ahead).

    Plain data (deep-copied for a look-ahead): which events started, their start speeds and desired
    speeds, the lane-change requests active."""

    def __init__(
        self,
        events: Sequence[EventSpec],
        speed_limit: float,
        lane_width: float,
        speed_factor: Mapping[str, float],
    ) -> None:
        self.events = tuple(events)
        self.limit = float(speed_limit)
        self.lane_width = float(lane_width)
        self.factor = dict(speed_factor)
        self.state: dict[int, dict[str, float]] = {}
        self.speed_modes: dict[str, int] = {}  # TraCI settings a reloaded state would lose
        self.lc_requests: dict[str, tuple[int, float]] = {}  # vehicle → (target project lane, until s)

    def apply(self, api: Any, t: float, dt: float, present: set[str], frame: SumoFrame) -> None:
        """Set this cycle's commands for the step from project time ``t`` to ``t + dt``."""
        for k, ev in enumerate(self.events):
            vid = f"v{ev.vehicle}"
            if t + 1e-9 < ev.time or vid not in present:
                continue
            st = self.state.setdefault(k, {})
            if st.get("done"):
                continue
            if ev.kind == "brake":
                if "v0" not in st:
                    st["v0"] = float(api.vehicle.getSpeed(vid))
                    api.vehicle.setSpeedMode(vid, SPEED_MODE_HARD_BRAKE)
                    self.speed_modes[vid] = SPEED_MODE_HARD_BRAKE
                end = ev.time + ev.duration
                if t + dt >= end - 1e-9:
                    api.vehicle.setSpeed(vid, -1.0)  # back to its driver model
                    api.vehicle.setSpeedMode(vid, SPEED_MODE_ALL_CHECKS)
                    self.speed_modes.pop(vid, None)
                    st["done"] = 1.0
                else:
                    api.vehicle.setSpeed(vid, max(st["v0"] - ev.decel * (t + dt - ev.time), 0.0))
            elif ev.kind == "speed":
                if "f0" not in st:
                    st["f0"] = self.factor.get(vid, float(api.vehicle.getSpeedFactor(vid)))
                v0 = st["f0"] * self.limit
                target = float(ev.target_speed)  # type: ignore[arg-type]
                step = ev.rate * (t + dt - ev.time)
                v_des = min(v0 + step, target) if target >= v0 else max(v0 - step, target)
                self.factor[vid] = v_des / self.limit
                api.vehicle.setSpeedFactor(vid, max(v_des, 0.01) / self.limit)
                if v_des == target:
                    st["done"] = 1.0
            else:  # lane_change
                if "target" not in st:
                    x, y = api.vehicle.getPosition(vid)
                    lane = int(frame.project_lane_of_y(frame.to_project(x, y)[1]))
                    st["target"] = float(lane + (1 if ev.direction == "left" else -1))
                    api.vehicle.setMaxSpeedLat(vid, self.lane_width / ev.duration)
                    self.lc_requests[vid] = (int(st["target"]), ev.time + ev.duration + 5.0)
                    self._request(api, vid, int(st["target"]), ev.duration + 5.0, frame)
                st["done"] = 1.0
        for vid, (_, until) in list(self.lc_requests.items()):
            if t > until or vid not in present:
                del self.lc_requests[vid]

    @staticmethod
    def _request(api: Any, vid: str, lane: int, duration: float, frame: SumoFrame) -> None:
        edge = api.vehicle.getRoadID(vid)
        try:
            index = frame.sumo_index(edge, lane)
        except ValueError:
            return  # no such lane here (off the road, or an internal edge): the request is dropped
        api.vehicle.changeLane(vid, index, duration)

    def reapply(self, api: Any, t: float, present: set[str], frame: SumoFrame) -> None:
        """Re-issue the TraCI settings a loaded state does not keep (speed modes, lane-change requests)."""
        for vid, mode in self.speed_modes.items():
            if vid in present:
                api.vehicle.setSpeedMode(vid, mode)
        for vid, (lane, until) in self.lc_requests.items():
            if vid in present and until > t:
                self._request(api, vid, lane, until - t, frame)


# ------------------------------------------------------------------------------------------------
# the oracle's look-ahead: a second SUMO loading the main one's state
# ------------------------------------------------------------------------------------------------
class _SumoOracle:
    """True future for the oracle controller (see the module docstring)."""

    def __init__(self, args: Sequence[str], state_file: Path, options: SimOptions, radius: float) -> None:
        self.args = list(args)
        self.state_file = state_file
        self.options = options
        self.radius = float(radius)
        self.sim = _Sim(self.args, "traci")
        self.next_refresh = -math.inf
        self.future: dict[int, Trajectory] = {}
        self.checks: dict[int, dict[int, float]] = {}
        self.max_error = math.nan
        self.wall_s = 0.0

    def update(
        self,
        k: int,
        t: float,
        main: Any,
        truck_v: float,
        events: _Events,
        lc_off: set[str],
        ids: _Ids,
        frame: SumoFrame,
        dt: float,
    ) -> Mapping[int, Trajectory]:
        if t < self.next_refresh - 1e-9:
            return self.future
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

    def verify(
        self, k: int, truth: Mapping[int, tuple[float, float]], ego_x: float, sensor: tuple[float, float]
    ):
        predicted = self.checks.pop(k, None)
        if predicted is None:
            return
        for vid, (x, _) in truth.items():
            dx = x - ego_x
            if vid in predicted and -sensor[1] <= dx <= sensor[0]:
                err = abs(predicted[vid] - x)
                self.max_error = err if math.isnan(self.max_error) else max(self.max_error, err)

    def close(self) -> None:
        self.sim.close()


class _Ids:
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


# ------------------------------------------------------------------------------------------------
# the run
# ------------------------------------------------------------------------------------------------
def _sumo_args(
    network: SumoNetwork, demand: _Demand, seed: int, dt: float, log: Path, with_state: bool
) -> list[str]:
    args = [
        "--net-file",
        str(network.net_file),
        "--route-files",
        str(demand.routes_file),
        "--step-length",
        _fmt(dt),
        "--begin",
        "0",
        "--seed",
        str(int(seed) % (2**31 - 1)),
        "--lanechange.duration",
        "4",  # continuous lane changes (lateral speed per vType: maxSpeedLat)
        "--collision.action",
        "warn",
        "--collision.check-junctions",
        "true",
        "--time-to-teleport",
        "-1",
        "--max-depart-delay",
        "10",
        "--no-step-log",
        "true",
        "--duration-log.disable",
        "true",
        "--no-warnings",
        "true",
        "--error-log",
        str(log),
        "--device.rerouting.probability",
        "0",
    ]
    if with_state:
        args += ["--save-state.rng", "true", "--save-state.precision", "10"]
    return args


def _truth(
    api: Any,
    ids: _Ids,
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


def _insert_truck_native(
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
        departPos=_fmt(best_x - network.edge_start[edge]),
        departSpeed=_fmt(scenario.ego.speed),
    )
    # SUMO's insertion check may still refuse the spot (a fast follower, a slow leader); moving the
    # pending vehicle there inserts it regardless, as the record vehicles' insertionChecks="none" does
    xn, yn = best_x, frame.y_right + frame.lane_center_y(lane)
    api.vehicle.setSpeedMode(TRUCK_ID, SPEED_MODE_OFF)
    api.vehicle.moveToXY(TRUCK_ID, edge, frame.sumo_index(edge, lane), xn, yn, keepRoute=1)
    api.vehicle.setSpeed(TRUCK_ID, scenario.ego.speed)
    return best_x


def run_sumo_scenario(
    scenario: Scenario,
    controller: Controller,
    *,
    seed: int = 0,
    options: SimOptions | None = None,
    sumo_options: SumoOptions | None = None,
) -> RunResult:
    """Run ``controller`` through ``scenario`` in SUMO (see the module docstring); the same contract as
    :func:`scenarios.simulator.run_scenario`: the controller is ``reset()`` first, nothing a controller
    does raises, and the :class:`RunResult` carries its metrics — with ``sumo_fuel_g`` (SUMO's HBEFA4
    fuel up to the distance), ``sumo_emission_class``, ``sumo_position_error_m`` /
    ``sumo_speed_error_mps`` (largest distance between SUMO's truck and the plant's) and ``sumo_backend``
    added. Raises :class:`SumoNotAvailable` without SUMO, ``ValueError`` for a scenario SUMO cannot
    represent and :class:`SumoError` when SUMO itself fails."""
    require_sumo()
    opts = options or SimOptions()
    sopts = sumo_options or SumoOptions()
    native = getattr(scenario, "sumo", None)
    if any(abs(g) > 0 for _, g in scenario.grade_profile):
        raise ValueError("SUMO co-simulation: grade profiles are not supported (the generated road is flat)")
    if scenario.replay is not None:
        raise ValueError("SUMO co-simulation: replay scenarios have no SUMO driver (the leader is recorded)")
    backend = _choose_backend(sopts.backend)
    tmp = None
    if sopts.keep_files:
        folder = Path(sopts.keep_files)
        folder.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="levelk-sumo-")
        folder = Path(tmp.name)
    try:
        return _run(scenario, controller, seed, opts, sopts, native, backend, folder)
    finally:
        if tmp is not None:
            tmp.cleanup()


def _run(
    scenario: Scenario,
    controller: Controller,
    seed: int,
    opts: SimOptions,
    sopts: SumoOptions,
    native: Any,
    backend: str,
    folder: Path,
) -> RunResult:
    wall0 = _time.perf_counter()
    dt = opts.dt
    duration = opts.duration if opts.duration is not None else scenario.duration
    distance = opts.distance if opts.distance is not None else scenario.distance
    truck = opts.truck
    road_spec = scenario.road
    lane_w = road_spec.lane_width
    if native is not None:
        x_origin_guess = sopts.native_insert_at
        ahead = 0.0
    else:
        behind, ahead = _record_extent(scenario, opts)
        x_origin_guess = behind + sopts.upstream
    length = x_origin_guess + 150.0 + max(distance, 1.0) + ahead + sopts.downstream
    merge = None
    if scenario.merge is not None:
        merge = (scenario.merge.lane, x_origin_guess + scenario.merge.end)
    network = build_network(road_spec.n_lanes, lane_w, road_spec.speed_limit, length, folder, merge)
    sumo_seed = int(seed) * 1_000_003 + int(scenario.seed)
    warnings: list[str] = []
    if native is not None:
        from scenarios.sumo_suite import write_native_demand

        demand = write_native_demand(scenario, native, seed, network, folder, opts, sopts)
    else:
        demand = _record_demand(scenario, seed, network, x_origin_guess, folder, opts, sopts)
    is_oracle = bool(getattr(controller, "needs_true_future", False))
    args = _sumo_args(network, demand, sumo_seed, dt, folder / "sumo-errors.log", with_state=is_oracle)
    sim = _Sim(args, backend)
    oracle: _SumoOracle | None = None
    try:
        api = sim.api
        if native is not None:
            warm_steps = int(round(native.warmup / dt))
            for _ in range(warm_steps):
                api.simulationStep()
            x_origin = _insert_truck_native(api, network, scenario, sopts, truck.length)
            api.simulationStep()
        else:
            x_origin = x_origin_guess
            api.simulationStep()  # inserts the record's vehicles at their depart positions
        if TRUCK_ID not in api.vehicle.getIDList():
            raise SumoError(f"SUMO did not insert the truck (see {folder / 'sumo-errors.log'})")
        frame = dataclasses.replace(
            network.frame, x_origin=x_origin, time_origin=float(api.simulation.getTime())
        )
        api.vehicle.setSpeedMode(TRUCK_ID, SPEED_MODE_OFF)
        api.vehicle.setLaneChangeMode(TRUCK_ID, LANE_CHANGE_MODE_OFF)
        present = set(api.vehicle.getIDList())
        for vid in demand.lc_off & present:
            api.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE_OFF)
        if is_oracle:
            oracle = _SumoOracle(args, folder / "oracle-state.xml", opts, sopts.oracle_radius)
        return _loop(
            scenario,
            controller,
            seed,
            opts,
            sopts,
            api,
            sim.backend,
            network,
            frame,
            demand,
            oracle,
            duration,
            distance,
            warnings,
            wall0,
        )
    finally:
        if oracle is not None:
            oracle.close()
        sim.close()


def _loop(
    scenario,
    controller,
    seed,
    opts,
    sopts,
    api,
    backend,
    network,
    frame,
    demand,
    oracle,
    duration,
    distance,
    warnings,
    wall0,
) -> RunResult:
    dt = opts.dt
    truck = opts.truck
    road = Road(
        n_lanes=scenario.road.n_lanes,
        lane_width=scenario.road.lane_width,
        speed_limit=scenario.road.speed_limit,
    )
    ego_lane = scenario.ego.lane
    ego_y = frame.lane_center_y(ego_lane)
    perception, all_faults, solver_faults = run_faults(scenario, road, controller, opts, seed)
    plant = TruckPlant(truck, substep=opts.plant_substep)
    state = plant.reset(0.0, scenario.ego.speed, 0.0, 0.0)
    controller.reset()
    n_sub = int(round(dt / opts.plant_substep))
    events = _Events(
        scenario.events, scenario.road.speed_limit, scenario.road.lane_width, demand.speed_factor
    )
    ids = _Ids()
    sizes: dict[str, tuple[float, float]] = {}
    y_prev: dict[int, float] = {}
    fine = {k: [v] for k, v in (("t", 0.0), ("x", state.x), ("v", state.v), ("a", state.a), ("grade", 0.0))}
    faults: list[FaultRecord] = []
    cycle = ControlCycle(
        controller, opts, all_faults, faults, solver_faults=solver_faults, extra_columns=("sumo_fuel_rate",)
    )
    record: dict[int, dict[str, list[float]]] | None = {} if opts.record_traffic else None
    collision = None
    touching: set[int] = set()
    stopped = completed = False
    seen_sumo_collisions: set[tuple[str, str]] = set()
    traffic_collisions = 0
    position_error = 0.0
    speed_error = 0.0
    seen_vehicles: set[int] = set()
    sensor = (perception.config.range_ahead, perception.config.range_behind)
    n_max = int(math.floor(duration / dt + 1e-9))

    def check(rows: np.ndarray, ego_x: float):  # _truth's rows: id, x, y, v, a, length, width, vy
        r = rows.T
        return check_bodies(
            r[0], r[1], r[2], r[3], r[5], r[6], frame.lane_width, ego_x, ego_y, ego_lane, truck
        )

    rows, sids = _truth(api, ids, frame, sizes, y_prev, dt)
    for k in range(n_max + 1):
        t = k * dt
        seen_vehicles.update(int(v) for v in rows[:, 0])
        gap, lead_v, lead_id, _ = check(rows, state.x)
        if record is not None:
            for r in rows:
                rec = record.setdefault(int(r[0]), {"t": [], "x": [], "y": [], "v": [], "a": []})
                for key, value in zip(("t", "x", "y", "v", "a"), (t, r[1], r[2], r[3], r[4]), strict=True):
                    rec[key].append(float(value))
        if oracle is not None:
            oracle.verify(k, {int(r[0]): (float(r[1]), float(r[2])) for r in rows}, state.x, sensor)
        if k == n_max or completed or stopped:
            cycle.record(t, state.x, state.v, state.a, gap, lead_v, lead_id, 0.0, sumo_fuel_rate=math.nan)
            break

        ego_state = VehicleState(
            id=EGO_ID,
            x=state.x,
            y=ego_y,
            lane=ego_lane,
            v=max(state.v, 0.0),
            a=state.a,
            length=truck.length,
            width=truck.width,
        )
        near = np.abs(rows[:, 1] - state.x) < 400.0 if rows.size else np.zeros(0, dtype=bool)
        scene, seen = perception.measure(t, ego_state, rows[near])
        faults.extend(seen)
        true_future = None
        if oracle is not None:
            true_future = oracle.update(k, t, api, state.v, events, demand.lc_off, ids, frame, dt)
        obs = Observation(
            scene=scene, set_speed=scenario.ego.set_speed, dt=dt, grade=0.0, true_future=true_future
        )
        applied = cycle.command(t, obs, fault_now=bool(seen))
        a_cmd = applied.accel

        x_t, v_t, a_t = state.x, state.v, state.a
        # the plant integrates the command; SUMO's truck is then set to the plant's state
        for s in range(n_sub):
            state = plant.step(a_cmd, opts.plant_substep, 0.0)
            fine["t"].append(t + (s + 1) * opts.plant_substep)
            fine["x"].append(state.x)
            fine["v"].append(state.v)
            fine["a"].append(state.a)
            fine["grade"].append(0.0)
        present = set(sids) | {TRUCK_ID}
        events.apply(api, t, dt, present, frame)
        xn, yn = frame.to_sumo(state.x, ego_y)
        api.vehicle.moveToXY(TRUCK_ID, "", -1, xn, yn, keepRoute=1)
        api.vehicle.setSpeed(TRUCK_ID, max(state.v, 0.0))
        api.simulationStep()
        if TRUCK_ID not in api.vehicle.getIDList():
            raise SumoError(f"the truck left SUMO's network at t = {t + dt:.2f} s (x = {state.x:.1f} m)")
        sumo_x = float(api.vehicle.getPosition(TRUCK_ID)[0]) - frame.x_origin
        position_error = max(position_error, abs(sumo_x - state.x))
        speed_error = max(speed_error, abs(float(api.vehicle.getSpeed(TRUCK_ID)) - max(state.v, 0.0)))
        fuel_rate = float(api.vehicle.getFuelConsumption(TRUCK_ID)) / MG_PER_G  # mg/s → g/s
        n_perceived = len(scene) - 1
        cycle.record(
            t, x_t, v_t, a_t, gap, lead_v, lead_id, 0.0, applied, n_perceived, sumo_fuel_rate=fuel_rate
        )

        rows, sids = _truth(api, ids, frame, sizes, y_prev, dt)
        _, _, _, hit = check(rows, state.x)
        new = record_contact(hit, t + dt, touching, faults)
        if new is not None:
            collision = collision or new
            stopped = opts.stop_on_collision
        for c in api.simulation.getCollisions():
            pair = (str(c.collider), str(c.victim))
            if TRUCK_ID not in pair and pair not in seen_sumo_collisions:
                seen_sumo_collisions.add(pair)
                traffic_collisions += 1
        if state.x >= distance:
            completed = True

    if position_error > 0.05:
        warnings.append(f"SUMO's truck was up to {position_error:.3f} m from the plant's position")
    result = finish_run(
        scenario,
        controller,
        seed,
        distance,
        cycle,
        fine,
        faults,
        record,
        collision=collision,
        completed=completed,
        wall0=wall0,
        oracle_future_err_m=oracle.max_error if oracle is not None else math.nan,
        traffic_collisions=traffic_collisions,
        n_vehicles=len(seen_vehicles),
        warnings=warnings,
    )
    series = result.series
    metrics = dict(result.metrics)
    metrics.update(
        sumo_fuel_g=sumo_fuel_to(series["t"], series["sumo_fuel_rate"], float(metrics["travel_time_s"])),
        sumo_emission_class=sopts.emission_class,
        sumo_position_error_m=position_error,
        sumo_speed_error_mps=speed_error,
        sumo_backend=backend,
        sumo_oracle_wall_s=oracle.wall_s if oracle is not None else math.nan,
    )
    object.__setattr__(result, "metrics", metrics)
    return result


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
