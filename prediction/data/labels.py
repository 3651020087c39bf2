"""Maneuver labels of recorded tracks, per ../shared/DESIGN.md.

At a sample time ``t`` with horizon ``H`` (default 3 s; reports use 1, 2, 3 and 5 s):

* ``left`` / ``right`` — the vehicle's next lane crossing falls in ``(t, t + H]``; *left* when the
  internal lane index increases (0 = rightmost). A crossing counts only if the new lane is then held
  for at least ``min_hold_s`` (1 s): **flicker** — a lane label that changes and comes back (or moves
  on) within less than that, as lanelet or Lane_ID assignment does near a marking — is filtered out by
  keeping only the crossings between *stable* lane runs (runs lasting ≥ ``min_hold_s``; the run a
  track starts in counts as stable, since the vehicle was in it before the recording began). The
  crossing time is the first sample of the new stable run.
* otherwise ``accelerate`` / ``decelerate`` / ``keep`` from the speed change over the horizon,
  ``Δv = v(t + H) − v(t)``, against ``± speed_threshold`` (1 m/s). The speed for labelling is the
  derivative of a *centred* Savitzky–Golay fit of the position (1 s window, order 2): labels are the
  ground truth and may look at the future; predictions never do (:mod:`prediction.data.features`).

A sample has no label (code −1) when ``t + H`` is past the end of its track, or when a crossing into a
lane that the track ends in before ``min_hold_s`` (so its holding cannot be checked) would fall within
the horizon.

**Maneuver sequences** (multi-maneuver prediction). The horizon is cut into decision intervals
of ``interval_s`` (1 s, the level-k policies' decision interval); interval ``j`` covers
``(t + j·Δ, t + (j+1)·Δ]``. Its *token* is ``left``/``right`` when a confirmed crossing falls in it,
else ``accelerate``/``decelerate``/``keep`` from the speed change over it against
``± accel_threshold·Δ`` (``accel_threshold`` = 1/3 m/s²: the ±1 m/s over 3 s of the labels above, as a
rate, so that the tokens mean the same whatever the horizon). The sequence of a sample at horizon
``H`` is its first ``H/Δ`` tokens (:func:`sequence_tokens`). Its *lateral pattern* is the ordered list
of its lane-change tokens (:func:`lateral_pattern`): none, one (a lane change) or two — a **double
lane change** (left-left or right-right across two lanes, left-right or right-left out and back).
Predicted sequences are compared with these token by token and as patterns
(:func:`prediction.evaluate.sequence_metrics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from vehicle_models.maneuvers import MANEUVER_LABELS, Maneuver

__all__ = [
    "PATTERNS",
    "REPORT_HORIZONS",
    "SEQUENCE_HORIZONS",
    "LabelConfig",
    "LaneChange",
    "SequenceConfig",
    "TrackLabels",
    "label_names",
    "label_samples",
    "label_speed",
    "lane_change_events",
    "lateral_pattern",
    "pattern_class",
    "sequence_tokens",
]

REPORT_HORIZONS = (1.0, 2.0, 3.0, 5.0)  # s
SEQUENCE_HORIZONS = (3.0, 5.0)  # s, horizons at which maneuver sequences are evaluated
# rows of the sequence evaluation, by lateral pattern within the horizon
PATTERNS = ("no lane change", "single lane change", "double lane change")
NO_LABEL = -1
LABEL_SPEED_WINDOW_S = 1.0  # s, centred smoothing of the position for the labelling speed


@dataclass(frozen=True)
class LabelConfig:
    """``horizon_s`` (s), ``speed_threshold`` (m/s), ``min_hold_s`` (s)."""

    horizon_s: float = 3.0
    speed_threshold: float = 1.0
    min_hold_s: float = 1.0

    def __post_init__(self) -> None:
        from prediction.guards import MAX_HORIZON_S

        if not (math.isfinite(self.horizon_s) and 0 < self.horizon_s <= MAX_HORIZON_S):
            raise ValueError(f"LabelConfig.horizon_s must be in (0, {MAX_HORIZON_S}] s, got {self.horizon_s}")
        if not (math.isfinite(self.speed_threshold) and self.speed_threshold > 0):
            raise ValueError(f"LabelConfig.speed_threshold must be positive, got {self.speed_threshold}")
        if not (math.isfinite(self.min_hold_s) and self.min_hold_s >= 0):
            raise ValueError(f"LabelConfig.min_hold_s must be ≥ 0, got {self.min_hold_s}")


@dataclass(frozen=True)
class LaneChange:
    """A confirmed lane crossing: ``time`` (s) of the first sample in the new lane, the lanes, and
    ``direction`` +1 (left) or −1 (right). ``confirmed`` False: the track ended before the hold."""

    time: float
    from_lane: int
    to_lane: int
    confirmed: bool = True

    @property
    def direction(self) -> int:
        return 1 if self.to_lane > self.from_lane else -1

    @property
    def label(self) -> str:
        return "left" if self.direction > 0 else "right"


def lane_change_events(t: np.ndarray, lane: np.ndarray, min_hold_s: float = 1.0) -> list[LaneChange]:
    """Lane crossings between stable lane runs (see the module docstring), in time order."""
    t = np.asarray(t, dtype=float)
    lane = np.asarray(lane, dtype=np.int64)
    if lane.size < 2:
        return []
    dt = float(np.median(np.diff(t)))
    starts = np.concatenate([[0], np.flatnonzero(np.diff(lane) != 0) + 1])
    ends = np.concatenate([starts[1:], [lane.size]])
    events: list[LaneChange] = []
    stable_lane: int | None = None
    for k, (s, e) in enumerate(zip(starts, ends, strict=True)):
        duration = (e - s) * dt
        is_last = e == lane.size
        stable = k == 0 or duration >= min_hold_s - 1e-9
        if stable:
            if stable_lane is not None and int(lane[s]) != stable_lane:
                events.append(LaneChange(float(t[s]), stable_lane, int(lane[s])))
            stable_lane = int(lane[s])
        elif is_last and stable_lane is not None and int(lane[s]) != stable_lane:
            events.append(LaneChange(float(t[s]), stable_lane, int(lane[s]), confirmed=False))
    return events


def label_speed(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Speed for labelling (m/s): derivative of a centred Savitzky–Golay fit of ``x`` (1 s, order 2)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if x.size < 3:
        return np.gradient(x, t) if x.size > 1 else np.zeros_like(x)
    dt = float(np.median(np.diff(t)))
    w = int(round(LABEL_SPEED_WINDOW_S / dt)) + 1
    w = min(w if w % 2 else w + 1, x.size if x.size % 2 else x.size - 1)
    if w < 3:
        return np.gradient(x, t)
    return savgol_filter(x, w, min(2, w - 1), deriv=1, delta=dt, mode="interp")


@dataclass(frozen=True)
class TrackLabels:
    """Labels of one track's samples (all ``(T,)``).

    ``code``: maneuver code (:class:`~vehicle_models.maneuvers.Maneuver`) or −1 (no label).
    ``time_to_crossing``: time from the sample to its next confirmed crossing, s (``inf`` if none).
    ``next_direction``: +1/−1 of that crossing, 0 if none. ``delta_v``: speed change over the
    horizon, m/s (NaN where unknown).
    """

    code: np.ndarray
    time_to_crossing: np.ndarray
    next_direction: np.ndarray
    delta_v: np.ndarray


def label_samples(t: np.ndarray, x: np.ndarray, lane: np.ndarray, cfg: LabelConfig) -> TrackLabels:
    """Label every sample of one track (``t`` uniform; see the module docstring)."""
    t = np.asarray(t, dtype=float)
    n = t.size
    events = lane_change_events(t, lane, cfg.min_hold_s)
    v = label_speed(t, x)
    code = np.full(n, NO_LABEL, dtype=np.int64)
    ttc = np.full(n, np.inf)
    ndir = np.zeros(n, dtype=np.int64)
    dv = np.full(n, np.nan)
    horizon_end = t + cfg.horizon_s
    future = np.searchsorted(t, horizon_end - 1e-9, side="left")  # index of t + H
    has_future = future < n
    dv[has_future] = v[future[has_future]] - v[has_future]
    lon = np.where(
        dv > cfg.speed_threshold,
        int(Maneuver.ACCELERATE),
        np.where(dv < -cfg.speed_threshold, int(Maneuver.DECELERATE), int(Maneuver.KEEP)),
    )
    code[has_future] = lon[has_future]
    # lane changes override, latest event first so that the first upcoming one wins
    for ev in reversed(events):
        before = (t < ev.time - 1e-9) & (ev.time <= horizon_end + 1e-9)
        if ev.confirmed:  # known even when t + H is past the track's end
            code[before] = int(Maneuver.LEFT if ev.direction > 0 else Maneuver.RIGHT)
        else:
            code[before] = NO_LABEL
    for ev in reversed(events):
        if not ev.confirmed:
            continue
        ahead = t < ev.time - 1e-9
        ttc[ahead] = ev.time - t[ahead]
        ndir[ahead] = ev.direction
    return TrackLabels(code=code, time_to_crossing=ttc, next_direction=ndir, delta_v=dv)


def label_names(codes: np.ndarray) -> list[str]:
    """Labels of maneuver codes (−1 → ``""``)."""
    return [MANEUVER_LABELS[c] if c >= 0 else "" for c in np.asarray(codes).tolist()]


@dataclass(frozen=True)
class SequenceConfig:
    """Maneuver sequences (module docstring): ``interval_s`` (s) per token, ``accel_threshold``
    (m/s²) of the accelerate/decelerate tokens, ``min_hold_s`` (s) of a confirmed crossing."""

    interval_s: float = 1.0
    accel_threshold: float = 1.0 / 3.0
    min_hold_s: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.interval_s) and 0 < self.interval_s <= 10):
            raise ValueError(f"SequenceConfig.interval_s must be in (0, 10] s, got {self.interval_s}")
        if not (math.isfinite(self.accel_threshold) and self.accel_threshold > 0):
            raise ValueError(f"SequenceConfig.accel_threshold must be positive, got {self.accel_threshold}")
        if not (math.isfinite(self.min_hold_s) and self.min_hold_s >= 0):
            raise ValueError(f"SequenceConfig.min_hold_s must be ≥ 0, got {self.min_hold_s}")

    def n_intervals(self, horizon_s: float) -> int:
        """Tokens in a horizon of ``horizon_s`` s (a whole number of intervals is required)."""
        n = horizon_s / self.interval_s
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError(f"horizon {horizon_s} s is not a whole number of {self.interval_s} s intervals")
        return int(round(n))


def sequence_tokens(
    t: np.ndarray, x: np.ndarray, lane: np.ndarray, n_intervals: int, cfg: SequenceConfig | None = None
) -> np.ndarray:
    """``(T, n_intervals)`` token codes (:class:`~vehicle_models.maneuvers.Maneuver`) of every sample of
    one track (``t`` uniform), −1 where unknown: an interval past the track's end, or one holding an
    unconfirmed crossing (see the module docstring)."""
    cfg = cfg or SequenceConfig()
    t = np.asarray(t, dtype=float)
    n = t.size
    out = np.full((n, n_intervals), NO_LABEL, dtype=np.int64)
    if n == 0:
        return out
    events = lane_change_events(t, lane, cfg.min_hold_s)
    v = label_speed(t, x)
    thr = cfg.accel_threshold * cfg.interval_s
    for j in range(n_intervals):
        t0 = t + j * cfg.interval_s
        t1 = t0 + cfg.interval_s
        i0 = np.searchsorted(t, t0 - 1e-9, side="left")
        i1 = np.searchsorted(t, t1 - 1e-9, side="left")
        ok = (i1 < n) & (i0 < n)
        dv = np.full(n, np.nan)
        dv[ok] = v[i1[ok]] - v[i0[ok]]
        tok = np.where(dv >= thr, int(Maneuver.ACCELERATE), np.where(dv <= -thr, int(Maneuver.DECELERATE), 0))
        col = np.where(ok, tok, NO_LABEL)
        for ev in reversed(events):  # the first crossing of the interval wins
            inside = (t0 < ev.time - 1e-9) & (ev.time <= t1 + 1e-9)
            if ev.confirmed:
                col[inside] = int(Maneuver.LEFT if ev.direction > 0 else Maneuver.RIGHT)
            else:
                col[inside] = NO_LABEL
        out[:, j] = col
    return out


def lateral_pattern(tokens) -> tuple[int, ...]:
    """The ordered lane-change tokens of a sequence (codes 3 = left, 4 = right), at most two kept."""
    lat = [int(c) for c in np.asarray(tokens).reshape(-1) if c in (int(Maneuver.LEFT), int(Maneuver.RIGHT))]
    return tuple(lat[:2])


def pattern_class(tokens) -> int:
    """Index into :data:`PATTERNS` of a sequence: 0 no lane change, 1 one, 2 two or more."""
    return min(len(lateral_pattern(tokens)), 2)
