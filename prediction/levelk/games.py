"""Solving level-k games: :func:`solve_levels` (one scene, all levels), :func:`best_response`
(a level-k driver's policy), :func:`predict_targets` / :func:`predict_scene` (pure predictions),
:func:`lane_bounds_of` (the map's road rule per vehicle) and the reusable rollout memory
(:class:`Workspace`)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

from prediction.levelk.config import N_MANEUVERS, LevelKConfig, resolve_config
from prediction.levelk.kernels.game import game_kernel, game_params
from prediction.levelk.kernels.setup import setup_kernel
from prediction.levelk.policies import build_policies
from prediction.levelk.reward import DesiredSpeedMode, desired_speeds, leave_times, observed_desired_speeds
from prediction.levelk.solution import LevelKSolution, Policy
from prediction.levelk.targets import check_targets, missing_vehicle, neighbourhood, plan_games, restrict_to
from vehicle_models.maneuvers import LaneChangeState
from vehicle_models.roles import ScenePrediction, TargetPrediction
from vehicle_models.scene import Scene

__all__ = [
    "Workspace",
    "best_response",
    "lane_bounds_of",
    "predict_scene",
    "predict_targets",
    "solve_levels",
]


class Workspace:
    """Reusable memory for the game's rollouts.

    A game on 8 vehicles writes ≈ 1.5 MB of rollouts; fresh memory of that size is mapped page by page
    on first touch, which on this kind of machine can cost as much as the game itself. A
    :class:`LevelKPredictor` keeps one workspace per game and reuses it: the solutions it computed
    are overwritten by its next cycle (its hypotheses hold copies, so they stay valid).
    """

    def __init__(self) -> None:
        self._float = np.empty(0)
        self._int = np.empty(0, dtype=np.int64)

    def arrays(
        self, n_levels: int, n_candidates: int, n_times: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(3, L, C, T+1)`` float (x, y, v), ``(L, C, T+1)`` int (lanes), ``(3, C, T+1)`` scratch."""
        n_traj = 3 * n_levels * n_candidates * n_times
        n_scratch = 3 * n_candidates * n_times
        n_int = n_levels * n_candidates * n_times
        if self._float.size < n_traj + n_scratch:
            self._float = np.empty(int((n_traj + n_scratch) * 1.25))
        if self._int.size < n_int:
            self._int = np.empty(int(n_int * 1.25), dtype=np.int64)
        traj = self._float[:n_traj].reshape(3, n_levels, n_candidates, n_times)
        scratch = self._float[n_traj : n_traj + n_scratch].reshape(3, n_candidates, n_times)
        return traj, self._int[:n_int].reshape(n_levels, n_candidates, n_times), scratch


