"""Deprecated: the SUMO evaluation is ``scenarios.evaluate.evaluate(..., simulator="sumo")``; its fuel
figures are in :mod:`scenarios.campaign.sumo_fuel`, its report section in :mod:`scenarios.report.sumo`."""

import argparse
import warnings
from typing import Any

from scenarios.campaign.sumo_fuel import SUMO_COLUMNS, add_sumo_fuel_fields, sumo_fuel_summary
from scenarios.evaluate import EvaluationResult, evaluate_command
from scenarios.report.sumo import sumo_summary_markdown

warnings.warn(
    "scenarios.sumo_report is deprecated; import from scenarios.campaign.sumo_fuel, scenarios.report.sumo "
    'or use scenarios.evaluate.evaluate(..., simulator="sumo")',
    DeprecationWarning,
    stacklevel=2,
)

__all__ = [
    "SUMO_COLUMNS",
    "add_sumo_fuel_fields",
    "evaluate_sumo_command",
    "sumo_fuel_summary",
    "sumo_summary_markdown",
]


def evaluate_sumo_command(args: Any, command: str = "") -> EvaluationResult:
    """``levelk-acc evaluate --simulator sumo`` from parsed arguments."""
    return evaluate_command(argparse.Namespace(**{**vars(args), "simulator": "sumo"}), command)
