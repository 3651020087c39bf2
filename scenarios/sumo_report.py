"""``levelk-acc evaluate --simulator sumo``: the evaluation in SUMO, with fuel from two models.

:func:`evaluate_sumo_command` resolves the SUMO scenarios
(:func:`scenarios.sumo_suite.resolve_sumo_scenarios`), runs :func:`scenarios.evaluate.evaluate` with
``simulator="sumo"`` (the same runs, resume, backends, results table, summary and report as the
project's simulator), then adds SUMO's own fuel figure beside the project's:

* per run (:func:`add_sumo_fuel_fields`): ``sumo_fuel_corr_g`` — SUMO's HBEFA4 fuel for the truck up to
  the distance, with the same kinetic-energy correction against ``cth``'s final speed as the project's
  figure (η = 0.40, LHV = 42.8 MJ/kg) —, ``sumo_fuel_l_per_100km`` and ``sumo_fuel_saving_vs_cth_pct``;
* per controller (:func:`sumo_fuel_summary`): both models' L/100 km and saving against ``cth`` over the
  scenarios valid for every controller (the same set as the project's figures), the collisions and
  margins, and the prediction benefit captured by each fuel model;
* ``results.json`` gains ``sumo`` (that summary, the emission class, the SUMO versions),
  ``results.csv`` the SUMO columns, ``report.md``/``report.html`` a "Fuel by two models" section.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, MutableMapping, Sequence
from pathlib import Path
from typing import Any

from scenarios.metrics import BASELINE, kinetic_energy_correction_g
from vehicle_models import units

__all__ = [
    "SUMO_COLUMNS",
    "add_sumo_fuel_fields",
    "evaluate_sumo_command",
    "sumo_fuel_summary",
    "sumo_summary_markdown",
]

SUMO_COLUMNS = (
    "sumo_fuel_g",
    "sumo_fuel_corr_g",
    "sumo_fuel_l_per_100km",
    "sumo_fuel_saving_vs_cth_pct",
    "sumo_emission_class",
    "sumo_position_error_m",
    "sumo_speed_error_mps",
    "sumo_backend",
)


def _ok(row: Mapping[str, Any]) -> bool:
    return row.get("status") == "ok" and bool(row.get("fuel_valid"))


def add_sumo_fuel_fields(
    rows: Sequence[MutableMapping[str, Any]], mass: float, baseline: str = BASELINE
) -> Sequence[MutableMapping[str, Any]]:
    """Add SUMO's KE-corrected fuel, L/100 km and saving against the baseline to every row (in place)."""
    ref_by = {r["scenario"]: r for r in rows if r.get("controller") == baseline and _ok(r)}
    for row in rows:
        ref = ref_by.get(row["scenario"])
        raw = float(row.get("sumo_fuel_g", math.nan) or math.nan)
        if _ok(row) and ref is not None and math.isfinite(raw):
            corr = kinetic_energy_correction_g(float(row["v_end_mps"]), float(ref["v_end_mps"]), mass)
            fuel = raw + corr
            ref_fuel = float(ref["sumo_fuel_g"])
            row["sumo_fuel_corr_g"] = fuel
            row["sumo_fuel_l_per_100km"] = float(units.l_per_100km(fuel, row["distance_m"]))
            row["sumo_fuel_saving_vs_cth_pct"] = 100.0 * (1.0 - fuel / ref_fuel) if ref_fuel > 0 else math.nan
        else:
            row["sumo_fuel_corr_g"] = math.nan
            row["sumo_fuel_l_per_100km"] = math.nan
            row["sumo_fuel_saving_vs_cth_pct"] = math.nan
    return rows


def _captured(totals: Mapping[str, float]) -> float | None:
    need = ("mpc-cv", "mpc-levelk", "mpc-oracle")
    if not all(n in totals and math.isfinite(totals[n]) for n in need):
        return None
    f_cv, f_lk, f_or = (totals[n] for n in need)
    return (f_cv - f_lk) / (f_cv - f_or) if f_cv - f_or > 1e-9 else None


