"""The stress sweep's summary: the per-controller table (:func:`summarise_stress`), as Markdown
(:func:`table_markdown`, printed by the CLI) and the sweep's ``summary.md`` page."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from scenarios.report import render_markdown

__all__ = ["as_bool", "summarise_stress", "summary_markdown", "table_markdown"]


def as_bool(value: Any) -> bool:
    """A table cell read as a flag: ``"true"`` (a CSV cell) or a truthy value; NaN and ``None`` are false."""
    if isinstance(value, str):
        return value.lower() == "true"
    return (
        bool(value) if value is not None and not (isinstance(value, float) and math.isnan(value)) else False
    )


def summarise_stress(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """Per-controller table: runs, errors, collisions (by kind), near misses, fallbacks, ISO
    exceedances (all cases, and among the cases survivable within 3.5 m/s²), minimum gap and TTC."""
    table: dict[str, dict[str, Any]] = {}
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]
        ran = [r for r in mine if r.get("status") != "error"]
        comfort = [r for r in ran if as_bool(r.get("comfort_survivable"))]

        def count(rs: Sequence[Mapping[str, Any]], key: str) -> int:
            return sum(1 for r in rs if as_bool(r.get(key)))

        kinds: dict[str, int] = {}
        for r in ran:
            if as_bool(r.get("collision")):
                kinds[str(r.get("collision_kind"))] = kinds.get(str(r.get("collision_kind")), 0) + 1
        gaps = [float(r["min_gap_m"]) for r in ran if _finite(r.get("min_gap_m"))]
        ttcs = [
            float(r["min_ttc_s"]) for r in ran if r.get("min_ttc_s") is not None and not _nan(r["min_ttc_s"])
        ]
        table[c] = {
            "runs": len(mine),
            "errors": len(mine) - len(ran),
            "collisions": count(ran, "collision"),
            "collision_kinds": kinds,
            "near_misses": count(ran, "near_miss"),
            "fallback_runs": count(ran, "fallback_runs"),
            "controller_failed_runs": count(ran, "controller_failed"),
            "fallback_cycles": int(sum(int(float(r.get("fallbacks") or 0)) for r in ran)),
            "iso_decel_exceeded": count(ran, "iso_decel_exceeded"),
            "iso_jerk_exceeded": count(ran, "iso_jerk_exceeded"),
            "iso_accel_exceeded": count(ran, "iso_accel_exceeded"),
            "comfort_cases": len(comfort),
            "iso_decel_exceeded_comfort_cases": count(comfort, "iso_decel_exceeded"),
            "min_gap_m": min(gaps) if gaps else math.nan,
            "min_ttc_s": min(ttcs) if ttcs else math.nan,
            "time_below_0p8s_gap_s": float(
                sum(float(r["time_below_0p8s_gap_s"]) for r in ran if _finite(r.get("time_below_0p8s_gap_s")))
            ),
        }
    return table


def _finite(value: Any) -> bool:
    try:
        return value is not None and math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _nan(value: Any) -> bool:
    try:
        return math.isnan(float(value))
    except (TypeError, ValueError):
        return True


def table_markdown(table: Mapping[str, Mapping[str, Any]]) -> str:
    """The per-controller table as Markdown."""
    head = (
        "| controller | runs | errors | collisions | near misses (TTC < 1 s) | runs with fallbacks "
        "(cycles) | runs where the controller itself failed | ISO decel > limit (2 s avg) | "
        "ISO decel > limit, comfort-survivable cases | "
        "ISO jerk > limit (1 s avg) | accel > 2 m/s² | min gap m | min TTC s |"
    )
    lines = [head, "|" + "---|" * 13]
    for c, e in table.items():
        kinds = ", ".join(f"{k} {v}" for k, v in sorted(e["collision_kinds"].items()))
        coll = f"{e['collisions']}" + (f" ({kinds})" if kinds else "")
        lines.append(
            f"| {c} | {e['runs']} | {e['errors']} | {coll} | {e['near_misses']} | "
            f"{e['fallback_runs']} ({e['fallback_cycles']}) | {e.get('controller_failed_runs', 0)} | "
            f"{e['iso_decel_exceeded']} | "
            f"{e['iso_decel_exceeded_comfort_cases']} of {e['comfort_cases']} | {e['iso_jerk_exceeded']} | "
            f"{e['iso_accel_exceeded']} | {_fmt(e['min_gap_m'], 1)} | {_fmt(e['min_ttc_s'], 2)} |"
        )
    return "\n".join(lines)


def _fmt(value: Any, nd: int) -> str:
    if not _finite(value):
        return "–" if _nan(value) else "∞"
    return f"{float(value):.{nd}f}"


def summary_markdown(doc: Mapping[str, Any]) -> str:
    """The sweep's summary page (criterion, command, table), from the template
    ``scenarios/report/templates/stress_summary.md.j2``."""
    return render_markdown(
        "stress_summary.md.j2", doc=doc, crit=doc["criterion"], table=table_markdown(doc["table"])
    )
