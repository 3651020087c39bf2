"""Motion features of one vehicle from its own recent history, computed **causally**.

Preprocessing as the seed describes it: positions in the road frame (the loaders do that), velocities
by finite differences, low-pass filtered with a Savitzky–Golay filter. A centred Savitzky–Golay filter
uses samples after the time it smooths; at prediction time that would leak the future into the
features. Here the filter is the *causal* variant: a polynomial of order ``polyorder`` is fitted by
least squares to the last ``W`` samples (``W = window_s / dt + 1``) and evaluated, with its derivatives,
at the **newest** sample (``scipy.signal.savgol_coeffs(..., pos=W − 1)``). The feature at sample ``i``
is therefore a fixed linear combination of samples ``i − W + 1 … i`` — never of a later one (tested).
Early in a track, with fewer than ``W`` but at least ``min_history_s`` of samples, the same fit runs on
what there is (order reduced if needed); before that no feature exists (NaN row, ``valid`` False).

Features (motion only: the vehicle's own history and its lane on the road; no neighbour — that is the
level-k predictor's information):

============== ==================================================================== ======
name           meaning                                                              unit
============== ==================================================================== ======
``v``          longitudinal speed, derivative of the fitted x(t)                    m/s
``a``          longitudinal acceleration, second derivative of the fit              m/s²
``dv_1s``      speed now minus the speed 1 s ago (both causal estimates)            m/s
``vy``         lateral speed, derivative of the fitted y(t) (positive to the left)   m/s
``ay``         lateral acceleration                                                 m/s²
``y_offset``   fitted lateral position minus the centre of the current lane         m
``dy_1s``      lateral displacement over the last second                            m
``lanes_left`` lanes to the left of the current one (capped at 2)                   –
``lanes_right`` lanes to the right (capped at 2)                                    –
``t_in_lane``  time since the vehicle entered its current lane (capped at 10 s)     s
============== ==================================================================== ======

Tracks sampled at another step than ``FeatureConfig.dt`` (simulation at 0.05 s, say) are resampled by
linear interpolation onto the feature grid first, so a model trained at 0.1 s reads 0.05 s data the
same way.

The ego-neighbourhood window of the seed, 150 ft × 30 ft around each vehicle (±75 ft ahead/behind,
±15 ft to each side of its centre line), is :func:`neighbourhood`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.signal import savgol_coeffs

from prediction.data.tracks import Track
from vehicle_models import units
from vehicle_models.scene import Road, Scene

__all__ = [
    "FEATURE_NAMES",
    "NEIGHBOURHOOD_LENGTH",
    "NEIGHBOURHOOD_WIDTH",
    "FeatureConfig",
    "causal_savgol",
    "latest_motion_features",
    "motion_features",
    "neighbourhood",
    "resample",
    "track_features",
]

FEATURE_NAMES: tuple[str, ...] = (
    "v",
    "a",
    "dv_1s",
    "vy",
    "ay",
    "y_offset",
    "dy_1s",
    "lanes_left",
    "lanes_right",
    "t_in_lane",
)
NEIGHBOURHOOD_LENGTH = float(units.ft_to_m(150.0))  # m, 45.72: the seed's window, centred on the vehicle
NEIGHBOURHOOD_WIDTH = float(units.ft_to_m(30.0))  # m, 9.144
MAX_T_IN_LANE = 10.0  # s, longer dwell adds no information about an imminent change
MAX_LANES_COUNTED = 2  # –


@dataclass(frozen=True)
class FeatureConfig:
    """Causal Savitzky–Golay feature settings.

    ``dt``: feature sample step, s. ``window_s``: filter window, s (2 s = 21 samples at 0.1 s; others
    use 11 or 21 samples). ``polyorder``: fitted polynomial order. ``min_history_s``: shortest history
    that yields a feature, s.
    """

    dt: float = 0.1
    window_s: float = 2.0
    polyorder: int = 2
    min_history_s: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"FeatureConfig.dt must be positive, got {self.dt}")
        if not (self.window_s >= 2 * self.dt):
            raise ValueError("FeatureConfig.window_s must span at least 3 samples")
        if not (0 <= self.polyorder < self.window_samples):
            raise ValueError("FeatureConfig.polyorder must be ≥ 0 and below the window length in samples")
        if not (self.dt <= self.min_history_s <= self.window_s):
            raise ValueError("FeatureConfig.min_history_s must lie between dt and window_s")

    @property
    def window_samples(self) -> int:
        return int(round(self.window_s / self.dt)) + 1

    @property
    def min_samples(self) -> int:
        return int(round(self.min_history_s / self.dt)) + 1


@lru_cache(maxsize=256)
def _coeffs(n: int, order: int, deriv: int, dt: float) -> np.ndarray:
    """Causal (evaluate-at-newest) Savitzky–Golay weights for ``n`` samples, oldest first."""
    order = min(order, n - 1)
    if deriv > order:
        return np.zeros(n)
    c = savgol_coeffs(n, order, deriv=deriv, delta=dt, pos=n - 1, use="dot")
    c.setflags(write=False)
    return c


def causal_savgol(values: np.ndarray, cfg: FeatureConfig, deriv: int = 0) -> np.ndarray:
    """Causal Savitzky–Golay estimate of ``values`` (or its ``deriv``-th derivative) at every sample.

    ``out[i]`` depends only on ``values[max(0, i − W + 1) : i + 1]``; NaN where fewer than
    ``cfg.min_samples`` samples exist. Shape as ``values``; unit: that of ``values`` per ``s^deriv``.
    """
    x = np.asarray(values, dtype=float)
    n = x.size
    w = cfg.window_samples
    out = np.full(n, np.nan)
    if n >= w:
        c = _coeffs(w, cfg.polyorder, deriv, cfg.dt)
        out[w - 1 :] = np.correlate(x, c, mode="valid")
    for i in range(cfg.min_samples - 1, min(n, w - 1)):
        c = _coeffs(i + 1, cfg.polyorder, deriv, cfg.dt)
        out[i] = float(c @ x[: i + 1])
    return out


def resample(t: np.ndarray, values: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of samples at times ``t`` onto the grid ``t[-1] − k·dt`` (k ≥ 0) inside
    ``[t[0], t[-1]]``, ending at the newest sample (only past samples are used)."""
    t = np.asarray(t, dtype=float)
    n = int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
    grid = t[-1] - dt * np.arange(n)[::-1]
    return grid, np.interp(grid, t, np.asarray(values, dtype=float))


