"""Reports generated from the results table: Markdown, self-contained HTML, PNG plots.

Everything here reads the evaluation document (:func:`scenarios.evaluate.evaluate` writes it as
``results.json``) and the per-run time series; nothing is recomputed from the simulation. Units are
converted for people here, at the edge (km/h, L/100 km via :mod:`vehicle_models.units`).

Files: ``report.md`` (images linked from ``plots/``), ``report.html`` (the same content, images
embedded as base64 so the file stands alone), ``plots/<scenario>.png`` (speed, gap, acceleration and
fuel rate over time with the controllers overlaid), ``plots/fuel_saving.png`` (fuel saving vs the
baseline per scenario), ``plots/safety.png`` (minimum gap and minimum time-to-collision per scenario).
Every report starts with a provenance header: version, git commit, date, machine, solver versions.
"""

from __future__ import annotations

import base64
import datetime as _dt
import hashlib
import html
import math
import os
import platform
import socket
import subprocess
import sys
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from scenarios.metrics import BASELINE, MIN_TIME_GAP, SLOWER_FLAG_PCT
from scenarios.spec import slug
from vehicle_models import units
from vehicle_models._version import __version__

__all__ = ["provenance", "summary_table_markdown", "write_report"]

COLORS = {"cth": "#444444", "mpc-cv": "#1f77b4", "mpc-levelk": "#d62728", "mpc-oracle": "#2ca02c"}
EXTRA_COLORS = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
TTC_DISPLAY_CAP = 20.0  # s, larger minimum TTCs are drawn at the cap (and say "≥")
PACKAGES = (
    "casadi",
    "numpy",
    "scipy",
    "numba",
    "osqp",
    "scikit-learn",
    "control",
    "dask",
    "distributed",
    "matplotlib",
)


def _git(*args: str) -> str | None:
    root = Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return out


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo), else what platform knows."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def utc_now() -> str:
    """Now, UTC, to the second, ISO 8601 (the provenance's ``date_utc`` and ``finished_utc``)."""
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()


