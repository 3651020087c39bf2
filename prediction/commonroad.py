"""Deprecated: :mod:`prediction.commonroad` moved to :mod:`prediction.data.commonroad`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.data.commonroad import (
    MAX_VEHICLES_PER_SCENE,
    CommonRoadOptions,
    load_commonroad_xml,
)

__all__ = ["MAX_VEHICLES_PER_SCENE", "CommonRoadOptions", "load_commonroad_xml"]

warnings.warn(
    "prediction.commonroad is deprecated; import from prediction.data.commonroad",
    DeprecationWarning,
    stacklevel=2,
)
