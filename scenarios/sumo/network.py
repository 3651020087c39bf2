"""The generated network and the frame: a straight multi-lane highway along +x (plain node/edge/
connection XML turned into ``road.net.xml`` by SUMO's ``netconvert``; an on-ramp merge is a lane drop:
the record's ``merge`` lane ends at ``end``, two edges, the second without that lane; only the
rightmost or the leftmost lane can end), and the conversion SUMO ↔ project in one place
(:class:`SumoFrame`, read from the generated network itself, parsed with :mod:`defusedxml`).
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from scenarios.sumo.backend import INSTALL_HINT, SumoError, SumoNotAvailable, sumo_binary
from vehicle_models.config import require

__all__ = ["SumoFrame", "SumoNetwork", "build_network", "write_xml"]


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


def write_xml(root: ET.Element, path: Path) -> None:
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
    write_xml(nodes, nod)
    write_xml(edges, edg)
    write_xml(cons, con)
    netconvert = sumo_binary("netconvert")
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
