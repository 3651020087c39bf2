"""``levelk-acc stress``: the sweep — draw the cases, run every controller through each on the campaign
layer (:mod:`scenarios.campaign`), and write what it found::

    OUT/runs/<case>__<controller>.json   written as each run finishes (--resume skips finished ones)
    OUT/cases.csv                        one row per case × controller (draw parameters + outcome)
    OUT/failures/<case>.toml             every case failed by some controller (a collision, a near
                                         miss, an ISO limit exceedance or an error), as a scenario
                                         file ``levelk-acc evaluate --scenario FILE`` replays exactly
    OUT/stress.json, OUT/summary.md      the criterion, the command, the per-controller table
"""

from __future__ import annotations

import csv
import json
import shutil
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scenarios.campaign.dispatch import check_backend
from scenarios.campaign.inputs import parse_controller_options, resolve_model
from scenarios.campaign.plan import plan_runs
from scenarios.campaign.runner import run_campaign
from scenarios.campaign.store import atomic_json, prepare_runs_dir, split_finished
from scenarios.campaign.table import write_csv
from scenarios.controllers import CONTROLLER_NAMES
from scenarios.report import provenance, utc_now
from scenarios.sim import SimOptions
from scenarios.spec import write_scenarios
from scenarios.stress.cases import KINDS, StressCase, draw_cases_parallel
from scenarios.stress.criterion import Criterion
from scenarios.stress.scoring import outcome, stress_fields
from scenarios.stress.summary import summarise_stress, summary_markdown
from scenarios.sumo import require_sumo

__all__ = [
    "CASE_COLUMNS",
    "StressResult",
    "parse_stress_controllers",
    "read_stress",
    "run_stress",
    "stress_command",
]

CASE_COLUMNS = (
    "index",
    "kind",
    "controller",
    "status",
    "outcome",
    "error",
    "collision",
    "collision_kind",
    "collision_time_s",
    "near_miss",
    "min_gap_m",
    "min_ttc_s",
    "time_below_0p8s_gap_s",
    "peak_decel_mps2",
    "iso_decel_2s_mps2",
    "iso_jerk_1s_mps3",
    "iso_accel_mps2",
    "iso_decel_exceeded",
    "iso_jerk_exceeded",
    "iso_accel_exceeded",
    "fallbacks",
    "fallback_runs",
    "controller_failed",
    "faults",
    "fault_kinds",
    "required_decel",
    "best_min_ttc_s",
    "comfort_survivable",
    "params",
    "key",
)


@dataclass(frozen=True)
class StressResult:
    """What :func:`run_stress` wrote: the case rows, the per-controller table, the files."""

    rows: list[dict[str, Any]]
    table: dict[str, dict[str, Any]]
    cases: list[StressCase]
    out_dir: Path
    failures: list[Path] = field(default_factory=list)
    ran: int = 0
    skipped: int = 0


def _case_row(case: StressCase, row: Mapping[str, Any]) -> dict[str, Any]:
    out = {k: row.get(k, "") for k in CASE_COLUMNS}
    out.update(
        index=case.index,
        kind=case.kind,
        outcome=outcome(row),
        required_decel=case.required_decel,
        best_min_ttc_s=case.best_min_ttc,
        comfort_survivable=case.comfort_survivable,
        params=";".join(f"{k}={v}" for k, v in case.params.items()),
    )
    return out


def _write_cases_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    write_csv(path, sorted(rows, key=lambda r: (int(r["index"]), str(r["controller"]))), CASE_COLUMNS)


def parse_stress_controllers(text: str) -> tuple[str, ...]:
    """``"cth,mpc-levelk"`` → names, checked (no baseline is added: a stress sweep compares none)."""
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    unknown = [n for n in names if n not in CONTROLLER_NAMES]
    if unknown:
        raise ValueError(f"--controllers: unknown {', '.join(unknown)}; known: {', '.join(CONTROLLER_NAMES)}")
    if not names:
        raise ValueError("--controllers: give at least one controller")
    return names


