"""Deprecated: :mod:`prediction.labels` moved to :mod:`prediction.data.labels`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.data.labels import (
    LABEL_SPEED_WINDOW_S,
    MANEUVER_LABELS,
    NO_LABEL,
    PATTERNS,
    REPORT_HORIZONS,
    SEQUENCE_HORIZONS,
    LabelConfig,
    LaneChange,
    SequenceConfig,
    TrackLabels,
    label_names,
    label_samples,
    label_speed,
    lane_change_events,
    lateral_pattern,
    pattern_class,
    sequence_tokens,
)

__all__ = [
    "LABEL_SPEED_WINDOW_S",
    "MANEUVER_LABELS",
    "NO_LABEL",
    "PATTERNS",
    "REPORT_HORIZONS",
    "SEQUENCE_HORIZONS",
    "LabelConfig",
    "LaneChange",
    "SequenceConfig",
    "TrackLabels",
    "label_names",
    "label_samples",
    "label_speed",
    "lane_change_events",
    "lateral_pattern",
    "pattern_class",
    "sequence_tokens",
]

warnings.warn(
    "prediction.labels is deprecated; import from prediction.data.labels", DeprecationWarning, stacklevel=2
)
