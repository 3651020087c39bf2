"""The store of a campaign: one JSON file per run under ``OUT/runs/<key>.json``, written atomically as
each run finishes, so that an interrupted campaign keeps what it finished and ``--resume`` skips the
runs whose file holds the same digest (and no error)."""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from scenarios.campaign.plan import RunSpec

__all__ = [
    "RUNS_DIR",
    "atomic_json",
    "finished_run",
    "json_safe",
    "load_run",
    "prepare_runs_dir",
    "read_rows",
    "run_path",
    "split_finished",
    "store_run",
    "stored_rows",
]

RUNS_DIR = "runs"


def json_safe(value: Any) -> Any:
    """JSON-safe: NaN and ±inf → None, NumPy scalars → Python."""
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [json_safe(v) for v in value]
    return value


def atomic_json(path: Path, obj: Any) -> None:
    """Write ``obj`` (made :func:`json_safe`) to ``path`` as JSON, atomically (a temporary file, then
    a rename: a reader never sees half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(json_safe(obj), indent=1, allow_nan=False), encoding="utf-8")
    os.replace(tmp, path)


def load_run(path: Path) -> dict[str, Any] | None:
    """The stored run in ``path`` (its row's ``None`` cells back to NaN), or ``None`` when the file is
    missing, half-written or not a run."""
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


def run_path(runs_dir: Path, key: str) -> Path:
    """The file of the run ``key``."""
    return runs_dir / f"{key}.json"


def store_run(runs_dir: Path, result: Mapping[str, Any]) -> None:
    """Write a run's result (:func:`scenarios.campaign.run.execute_run`) to its file."""
    atomic_json(run_path(runs_dir, result["key"]), result)


def finished_run(runs_dir: Path, spec: RunSpec) -> dict[str, Any] | None:
    """The stored run of ``spec`` if it finished for this very spec (same digest, not an error) —
    what ``--resume`` skips — else ``None``."""
    existing = load_run(run_path(runs_dir, spec.key))
    if (
        existing is not None
        and existing.get("digest") == spec.digest
        and existing["row"].get("status") != "error"
    ):
        return existing
    return None


def prepare_runs_dir(out: Path, resume: bool) -> Path:
    """``out/runs``, created; emptied first unless ``resume``."""
    runs_dir = out / RUNS_DIR
    if runs_dir.exists() and not resume:
        shutil.rmtree(runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    return runs_dir


def split_finished(
    specs: Sequence[RunSpec], runs_dir: Path, resume: bool
) -> tuple[list[RunSpec], dict[str, dict[str, Any]]]:
    """``(the runs to do, {key: stored run} of those finished already)``; with ``resume`` off every
    run is to do."""
    todo: list[RunSpec] = []
    done: dict[str, dict[str, Any]] = {}
    for spec in specs:
        existing = finished_run(runs_dir, spec) if resume else None
        if existing is not None:
            done[spec.key] = existing
            continue
        todo.append(spec)
    return todo, done


def stored_rows(runs_dir: Path, specs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """The rows stored for ``specs`` (same digest), in plan order."""
    rows = []
    for spec in specs:
        data = load_run(run_path(runs_dir, spec.key))
        if data is not None and data.get("digest") == spec.digest:
            rows.append(data["row"])
    return rows


def read_rows(out_dir: str | Path) -> list[dict[str, Any]]:
    """The rows of every finished run under ``out_dir/runs`` (in file-name order)."""
    runs = Path(out_dir) / RUNS_DIR
    out = []
    for path in sorted(runs.glob("*.json")):
        data = load_run(path)
        if data is not None:
            out.append(data["row"])
    return out
