"""The campaign layer: many independent closed-loop runs, planned, dispatched, stored and resumed.

``levelk-acc evaluate`` (:mod:`scenarios.evaluate`), ``levelk-acc stress`` (:mod:`scenarios.stress`)
and the SUMO evaluation share it::

    plan.plan_runs        one RunSpec per scenario × controller, with a key and a digest of
       │                  everything that determines its result
       ▼
    store.split_finished  --resume: the runs already stored with the same digest are not redone
       ▼
    runner.run_campaign   dispatch.dispatch_runs (in process │ process pool │ Dask) of
       │                  run.execute_run, each result stored (store.store_run) as it comes back
       ▼
    OUT/runs/<key>.json   one file per run, written atomically
       ▼
    summary.summarise     the summary by controller (an evaluation); table.write_csv the table

:mod:`scenarios.campaign.inputs` resolves what a command runs from its arguments;
:mod:`scenarios.campaign.sumo_fuel` adds SUMO's fuel figure to a SUMO evaluation.
"""

from scenarios.campaign.dispatch import BACKENDS, WORKER_DIED, check_backend, dispatch_runs
from scenarios.campaign.plan import SIMULATORS, RunSpec, code_digest, file_digest, plan_runs
from scenarios.campaign.run import ControllerFactory, execute_run, limit_threads, simulator_runner
from scenarios.campaign.runner import run_campaign
from scenarios.campaign.store import (
    RUNS_DIR,
    atomic_json,
    finished_run,
    load_run,
    prepare_runs_dir,
    read_rows,
    split_finished,
    store_run,
    stored_rows,
)
from scenarios.campaign.summary import summarise
from scenarios.campaign.table import CSV_COLUMNS, TIMING_FIELDS, write_csv

__all__ = [
    "BACKENDS",
    "CSV_COLUMNS",
    "RUNS_DIR",
    "SIMULATORS",
    "TIMING_FIELDS",
    "WORKER_DIED",
    "ControllerFactory",
    "RunSpec",
    "atomic_json",
    "check_backend",
    "code_digest",
    "dispatch_runs",
    "execute_run",
    "file_digest",
    "finished_run",
    "limit_threads",
    "load_run",
    "plan_runs",
    "prepare_runs_dir",
    "read_rows",
    "run_campaign",
    "simulator_runner",
    "split_finished",
    "store_run",
    "stored_rows",
    "summarise",
    "write_csv",
]
