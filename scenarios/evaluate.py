"""``levelk-acc evaluate``: every scenario × every controller, in closed loop, into a results table.

Pipeline::

    plan_runs(scenarios, controllers, seed)       one RunSpec per (scenario, controller), with a key
       │                                          and a hash of everything that determines its result
       ▼
    execute_run(spec)  ── local (in process) │ process pool (--workers N) │ Dask (--backend dask)
       │                  never raises: a failing run returns its error as a row
       ▼
    OUT/runs/<key>.json                           written as each run finishes (so an interrupted
    OUT/results.csv                               evaluation keeps what it finished; --resume skips
       │                                          runs whose file exists with the same hash)
       ▼
    summarise(rows)  → OUT/results.json (provenance, summary by controller, prediction benefit, rows)
    scenarios.report → OUT/report.md, OUT/report.html (images embedded), OUT/plots/*.png

Runs are independent and deterministic: the same spec gives the same result on any backend (only
the wall-clock timing fields differ). Each run is single-threaded (BLAS pools limited to one thread
in worker processes).

Summary per controller (:func:`summarise`), over the scenarios where *every* controller that has at
least one valid run has a valid fuel figure (a collision, an error or an incomplete run removes that
scenario from every controller's fuel figures, and the summary lists it): ``fuel_l_per_100km``
(KE-corrected fuel over the total distance), ``fuel_saving_vs_cth_pct``, ``travel_time_delta_pct``
(and ``slower_than_baseline`` beyond 2 %); over every run: ``collisions``, ``min_gap_m``,
``min_ttc_s``, ``rms_jerk_mps3`` (time-weighted), ``solve_ms_p50/p99`` and ``predict_ms_p50/p99``
(pooled over all control cycles), ``fallbacks``. ``prediction_benefit_captured`` =
(fuel_cv − fuel_levelk) / (fuel_cv − fuel_oracle) on the same scenarios (``None`` when a controller is
missing or the oracle is not better than mpc-cv, when the ratio means nothing).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import shutil
import time as _time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from scenarios.controllers import ControllerSpec, build_controller
from scenarios.metrics import BASELINE, SLOWER_FLAG_PCT, add_baseline_fields, percentile
from scenarios.simulator import SimOptions, run_scenario
from scenarios.spec import Scenario, scenarios_to_toml
from vehicle_models import units
from vehicle_models._version import __version__

__all__ = [
    "CSV_COLUMNS",
    "EvaluationResult",
    "RunSpec",
    "evaluate",
    "execute_run",
    "plan_runs",
    "read_rows",
    "summarise",
]

RUNS_DIR = "runs"
SERIES_DECIMATION = 2  # keep every 2nd control cycle (10 Hz) for the plots
TIMING_FIELDS = (
    "solve_ms_p50",
    "solve_ms_p99",
    "predict_ms_p50",
    "predict_ms_p99",
    "controller_ms_p50",
    "controller_ms_p99",
    "sim_wall_s",
    "realtime_factor",
)
CSV_COLUMNS = (
    "scenario",
    "controller",
    "seed",
    "status",
    "error",
    "completed",
    "collision",
    "collision_time_s",
    "collision_kind",
    "collision_vehicle",
    "distance_m",
    "travel_time_s",
    "mean_speed_mps",
    "fuel_g",
    "v_end_mps",
    "fuel_valid",
    "fuel_corr_g",
    "fuel_l_per_100km",
    "fuel_saving_vs_cth_pct",
    "travel_time_delta_pct",
    "slower_than_baseline",
    "min_gap_m",
    "min_ttc_s",
    "time_below_0p8s_gap_s",
    "peak_decel_mps2",
    "rms_jerk_mps3",
    "solve_ms_p50",
    "solve_ms_p99",
    "predict_ms_p50",
    "predict_ms_p99",
    "controller_ms_p50",
    "controller_ms_p99",
    "fallbacks",
    "faults",
    "fault_kinds",
    "oracle_future_err_m",
    "traffic_collisions",
    "n_vehicles",
    "sim_time_s",
    "sim_wall_s",
    "realtime_factor",
    "slug",
    "key",
)

ControllerFactory = Callable[[ControllerSpec], Any]


@dataclass(frozen=True)
class RunSpec:
    """One run to do: plain data (picklable), with a ``key`` (file name) and a ``digest`` of
    everything that determines its result (scenario, controller, model file, seed, options, the
    project's version and source code)."""

    scenario: Scenario
    controller: ControllerSpec
    seed: int
    options: SimOptions
    key: str
    digest: str
    simulator: str = "project"  # issue 8: "sumo" runs the scenario in SUMO (scenarios.sumo)


# ------------------------------------------------------------------------------------------------
# simulators (issue 8): the closed loop a run uses; the stress sweep can pick one the same way
# ------------------------------------------------------------------------------------------------
SIMULATORS: tuple[str, ...] = ("project", "sumo")


def simulator_runner(name: str) -> Callable[..., Any]:
    """The function that runs one scenario in simulator ``name``, with the signature of
    :func:`scenarios.simulator.run_scenario` (``scenario, controller, *, seed, options`` → ``RunResult``).
    ``"sumo"`` raises :class:`scenarios.sumo.SumoNotAvailable` (with the install command) when SUMO is
    missing."""
    if name == "project":
        return run_scenario
    if name == "sumo":
        from scenarios.sumo import require_sumo, run_sumo_scenario

        require_sumo()
        return run_sumo_scenario
    raise ValueError(f"--simulator must be one of {', '.join(SIMULATORS)}, got {name!r}")


def _file_digest(path: str | None) -> str:
    if path is None:
        return "none"
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


CODE_PACKAGES = ("vehicle_models", "prediction", "acc_mpc", "scenarios")


def code_digest() -> str:
    """SHA-256 (16 hex digits) of the project's source and package data: a run made by other code is
    not "finished" for ``--resume`` (the controllers and the predictor change what a run gives)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for pkg in CODE_PACKAGES:
        folder = root / pkg
        for path in sorted(folder.rglob("*")):
            if (
                path.suffix in (".py", ".toml", ".json")
                and "__pycache__" not in path.parts
                and path.is_file()
            ):
                h.update(str(path.relative_to(root)).encode())
                h.update(b"\0")
                h.update(path.read_bytes())
    return h.hexdigest()[:16]


def plan_runs(
    scenarios: Sequence[Scenario],
    controllers: Sequence[str],
    *,
    seed: int = 0,
    options: SimOptions | None = None,
    model: str | None = None,
    controller_options: Mapping[str, Mapping[str, Any]] | None = None,
    simulator: str = "project",
) -> list[RunSpec]:
    """One :class:`RunSpec` per scenario × controller, in suite order then controller order."""
    if simulator not in SIMULATORS:
        raise ValueError(f"--simulator must be one of {', '.join(SIMULATORS)}, got {simulator!r}")
    opts = options or SimOptions()
    model_digest = _file_digest(model)
    code = code_digest()
    specs = []
    for sc in scenarios:
        sc_text = scenarios_to_toml([sc])
        for name in controllers:
            cspec = ControllerSpec(
                name=name,
                model=model if name == "mpc-levelk" else None,
                options=dict((controller_options or {}).get(name, {})),
            )
            h = hashlib.sha256()
            for part in (
                __version__,
                code,
                sc_text,
                name,
                model_digest if name == "mpc-levelk" else "",
                repr(sorted(cspec.options.items())),
                str(seed),
                repr(opts),
                *(() if simulator == "project" else (simulator, repr(getattr(sc, "sumo", None)))),
            ):
                h.update(part.encode())
                h.update(b"\0")
            specs.append(
                RunSpec(
                    scenario=sc,
                    controller=cspec,
                    seed=int(seed),
                    options=opts,
                    key=f"{sc.slug}__{name}",
                    digest=h.hexdigest()[:16],
                    simulator=simulator,
                )
            )
    return specs


def _limit_threads() -> None:
    """Single-threaded runs: limit BLAS/OpenMP pools in this process (best effort)."""
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:  # pragma: no cover - threadpoolctl is optional
        pass


def _clean(value: Any) -> Any:
    """JSON-safe: NaN and ±inf → None, NumPy scalars → Python."""
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_clean(v) for v in value]
    return value


def _error_row(spec: RunSpec, message: str) -> dict[str, Any]:
    row: dict[str, Any] = {c: math.nan for c in CSV_COLUMNS}
    row.update(
        scenario=spec.scenario.title,
        slug=spec.scenario.slug,
        controller=spec.controller.name,
        seed=spec.seed,
        status="error",
        error=message,
        completed=False,
        collision=False,
        collision_kind="",
        collision_vehicle=-1,
        fuel_valid=False,
        fallbacks=0,
        faults=0,
        fault_kinds="",
        traffic_collisions=0,
        n_vehicles=0,
        key=spec.key,
    )
    return row


def execute_run(
    spec: RunSpec,
    factory: ControllerFactory | None = None,
    post: Callable[[Any], Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """Build the controller, run the scenario, return ``{"key", "digest", "row", "series", …}``.

    ``post`` (picklable, e.g. the stress sweep's extra metrics) maps the
    :class:`~scenarios.simulator.RunResult` to extra row fields, computed where the run ran.
    Never raises: an exception (building the controller, inside the simulator, or in ``post``)
    becomes a row with ``status = "error"`` and the error text, so one failing run does not stop the
    others.
    """
    _limit_threads()
    t0 = _time.perf_counter()
    try:
        controller = (factory or build_controller)(spec.controller)
        run = simulator_runner(spec.simulator)
        result = run(spec.scenario, controller, seed=spec.seed, options=spec.options)
        extra = dict(post(result)) if post is not None else {}
    except Exception as exc:
        tb = traceback.format_exc(limit=6)
        return {
            "key": spec.key,
            "digest": spec.digest,
            "row": _error_row(spec, f"{type(exc).__name__}: {exc}"),
            "traceback": tb,
            "series": {},
            "timing": {},
            "faults": [],
            "warnings": [],
        }
    row = dict(result.metrics)
    row.update(extra)
    row["key"] = spec.key
    row["controller"] = spec.controller.name  # the table's key, whatever the object calls itself
    s = result.series
    keep = slice(None, None, SERIES_DECIMATION)
    series = {
        name: np.round(np.asarray(s[name], dtype=float)[keep], 4).tolist()
        for name in ("t", "v", "a", "a_cmd", "gap", "lead_v", "fuel_rate", "grade", "sumo_fuel_rate")
        if name in s
    }
    timing = {
        name: np.round(np.asarray(s[name], dtype=float), 4).tolist() for name in ("solve_ms", "predict_ms")
    }
    faults = [
        {"time": f.time, "kind": f.kind, "vehicle": f.vehicle, "detail": f.detail}
        for f in result.faults[:200]
    ]
    return {
        "key": spec.key,
        "digest": spec.digest,
        "row": row,
        "series": series,
        "timing": timing,
        "faults": faults,
        "warnings": list(result.warnings[:50]),
        "wall_s": _time.perf_counter() - t0,
    }


# ------------------------------------------------------------------------------------------------
# results table
# ------------------------------------------------------------------------------------------------
def _csv_value(value: Any) -> Any:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        return repr(value)
    return value


def write_csv(path: Path, rows: Iterable[Mapping[str, Any]], columns: Sequence[str] = CSV_COLUMNS) -> Path:
    """Write the tidy results table (one row per scenario × controller; empty cell = NaN), atomically;
    ``columns``: the table's (the SUMO evaluation's and the stress sweep's tables have their own)."""
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k, "")) for k in columns})
    os.replace(tmp, path)
    return path