def sumo_fuel_summary(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], fuel_scenarios: Sequence[str]
) -> dict[str, Any]:
    """Per controller, both fuel models over ``fuel_scenarios`` (valid for every controller), and the
    prediction benefit captured by each (``None`` where it is not defined)."""
    by = {(r["scenario"], r["controller"]): r for r in rows}
    per: dict[str, Any] = {}
    totals: dict[str, dict[str, float]] = {"project": {}, "sumo": {}}
    for c in controllers:
        mine = [by[(s, c)] for s in fuel_scenarios if (s, c) in by]
        entry: dict[str, Any] = {"fuel_scenarios": len(mine)}
        if len(mine) == len(fuel_scenarios) and mine:
            dist = sum(float(r["distance_m"]) for r in mine)
            for model, key in (("project", "fuel_corr_g"), ("sumo", "sumo_fuel_corr_g")):
                total = sum(float(r.get(key, math.nan)) for r in mine)
                totals[model][c] = total
                entry[f"{model}_fuel_corr_g_total"] = total
                entry[f"{model}_fuel_l_per_100km"] = float(units.l_per_100km(total, dist))
            time_total = sum(float(r["travel_time_s"]) for r in mine)
            entry["travel_time_s_total"] = time_total
        per[c] = entry
    for c, entry in per.items():
        for model in ("project", "sumo"):
            base = totals[model].get(BASELINE, math.nan)
            mine_total = totals[model].get(c, math.nan)
            entry[f"{model}_saving_vs_cth_pct"] = (
                100.0 * (1.0 - mine_total / base) if math.isfinite(base) and base > 0 else math.nan
            )
        base_t = per.get(BASELINE, {}).get("travel_time_s_total", math.nan)
        entry["travel_time_delta_pct"] = (
            100.0 * (entry.get("travel_time_s_total", math.nan) / base_t - 1.0)
            if math.isfinite(base_t) and base_t > 0
            else math.nan
        )
        ran = [r for r in rows if r["controller"] == c and r.get("status") != "error"]
        entry["collisions"] = sum(1 for r in ran if bool(r.get("collision")))
        gaps = [float(r["min_gap_m"]) for r in ran if math.isfinite(float(r.get("min_gap_m", math.nan)))]
        ttcs = [float(r["min_ttc_s"]) for r in ran if not math.isnan(float(r.get("min_ttc_s", math.nan)))]
        entry["min_gap_m"] = min(gaps) if gaps else math.nan
        entry["min_ttc_s"] = min(ttcs) if ttcs else math.nan
        below = [float(r.get("time_below_0p8s_gap_s") or 0.0) for r in ran]
        entry["time_below_0p8s_gap_s"] = float(sum(below))
        err = [float(r["sumo_position_error_m"]) for r in ran if r.get("sumo_position_error_m") is not None]
        entry["sumo_position_error_m"] = max(err) if err else math.nan
    return {
        "summary": per,
        "prediction_benefit_captured": {m: _captured(totals[m]) for m in ("project", "sumo")},
        "fuel_scenarios": list(fuel_scenarios),
    }


def _num(value: Any, digits: int) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    if math.isnan(v):
        return "–"
    if math.isinf(v):
        return "∞"
    return f"{v:.{digits}f}"


def _signed(value: Any, digits: int) -> str:
    text = _num(value, digits)
    return text if text in ("–", "∞") or text.startswith("-") else "+" + text


SUMO_HEADER = (
    "controller",
    "CIRCLES L/100 km",
    "saving vs cth % (CIRCLES)",
    "HBEFA4 L/100 km",
    "saving vs cth % (HBEFA4)",
    "travel time Δ %",
    "collisions",
    "min gap m",
    "min TTC s",
    "time gap < 0.8 s (s)",
)


def _rows(doc: Mapping[str, Any]) -> list[list[str]]:
    out = []
    for name, s in doc["sumo"]["summary"].items():
        base = name == BASELINE
        out.append(
            [
                name,
                _num(s.get("project_fuel_l_per_100km"), 2),
                "(baseline)" if base else _signed(s.get("project_saving_vs_cth_pct"), 2),
                _num(s.get("sumo_fuel_l_per_100km"), 2),
                "(baseline)" if base else _signed(s.get("sumo_saving_vs_cth_pct"), 2),
                "(baseline)" if base else _signed(s.get("travel_time_delta_pct"), 1),
                str(s.get("collisions", 0)),
                _num(s.get("min_gap_m"), 1),
                _num(s.get("min_ttc_s"), 2),
                _num(s.get("time_below_0p8s_gap_s"), 1),
            ]
        )
    return out


def sumo_summary_markdown(doc: Mapping[str, Any]) -> str:
    """The two-fuel-model table and the benefit lines (Markdown), as the CLI prints them."""
    sumo = doc["sumo"]
    lines = ["| " + " | ".join(SUMO_HEADER) + " |", "|" + "|".join("---" for _ in SUMO_HEADER) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in _rows(doc)]
    cap = sumo["prediction_benefit_captured"]
    lines += [
        "",
        "Prediction benefit captured (fuel_cv − fuel_levelk)/(fuel_cv − fuel_oracle): "
        f"CIRCLES {_num(cap.get('project'), 2)}, HBEFA4 {_num(cap.get('sumo'), 2)}",
        "",
        f"Fuel: CIRCLES Class 8 (the project's evaluation model, on the plant's 10 ms samples) and SUMO's "
        f"{sumo['emission_class']} for the truck (getFuelConsumption, mg/s per 50 ms step); both "
        f"KE-corrected against cth; over {len(sumo['fuel_scenarios'])} scenario(s) valid for every "
        "controller.",
    ]
    return "\n".join(lines)


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    from scenarios.evaluate import CSV_COLUMNS, write_csv

    write_csv(path, rows, [*CSV_COLUMNS, *SUMO_COLUMNS])


