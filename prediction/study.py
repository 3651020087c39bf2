"""The seed's open questions, measured: ``levelk-acc study belief|depth|neighbours|sequences``.

Each study runs the level-k predictor alone along recorded (or simulated) traffic, exactly as the
evaluation does (:func:`prediction.evaluate.levelk_outputs`: one predictor per recording, scenes in
time order, beliefs updated from the measured states), once per setting of one group of
hyper-parameters, everything else at the configuration given (default: the project's
:class:`~prediction.levelk.LevelKConfig`). It writes a results table first (``DIR/<study>.csv`` and
``.json``), then the Markdown report and plots generated from it (``DIR/<study>.md``, ``.png``), with a
header recording the version, commit, date and machine.

Studies (the seed's questions):

``belief``
    initial belief ``P(k)`` (:attr:`~prediction.levelk.belief.BeliefConfig.prior`) × update step ``δ``
    (:attr:`~prediction.levelk.belief.BeliefConfig.delta`). The seed: "slow updates lower confidence, fast
    ones misclassify". Columns: accuracy, balanced accuracy, macro-F1, lane-change detection rate
    and mean detection lead (:mod:`prediction.evaluate`), and the *confidence*: the mean over the
    samples of the target's largest ``P(k)``.
``depth``
    reasoning depth ``K`` (levels ``0…K``; the seed suggests {0, 1} may be enough): the same
    accuracy columns beside the predictor's latency — CPU time per recorded scene in this run (every
    sampled vehicle a target) and the ``levelk-acc bench predict`` cycle (8 vehicles, ego's targets,
    CPU p50/p99 of :func:`prediction.bench.bench_cycle`).
``neighbours``
    the number of vehicles a target's game includes
    (:attr:`~prediction.levelk.Neighbourhood.max_vehicles`), with the same accuracy and latency
    columns (the bench cycle then has that many vehicles).
``sequences``
    maneuver sequences at H = 3 and 5 s for the SVM, level-k and fused predictors, double lane changes
    as their own row (:func:`prediction.evaluate.evaluate_sequences`; needs ``--model`` and
    ``--train-data``).

**Selection.** The score of a setting is the mean of balanced accuracy and macro-F1 (the fusion's
validation score, :func:`prediction.fusion.validation_score`): plain accuracy would reward predicting
the majority class. The report's recommendation is the best score; for depth and neighbourhood size,
where cost matters, the cheapest setting whose score is within ``tolerance`` (0.005) of the best.
Recommendations are measured on whatever data the study is given: run it on *training* splits only
(docs/study.md has the commands and the numbers that set the defaults).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import json
import platform
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from prediction.data.dataset import SampleTable, build_samples
from prediction.data.features import FeatureConfig
from prediction.data.labels import LabelConfig
from prediction.data.tracks import TrackSet
from prediction.evaluate import levelk_outputs, load_data, prediction_metrics
from prediction.levelk import LevelKConfig, LevelKPredictor
from vehicle_models._version import __version__

__all__ = [
    "QUICK_GRID",
    "STUDIES",
    "StudyGrid",
    "belief_study",
    "depth_study",
    "neighbours_study",
    "run_study",
    "score",
]

STUDIES = ("belief", "depth", "neighbours", "sequences")
TOLERANCE = 0.005  # score points within which a cheaper setting is as good


@dataclass(frozen=True)
class StudyGrid:
    """The settings each study tries (``priors``: weights of P(level 0…K), normalised)."""

    priors: tuple[tuple[float, ...], ...] = (
        (1.0, 1.0, 1.0),
        (2.0, 1.0, 1.0),
        (1.0, 2.0, 1.0),
        (1.0, 1.0, 2.0),
    )
    deltas: tuple[float, ...] = (0.1, 0.3, 1.0, 3.0)
    levels: tuple[int, ...] = (0, 1, 2)
    neighbours: tuple[int, ...] = (4, 6, 8, 12, 16)
    bench_cycles: int = 100


QUICK_GRID = StudyGrid(
    priors=((1.0, 1.0, 1.0), (2.0, 1.0, 1.0)),
    deltas=(0.3, 1.0),
    levels=(1, 2),
    neighbours=(4, 8),
    bench_cycles=5,
)


def score(metrics: dict[str, Any]) -> float:
    """Mean of balanced accuracy and macro-F1 (see the module docstring)."""
    return 0.5 * (float(metrics["balanced_accuracy"]) + float(metrics["macro_f1"]))


@dataclass(frozen=True, eq=False)
class _Data:
    tracksets: list[TrackSet]
    samples: SampleTable
    horizon_s: float


def _data(
    paths: Sequence[str], horizon_s: float, stride_s: float, time_range: tuple[float, float] | None
) -> _Data:
    sets = load_data(paths)
    samples = build_samples(sets, FeatureConfig(), LabelConfig(horizon_s=horizon_s), stride_s=stride_s,
                            time_range=time_range)  # fmt: skip
    if len(samples) == 0:
        raise ValueError("study: no labelled samples in the data (tracks shorter than the horizon?)")
    return _Data(sets, samples, horizon_s)


def _at_horizon(config: LevelKConfig, horizon_s: float) -> LevelKConfig:
    """``config`` reading its candidates' outcomes at the labels' horizon (as the evaluation does)."""
    changes: dict[str, Any] = {"label_horizon": horizon_s}
    if config.horizon < horizon_s:
        changes["horizon"] = horizon_s
    return dataclasses.replace(config, **changes)


def _run(data: _Data, config: LevelKConfig) -> dict[str, Any]:
    """One setting: the level-k predictor's metrics along the data and its CPU time per scene."""
    cfg = _at_horizon(config, data.horizon_s)
    out = levelk_outputs(data.tracksets, data.samples, lambda: LevelKPredictor(cfg))
    m = prediction_metrics(out.proba, data.samples)
    lc = [m["per_class"][c]["recall"] for c in ("left", "right") if m["per_class"][c]["support"]]
    cpu = out.scene_cpu_ms
    return {
        "accuracy": m["accuracy"],
        "balanced_accuracy": m["balanced_accuracy"],
        "macro_f1": m["macro_f1"],
        "score": score(m),
        "lc_recall": float(np.mean(lc)) if lc else None,
        "detection_rate": m.get("detection_rate"),
        "mean_detection_lead_s": m.get("mean_detection_lead_s"),
        "confidence": float(np.nanmean(out.confidence)) if np.isfinite(out.confidence).any() else None,
        "scene_cpu_p50_ms": float(np.percentile(cpu, 50)) if cpu.size else None,
        "scene_cpu_p99_ms": float(np.percentile(cpu, 99)) if cpu.size else None,
        "n_samples": len(data.samples),
    }