def _atomic_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(_clean(obj), indent=1, allow_nan=False), encoding="utf-8")
    os.replace(tmp, path)


def _load_run(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None  # a half-written or corrupt file: the run is redone
    if not isinstance(data, dict) or "row" not in data or "digest" not in data:
        return None
    row = data["row"]
    for k, v in list(row.items()):
        if v is None:
            row[k] = math.nan
    return data


def finished_run(runs_dir: Path, spec: RunSpec) -> dict[str, Any] | None:
    """The stored run of ``spec`` if it finished for this very spec (same digest, not an error) —
    what ``--resume`` skips — else ``None``."""
    existing = _load_run(runs_dir / f"{spec.key}.json")
    if (
        existing is not None
        and existing.get("digest") == spec.digest
        and existing["row"].get("status") != "error"
    ):
        return existing
    return None


def read_rows(out_dir: str | Path) -> list[dict[str, Any]]:
    """The rows of every finished run under ``out_dir/runs`` (in file-name order)."""
    runs = Path(out_dir) / RUNS_DIR
    out = []
    for path in sorted(runs.glob("*.json")):
        data = _load_run(path)
        if data is not None:
            out.append(data["row"])
    return out


# ------------------------------------------------------------------------------------------------
# summary
# ------------------------------------------------------------------------------------------------
def _fuel_ok(row: Mapping[str, Any]) -> bool:
    return (
        row.get("status") == "ok"
        and bool(row.get("fuel_valid"))
        and math.isfinite(float(row.get("fuel_corr_g", math.nan)))
    )


def summarise(
    rows: Sequence[Mapping[str, Any]],
    controllers: Sequence[str],
    timing: Mapping[str, Mapping[str, np.ndarray]] | None = None,
) -> dict[str, Any]:
    """Summary by controller and the prediction benefit captured (see the module docstring).

    ``rows`` must already carry the baseline fields (:func:`scenarios.metrics.add_baseline_fields`).
    ``timing`` optionally maps controller → ``{"solve_ms": all cycles, "predict_ms": all cycles}`` for
    pooled percentiles (otherwise the per-run medians' and p99s' maxima are used).
    """
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    by = {(r["scenario"], r["controller"]): r for r in rows}
    with_valid = [c for c in controllers if any(_fuel_ok(r) for r in rows if r["controller"] == c)]
    common = [s for s in scenarios if all((s, c) in by and _fuel_ok(by[(s, c)]) for c in with_valid)]
    excluded = [s for s in scenarios if s not in common]

    def total(c: str, field_name: str) -> float:
        return float(sum(float(by[(s, c)][field_name]) for s in common))

    summary: dict[str, Any] = {}
    base_fuel = total(BASELINE, "fuel_corr_g") if BASELINE in with_valid and common else math.nan
    base_time = total(BASELINE, "travel_time_s") if BASELINE in with_valid and common else math.nan
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]
        ran = [r for r in mine if r.get("status") != "error"]
        entry: dict[str, Any] = {
            "runs": len(mine),
            "errors": sum(1 for r in mine if r.get("status") == "error"),
            "incomplete": sum(1 for r in mine if r.get("status") == "incomplete"),
            "collisions": sum(1 for r in mine if bool(r.get("collision"))),
            "fuel_scenarios": len(common) if c in with_valid else 0,
        }
        if c in with_valid and common:
            fuel = total(c, "fuel_corr_g")
            dist = total(c, "distance_m")
            ttime = total(c, "travel_time_s")
            entry["fuel_l_per_100km"] = float(units.l_per_100km(fuel, dist))
            entry["fuel_saving_vs_cth_pct"] = 100.0 * (1.0 - fuel / base_fuel) if base_fuel > 0 else math.nan
            entry["travel_time_delta_pct"] = 100.0 * (ttime / base_time - 1.0) if base_time > 0 else math.nan
            entry["fuel_corr_g_total"] = fuel
            entry["distance_m_total"] = dist
            entry["travel_time_s_total"] = ttime
        else:
            for k in ("fuel_l_per_100km", "fuel_saving_vs_cth_pct", "travel_time_delta_pct"):
                entry[k] = math.nan
        entry["slower_than_baseline"] = bool(
            math.isfinite(entry["travel_time_delta_pct"]) and entry["travel_time_delta_pct"] > SLOWER_FLAG_PCT
        )

        def finite(name: str, rs: Sequence[Mapping[str, Any]] = ran) -> list[float]:
            return [float(r[name]) for r in rs if r.get(name) is not None and math.isfinite(float(r[name]))]

        gaps = finite("min_gap_m")
        ttcs = [
            float(r["min_ttc_s"])
            for r in ran
            if r.get("min_ttc_s") is not None and not math.isnan(float(r["min_ttc_s"]))
        ]
        entry["min_gap_m"] = min(gaps) if gaps else math.nan
        entry["min_ttc_s"] = min(ttcs) if ttcs else math.nan
        jerk = [
            (float(r["rms_jerk_mps3"]), float(r["sim_time_s"]))
            for r in ran
            if math.isfinite(float(r.get("rms_jerk_mps3", math.nan)))
        ]
        tw = sum(t for _, t in jerk)
        entry["rms_jerk_mps3"] = math.sqrt(sum(j * j * t for j, t in jerk) / tw) if tw > 0 else math.nan
        entry["time_below_0p8s_gap_s"] = float(sum(finite("time_below_0p8s_gap_s")))
        decel = finite("peak_decel_mps2")
        entry["peak_decel_mps2"] = max(decel) if decel else math.nan
        entry["fallbacks"] = int(sum(int(r.get("fallbacks") or 0) for r in ran))
        entry["faults"] = int(sum(int(r.get("faults") or 0) for r in ran))
        pooled = (timing or {}).get(c)
        for name in ("solve_ms", "predict_ms"):
            if pooled is not None and np.size(pooled.get(name, [])):
                arr = np.asarray(pooled[name], dtype=float)
                entry[f"{name}_p50"] = percentile(arr, 50)
                entry[f"{name}_p99"] = percentile(arr, 99)
            else:
                p50, p99 = finite(f"{name}_p50"), finite(f"{name}_p99")
                entry[f"{name}_p50"] = float(np.median(p50)) if p50 else math.nan
                entry[f"{name}_p99"] = max(p99) if p99 else math.nan
        summary[c] = entry

    captured: float | None = None
    note = ""
    need = ("mpc-cv", "mpc-levelk", "mpc-oracle")
    if all(n in summary and math.isfinite(summary[n]["fuel_l_per_100km"]) for n in need):
        f_cv, f_lk, f_or = (summary[n]["fuel_corr_g_total"] for n in need)
        if f_cv - f_or > 1e-9:
            captured = (f_cv - f_lk) / (f_cv - f_or)
        else:
            note = "the oracle used no less fuel than mpc-cv: there is no prediction benefit to capture"
    else:
        note = "needs valid runs of mpc-cv, mpc-levelk and mpc-oracle"
    return {
        "summary": summary,
        "prediction_benefit_captured": captured,
        "prediction_benefit_note": note,
        "fuel_scenarios": common,
        "excluded_scenarios": excluded,
    }


