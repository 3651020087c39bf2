"""Deprecated: :mod:`prediction.tracks` moved to :mod:`prediction.data.tracks`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.data.tracks import (
    Track,
    TrackSet,
)

__all__ = ["Track", "TrackSet"]

warnings.warn(
    "prediction.tracks is deprecated; import from prediction.data.tracks", DeprecationWarning, stacklevel=2
)
