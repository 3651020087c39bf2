"""Deprecated: :mod:`prediction.dataset` moved to :mod:`prediction.data.dataset`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.data.dataset import (
    SampleTable,
    build_samples,
)

__all__ = ["SampleTable", "build_samples"]

warnings.warn(
    "prediction.dataset is deprecated; import from prediction.data.dataset", DeprecationWarning, stacklevel=2
)