# ------------------------------------------------------------------------------------------------
# the evaluation
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EvaluationResult:
    """What :func:`evaluate` wrote: the rows (with baseline fields), the summary, the files."""

    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    skipped: int = 0
    ran: int = 0


def _lost_row(spec: RunSpec, message: str) -> dict[str, Any]:
    return {
        "key": spec.key,
        "digest": spec.digest,
        "row": _error_row(spec, message),
        "series": {},
        "timing": {},
        "faults": [],
        "warnings": [],
    }


def _dispatch(
    specs: Sequence[RunSpec],
    *,
    backend: str,
    workers: int,
    scheduler: str | None,
    factory: ControllerFactory | None,
    post: Callable[[Any], Mapping[str, Any]] | None = None,
):
    """Yield run results as they finish, from the chosen backend."""
    if not specs:
        return
    if backend == "dask":
        from distributed import Client, LocalCluster, as_completed

        cluster = None
        if scheduler:
            client = Client(scheduler)
        else:
            cluster = LocalCluster(
                n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=None
            )
            client = Client(cluster)
        try:
            futures = [
                client.submit(
                    execute_run, spec, factory, post, pure=False, key=f"run-{spec.key}-{spec.digest}"
                )
                for spec in specs
            ]
            for fut in as_completed(futures):
                try:
                    yield fut.result()
                except Exception as exc:  # the worker died: report the run as failed
                    yield _lost_row(specs[futures.index(fut)], f"dask: {exc}")
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        return
    if workers <= 1:
        for spec in specs:
            yield execute_run(spec, factory, post)
        return
    yield from _pool_dispatch(specs, workers, factory, post)


