"""Deprecated: :mod:`prediction.features` moved to :mod:`prediction.data.features`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.data.features import (
    FEATURE_NAMES,
    MAX_LANES_COUNTED,
    MAX_T_IN_LANE,
    NEIGHBOURHOOD_LENGTH,
    NEIGHBOURHOOD_WIDTH,
    FeatureConfig,
    causal_savgol,
    latest_motion_features,
    motion_features,
    neighbourhood,
    resample,
    track_features,
)

__all__ = [
    "FEATURE_NAMES",
    "MAX_LANES_COUNTED",
    "MAX_T_IN_LANE",
    "NEIGHBOURHOOD_LENGTH",
    "NEIGHBOURHOOD_WIDTH",
    "FeatureConfig",
    "causal_savgol",
    "latest_motion_features",
    "motion_features",
    "neighbourhood",
    "resample",
    "track_features",
]

warnings.warn(
    "prediction.features is deprecated; import from prediction.data.features",
    DeprecationWarning,
    stacklevel=2,
)
