"""The "Fuel by two models" section of a SUMO evaluation's report: the project's CIRCLES figure and
SUMO's HBEFA4 figure side by side (:mod:`scenarios.campaign.sumo_fuel` computes them)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from scenarios.metrics import BASELINE

__all__ = ["SUMO_HEADER", "SUMO_SECTION_TITLE", "sumo_rows", "sumo_summary_markdown"]

SUMO_SECTION_TITLE = "Fuel by two models (SUMO co-simulation)"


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


def sumo_rows(doc: Mapping[str, Any]) -> list[list[str]]:
    """The two-fuel-model table's cells (:data:`SUMO_HEADER`), one row per controller."""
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
    lines += ["| " + " | ".join(r) + " |" for r in sumo_rows(doc)]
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