def _bench(n: int, config: LevelKConfig, cycles: int) -> dict[str, float]:
    from prediction.bench import bench_cycle

    r = bench_cycle(n, cycles, 0, config)
    return {"bench_vehicles": n, "bench_cpu_p50_ms": r["cpu_p50_ms"], "bench_cpu_p99_ms": r["cpu_p99_ms"]}


def belief_study(data: _Data, base: LevelKConfig, grid: StudyGrid, progress=None) -> list[dict[str, Any]]:
    """Rows of the belief study (initial P(k) × δ)."""
    rows = []
    for prior in grid.priors:
        prior = tuple(prior)[: base.n_levels]
        for delta in grid.deltas:
            belief = dataclasses.replace(base.belief, prior=prior, delta=float(delta))
            p = np.asarray(prior, dtype=float) / np.sum(prior)
            row = {"prior": "/".join(f"{v:.2f}" for v in p), "delta": float(delta)}
            row.update(_run(data, dataclasses.replace(base, belief=belief)))
            rows.append(row)
            _tick(progress)
    return rows


def depth_study(data: _Data, base: LevelKConfig, grid: StudyGrid, progress=None) -> list[dict[str, Any]]:
    """Rows of the reasoning-depth study (K), with latency."""
    rows = []
    for k in grid.levels:
        prior = base.belief.prior[: k + 1] if base.belief.prior else ()
        cfg = dataclasses.replace(base, levels=int(k), belief=dataclasses.replace(base.belief, prior=prior))
        row = {"levels": int(k)}
        row.update(_run(data, cfg))
        row.update(_bench(8, cfg, grid.bench_cycles))
        rows.append(row)
        _tick(progress)
    return rows


def neighbours_study(data: _Data, base: LevelKConfig, grid: StudyGrid, progress=None) -> list[dict[str, Any]]:
    """Rows of the neighbourhood-size study (vehicles per game), with latency."""
    rows = []
    for n in grid.neighbours:
        cfg = dataclasses.replace(
            base, neighbourhood=dataclasses.replace(base.neighbourhood, max_vehicles=int(n))
        )
        row = {"max_vehicles": int(n)}
        row.update(_run(data, cfg))
        row.update(_bench(int(n), cfg, grid.bench_cycles))
        rows.append(row)
        _tick(progress)
    return rows


def _tick(progress: Callable[[int], None] | None) -> None:
    if progress is not None:
        progress(1)


