"""The seed's five parametrised maneuver models D_j(s_start, t), vectorised.

Maneuvers: ``accelerate``, ``decelerate``, ``left`` (lane change), ``right`` (lane change) and
``keep`` ("no action"). Each is a model of how a vehicle moves once it has chosen the maneuver: the
seed's car-following law toward the vehicle it will follow (for a lane change, the leader in the
target lane) with a free-road term, and the quintic minimum-jerk lateral profile for lane changes.
``T_lc`` defaults to 4.5 s (reported means are 4.6 s and 6.3 s).

Where things are:

* :mod:`~vehicle_models.maneuvers.params` — :class:`Maneuver` codes and :data:`MANEUVER_LABELS`,
  :class:`CarFollowingParams`, :class:`ManeuverParams`;
* :mod:`~vehicle_models.maneuvers.laws` — the laws written once (car following, the quintic), as
  plain functions that also work on CasADi symbols and as compiled twins the kernels call;
* :mod:`~vehicle_models.maneuvers.lane_change` — lane changes in progress
  (:class:`LaneChangeState`, :func:`infer_lane_change`, chaining);
* :mod:`~vehicle_models.maneuvers.rollout` — :func:`rollout` of many candidate policies and its
  compiled :func:`rollout_kernel`.

Compiled callers in other modules (the level-k game) inline these kernels: name their cache after
:func:`vehicle_models.compiled.source_tag` of this package so that a change here recompiles them.
"""

from vehicle_models.maneuvers.lane_change import LaneChangeState, infer_lane_change
from vehicle_models.maneuvers.lane_change import lane_change_kernel as lane_change_kernel
from vehicle_models.maneuvers.laws import (
    car_following_acceleration,
    desired_gap,
    quintic_profile,
)
from vehicle_models.maneuvers.laws import quintic_progress as quintic_progress
from vehicle_models.maneuvers.params import (
    MANEUVER_LABELS,
    CarFollowingParams,
    KernelModelArgs,
    Maneuver,
    ManeuverParams,
)
from vehicle_models.maneuvers.rollout import OtherTracks, RolloutResult, rollout, rollout_kernel

__all__ = [
    "MANEUVER_LABELS",
    "CarFollowingParams",
    "KernelModelArgs",
    "LaneChangeState",
    "Maneuver",
    "ManeuverParams",
    "OtherTracks",
    "RolloutResult",
    "car_following_acceleration",
    "desired_gap",
    "infer_lane_change",
    "quintic_profile",
    "rollout",
    "rollout_kernel",
]
# ``lane_change_kernel`` (the level-k set-up kernel's lane-change inference) and ``quintic_progress``
# (the quintic's inverse) are importable from here too, outside ``__all__`` as before the split
