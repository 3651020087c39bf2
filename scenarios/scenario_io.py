"""Deprecated: scenario files are read and written by :mod:`scenarios.spec` (``scenarios.spec.io``),
real-traffic replay scenarios built by :func:`scenarios.traffic.replay_scenarios`.

``from scenarios.scenario_io import load_scenarios, write_scenarios`` keeps working (with a
``DeprecationWarning``); new code imports the same names from :mod:`scenarios.spec` (and
``replay_scenarios`` from :mod:`scenarios.traffic`).
"""

import warnings

from scenarios.spec import (
    DEFAULT_SUITE_FILE,
    FORMAT,
    VERSION,
    check_unique_titles,
    load_default_suite,
    load_scenarios,
    parse_scenarios,
    scenarios_to_toml,
    write_scenarios,
)
from scenarios.traffic import PAIRS_FILE, REPLAY_MIN_GAP, REPLAY_MIN_TIME_GAP, replay_scenarios

warnings.warn(
    "scenarios.scenario_io is deprecated; import from scenarios.spec (replay_scenarios: scenarios.traffic)",
    DeprecationWarning,
    stacklevel=2,
)

__all__ = [
    "DEFAULT_SUITE_FILE",
    "FORMAT",
    "PAIRS_FILE",
    "REPLAY_MIN_GAP",
    "REPLAY_MIN_TIME_GAP",
    "VERSION",
    "check_unique_titles",
    "load_default_suite",
    "load_scenarios",
    "parse_scenarios",
    "replay_scenarios",
    "scenarios_to_toml",
    "write_scenarios",
]