def _stop_pool(pool: ProcessPoolExecutor, finished: bool) -> None:
    """Shut ``pool`` down; when interrupted (``finished`` False) cancel what is queued and end the
    worker processes now rather than wait for their runs (a Ctrl-C must not hang on them)."""
    if finished:
        pool.shutdown(wait=True)
        return
    processes = list(getattr(pool, "_processes", {}).values())  # no public handle before 3.14
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
    for proc in processes:
        proc.join(timeout=5)


WORKER_DIED = "worker process died while running this case (killed or crashed), also when run alone"


def _pool_dispatch(
    specs: Sequence[RunSpec],
    workers: int,
    factory: ControllerFactory | None,
    post: Callable[[Any], Mapping[str, Any]] | None,
):
    """The local process pool (spawned workers), robust to a worker that dies.

    At most ``workers`` runs are in flight, so when a worker process dies (killed, out of memory,
    a crash in compiled code) the runs it may have been running are known: the pool is rebuilt, and
    each of them is rerun alone in a one-process pool — if it kills its worker there too it is
    reported as a failed run with that error, and every other run goes on. An exception (including
    KeyboardInterrupt) in the consumer or the dispatcher stops the workers at once; what was already
    yielded (and written by the caller) stays.
    """
    import multiprocessing as mp
    from collections import deque
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")
    queue = deque(specs)
    suspects: deque[RunSpec] = deque()  # in flight when a worker died: each is rerun alone
    while queue or suspects:
        alone = bool(suspects)
        source = suspects if alone else queue
        size = 1 if alone else workers
        pool = ProcessPoolExecutor(max_workers=size, mp_context=ctx)
        pending: dict[Any, RunSpec] = {}
        finished = False
        try:
            broken = False
            while True:
                while not broken and len(pending) < size and source:
                    spec = source.popleft()
                    try:
                        pending[pool.submit(execute_run, spec, factory, post)] = spec
                    except BrokenProcessPool:  # a worker died since the last wait: not this run's doing
                        source.appendleft(spec)
                        broken = True
                if not pending:
                    break
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    spec = pending.pop(fut)
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        if alone:  # it killed its own worker: this run is the cause
                            yield _lost_row(spec, WORKER_DIED)
                        else:
                            suspects.append(spec)
                        continue
                    except Exception as exc:  # e.g. a result that cannot be sent back
                        yield _lost_row(spec, f"worker: {type(exc).__name__}: {exc}")
                        continue
                    yield result
                if broken:
                    for fut, spec in list(pending.items()):  # the other runs in flight
                        fut.cancel()
                        if alone:
                            queue.appendleft(spec)
                        else:
                            suspects.append(spec)
                    pending.clear()
                    break
            finished = True
        finally:
            _stop_pool(pool, finished and not pending)


