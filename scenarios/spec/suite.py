"""The product's default scenario suite.

The default suite is read from the package file ``scenarios/data/default_suite.toml`` (the TOML
format is documented in ``docs/evaluation.md`` and in :mod:`scenarios.spec.io`), so the product's own
suite and a user's ``--suite FILE`` go through the same strict loader.
"""

from __future__ import annotations

from importlib import resources

from scenarios.spec.io import load_scenarios
from scenarios.spec.scenario import Scenario

__all__ = ["DEFAULT_SUITE_FILE", "default_suite", "load_default_suite"]

DEFAULT_SUITE_FILE = "default_suite.toml"


def load_default_suite() -> tuple[Scenario, ...]:
    """The default suite shipped as package data (``scenarios/data/default_suite.toml``)."""
    ref = resources.files("scenarios").joinpath("data", DEFAULT_SUITE_FILE)
    with resources.as_file(ref) as path:
        return load_scenarios(path)


def default_suite() -> tuple[Scenario, ...]:
    """The product's default suite (``scenarios/data/default_suite.toml``), without real-data replay."""
    return load_default_suite()