def solve_levels(
    scene: Scene,
    config: LevelKConfig | None = None,
    *,
    desired_speed: Mapping[int, float] | None = None,
    workspace: Workspace | None = None,
    destinations: Mapping[int, str] | None = None,
    lateral_speed: Mapping[int, float] | None = None,
) -> LevelKSolution:
    """Solve the level-k game on ``scene`` (all its vehicles; levels 0…K), bottom-up.

    ``destinations`` maps vehicle ids to the exit (``Road.exits``) they are known to be bound for; see
    :func:`lane_bounds_of` for the others. ``lateral_speed`` (m/s, by id) replaces the scene's
    measured ``vy`` where given (a smoothed estimate, :class:`LevelKPredictor`).

    ``desired_speed`` overrides the desired speed (m/s) of some vehicles (a simulator knows its
    drivers'); the others get ``config.desired_speed``'s estimate from this scene alone
    (:class:`~prediction.levelk.reward.DesiredSpeedConfig`: ``max(v0, desired_speed_factor · speed limit)``,
    or in ``"observed"`` mode the vehicle's speed and its lane's flow; :class:`LevelKPredictor` adds
    each vehicle's recent speeds). ``workspace``: memory to reuse (the returned solution then lives in
    it until the workspace's next use).
    """
    cfg = resolve_config(config)
    if not isinstance(scene, Scene):
        raise ValueError(f"solve_levels: expected a Scene, got {type(scene).__name__}")
    m = len(scene)
    if m == 0:
        raise ValueError("solve_levels: the scene has no vehicles")
    road = scene.road
    arr = scene.arrays()
    ps = build_policies(cfg.policies, cfg.horizon)
    T = cfg.n_steps
    if desired_speed and all(vid in desired_speed for vid in scene.ids):
        v_des = np.empty(m)  # every vehicle's is given (the online predictor's case): no estimate needed
    elif cfg.desired_speed.mode is DesiredSpeedMode.OBSERVED:
        v_des = observed_desired_speeds(arr.x, arr.lane, arr.v, cfg.desired_speed)
    else:
        v_des = desired_speeds(arr.v, road, cfg.reward, arr.lane)
    if desired_speed:
        for vid, speed in desired_speed.items():
            if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
                raise ValueError(f"desired_speed[{vid}] must be a positive number of m/s, got {speed!r}")
            if vid in scene:  # vehicles outside this (sub-)scene are simply not in the game
                v_des[scene.index_of(vid)] = float(speed)
    vy = np.array([veh.vy for veh in scene.vehicles], dtype=float)
    if lateral_speed:
        for vid, vy_i in lateral_speed.items():
            if vid in scene and math.isfinite(vy_i):
                vy[scene.index_of(vid)] = float(vy_i)
    steps_per_dec = int(round(cfg.policies.decision_dt / cfg.dt))
    ego_row = -1
    if scene.ego_id is not None and not cfg.ego_plays:
        ego_row = scene.index_of(scene.ego_id)
    L = cfg.n_levels
    # the scene's candidates and initial states (one compiled pass, setup_kernel)
    veh, owner, policy, first, start, decisions, intent, parent = setup_kernel(
        arr.x, arr.y, arr.v, v_des, arr.length, arr.width, arr.a, vy,
        float(road.lane_width), int(road.n_lanes), float(cfg.lane_change_offset),
        float(cfg.lane_change_speed), float(cfg.car_following.max_decel), float(cfg.car_following.max_accel),
        bool(cfg.policies.prune_off_road), 2 if cfg.maneuver.chain_lane_changes else 1,
        ps.reach_left, ps.reach_right, ps.first_decision, ps.decisions, ps.intent, ego_row, steps_per_dec,
    )  # fmt: skip
    lc = LaneChangeState(tau0=veh[6], y_from=veh[7], y_to=veh[8])
    n_c = owner.size
    # map features: each candidate's lane intervals (through traffic or bound for an exit)
    has_bounds = bool(road.lane_starts or road.lane_ends or road.exits)
    if has_bounds:
        vb = lane_bounds_of(scene, destinations, cfg.exit_from_lane)[owner]  # (n_c, n_lanes, 2)
        b_lo, b_hi = np.ascontiguousarray(vb[..., 0]), np.ascontiguousarray(vb[..., 1])
        leave_t = np.zeros(n_c)
        if cfg.reward.lane_end_lookahead:
            leave_t = leave_times(arr.width, road.lane_width, cfg.maneuver.lane_change_duration)[owner]
    else:
        b_lo = b_hi = np.zeros((n_c, road.n_lanes))
        leave_t = np.zeros(n_c)
    traj, lanes, scratch = (workspace or Workspace()).arrays(L, n_c, T + 1)
    keep = np.empty((5, m, T + 1))
    keep_lane = np.empty((m, T + 1), dtype=np.int64)
    values = np.empty((L, n_c))
    labels = np.empty((L, n_c), dtype=np.int64)
    probs = np.empty((L, n_c))
    man_probs = np.zeros((L, m, N_MANEUVERS))
    best = np.empty((L, m), dtype=np.int64)
    game_kernel(
        veh,
        owner,
        first,
        decisions,
        intent,
        start,
        parent,
        *game_params(cfg, road, L, steps_per_dec, T),
        keep,
        keep_lane,
        traj,
        lanes,
        scratch,
        values,
        labels,
        probs,
        man_probs,
        best,
        b_lo,
        b_hi,
        has_bounds,
        leave_t,
    )
    return LevelKSolution(
        scene=scene,
        config=cfg,
        policies=ps,
        owner=owner,
        policy=policy,
        first=first,
        t=_read_only(scene.time + np.arange(T + 1) * cfg.dt),
        x=traj[0],
        y=traj[1],
        v=traj[2],
        lane=lanes,
        values=values,
        probabilities=probs,
        labels=labels,
        maneuver_probabilities=man_probs,
        best=best,
        keep_x=keep[0],
        keep_y=keep[1],
        keep_v=keep[2],
        v_des=v_des,
        lane_change=lc,
    )


