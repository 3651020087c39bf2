"""The closed-loop highway simulator's public names (a facade over :mod:`scenarios.sim`).

:func:`run_scenario` runs one scenario with one controller in the project's traffic and returns a
:class:`RunResult` with its metrics; the loop itself, written once for every world (the project's
traffic and SUMO's), is :func:`scenarios.sim.loop.run_loop`. New code may import from
:mod:`scenarios.sim` directly; this module stays so that ``scenarios.simulator`` keeps working.
"""

from scenarios.sim import (
    CONTROLLER_FAULTS,
    INJECTED_FAILURE,
    INJECTED_TIMEOUT,
    LEADER_RANGE,
    MAX_COMMAND,
    ORACLE_CHECK_HORIZON,
    SERIES_COLUMNS,
    ControlCycle,
    CycleCommand,
    RunResult,
    SimOptions,
    SolverFaults,
    check_bodies,
    controller_failed_itself,
    finish_run,
    grade_at,
    record_contact,
    run_faults,
    run_scenario,
    traffic_overlaps,
)

__all__ = [
    "CONTROLLER_FAULTS",
    "INJECTED_FAILURE",
    "INJECTED_TIMEOUT",
    "LEADER_RANGE",
    "MAX_COMMAND",
    "ORACLE_CHECK_HORIZON",
    "SERIES_COLUMNS",
    "ControlCycle",
    "CycleCommand",
    "RunResult",
    "SimOptions",
    "SolverFaults",
    "check_bodies",
    "controller_failed_itself",
    "finish_run",
    "grade_at",
    "record_contact",
    "run_faults",
    "run_scenario",
    "traffic_overlaps",
]
