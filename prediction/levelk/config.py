"""Configuration of the level-k predictor: :class:`LevelKConfig` and its parts, TOML loading.

Every default is explained in the package docstring (:mod:`prediction.levelk`) or in the docstring of
the module the part belongs to (policies, reward, belief).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from prediction.levelk.belief import BeliefConfig
from prediction.levelk.policies import PolicyFamily, build_policies
from prediction.levelk.reward import DesiredSpeedConfig, RewardConfig
from vehicle_models.config import dataclass_from_mapping, load_toml, require
from vehicle_models.maneuvers import MANEUVER_LABELS, CarFollowingParams, ManeuverParams

__all__ = [
    "N_MANEUVERS",
    "Aggregation",
    "Labelling",
    "LevelKConfig",
    "Neighbourhood",
    "load_config",
    "resolve_config",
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
        :class:`~prediction.levelk.reward.RewardConfig`). 0.2: a maneuver worth 0.2 less is e times less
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
        (:class:`~prediction.levelk.reward.DesiredSpeedConfig`).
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
        ±1 m/s over 3 s of the labels, as :class:`prediction.data.labels.SequenceConfig`).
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


def resolve_config(config: LevelKConfig | None) -> LevelKConfig:
    """``config`` (checked to be a :class:`LevelKConfig`), or the default configuration (built once)."""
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