def _add_to_report(out: Path, doc: Mapping[str, Any]) -> None:
    md_path, html_path = out / "report.md", out / "report.html"
    title = "## Fuel by two models (SUMO co-simulation)"
    section = f"{title}\n\n{sumo_summary_markdown(doc)}\n\n"
    if md_path.is_file():
        text = md_path.read_text(encoding="utf-8")
        if title not in text:
            text = text.replace("\n## Scenarios\n", f"\n{section}## Scenarios\n", 1)
        md_path.write_text(text, encoding="utf-8")
    if html_path.is_file():
        text = html_path.read_text(encoding="utf-8")
        if "Fuel by two models" not in text:
            head = "".join(f"<th>{html.escape(h)}</th>" for h in SUMO_HEADER)
            body = "".join(
                "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in _rows(doc)
            )
            rest = sumo_summary_markdown(doc).split("\n\n", 1)[1]
            block = (
                "<h2>Fuel by two models (SUMO co-simulation)</h2>"
                f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
                + "".join(f"<p>{html.escape(p)}</p>" for p in rest.split("\n\n") if p.strip())
            )
            text = text.replace("<h2>Scenarios</h2>", block + "<h2>Scenarios</h2>", 1)
            html_path.write_text(text, encoding="utf-8")


def finish_sumo_evaluation(result: Any, controllers: Sequence[str], mass: float, emission_class: str) -> Any:
    """Add SUMO's fuel to a finished ``evaluate(simulator="sumo")``: rows, results.json/csv, report."""
    from scenarios.evaluate import EvaluationResult, _atomic_json
    from scenarios.sumo import sumo_versions

    rows = add_sumo_fuel_fields(result.rows, mass)
    doc = dict(result.summary)
    sumo = sumo_fuel_summary(rows, controllers, doc.get("fuel_scenarios", []))
    sumo["emission_class"] = emission_class
    sumo["versions"] = sumo_versions()
    doc["sumo"] = sumo
    doc["rows"] = list(rows)
    doc["protocol"] = dict(doc.get("protocol", {})) | {
        "simulator": "SUMO co-simulation (scenarios.sumo): SUMO's traffic, the project's truck plant",
        "sumo_fuel_model": f"SUMO {emission_class}, getFuelConsumption (mg/s), same KE correction",
    }
    out = Path(result.out_dir)
    _atomic_json(out / "results.json", doc)
    _write_csv(out / "results.csv", rows)
    _add_to_report(out, doc)
    return EvaluationResult(
        rows=list(rows),
        summary=doc,
        out_dir=out,
        files=result.files,
        skipped=result.skipped,
        ran=result.ran,
    )


def evaluate_sumo_command(args: Any, command: str = "") -> Any:
    """``levelk-acc evaluate --simulator sumo`` from parsed arguments (see scenarios.cli)."""
    from scenarios.controllers import parse_controllers
    from scenarios.evaluate import evaluate, parse_controller_options, resolve_model, run_options, with_scale
    from scenarios.simulator import SimOptions
    from scenarios.sumo import TRUCK_EMISSION_CLASS, require_sumo, sumo_versions
    from scenarios.sumo_suite import resolve_sumo_scenarios

    require_sumo()
    controllers = parse_controllers(args.controllers)
    scenarios, where, notes = resolve_sumo_scenarios(args.suite, args.scenario)
    if args.quick:
        scenarios = with_scale(scenarios, 0.25)
    model, model_source = resolve_model(args, controllers)
    controller_options = parse_controller_options(getattr(args, "set", []) or [], controllers)
    versions = sumo_versions()
    result = evaluate(
        scenarios,
        controllers,
        args.out,
        model=model,
        controller_options=controller_options,
        **run_options(args),
        extra_provenance={
            "command": command,
            "suite": f"SUMO co-simulation (eclipse-sumo {versions.get('eclipse-sumo')}, libsumo "
            f"{versions.get('libsumo')}, traci {versions.get('traci')}; truck emission class "
            f"{TRUCK_EMISSION_CLASS}): {where}" + ("; " + "; ".join(notes) if notes else ""),
            "model_source": model_source,
            "controller_options": controller_options,
        },
        simulator="sumo",
    )
    return finish_sumo_evaluation(result, controllers, SimOptions().truck.mass, TRUCK_EMISSION_CLASS)
