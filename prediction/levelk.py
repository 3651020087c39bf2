"""Level-k game-theoretic maneuver prediction (seed eqs. 1–8, Algorithm 1), computed bottom-up.

Algorithm (one scene, ``m`` vehicles, levels ``0 … K``):

1. **"No action" tracks.** All vehicles keep (car following in their lane, reacting to each other):
   one joint rollout of the ``m`` vehicles.
2. **Level 0.** Every vehicle's candidate policies (:mod:`prediction.policies`) are rolled out
   against the others' "no action" tracks (fixed: the others do not react to the candidate), scored
   with the discounted reward (:mod:`prediction.reward`, eqs. 1–2); the arg-max is the vehicle's
   level-0 best response.
3. **Level k.** Every vehicle's candidates are rolled out against the others' level-(k−1) best-response
   trajectories and scored; the arg-max is its level-k best response.

Each (vehicle, level) is computed once; one level is one batched rollout of all vehicles' candidates
(``m × P``) against ``m`` tracks and one reward pass over ``(candidates, others, time)``, both in one
compiled call per scene (no Python per vehicle or per level). The cost is ``(K+1)·m·P·m·T``:
quadratic in ``m``.

**Quantal response.** Besides the arg-max, each (vehicle, level) has a softmax distribution over its
candidates with temperature ``temperature`` (value units: reward per step, see the reward module).
With ``aggregation = "maneuver"`` (default) the softmax is taken over *maneuvers* first, each valued by
its best candidate, then within a maneuver over its candidates: a maneuver that can start at five
times must not get five times the probability of "keep", which has one policy. ``"policy"`` is the
plain softmax over all candidates (summed per maneuver for the probabilities).

**Target prediction (eqs. 3–4).** For a target ``i`` with belief ``P_i(k)`` over its level::

    p_i(policy) = Σ_k P_i(k) · π_i^k(policy)   (π_i^k: the quantal response of i at level k, i.e. to
                                                the others playing level k−1, or "no action" for k=0)

The probability of a maneuver sums over the candidates labelled with it.

**Labels** (``labelling``). By default a candidate is labelled by what its rollout *does*, as the
evaluation protocol (../shared/DESIGN.md) labels recorded tracks: ``left``/``right`` when it crosses a
lane marking within ``label_horizon`` (3 s), else ``accelerate``/``decelerate`` when its speed changes
by at least ``label_speed_change`` (1 m/s) over that horizon, else ``keep``. Reasons: the probabilities
are then directly comparable with the ground truth and with the SVM they are fused with; and a
maneuver that starts late (accelerate at 4 s) behaves like keep within the horizon and is counted as
keep, instead of inflating its maneuver with near-copies of keep. Consequences: a vehicle whose
"no action" is braking behind a slower leader is predicted to *decelerate*; a 1 s accelerate pulse
that changes speed by less than 1 m/s is keep. ``labelling = "policy"`` labels by the policy's first
non-keep decision instead (the driver's intent; a lane change in progress still counts as one).

**Hypotheses.** Per target, per maneuver, the single most probable (level, candidate) trajectory
carries the maneuver's whole probability; the ``max_hypotheses`` most probable maneuvers above
``min_hypothesis_probability`` are kept (the most likely one always), so the hypotheses' probabilities
sum to at most 1 and the MPC gets few constraints. ``in_ego_lane`` is the rule of
:func:`vehicle_models.roles.lane_occupancy` (the body overlaps the ego's lane at prediction time by
more than ``roles.OCCUPANCY_OVERLAP``), evaluated in the same compiled pass as the hypotheses (the
tests check it against ``lane_occupancy``); all False when the scene has no ego.

**Implementation.** A policy that starts its maneuver at decision ``d`` is "no action" until then, so
its rollout and partial reward are copied from the vehicle's "no action" candidate up to that step
(38 % fewer steps with the default family; bit-identical). A :class:`LevelKPredictor` reuses its
rollout memory (:class:`Workspace`) from cycle to cycle.

Choices (configurable in :class:`LevelKConfig`):

* **The ego** (the ACC truck) is a player only if ``ego_plays``; by default it is modelled by the
  others as "no action" (an ACC truck holds its lane and follows its leader), which also keeps it out
  of the targets' candidates. Its own "prediction", when asked for, is then keep.
* **Lane changes in progress** at the start (measured lateral speed above ``lane_change_speed``) are
  continued by every candidate (:func:`vehicle_models.maneuvers.infer_lane_change`), so a vehicle
  half-way into the ego's lane is predicted to finish the cut-in.
* **Neighbourhood.** Real-data scenes have no ego and many vehicles: each target is predicted in the
  sub-scene of at most ``neighbourhood.max_vehicles`` vehicles nearest to it within a window, so the
  cost per target stays bounded. Scenes with an ego use one game on the ego's neighbourhood, shared
  by all targets in it (a target outside it gets its own).
* **Overlapping vehicles at the start** (noisy data) are a defined result, not an error: every
  candidate of an overlapping pair pays the collision term while the bodies overlap, so the game
  prefers the candidates that separate them.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from prediction.belief import BeliefConfig
from prediction.policies import PolicyFamily, PolicySet, build_policies
from prediction.reward import (
    DesiredSpeedConfig,
    DesiredSpeedMode,
    RewardConfig,
    _values_kernel,
    desired_speeds,
    leave_times,
    observed_desired_speeds,
)
from vehicle_models.config import dataclass_from_mapping, load_toml, require
from vehicle_models.maneuvers import (
    MANEUVER_LABELS,
    CarFollowingParams,
    LaneChangeState,
    ManeuverParams,
    lane_change_kernel,
    rollout_kernel,
)
from vehicle_models.roles import (
    OCCUPANCY_OVERLAP,
    Hypothesis,
    ScenePrediction,
    TargetPrediction,
    Trajectory,
    trusted_hypothesis,
    trusted_target_prediction,
    trusted_trajectory,
)
from vehicle_models.scene import Scene

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency

    def njit(*args, **kwargs):
        def wrap(fn):
            return fn

        return wrap


__all__ = [
    "Aggregation",
    "Labelling",
    "LevelKConfig",
    "LevelKPredictor",
    "LevelKSolution",
    "Neighbourhood",
    "Policy",
    "SequenceCodes",
    "Workspace",
    "best_response",
    "default_targets",
    "lane_bounds_of",
    "load_config",
    "neighbourhood",
    "predict_scene",
    "predict_targets",
    "solve_levels",
]

N_MANEUVERS = len(MANEUVER_LABELS)


class Labelling(StrEnum):
    """How a rolled-out candidate gets its maneuver label (module docstring)."""

    OUTCOME = "outcome"
    POLICY = "policy"


class Aggregation(StrEnum):
    """How the quantal response treats maneuvers with several candidate policies (module docstring)."""

    MANEUVER = "maneuver"
    POLICY = "policy"


@dataclass(frozen=True)
class Neighbourhood:
    """Which vehicles a target's game includes (real data: many vehicles, no ego).

    Vehicles within ``ahead``/``behind`` metres (front bumper to front bumper) and ``lateral_lanes``
    lanes either side are ranked by ``√(Δx² + (lateral_weight·Δy)²)`` and the ``max_vehicles`` nearest
    (the centre vehicle included) are kept. ``lateral_weight = 5`` counts one lane (3.7 m) like 18.5 m
    along the road: neighbours in the same and adjacent lanes matter more than distant ones.
    """

    ahead: float = 150.0  # m
    behind: float = 100.0  # m
    lateral_lanes: int = 2
    max_vehicles: int = 12
    lateral_weight: float = 5.0

    def __post_init__(self) -> None:
        for name in ("ahead", "behind", "lateral_weight"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, "Neighbourhood", name, f"≥ 0, got {value}")
        require(0 <= self.lateral_lanes <= 10, "Neighbourhood", "lateral_lanes", "in [0, 10]")
        require(1 <= self.max_vehicles <= 64, "Neighbourhood", "max_vehicles", "in [1, 64]")


@dataclass(frozen=True)
class LevelKConfig:
    """Everything the level-k predictor needs; every default is explained in a module docstring.

    Parameters
    ----------
    levels
        ``K``: levels ``0 … K`` are computed (the seed: K = 2).
    temperature
        Quantal-response temperature, in reward per step (values are normalised, see
        :class:`~prediction.reward.RewardConfig`). 0.2: a maneuver worth 0.2 less is e times less
        likely; a lane change onto an equally free lane (worth ≈ 0.84 less) ≈ 65 times less likely
        than keeping the lane.
    horizon, dt
        Prediction horizon and rollout step, s (the seed: 5 s at 50 ms).
    aggregation
        ``"maneuver"`` or ``"policy"`` (module docstring).
    labelling, label_horizon, label_speed_change
        How a candidate's maneuver label is read (module docstring): ``"outcome"`` — a lane change if
        its rollout crosses a marking within ``label_horizon`` (s), else accelerate/decelerate if its
        speed changes by at least ``label_speed_change`` (m/s) over it, else keep (the evaluation
        protocol of ../shared/DESIGN.md: 3 s, ±1 m/s); ``"policy"`` — the crossing, else the policy's
        first non-keep decision.
    max_hypotheses, min_hypothesis_probability
        Hypotheses per target (≤ 5) and the probability below which a maneuver gets none.
    ego_plays
        Whether the ego is a player (module docstring).
    desired_speed
        Where the desired speed of a vehicle whose driver's own is not given comes from
        (:class:`~prediction.reward.DesiredSpeedConfig`).
    lane_change_speed
        Lateral speed (m/s) above which a vehicle is taken to be changing lanes already.
    lane_change_offset
        m; a vehicle moving sideways counts as changing lanes only once its centre is at least this far
        from its lane's centre line in the direction it moves (0: speed alone decides).
    lateral_speed_window
        s; > 0: :class:`LevelKPredictor` takes a vehicle's lateral speed as the slope of its lateral
        position over the last ``lateral_speed_window`` seconds it saw (causal), instead of the scene's
        one-step ``vy``: recorded positions wander by a few decimetres, so a one-step difference exceeds
        any sensible ``lane_change_speed`` without a lane change (US-101: 29 % of the samples more than
        4 s from any crossing have ``|vy| > 0.25 m/s``) and starts phantom lane changes.
    exit_from_lane
        A vehicle with no known destination that is in an exit-only lane is taken to be bound for that
        exit (:func:`lane_bounds_of`).
    sequence_accel_threshold
        m/s²: a decision interval of a predicted maneuver sequence is accelerate/decelerate when its
        speed changes by at least this rate (:meth:`LevelKSolution.candidate_tokens`; 1/3 m/s² is the
        ±1 m/s over 3 s of the labels, as :class:`prediction.labels.SequenceConfig`).
    """

    levels: int = 2
    temperature: float = 0.2
    horizon: float = 5.0
    dt: float = 0.05
    aggregation: Aggregation = Aggregation.MANEUVER
    labelling: Labelling = Labelling.OUTCOME
    label_horizon: float = 3.0
    label_speed_change: float = 1.0
    max_hypotheses: int = 3
    min_hypothesis_probability: float = 0.02
    ego_plays: bool = False
    lane_change_speed: float = 0.25
    lane_change_offset: float = 0.0
    lateral_speed_window: float = 0.0
    exit_from_lane: bool = True
    sequence_accel_threshold: float = 1.0 / 3.0
    policies: PolicyFamily = field(default_factory=PolicyFamily)
    reward: RewardConfig = field(default_factory=RewardConfig)
    desired_speed: DesiredSpeedConfig = field(default_factory=DesiredSpeedConfig)
    belief: BeliefConfig = field(default_factory=BeliefConfig)
    neighbourhood: Neighbourhood = field(default_factory=Neighbourhood)
    car_following: CarFollowingParams = field(default_factory=CarFollowingParams)
    maneuver: ManeuverParams = field(default_factory=ManeuverParams)

    def __post_init__(self) -> None:
        object.__setattr__(self, "aggregation", Aggregation(self.aggregation))
        object.__setattr__(self, "labelling", Labelling(self.labelling))
        require(
            math.isfinite(self.label_speed_change) and self.label_speed_change > 0,
            "LevelKConfig",
            "label_speed_change",
            f"positive, got {self.label_speed_change}",
        )
        require(0 <= self.levels <= 5, "LevelKConfig", "levels", f"in [0, 5], got {self.levels}")
        require(
            math.isfinite(self.temperature) and 1e-4 <= self.temperature <= 1e4,
            "LevelKConfig",
            "temperature",
            f"in [1e-4, 1e4], got {self.temperature}",
        )
        require(math.isfinite(self.dt) and 0.001 <= self.dt <= 1.0, "LevelKConfig", "dt", "in [0.001, 1] s")
        require(
            math.isfinite(self.horizon) and self.dt <= self.horizon <= 30.0,
            "LevelKConfig",
            "horizon",
            f"in [dt, 30] s, got {self.horizon}",
        )
        n = self.horizon / self.dt
        require(abs(n - round(n)) < 1e-6, "LevelKConfig", "horizon", "a multiple of dt")
        spd = self.policies.decision_dt / self.dt
        require(abs(spd - round(spd)) < 1e-6, "LevelKConfig", "policies.decision_dt", "a multiple of dt")
        require(
            math.isfinite(self.label_horizon) and self.dt <= self.label_horizon <= self.horizon,
            "LevelKConfig",
            "label_horizon",
            f"in [dt, horizon], got {self.label_horizon}",
        )
        require(1 <= self.max_hypotheses <= 5, "LevelKConfig", "max_hypotheses", "in [1, 5]")
        require(
            0 <= self.min_hypothesis_probability < 1,
            "LevelKConfig",
            "min_hypothesis_probability",
            "in [0, 1)",
        )
        require(
            math.isfinite(self.lane_change_speed) and self.lane_change_speed > 0,
            "LevelKConfig",
            "lane_change_speed",
            "positive",
        )
        require(
            math.isfinite(self.lane_change_offset) and 0 <= self.lane_change_offset <= 2,
            "LevelKConfig",
            "lane_change_offset",
            f"in [0, 2] m, got {self.lane_change_offset}",
        )
        require(
            math.isfinite(self.lateral_speed_window) and 0 <= self.lateral_speed_window <= 5,
            "LevelKConfig",
            "lateral_speed_window",
            f"in [0, 5] s, got {self.lateral_speed_window}",
        )
        require(
            math.isfinite(self.sequence_accel_threshold) and self.sequence_accel_threshold > 0,
            "LevelKConfig",
            "sequence_accel_threshold",
            "positive",
        )
        build_policies(self.policies, self.horizon)  # validates the family against the horizon

    @property
    def n_steps(self) -> int:
        return int(round(self.horizon / self.dt))

    @property
    def n_levels(self) -> int:
        return self.levels + 1


_DEFAULT: LevelKConfig | None = None


def _config(config: LevelKConfig | None) -> LevelKConfig:
    """``config``, or the default configuration (built once)."""
    global _DEFAULT
    if config is not None:
        if not isinstance(config, LevelKConfig):
            raise ValueError(f"config must be a LevelKConfig, got {type(config).__name__}")
        return config
    if _DEFAULT is None:
        _DEFAULT = LevelKConfig()
    return _DEFAULT


def load_config(path) -> LevelKConfig:
    """A :class:`LevelKConfig` from a TOML file (unknown keys are errors naming the file and key).

    The file holds the fields at the top level, sub-tables ``[policies]``, ``[reward]``, ``[belief]``,
    ``[neighbourhood]``, ``[car_following]``, ``[maneuver]``; or all of it under ``[levelk]``.
    """
    data = load_toml(path)
    if set(data) == {"levelk"}:
        data = data["levelk"]
    return dataclass_from_mapping(LevelKConfig, data, str(path))


# ------------------------------------------------------------------------------------------------
# policies and solutions
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Policy:
    """A vehicle's policy at one level: what a level-k driver plays.

    ``decisions``: maneuver labels, one per decision interval of ``decision_dt`` s starting at the
    scene's time (execute the first, re-plan at the next interval). ``maneuver``: the label the
    prediction gives it (lateral outcome first). ``value``: its horizon value (eq. 2).
    ``trajectory``: its rollout against the others at the level below.
    """

    vehicle_id: int
    level: int
    decisions: tuple[str, ...]
    decision_dt: float
    maneuver: str
    value: float
    trajectory: Trajectory

    @property
    def first(self) -> str:
        """The maneuver to execute now."""
        return self.decisions[0]


@dataclass(frozen=True, eq=False)
class LevelKSolution:
    """The game solved on one scene: every vehicle's candidates at every level.

    Arrays (``L = K+1`` levels, ``C`` candidates of all vehicles, ``T+1`` times): ``x, y, v, vy, a``
    and ``lane`` are ``(L, C, T+1)`` rollouts; ``values``, ``probabilities`` (quantal, per vehicle and
    level they sum to 1) and ``labels`` (maneuver codes) are ``(L, C)``; ``maneuver_probabilities`` is
    ``(L, m, 5)``; ``best`` ``(L, m)`` the arg-max candidate of each vehicle per level. ``owner``
    ``(C,)`` is the vehicle row of each candidate, ``policy`` ``(C,)`` its row in ``policies``.
    """

    scene: Scene
    config: LevelKConfig
    policies: PolicySet
    owner: np.ndarray
    policy: np.ndarray
    first: np.ndarray  # (m+1,) candidates of vehicle row i are first[i]:first[i+1]
    t: np.ndarray  # (T+1,) absolute times
    x: np.ndarray
    y: np.ndarray
    v: np.ndarray
    lane: np.ndarray
    values: np.ndarray
    probabilities: np.ndarray
    labels: np.ndarray
    maneuver_probabilities: np.ndarray
    best: np.ndarray
    keep_x: np.ndarray  # (m, T+1) the "no action" tracks
    keep_y: np.ndarray
    keep_v: np.ndarray
    v_des: np.ndarray  # (m,) desired speeds used, m/s
    lane_change: LaneChangeState  # (m,) lane changes in progress at the start

    @property
    def ids(self) -> tuple[int, ...]:
        return self.scene.ids

    def row(self, vehicle_id: int) -> int:
        if vehicle_id not in self.scene:
            raise ValueError(f"vehicle {vehicle_id} is not in the solved scene (ids {list(self.scene.ids)})")
        return self.scene.index_of(vehicle_id)

    def _check_level(self, level: int) -> None:
        if not (0 <= level < self.best.shape[0]):
            raise ValueError(f"level {level} was not computed (levels 0…{self.best.shape[0] - 1})")

    def trajectory(self, level: int, candidate: int) -> Trajectory:
        """Rollout of one candidate at one level (absolute times)."""
        # copies: the rollouts live in a workspace the next game reuses (``t`` is this solution's own)
        return trusted_trajectory(
            self.t,
            self.x[level, candidate].copy(),
            self.y[level, candidate].copy(),
            self.v[level, candidate].copy(),
            self.lane[level, candidate].copy(),
        )

    def policy_of(self, vehicle_id: int, level: int) -> Policy:
        """The level-``level`` best response of ``vehicle_id``."""
        self._check_level(level)
        c = int(self.best[level, self.row(vehicle_id)])
        return Policy(
            vehicle_id=int(vehicle_id),
            level=int(level),
            decisions=self.policies.labels(int(self.policy[c])),
            decision_dt=self.policies.decision_dt,
            maneuver=MANEUVER_LABELS[int(self.labels[level, c])],
            value=float(self.values[level, c]),
            trajectory=self.trajectory(level, c),
        )

    def level_states(self, vehicle_id: int) -> np.ndarray:
        """``(L, 3, T+1)`` predicted ``x, y, v`` of each level's best response (for the beliefs)."""
        i = self.row(vehicle_id)
        c = self.best[:, i]
        lv = np.arange(c.size)
        return np.stack([self.x[lv, c], self.y[lv, c], self.v[lv, c]], axis=1)

    def maneuver_distribution(self, vehicle_id: int, belief: np.ndarray | None = None) -> dict[str, float]:
        """Eqs. 3–4: ``Σ_k P(k)·p^k(maneuver)`` (uniform ``P`` when ``belief`` is None)."""
        p = self._belief(belief)
        probs = p @ self.maneuver_probabilities[:, self.row(vehicle_id), :]
        probs = np.maximum(probs, 0.0)
        probs /= probs.sum()
        return {label: float(probs[j]) for j, label in enumerate(MANEUVER_LABELS)}

    def _belief(self, belief: np.ndarray | None) -> np.ndarray:
        n = self.best.shape[0]
        if belief is None:
            return np.full(n, 1.0 / n)
        p = np.asarray(belief, dtype=float).reshape(-1)
        vals = p.tolist()  # a few numbers: checked in Python (four NumPy calls cost more)
        valid = all(math.isfinite(x) and x >= 0 for x in vals) and any(x > 0 for x in vals)
        if len(vals) != n or not valid:
            raise ValueError(f"belief must be {n} non-negative finite numbers, got {belief!r}")
        return p / p.sum()

    def target_prediction(self, vehicle_id: int, belief: np.ndarray | None = None) -> TargetPrediction:
        """The :class:`~vehicle_models.roles.TargetPrediction` of one vehicle (eqs. 3–4, hypotheses)."""
        return self.target_predictions([vehicle_id], [belief])[vehicle_id]

    def candidate_tokens(self, candidates: np.ndarray) -> np.ndarray:
        """``(L, len(candidates), D)`` the maneuver-sequence tokens of candidates' rollouts at every
        level: per decision interval (``D`` of them over the horizon), ``left``/``right`` where the lane
        index changes in it, else ``accelerate``/``decelerate``/``keep`` by its speed change against
        ``± sequence_accel_threshold · decision_dt`` — the tokens :func:`prediction.labels.sequence_tokens`
        reads from recorded tracks."""
        cfg = self.config
        spd = int(round(cfg.policies.decision_dt / cfg.dt))
        n_dec = cfg.n_steps // spd
        cand = np.asarray(candidates, dtype=np.int64)
        lane = self.lane[:, cand, : n_dec * spd + 1]
        v = self.v[:, cand, : n_dec * spd + 1]
        change = np.diff(lane, axis=-1).reshape(lane.shape[0], cand.size, n_dec, spd)
        moved = change != 0
        first = np.take_along_axis(change, np.argmax(moved, axis=-1)[..., None], axis=-1)[..., 0]
        thr = cfg.sequence_accel_threshold * cfg.policies.decision_dt
        dv = v[..., spd::spd] - v[..., : n_dec * spd : spd]
        tok = np.where(dv >= thr, 1, np.where(dv <= -thr, 2, 0))
        tok = np.where(moved.any(axis=-1), np.where(first > 0, 3, 4), tok)
        return tok.astype(np.int64)

    def sequence_distribution(
        self, vehicle_id: int, belief: np.ndarray | None = None, n_intervals: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The predicted maneuver sequences of one vehicle over its first ``n_intervals`` decision
        intervals (default: the whole horizon): ``(S, n)`` distinct token sequences (codes of
        :data:`~vehicle_models.maneuvers.MANEUVER_LABELS`) and their ``(S,)`` probabilities (eqs. 3–4:
        ``Σ_k P(k)·π^k`` of the candidates whose rollout does that), most probable first."""
        i = self.row(vehicle_id)
        p = self._belief(belief)
        cand = np.arange(self.first[i], self.first[i + 1])
        tok = self.candidate_tokens(cand)
        if n_intervals is not None:
            tok = tok[..., : int(n_intervals)]
        w = p[:, None] * self.probabilities[:, cand]  # (L, nc)
        return _group_sequences(tok.reshape(-1, tok.shape[-1]), w.reshape(-1))

    def target_predictions(
        self,
        vehicle_ids: Sequence[int],
        beliefs: Sequence[np.ndarray | None] | None = None,
        sequences: dict[int, SequenceCodes] | None = None,
    ) -> dict[int, TargetPrediction]:
        """:meth:`target_prediction` of several vehicles at once (one pass of array operations).

        ``beliefs``: one P(level) per vehicle (``None``: uniform); default all uniform. Each target's
        ``sequence`` is its most probable maneuver sequence over the horizon (one token per decision
        interval, :meth:`sequence_distribution`); ``sequences``, when given, receives every target's
        whole sequence distribution (id → :class:`SequenceCodes`; ``decode()`` gives ``(S, D)`` codes
        and ``(S,)`` probabilities).
        """
        cfg = self.config
        ids = [int(v) for v in vehicle_ids]
        if not ids:
            return {}
        rows = np.array([self.row(v) for v in ids])
        beliefs = [None] * len(ids) if beliefs is None else list(beliefs)
        if len(beliefs) != len(ids):
            raise ValueError(f"target_predictions: {len(beliefs)} beliefs for {len(ids)} vehicles")
        p_level = np.stack([self._belief(b) for b in beliefs])  # (n, L)
        n, L = p_level.shape
        H = cfg.max_hypotheses
        nt = self.t.size
        probs = np.empty((n, N_MANEUVERS))
        h_label = np.empty((n, H), dtype=np.int64)
        seq_cand = np.empty(n, dtype=np.int64)
        hx, hy, hv = np.empty((n, H, nt)), np.empty((n, H, nt)), np.empty((n, H, nt))
        hlane = np.empty((n, H, nt), dtype=np.int64)
        hocc = np.zeros((n, H, nt), dtype=np.bool_)
        vehicles = [self.scene.vehicles[r] for r in rows.tolist()]
        widths = np.array([v.width for v in vehicles])
        if self.scene.ego_id is not None:
            ego_lane = self.scene.ego.lane
            lo, hi = ego_lane * self.scene.road.lane_width, (ego_lane + 1) * self.scene.road.lane_width
        else:
            lo, hi = np.nan, np.nan  # no ego: never in its lane
        _targets_kernel(
            p_level, rows, self.first, self.probabilities, self.labels, self.maneuver_probabilities,
            self.x, self.y, self.v, self.lane, widths, float(lo), float(hi), OCCUPANCY_OVERLAP,
            float(cfg.min_hypothesis_probability), probs, h_label, seq_cand, hx, hy, hv, hlane, hocc,
        )  # fmt: skip
        # maneuver sequences: every target's candidates' token sequences (as base-5 codes) and weights,
        # the most probable one, in one compiled pass
        spd = int(round(cfg.policies.decision_dt / cfg.dt))
        n_dec = cfg.n_steps // spd
        width = L * int((self.first[rows + 1] - self.first[rows]).max())
        seq_code = np.empty((n, width), dtype=np.int64)
        seq_w = np.empty((n, width))
        seq_n = np.empty(n, dtype=np.int64)
        seq_best = np.empty(n, dtype=np.int64)
        _sequence_kernel(rows, self.first, p_level, self.probabilities, self.lane, self.v, spd, n_dec,
                         cfg.sequence_accel_threshold * cfg.policies.decision_dt, seq_code, seq_w, seq_n,
                         seq_best)  # fmt: skip
        digits = N_MANEUVERS ** np.arange(n_dec)
        out: dict[int, TargetPrediction] = {}
        levels = list(range(L))
        probs_l = probs.tolist()
        labels_l = h_label.tolist()
        # the game's rollouts are finite by construction; one check for the batch, and the validating
        # constructors (which say what is wrong) if it ever fails
        trusted = bool(np.isfinite(hx).all() and np.isfinite(hy).all() and np.isfinite(hv).all())
        make_hyp = trusted_hypothesis if trusted else Hypothesis
        make_tp = trusted_target_prediction if trusted else TargetPrediction
        t_grid = self.t
        for t, vid in enumerate(ids):
            veh = vehicles[t]
            hyps = []
            for h, j in enumerate(labels_l[t]):
                if j < 0:
                    break
                if trusted:
                    traj = trusted_trajectory(t_grid, hx[t, h], hy[t, h], hv[t, h], hlane[t, h])
                else:
                    traj = Trajectory(t=t_grid, x=hx[t, h], y=hy[t, h], v=hv[t, h], lane=hlane[t, h])
                hyps.append(
                    make_hyp(vid, probs_l[t][j], traj, veh.length, veh.width, MANEUVER_LABELS[j], hocc[t, h])
                )
            k = int(seq_n[t])
            if sequences is not None:
                sequences[vid] = SequenceCodes(seq_code[t, :k].copy(), seq_w[t, :k].copy(), n_dec)
            best = (int(seq_best[t]) // digits) % N_MANEUVERS
            out[vid] = make_tp(
                vid,
                dict(zip(MANEUVER_LABELS, probs_l[t], strict=True)),
                tuple(hyps),
                tuple(MANEUVER_LABELS[c] for c in best.tolist()),
                dict(zip(levels, p_level[t].tolist(), strict=True)),
            )
        return out

    def anchors(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`anchor_of` of every vehicle: ``(m, 9)`` states and ``(m, L, D)`` decisions."""
        arr = self.scene.arrays()
        lc = self.lane_change
        a0 = np.clip(arr.a, -self.config.car_following.max_decel, self.config.car_following.max_accel)
        states = np.stack(
            [arr.x, arr.y, arr.v, self.v_des, arr.length, lc.tau0, lc.y_from, lc.y_to, a0], axis=1
        )
        decisions = self.policies.decisions[self.policy[self.best.T]]  # (m, L, D)
        return states, decisions

    def anchor_of(self, vehicle_id: int) -> tuple[np.ndarray, np.ndarray]:
        """What the beliefs keep of a vehicle's levels: its state ``(x, y, v, v_des, length, lc_tau0,
        lc_from, lc_to, a0)`` and ``(L, D)`` decisions of each level's best response."""
        i = self.row(vehicle_id)
        veh = self.scene.vehicles[i]
        lc = self.lane_change
        cf = self.config.car_following
        state = np.array(
            [veh.x, veh.y, veh.v, self.v_des[i], veh.length, lc.tau0[i], lc.y_from[i], lc.y_to[i],
             min(max(veh.a, -cf.max_decel), cf.max_accel)]
        )  # fmt: skip
        return state, self.policies.decisions[self.policy[self.best[:, i]]]

    def all_level_states(self) -> np.ndarray:
        """``(m, L, 3, T+1)`` :meth:`level_states` of every vehicle (a fresh array)."""
        lv = np.arange(self.best.shape[0])[:, None]
        b = self.best
        return np.stack([self.x[lv, b], self.y[lv, b], self.v[lv, b]], axis=2).transpose(1, 0, 2, 3)


_LABEL_CODES = np.arange(N_MANEUVERS)


@dataclass(frozen=True, eq=False)
class SequenceCodes:
    """One target's candidates' sequence codes (base 5, ``digits`` intervals) and their weights, as the
    compiled pass left them; :meth:`decode` groups them into the distribution."""

    codes: np.ndarray
    weights: np.ndarray
    digits: int

    def decode(self) -> tuple[np.ndarray, np.ndarray]:
        tokens = (self.codes[:, None] // (N_MANEUVERS ** np.arange(self.digits))[None, :]) % N_MANEUVERS
        return _group_sequences(tokens, self.weights)


@njit(cache=True, nogil=True)
def _sequence_kernel(rows, first, p_level, probabilities, LN, V, spd, n_dec, thr, codes, weights, counts,
                     best):  # fmt: skip  # pragma: no cover - compiled
    """Token-sequence codes (:meth:`LevelKSolution.candidate_tokens`, as base-5 numbers) and weights
    ``P(k)·π^k(c)`` of every candidate of each target (``codes``/``weights`` ``(n, ≥ L·C_i)``, ``counts``
    per target) and its most probable code (``best``; ties: the smaller code, as :func:`_group_sequences`)."""
    n = rows.shape[0]
    n_lev = LN.shape[0]
    base = np.empty(n_dec, dtype=np.int64)
    b = 1
    for j in range(n_dec):
        base[j] = b
        b *= 5
    for t in range(n):
        i = rows[t]
        k = 0
        for lev in range(n_lev):
            for c in range(first[i], first[i + 1]):
                code = 0
                for j in range(n_dec):
                    s0 = j * spd
                    tok = -1
                    for st in range(s0 + 1, s0 + spd + 1):
                        d = LN[lev, c, st] - LN[lev, c, st - 1]
                        if d != 0:
                            tok = 3 if d > 0 else 4
                            break
                    if tok < 0:
                        dv = V[lev, c, s0 + spd] - V[lev, c, s0]
                        tok = 1 if dv >= thr else (2 if dv <= -thr else 0)
                    code += tok * base[j]
                codes[t, k] = code
                weights[t, k] = p_level[t, lev] * probabilities[lev, c]
                k += 1
        counts[t] = k
        best_code = -1
        best_w = -1.0
        for a in range(k):
            ca = codes[t, a]
            seen = False
            for a2 in range(a):
                if codes[t, a2] == ca:
                    seen = True
                    break
            if seen:
                continue
            tot = 0.0
            for a2 in range(a, k):
                if codes[t, a2] == ca:
                    tot += weights[t, a2]
            if tot > best_w or (tot == best_w and ca < best_code):
                best_w = tot
                best_code = ca
        best[t] = best_code


def _group_sequences(tokens: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of ``tokens`` ``(N, D)`` with their summed ``weights`` (normalised), most
    probable first (ties: the smaller code first, so the result is deterministic)."""
    d = tokens.shape[1]
    code = tokens @ (N_MANEUVERS ** np.arange(d))
    uniq, inv = np.unique(code, return_inverse=True)
    total = np.bincount(inv.reshape(-1), weights=weights, minlength=uniq.size)
    s = total.sum()
    total = total / s if s > 0 else np.full(uniq.size, 1.0 / uniq.size)
    order = np.lexsort((uniq, -total))
    seqs = (uniq[order, None] // (N_MANEUVERS ** np.arange(d))[None, :]) % N_MANEUVERS
    return seqs.astype(np.int64), total[order]


# ------------------------------------------------------------------------------------------------
# solving
# ------------------------------------------------------------------------------------------------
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
    (:class:`~prediction.reward.DesiredSpeedConfig`: ``max(v0, desired_speed_factor · speed limit)``,
    or in ``"observed"`` mode the vehicle's speed and its lane's flow; :class:`LevelKPredictor` adds
    each vehicle's recent speeds). ``workspace``: memory to reuse (the returned solution then lives in
    it until the workspace's next use).
    """
    cfg = _config(config)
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
    # the scene's candidates and initial states (one compiled pass, _setup_kernel)
    veh, owner, policy, first, start, decisions, intent, parent = _setup_kernel(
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
    _game_kernel(
        veh,
        owner,
        first,
        decisions,
        intent,
        start,
        parent,
        _int_params(cfg, road, L, steps_per_dec, T),
        _float_params(cfg, road),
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


def _setup_kernel_py(
    x, y, v, v_des, length, width, a, vy, lane_width, n_lanes, lc_offset, lc_speed, max_decel, max_accel,
    prune, cap, reach_left, reach_right, first_decision, decisions, intent, ego_row, steps_per_dec,
):  # pragma: no cover - compiled  # fmt: skip
    """The game's inputs from the scene's arrays, element by element with the arithmetic of the
    NumPy form it replaced (tests/test_levelk.py checks it against that form).

    Returns ``veh`` (10, m): x, y, v, desired speed, length, width, the lane change in progress
    (τ0, y_from, y_to: :func:`~vehicle_models.maneuvers.infer_lane_change`) and the measured
    acceleration clipped to the comfort range the rollouts use (noisy data has spikes); and per
    candidate — every vehicle's policies, less lane changes into lanes the road does not have
    (``prune``; repeated decisions reach ``cap`` lanes) and all but "no action" for a non-playing ego
    (``ego_row``) — ``owner``, ``policy``, ``first`` (m+1: vehicle row i owns first[i]:first[i+1]),
    ``start`` (prefix sharing: a policy that starts its maneuver at decision d is "no action", the
    vehicle's first candidate, until then, so its rollout and reward are copied up to that step),
    its decisions, intent, and ``parent`` (the vehicle's first candidate).
    """
    m = x.shape[0]
    n_pol = decisions.shape[0]
    veh = np.empty((10, m))
    vy_eff = np.empty(m)
    for i in range(m):
        veh[0, i] = x[i]
        veh[1, i] = y[i]
        veh[2, i] = v[i]
        veh[3, i] = v_des[i]
        veh[4, i] = length[i]
        veh[5, i] = width[i]
        veh[9, i] = min(max(a[i], -max_decel), max_accel)
        vyi = vy[i]
        if lc_offset > 0:
            # a lane change in progress must also have moved the vehicle off its lane centre toward
            # the marking it crosses (lateral noise of recorded positions alone does not)
            off = y[i] - (np.floor(y[i] / lane_width) + 0.5) * lane_width
            if vyi > 0.0:
                sgn = 1.0
            elif vyi < 0.0:
                sgn = -1.0
            elif vyi == 0.0:
                sgn = 0.0
            else:
                sgn = np.nan
            if not (sgn * off >= lc_offset):
                vyi = 0.0
        vy_eff[i] = vyi
    lane_change_kernel(y, vy_eff, lane_width, n_lanes, lc_speed, veh[6:9])
    allowed = np.ones((m, n_pol), dtype=np.bool_)
    n_c = 0
    for i in range(m):
        lane0 = np.int64(np.floor(y[i] / lane_width))
        for p in range(n_pol):
            ok = True
            if p > 0:
                if prune:
                    rl = min(reach_left[p], cap)
                    rr = min(reach_right[p], cap)
                    if (rl > 0 and lane0 + rl >= n_lanes) or (rr > 0 and lane0 - rr < 0):
                        ok = False
                if i == ego_row:
                    ok = False
            allowed[i, p] = ok
            if ok:
                n_c += 1
    n_dec = decisions.shape[1]
    owner = np.empty(n_c, dtype=np.int64)
    policy = np.empty(n_c, dtype=np.int64)
    first = np.zeros(m + 1, dtype=np.int64)
    start = np.empty(n_c, dtype=np.int64)
    dec = np.empty((n_c, n_dec), dtype=np.int64)
    cint = np.empty(n_c, dtype=np.int64)
    parent = np.empty(n_c, dtype=np.int64)
    c = 0
    for i in range(m):
        first[i] = c
        for p in range(n_pol):
            if allowed[i, p]:
                owner[c] = i
                policy[c] = p
                start[c] = first_decision[p] * steps_per_dec
                for d in range(n_dec):
                    dec[c, d] = decisions[p, d]
                cint[c] = intent[p]
                parent[c] = first[i]
                c += 1
    first[m] = c
    return veh, owner, policy, first, start, dec, cint, parent


def _read_only(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def _int_params(cfg: LevelKConfig, road, n_levels: int, steps_per_dec: int, n_steps: int) -> np.ndarray:
    """Integer parameters of the compiled game, in the order :func:`_game_kernel` unpacks them."""
    return np.array(
        [
            n_levels,
            steps_per_dec,
            n_steps,
            int(round(cfg.label_horizon / cfg.dt)),
            road.n_lanes,
            int(cfg.aggregation is Aggregation.MANEUVER),
            int(cfg.reward.normalise),
            int(cfg.labelling is Labelling.OUTCOME),
            int(cfg.maneuver.chain_lane_changes),
            int(_REUSE_FIXED_POINT),
        ],
        dtype=np.int64,
    )


# a level whose tracks are those of the level below is copied, not recomputed (the same numbers:
# tests/test_levelk.py switches this off to compare)
_REUSE_FIXED_POINT = True


def _float_params(cfg: LevelKConfig, road) -> np.ndarray:
    """Real parameters of the compiled game, in the order :func:`_game_kernel` unpacks them."""
    cf, mp, rw = cfg.car_following, cfg.maneuver, cfg.reward
    return np.array(
        [
            cfg.dt,
            cf.c1,
            cf.c2,
            cf.c_d,
            cf.c_p,
            cf.k_v,
            cf.interaction_range,
            cf.max_accel,
            cf.max_decel,
            mp.accel_shift,
            mp.decel_shift,
            mp.lane_change_duration,
            road.lane_width,
            rw.collision,
            rw.safety,
            rw.road,
            rw.velocity,
            rw.lane_marking,
            rw.comfort,
            rw.envelope_factor,
            rw.envelope_time_gap,
            rw.discount,
            cfg.temperature,
            cfg.label_speed_change,
            *mp.accel_blend(cfg.dt),
        ],
        dtype=float,
    )


def _missing(vehicle_id: int, scene: Scene) -> int:
    raise ValueError(f"vehicle {vehicle_id} is not in the scene (ids {list(scene.ids)})")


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
    cfg = _config(config)
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or level < 0:
        raise ValueError(f"best_response: level must be a non-negative integer, got {level!r}")
    if vehicle_id not in scene:
        _missing(vehicle_id, scene)
    if level != cfg.levels:
        cfg = dataclasses.replace(cfg, levels=int(level))  # levels above `level` are not needed
    sub = scene if len(scene) <= cfg.neighbourhood.max_vehicles else neighbourhood(scene, vehicle_id, cfg)
    if scene.ego_id is not None and scene.ego_id == vehicle_id and not cfg.ego_plays:
        cfg = dataclasses.replace(cfg, ego_plays=True)  # asked for the ego's own best response
    sol = solve_levels(sub, cfg, desired_speed=desired_speed, destinations=destinations)
    return sol.policy_of(vehicle_id, int(level))


# ------------------------------------------------------------------------------------------------
# neighbourhoods and targets
# ------------------------------------------------------------------------------------------------
def neighbourhood(scene: Scene, vehicle_id: int, config: LevelKConfig | Neighbourhood | None = None) -> Scene:
    """The sub-scene a target's game is played in (see :class:`Neighbourhood`); keeps the ego id
    when the ego is in it."""
    nb = config.neighbourhood if isinstance(config, LevelKConfig) else (config or Neighbourhood())
    if vehicle_id not in scene:
        _missing(vehicle_id, scene)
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


def _check_targets(scene: Scene, targets: Sequence[int] | None) -> tuple[int, ...]:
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
    cfg = _config(config)
    if not isinstance(scene, Scene):
        raise ValueError(f"predict: expected a Scene, got {type(scene).__name__}")
    tgt = _check_targets(scene, targets)
    beliefs = beliefs or {}
    result: dict[int, TargetPrediction] = {}
    solutions: list[LevelKSolution] = []
    for sub, members in plan_games(scene, tgt, cfg):
        sol = solve_levels(
            sub, cfg, desired_speed=_restrict(desired_speed, sub), destinations=_restrict(destinations, sub)
        )
        solutions.append(sol)
        result.update(sol.target_predictions(members, [beliefs.get(t) for t in members]))
    ordered = {t: result[t] for t in tgt}
    return ScenePrediction(time=scene.time, targets=ordered), solutions


def _restrict(desired: Mapping[int, Any] | None, sub: Scene) -> dict[int, Any] | None:
    if not desired:
        return None
    return {vid: s for vid, s in desired.items() if vid in sub}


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


# ------------------------------------------------------------------------------------------------
# compiled game
# ------------------------------------------------------------------------------------------------
@njit(cache=True, nogil=True, inline="always")
def _same_float(a, b):  # pragma: no cover - compiled
    """``a`` and ``b`` are the same number, zeros' signs included (NaN is never the same)."""
    return a == b and (a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b))


def _game_kernel_py(
    veh,
    owner,
    first,
    dec,
    intent,
    start,
    parent,
    iparams,
    fparams,
    keep,
    KL,
    traj,
    LN,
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
):  # pragma: no cover - compiled
    """Algorithm 1 bottom-up for all vehicles and levels (see the module docstring)."""
    vx = veh[0]
    vy = veh[1]
    vv = veh[2]
    vdes = veh[3]
    vlen = veh[4]
    vwid = veh[5]
    lc_tau0 = veh[6]
    lc_from = veh[7]
    lc_to = veh[8]
    a_meas = veh[9]
    n_levels = iparams[0]
    steps_per_dec = iparams[1]
    n_steps = iparams[2]
    label_steps = iparams[3]
    n_lanes = iparams[4]
    by_maneuver = iparams[5] != 0
    normalise = iparams[6] != 0
    by_outcome = iparams[7] != 0
    chain = iparams[8] != 0
    reuse = iparams[9] != 0
    dt = fparams[0]
    c1 = fparams[1]
    c2 = fparams[2]
    c_d = fparams[3]
    c_p = fparams[4]
    k_v = fparams[5]
    rng = fparams[6]
    a_max = fparams[7]
    b_max = fparams[8]
    acc_shift = fparams[9]
    dec_shift = fparams[10]
    t_lc = fparams[11]
    lane_width = fparams[12]
    w_coll = fparams[13]
    w_safe = fparams[14]
    w_road = fparams[15]
    w_vel = fparams[16]
    w_mark = fparams[17]
    w_comf = fparams[18]
    env_f = fparams[19]
    env_tg = fparams[20]
    gamma = fparams[21]
    temperature = fparams[22]
    speed_change = fparams[23]
    a_w0 = fparams[24]
    a_decay = fparams[25]
    KX = keep[0]
    KY = keep[1]
    KV = keep[2]
    KVY = keep[3]
    KA = keep[4]
    X = traj[0]
    Y = traj[1]
    V = traj[2]
    VYs = scratch[0]  # lateral speed and acceleration of the level being computed
    As = scratch[1]
    cum = scratch[2]
    m = vx.shape[0]
    n_c = owner.shape[0]
    nt = n_steps + 1
    # 1. "no action" joint rollout of every vehicle
    keep_dec = np.zeros((m, 1), dtype=np.int64)
    no_x = np.zeros((0, nt))
    no_lane = np.zeros((0, nt), dtype=np.int64)
    no_len = np.zeros(0)
    rollout_kernel(
        vx, vy, vv, vdes, vlen, keep_dec, steps_per_dec, no_x, no_lane, no_x, no_len,
        np.zeros((m, 0), dtype=np.bool_), True, c1, c2, c_d, c_p, k_v, rng, a_max, b_max,
        acc_shift, dec_shift, t_lc, lane_width, dt, n_steps, KX, KY, KV, KVY, KA, KL,
        lc_tau0, lc_from, lc_to, np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64),
        a_meas, a_w0, a_decay, chain,
    )  # fmt: skip
    # candidates' initial states
    cx = np.empty(n_c)
    cy = np.empty(n_c)
    cv = np.empty(n_c)
    cdes = np.empty(n_c)
    clen = np.empty(n_c)
    cwid = np.empty(n_c)
    ctau = np.empty(n_c)
    cfrom = np.empty(n_c)
    cto = np.empty(n_c)
    ca0 = np.empty(n_c)
    excl = np.zeros((n_c, m), dtype=np.bool_)
    for c in range(n_c):
        i = owner[c]
        cx[c] = vx[i]
        cy[c] = vy[i]
        cv[c] = vv[i]
        cdes[c] = vdes[i]
        clen[c] = vlen[i]
        cwid[c] = vwid[i]
        ctau[c] = lc_tau0[i]
        cfrom[c] = lc_from[i]
        cto[c] = lc_to[i]
        ca0[c] = a_meas[i]
        excl[c, i] = True
    ox = np.empty((m, nt))
    oy = np.empty((m, nt))
    ov = np.empty((m, nt))
    olane = np.empty((m, nt), dtype=np.int64)
    exps = np.empty(n_c)
    lab_val = np.empty(5)
    lab_sum = np.empty(5)
    lab_w = np.empty(5)
    for lev in range(n_levels):
        # the others' tracks: "no action" for level 0, their level-(k−1) best responses above
        if lev == 0:
            ox[:, :] = KX
            oy[:, :] = KY
            ov[:, :] = KV
            olane[:, :] = KL
        else:
            same = True
            for i in range(m):
                b = best[lev - 1, i]
                for s in range(nt):
                    if same and not (
                        _same_float(X[lev - 1, b, s], ox[i, s])
                        and _same_float(Y[lev - 1, b, s], oy[i, s])
                        and _same_float(V[lev - 1, b, s], ov[i, s])
                        and LN[lev - 1, b, s] == olane[i, s]
                    ):
                        same = False
                    ox[i, s] = X[lev - 1, b, s]
                    oy[i, s] = Y[lev - 1, b, s]
                    ov[i, s] = V[lev - 1, b, s]
                    olane[i, s] = LN[lev - 1, b, s]
            if same and reuse:
                # every track is bit for bit the one level k−1 played against (the best responses
                # reproduce the tracks: a fixed point, common above level 1): its rollouts, values,
                # labels and responses are those of level k−1, since nothing else depends on the level
                X[lev] = X[lev - 1]
                Y[lev] = Y[lev - 1]
                V[lev] = V[lev - 1]
                LN[lev] = LN[lev - 1]
                values[lev] = values[lev - 1]
                labels[lev] = labels[lev - 1]
                probs[lev] = probs[lev - 1]
                man_probs[lev] = man_probs[lev - 1]
                best[lev] = best[lev - 1]
                continue
        Xl = X[lev]
        Yl = Y[lev]
        Vl = V[lev]
        Al = As
        Ll = LN[lev]
        rollout_kernel(
            cx, cy, cv, cdes, clen, dec, steps_per_dec, ox, olane, ov, vlen, excl, False,
            c1, c2, c_d, c_p, k_v, rng, a_max, b_max, acc_shift, dec_shift, t_lc, lane_width, dt,
            n_steps, Xl, Yl, Vl, VYs, Al, Ll, ctau, cfrom, cto, start, parent, ca0, a_w0, a_decay, chain,
        )  # fmt: skip
        vals = values[lev]
        _values_kernel(
            Xl, Yl, Vl, Al, owner, clen, cwid, cdes,
            np.ascontiguousarray(ox.T), np.ascontiguousarray(oy.T), np.ascontiguousarray(ov.T),
            vlen, vwid, n_lanes, lane_width, w_coll, w_safe, w_road, w_vel, w_mark, w_comf,
            env_f, env_tg, gamma, normalise, start, parent, cum, vals, b_lo, b_hi, has_bounds, leave_t,
        )  # fmt: skip
        # labels: a lane crossing within the label horizon, else the speed change over it (outcome)
        # or the policy's intent
        for c in range(n_c):
            lab = -1
            l0 = Ll[c, 0]
            for s in range(1, label_steps + 1):
                if Ll[c, s] != l0:
                    lab = 3 if Ll[c, s] > l0 else 4
                    break
            if lab < 0:
                if by_outcome:
                    dv = Vl[c, label_steps] - Vl[c, 0]
                    lab = 1 if dv >= speed_change else (2 if dv <= -speed_change else 0)
                else:
                    lab = intent[c]
            labels[lev, c] = lab
        # best responses and quantal responses, vehicle by vehicle
        for i in range(m):
            s0 = first[i]
            s1 = first[i + 1]
            b = s0
            for c in range(s0 + 1, s1):
                if vals[c] > vals[b]:
                    b = c
            best[lev, i] = b
            for j in range(5):
                man_probs[lev, i, j] = 0.0
            if by_maneuver:
                for j in range(5):
                    lab_val[j] = -np.inf
                    lab_sum[j] = 0.0
                for c in range(s0, s1):
                    j = labels[lev, c]
                    if vals[c] > lab_val[j]:
                        lab_val[j] = vals[c]
                top = vals[b]
                total = 0.0
                for j in range(5):
                    if lab_val[j] > -np.inf:
                        lab_w[j] = np.exp((lab_val[j] - top) / temperature)
                    else:
                        lab_w[j] = 0.0
                    total += lab_w[j]
                for j in range(5):
                    man_probs[lev, i, j] = lab_w[j] / total
                for c in range(s0, s1):
                    j = labels[lev, c]
                    exps[c] = np.exp((vals[c] - lab_val[j]) / temperature)
                    lab_sum[j] += exps[c]
                for c in range(s0, s1):
                    j = labels[lev, c]
                    probs[lev, c] = man_probs[lev, i, j] * exps[c] / lab_sum[j]
            else:
                top = vals[b]
                total = 0.0
                for c in range(s0, s1):
                    exps[c] = np.exp((vals[c] - top) / temperature)
                    total += exps[c]
                for c in range(s0, s1):
                    probs[lev, c] = exps[c] / total
                    man_probs[lev, i, labels[lev, c]] += probs[lev, c]


@njit(cache=True, nogil=True)
def _targets_kernel(
    p_level,
    rows,
    first,
    probabilities,
    labels,
    man_probs,
    X,
    Y,
    V,
    LN,
    widths,
    ego_lo,
    ego_hi,
    min_overlap,
    min_prob,
    probs,
    h_label,
    seq_cand,
    hx,
    hy,
    hv,
    hlane,
    hocc,
):  # pragma: no cover - compiled
    """Eqs. 3–4 and the hypotheses of ``n`` targets (see :meth:`LevelKSolution.target_predictions`).

    Per target: ``probs = Σ_k P(k)·p^k``; maneuvers in decreasing probability (ties in label order)
    get a hypothesis while fewer than ``H`` are taken and, after the first, their probability is at
    least ``min_prob``; each hypothesis is the most probable (level, candidate) with that label, its
    rollout copied out with its ego-lane occupancy (the body overlaps ``[ego_lo, ego_hi]`` by more than
    ``min_overlap``, as ``vehicle_models.roles.lane_occupancy``). ``h_label`` is −1 past the last one.
    """
    n, L = p_level.shape
    H = h_label.shape[1]
    nt = X.shape[2]
    has_ego = ego_lo == ego_lo  # NaN bounds: the scene has no ego
    rep_l = np.empty(5, dtype=np.int64)
    rep_c = np.empty(5, dtype=np.int64)
    rep_w = np.empty(5)
    taken = np.zeros(5, dtype=np.bool_)
    for t in range(n):
        i = rows[t]
        total = 0.0
        for j in range(5):
            acc = 0.0
            for k in range(L):
                acc += p_level[t, k] * man_probs[k, i, j]
            if acc < 0.0:
                acc = 0.0
            probs[t, j] = acc
            total += acc
        for j in range(5):
            probs[t, j] /= total
            rep_w[j] = -1.0
            rep_l[j] = -1
            rep_c[j] = -1
            taken[j] = False
        best_w = -1.0
        seq_cand[t] = first[i]
        for k in range(L):
            for c in range(first[i], first[i + 1]):
                w = p_level[t, k] * probabilities[k, c]
                j = labels[k, c]
                if w > rep_w[j]:
                    rep_w[j] = w
                    rep_l[j] = k
                    rep_c[j] = c
                if w > best_w:
                    best_w = w
                    seq_cand[t] = c
        n_h = 0
        for rank in range(5):
            # the most probable maneuver not yet considered (first in label order on ties)
            j_best = -1
            for j in range(5):
                if not taken[j] and (j_best < 0 or probs[t, j] > probs[t, j_best]):
                    j_best = j
            taken[j_best] = True
            pj = probs[t, j_best]
            if n_h >= H or pj <= 0.0 or (rank > 0 and pj < min_prob):
                break
            if rep_c[j_best] < 0:
                continue  # no candidate carries this maneuver
            k = rep_l[j_best]
            c = rep_c[j_best]
            half = 0.5 * widths[t]
            for s in range(nt):
                y = Y[k, c, s]
                hx[t, n_h, s] = X[k, c, s]
                hy[t, n_h, s] = y
                hv[t, n_h, s] = V[k, c, s]
                hlane[t, n_h, s] = LN[k, c, s]
                if has_ego:
                    hocc[t, n_h, s] = min(y + half, ego_hi) - max(y - half, ego_lo) > min_overlap
                else:
                    hocc[t, n_h, s] = False
            h_label[t, n_h] = j_best
            n_h += 1
        for h in range(n_h, H):
            h_label[t, h] = -1


def _dependency_tag() -> str:
    """Hash of the compiled code the game and set-up kernels call in other modules.

    numba caches a compiled function keyed on its *own* source file only: after a change to the
    rollout or lane-change kernels (vehicle_models/maneuvers.py) or the reward kernel, a cached game
    (or set-up) kernel would keep running the old code. Naming the kernels after a hash of those
    files gives each version its own cache entry.
    """
    import hashlib

    from prediction import reward as _reward_module
    from vehicle_models import maneuvers as _maneuvers_module

    h = hashlib.sha1()
    for module in (_maneuvers_module, _reward_module):
        try:
            with open(module.__file__, "rb") as fh:
                h.update(fh.read())
        except OSError:  # pragma: no cover - sources always ship with the package
            h.update(module.__name__.encode())
    return h.hexdigest()[:12]


_TAG = _dependency_tag()
_game_kernel_py.__qualname__ = _game_kernel_py.__name__ = f"_game_kernel_{_TAG}"
_game_kernel = njit(cache=True, nogil=True, error_model="numpy")(_game_kernel_py)
_setup_kernel_py.__qualname__ = _setup_kernel_py.__name__ = f"_setup_kernel_{_TAG}"
_setup_kernel = njit(cache=True, nogil=True)(_setup_kernel_py)


def _quantile_linear(values: Sequence[float], q: float) -> float:
    """``np.quantile(values, q)`` (its default ``"linear"`` method, with NumPy's arithmetic, so the
    same number) for a short list of floats, without NumPy's per-call overhead; NaN if any is NaN."""
    s = sorted(float(v) for v in values)
    if any(v != v for v in s):
        if not 0.0 <= q <= 1.0:
            raise ValueError(f"_quantile_linear: need q in [0, 1], got {q!r}")
        return math.nan
    return _quantile_sorted(s, q)


def _quantile_sorted(s: Sequence[float], q: float) -> float:
    """:func:`_quantile_linear` of values already sorted (no NaN)."""
    if not s or not 0.0 <= q <= 1.0:
        raise ValueError(f"_quantile_linear: need values and q in [0, 1], got {len(s)} values, q={q!r}")
    n = len(s)
    vi = (n - 1) * q
    if vi >= n - 1:
        return s[-1]
    lo = math.floor(vi)
    a, b = s[lo], s[lo + 1]
    g = vi - lo
    d = b - a
    return b - d * (1.0 - g) if g >= 0.5 else a + d * g


# ------------------------------------------------------------------------------------------------
# the online predictor
# ------------------------------------------------------------------------------------------------
class LevelKPredictor:
    """The level-k predictor (role :class:`vehicle_models.roles.Predictor`): built once, then each
    cycle :meth:`predict` takes the newly measured scene, updates the beliefs over driver levels
    (eqs. 6–8) and returns the prediction (eqs. 3–4) of the targets.

    Per cycle: (1) every vehicle of the scene with an anchored prediction old enough is compared with
    its measured state and its belief updated (:class:`~prediction.belief.BeliefTracker`); (2) the
    games are solved (:func:`plan_games`: one on the ego's neighbourhood, or one per target
    neighbourhood without an ego); (3) each target's prediction weighs its levels by its belief;
    (4) every vehicle of the games without a pending anchor gets one from this cycle's levels.

    ``last_solutions`` holds this cycle's solved games until the next call (their memory is reused).
    Scenes must come in time order for the beliefs to mean anything; a scene earlier than the last
    one drops the pending anchors (a replay restarted), :meth:`reset` forgets everything.
    """

    def __init__(self, config: LevelKConfig | None = None) -> None:
        from prediction.belief import BeliefTracker

        self.config = cfg = _config(config)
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
                recent[i] = _quantile_sorted(ranked, dcfg.quantile)  # (speeds are finite: VehicleState)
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
        tgt = _check_targets(scene, targets)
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
                desired_speed=_restrict(desired_speed, sub),
                workspace=ws,
                destinations=_restrict(destinations, sub),
                lateral_speed=_restrict(lateral, sub),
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