def motion_features(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, lane: np.ndarray, road: Road, cfg: FeatureConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Feature matrix ``(T, len(FEATURE_NAMES))`` and ``valid`` ``(T,)`` for samples on the
    ``cfg.dt`` grid (``t`` uniform at ``cfg.dt``). Row ``i`` uses samples ``≤ i`` only."""
    n = len(t)
    lane = np.asarray(lane, dtype=np.int64)
    v = causal_savgol(x, cfg, 1)
    a = causal_savgol(x, cfg, 2)
    vy = causal_savgol(y, cfg, 1)
    ay = causal_savgol(y, cfg, 2)
    y_fit = causal_savgol(y, cfg, 0)
    lag = int(round(1.0 / cfg.dt))
    idx = np.arange(n)
    # differences over the last second; early in a track, over what there is (never a later sample)
    dv = v - v[np.minimum(np.maximum(idx - lag, cfg.min_samples - 1), idx)]
    y_arr = np.asarray(y, dtype=float)
    dy = y_arr - y_arr[np.maximum(idx - lag, 0)]
    # time since the current lane was entered (counted from the track start if never changed)
    change = np.zeros(n, dtype=bool)
    change[1:] = lane[1:] != lane[:-1]
    last = np.maximum.accumulate(np.where(change, np.arange(n), 0))
    t_in = np.minimum((np.arange(n) - last) * cfg.dt, MAX_T_IN_LANE)
    feats = np.column_stack(
        [
            v,
            a,
            dv,
            vy,
            ay,
            y_fit - road.lane_center(lane),
            dy,
            np.minimum(road.n_lanes - 1 - lane, MAX_LANES_COUNTED),
            np.minimum(lane, MAX_LANES_COUNTED),
            t_in,
        ]
    )
    valid = np.all(np.isfinite(feats), axis=1)
    return feats, valid


def _savgol_at(values: np.ndarray, i: int, cfg: FeatureConfig, deriv: int) -> float:
    """``causal_savgol(values, cfg, deriv)[i]`` alone (NaN before ``cfg.min_samples``)."""
    w = cfg.window_samples
    if i + 1 >= w:
        return float(np.dot(values[i - w + 1 : i + 1], _coeffs(w, cfg.polyorder, deriv, cfg.dt)))
    if i + 1 >= cfg.min_samples:
        return float(_coeffs(i + 1, cfg.polyorder, deriv, cfg.dt) @ values[: i + 1])
    return math.nan


def latest_motion_features(
    x: np.ndarray, y: np.ndarray, lane: np.ndarray, road: Road, cfg: FeatureConfig
) -> np.ndarray | None:
    """The newest row of :func:`motion_features` alone, ``(len(FEATURE_NAMES),)``, or ``None`` where
    that row is not valid — the same linear combinations of the same samples, without computing the
    rows before it. ``x``, ``y``, ``lane``: ``(T,)`` samples on the ``cfg.dt`` grid, oldest first
    (the closed loop calls this for each target every cycle)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = x.size
    if n < cfg.min_samples:
        return None
    i = n - 1
    lane_i = int(lane[i])
    v = _savgol_at(x, i, cfg, 1)
    a = _savgol_at(x, i, cfg, 2)
    vy = _savgol_at(y, i, cfg, 1)
    ay = _savgol_at(y, i, cfg, 2)
    y_fit = _savgol_at(y, i, cfg, 0)
    lag = int(round(1.0 / cfg.dt))
    dv = v - _savgol_at(x, min(max(i - lag, cfg.min_samples - 1), i), cfg, 1)
    dy = y[i] - y[max(i - lag, 0)]
    lanes = np.asarray(lane)
    changes = np.flatnonzero(lanes[1:] != lanes[:-1])
    last = int(changes[-1]) + 1 if changes.size else 0
    t_in = min((i - last) * cfg.dt, MAX_T_IN_LANE)
    row = np.array(
        [
            v,
            a,
            dv,
            vy,
            ay,
            y_fit - float(road.lane_center(lane_i)),
            dy,
            min(road.n_lanes - 1 - lane_i, MAX_LANES_COUNTED),
            min(lane_i, MAX_LANES_COUNTED),
            t_in,
        ]
    )
    return row if bool(np.isfinite(row).all()) else None


def _on_grid(track: Track, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if len(track) > 1 and abs((track.t[1] - track.t[0]) - dt) > 1e-6 * dt:
        # resample forward from the first sample (each grid point interpolates past samples only)
        n = int(math.floor((track.t[-1] - track.t[0]) / dt + 1e-9)) + 1
        grid = track.t[0] + dt * np.arange(n)
        idx = np.searchsorted(track.t, grid + 1e-9, side="right") - 1
        return grid, np.interp(grid, track.t, track.x), np.interp(grid, track.t, track.y), track.lane[idx]
    return track.t, track.x, track.y, track.lane


def track_features(track: Track, road: Road, cfg: FeatureConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, features, valid)`` of a whole track on the ``cfg.dt`` grid (causal at every row)."""
    t, x, y, lane = _on_grid(track, cfg.dt)
    feats, valid = motion_features(t, x, y, lane, road, cfg)
    return t, feats, valid


def neighbourhood(scene: Scene, vehicle_id: int) -> Scene:
    """The seed's 150 ft × 30 ft window centred on ``vehicle_id`` (the vehicle included)."""
    half_len = 0.5 * NEIGHBOURHOOD_LENGTH
    return scene.within(vehicle_id, ahead=half_len, behind=half_len, lateral=0.5 * NEIGHBOURHOOD_WIDTH)
