"""The SUMO suite's old import path: the module is :mod:`scenarios.sumo.suite` now. The project
imports it from there; this re-export keeps users' imports working (deprecated: it warns)."""

import warnings

from scenarios.sumo.suite import *  # noqa: F403
from scenarios.sumo.suite import __all__  # noqa: F401

warnings.warn(
    "scenarios.sumo_suite is deprecated; import from scenarios.sumo.suite", DeprecationWarning, stacklevel=2
)