def run_stress(
    n: int,
    seed: int,
    controllers: Sequence[str],
    out_dir: str | Path,
    *,
    workers: int = 1,
    resume: bool = False,
    backend: str = "local",
    scheduler: str | None = None,
    model: str | None = None,
    sensor: str = "ideal",
    faults: bool = False,
    criterion: Criterion | None = None,
    factory: Callable[[Any], Any] | None = None,
    progress: bool = False,
    command: str = "",
    start: int = 0,
    simulator: str = "project",
    controller_options: Mapping[str, Mapping[str, Any]] | None = None,
) -> StressResult:
    """Draw cases ``start … start+n−1`` and run every controller through each (see the module
    docstring), in the project's simulator or (``simulator="sumo"``) in SUMO. Prints
    nothing except the optional tqdm progress bar (stderr). ``controller_options``: per controller,
    options other than its defaults (``--set``; written into ``stress.json``)."""
    if n < 1:
        raise ValueError(f"--n must be at least 1, got {n}")
    check_backend(backend, workers)
    if simulator == "sumo":
        require_sumo()  # before drawing: without SUMO say how to install it, at once
    # the code that runs is the code at the start: record it then (the tree may change during a sweep)
    prov = provenance(model=model, seed=seed, extra={"command": command})
    controllers = list(controllers)
    crit = criterion or Criterion()
    wall0 = _time.perf_counter()
    cases = draw_cases_parallel(
        range(start, start + n), seed, crit, sensor, faults, workers if backend == "local" else 1, progress
    )
    draw_s = _time.perf_counter() - wall0
    by_title = {c.scenario.title: c for c in cases}
    out = Path(out_dir)
    runs_dir = prepare_runs_dir(out, resume)
    fail_dir = out / "failures"
    if fail_dir.exists() and not resume:
        shutil.rmtree(fail_dir)
    # evaluation seed 0: `levelk-acc evaluate --scenario FILE` (default --seed 0) replays a case exactly
    specs = plan_runs(
        [c.scenario for c in cases],
        controllers,
        seed=0,
        options=SimOptions(),
        model=model,
        controller_options=controller_options,
        simulator=simulator,
    )
    todo, done = split_finished(specs, runs_dir, resume)
    rows: dict[str, dict[str, Any]] = {
        spec.key: _case_row(by_title[spec.scenario.title], done[spec.key]["row"])
        for spec in specs
        if spec.key in done
    }
    skipped = len(rows)

    def keep(result: dict[str, Any]) -> dict[str, Any]:
        if outcome(result["row"]) == "ok":  # a passing run keeps its row; failures keep their series
            return {**result, "series": {}, "timing": {}}
        return result

    def on_result(result: dict[str, Any]) -> str:
        row = result["row"]
        case = by_title[row["scenario"]]
        rows[result["key"]] = _case_row(case, row)
        if (len(rows) - skipped) % 25 == 0:
            _write_cases_csv(out / "cases.csv", list(rows.values()))
        return f"{row['controller']} · case {case.index} · {outcome(row)}"

    ran = run_campaign(
        todo,
        runs_dir,
        backend=backend,
        workers=workers,
        scheduler=scheduler,
        factory=factory,
        post=stress_fields,
        keep=keep,
        on_result=on_result,
        progress=progress,
        total=len(specs),
        skipped=skipped,
        desc="stress",
    )
    all_rows = list(rows.values())
    _write_cases_csv(out / "cases.csv", all_rows)
    table = summarise_stress(all_rows, controllers)
    failures = _write_failures(fail_dir, cases, all_rows)
    doc = {
        "command": command,
        "n": n,
        "start": start,
        "seed": seed,
        "sensor": sensor,
        "faults": faults,
        "simulator": simulator,
        "criterion": {k: getattr(crit, k) for k in crit.__dataclass_fields__},
        "controllers": controllers,
        "controller_options": {k: dict(v) for k, v in (controller_options or {}).items()},
        "runs_planned": len(specs),
        "runs_finished": len(all_rows),
        "draw_wall_s": draw_s,
        "wall_s": _time.perf_counter() - wall0,
        "kinds": {k: sum(1 for c in cases if c.kind == k) for k in KINDS},
        "comfort_survivable_cases": sum(1 for c in cases if c.comfort_survivable),
        "draw_attempts": sum(c.attempts for c in cases),
        "table": table,
        "failures": [str(p.relative_to(out)) for p in failures],
    }
    doc["provenance"] = {**prov, "finished_utc": utc_now()}
    atomic_json(out / "stress.json", doc)
    (out / "summary.md").write_text(summary_markdown(doc), encoding="utf-8")
    return StressResult(all_rows, table, cases, out, failures, ran, skipped)


def _write_failures(
    folder: Path, cases: Sequence[StressCase], rows: Sequence[Mapping[str, Any]]
) -> list[Path]:
    """One scenario file per case that some controller failed, and ``index.csv`` saying who failed how."""
    failing: dict[int, list[tuple[str, str]]] = {}
    for r in rows:
        verdict = str(r["outcome"])
        if verdict != "ok":
            failing.setdefault(int(r["index"]), []).append((str(r["controller"]), verdict))
    if not failing:
        return []
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    index_rows = []
    for case in cases:
        if case.index not in failing:
            continue
        path = write_scenarios(folder / f"{case.scenario.slug}.toml", [case.scenario])
        paths.append(path)
        for controller, verdict in sorted(failing[case.index]):
            index_rows.append(
                {
                    "index": case.index,
                    "kind": case.kind,
                    "controller": controller,
                    "outcome": verdict,
                    "file": path.name,
                }
            )
    with (folder / "index.csv").open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=["index", "kind", "controller", "outcome", "file"])
        writer.writeheader()
        writer.writerows(index_rows)
    return paths


def stress_command(args: Any, command: str = "") -> StressResult:
    """``levelk-acc stress`` from parsed arguments (see scenarios.cli)."""
    controllers = parse_stress_controllers(args.controllers)
    controller_options = parse_controller_options(getattr(args, "set", []) or [], controllers)
    model, _source = resolve_model(args, controllers)
    return run_stress(
        args.n,
        args.seed,
        controllers,
        args.out,
        workers=args.workers,
        resume=args.resume,
        backend=args.backend,
        scheduler=args.scheduler,
        model=model,
        sensor=args.sensor,
        faults=args.faults,
        progress=not args.no_progress,
        command=command,
        start=args.start,
        simulator=getattr(args, "simulator", "project"),
        controller_options=controller_options,
    )


def read_stress(out_dir: str | Path) -> dict[str, Any]:
    """The ``stress.json`` of a finished sweep."""
    return json.loads((Path(out_dir) / "stress.json").read_text(encoding="utf-8"))