def _recommend(study: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    best = max(rows, key=lambda r: r["score"])
    if study == "belief":
        return {
            "setting": {"prior": best["prior"], "delta": best["delta"]},
            "score": best["score"],
            "why": "best score",
        }
    key = "levels" if study == "depth" else "max_vehicles"
    good = [r for r in rows if r["score"] >= best["score"] - TOLERANCE]
    cheap = min(good, key=lambda r: r[key])
    why = "best score" if cheap is best else f"cheapest within {TOLERANCE:g} of the best score ({best[key]})"
    return {
        "setting": {key: cheap[key]},
        "score": cheap["score"],
        "best": {key: best[key], "score": best["score"]},
        "why": why,
    }


def _header(command: str) -> dict[str, Any]:
    commit = None
    try:
        res = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
            cwd=Path(__file__).resolve().parent,
        )  # fmt: skip
        commit = res.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        pass
    return {
        "levelk_acc_version": __version__,
        "commit": commit,
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.platform()} ({platform.processor() or platform.machine()})",
        "python": platform.python_version(),
        "command": command,
    }


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) >= 100 else f"{v:.{digits}f}"
    return str(v)


_COLUMNS = {
    "belief": ["prior", "delta"],
    "depth": ["levels"],
    "neighbours": ["max_vehicles"],
}
_METRICS = ["accuracy", "balanced_accuracy", "macro_f1", "score", "lc_recall", "detection_rate",
            "mean_detection_lead_s", "confidence", "scene_cpu_p50_ms", "scene_cpu_p99_ms"]  # fmt: skip
_BENCH = ["bench_vehicles", "bench_cpu_p50_ms", "bench_cpu_p99_ms"]


def _write(study: str, rows: list[dict[str, Any]], meta: dict[str, Any], out: Path) -> list[Path]:
    """Results table (CSV, JSON) first; the Markdown report and the plot from it."""
    out.mkdir(parents=True, exist_ok=True)
    cols = _COLUMNS[study] + _METRICS + (_BENCH if study != "belief" else []) + ["n_samples"]
    p_csv, p_json, p_md, p_png = (out / f"{study}.{ext}" for ext in ("csv", "json", "md", "png"))
    with p_csv.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    rec = _recommend(study, rows)
    p_json.write_text(json.dumps({**meta, "study": study, "rows": rows, "recommendation": rec}, indent=2,
                                 allow_nan=False, default=float) + "\n", encoding="utf-8")  # fmt: skip
    h = meta["header"]
    lines = [
        f"# Study: {study}",
        "",
        f"levelk-acc {h['levelk_acc_version']} (commit {h['commit'] or '?'}), {h['date']}, {h['machine']}, "
        f"Python {h['python']}",
        "",
        f"Command: `{h['command']}`" if h["command"] else "",
        "",
        f"Data: {', '.join(meta['data'])}; time range {meta['time_range_s'] or 'all'}; horizon "
        f"{meta['horizon_s']:g} s; one sample every {meta['stride_s']:g} s ({rows[0]['n_samples']} samples). "
        "Level-k predictor alone; score = mean of balanced accuracy and macro-F1.",
        "",
        "| " + " | ".join(cols[:-1]) + " |",
        "|" + "---|" * (len(cols) - 1),
    ]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(k)) for k in cols[:-1]) + " |")
    lines += ["", f"**Recommendation**: {rec['setting']} (score {rec['score']:.3f}; {rec['why']}).", ""]
    p_md.write_text("\n".join(lines), encoding="utf-8")
    _plot(study, rows, p_png)
    return [p_csv, p_json, p_md, p_png]


