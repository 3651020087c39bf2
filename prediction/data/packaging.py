"""Per-ego-vehicle sample files: one self-contained JSON file per vehicle of a track set.

``levelk-acc package DATA... --out DIR`` writes ``DIR/<data set>/vehicle_<id>.json`` for every track and
``DIR/index.json`` listing them. JSON keeps every float exactly (shortest round-trip representation)
and is safe to read; :func:`read_ego_sample` gives back exactly what was written (tested).

Schema ``levelk-acc-ego-sample``, version 1 (SI units; NaN written as ``null``)::

    schema            "levelk-acc-ego-sample"
    schema_version    1
    source            where the data came from (file path)
    provenance        {key: text} of the track set
    notes             [text]: assumptions filled in by the loader
    road              {n_lanes, lane_width (m), speed_limit (m/s), numbering, length (m, null = ∞)},
                      plus "lanes" and "exits" as in a scene file (prediction.data.scene_io) when the road
                      has map features (lanes that start or end, per-lane limits, exits)
    dt                sample step, s
    window            {length_m: 45.72, width_m: 9.144}: the 150 ft × 30 ft neighbourhood, centred
    feature_names     names of the columns of "features"
    feature_config    {dt, window_s, polyorder, min_history_s} of the causal filter
    ego               {vehicle_id, length (m), width (m)}
    t, x, y, v, a     per-sample ego time (s), front bumper (m), lateral centre (m), speed (m/s),
                      acceleration (m/s²): arrays of length T
    lane              per-sample internal lane (0 = rightmost)
    features          T rows of causal motion features (null where the history is too short)
    neighbours        T lists (an empty list when nobody is in the window) of
                      {id, x, y, v, a, lane, length, width}: every other vehicle whose front bumper is
                      within ±22.86 m of the ego's and whose centre is within ±4.572 m laterally
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from prediction.data.features import (
    FEATURE_NAMES,
    NEIGHBOURHOOD_LENGTH,
    NEIGHBOURHOOD_WIDTH,
    FeatureConfig,
    track_features,
)
from prediction.data.tracks import Track, TrackSet
from prediction.guards import DataFormatError, check_file_size, inside
from vehicle_models.scene import LaneNumbering, Road

__all__ = ["SCHEMA", "SCHEMA_VERSION", "EgoSample", "package_trackset", "read_ego_sample"]

SCHEMA = "levelk-acc-ego-sample"
SCHEMA_VERSION = 1
NEIGHBOUR_FIELDS = ("id", "x", "y", "v", "a", "lane", "length", "width")
MAX_SAMPLE_BYTES = 256 * 1024**2


@dataclass(frozen=True, eq=False)
class EgoSample:
    """One ego vehicle's packaged samples (see the module schema)."""

    source: str
    provenance: dict[str, str]
    notes: tuple[str, ...]
    road: Road
    dt: float
    features_config: FeatureConfig
    track: Track
    features: np.ndarray  # (T, F), NaN where unavailable
    neighbours: tuple[tuple[dict[str, float | int], ...], ...]  # T tuples

    def equals(self, other: EgoSample) -> bool:
        return (
            self.source == other.source
            and self.provenance == other.provenance
            and self.notes == other.notes
            and self.road == other.road
            and self.dt == other.dt
            and self.features_config == other.features_config
            and self.track.equals(other.track)
            and np.array_equal(self.features, other.features, equal_nan=True)
            and self.neighbours == other.neighbours
        )


def _road_dict(road: Road) -> dict[str, Any]:
    out = {
        "n_lanes": road.n_lanes,
        "lane_width": road.lane_width,
        "speed_limit": road.speed_limit,
        "numbering": road.numbering.value,
        "length": None if math.isinf(road.length) else road.length,
    }
    if road.has_features:  # map features, in the scene-file form
        from prediction.data.scene_io import road_to_mapping

        features = road_to_mapping(road)
        out.update({k: features[k] for k in ("lanes", "exits") if k in features})
    return out


def _floats(arr: np.ndarray) -> list:
    return [None if not math.isfinite(v) else float(v) for v in np.asarray(arr, dtype=float).tolist()]


