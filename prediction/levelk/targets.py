"""Which games to play: a target's neighbourhood (sub-scene), the default targets, grouping targets
into games (:func:`plan_games`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from prediction.levelk.config import LevelKConfig, Neighbourhood
from vehicle_models.scene import Scene

__all__ = [
    "check_targets",
    "default_targets",
    "missing_vehicle",
    "neighbourhood",
    "plan_games",
    "restrict_to",
]


def missing_vehicle(vehicle_id: int, scene: Scene) -> int:
    """Raise the ``ValueError`` for a vehicle id that is not in ``scene`` (naming the ids it has)."""
    raise ValueError(f"vehicle {vehicle_id} is not in the scene (ids {list(scene.ids)})")


def neighbourhood(scene: Scene, vehicle_id: int, config: LevelKConfig | Neighbourhood | None = None) -> Scene:
    """The sub-scene a target's game is played in (see :class:`Neighbourhood`); keeps the ego id
    when the ego is in it."""
    nb = config.neighbourhood if isinstance(config, LevelKConfig) else (config or Neighbourhood())
    if vehicle_id not in scene:
        missing_vehicle(vehicle_id, scene)
    arr = scene.arrays()
    i = scene.index_of(vehicle_id)
    dx = arr.x - arr.x[i]
    dy = arr.y - arr.y[i]
    inside = (
        (dx <= nb.ahead)
        & (dx >= -nb.behind)
        & (np.abs(dy) <= (nb.lateral_lanes + 0.5) * scene.road.lane_width)
    )
    dist = np.hypot(dx, nb.lateral_weight * dy)
    dist[i] = -1.0  # the centre vehicle first
    cand = np.flatnonzero(inside)
    keep = cand[np.argsort(dist[cand], kind="stable")[: nb.max_vehicles]]
    keep = np.sort(keep)  # scene order: deterministic and independent of the ranking ties
    vehicles = tuple(scene.vehicles[j] for j in keep)
    ego = scene.ego_id if scene.ego_id is not None and scene.ego_id in {v.id for v in vehicles} else None
    return Scene(time=scene.time, road=scene.road, vehicles=vehicles, ego_id=ego)


def default_targets(scene: Scene) -> tuple[int, ...]:
    """With an ego: its lead and the nearest vehicle ahead in each adjacent lane (those that exist);
    without: every vehicle."""
    if scene.ego_id is None:
        return scene.ids
    ego = scene.ego
    out: list[int] = []
    for lane in (ego.lane, ego.lane - 1, ego.lane + 1):
        if not scene.road.has_lane(lane):
            continue
        lead = scene.leader_of(ego.id, lane)
        if lead is not None and lead.id not in out:
            out.append(lead.id)
    return tuple(out)


def check_targets(scene: Scene, targets: Sequence[int] | None) -> tuple[int, ...]:
    """``targets`` as distinct integer ids of ``scene`` in their order (``None``: :func:`default_targets`);
    a ``ValueError`` names an id that is not an integer or not in the scene."""
    if targets is None:
        return default_targets(scene)
    out: list[int] = []
    for t in targets:
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)):
            raise ValueError(f"targets: vehicle ids must be integers, got {t!r}")
        if int(t) not in scene:
            raise ValueError(
                f"targets: vehicle {t} is not in the scene at t={scene.time} (ids {list(scene.ids)})"
            )
        if int(t) not in out:
            out.append(int(t))
    return tuple(out)


def plan_games(scene: Scene, targets: Sequence[int], config: LevelKConfig) -> list[tuple[Scene, list[int]]]:
    """Group the targets into games: ``[(sub_scene, target ids predicted from it), …]``.

    A scene with an ego plays one game on the ego's neighbourhood; other targets (and every target
    of a scene without an ego) get their own neighbourhood, identical ones shared.
    """
    games: list[tuple[Scene, list[int]]] = []
    index: dict[tuple[int, ...], int] = {}

    def game_for(sub: Scene) -> int:
        key = sub.ids
        if key not in index:
            index[key] = len(games)
            games.append((sub, []))
        return index[key]

    covered: set[int] = set()
    if scene.ego_id is not None:
        main = game_for(neighbourhood(scene, scene.ego_id, config))
        covered = set(games[main][0].ids)
        for t in targets:
            if t in covered:
                games[main][1].append(t)
    for t in targets:
        if t in covered:
            continue
        games[game_for(neighbourhood(scene, t, config))][1].append(t)
    return games


def restrict_to(desired: Mapping[int, Any] | None, sub: Scene) -> dict[int, Any] | None:
    """The entries of a by-vehicle-id mapping whose vehicle is in the sub-scene ``sub`` (``None`` when
    there is nothing to restrict)."""
    if not desired:
        return None
    return {vid: s for vid, s in desired.items() if vid in sub}