def evaluate(
    scenarios: Sequence[Scenario],
    controllers: Sequence[str],
    out_dir: str | Path,
    *,
    seed: int = 0,
    options: SimOptions | None = None,
    model: str | None = None,
    workers: int = 1,
    backend: str = "local",
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool = False,
    factory: ControllerFactory | None = None,
    controller_options: Mapping[str, Mapping[str, Any]] | None = None,
    report: bool = True,
    extra_provenance: Mapping[str, Any] | None = None,
    simulator: str = "project",
) -> EvaluationResult:
    """Run the evaluation and write ``out_dir`` (see the module docstring). Prints nothing except the
    optional tqdm progress bar (on stderr)."""
    if backend not in ("local", "dask"):
        raise ValueError(f"--backend must be 'local' or 'dask', got {backend!r}")
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    if not scenarios:
        raise ValueError("evaluate: no scenarios to run")
    from scenarios.report import provenance, utc_now

    # the code that runs is the code at the start: record it then (the tree may change during a long run)
    prov = provenance(model=model, seed=seed, extra=extra_provenance)
    out = Path(out_dir)
    runs_dir = out / RUNS_DIR
    if runs_dir.exists() and not resume:
        shutil.rmtree(runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    specs = plan_runs(
        scenarios,
        controllers,
        seed=seed,
        options=options,
        model=model,
        controller_options=controller_options,
        simulator=simulator,
    )
    todo: list[RunSpec] = []
    skipped = 0
    for spec in specs:
        if resume and finished_run(runs_dir, spec) is not None:
            skipped += 1
            continue
        todo.append(spec)
    planned_keys = {s.key for s in specs}

    def current_rows() -> list[dict[str, Any]]:
        rows = []
        for spec in specs:
            data = _load_run(runs_dir / f"{spec.key}.json")
            if data is not None and data.get("digest") == spec.digest:
                rows.append(data["row"])
        return rows

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=skipped, desc="evaluate", unit="run", dynamic_ncols=True)
    ran = 0
    results = _dispatch(todo, backend=backend, workers=workers, scheduler=scheduler, factory=factory)
    try:
        for result in results:
            if result["key"] in planned_keys:
                _atomic_json(runs_dir / f"{result['key']}.json", result)
            ran += 1
            rows = add_baseline_fields(current_rows(), mass=(options or SimOptions()).truck.mass)
            write_csv(out / "results.csv", rows)
            if bar is not None:
                row = result["row"]
                bar.set_postfix_str(f"{row['controller']} · {row['scenario'][:28]} · {row['status']}")
                bar.update(1)
    finally:
        results.close()  # an interrupted evaluation stops its workers now; finished runs are on disk
        if bar is not None:
            bar.close()

    rows = add_baseline_fields(current_rows(), mass=(options or SimOptions()).truck.mass)
    write_csv(out / "results.csv", rows)
    timing: dict[str, dict[str, list[float]]] = {}
    series: dict[str, dict[str, Any]] = {}
    errors: dict[str, str] = {}
    for spec in specs:
        data = _load_run(runs_dir / f"{spec.key}.json")
        if data is None:
            continue
        pooled = timing.setdefault(spec.controller.name, {"solve_ms": [], "predict_ms": []})
        for name in ("solve_ms", "predict_ms"):
            pooled[name].extend(v for v in data.get("timing", {}).get(name, []) if v is not None)
        series[spec.key] = data.get("series", {})
        if data["row"].get("status") == "error":
            errors[spec.key] = data.get("traceback") or data["row"].get("error", "")
    summary = summarise(
        rows, list(controllers), {c: {k: np.asarray(v) for k, v in d.items()} for c, d in timing.items()}
    )
    prov["finished_utc"] = utc_now()
    doc = {
        "provenance": prov,
        "summary": summary["summary"],
        "prediction_benefit_captured": summary["prediction_benefit_captured"],
        "prediction_benefit_note": summary["prediction_benefit_note"],
        "fuel_scenarios": summary["fuel_scenarios"],
        "excluded_scenarios": summary["excluded_scenarios"],
        "protocol": {
            "baseline": BASELINE,
            "ke_correction": "fuel + 0.5*m*(v_ref_end^2 - v_end^2)/(eta*LHV), eta=0.40, LHV=42.8 MJ/kg",
            "slower_flag_pct": SLOWER_FLAG_PCT,
            "fuel_model": "CIRCLES simplified Class 8 (evaluation model)",
            "distance": "each run ends when the truck has driven the scenario's distance",
        },
        "controllers": list(controllers),
        "scenarios": [sc.title for sc in scenarios],
        "errors": errors,
        "rows": rows,
    }
    files = {"csv": out / "results.csv", "json": out / "results.json"}
    _atomic_json(out / "results.json", doc)
    if report:
        from scenarios.report import write_report

        files.update(write_report(out, doc, series, scenarios=[sc.title for sc in scenarios]))
    return EvaluationResult(rows=rows, summary=doc, out_dir=out, files=files, skipped=skipped, ran=ran)