def ego_samples(ts: TrackSet, cfg: FeatureConfig | None = None) -> list[EgoSample]:
    """Every vehicle's :class:`EgoSample` of a track set (neighbours by a vectorised window test)."""
    cfg = cfg or FeatureConfig()
    half_len, half_w = 0.5 * NEIGHBOURHOOD_LENGTH, 0.5 * NEIGHBOURHOOD_WIDTH
    frames: dict[int, list[tuple[int, int]]] = ts._frames  # frame → [(track, sample)]
    per_track: list[list[tuple[dict, ...]]] = [[() for _ in range(len(tr))] for tr in ts.tracks]
    for _f, members in frames.items():
        ti = np.array([m[0] for m in members])
        si = np.array([m[1] for m in members])
        xs = np.array([ts.tracks[a].x[b] for a, b in members])
        ys = np.array([ts.tracks[a].y[b] for a, b in members])
        near = (np.abs(xs[:, None] - xs[None, :]) <= half_len) & (np.abs(ys[:, None] - ys[None, :]) <= half_w)
        np.fill_diagonal(near, False)
        for i in range(len(members)):
            nb = []
            for j in np.flatnonzero(near[i]):
                tr = ts.tracks[ti[j]]
                k = si[j]
                nb.append(
                    {
                        "id": tr.vehicle_id,
                        "x": float(tr.x[k]),
                        "y": float(tr.y[k]),
                        "v": float(tr.v[k]),
                        "a": float(tr.a[k]),
                        "lane": int(tr.lane[k]),
                        "length": tr.length,
                        "width": tr.width,
                    }
                )
            nb.sort(key=lambda d: d["id"])
            per_track[ti[i]][si[i]] = tuple(nb)
    out = []
    for tr, nbs in zip(ts.tracks, per_track, strict=True):
        feats = _features_on_samples(tr, ts.road, cfg)
        out.append(
            EgoSample(ts.source, dict(ts.provenance), ts.notes, ts.road, ts.dt, cfg, tr, feats, tuple(nbs))
        )
    return out


def _features_on_samples(tr: Track, road: Road, cfg: FeatureConfig) -> np.ndarray:
    t, feats, valid = track_features(tr, road, cfg)
    out = np.full((len(tr), len(FEATURE_NAMES)), np.nan)
    if t.size == len(tr):
        out[valid] = feats[valid]
    else:  # resampled grid: take the grid row at or before each sample
        idx = np.searchsorted(t, tr.t + 1e-9, side="right") - 1
        ok = (idx >= 0) & valid[np.clip(idx, 0, None)]
        out[ok] = feats[idx[ok]]
    return out


def to_json(sample: EgoSample) -> dict[str, Any]:
    tr = sample.track
    return {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "source": sample.source,
        "provenance": sample.provenance,
        "notes": list(sample.notes),
        "road": _road_dict(sample.road),
        "dt": sample.dt,
        "window": {"length_m": NEIGHBOURHOOD_LENGTH, "width_m": NEIGHBOURHOOD_WIDTH},
        "feature_names": list(FEATURE_NAMES),
        "feature_config": {
            "dt": sample.features_config.dt,
            "window_s": sample.features_config.window_s,
            "polyorder": sample.features_config.polyorder,
            "min_history_s": sample.features_config.min_history_s,
        },
        "ego": {"vehicle_id": tr.vehicle_id, "length": tr.length, "width": tr.width},
        "t": tr.t.tolist(),
        "x": tr.x.tolist(),
        "y": tr.y.tolist(),
        "v": tr.v.tolist(),
        "a": tr.a.tolist(),
        "lane": tr.lane.tolist(),
        "features": [_floats(row) if np.any(np.isfinite(row)) else None for row in sample.features],
        "neighbours": [[dict(n) for n in nb] for nb in sample.neighbours],
    }


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._") or "data"


def set_folder_name(ts: TrackSet) -> str:
    """Folder of a track set's files: ``<parent folder>_<file stem>[_<location>]``, made safe."""
    src = Path(ts.source.split("#", 1)[0])
    name = f"{src.parent.name}_{src.stem}" if src.parent.name else src.stem
    loc = ts.provenance.get("location")
    return _safe_name(name + (f"_{loc}" if loc else ""))


def package_trackset(
    ts: TrackSet, out_dir: str | Path, cfg: FeatureConfig | None = None, folder_name: str | None = None
) -> list[Path]:
    """Write one sample file per vehicle of ``ts`` under ``out_dir/<folder_name>/`` (default:
    :func:`set_folder_name`)."""
    sub = _safe_name(folder_name or set_folder_name(ts))
    folder = inside(out_dir, sub)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for sample in ego_samples(ts, cfg):
        p = inside(folder, f"vehicle_{sample.track.vehicle_id}.json")
        p.write_text(json.dumps(to_json(sample), allow_nan=False, separators=(",", ":")), encoding="utf-8")
        paths.append(p)
    return paths


