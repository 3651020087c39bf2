"""The default fusion model of ``mpc-levelk``: trained once from the project's own simulated traffic.

``mpc-levelk`` runs the whole product, SVM fusion included (../shared/DESIGN.md). With no
``--model``, :func:`default_model_path` returns a model file in the cache (``--cache-dir``, else
``$LEVELK_ACC_CACHE``, else ``~/.cache/levelk-acc``), training it the first time:

1. :func:`simulated_tracksets` drives :data:`TRAINING_SEEDS` seeded stretches of three-lane highway
   traffic (no truck in them: the model learns the drivers, not the truck) for
   :data:`TRAINING_DURATION` s each — IDM + MOBIL drivers and level-k drivers mixed as in the suite's
   random traffic — and logs every vehicle at 10 Hz into :class:`prediction.data.tracks.TrackSet` objects
   (the same type the NGSIM/CommonRoad loaders produce);
2. :func:`prediction.fusion.train_fusion_model` trains the SVM on them and fits its fusion with the
   level-k prior (:func:`prediction.fusion.default_levelk_factory`).

The evaluation seeds are not the training seeds (the training traffic uses its own seed stream), so
the model is not fitted on the traffic it is evaluated on. The file name carries a digest of the
recipe, the project version and the model file format; a changed recipe or format trains a new
model. A lock file keeps two processes from training the same model at once.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from scenarios.spec import EgoSpec, RandomTrafficSpec, RoadSpec, Scenario
from scenarios.traffic import build_traffic
from vehicle_models._version import __version__
from vehicle_models.scene import Road

__all__ = ["RECIPE", "cache_dir", "default_model_path", "simulated_tracksets"]

TRAINING_SEEDS = (101, 102, 103, 104)
TRAINING_DURATION = 180.0  # s per seed
SAMPLE_DT = 0.1  # s, logged like NGSIM
RECIPE = {
    "seeds": list(TRAINING_SEEDS),
    "duration_s": TRAINING_DURATION,
    "sample_dt_s": SAMPLE_DT,
    "n_vehicles": 26,
    "n_lanes": 3,
    "spread_m": 700.0,
    "speed_mean": 24.0,
    "speed_spread": 0.15,
    "level_mix": [0.5, 0.2, 0.15, 0.15],
    "stride_s": 1.0,
    "format": 1,
}


def cache_dir(path: str | Path | None = None) -> Path:
    """The model cache folder: ``path``, else ``$LEVELK_ACC_CACHE``, else ``~/.cache/levelk-acc``."""
    if path is not None:
        return Path(path)
    env = os.environ.get("LEVELK_ACC_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "levelk-acc"


def _training_scenario(seed: int) -> Scenario:
    r = RECIPE
    return Scenario(
        title=f"training traffic {seed}",
        description="simulated traffic for the default fusion model",
        distance=1.0,
        duration=float(r["duration_s"]),
        road=RoadSpec(n_lanes=int(r["n_lanes"]), speed_limit=27.8),
        ego=EgoSpec(lane=1, speed=float(r["speed_mean"]), set_speed=25.0),
        random_traffic=RandomTrafficSpec(
            n_vehicles=int(r["n_vehicles"]),
            ahead=float(r["spread_m"]),
            behind=0.0,
            min_spacing=30.0,
            speed_mean=float(r["speed_mean"]),
            speed_spread=float(r["speed_spread"]),
            level_mix=tuple(r["level_mix"]),
        ),
        seed=int(seed),
    )


def simulated_tracksets(
    seeds: tuple[int, ...] = TRAINING_SEEDS, duration: float = TRAINING_DURATION, dt: float = 0.05
) -> list:
    """Traffic-only simulations (no truck), each logged at :data:`SAMPLE_DT` into a ``TrackSet``."""
    from prediction.data.tracks import Track, TrackSet

    out = []
    every = int(round(SAMPLE_DT / dt))
    for seed in seeds:
        sc = _training_scenario(seed)
        # a separate seed stream from the evaluation's (which combines --seed with scenario seeds)
        traffic = build_traffic(sc, seed=10_000 + seed)
        road = Road(n_lanes=sc.road.n_lanes, lane_width=sc.road.lane_width, speed_limit=sc.road.speed_limit)
        n_steps = int(round(duration / dt))
        logs = {k: [] for k in ("x", "y", "v", "a", "lane")}
        times = []
        for k in range(n_steps + 1):
            if k % every == 0:
                times.append(round(k * dt, 6))
                logs["x"].append(traffic.x.copy())
                logs["y"].append(traffic.y.copy())
                logs["v"].append(traffic.v.copy())
                logs["a"].append(traffic.a.copy())
                logs["lane"].append(traffic.lane.copy())
            if k < n_steps:
                traffic.step(dt, None)
        arr = {k: np.array(v) for k, v in logs.items()}
        t = np.array(times)
        tracks = [
            Track(
                vehicle_id=int(vid),
                t=t,
                x=arr["x"][:, i],
                y=arr["y"][:, i],
                v=np.maximum(arr["v"][:, i], 0.0),
                a=arr["a"][:, i],
                lane=arr["lane"][:, i],
                length=float(traffic.length[i]),
                width=float(traffic.width[i]),
            )
            for i, vid in enumerate(traffic.ids)
        ]
        out.append(
            TrackSet(
                road=road,
                tracks=tuple(tracks),
                dt=SAMPLE_DT,
                source=f"simulation:seed={seed}",
                provenance={
                    "generator": "scenarios.default_model",
                    "recipe": json.dumps(RECIPE, sort_keys=True),
                },
                notes=("simulated traffic: IDM+MOBIL and level-k drivers, no truck",),
            )
        )
    return out


def _digest() -> str:
    """Digest of the recipe, the project version, the model file format and the level-k predictor's
    default configuration (the model is trained with its level-k prior and on traffic driven by
    level-k drivers: new level-k defaults train a new model, as a fresh install would; a new SVM
    layout too: a cached file of another format is never picked up)."""
    from prediction.levelk import LevelKConfig
    from prediction.model_io import FORMAT_VERSION
    from vehicle_models.config import dataclass_to_mapping

    h = hashlib.sha256(json.dumps(RECIPE, sort_keys=True).encode())
    h.update(__version__.encode())
    h.update(f"model-format-{FORMAT_VERSION}".encode())
    h.update(json.dumps(dataclass_to_mapping(LevelKConfig()), sort_keys=True, default=str).encode())
    return h.hexdigest()[:12]


def default_model_path(
    cache: str | Path | None = None,
    *,
    train: bool = True,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Path of the default fusion model, training and caching it first if it is not there.

    ``train=False`` returns the path whether or not the file exists. ``progress(message)`` is called
    at each stage of a training (the CLI prints them).
    """
    folder = cache_dir(cache)
    path = folder / f"fusion-sim-{_digest()}.model"
    if path.is_file() or not train:
        return path
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / (path.name + ".lock")
    import fcntl

    with lock.open("w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # another process may be training it: wait for it
        try:
            if path.is_file():
                return path
            from prediction.fusion import default_levelk_factory, train_fusion_model

            if progress:
                progress("simulating training traffic")
            tracksets = simulated_tracksets()
            if progress:
                progress(
                    f"training the fusion model on {sum(len(ts) for ts in tracksets)} simulated vehicles"
                )
            model = train_fusion_model(
                tracksets, levelk_factory=default_levelk_factory(), stride_s=float(RECIPE["stride_s"]), seed=0
            )
            tmp = path.with_name(path.name + ".tmp")
            model.save(tmp, sources=[ts.source for ts in tracksets])
            os.replace(tmp, path)  # atomic: a reader never sees a half-written model
            if progress:
                progress(f"cached the default fusion model in {path}")
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
    return path
