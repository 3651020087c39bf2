"""The outcome of a stress run: what :func:`stress_fields` adds to its row (where the run ran) and
the verdict of :func:`outcome`.

Per run (:func:`stress_fields`): collision (front / rear / side), near miss (minimum TTC to
the true leader below 1 s), fallback cycles, ISO 15622 limit exceedances from the truck's actual
acceleration at the control rate (2 s average deceleration above 3.5 m/s² at ≥ 20 m/s … 5 m/s² at
≤ 5 m/s, 1 s average braking jerk above 2.5 m/s³ … 5 m/s³, linear in between; acceleration above
2 m/s²; limits of :class:`acc_mpc.ComfortLimits`), and the time below ISO's 0.8 s minimum time gap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from scenarios.sim import controller_failed_itself
from scenarios.stress.criterion import NEAR_MISS_TTC

__all__ = ["iso_metrics", "outcome", "stress_fields"]


def _moving_mean(values: np.ndarray, window: int) -> np.ndarray:
    if values.size < window or window < 1:
        return np.empty(0)
    c = np.concatenate(([0.0], np.cumsum(values)))
    return (c[window:] - c[:-window]) / window


def iso_metrics(t: np.ndarray, v: np.ndarray, a: np.ndarray) -> dict[str, float | bool]:
    """ISO 15622 limit checks on a run's actual motion (``(N,)`` s, m/s, m/s² at the control rate).

    ``iso_decel_2s_mps2``: the largest 2 s average deceleration; ``iso_decel_excess_mps2``: the
    largest amount by which it exceeds the speed-dependent limit (≤ 0 when within it);
    ``iso_jerk_1s_mps3`` / ``iso_jerk_excess_mps3``: the same for the 1 s average braking jerk (the
    rate at which the deceleration grows); ``iso_accel_mps2``: the largest 2 s average acceleration
    (limit 2 m/s²); ``iso_decel_exceeded``, ``iso_jerk_exceeded``, ``iso_accel_exceeded``.
    """
    from acc_mpc.config import ComfortLimits  # acc_mpc loads the MPC stack: only where a run is scored

    lim = ComfortLimits()
    t, v, a = (np.asarray(arr, dtype=float) for arr in (t, v, a))
    ok = np.isfinite(a) & np.isfinite(v)
    t, v, a = t[ok], v[ok], a[ok]
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.05
    speeds = (lim.low_speed, lim.high_speed)
    w2, w1 = max(1, int(round(2.0 / dt))), max(1, int(round(1.0 / dt)))
    out: dict[str, float | bool] = {}
    a2, v2 = _moving_mean(a, w2), _moving_mean(v, w2)
    if a2.size:
        decel_limit = np.interp(v2, speeds, (lim.decel_low_speed, lim.decel_high_speed))
        out["iso_decel_2s_mps2"] = float(max(0.0, -a2.min()))
        out["iso_decel_excess_mps2"] = float(np.max(-a2 - decel_limit))
        out["iso_accel_mps2"] = float(max(0.0, a2.max()))
    else:
        out.update(iso_decel_2s_mps2=math.nan, iso_decel_excess_mps2=math.nan, iso_accel_mps2=math.nan)
    if a.size > w1:
        jerk = -(a[w1:] - a[:-w1]) / (w1 * dt)  # > 0: braking harder
        v1 = 0.5 * (v[w1:] + v[:-w1])
        jerk_limit = np.interp(v1, speeds, (lim.jerk_low_speed, lim.jerk_high_speed))
        out["iso_jerk_1s_mps3"] = float(max(0.0, jerk.max()))
        out["iso_jerk_excess_mps3"] = float(np.max(jerk - jerk_limit))
    else:
        out.update(iso_jerk_1s_mps3=math.nan, iso_jerk_excess_mps3=math.nan)
    out["iso_decel_exceeded"] = bool(out["iso_decel_excess_mps2"] > 1e-9)
    out["iso_jerk_exceeded"] = bool(out["iso_jerk_excess_mps3"] > 1e-9)
    out["iso_accel_exceeded"] = bool(out["iso_accel_mps2"] > lim.max_accel + 1e-9)
    return out


def stress_fields(result: Any) -> dict[str, Any]:
    """Extra row fields of a stress run (the ``post`` hook of :func:`scenarios.campaign.run.execute_run`,
    computed where the run ran, on the full-rate series)."""
    s = result.series
    out: dict[str, Any] = dict(iso_metrics(s["t"], s["v"], s["a"]))
    m = result.metrics
    ttc = float(m.get("min_ttc_s", math.inf))
    out["near_miss"] = bool(ttc < NEAR_MISS_TTC)
    out["fallback_runs"] = bool(np.any(np.asarray(s["fallback"], dtype=bool)))
    # the controller itself failed (raised, or returned no Command: a bug; the simulator braked in
    # its place), not an injected fault
    out["controller_failed"] = any(controller_failed_itself(f) for f in result.faults)
    return out


def outcome(row: Mapping[str, Any]) -> str:
    """``error``, ``collision``, ``near-miss``, ``iso`` (a limit exceeded) or ``ok``."""
    if row.get("status") == "error":
        return "error"
    if bool(row.get("collision")):
        return "collision"
    if bool(row.get("near_miss")):
        return "near-miss"
    if any(bool(row.get(k)) for k in ("iso_decel_exceeded", "iso_jerk_exceeded", "iso_accel_exceeded")):
        return "iso"
    return "ok"
