"""Deprecated: :mod:`prediction.policies` moved to :mod:`prediction.levelk.policies`.

This module re-exports the public names of the new one and warns once at import."""

import warnings

from prediction.levelk.policies import (
    MANEUVER_LABELS,
    MAX_POLICIES,
    FamilyKind,
    PolicyFamily,
    PolicySet,
    build_policies,
)

__all__ = ["MANEUVER_LABELS", "MAX_POLICIES", "FamilyKind", "PolicyFamily", "PolicySet", "build_policies"]

warnings.warn(
    "prediction.policies is deprecated; import from prediction.levelk.policies",
    DeprecationWarning,
    stacklevel=2,
)