def with_scale(scenarios: Sequence[Scenario], scale: float) -> list[Scenario]:
    """Scenarios with distance and duration multiplied by ``scale`` (smoke runs; events keep their times)."""
    if not (0 < scale <= 1):
        raise ValueError(f"scale must be in (0, 1], got {scale}")
    return [replace(sc, distance=sc.distance * scale, duration=sc.duration * scale) for sc in scenarios]


# ------------------------------------------------------------------------------------------------
# the command (scenarios.cli calls this; it only parses and prints)
# ------------------------------------------------------------------------------------------------
def default_data_dir() -> Path:
    """``$LEVELK_ACC_DATA``, else ``../shared/data`` beside the project checkout (an editable install),
    else ``../shared/data`` from the working directory (an installed package run in its clone)."""
    env = os.environ.get("LEVELK_ACC_DATA")
    if env:
        return Path(env)
    checkout = Path(__file__).resolve().parents[1]
    beside = checkout.parent / "shared" / "data"
    if (checkout / "pyproject.toml").is_file() and beside.is_dir():
        return beside
    return (Path.cwd().parent / "shared" / "data").resolve()


def resolve_scenarios(
    suite: str | None, scenario_files: Sequence[str], data_dir: str | Path | None, replay: bool = True
) -> tuple[list[Scenario], str]:
    """The scenarios an evaluation runs and a one-line description of where they came from.

    ``suite`` None or ``"default"`` is the built-in suite (plus real-traffic replays when the data
    folder holds the NGSIM pairs and ``replay`` is on); a path is a scenario file. ``scenario_files``
    are added; given alone (no ``suite``) they are the whole evaluation.
    """
    from scenarios.spec import check_unique_titles, load_default_suite, load_scenarios
    from scenarios.traffic import replay_scenarios

    out: list[Scenario] = []
    where = []
    if suite is not None or not scenario_files:
        if suite is None or suite == "default":
            out.extend(load_default_suite())
            where.append("default suite")
            if replay:
                folder = Path(data_dir) if data_dir else default_data_dir()
                reps = replay_scenarios(folder)
                out.extend(reps)
                where.append(
                    f"{len(reps)} real-traffic replay(s) from {folder}"
                    if reps
                    else f"no replay ({folder} has no NGSIM pairs)"
                )
        else:
            out.extend(load_scenarios(suite))
            where.append(f"suite {suite}")
    for path in scenario_files:
        out.extend(load_scenarios(path))
        where.append(f"scenario file {path}")
    check_unique_titles(out, "evaluation")
    return out, "; ".join(where)