def _plot(study: str, rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if study == "belief":
        fig, axes = plt.subplots(1, 3, figsize=(12.0, 3.6))
        priors = sorted({r["prior"] for r in rows})
        for ax, key, label in zip(axes, ("score", "mean_detection_lead_s", "confidence"),
                                  ("score (bal. acc + macro-F1)/2", "mean detection lead, s",
                                   "confidence: mean max P(k)"), strict=True):  # fmt: skip
            for pr in priors:
                sel = [r for r in rows if r["prior"] == pr]
                ax.plot([r["delta"] for r in sel], [np.nan if r[key] is None else r[key] for r in sel], "o-",
                        label=f"P(k) = {pr}")  # fmt: skip
            ax.set_xscale("log")
            ax.set_xlabel("belief step δ")
            ax.set_ylabel(label)
        axes[0].legend(fontsize=7)
    else:
        key = "levels" if study == "depth" else "max_vehicles"
        xs = [r[key] for r in rows]
        fig, ax = plt.subplots(figsize=(5.5, 3.6))
        ax.plot(xs, [r["score"] for r in rows], "o-", color="C0", label="score")
        ax.plot(
            xs, [r["balanced_accuracy"] for r in rows], "s--", color="C0", alpha=0.5, label="balanced acc."
        )
        ax.set_xlabel("K (levels 0…K)" if study == "depth" else "vehicles per game")
        ax.set_ylabel("score / balanced accuracy")
        ax2 = ax.twinx()
        ax2.plot(xs, [r["bench_cpu_p50_ms"] for r in rows], "^-", color="C3", label="bench CPU p50")
        ax2.set_ylabel("bench cycle CPU p50, ms", color="C3")
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_study(
    study: str,
    data: Sequence[str],
    out: str | Path,
    *,
    time_range: tuple[float, float] | None = None,
    horizon_s: float = 3.0,
    stride_s: float = 0.5,
    quick: bool = False,
    config: LevelKConfig | None = None,
    model: str | None = None,
    train_data: Sequence[str] | None = None,
    train_time_range: tuple[float, float] | None = None,
    command: str = "",
) -> dict[str, Any]:
    """Run one study (or ``"all"`` of the first three) and write its files; returns a summary."""
    if study not in (*STUDIES, "all"):
        raise ValueError(f"unknown study {study!r}; one of {', '.join((*STUDIES, 'all'))}")
    out = Path(out)
    base = config or LevelKConfig()
    grid = QUICK_GRID if quick else StudyGrid()
    meta = {
        "header": _header(command),
        "data": [str(p) for p in data],
        "time_range_s": list(time_range) if time_range else None,
        "horizon_s": float(horizon_s),
        "stride_s": float(stride_s),
        "quick": bool(quick),
        "config": dataclasses.asdict(base),
    }
    summary: dict[str, Any] = {"out": str(out.resolve()), "files": [], "recommendations": {}}
    if study == "sequences":
        return _sequences(data, out, meta, base, model, train_data, time_range, train_time_range, stride_s,
                          summary)  # fmt: skip
    d = _data(data, horizon_s, stride_s, time_range)
    todo = ("belief", "depth", "neighbours") if study == "all" else (study,)
    runners = {"belief": belief_study, "depth": depth_study, "neighbours": neighbours_study}
    from tqdm import tqdm

    for name in todo:
        total = {"belief": len(grid.priors) * len(grid.deltas), "depth": len(grid.levels),
                 "neighbours": len(grid.neighbours)}[name]  # fmt: skip
        with tqdm(total=total, desc=f"study {name}", file=sys.stderr, leave=False, disable=None) as bar:
            rows = runners[name](d, base, grid, bar.update)
        files = _write(name, rows, meta, out)
        summary["files"] += [str(p) for p in files]
        summary["recommendations"][name] = _recommend(name, rows)
    return summary


def _sequences(data, out, meta, base, model, train_data, time_range, train_time_range, stride_s, summary):
    from prediction.evaluate import evaluate_sequences, sequence_report_lines
    from prediction.fusion import FusionModel

    if not model or not train_data:
        raise ValueError(
            "study sequences: needs --model (a trained model) and --train-data (its training data)"
        )
    fm = FusionModel.load(model)
    cfg = _at_horizon(base, 5.0)
    res = evaluate_sequences(
        fm, load_data(train_data), load_data(data), levelk_factory=lambda: LevelKPredictor(cfg),
        stride_s=stride_s, train_time_range=train_time_range, time_range=time_range,
    )  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    doc = {
        **meta,
        "study": "sequences",
        "model": str(model),
        "train_data": [str(p) for p in train_data],
        "train_time_range_s": list(train_time_range) if train_time_range else None,
        "result": res,
    }
    p_json = out / "sequences.json"
    p_json.write_text(json.dumps(doc, indent=2, allow_nan=False, default=float) + "\n", encoding="utf-8")
    h = meta["header"]
    lines = [
        "# Study: maneuver sequences",
        "",
        f"levelk-acc {h['levelk_acc_version']} (commit {h['commit'] or '?'}), {h['date']}, {h['machine']}",
        "",
        f"Command: `{h['command']}`" if h["command"] else "",
        "",
        f"Test data: {', '.join(meta['data'])}; training data: {', '.join(map(str, train_data))}; "
        f"{res['n_train_samples']} training / {res['n_test_samples']} test samples, one every "
        f"{stride_s:g} s; "
        f"tokens per {res['interval_s']:g} s interval (±{res['accel_threshold_mps2']:.3g} m/s²).",
        "",
        *sequence_report_lines(res),
        "",
    ]
    p_md = out / "sequences.md"
    p_md.write_text("\n".join(lines), encoding="utf-8")
    summary["files"] += [str(p_json), str(p_md)]
    summary["sequences"] = {
        h: {name: {k: m[k] for k in ("token_accuracy", "sequence_accuracy", "pattern_accuracy")}
            for name, m in row.items()} for h, row in res["by_horizon"].items()
    }  # fmt: skip
    return summary
