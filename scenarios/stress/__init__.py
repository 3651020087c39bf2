"""``levelk-acc stress``: a randomized safety sweep over situations a reasonable controller survives.

Pipeline::

    draw_case(i, seed)         scenario i from numpy.random.default_rng([seed, i]): a cut-in, a braking
       │                       lead, a cut-out revealing a slow or stopped vehicle, or random traffic;
       │                       redrawn until it meets the survivability criterion (stress.criterion)
       ▼
    scenarios.campaign         plan_runs / the local, process-pool or Dask dispatch / execute_run with
       │                       the extra metrics of :func:`stress_fields` computed where each run ran
       ▼
    OUT/runs/<case>__<controller>.json   written as each run finishes (--resume skips finished ones)
    OUT/cases.csv                        one row per case × controller (draw parameters + outcome)
    OUT/failures/<case>.toml             every case failed by some controller (a collision, a near
                                         miss, an ISO limit exceedance or an error), as a scenario
                                         file ``levelk-acc evaluate --scenario FILE`` replays exactly
    OUT/stress.json, OUT/summary.md      the criterion, the command, the per-controller table

Case ``i`` depends only on ``(seed, i)``: ``--n 1000`` begins with the cases of ``--n 100``, and a
sweep for one controller in another folder meets the same cases.

Modules: :mod:`~scenarios.stress.criterion` (the survivability criterion: preview, onsets, full
braking), :mod:`~scenarios.stress.cases` (drawing the cases), :mod:`~scenarios.stress.scoring` (a run's
outcome: ISO 15622 limits, near misses), :mod:`~scenarios.stress.summary` (the per-controller table),
:mod:`~scenarios.stress.sweep` (the sweep and the command).
"""

from scenarios.stress.cases import (
    KINDS,
    REALISTIC_SENSOR,
    SENSORS,
    StressCase,
    draw_case,
    draw_cases,
    draw_cases_parallel,
)
from scenarios.stress.criterion import (
    NEAR_MISS_TTC,
    Criterion,
    Preview,
    check_survivable,
    emergency_stop_position,
    enters_beside,
    onsets,
    preview,
    required_decel,
)
from scenarios.stress.scoring import iso_metrics, outcome, stress_fields
from scenarios.stress.summary import summarise_stress, summary_markdown, table_markdown
from scenarios.stress.sweep import (
    CASE_COLUMNS,
    StressResult,
    parse_stress_controllers,
    read_stress,
    run_stress,
    stress_command,
)

__all__ = [
    "CASE_COLUMNS",
    "KINDS",
    "NEAR_MISS_TTC",
    "REALISTIC_SENSOR",
    "SENSORS",
    "Criterion",
    "Preview",
    "StressCase",
    "StressResult",
    "check_survivable",
    "draw_case",
    "draw_cases",
    "draw_cases_parallel",
    "emergency_stop_position",
    "enters_beside",
    "iso_metrics",
    "onsets",
    "outcome",
    "parse_stress_controllers",
    "preview",
    "read_stress",
    "required_decel",
    "run_stress",
    "stress_command",
    "stress_fields",
    "summarise_stress",
    "summary_markdown",
    "table_markdown",
]