def _read_only(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def lane_bounds_of(
    scene: Scene, destinations: Mapping[int, str] | None = None, exit_from_lane: bool = True
) -> np.ndarray:
    """``(m, n_lanes, 2)`` the lane intervals (:meth:`~vehicle_models.scene.Road.lane_bounds`) each
    vehicle of ``scene`` is scored against (the reward's road rule).

    A vehicle in ``destinations`` is bound for that exit. Without a known destination a vehicle is
    through traffic, except (``exit_from_lane``) one already in an *exit-only* lane of an exit still
    ahead of it (a lane of the exit that ends at or before the exit's position): drivers rarely stay
    in an exit-only lane unless they leave there, so it is taken to be bound for that exit rather
    than predicted to leave the lane.
    """
    road = scene.road
    m = len(scene)
    through = road.lane_bounds()
    out = np.broadcast_to(through, (m, road.n_lanes, 2)).copy()
    destinations = destinations or {}
    for name in set(destinations.values()):
        road.exit_named(name)  # a clear KeyError naming the exits when it is unknown
    for i, veh in enumerate(scene.vehicles):
        name = destinations.get(veh.id)
        if name is None and exit_from_lane:
            for ex in road.exits:
                if veh.lane in ex.lanes and veh.x < ex.position and road.lane_end(veh.lane) <= ex.position:
                    name = ex.name
                    break
        if name is not None:
            out[i] = road.lane_bounds(name)
    return out


def best_response(
    scene: Scene,
    vehicle_id: int,
    level: int,
    config: LevelKConfig | None = None,
    *,
    desired_speed: Mapping[int, float] | None = None,
    destinations: Mapping[int, str] | None = None,
) -> Policy:
    """What a driver of level ``level`` plays in ``scene``: its best response to the others at level
    ``level − 1`` (level 0: to everyone else doing "no action").

    For a simulator's level-k traffic: call it every decision interval (``config.policies.decision_dt``)
    and execute ``Policy.first`` with the maneuver models. Solves levels 0…``level`` of the whole
    scene (or of the vehicle's neighbourhood when the scene has more than
    ``config.neighbourhood.max_vehicles`` vehicles); to serve several drivers from one scene, call
    :func:`solve_levels` once and read :meth:`LevelKSolution.policy_of` for each.
    """
    cfg = resolve_config(config)
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or level < 0:
        raise ValueError(f"best_response: level must be a non-negative integer, got {level!r}")
    if vehicle_id not in scene:
        missing_vehicle(vehicle_id, scene)
    if level != cfg.levels:
        cfg = dataclasses.replace(cfg, levels=int(level))  # levels above `level` are not needed
    sub = scene if len(scene) <= cfg.neighbourhood.max_vehicles else neighbourhood(scene, vehicle_id, cfg)
    if scene.ego_id is not None and scene.ego_id == vehicle_id and not cfg.ego_plays:
        cfg = dataclasses.replace(cfg, ego_plays=True)  # asked for the ego's own best response
    sol = solve_levels(sub, cfg, desired_speed=desired_speed, destinations=destinations)
    return sol.policy_of(vehicle_id, int(level))


def predict_targets(
    scene: Scene,
    targets: Sequence[int] | None = None,
    config: LevelKConfig | None = None,
    *,
    beliefs: Mapping[int, np.ndarray] | None = None,
    desired_speed: Mapping[int, float] | None = None,
    destinations: Mapping[int, str] | None = None,
) -> tuple[ScenePrediction, list[LevelKSolution]]:
    """The prediction and the solved games (pure: no state). ``beliefs`` maps vehicle ids to P(level)
    (uniform for vehicles not in it); ``destinations`` vehicle ids to the exits they are bound for."""
    cfg = resolve_config(config)
    if not isinstance(scene, Scene):
        raise ValueError(f"predict: expected a Scene, got {type(scene).__name__}")
    tgt = check_targets(scene, targets)
    beliefs = beliefs or {}
    result: dict[int, TargetPrediction] = {}
    solutions: list[LevelKSolution] = []
    for sub, members in plan_games(scene, tgt, cfg):
        sol = solve_levels(
            sub,
            cfg,
            desired_speed=restrict_to(desired_speed, sub),
            destinations=restrict_to(destinations, sub),
        )
        solutions.append(sol)
        result.update(sol.target_predictions(members, [beliefs.get(t) for t in members]))
    ordered = {t: result[t] for t in tgt}
    return ScenePrediction(time=scene.time, targets=ordered), solutions


def predict_scene(
    scene: Scene,
    targets: Sequence[int] | None = None,
    config: LevelKConfig | None = None,
    *,
    beliefs: Mapping[int, np.ndarray] | None = None,
    destinations: Mapping[int, str] | None = None,
) -> ScenePrediction:
    """One-shot prediction (pure function): ``targets`` default to :func:`default_targets`."""
    return predict_targets(scene, targets, config, beliefs=beliefs, destinations=destinations)[0]
