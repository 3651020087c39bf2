"""The SUMO suite's old import path: the module is :mod:`scenarios.sumo.suite` now (this re-export
stays until every import has moved; it is not deprecated yet because the project's own modules still
use it)."""

from scenarios.sumo.suite import *  # noqa: F403
from scenarios.sumo.suite import __all__  # noqa: F401
