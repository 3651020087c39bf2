"""Deprecated: :mod:`prediction.ngsim` moved to :mod:`prediction.data.ngsim`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.data.ngsim import (
    ASSUMED_LENGTH,
    ASSUMED_WIDTH,
    KNOWN_UNITS,
    MAX_VEHICLES_PER_SCENE,
    NGSIM_COLUMNS,
    NGSIM_LANE_WIDTH,
    NGSIM_SPEED_LIMIT,
    OPTIONAL,
    REQUIRED,
    NgsimOptions,
    load_ngsim_csv,
    load_ngsim_csv_all,
    write_ngsim_csv,
)

__all__ = [
    "ASSUMED_LENGTH",
    "ASSUMED_WIDTH",
    "KNOWN_UNITS",
    "MAX_VEHICLES_PER_SCENE",
    "NGSIM_COLUMNS",
    "NGSIM_LANE_WIDTH",
    "NGSIM_SPEED_LIMIT",
    "OPTIONAL",
    "REQUIRED",
    "NgsimOptions",
    "load_ngsim_csv",
    "load_ngsim_csv_all",
    "write_ngsim_csv",
]

warnings.warn(
    "prediction.ngsim is deprecated; import from prediction.data.ngsim", DeprecationWarning, stacklevel=2
)
