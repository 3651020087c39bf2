"""The level-k game as the policy of traffic drivers with a true level.

:class:`LevelKPolicy` is the role (a driver of true ``level`` asks it for its maneuver each decision
interval); :func:`levelk_policy` is the project's implementation, the best response of
:mod:`prediction.levelk`, which also decides a whole batch of drivers from one solve of the game.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Protocol

from prediction.levelk import LevelKConfig, best_response, solve_levels
from vehicle_models.scene import Scene

__all__ = ["LevelKPolicy", "levelk_policy"]


class LevelKPolicy(Protocol):
    """Role of the level-k game for a traffic driver: the maneuver label a driver of true ``level``
    plays for the next decision interval in ``scene`` (the true states of everybody, the truck
    included as an ordinary vehicle), given everybody's desired speed (m/s, by id)."""

    def __call__(
        self, scene: Scene, vehicle_id: int, level: int, desired_speed: Mapping[int, float] | None = None
    ) -> str: ...


class _LevelKBestResponse:
    """:func:`prediction.levelk.best_response` as a traffic driver's policy (picklable)."""

    def __init__(self) -> None:
        self._best_response = best_response

    def __call__(
        self, scene: Scene, vehicle_id: int, level: int, desired_speed: Mapping[int, float] | None = None
    ) -> str:
        return self._best_response(scene, vehicle_id, level, desired_speed=desired_speed).first

    def decide_all(
        self,
        scene: Scene,
        requests: Sequence[tuple[int, int]],
        desired_speed: Mapping[int, float] | None = None,
    ) -> dict[int, str]:
        """Every requested ``(vehicle id, level)`` decision from one bottom-up solve of the scene's game
        (levels 0…max requested) when the scene is small enough to be one game, which is what
        :func:`prediction.levelk.best_response` solves for each of them; else one call each."""
        cfg = LevelKConfig()
        if len(scene) > cfg.neighbourhood.max_vehicles or len(requests) < 2:
            return {vid: self(scene, vid, lvl, desired_speed) for vid, lvl in requests}
        top = max(lvl for _, lvl in requests)
        sol = solve_levels(scene, replace(cfg, levels=int(top)), desired_speed=desired_speed)
        return {vid: sol.policy_of(vid, lvl).first for vid, lvl in requests}

    def __reduce__(self):
        return (_LevelKBestResponse, ())


def levelk_policy() -> LevelKPolicy:
    """The project's level-k best response (``prediction.levelk.best_response``) as the policy of
    level-k traffic drivers."""
    return _LevelKBestResponse()