def provenance(
    model: str | None = None, seed: int = 0, extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Version, git commit, date (UTC), machine and solver/library versions of this evaluation."""
    commit = _git("rev-parse", "HEAD")
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    versions = {}
    for pkg in PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    try:
        import casadi as ca

        plugins = [p for p in ("ipopt", "osqp", "qpoases", "fatrop") if ca.has_nlpsol(p) or ca.has_conic(p)]
        versions["casadi_plugins"] = ", ".join(plugins)
    except Exception:  # pragma: no cover - casadi is a dependency
        pass
    prov: dict[str, Any] = {
        "levelk_acc_version": __version__,
        "git_commit": commit or "unknown (not a git checkout)",
        "git_dirty": bool(dirty) if dirty is not None else None,
        "date_utc": utc_now(),  # when it started
        "machine": {
            "hostname": socket.gethostname(),
            "platform": platform.platform(),
            "processor": _cpu_model(),
            "cpu_count": os.cpu_count(),
            "python": sys.version.split()[0],
        },
        "versions": versions,
        "seed": seed,
        "model": {"path": model, "sha256": _sha256(model)} if model else None,
    }
    if extra:
        prov.update(dict(extra))
    return prov


# ------------------------------------------------------------------------------------------------
# formatting
# ------------------------------------------------------------------------------------------------
def _num(value: Any, digits: int = 1, inf: str = "∞") -> str:
    if value is None:
        return "–"
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(v):
        return "–"
    if math.isinf(v):
        return inf
    return f"{v:.{digits}f}"


def _signed(value: Any, digits: int = 1) -> str:
    text = _num(value, digits)
    if text not in ("–", "∞") and not text.startswith("-"):
        text = "+" + text
    return text


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _html_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


SUMMARY_HEADER = (
    "controller",
    "fuel L/100 km",
    "saving vs cth %",
    "travel time Δ %",
    "collisions",
    "min gap m",
    "min TTC s",
    f"time gap < {MIN_TIME_GAP} s (s)",
    "RMS jerk m/s³",
    "solve p50/p99 ms",
    "predict p50/p99 ms",
    "fallbacks",
)


def _summary_rows(doc: Mapping[str, Any]) -> list[list[str]]:
    rows = []
    for name, s in doc["summary"].items():
        delta = _signed(s.get("travel_time_delta_pct"))
        if s.get("slower_than_baseline"):
            delta += " ⚠ slower"
        rows.append(
            [
                name,
                _num(s.get("fuel_l_per_100km"), 2),
                "(baseline)" if name == BASELINE else _signed(s.get("fuel_saving_vs_cth_pct"), 2),
                "(baseline)" if name == BASELINE else delta,
                str(s.get("collisions", 0)),
                _num(s.get("min_gap_m"), 1),
                _num(s.get("min_ttc_s"), 2),
                _num(s.get("time_below_0p8s_gap_s"), 1),
                _num(s.get("rms_jerk_mps3"), 2),
                f"{_num(s.get('solve_ms_p50'), 2)} / {_num(s.get('solve_ms_p99'), 2)}",
                f"{_num(s.get('predict_ms_p50'), 2)} / {_num(s.get('predict_ms_p99'), 2)}",
                str(s.get("fallbacks", 0)),
            ]
        )
    return rows


def summary_table_markdown(doc: Mapping[str, Any]) -> str:
    """The summary table (Markdown) and the prediction benefit line, as the CLI prints them."""
    table = _md_table(SUMMARY_HEADER, _summary_rows(doc))
    cap = doc.get("prediction_benefit_captured")
    note = doc.get("prediction_benefit_note") or ""
    line = (
        f"Prediction benefit captured (fuel_cv − fuel_levelk)/(fuel_cv − fuel_oracle): {_num(cap, 2)}"
        if cap is not None
        else f"Prediction benefit captured: – ({note})"
    )
    n = len(doc.get("fuel_scenarios", []))
    excluded = doc.get("excluded_scenarios", [])
    extra = f"Fuel figures over {n} scenario(s) valid for every controller"
    if excluded:
        extra += f"; excluded (collision, error or incomplete for some controller): {', '.join(excluded)}"
    return f"{table}\n\n{line}\n\n{extra}."


SCENARIO_HEADER = (
    "controller",
    "status",
    "fuel L/100 km",
    "saving %",
    "travel time s",
    "Δ time %",
    "mean km/h",
    "min gap m",
    "min TTC s",
    "< 0.8 s (s)",
    "peak decel m/s²",
    "RMS jerk m/s³",
    "fallbacks",
    "faults",
)


def _scenario_rows(rows: Sequence[Mapping[str, Any]]) -> list[list[str]]:
    out = []
    for r in rows:
        status = str(r.get("status"))
        if status == "collision":
            status = f"collision ({r.get('collision_kind')}, t={_num(r.get('collision_time_s'), 1)} s)"
        elif status == "error":
            status = "error: " + str(r.get("error", ""))[:120]
        delta = _signed(r.get("travel_time_delta_pct"))
        if r.get("slower_than_baseline"):
            delta += " ⚠"
        mean_kmh = r.get("mean_speed_mps")
        out.append(
            [
                str(r.get("controller")),
                status,
                _num(r.get("fuel_l_per_100km"), 2),
                "–" if r.get("controller") == BASELINE else _signed(r.get("fuel_saving_vs_cth_pct"), 2),
                _num(r.get("travel_time_s"), 1),
                "–" if r.get("controller") == BASELINE else delta,
                _num(units.mps_to_kmh(float(mean_kmh)) if mean_kmh is not None else math.nan, 1),
                _num(r.get("min_gap_m"), 1),
                _num(r.get("min_ttc_s"), 2),
                _num(r.get("time_below_0p8s_gap_s"), 1),
                _num(r.get("peak_decel_mps2"), 2),
                _num(r.get("rms_jerk_mps3"), 2),
                str(r.get("fallbacks", 0)),
                str(r.get("faults", 0)),
            ]
        )
    return out


def _provenance_lines(prov: Mapping[str, Any]) -> list[tuple[str, str]]:
    m = prov.get("machine", {})
    versions = prov.get("versions", {})
    lines = [
        ("levelk-acc", str(prov.get("levelk_acc_version"))),
        (
            "git commit",
            f"{prov.get('git_commit')}{' (uncommitted changes)' if prov.get('git_dirty') else ''}",
        ),
        (
            "date (UTC)",
            f"started {prov.get('date_utc')}"
            + (f", finished {prov['finished_utc']}" if prov.get("finished_utc") else ""),
        ),
        (
            "machine",
            f"{m.get('hostname')} · {m.get('platform')} · {m.get('processor')} · {m.get('cpu_count')} CPUs · "
            f"Python {m.get('python')}",
        ),
        ("solvers and libraries", ", ".join(f"{k} {v}" for k, v in versions.items())),
        ("seed", str(prov.get("seed"))),
    ]
    model = prov.get("model")
    if model:
        lines.append(("fusion model", f"{model.get('path')} (sha256 {str(model.get('sha256'))[:16]}…)"))
    for key in ("command", "model_source", "suite"):
        if prov.get(key):
            lines.append((key.replace("_", " "), str(prov[key])))
    return lines


# ------------------------------------------------------------------------------------------------
# plots (matplotlib, headless)
# ------------------------------------------------------------------------------------------------
def _color(name: str, order: Sequence[str]) -> str:
    if name in COLORS:
        return COLORS[name]
    return EXTRA_COLORS[order.index(name) % len(EXTRA_COLORS)] if name in order else "#999999"


def _arr(series: Mapping[str, Any], key: str) -> np.ndarray:
    return np.array([math.nan if v is None else v for v in series.get(key, [])], dtype=float)


def plot_scenario(
    path: Path, title: str, runs: Mapping[str, Mapping[str, Any]], order: Sequence[str]
) -> Path:
    """Speed, gap, acceleration and fuel rate over time, one line per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True, constrained_layout=True)
    lead_drawn = False
    for name in order:
        s = runs.get(name)
        if not s or not s.get("t"):
            continue
        t = _arr(s, "t")
        c = _color(name, order)
        axes[0].plot(t, units.mps_to_kmh(_arr(s, "v")), color=c, lw=1.4, label=name)
        if not lead_drawn:
            axes[0].plot(
                t, units.mps_to_kmh(_arr(s, "lead_v")), color="#aaaaaa", lw=1.0, ls="--", label="leader"
            )
            lead_drawn = True
        axes[1].plot(t, _arr(s, "gap"), color=c, lw=1.4)
        axes[2].plot(t, _arr(s, "a"), color=c, lw=1.2)
        axes[3].plot(t, _arr(s, "fuel_rate"), color=c, lw=1.0)
    axes[0].set_ylabel("speed, km/h")
    axes[1].set_ylabel("gap to leader, m")
    axes[2].set_ylabel("acceleration, m/s²")
    axes[3].set_ylabel("fuel rate, g/s")
    axes[3].set_xlabel("time, s")
    axes[0].legend(loc="best", fontsize=8, ncol=3)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_fuel_saving(
    path: Path, rows: Sequence[Mapping[str, Any]], scenarios: Sequence[str], order: Sequence[str]
) -> Path:
    """Fuel saving vs the baseline per scenario (bars; a cross where there is no valid figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    others = [c for c in order if c != BASELINE]
    by = {(r["scenario"], r["controller"]): r for r in rows}
    fig, ax = plt.subplots(
        figsize=(9, 0.45 * max(len(scenarios), 1) * max(len(others), 1) / 2 + 1.8), constrained_layout=True
    )
    height = 0.8 / max(len(others), 1)
    y0 = np.arange(len(scenarios))
    for k, c in enumerate(others):
        vals = []
        for s in scenarios:
            r = by.get((s, c))
            v = (
                float(r["fuel_saving_vs_cth_pct"])
                if r is not None and r.get("fuel_saving_vs_cth_pct") is not None
                else math.nan
            )
            vals.append(v)
        vals_arr = np.array(vals)
        ys = y0 + (k - (len(others) - 1) / 2) * height
        ax.barh(ys, np.nan_to_num(vals_arr), height=height * 0.9, color=_color(c, order), label=c)
        for yy, v in zip(ys, vals_arr, strict=True):
            if not math.isfinite(v):
                ax.plot(0, yy, "x", color=_color(c, order))
    ax.axvline(0, color="k", lw=0.8)
    ax.set_yticks(y0, [s[:38] for s in scenarios], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel(f"fuel saving vs {BASELINE}, % (KE-corrected; × = no valid figure)")
    if others:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, f"only the baseline ({BASELINE}) was run", transform=ax.transAxes, ha="center")
    ax.grid(True, axis="x", alpha=0.3)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_safety(
    path: Path, rows: Sequence[Mapping[str, Any]], scenarios: Sequence[str], order: Sequence[str]
) -> Path:
    """Minimum gap and minimum TTC per scenario and controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = {(r["scenario"], r["controller"]): r for r in rows}
    fig, axes = plt.subplots(
        1, 2, figsize=(11, 0.35 * max(len(scenarios), 1) + 2.0), sharey=True, constrained_layout=True
    )
    height = 0.8 / max(len(order), 1)
    y0 = np.arange(len(scenarios))
    for k, c in enumerate(order):
        gaps, ttcs = [], []
        for s in scenarios:
            r = by.get((s, c)) or {}
            g = r.get("min_gap_m")
            t = r.get("min_ttc_s")
            gaps.append(math.nan if g is None else float(g))
            tt = math.inf if t is None else float(t)
            ttcs.append(min(tt, TTC_DISPLAY_CAP) if not math.isnan(tt) else math.nan)
        ys = y0 + (k - (len(order) - 1) / 2) * height
        axes[0].barh(ys, np.nan_to_num(gaps), height=height * 0.9, color=_color(c, order), label=c)
        axes[1].barh(ys, np.nan_to_num(ttcs), height=height * 0.9, color=_color(c, order))
    axes[0].set_yticks(y0, [s[:38] for s in scenarios], fontsize=8)
    axes[0].invert_yaxis()
    axes[0].set_xlabel("minimum gap to the leader, m")
    axes[1].set_xlabel(f"minimum time-to-collision, s (drawn at most {TTC_DISPLAY_CAP:.0f})")
    axes[1].axvline(1.0, color="r", lw=0.8, ls="--")
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.grid(True, axis="x", alpha=0.3)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------------
_CSS = (
    "body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:1em 0;font-size:0.85em}"
    "th,td{border:1px solid #ccc;padding:3px 7px;text-align:right}th{background:#f2f2f2}"
    "td:first-child,th:first-child{text-align:left}img{max-width:100%}"
    "dl{display:grid;grid-template-columns:max-content auto;gap:2px 12px;font-size:0.9em}dt{font-weight:600}"
)


