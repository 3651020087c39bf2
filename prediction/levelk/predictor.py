"""The online level-k predictor (role :class:`vehicle_models.roles.Predictor`): beliefs over driver
levels kept from cycle to cycle, recent speeds for the observed desired speeds, one game per cycle."""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Mapping, Sequence

import numpy as np

from prediction.levelk.belief import BeliefTracker
from prediction.levelk.config import LevelKConfig, resolve_config
from prediction.levelk.games import Workspace, solve_levels
from prediction.levelk.history import quantile_sorted
from prediction.levelk.reward import DesiredSpeedMode, observed_desired_speeds
from prediction.levelk.solution import LevelKSolution, SequenceCodes
from prediction.levelk.targets import check_targets, plan_games, restrict_to
from vehicle_models.roles import ScenePrediction, TargetPrediction
from vehicle_models.scene import Scene

__all__ = ["LevelKPredictor"]


class LevelKPredictor:
    """The level-k predictor (role :class:`vehicle_models.roles.Predictor`): built once, then each
    cycle :meth:`predict` takes the newly measured scene, updates the beliefs over driver levels
    (eqs. 6–8) and returns the prediction (eqs. 3–4) of the targets.

    Per cycle: (1) every vehicle of the scene with an anchored prediction old enough is compared with
    its measured state and its belief updated (:class:`~prediction.levelk.belief.BeliefTracker`); (2) the
    games are solved (:func:`plan_games`: one on the ego's neighbourhood, or one per target
    neighbourhood without an ego); (3) each target's prediction weighs its levels by its belief;
    (4) every vehicle of the games without a pending anchor gets one from this cycle's levels.

    ``last_solutions`` holds this cycle's solved games until the next call (their memory is reused).
    Scenes must come in time order for the beliefs to mean anything; a scene earlier than the last
    one drops the pending anchors (a replay restarted), :meth:`reset` forgets everything.
    """

    def __init__(self, config: LevelKConfig | None = None) -> None:
        self.config = cfg = resolve_config(config)
        self.beliefs = BeliefTracker(
            cfg.n_levels,
            cfg.belief,
            car_following=cfg.car_following,
            maneuver=cfg.maneuver,
            dt=cfg.dt,
            decision_dt=cfg.policies.decision_dt,
        )
        self._workspaces: list[Workspace] = []
        self.last_solutions: list[LevelKSolution] = []
        self.last_updates: list = []
        self._last_time: float | None = None
        self._speeds: dict[int, deque[tuple[float, float, float]]] = {}  # id → recent (t, v, y)
        # id → the same window's speeds, sorted (kept in step with _speeds: its quantile needs no sort)
        self._sorted_speeds: dict[int, list[float]] = {}
        self._raw_sequences: dict[int, SequenceCodes] = {}
        self._decoded: dict[int, tuple[np.ndarray, np.ndarray]] | None = None

    def reset(self) -> None:
        """Forget all beliefs, anchors and speed histories."""
        self._raw_sequences = {}
        self._decoded = None
        self.beliefs.reset()
        self.last_solutions = []
        self.last_updates = []
        self._last_time = None
        self._speeds.clear()
        self._sorted_speeds.clear()

    def _history(self, scene: Scene) -> dict[str, dict[int, float]]:
        """Keep each vehicle's recent ``(time, speed, y)`` (one sample per scene) and derive from it what
        this cycle needs: the ``"observed"`` desired speeds (its recent speeds, its lane's flow in the
        whole scene) and the smoothed lateral speeds (``lateral_speed_window``)."""
        cfg = self.config
        dcfg = cfg.desired_speed
        observed = dcfg.mode is DesiredSpeedMode.OBSERVED
        lat_w = cfg.lateral_speed_window
        keep = max(dcfg.window if observed else 0.0, lat_w)
        now = float(scene.time)
        if self._last_time is not None and now < self._last_time - 1e-9:
            self._speeds.clear()  # a new replay
            self._sorted_speeds.clear()
        recent = np.full(len(scene), np.nan)
        lateral: dict[int, float] = {}
        for i, veh in enumerate(scene.vehicles):
            hist = self._speeds.get(veh.id)
            if hist is None:
                hist = self._speeds[veh.id] = deque()
                self._sorted_speeds[veh.id] = []
            ranked = self._sorted_speeds[veh.id]
            if not hist or now > hist[-1][0] + 1e-9:
                hist.append((now, veh.v, veh.y))
                bisect.insort_right(ranked, float(veh.v))  # after equal ones: the order sorted() gives
            while hist and hist[0][0] < now - keep - 1e-9:
                old = hist.popleft()
                del ranked[bisect.bisect_left(ranked, float(old[1]))]  # the oldest of equal ones
            if observed and len(hist) > 1:
                recent[i] = quantile_sorted(ranked, dcfg.quantile)  # (speeds are finite: VehicleState)
            if lat_w > 0:
                # the oldest sample within the window: a causal two-point slope over ≈ lat_w seconds
                t0, y0 = next(((h[0], h[2]) for h in hist if h[0] >= now - lat_w - 1e-9), (now, veh.y))
                if now - t0 >= 0.5 * lat_w - 1e-9 and now > t0:
                    lateral[veh.id] = (veh.y - y0) / (now - t0)
        for vid in [vid for vid, h in self._speeds.items() if not h or h[-1][0] < now - keep]:
            del self._speeds[vid]
            del self._sorted_speeds[vid]
        out: dict[str, dict[int, float]] = {"lateral": lateral, "desired": {}}
        if observed:
            arr = scene.arrays()
            est = observed_desired_speeds(arr.x, arr.lane, arr.v, dcfg, recent)
            out["desired"] = dict(zip(scene.ids, est.tolist(), strict=True))
        return out

    @property
    def last_sequences(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Each target of the last :meth:`predict`: its predicted maneuver sequences ``(S, D)`` (codes of
        :data:`~vehicle_models.maneuvers.MANEUVER_LABELS`, one per decision interval) and their ``(S,)``
        probabilities, most probable first (decoded on first access)."""
        if self._decoded is None:
            self._decoded = {vid: raw.decode() for vid, raw in self._raw_sequences.items()}
        return self._decoded

    def belief(self, vehicle_id: int) -> dict[int, float]:
        """P(level) of one vehicle (uniform if never updated)."""
        return {k: float(p) for k, p in enumerate(self.beliefs.belief(vehicle_id))}

    def predict(
        self,
        scene: Scene,
        targets: Sequence[int] | None = None,
        *,
        desired_speed: Mapping[int, float] | None = None,
        destinations: Mapping[int, str] | None = None,
    ) -> ScenePrediction:
        """Update the beliefs from ``scene`` and predict ``targets`` (default: :func:`default_targets`).

        ``desired_speed`` (m/s) and ``destinations`` (exit names) by vehicle id, where known."""
        if not isinstance(scene, Scene):
            raise ValueError(f"predict: expected a Scene, got {type(scene).__name__}")
        cfg = self.config
        tgt = check_targets(scene, targets)
        self.last_updates = self.beliefs.observe(scene)
        lateral = None
        uses_history = cfg.desired_speed.mode is DesiredSpeedMode.OBSERVED or cfg.lateral_speed_window > 0
        if len(scene) and uses_history:
            derived = self._history(scene)
            if derived["desired"]:
                desired_speed = {**derived["desired"], **(desired_speed or {})}
            lateral = derived["lateral"] or None
        self._last_time = scene.time
        games = plan_games(scene, tgt, cfg) if len(scene) else []
        while len(self._workspaces) < len(games):
            self._workspaces.append(Workspace())
        result: dict[int, TargetPrediction] = {}
        solutions: list[LevelKSolution] = []
        anchored: set[int] = set()
        sequences: dict[int, SequenceCodes] = {}
        for (sub, members), ws in zip(games, self._workspaces, strict=False):
            sol = solve_levels(
                sub,
                cfg,
                desired_speed=restrict_to(desired_speed, sub),
                workspace=ws,
                destinations=restrict_to(destinations, sub),
                lateral_speed=restrict_to(lateral, sub),
            )
            solutions.append(sol)
            result.update(
                sol.target_predictions(members, [self.beliefs.belief(t) for t in members], sequences)
            )
            # anchors: the targets from their own game first, then everybody else in a game
            due = [
                vid for vid in (*members, *sub.ids) if vid not in anchored and self.beliefs.needs_anchor(vid)
            ]
            if due:
                predicted = sol.all_level_states()
                states, decisions = sol.anchors()
                for vid in due:
                    if vid not in anchored:
                        r = sol.row(vid)
                        self.beliefs.anchor(vid, scene.time, states[r], decisions[r], sol.t, predicted[r])
                        anchored.add(vid)
            anchored.update(sub.ids)
        self.last_solutions = solutions
        self._raw_sequences = sequences
        self._decoded = None
        return ScenePrediction(time=scene.time, targets={t: result[t] for t in tgt})
