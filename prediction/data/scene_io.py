"""Scene files (JSON) for ``levelk-acc predict``, and the prediction as JSON.

Format (SI units: m, s, m/s, m/s²; documented with a worked example in docs/levelk.md)::

    {
      "format": "levelk-acc/scene",          optional; if present must be exactly this
      "version": 1,                          optional; if present must be 1
      "time": 0.0,                           s, optional (default 0)
      "road": {"n_lanes": 2, "lane_width": 3.7, "speed_limit": 25.0,
               "numbering": "internal", "length": 5000.0,   all but n_lanes optional
               "lanes": [{"lane": 0, "start": 100.0, "end": 400.0, "speed_limit": 20.0}],
               "exits": [{"name": "airport", "position": 900.0, "lanes": [0]}]},
      "ego_id": 0,                           optional (null or absent: no ego, e.g. recorded data)
      "targets": [1, 2],                     optional: vehicle ids to predict
      "vehicles": [
        {"id": 0, "x": 0.0, "lane": 0, "v": 22.0,
         "y": 1.85, "a": 0.0, "length": 16.5, "width": 2.55, "vy": 0.0}
      ]
    }

Per vehicle ``id``, ``x`` (front bumper, m) and ``v`` (m/s) are required, and ``lane`` or ``y`` (at
least one): ``lane`` is a label in the road's ``numbering`` (``internal``: 0 = rightmost; ``left_is_one``:
NGSIM's 1 = leftmost; ``right_is_one``), ``y`` the lateral centre from the right road edge (m). With only
``lane``, ``y`` is the lane centre; with only ``y``, the lane is the one containing it; with both, ``y``
must lie within that lane (±½ lane width of its centre, plus ½ width of slack for noisy data).
``a``, ``length`` (4.5 m), ``width`` (1.8 m) and ``vy`` (0) are optional; ``exit`` (the name of one
of the road's exits) says where a vehicle is bound, when that is known (:attr:`SceneFile.destinations`).

Road features (:class:`~vehicle_models.scene.Road`), both optional: ``lanes`` lists the lanes that
start (``start``: where the lane joins the road, m), end (``end``, m) or have their own
``speed_limit`` (m/s), each lane given once by its label in the road's ``numbering``; ``exits`` lists
exits and fork branches (``name``, ``position`` in m, ``lanes``: labels of the lanes that lead to it).

Validation is strict: unknown keys, wrong types, NaN/Infinity, negative speeds or sizes, duplicate ids,
lanes the road does not have are errors (:class:`SceneFileError`, a ``ValueError``) naming the file and
the field (``scene.json: vehicles[2].v: must be ≥ 0 m/s, got -1``). Files over
:data:`MAX_SCENE_BYTES` or with more than :data:`MAX_VEHICLES` vehicles are refused before parsing the
vehicles (bounded memory and time). Overlapping vehicles are accepted (recorded data has them); the
predictor's result for them is defined (see :mod:`prediction.levelk`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vehicle_models.roles import ScenePrediction
from vehicle_models.scene import Exit, LaneNumbering, Road, Scene, VehicleState

__all__ = [
    "FORMAT",
    "MAX_SCENE_BYTES",
    "MAX_VEHICLES",
    "SceneFile",
    "SceneFileError",
    "load_scene",
    "prediction_to_mapping",
    "road_from_mapping",
    "road_to_mapping",
    "save_scene",
    "scene_from_mapping",
    "scene_to_mapping",
]

FORMAT = "levelk-acc/scene"
VERSION = 1
MAX_SCENE_BYTES = 4 * 1024 * 1024  # a scene of 1000 vehicles is ≈ 150 kB
MAX_VEHICLES = 1000

_TOP_KEYS = {"format", "version", "time", "road", "ego_id", "targets", "vehicles"}
_ROAD_KEYS = {"n_lanes", "lane_width", "speed_limit", "numbering", "length", "lanes", "exits"}
_LANE_KEYS = {"lane", "start", "end", "speed_limit"}
_EXIT_KEYS = {"name", "position", "lanes"}
_VEHICLE_KEYS = {"id", "x", "y", "lane", "v", "a", "length", "width", "vy", "exit"}


class SceneFileError(ValueError):
    """A scene file or mapping is invalid; the message names the source and the field."""


@dataclass(frozen=True)
class SceneFile:
    """A loaded scene, the targets the file asks for (``None``: the predictor's default) and the exits
    vehicles are known to be bound for (id → exit name; pass to ``LevelKPredictor.predict``)."""

    scene: Scene
    targets: tuple[int, ...] | None
    destinations: Mapping[int, str] = field(default_factory=dict)


def _fail(source: str, where: str, what: str) -> SceneFileError:
    return SceneFileError(f"{source}: {where}: {what}")


def _number(value: Any, source: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(source, where, f"must be a number, got {value!r}")
    if not math.isfinite(float(value)):
        raise _fail(source, where, f"must be finite, got {value!r}")
    return float(value)


def _integer(value: Any, source: str, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer() and math.isfinite(value):
            return int(value)
        raise _fail(source, where, f"must be an integer, got {value!r}")
    return int(value)


def _unknown(data: Mapping, allowed: set[str], source: str, where: str) -> None:
    extra = sorted(set(data) - allowed)
    if extra:
        raise _fail(
            source,
            where,
            f"unknown key(s) {', '.join(map(repr, extra))}; known: {', '.join(sorted(allowed))}",
        )


def scene_from_mapping(data: Any, source: str = "scene") -> SceneFile:
    """Validate a parsed scene document (see the module docstring) and build the :class:`Scene`."""
    if not isinstance(data, Mapping):
        raise _fail(source, "top level", f"must be an object, got {type(data).__name__}")
    _unknown(data, _TOP_KEYS, source, "top level")
    if "format" in data and data["format"] != FORMAT:
        raise _fail(source, "format", f"must be {FORMAT!r}, got {data['format']!r}")
    if "version" in data and data["version"] != VERSION:
        raise _fail(source, "version", f"must be {VERSION}, got {data['version']!r}")
    time = _number(data.get("time", 0.0), source, "time")
    road = road_from_mapping(data.get("road"), source)
    vehicles_data = data.get("vehicles")
    if not isinstance(vehicles_data, list):
        raise _fail(source, "vehicles", "is required and must be an array")
    if len(vehicles_data) > MAX_VEHICLES:
        raise _fail(source, "vehicles", f"has {len(vehicles_data)} entries; at most {MAX_VEHICLES} allowed")
    vehicles: list[VehicleState] = []
    seen: set[int] = set()
    destinations: dict[int, str] = {}
    exit_names = {ex.name for ex in road.exits}
    for i, vd in enumerate(vehicles_data):
        vehicles.append(_vehicle(vd, road, source, f"vehicles[{i}]", seen))
        if isinstance(vd, Mapping) and vd.get("exit") is not None:
            name = vd["exit"]
            if not isinstance(name, str) or name not in exit_names:
                have = ", ".join(sorted(exit_names)) or "none"
                raise _fail(
                    source, f"vehicles[{i}].exit", f"must name one of the road's exits ({have}), got {name!r}"
                )
            destinations[vehicles[-1].id] = name
    ego_id = data.get("ego_id")
    if ego_id is not None:
        ego_id = _integer(ego_id, source, "ego_id")
        if ego_id not in seen:
            raise _fail(source, "ego_id", f"vehicle {ego_id} is not among the vehicles")
    targets = data.get("targets")
    if targets is not None:
        if not isinstance(targets, list):
            raise _fail(source, "targets", "must be an array of vehicle ids")
        targets = tuple(_integer(t, source, f"targets[{j}]") for j, t in enumerate(targets))
        for j, t in enumerate(targets):
            if t not in seen:
                raise _fail(source, f"targets[{j}]", f"vehicle {t} is not among the vehicles")
    try:
        scene = Scene(time=time, road=road, vehicles=tuple(vehicles), ego_id=ego_id)
    except ValueError as exc:
        raise _fail(source, "scene", str(exc)) from None
    return SceneFile(scene=scene, targets=targets, destinations=destinations)


def road_from_mapping(road_data: Any, source: str = "road", where: str = "road") -> Road:
    """Validate a road object (see the module docstring) and build the :class:`Road`."""
    if not isinstance(road_data, Mapping):
        raise _fail(source, where, "is required and must be an object")
    _unknown(road_data, _ROAD_KEYS, source, where)
    if "n_lanes" not in road_data:
        raise _fail(source, f"{where}.n_lanes", "is required")
    road_kwargs: dict[str, Any] = {"n_lanes": _integer(road_data["n_lanes"], source, f"{where}.n_lanes")}
    for key in ("lane_width", "speed_limit"):
        if key in road_data:
            road_kwargs[key] = _number(road_data[key], source, f"{where}.{key}")
    if road_data.get("length") is not None:
        road_kwargs["length"] = _number(road_data["length"], source, f"{where}.length")
    if "numbering" in road_data:
        try:
            road_kwargs["numbering"] = LaneNumbering(road_data["numbering"])
        except ValueError:
            choices = ", ".join(m.value for m in LaneNumbering)
            raise _fail(
                source, f"{where}.numbering", f"must be one of {choices}, got {road_data['numbering']!r}"
            ) from None
    try:
        plain = Road(**road_kwargs)
    except ValueError as exc:
        raise _fail(source, where, str(exc)) from None
    lanes_data = road_data.get("lanes") or []
    exits_data = road_data.get("exits") or []
    if not isinstance(lanes_data, list):
        raise _fail(source, f"{where}.lanes", "must be an array of lane objects")
    if not isinstance(exits_data, list):
        raise _fail(source, f"{where}.exits", "must be an array of exit objects")
    n = plain.n_lanes
    starts, ends, limits = [-math.inf] * n, [math.inf] * n, [plain.speed_limit] * n
    any_start = any_end = any_limit = False
    done: set[int] = set()
    for k, ld in enumerate(lanes_data):
        at = f"{where}.lanes[{k}]"
        if not isinstance(ld, Mapping):
            raise _fail(source, at, f"must be an object, got {type(ld).__name__}")
        _unknown(ld, _LANE_KEYS, source, at)
        if "lane" not in ld:
            raise _fail(source, f"{at}.lane", "is required")
        lane = _lane_label(plain, _integer(ld["lane"], source, f"{at}.lane"), source, f"{at}.lane")
        if lane in done:
            raise _fail(source, f"{at}.lane", f"lane {ld['lane']} is listed twice")
        done.add(lane)
        if ld.get("start") is not None:
            starts[lane] = _number(ld["start"], source, f"{at}.start")
            any_start = True
        if ld.get("end") is not None:
            ends[lane] = _number(ld["end"], source, f"{at}.end")
            any_end = True
        if ld.get("speed_limit") is not None:
            limits[lane] = _number(ld["speed_limit"], source, f"{at}.speed_limit")
            any_limit = True
    exits = []
    for k, ed in enumerate(exits_data):
        at = f"{where}.exits[{k}]"
        if not isinstance(ed, Mapping):
            raise _fail(source, at, f"must be an object, got {type(ed).__name__}")
        _unknown(ed, _EXIT_KEYS, source, at)
        for key in ("name", "position", "lanes"):
            if key not in ed:
                raise _fail(source, f"{at}.{key}", "is required")
        if not isinstance(ed["lanes"], list):
            raise _fail(source, f"{at}.lanes", "must be an array of lane labels")
        lanes = [
            _lane_label(plain, _integer(lab, source, f"{at}.lanes[{j}]"), source, f"{at}.lanes[{j}]")
            for j, lab in enumerate(ed["lanes"])
        ]
        try:
            exits.append(Exit(ed["name"], _number(ed["position"], source, f"{at}.position"), tuple(lanes)))
        except ValueError as exc:
            raise _fail(source, at, str(exc)) from None
    try:
        return Road(
            **road_kwargs,
            lane_starts=tuple(starts) if any_start else (),
            lane_ends=tuple(ends) if any_end else (),
            lane_speed_limits=tuple(limits) if any_limit else (),
            exits=tuple(exits),
        )
    except ValueError as exc:
        raise _fail(source, where, str(exc)) from None


def _lane_label(road: Road, label: int, source: str, where: str) -> int:
    try:
        return road.lane_from_label(label)
    except ValueError as exc:
        raise _fail(source, where, str(exc)) from None


def road_to_mapping(road: Road) -> dict[str, Any]:
    """The road object of a scene document (lanes and exits by their labels; JSON-safe: no infinity)."""
    out: dict[str, Any] = {
        "n_lanes": road.n_lanes,
        "lane_width": road.lane_width,
        "speed_limit": road.speed_limit,
        "numbering": road.numbering.value,
        **({} if math.isinf(road.length) else {"length": road.length}),
    }
    lanes = []
    for lane in range(road.n_lanes):
        entry: dict[str, Any] = {}
        if math.isfinite(road.lane_start(lane)):
            entry["start"] = road.lane_start(lane)
        if math.isfinite(road.lane_end(lane)):
            entry["end"] = road.lane_end(lane)
        if road.lane_speed_limits:
            entry["speed_limit"] = road.lane_speed_limits[lane]
        if entry:
            lanes.append({"lane": road.label_of_lane(lane), **entry})
    if lanes:
        out["lanes"] = lanes
    if road.exits:
        out["exits"] = [
            {
                "name": ex.name,
                "position": ex.position,
                "lanes": [road.label_of_lane(lane) for lane in ex.lanes],
            }
            for ex in road.exits
        ]
    return out


def _vehicle(vd: Any, road: Road, source: str, where: str, seen: set[int]) -> VehicleState:
    if not isinstance(vd, Mapping):
        raise _fail(source, where, f"must be an object, got {type(vd).__name__}")
    _unknown(vd, _VEHICLE_KEYS, source, where)
    for key in ("id", "x", "v"):
        if key not in vd:
            raise _fail(source, f"{where}.{key}", "is required")
    if "lane" not in vd and "y" not in vd:
        raise _fail(source, where, "needs 'lane' or 'y' (or both)")
    vid = _integer(vd["id"], source, f"{where}.id")
    if vid in seen:
        raise _fail(source, f"{where}.id", f"duplicate vehicle id {vid}")
    seen.add(vid)
    kw: dict[str, Any] = {"id": vid}
    for key in ("x", "v", "a", "length", "width", "vy"):
        if key in vd:
            kw[key] = _number(vd[key], source, f"{where}.{key}")
    if kw["v"] < 0:
        raise _fail(source, f"{where}.v", f"must be ≥ 0 m/s, got {kw['v']}")
    for key in ("length", "width"):
        if key in kw and kw[key] <= 0:
            raise _fail(source, f"{where}.{key}", f"must be positive, got {kw[key]}")
    if "lane" in vd:
        label = _integer(vd["lane"], source, f"{where}.lane")
        try:
            lane = road.lane_from_label(label)
        except ValueError as exc:
            raise _fail(source, f"{where}.lane", str(exc)) from None
    if "y" in vd:
        y = _number(vd["y"], source, f"{where}.y")
        if "lane" not in vd:
            lane = int(road.lane_of(y))
            if not road.has_lane(lane):
                raise _fail(source, f"{where}.y", f"{y} m is off the {road.n_lanes}-lane road")
        else:
            width = kw.get("width", 1.8)
            slack = 0.5 * road.lane_width + 0.5 * width
            if abs(y - float(road.lane_center(lane))) > slack:
                raise _fail(
                    source,
                    f"{where}.y",
                    f"{y} m is not in lane {label} (centre {float(road.lane_center(lane)):.2f} m)",
                )
    else:
        y = float(road.lane_center(lane))
    kw["y"] = y
    kw["lane"] = lane
    try:
        return VehicleState(**kw)
    except ValueError as exc:
        raise _fail(source, where, str(exc)) from None


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed (numbers must be finite)")


def load_scene(path: str | Path, max_bytes: int = MAX_SCENE_BYTES) -> SceneFile:
    """Read and validate a scene file; errors name the file and the field."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise SceneFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if size > max_bytes:
        raise SceneFileError(f"{path}: {size} bytes is larger than the {max_bytes}-byte limit")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SceneFileError(f"{path}: not UTF-8 text: {exc}") from None
    except OSError as exc:
        raise SceneFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except (ValueError, RecursionError) as exc:  # RecursionError: arrays nested thousands deep
        raise SceneFileError(f"{path}: not valid JSON: {exc}") from None
    try:
        with np.errstate(all="ignore"):  # absurd numbers are errors below, not warnings
            return scene_from_mapping(data, str(path))
    except SceneFileError:
        raise
    except (TypeError, OverflowError, ArithmeticError, KeyError, IndexError, ValueError) as exc:
        raise SceneFileError(f"{path}: not a valid scene: {type(exc).__name__}: {exc}") from None


def scene_to_mapping(
    scene: Scene, targets: Sequence[int] | None = None, destinations: Mapping[int, str] | None = None
) -> dict[str, Any]:
    """The scene document of ``scene`` (internal lane numbering written as the road's labels)."""
    road = scene.road
    destinations = destinations or {}
    doc: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "time": scene.time,
        "road": road_to_mapping(road),
        "ego_id": scene.ego_id,
        "vehicles": [
            {
                "id": v.id,
                "x": v.x,
                "y": v.y,
                "lane": road.label_of_lane(v.lane),
                "v": v.v,
                "a": v.a,
                "length": v.length,
                "width": v.width,
                "vy": v.vy,
                **({"exit": destinations[v.id]} if v.id in destinations else {}),
            }
            for v in scene.vehicles
        ],
    }
    if targets is not None:
        doc["targets"] = [int(t) for t in targets]
    return doc