def _need(doc: dict, key: str, path: Path) -> Any:
    if key not in doc:
        raise DataFormatError(f"{path}: missing key {key!r}")
    return doc[key]


def read_ego_sample(path: str | Path) -> EgoSample:
    """Read a sample file written by :func:`package_trackset` (exactly what was written)."""
    path = Path(path)
    check_file_size(path, None, default=MAX_SAMPLE_BYTES)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:  # Recursion: nested too deep
        raise DataFormatError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise DataFormatError(f"{path}: not a {SCHEMA} file")
    if doc.get("schema_version") != SCHEMA_VERSION:
        raise DataFormatError(
            f"{path}: schema version {doc.get('schema_version')!r}, this reader reads {SCHEMA_VERSION}"
        )
    if list(_need(doc, "feature_names", path)) != list(FEATURE_NAMES):
        raise DataFormatError(f"{path}: feature names differ from this version's {list(FEATURE_NAMES)}")
    r = _need(doc, "road", path)
    try:
        road = Road(
            n_lanes=int(r["n_lanes"]),
            lane_width=float(r["lane_width"]),
            speed_limit=float(r["speed_limit"]),
            numbering=LaneNumbering(r["numbering"]),
            length=math.inf if r["length"] is None else float(r["length"]),
        )
        if "lanes" in r or "exits" in r:  # map features
            from prediction.data.scene_io import road_from_mapping

            road = road_from_mapping({k: v for k, v in r.items() if v is not None}, str(path))
        fc = doc["feature_config"]
        cfg = FeatureConfig(
            float(fc["dt"]), float(fc["window_s"]), int(fc["polyorder"]), float(fc["min_history_s"])
        )
        ego = doc["ego"]
        track = Track(
            int(ego["vehicle_id"]),
            doc["t"],
            doc["x"],
            doc["y"],
            doc["v"],
            doc["a"],
            doc["lane"],
            float(ego["length"]),
            float(ego["width"]),
        )
        n = len(track)
        rows = doc["features"]
        if len(rows) != n or len(doc["neighbours"]) != n:
            raise DataFormatError(f"{path}: features/neighbours must have one entry per sample ({n})")
        feats = np.array(
            [
                [np.nan] * len(FEATURE_NAMES) if row is None else [np.nan if v is None else v for v in row]
                for row in rows
            ],
            dtype=float,
        ).reshape(n, len(FEATURE_NAMES))
        neighbours = []
        for k, nb in enumerate(doc["neighbours"]):
            if not isinstance(nb, list):
                raise DataFormatError(f"{path}: neighbours[{k}] is not a list")
            items = []
            for d in nb:
                if set(d) != set(NEIGHBOUR_FIELDS):
                    raise DataFormatError(
                        f"{path}: neighbours[{k}] entry has keys {sorted(d)}, want {list(NEIGHBOUR_FIELDS)}"
                    )
                items.append({f: d[f] for f in NEIGHBOUR_FIELDS})
            neighbours.append(tuple(items))
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, DataFormatError):
            raise
        raise DataFormatError(f"{path}: malformed sample file: {type(exc).__name__}: {exc}") from None
    return EgoSample(
        str(doc["source"]),
        {str(k): str(v) for k, v in doc["provenance"].items()},
        tuple(doc["notes"]),
        road,
        float(doc["dt"]),
        cfg,
        track,
        feats,
        tuple(neighbours),
    )


def package(
    tracksets: Sequence[TrackSet], out_dir: str | Path, cfg: FeatureConfig | None = None
) -> dict[str, Any]:
    """Package every track set and write ``out_dir/index.json``; returns the index."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    index = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "sets": []}
    used: set[str] = set()
    for ts in tracksets:
        name, k = set_folder_name(ts), 1
        while name in used:  # two sources with the same name: number them
            k += 1
            name = f"{set_folder_name(ts)}_{k}"
        used.add(name)
        paths = package_trackset(ts, out, cfg, folder_name=name)
        index["sets"].append(
            {
                "source": ts.source,
                "n_vehicles": len(paths),
                "files": [str(p.relative_to(out.resolve())) for p in paths],
                "notes": list(ts.notes),
            }
        )
    inside(out, "index.json").write_text(json.dumps(index, indent=1), encoding="utf-8")
    return index