def resolve_model(args: Any, controllers: Sequence[str]) -> tuple[str | None, str]:
    """The fusion model file ``mpc-levelk`` uses (``--model``, none with ``--no-fusion``, else the
    default model, trained and cached once) and a line saying which (``evaluate`` and ``stress``)."""
    model = args.model
    if "mpc-levelk" not in controllers:
        return model, "none (mpc-levelk not evaluated)"
    if model is not None:
        if not Path(model).is_file():
            raise ValueError(f"--model: {model} is not a file")
        return model, f"given: {model}"
    if args.no_fusion:
        return None, "none: level-k predictor alone (--no-fusion)"
    from scenarios.default_model import default_model_path

    def say(msg: str) -> None:
        if not args.no_progress:
            print(f"default fusion model: {msg}", file=__import__("sys").stderr, flush=True)

    model = str(default_model_path(args.cache_dir, progress=say))
    return model, f"default, trained on simulated traffic: {model}"


def parse_controller_options(items: Sequence[str], controllers: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``["mpc-levelk.predict_every=2", ...]`` → ``{"mpc-levelk": {"predict_every": 2}}`` (``--set``).

    The value is read as a TOML value (``2``, ``2.5``, ``true``, ``"ipopt"``); a bare word that is not
    TOML is taken as a string. Errors name the item."""
    import tomllib

    out: dict[str, dict[str, Any]] = {}
    for item in items:
        head, sep, raw = item.partition("=")
        name, dot, key = head.strip().rpartition(".")
        if not sep or not dot or not name or not key.strip():
            raise ValueError(
                f"--set {item!r}: expected CONTROLLER.OPTION=VALUE, e.g. mpc-levelk.predict_every=2"
            )
        if name not in controllers:
            raise ValueError(
                f"--set {item!r}: {name!r} is not among the evaluated controllers ({', '.join(controllers)})"
            )
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        out.setdefault(name, {})[key.strip()] = value
    from scenarios.controllers import ControllerSpec, build_controller

    for name, options in out.items():  # a wrong option fails here, not in every run
        try:
            build_controller(ControllerSpec(name, options=options))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"--set: {name}: {exc}") from None
    return out


def run_options(args: Any) -> dict[str, Any]:
    """:func:`evaluate`'s run options (``seed``, ``workers``, ``backend``, ``scheduler``, ``resume``,
    ``progress``) from the parsed arguments of ``levelk-acc evaluate``, either simulator's."""
    return {
        "seed": args.seed,
        "workers": args.workers,
        "backend": args.backend,
        "scheduler": args.scheduler,
        "resume": args.resume,
        "progress": not args.no_progress,
    }


def evaluate_command(args: Any, command: str = "") -> EvaluationResult:
    """``levelk-acc evaluate`` from parsed arguments (see scenarios.cli); returns the result."""
    from scenarios.controllers import parse_controllers

    if getattr(args, "simulator", "project") == "sumo":  # issue 8: the SUMO co-simulation
        from scenarios.sumo_report import evaluate_sumo_command

        return evaluate_sumo_command(args, command)
    controllers = parse_controllers(args.controllers)
    scenarios, where = resolve_scenarios(args.suite, args.scenario, args.data_dir, replay=not args.no_replay)
    if args.quick:
        scenarios = with_scale(scenarios, 0.25)
    controller_options = parse_controller_options(getattr(args, "set", []) or [], controllers)
    model, model_source = resolve_model(args, controllers)
    return evaluate(
        scenarios,
        controllers,
        args.out,
        controller_options=controller_options,
        model=model,
        **run_options(args),
        extra_provenance={
            "command": command,
            "suite": where,
            "model_source": model_source,
            "controller_options": controller_options,
        },
    )