def save_scene(
    path: str | Path,
    scene: Scene,
    targets: Sequence[int] | None = None,
    destinations: Mapping[int, str] | None = None,
) -> None:
    """Write ``scene`` as a scene file."""
    doc = scene_to_mapping(scene, targets, destinations)
    Path(path).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")


def _round(values: np.ndarray, digits: int) -> list[float]:
    return [round(float(v), digits) for v in values]


def prediction_to_mapping(
    prediction: ScenePrediction, *, every: int = 10, trajectories: bool = True, digits: int = 4
) -> dict[str, Any]:
    """A JSON-friendly view of a prediction.

    Trajectories are subsampled to every ``every``-th point (the last point always kept); with
    ``trajectories=False`` only the lane-entry times are given. Probabilities and values are rounded
    to ``digits`` decimals.
    """
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"every must be a positive integer, got {every!r}")
    targets = []
    for vid, tp in prediction.targets.items():
        hyps = []
        for h in tp.hypotheses:
            entry: dict[str, Any] = {
                "maneuver": h.maneuver,
                "probability": round(h.probability, digits),
                "enters_ego_lane_at": None
                if h.enters_ego_lane_at is None
                else round(h.enters_ego_lane_at, 3),
                "leaves_ego_lane_at": None
                if h.leaves_ego_lane_at is None
                else round(h.leaves_ego_lane_at, 3),
            }
            if trajectories:
                tr = h.trajectory
                idx = np.unique(np.append(np.arange(0, len(tr), every), len(tr) - 1))
                entry["trajectory"] = {
                    "t": _round(tr.t[idx], 3),
                    "x": _round(tr.x[idx], 2),
                    "y": _round(tr.y[idx], 2),
                    "v": _round(tr.v[idx], 2),
                    "lane": [int(v) for v in tr.lane[idx]],
                }
            hyps.append(entry)
        targets.append(
            {
                "id": int(vid),
                "most_likely": tp.most_likely,
                "maneuver_probabilities": {k: round(p, digits) for k, p in tp.maneuver_probabilities.items()},
                "belief": {str(k): round(p, digits) for k, p in tp.belief.items()},
                "sequence": list(tp.sequence),
                "hypotheses": hyps,
            }
        )
    return {"time": round(prediction.time, 6), "targets": targets}
