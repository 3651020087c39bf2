"""Deprecated: :mod:`prediction.packaging` moved to :mod:`prediction.data.packaging`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.data.packaging import (
    FEATURE_NAMES,
    MAX_SAMPLE_BYTES,
    NEIGHBOUR_FIELDS,
    NEIGHBOURHOOD_LENGTH,
    NEIGHBOURHOOD_WIDTH,
    SCHEMA,
    SCHEMA_VERSION,
    EgoSample,
    ego_samples,
    package,
    package_trackset,
    read_ego_sample,
    set_folder_name,
    to_json,
)

__all__ = [
    "FEATURE_NAMES",
    "MAX_SAMPLE_BYTES",
    "NEIGHBOURHOOD_LENGTH",
    "NEIGHBOURHOOD_WIDTH",
    "NEIGHBOUR_FIELDS",
    "SCHEMA",
    "SCHEMA_VERSION",
    "EgoSample",
    "ego_samples",
    "package",
    "package_trackset",
    "read_ego_sample",
    "set_folder_name",
    "to_json",
]

warnings.warn(
    "prediction.packaging is deprecated; import from prediction.data.packaging",
    DeprecationWarning,
    stacklevel=2,
)
