"""Deprecated: :mod:`prediction.scene_io` moved to :mod:`prediction.data.scene_io`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.data.scene_io import (
    FORMAT,
    MAX_SCENE_BYTES,
    MAX_VEHICLES,
    VERSION,
    SceneFile,
    SceneFileError,
    load_scene,
    prediction_to_mapping,
    road_from_mapping,
    road_to_mapping,
    save_scene,
    scene_from_mapping,
    scene_to_mapping,
)

__all__ = [
    "FORMAT",
    "MAX_SCENE_BYTES",
    "MAX_VEHICLES",
    "VERSION",
    "SceneFile",
    "SceneFileError",
    "load_scene",
    "prediction_to_mapping",
    "road_from_mapping",
    "road_to_mapping",
    "save_scene",
    "scene_from_mapping",
    "scene_to_mapping",
]

warnings.warn(
    "prediction.scene_io is deprecated; import from prediction.data.scene_io",
    DeprecationWarning,
    stacklevel=2,
)