def write_report(
    out_dir: str | Path,
    doc: Mapping[str, Any],
    series: Mapping[str, Mapping[str, Any]],
    scenarios: Sequence[str] | None = None,
) -> dict[str, Path]:
    """Write ``report.md``, ``report.html`` and ``plots/*.png`` under ``out_dir`` from the evaluation
    document ``doc`` and the per-run series (keyed ``<scenario slug>__<controller>``)."""
    out = Path(out_dir)
    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    rows = list(doc["rows"])
    order = list(doc.get("controllers") or dict.fromkeys(r["controller"] for r in rows))
    titles = list(scenarios or dict.fromkeys(r["scenario"] for r in rows))
    files: dict[str, Path] = {}
    images: list[tuple[str, Path]] = []
    images.append(
        ("Fuel saving per scenario", plot_fuel_saving(plots / "fuel_saving.png", rows, titles, order))
    )
    images.append(("Safety margins", plot_safety(plots / "safety.png", rows, titles, order)))
    per_scenario_img: dict[str, Path] = {}
    for title in titles:
        runs = {c: series.get(f"{slug(title)}__{c}", {}) for c in order}
        if any(s.get("t") for s in runs.values()):
            per_scenario_img[title] = plot_scenario(plots / f"{slug(title)}.png", title, runs, order)

    prov = doc.get("provenance", {})
    prov_lines = _provenance_lines(prov)
    summary_md = summary_table_markdown(doc)
    protocol = doc.get("protocol", {})
    protocol_text = (
        "Every controller drives the same truck through the same scenario with the same seeded traffic; "
        "each run ends when the truck has driven the scenario's distance. "
        f"Fuel: {protocol.get('fuel_model', '')}, "
        f"corrected for the final kinetic energy against the baseline ({BASELINE}): "
        f"{protocol.get('ke_correction', '')}. A run with a collision has no valid fuel figure; a controller "
        f"more than {SLOWER_FLAG_PCT:.0f} % slower than the baseline is flagged (⚠)."
    )

    md = ["# levelk-acc evaluation report", ""]
    md += [f"- **{k}**: {v}" for k, v in prov_lines]
    md += ["", "## Summary", "", summary_md, "", protocol_text, ""]
    errors = doc.get("errors") or {}
    if errors:
        md += ["## Failed runs", ""]
        md += [
            f"- `{k}`: {str(v).strip().splitlines()[-1] if str(v).strip() else ''}" for k, v in errors.items()
        ]
        md += [""]
    md += [
        "![Fuel saving per scenario](plots/fuel_saving.png)",
        "",
        "![Safety margins](plots/safety.png)",
        "",
    ]
    md += ["## Scenarios", ""]
    by_scenario: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_scenario.setdefault(r["scenario"], []).append(r)
    for title in titles:
        srows = sorted(
            by_scenario.get(title, []),
            key=lambda r: order.index(r["controller"]) if r["controller"] in order else 99,
        )
        md += [f"### {title}", "", _md_table(SCENARIO_HEADER, _scenario_rows(srows)), ""]
        if title in per_scenario_img:
            md += [f"![{title}](plots/{per_scenario_img[title].name})", ""]
    (out / "report.md").write_text("\n".join(md), encoding="utf-8")
    files["md"] = out / "report.md"

    def img_tag(alt: str, path: Path) -> str:
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        return (
            f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(alt)}</figcaption></figure>"
        )

    summary_html = _html_table(SUMMARY_HEADER, _summary_rows(doc))
    rest = summary_md.split("\n\n", 1)[1] if "\n\n" in summary_md else ""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>levelk-acc evaluation report</title>',
        "<style>" + _CSS + "</style></head><body>",
        "<h1>levelk-acc evaluation report</h1>",
        "<dl>"
        + "".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(v)}</dd>" for k, v in prov_lines)
        + "</dl>",
        "<h2>Summary</h2>",
        summary_html,
        "".join(f"<p>{html.escape(p)}</p>" for p in rest.split("\n\n") if p.strip()),
        f"<p>{html.escape(protocol_text)}</p>",
    ]
    if errors:
        parts.append("<h2>Failed runs</h2><ul>")
        parts += [
            f"<li><code>{html.escape(k)}</code><pre>{html.escape(str(v))}</pre></li>"
            for k, v in errors.items()
        ]
        parts.append("</ul>")
    parts += [img_tag(alt, p) for alt, p in images]
    parts.append("<h2>Scenarios</h2>")
    for title in titles:
        srows = sorted(
            by_scenario.get(title, []),
            key=lambda r: order.index(r["controller"]) if r["controller"] in order else 99,
        )
        parts += [f"<h3>{html.escape(title)}</h3>", _html_table(SCENARIO_HEADER, _scenario_rows(srows))]
        if title in per_scenario_img:
            parts.append(img_tag(title, per_scenario_img[title]))
    parts.append("</body></html>")
    (out / "report.html").write_text("\n".join(parts), encoding="utf-8")
    files["html"] = out / "report.html"
    files["plots"] = plots
    return files
