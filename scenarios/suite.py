"""Deprecated: the scenario records and the default suite moved to :mod:`scenarios.spec`.

``from scenarios.suite import Scenario, default_suite`` keeps working (with a ``DeprecationWarning``);
new code imports the same names from :mod:`scenarios.spec`.
"""

import warnings

from scenarios.spec import (
    DRIVER_KINDS,
    EGO_ID,
    EVENT_KINDS,
    MAX_LANES,
    MAX_VEHICLES,
    EgoSpec,
    EventSpec,
    MergeSpec,
    RandomTrafficSpec,
    ReplaySpec,
    RoadSpec,
    Scenario,
    VehicleSpec,
    default_suite,
    scenario_road,
    slug,
)

warnings.warn("scenarios.suite is deprecated; import from scenarios.spec", DeprecationWarning, stacklevel=2)

__all__ = [
    "DRIVER_KINDS",
    "EGO_ID",
    "EVENT_KINDS",
    "MAX_LANES",
    "MAX_VEHICLES",
    "EgoSpec",
    "EventSpec",
    "MergeSpec",
    "RandomTrafficSpec",
    "ReplaySpec",
    "RoadSpec",
    "Scenario",
    "VehicleSpec",
    "default_suite",
    "scenario_road",
    "slug",
]
