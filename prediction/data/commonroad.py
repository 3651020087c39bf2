"""CommonRoad scenario XML → :class:`~prediction.data.tracks.TrackSet`, through ``commonroad-io``.

Safety first: the file is size-checked and refused if it declares a DTD or entities
(:func:`prediction.guards.check_xml_safe`, parsed with ``defusedxml``) before ``commonroad-io`` reads
it, so no entity expansion or external entity can reach the XML parser that builds the scenario.

Road frame. CommonRoad states are 2-D (x, y, heading, speed) in a local, rotated frame; the project's
road frame is 1-D lanes along a straight road. The choices, all documented in the track set's notes:

* **Road axis**: the principal direction of all lanelet centre-line vertices, oriented so that most
  vehicles drive in +x. ``x`` is the projection of the front bumper (centre + ½ length along the
  heading) on this axis, measured from the first lanelet vertex. This is exact for straight highways
  (the US-101 and I-80 scenes) and an approximation on curved or urban roads.
* **Lanes** from the lanelet network: a lanelet's lane is counted from the *left* (median) edge by
  walking its same-direction left neighbours, so an auxiliary or ramp lane appearing on the right
  does not renumber the other lanes (NGSIM numbers from the left for the same reason). A lanelet with
  no neighbour on either side inherits the lane of its successor or predecessor (an on-ramp that
  becomes the rightmost lane). Internal lane = ``n_lanes − 1 − left count``, ``n_lanes`` the widest
  cross-section. Lanelets running against the road axis, and vehicles driving against it, are dropped
  (noted): the project's road is one-directional.
* **Each state's lane** is that of the lanelet containing its centre (several candidates, as at
  merges and intersections: the one whose direction best matches the heading, then the previous
  lane); a state outside every lanelet takes the nearest lanelet within one lane width, else it is
  dropped (noted).
* **Lateral position relative to the lane centre**: ``y = (lane + ½)·lane_width + d`` with ``d`` the
  signed distance of the vehicle centre from its lanelet's centre line (positive to the left) and
  ``lane_width`` the median lanelet width, so ``y`` is continuous across a lane boundary when lanes are
  equally wide.
* Longitudinal speed: the state's speed times the cosine of the heading relative to the axis, clipped
  at 0; acceleration from the state when given, else the backward difference of the speed.
* **Map features** (:class:`~vehicle_models.scene.Road`), from lanelet adjacency and
  successors, along the axis (``x`` of a lanelet: its centre line's projection). A lanelet is *joined*
  to the road where it has a same-direction neighbour. For each internal lane, the joined stretch
  ``[J0, J1]`` of its lanelets:

  - ``J0`` more than ``feature_tolerance`` (5 m) after the network's start: the lane *starts* there
    (``lane_starts``): an on-ramp whose lanelet runs alone until it gains a left neighbour (US-101
    maps 10, 12, 13, 15: the isolated lanelet and its successor), or a lane added there;
  - ``J1`` more than 5 m before the network's end: the lane *ends* there (``lane_ends``) for through
    traffic; if a lanelet of the lane continues alone after it (a successor without neighbours: an
    off-ramp diverging, US-101 maps 3, 7, 9, 14), the lane leads to an **exit** at ``J1``
    (``Road.exits``, named after that lanelet), else it is a lane drop;
  - lanelets with a ``MAX_SPEED`` traffic sign give their lane's speed limit
    (``lane_speed_limits``; none of the bundled files has one).

  ``map_features = False`` gives the plain road.

Malformed input raises :class:`~prediction.guards.DataFormatError` naming the file and the element
(the obstacle id and time step) or the reader's message.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prediction.data.tracks import Track, TrackSet
from prediction.guards import MAX_VEHICLES_PER_SCENE, DataFormatError, check_xml_safe
from vehicle_models.scene import LaneNumbering, Road

__all__ = ["CommonRoadOptions", "load_commonroad_xml"]


@dataclass(frozen=True)
class CommonRoadOptions:
    """Options of :func:`load_commonroad_xml`."""

    speed_limit: float = 29.0576  # m/s (65 mph) when the map gives none
    min_samples: int = 2  # tracks shorter than this are dropped
    max_bytes: int | None = None  # file size limit (None: prediction.guards default)
    map_features: bool = True  # lanes that start/end, exits, per-lane limits from the lanelet network
    feature_tolerance: float = 5.0  # m: a joined stretch this close to the network's ends is not a feature


@dataclass
class _Lanelet:
    lid: int
    centre: np.ndarray  # (P, 2)
    width: float
    left: int | None
    right: int | None
    succ: list[int]
    pred: list[int]
    polygon: object
    max_speed: float | None = None  # m/s, from a MAX_SPEED traffic sign


def _signed_offset(poly: np.ndarray, p: np.ndarray) -> tuple[float, float, float]:
    """(distance along the polyline, signed lateral offset (left +), heading of the segment)."""
    seg = poly[1:] - poly[:-1]
    seg_len2 = np.maximum((seg**2).sum(axis=1), 1e-12)
    w = ((p - poly[:-1]) * seg).sum(axis=1) / seg_len2
    w = np.clip(w, 0.0, 1.0)
    proj = poly[:-1] + seg * w[:, None]
    d2 = ((p - proj) ** 2).sum(axis=1)
    k = int(np.argmin(d2))
    cross = seg[k, 0] * (p[1] - poly[k, 1]) - seg[k, 1] * (p[0] - poly[k, 0])
    lens = np.sqrt(seg_len2)
    along = float(lens[:k].sum() + w[k] * lens[k])
    return along, float(math.copysign(math.sqrt(d2[k]), cross)), float(math.atan2(seg[k, 1], seg[k, 0]))


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def load_commonroad_xml(path: str | Path, options: CommonRoadOptions | None = None) -> TrackSet:
    """Read a CommonRoad scenario into a track set (see the module docstring)."""
    opts = options or CommonRoadOptions()
    path = Path(path)
    check_xml_safe(path, opts.max_bytes)
    try:
        from commonroad.common.file_reader import CommonRoadFileReader
    except ImportError:  # an optional extra (commonroad-io pins a vulnerable protobuf; scenarios/audit.py)
        raise DataFormatError(
            f"{path}: reading CommonRoad needs the optional extra: pip install 'levelk-acc[commonroad]'"
        ) from None
    try:
        # commonroad-io prints format notices on stdout; a run must not print
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            scenario, _ = CommonRoadFileReader(str(path)).open()
    except DataFormatError:
        raise
    except Exception as exc:
        raise DataFormatError(
            f"{path}: not a readable CommonRoad scenario: {type(exc).__name__}: {exc}"
        ) from None
    notes: list[str] = []
    dt = float(scenario.dt)
    if not (math.isfinite(dt) and dt > 0):
        raise DataFormatError(
            f"{path}: <commonRoad timeStepSize>: {scenario.dt!r} is not a positive time step"
        )
    net = scenario.lanelet_network
    lanelets: dict[int, _Lanelet] = {}
    for ll in net.lanelets:
        centre = np.asarray(ll.center_vertices, dtype=float)
        if centre.ndim != 2 or centre.shape[0] < 2 or not np.all(np.isfinite(centre)):
            raise DataFormatError(f"{path}: lanelet {ll.lanelet_id}: centre line is not a finite polyline")
        width = float(
            np.median(np.linalg.norm(np.asarray(ll.left_vertices) - np.asarray(ll.right_vertices), axis=1))
        )
        lanelets[ll.lanelet_id] = _Lanelet(
            ll.lanelet_id,
            centre,
            width,
            ll.adj_left if ll.adj_left_same_direction else None,
            ll.adj_right if ll.adj_right_same_direction else None,
            list(ll.successor or []),
            list(ll.predecessor or []),
            ll.polygon,
            _max_speed(net, ll),
        )
    if not lanelets:
        raise DataFormatError(f"{path}: <laneletNetwork> has no lanelet")

    # Road axis: principal direction of the centre lines, oriented with the traffic.
    verts = np.concatenate([ll.centre for ll in lanelets.values()])
    mean = verts.mean(axis=0)
    _, _, vt = np.linalg.svd(verts - mean, full_matrices=False)
    axis = vt[0]
    obstacles = list(scenario.dynamic_obstacles)
    if len(obstacles) > MAX_VEHICLES_PER_SCENE:
        raise DataFormatError(
            f"{path}: {len(obstacles)} dynamic obstacles, above the limit of {MAX_VEHICLES_PER_SCENE}"
        )
    headings = []
    for ob in obstacles:
        headings.append(float(getattr(ob.initial_state, "orientation", 0.0)))
    if headings:
        mean_dir = np.array([np.cos(headings).sum(), np.sin(headings).sum()])
        if float(mean_dir @ axis) < 0:
            axis = -axis
    axis_angle = math.atan2(axis[1], axis[0])

    # Lanelets along the axis; lane counted from the left.
    along = {}
    for lid, ll in lanelets.items():
        d = ll.centre[-1] - ll.centre[0]
        along[lid] = _angle_diff(math.atan2(d[1], d[0]), axis_angle) < math.pi / 2
    n_against = sum(1 for v in along.values() if not v)
    if n_against:
        notes.append(f"dropped {n_against} lanelet(s) running against the road axis (one direction kept)")
    left_count: dict[int, int] = {}

    def count_left(lid: int, depth: int = 0) -> int:
        if lid in left_count:
            return left_count[lid]
        ll = lanelets[lid]
        if depth > len(lanelets) or ll.left is None or ll.left not in lanelets:
            n = 0
        else:
            n = 1 + count_left(ll.left, depth + 1)
        left_count[lid] = n
        return n

    isolated = [lid for lid, ll in lanelets.items() if along[lid] and ll.left is None and ll.right is None]
    for lid in lanelets:
        if along[lid] and lid not in isolated:
            count_left(lid)
    for _ in range(len(lanelets)):  # isolated lanelets inherit from their neighbours in the chain
        changed = False
        for lid in isolated:
            if lid in left_count:
                continue
            ll = lanelets[lid]
            for other in (*ll.succ, *ll.pred):
                if other in left_count:
                    left_count[lid] = left_count[other]
                    changed = True
                    break
        if not changed:
            break
    for lid in isolated:
        left_count.setdefault(lid, 0)
    width_right = {}
    for lid in left_count:
        n, cur = 0, lanelets[lid]
        while cur.right is not None and cur.right in lanelets and n <= len(lanelets):
            n += 1
            cur = lanelets[cur.right]
        width_right[lid] = n
    n_lanes = max(left_count[lid] + width_right[lid] + 1 for lid in left_count)
    n_lanes = max(n_lanes, max(left_count.values()) + 1)
    lane_of_lanelet = {lid: n_lanes - 1 - c for lid, c in left_count.items()}
    lane_width = float(np.median([lanelets[lid].width for lid in left_count]))
    origin = float(np.min(verts @ axis))
    features: dict = {}
    if opts.map_features:
        features = _map_features(lanelets, lane_of_lanelet, n_lanes, axis, origin, opts, notes)
    try:
        road = Road(
            n_lanes=n_lanes,
            lane_width=lane_width,
            speed_limit=opts.speed_limit,
            numbering=LaneNumbering.LEFT_IS_ONE,
            **features,
        )
    except ValueError as exc:
        raise DataFormatError(f"{path}: <laneletNetwork>: inconsistent lane features: {exc}") from None

    tracks: list[Track] = []
    n_dropped_states = n_nearest = n_against_veh = n_short = 0
    for ob in obstacles:
        oid = ob.obstacle_id
        shape = ob.obstacle_shape
        length = float(getattr(shape, "length", 0.0) or 0.0)
        width = float(getattr(shape, "width", 0.0) or 0.0)
        if not (length > 0 and width > 0):
            raise DataFormatError(f"{path}: obstacle {oid}: shape has no positive length and width")
        states = [ob.initial_state]
        if ob.prediction is not None and getattr(ob.prediction, "trajectory", None) is not None:
            states += list(ob.prediction.trajectory.state_list)
        rows = []
        for st in states:
            step = getattr(st, "time_step", None)
            pos = getattr(st, "position", None)
            theta = getattr(st, "orientation", None)
            speed = getattr(st, "velocity", None)
            where = f"{path}: obstacle {oid}, time step {step}"
            if step is None or pos is None or theta is None or speed is None:
                raise DataFormatError(f"{where}: state lacks time_step, position, orientation or velocity")
            try:
                p = np.asarray(pos, dtype=float).reshape(2)
                theta, speed = float(theta), float(speed)
                acc = getattr(st, "acceleration", None)
                acc = None if acc is None else float(acc)
            except (TypeError, ValueError):
                raise DataFormatError(f"{where}: position, orientation or velocity is not numeric") from None
            if not (np.all(np.isfinite(p)) and math.isfinite(theta) and math.isfinite(speed)):
                raise DataFormatError(f"{where}: non-finite position, orientation or velocity")
            rows.append((int(step), p, theta, speed, acc))
        steps = [r[0] for r in rows]
        if any(b <= a for a, b in itertools.pairwise(steps)):
            k = next(i for i in range(1, len(steps)) if steps[i] <= steps[i - 1])
            raise DataFormatError(f"{path}: obstacle {oid}, time step {steps[k]}: time steps out of order")
        if _angle_diff(float(np.mean([r[2] for r in rows])), axis_angle) > math.pi / 2:
            n_against_veh += 1
            continue
        found = net.find_lanelet_by_position([r[1] for r in rows])
        t_l, x_l, y_l, v_l, a_l, lane_l = [], [], [], [], [], []
        prev_lane = None
        for (step, p, theta, speed, acc), cands in zip(rows, found, strict=True):
            cands = [c for c in cands if c in lane_of_lanelet]
            best = None
            if cands:
                scored = []
                for c in cands:
                    _, d, head = _signed_offset(lanelets[c].centre, p)
                    scored.append((_angle_diff(head, theta), lane_of_lanelet[c] != prev_lane, abs(d), c, d))
                best = min(scored)
            else:
                near = []
                for c in lane_of_lanelet:
                    _, d, head = _signed_offset(lanelets[c].centre, p)
                    if abs(d) <= lane_width:
                        near.append((abs(d), _angle_diff(head, theta), c, d))
                if near:
                    n_nearest += 1
                    dmin = min(near)
                    best = (dmin[1], False, dmin[0], dmin[2], dmin[3])
            if best is None:
                n_dropped_states += 1
                continue
            lid, d = best[3], best[4]
            lane = lane_of_lanelet[lid]
            prev_lane = lane
            rel = theta - axis_angle
            front = p + 0.5 * length * np.array([math.cos(theta), math.sin(theta)])
            t_l.append(step * dt)
            x_l.append(float(front @ axis) - origin)
            y_l.append((lane + 0.5) * lane_width + d)
            v_l.append(max(speed * math.cos(rel), 0.0))
            a_l.append(math.nan if acc is None else acc * math.cos(rel))
            lane_l.append(lane)
        # keep the longest run of consecutive time steps (dropped states make gaps)
        if not t_l:
            n_short += 1
            continue
        t_arr = np.array(t_l)
        cuts = np.flatnonzero(np.diff(np.rint(t_arr / dt)) != 1) + 1
        pieces = np.split(np.arange(t_arr.size), cuts)
        run = max(pieces, key=len)
        if run.size < opts.min_samples:
            n_short += 1
            continue
        v_arr = np.array(v_l)[run]
        a_arr = np.array(a_l)[run]
        if np.any(np.isnan(a_arr)):
            diff = np.empty_like(v_arr)
            diff[1:] = np.diff(v_arr) / dt
            diff[0] = diff[1] if v_arr.size > 1 else 0.0
            a_arr = np.where(np.isnan(a_arr), diff, a_arr)
        try:
            track = Track(
                int(oid),
                np.rint(t_arr[run] / dt) * dt,
                np.array(x_l)[run],
                np.array(y_l)[run],
                v_arr,
                a_arr,
                np.array(lane_l)[run],
                length,
                width,
            )
        except ValueError as exc:  # e.g. an infinite acceleration or speed in the file
            raise DataFormatError(f"{path}: obstacle {oid}: {exc}") from None
        tracks.append(track)
    notes.append(
        "road frame: x along the principal axis of the lanelet centre lines (exact for a straight road), "
        "y = lane centre + signed offset from the lanelet centre line"
    )
    notes.append(
        f"lanes counted from the left edge via lanelet adjacency; {n_lanes} lanes, width {lane_width:.2f} m"
    )
    if n_against_veh:
        notes.append(f"dropped {n_against_veh} vehicle(s) driving against the road axis")
    if n_nearest:
        notes.append(f"{n_nearest} state(s) outside every lanelet took the nearest lanelet")
    if n_dropped_states:
        notes.append(f"dropped {n_dropped_states} state(s) farther than a lane width from every lanelet")
    if n_short:
        notes.append(f"dropped {n_short} vehicle(s) with fewer than {opts.min_samples} usable states")
    provenance = {
        "format": "CommonRoad XML",
        "scenario_id": str(scenario.scenario_id),
        "time_step_s": repr(dt),
        "author": str(getattr(scenario, "author", "") or ""),
        "source": str(getattr(scenario, "source", "") or ""),
    }
    tracks.sort(key=lambda tr: tr.vehicle_id)
    try:
        return TrackSet(road, tuple(tracks), dt, str(path), provenance, tuple(notes))
    except ValueError as exc:
        raise DataFormatError(f"{path}: {exc}") from None


def _max_speed(net, ll) -> float | None:
    """Speed limit (m/s) of a ``MAX_SPEED`` traffic sign referenced by lanelet ``ll``, if any."""
    ids = getattr(ll, "traffic_signs", None) or ()
    best = None
    for sid in ids:
        try:
            sign = net.find_traffic_sign_by_id(sid)
        except Exception:  # an unknown reference is the reader's business, not ours
            sign = None
        for el in getattr(sign, "traffic_sign_elements", None) or ():
            name = str(getattr(getattr(el, "traffic_sign_element_id", None), "name", ""))
            values = getattr(el, "additional_values", None) or ()
            if name == "MAX_SPEED" and values:
                try:
                    v = float(values[0])  # CommonRoad states speeds in m/s
                except (TypeError, ValueError):
                    continue
                if math.isfinite(v) and v > 0:
                    best = v if best is None else min(best, v)
    return best


def _map_features(lanelets, lane_of_lanelet, n_lanes, axis, origin, opts, notes) -> dict:
    """``lane_starts``, ``lane_ends``, ``lane_speed_limits``, ``exits`` of the network (module docstring)."""
    from vehicle_models.scene import Exit

    ext = {}
    for lid in lane_of_lanelet:
        proj = lanelets[lid].centre @ axis - origin
        ext[lid] = (float(proj.min()), float(proj.max()))
    lo_all = min(a for a, _ in ext.values())
    hi_all = max(b for _, b in ext.values())
    tol = opts.feature_tolerance
    starts = [-math.inf] * n_lanes
    ends = [math.inf] * n_lanes
    limits: list[float | None] = [None] * n_lanes
    exits = []
    for lane in range(n_lanes):
        members = [lid for lid, ln in lane_of_lanelet.items() if ln == lane]
        joined = [lid for lid in members if lanelets[lid].left is not None or lanelets[lid].right is not None]
        speeds = [lanelets[lid].max_speed for lid in members if lanelets[lid].max_speed is not None]
        if speeds:
            limits[lane] = min(speeds)
        if not joined:
            continue
        j0 = min(ext[lid][0] for lid in joined)
        j1 = max(ext[lid][1] for lid in joined)
        if j0 > lo_all + tol:
            starts[lane] = j0
        if j1 < hi_all - tol:
            ends[lane] = j1
            ramp = [lid for lid in members if lid not in joined and ext[lid][0] >= j1 - tol]
            if ramp:
                exits.append(Exit(f"lanelet {min(ramp)}", j1, (lane,)))
    out: dict = {}
    if any(math.isfinite(v) for v in starts):
        out["lane_starts"] = tuple(starts)
    if any(math.isfinite(v) for v in ends):
        out["lane_ends"] = tuple(ends)
    if any(v is not None for v in limits):
        out["lane_speed_limits"] = tuple(opts.speed_limit if v is None else v for v in limits)
    if exits:
        out["exits"] = tuple(exits)
    if out:
        parts = []
        for lane in range(n_lanes):
            label = n_lanes - lane
            if math.isfinite(starts[lane]):
                parts.append(f"lane {label} joins at x = {starts[lane]:.1f} m")
            if math.isfinite(ends[lane]):
                parts.append(f"lane {label} ends at x = {ends[lane]:.1f} m")
        parts += [f"exit {e.name} at x = {e.position:.1f} m from lane {n_lanes - e.lanes[0]}" for e in exits]
        notes.append("map features from lanelet adjacency/successors: " + "; ".join(parts))
    return out
