"""Calibration of the car-following models on recorded leader/follower pairs (``ngsim_i80_pairs``).

Each follower is simulated against its *recorded* leader from its recorded initial position and speed
(open loop in the leader, closed loop in the follower), at the data's 0.1 s step, with the same
integration as the maneuver rollouts (``v ← max(v + a·dt, 0)``, trapezoidal position update). The
spacing ``s = x_leader − length_leader − x_follower`` is compared with the recorded one; the parameters
minimise the pooled spacing RMSE over the *training* pairs (Nelder–Mead within bounds, a few starts),
simulated whole or, with ``fit_window_s``, cut into windows of that length each restarted from the
recorded state (fitting the horizon the predictor works at).
Pairs are split at random into training and held-back pairs (70/30, seeded): whole pairs, never
samples. Reported next to each model: the same RMSE for a constant-speed follower (keeps its initial
speed), the no-model baseline — over whole pairs (30–74 s, where constant speed drifts far) and over
5 s windows of the held-back pairs, each restarted from the recorded state (the horizon the
predictor works at, where constant speed is the usual baseline).

Models:

* the seed's law ``a = c_d·(s − (c1 + c2·v)) + c_p·(v_lead − v)``, clipped to the comfort limits of
  :class:`~vehicle_models.maneuvers.CarFollowingParams` (the free-road term of the rollouts does not
  act: a pair always has its leader within range);
* IDM (:func:`vehicle_models.drivers.idm_acceleration`) with ``v0, T, a, b, s0`` fitted (δ = 4).

The pairs are congested I-80 traffic (mean speed ≈ 8.6 m/s): IDM's desired speed ``v0`` is weakly
identified there (it matters only near free flow), and the fitted values describe stop-and-go
following, not free-road behaviour.

CSV columns used: ``pair_id, time, local_y, v_vel, preceding_local_y, preceding_length,
preceding_vel`` (metres, m/s, seconds). ``levelk-acc calibrate --pairs FILE --out PARAMS.toml`` writes
the fitted values, the split and the RMSE table; the result for the shipped data is recorded in the
``CarFollowingParams`` defaults.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize

from prediction.guards import DataFormatError, check_file_size
from vehicle_models._version import __version__
from vehicle_models.drivers import IDMParams, idm_acceleration
from vehicle_models.maneuvers import CarFollowingParams
from vehicle_models.maneuvers.laws import car_following_accel

__all__ = ["PairSet", "calibrate", "load_pairs", "simulate_spacing", "write_params_toml"]

PAIR_COLUMNS = (
    "pair_id",
    "time",
    "local_y",
    "v_vel",
    "preceding_local_y",
    "preceding_length",
    "preceding_vel",
)
SEED_NAMES = ("c1", "c2", "c_d", "c_p")
SEED_BOUNDS = ((1.0, 10.0), (0.1, 3.0), (0.005, 1.0), (0.01, 2.0))  # c1 ≥ 1 m: nobody aims to touch
SEED_STARTS = (
    (2.0, 1.2, 0.1, 0.5),  # the first: the literature values the project started with
    (3.0, 0.8, 0.05, 0.3),
    (1.5, 1.5, 0.3, 1.0),
)
HORIZON_WINDOW_S = 5.0  # s, the prediction horizon: spacing error of 5 s open-loop predictions
IDM_NAMES = ("v0", "time_gap", "a_max", "b_comf", "s0")
IDM_BOUNDS = ((8.0, 40.0), (0.3, 3.0), (0.2, 4.0), (0.3, 5.0), (1.0, 6.0))  # s0 ≥ 1 m, as c1
IDM_STARTS = ((30.0, 1.5, 0.73, 1.67, 2.0), (15.0, 1.0, 1.5, 2.0, 2.5))


@dataclass(frozen=True, eq=False)
class PairSet:
    """Leader/follower pairs padded to a common length: arrays ``(P, T)`` (NaN past a pair's end).

    ``x``/``v``: follower front bumper (m) and speed (m/s); ``xl``/``vl``: leader's; ``ll``: leader
    length (m); ``n``: samples per pair; ``ids``: pair ids; ``dt``: step (s).
    """

    ids: tuple[str, ...]
    x: np.ndarray
    v: np.ndarray
    xl: np.ndarray
    vl: np.ndarray
    ll: np.ndarray
    n: np.ndarray
    dt: float
    source: str = ""

    def subset(self, idx: np.ndarray) -> PairSet:
        idx = np.asarray(idx)
        return PairSet(
            tuple(self.ids[i] for i in idx),
            self.x[idx],
            self.v[idx],
            self.xl[idx],
            self.vl[idx],
            self.ll[idx],
            self.n[idx],
            self.dt,
            self.source,
        )

    @property
    def spacing(self) -> np.ndarray:
        return self.xl - self.ll[:, None] - self.x


class _CsvRows:
    """A csv.reader whose parse errors name the file and the line."""

    def __init__(self, reader, path: Path) -> None:
        self.reader, self.path = reader, path

    def __iter__(self):
        return self

    def __next__(self) -> list[str]:
        try:
            return next(self.reader)
        except csv.Error as exc:
            raise DataFormatError(f"{self.path}: line {self.reader.line_num}: not CSV: {exc}") from None

    @property
    def line_num(self) -> int:
        return self.reader.line_num


def load_pairs(path: str | Path, max_bytes: int | None = None) -> PairSet:
    """Read a pairs CSV (see the module docstring); errors name the file, the line and the column."""
    path = Path(path)
    check_file_size(path, max_bytes)
    rows: dict[str, list[tuple[float, ...]]] = {}
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    with io.StringIO(text, newline="") as fh:
        reader = _CsvRows(csv.reader(fh), path)
        header = [h.strip().lower() for h in next(reader, [])]
        missing = [c for c in PAIR_COLUMNS if c not in header]
        if missing:
            raise DataFormatError(f"{path}: line 1: missing column(s) {', '.join(missing)}")
        idx = [header.index(c) for c in PAIR_COLUMNS]
        for row in reader:
            if not row:
                continue
            if len(row) != len(header):
                raise DataFormatError(
                    f"{path}: line {reader.line_num}: {len(row)} fields, the header has {len(header)}"
                )
            vals = []
            for c, i in zip(PAIR_COLUMNS[1:], idx[1:], strict=True):
                try:
                    f = float(row[i])
                except ValueError:
                    raise DataFormatError(
                        f"{path}: line {reader.line_num}: column {c}: {row[i]!r} is not a number"
                    ) from None
                if not math.isfinite(f):
                    raise DataFormatError(
                        f"{path}: line {reader.line_num}: column {c}: {row[i]!r} is not finite"
                    )
                vals.append(f)
            pid = row[idx[0]].strip()
            prev = rows.setdefault(pid, [])
            if prev and vals[0] <= prev[-1][0]:
                raise DataFormatError(
                    f"{path}: line {reader.line_num}: pair {pid}: time {vals[0]} is not after {prev[-1][0]}"
                )
            prev.append(tuple(vals))
    if not rows:
        raise DataFormatError(f"{path}: no data rows")
    ids = tuple(sorted(rows))
    n = np.array([len(rows[p]) for p in ids])
    T = int(n.max())
    arr = np.full((len(ids), T, len(PAIR_COLUMNS) - 1), np.nan)
    steps = []
    for k, p in enumerate(ids):
        a = np.array(rows[p])
        arr[k, : a.shape[0]] = a
        if a.shape[0] > 1:
            steps.append(np.diff(a[:, 0]))
    dt = float(np.median(np.concatenate(steps))) if steps else 0.1
    return PairSet(
        ids,
        arr[..., 1],
        arr[..., 2],
        arr[..., 3],
        arr[..., 5],
        np.nanmedian(arr[..., 4], axis=1),
        n,
        dt,
        str(path),
    )


def simulate_spacing(
    pairs: PairSet, accel: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
) -> np.ndarray:
    """Simulated spacing ``(P, T)`` of every follower driven by ``accel(gap, v, v_lead)`` (m/s²)."""
    P, T = pairs.x.shape
    x = pairs.x[:, 0].copy()
    v = pairs.v[:, 0].copy()
    out = np.full((P, T), np.nan)
    out[:, 0] = pairs.xl[:, 0] - pairs.ll - x  # ll: (P,) one length per leader
    dt = pairs.dt
    for k in range(T - 1):
        alive = k + 1 < pairs.n
        gap = pairs.xl[:, k] - pairs.ll - x
        a = accel(np.where(alive, gap, 50.0), v, np.where(alive, pairs.vl[:, k], v))
        v_new = np.maximum(v + a * dt, 0.0)
        x = x + 0.5 * (v + v_new) * dt
        v = v_new
        out[:, k + 1] = np.where(alive, pairs.xl[:, k + 1] - pairs.ll - x, np.nan)
    return out


def windows(pairs: PairSet, length_s: float = 5.0) -> PairSet:
    """Non-overlapping windows of ``length_s`` cut from every pair, each a pair of its own (the
    follower restarts from its recorded state at the window start): the prediction-horizon view."""
    w = int(round(length_s / pairs.dt)) + 1
    rows = []
    for p in range(len(pairs.ids)):
        for start in range(0, int(pairs.n[p]) - w + 1, w - 1):
            rows.append((p, start))
    if not rows:
        raise ValueError(f"calibrate: no pair is {length_s} s long")
    take = np.array([[start + k for k in range(w)] for _, start in rows])
    which = np.array([p for p, _ in rows])
    return PairSet(
        tuple(f"{pairs.ids[p]}@{s}" for p, s in rows),
        pairs.x[which[:, None], take],
        pairs.v[which[:, None], take],
        pairs.xl[which[:, None], take],
        pairs.vl[which[:, None], take],
        pairs.ll[which],
        np.full(len(rows), w),
        pairs.dt,
        pairs.source,
    )


def _rmse(sim: np.ndarray, pairs: PairSet) -> float:
    err = sim - pairs.spacing
    return float(np.sqrt(np.nanmean(err**2)))


def seed_law(params: CarFollowingParams):
    def accel(gap, v, vl):
        a = car_following_accel(gap, v, vl, params.c1, params.c2, params.c_d, params.c_p)
        return np.clip(a, -params.max_decel, params.max_accel)

    return accel


def idm_law(params: IDMParams):
    def accel(gap, v, vl):
        return idm_acceleration(v, gap, vl, params)

    return accel


def constant_speed(_gap, v, _vl):
    return np.zeros_like(v)


def _fit(objective, starts, bounds, max_iter: int = 600) -> tuple[np.ndarray, float]:
    best = None
    for x0 in starts:
        res = minimize(
            objective,
            np.array(x0, float),
            method="Nelder-Mead",
            bounds=bounds,
            options={"maxiter": max_iter, "xatol": 1e-3, "fatol": 1e-4},
        )
        if best is None or res.fun < best.fun:
            best = res
    return best.x, float(best.fun)


def calibrate(
    pairs: PairSet,
    test_fraction: float = 0.3,
    seed: int = 0,
    max_iter: int = 600,
    fit_window_s: float | None = None,
) -> dict[str, Any]:
    """Fit both models on training pairs; RMSE on training and held-back pairs (see module docstring)."""
    if not (0.0 < test_fraction < 1.0):
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(pairs.ids))
    n_test = max(1, int(round(test_fraction * len(perm))))
    if len(perm) - n_test < 1:
        raise ValueError("calibrate: need at least two pairs (one to fit, one to test)")
    test, train = np.sort(perm[:n_test]), np.sort(perm[n_test:])
    tr, te = pairs.subset(train), pairs.subset(test)
    fit = tr if fit_window_s is None else windows(tr, fit_window_s)  # what the objective simulates
    base = CarFollowingParams()

    def seed_params(z) -> CarFollowingParams:
        return CarFollowingParams(
            c1=z[0],
            c2=z[1],
            c_d=z[2],
            c_p=z[3],
            k_v=base.k_v,
            interaction_range=base.interaction_range,
            max_accel=base.max_accel,
            max_decel=base.max_decel,
        )

    def idm_params(z) -> IDMParams:
        return IDMParams(v0=z[0], time_gap=z[1], a_max=z[2], b_comf=z[3], s0=z[4])

    z_seed, _ = _fit(
        lambda z: _rmse(simulate_spacing(fit, seed_law(seed_params(z))), fit),
        SEED_STARTS,
        SEED_BOUNDS,
        max_iter,
    )
    z_idm, _ = _fit(
        lambda z: _rmse(simulate_spacing(fit, idm_law(idm_params(z))), fit), IDM_STARTS, IDM_BOUNDS, max_iter
    )
    sp, ip = seed_params(z_seed), idm_params(z_idm)
    table = {}
    te5 = windows(te, HORIZON_WINDOW_S)
    for name, law in (
        ("seed_law", seed_law(sp)),
        ("idm", idm_law(ip)),
        ("constant_speed", constant_speed),
        ("seed_law_starting_values", seed_law(seed_params(SEED_STARTS[0]))),
        ("idm_defaults", idm_law(IDMParams())),
    ):
        table[name] = {
            "train_rmse_m": _rmse(simulate_spacing(tr, law), tr),
            "test_rmse_m": _rmse(simulate_spacing(te, law), te),
            "test_rmse_5s_windows_m": _rmse(simulate_spacing(te5, law), te5),
        }
    return {
        "car_following": {k: float(getattr(sp, k)) for k in SEED_NAMES},
        "idm": {k: float(getattr(ip, k)) for k in IDM_NAMES},
        "spacing_rmse": table,
        "fit_window_s": fit_window_s,
        "split": {
            "seed": seed,
            "test_fraction": test_fraction,
            "train_pairs": list(tr.ids),
            "test_pairs": list(te.ids),
        },
        "source": pairs.source,
        "dt_s": pairs.dt,
    }


def write_params_toml(result: dict[str, Any], path: str | Path) -> Path:
    """Write the calibration result as TOML.

    ``[car_following]`` and ``[idm]`` load into :class:`CarFollowingParams` / :class:`IDMParams` with
    :func:`vehicle_models.config.dataclass_from_mapping`; ``[provenance]`` and ``[spacing_rmse.*]``
    record where the values come from and how good they are.
    """

    def fmt(v: Any) -> str:
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        if isinstance(v, float):
            return repr(round(v, 6))
        return repr(v)

    lines = ["# levelk-acc calibrate: car-following parameters fitted on leader/follower pairs", ""]
    for table in ("car_following", "idm"):
        lines.append(f"[{table}]")
        lines += [f"{k} = {fmt(v)}" for k, v in result[table].items()]
        lines.append("")
    for name, row in result["spacing_rmse"].items():
        lines.append(f"[spacing_rmse.{name}]")
        lines += [f"{k} = {fmt(v)}" for k, v in row.items()]
        lines.append("")
    lines.append("[provenance]")
    prov = {
        "data": result["source"],
        "levelk_acc_version": __version__,
        "date": _dt.date.today().isoformat(),
        "fitted_on": "whole pairs"
        if result.get("fit_window_s") is None
        else f"{result['fit_window_s']} s windows",
        "split_seed": result["split"]["seed"],
        "test_fraction": result["split"]["test_fraction"],
        "n_train_pairs": len(result["split"]["train_pairs"]),
        "n_test_pairs": len(result["split"]["test_pairs"]),
        "test_pairs": result["split"]["test_pairs"],
    }
    lines += [f"{k} = {fmt(v)}" for k, v in prov.items()]
    path = Path(path)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def summary_rows(result: dict[str, Any]) -> Sequence[str]:
    """Human-readable RMSE lines."""
    return [
        f"{k}: train {v['train_rmse_m']:.2f} m, held-back {v['test_rmse_m']:.2f} m, "
        f"held-back 5 s windows {v['test_rmse_5s_windows_m']:.2f} m"
        for k, v in result["spacing_rmse"].items()
    ]
