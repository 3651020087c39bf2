"""Deprecated: :mod:`prediction.reward` moved to :mod:`prediction.levelk.reward`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.levelk.reward import (
    ACCEL_REF,
    DesiredSpeedConfig,
    DesiredSpeedMode,
    RewardConfig,
    desired_speeds,
    discount_weights,
    horizon_values,
    leave_times,
    observed_desired_speeds,
    reward_parameters,
    state_rewards,
    values_kernel,
)

__all__ = [
    "ACCEL_REF",
    "DesiredSpeedConfig",
    "DesiredSpeedMode",
    "RewardConfig",
    "desired_speeds",
    "discount_weights",
    "horizon_values",
    "leave_times",
    "observed_desired_speeds",
    "reward_parameters",
    "state_rewards",
    "values_kernel",
]

warnings.warn(
    "prediction.reward is deprecated; import from prediction.levelk.reward", DeprecationWarning, stacklevel=2
)
