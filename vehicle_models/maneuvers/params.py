"""Parameters of the maneuver models: the action set, car following, maneuvers.

:class:`Maneuver` gives the seed's five maneuvers (integer codes used in decision arrays, labels in
:data:`MANEUVER_LABELS`); :class:`CarFollowingParams` the seed's car-following law and a human
driver's comfort limits; :class:`ManeuverParams` what the maneuver models add on top (lane-change
duration, accelerate/decelerate shifts, the measured-acceleration memory, chained lane changes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

from vehicle_models.config import require

__all__ = ["MANEUVER_LABELS", "CarFollowingParams", "KernelModelArgs", "Maneuver", "ManeuverParams"]


class Maneuver(IntEnum):
    """The seed's action set. Integer codes are used in decision arrays."""

    KEEP = 0
    ACCELERATE = 1
    DECELERATE = 2
    LEFT = 3
    RIGHT = 4

    @property
    def label(self) -> str:
        return MANEUVER_LABELS[self]

    @classmethod
    def from_label(cls, label: str) -> Maneuver:
        try:
            return cls(MANEUVER_LABELS.index(label))
        except ValueError:
            raise ValueError(f"unknown maneuver {label!r}; one of {', '.join(MANEUVER_LABELS)}") from None


MANEUVER_LABELS: tuple[str, ...] = ("keep", "accelerate", "decelerate", "left", "right")


@dataclass(frozen=True)
class CarFollowingParams:
    """Parameters of the seed's car-following law and the comfort limits of a human driver.

    Defaults: ``c1, c2, c_d, c_p`` are the project's calibration on the NGSIM I-80 leader/follower
    pairs (``../shared/data/ngsim_i80_pairs``, 121 pairs, congested 4:00–4:15 pm traffic): ``levelk-acc
    calibrate --pairs pairs.csv`` (split 85 training / 36 held-back pairs, seed 0) fitted them by
    simulating each follower against its recorded leader; spacing RMSE on the held-back pairs 5.03 m
    (whole 30–74 s pairs) against 5.47 m for the literature start values (2.0, 1.2, 0.1, 0.5) and
    107.5 m for a constant-speed follower. Over 5 s windows of the held-back pairs (the prediction
    horizon) these values give 2.03 m, the start values 1.88 m, constant speed 3.85 m; a fit on 5 s
    windows (``--fit-window 5``: c2 = 1.37, c_d = 0.056, c_p = 0.50) gives 1.62 m there but 5.18 m on
    whole pairs (docs/prediction_eval.md). ``c1`` sits at its lower bound of 1 m (a driver never aims
    to touch the leader). The other fields are typical literature values.
    """

    c1: float = 1.0  # m, standstill gap (calibrated, at its 1 m bound)
    c2: float = 1.49  # s, time-gap term of d_ref (calibrated)
    c_d: float = 0.157  # 1/s², gain on the gap error (calibrated)
    c_p: float = 0.575  # 1/s, gain on the speed difference (calibrated)
    k_v: float = 0.3  # 1/s, free-road speed-keeping gain
    interaction_range: float = 120.0  # m, leaders farther than this are ignored
    max_accel: float = 2.0  # m/s², comfort acceleration limit
    max_decel: float = 4.0  # m/s², comfort deceleration limit (positive)

    def __post_init__(self) -> None:
        for name in ("c2", "c_d", "c_p", "interaction_range", "max_accel", "max_decel"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, "CarFollowingParams", name, f"positive, got {value}")
        for name in ("c1", "k_v"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, "CarFollowingParams", name, f"≥ 0, got {value}")


@dataclass(frozen=True)
class ManeuverParams:
    """Parameters of the maneuver models on top of car following.

    ``accel_memory`` (s): a rollout starts from the vehicle's *measured* acceleration ``a_meas`` and
    relaxes toward the model's: ``a(t) = w(t)·a_meas + (1 − w(t))·a_model(t)``, ``w(t) = e^(−t/τ)``,
    before the accelerate/decelerate shift and the comfort clip. A driver braking now keeps braking
    for a while instead of jumping to the model's acceleration (the model does not see why it brakes:
    a leader beyond the sensors, a red light, a merge). 0 ignores ``a_meas``. The default, 2 s, was
    chosen with the level-k predictor on the training splits of the real data (I-80 minutes 0–7,
    US-101 maps 1, 2, 5–9; docs/study.md): mean of balanced accuracy and macro-F1, I-80 / US-101,
    0.350 / 0.340 (τ = 0; without lane_end_lookahead), 0.389 / 0.358 (1 s), 0.402 / 0.382 (2 s),
    0.412 / 0.377 (3 s) with the observed desired speed (3 s is not better on both roads). It applies
    only where the caller
    passes the measured acceleration (:func:`rollout`'s ``initial_acceleration``; the level-k game
    does), so rollouts that do not know it are unchanged.

    ``chain_lane_changes``: a left (right) decision while a left (right) lane change is in progress
    extends it by one more lane — a double lane change — instead of being ignored. The profile is
    re-timed so that the lateral position and speed stay continuous: the quintic from the original
    start toward the new target, at the progress ``τ'`` where it has the current position and with the
    duration that gives the current lateral speed (bounded to ``[1, 2]×`` the one-lane duration).
    """

    lane_change_duration: float = 4.5  # s
    accel_shift: float = 1.0  # m/s², added to the reference by `accelerate`
    decel_shift: float = 1.0  # m/s², subtracted by `decelerate`
    accel_memory: float = 2.0  # s, time constant of the measured initial acceleration (0: not used)
    chain_lane_changes: bool = False  # a same-direction lane change during one extends it by a lane

    def __post_init__(self) -> None:
        for name in ("lane_change_duration", "accel_shift", "decel_shift"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, "ManeuverParams", name, f"positive, got {value}")
        require(
            math.isfinite(self.accel_memory) and 0 <= self.accel_memory <= 30,
            "ManeuverParams",
            "accel_memory",
            f"in [0, 30] s, got {self.accel_memory}",
        )

    def accel_blend(self, dt: float) -> tuple[float, float]:
        """``(w0, decay)`` of the initial-acceleration blend for a rollout step ``dt`` (s): the weight of
        the measured acceleration is ``w0·decay^k`` at step ``k`` (``w0 = 0``: not used)."""
        if self.accel_memory <= 0:
            return 0.0, 0.0
        return 1.0, math.exp(-dt / self.accel_memory)


class KernelModelArgs(NamedTuple):
    """The model parameters of the compiled rollout, built in one place: the twelve consecutive
    arguments ``c1 … width`` of :func:`~vehicle_models.maneuvers.rollout.rollout_kernel`, in its
    order. Pass them as ``*KernelModelArgs.of(cf, mp, lane_width)``; the values are the parameter
    objects' own (not converted)."""

    c1: float  # m, standstill gap
    c2: float  # s, time-gap term of d_ref
    c_d: float  # 1/s², gain on the gap error
    c_p: float  # 1/s, gain on the speed difference
    k_v: float  # 1/s, free-road speed-keeping gain
    interaction_range: float  # m
    max_accel: float  # m/s²
    max_decel: float  # m/s², positive
    accel_shift: float  # m/s²
    decel_shift: float  # m/s²
    lane_change_duration: float  # s
    lane_width: float  # m

    @classmethod
    def of(cls, cf: CarFollowingParams, mp: ManeuverParams, lane_width: float) -> KernelModelArgs:
        """The arguments for car-following parameters ``cf``, maneuver parameters ``mp`` and a road's
        ``lane_width`` (m)."""
        return cls(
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
            lane_width,
        )
