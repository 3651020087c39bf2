"""Deprecated: :mod:`prediction.belief` moved to :mod:`prediction.levelk.belief`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.levelk.belief import (
    Anchor,
    BeliefConfig,
    BeliefMode,
    BeliefTracker,
    BeliefUpdate,
    level_distances,
    level_spread,
    update_belief,
    update_beliefs,
)

__all__ = [
    "Anchor",
    "BeliefConfig",
    "BeliefMode",
    "BeliefTracker",
    "BeliefUpdate",
    "level_distances",
    "level_spread",
    "update_belief",
    "update_beliefs",
]

warnings.warn(
    "prediction.belief is deprecated; import from prediction.levelk.belief", DeprecationWarning, stacklevel=2
)
