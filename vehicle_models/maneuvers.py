"""The seed's five parametrised maneuver models D_j(s_start, t), vectorised.

Maneuvers: ``accelerate``, ``decelerate``, ``left`` (lane change), ``right`` (lane change) and
``keep`` ("no action"). Each is a model of how a vehicle moves once it has chosen the maneuver:

Longitudinal — the seed's car-following law toward the vehicle it will follow (for a lane change, the
leader in the target lane)::

    d_ref = c1 + c2·v                               desired bumper-to-bumper gap, m
    d_err = d_ra − d_ref                            d_ra: actual gap to the leader, m
    a_cf  = c_d·d_err + c_p·(v_b − v_m)             v_b: leader speed, v_m: own speed, m/s²

combined with a free-road term that holds the speed the vehicle had when it chose the maneuver,
``a_free = k_v·(v_des − v)``, as ``a_base = min(a_cf, a_free)`` when a leader is within the interaction
range and ``a_free`` otherwise (the seed's law alone would accelerate without bound toward a distant
leader; taking the minimum is the usual free-road/interaction split of IDM-type models).
``accelerate`` and ``decelerate`` shift this reference by ``± accel_shift`` / ``decel_shift``; every
result is clipped to the comfort limits ``[−max_decel, max_accel]``.

Lateral — a lane change moves the centre from its current lateral position to the target lane's centre
with the quintic ``y = y0 + (y1 − y0)·(10τ³ − 15τ⁴ + 6τ⁵)``, ``τ = (t − t_start)/T_lc`` (minimum jerk;
fits discretionary lane changes, REFERENCES), so it ends on the centre line with zero lateral speed
and acceleration. ``T_lc`` defaults to 4.5 s (reported means are 4.6 s and 6.3 s). A lane change to a
lane the road does not have is *not* prevented here: the vehicle leaves the road and the level-k reward
punishes it, as the seed's road-rule term intends.

Policies are decision sequences: row ``c`` of ``decisions`` gives one maneuver per decision interval.
A lane-change decision starts a lane change at the beginning of its interval unless one is already
in progress (then it is ignored); accelerate/decelerate apply while their interval lasts.

:func:`rollout` simulates many candidates × ``n_steps`` steps of ``dt`` in one call, vectorised over
candidates; the vehicles they react to are either fixed tracks (the others' predicted trajectories) or
the candidates themselves (``joint=True``: every vehicle reacts to the others as they move).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike

from vehicle_models.config import require
from vehicle_models.scene import Road

try:  # numba compiles the rollout kernel; without it the same code runs as (slow) Python
    from numba import njit as _njit

    def _jit(fn):
        # NumPy's floating-point error model: a division by zero gives inf/NaN instead of raising, so
        # the loops carry no zero checks (the same numbers otherwise; callers check the outputs)
        return _njit(cache=True, nogil=True, error_model="numpy")(fn)
except ImportError:  # pragma: no cover - numba is a dependency; this keeps a broken install usable

    def _jit(fn):
        return fn


__all__ = [
    "MANEUVER_LABELS",
    "CarFollowingParams",
    "LaneChangeState",
    "Maneuver",
    "ManeuverParams",
    "OtherTracks",
    "RolloutResult",
    "car_following_acceleration",
    "desired_gap",
    "infer_lane_change",
    "quintic_profile",
    "rollout",
    "rollout_kernel",
]


class Maneuver(IntEnum):
    """The seed's action set. Integer codes are used in decision arrays."""

    KEEP = 0
    ACCELERATE = 1
    DECELERATE = 2
    LEFT = 3
    RIGHT = 4

    @property
    def label(self) -> str:
        return MANEUVER_LABELS[self]

    @classmethod
    def from_label(cls, label: str) -> Maneuver:
        try:
            return cls(MANEUVER_LABELS.index(label))
        except ValueError:
            raise ValueError(f"unknown maneuver {label!r}; one of {', '.join(MANEUVER_LABELS)}") from None


MANEUVER_LABELS: tuple[str, ...] = ("keep", "accelerate", "decelerate", "left", "right")


@dataclass(frozen=True)
class CarFollowingParams:
    """Parameters of the seed's car-following law and the comfort limits of a human driver.

    Defaults: ``c1, c2, c_d, c_p`` are the project's calibration on the NGSIM I-80 leader/follower
    pairs (``../shared/data/ngsim_i80_pairs``, 121 pairs, congested 4:00–4:15 pm traffic): ``levelk-acc
    calibrate --pairs pairs.csv`` (split 85 training / 36 held-back pairs, seed 0) fitted them by
    simulating each follower against its recorded leader; spacing RMSE on the held-back pairs 5.03 m
    (whole 30–74 s pairs) against 5.47 m for the literature start values (2.0, 1.2, 0.1, 0.5) and
    107.5 m for a constant-speed follower. Over 5 s windows of the held-back pairs (the prediction
    horizon) these values give 2.03 m, the start values 1.88 m, constant speed 3.85 m; a fit on 5 s
    windows (``--fit-window 5``: c2 = 1.37, c_d = 0.056, c_p = 0.50) gives 1.62 m there but 5.18 m on
    whole pairs (docs/prediction_eval.md). ``c1`` sits at its lower bound of 1 m (a driver never aims
    to touch the leader). The other fields are typical literature values.
    """

    c1: float = 1.0  # m, standstill gap (calibrated, at its 1 m bound)
    c2: float = 1.49  # s, time-gap term of d_ref (calibrated)
    c_d: float = 0.157  # 1/s², gain on the gap error (calibrated)
    c_p: float = 0.575  # 1/s, gain on the speed difference (calibrated)
    k_v: float = 0.3  # 1/s, free-road speed-keeping gain
    interaction_range: float = 120.0  # m, leaders farther than this are ignored
    max_accel: float = 2.0  # m/s², comfort acceleration limit
    max_decel: float = 4.0  # m/s², comfort deceleration limit (positive)

    def __post_init__(self) -> None:
        for name in ("c2", "c_d", "c_p", "interaction_range", "max_accel", "max_decel"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, "CarFollowingParams", name, f"positive, got {value}")
        for name in ("c1", "k_v"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, "CarFollowingParams", name, f"≥ 0, got {value}")


@dataclass(frozen=True)
class ManeuverParams:
    """Parameters of the maneuver models on top of car following.

    ``accel_memory`` (s): a rollout starts from the vehicle's *measured* acceleration ``a_meas`` and
    relaxes toward the model's: ``a(t) = w(t)·a_meas + (1 − w(t))·a_model(t)``, ``w(t) = e^(−t/τ)``,
    before the accelerate/decelerate shift and the comfort clip. A driver braking now keeps braking
    for a while instead of jumping to the model's acceleration (the model does not see why it brakes:
    a leader beyond the sensors, a red light, a merge). 0 ignores ``a_meas``. The default, 2 s, was
    chosen with the level-k predictor on the training splits of the real data (I-80 minutes 0–7,
    US-101 maps 1, 2, 5–9; docs/study.md): mean of balanced accuracy and macro-F1, I-80 / US-101,
    0.350 / 0.340 (τ = 0; without lane_end_lookahead), 0.389 / 0.358 (1 s), 0.402 / 0.382 (2 s),
    0.412 / 0.377 (3 s) with the observed desired speed (3 s is not better on both roads). It applies
    only where the caller
    passes the measured acceleration (:func:`rollout`'s ``initial_acceleration``; the level-k game
    does), so rollouts that do not know it are unchanged.

    ``chain_lane_changes``: a left (right) decision while a left (right) lane change is in progress
    extends it by one more lane — a double lane change — instead of being ignored. The profile is
    re-timed so that the lateral position and speed stay continuous: the quintic from the original
    start toward the new target, at the progress ``τ'`` where it has the current position and with the
    duration that gives the current lateral speed (bounded to ``[1, 2]×`` the one-lane duration).
    """

    lane_change_duration: float = 4.5  # s
    accel_shift: float = 1.0  # m/s², added to the reference by `accelerate`
    decel_shift: float = 1.0  # m/s², subtracted by `decelerate`
    accel_memory: float = 2.0  # s, time constant of the measured initial acceleration (0: not used)
    chain_lane_changes: bool = False  # a same-direction lane change during one extends it by a lane

    def __post_init__(self) -> None:
        for name in ("lane_change_duration", "accel_shift", "decel_shift"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, "ManeuverParams", name, f"positive, got {value}")
        require(
            math.isfinite(self.accel_memory) and 0 <= self.accel_memory <= 30,
            "ManeuverParams",
            "accel_memory",
            f"in [0, 30] s, got {self.accel_memory}",
        )

    def accel_blend(self, dt: float) -> tuple[float, float]:
        """``(w0, decay)`` of the initial-acceleration blend for a rollout step ``dt`` (s): the weight of
        the measured acceleration is ``w0·decay^k`` at step ``k`` (``w0 = 0``: not used)."""
        if self.accel_memory <= 0:
            return 0.0, 0.0
        return 1.0, math.exp(-dt / self.accel_memory)


def desired_gap(v: ArrayLike, params: CarFollowingParams):
    """The seed's reference gap ``d_ref = c1 + c2·v`` (m) at speed ``v`` (m/s)."""
    return params.c1 + params.c2 * np.asarray(v, dtype=float)


def car_following_acceleration(gap: ArrayLike, v: ArrayLike, v_leader: ArrayLike, params: CarFollowingParams):
    """The seed's law ``a_ref = c_d·(d_ra − d_ref) + c_p·(v_b − v_m)`` (m/s², unclipped)."""
    gap = np.asarray(gap, dtype=float)
    v = np.asarray(v, dtype=float)
    return params.c_d * (gap - desired_gap(v, params)) + params.c_p * (np.asarray(v_leader, dtype=float) - v)


def quintic_profile(tau: ArrayLike):
    """Minimum-jerk profile ``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` and its derivative ``ds/dτ``, τ clipped to [0, 1]."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - tau) ** 2
    return s, ds


@dataclass(frozen=True)
class OtherTracks:
    """Fixed trajectories of the vehicles the candidates react to, sampled on the rollout grid.

    Arrays have shape ``(M, n_steps + 1)`` (``length``: ``(M,)``); ``x`` is the front bumper (m),
    ``lane`` the internal lane index, ``v`` the speed (m/s).
    """

    x: np.ndarray
    lane: np.ndarray
    v: np.ndarray
    length: np.ndarray

    @property
    def n(self) -> int:
        return self.x.shape[0]


@dataclass(frozen=True)
class LaneChangeState:
    """Lane changes already in progress at the start of a rollout (all arrays ``(C,)``).

    ``tau0`` is the progress of the quintic profile in ``[0, 1)`` (NaN: no lane change in progress),
    ``y_from``/``y_to`` the lateral centre the change started from and the one it ends on (m). A
    candidate with a lane change in progress continues it (lane-change decisions are ignored until it
    ends), following the leader in the target lane, exactly as if it had started it itself.
    """

    tau0: np.ndarray
    y_from: np.ndarray
    y_to: np.ndarray

    @classmethod
    def none(cls, n: int) -> LaneChangeState:
        """No lane change in progress for ``n`` candidates."""
        nan = np.full(n, np.nan)
        return cls(tau0=nan, y_from=nan.copy(), y_to=nan.copy())

    def take(self, index: ArrayLike) -> LaneChangeState:
        """The state of candidates ``index`` (e.g. one row per candidate policy of each vehicle)."""
        idx = np.asarray(index, dtype=int)
        return LaneChangeState(tau0=self.tau0[idx], y_from=self.y_from[idx], y_to=self.y_to[idx])


def infer_lane_change(
    y: ArrayLike, vy: ArrayLike, road: Road, min_lateral_speed: float = 0.25
) -> LaneChangeState:
    """Infer lane changes in progress from measured lateral position ``y`` (m) and speed ``vy`` (m/s).

    A vehicle moving sideways faster than ``min_lateral_speed`` (m/s) is taken to be on the quintic
    profile between the lane centre behind it (in the direction of motion) and the next one, provided
    that next lane exists; its progress ``τ0`` solves ``s(τ0) = (y − y_from)/(y_to − y_from)``. The
    measured ``vy`` only decides whether and which way it is moving: positions are more reliable than
    differentiated speeds. A vehicle drifting toward the road edge is not changing lanes.
    """
    require(math.isfinite(min_lateral_speed) and min_lateral_speed > 0, "infer_lane_change",
            "min_lateral_speed", "positive")  # fmt: skip
    y = np.atleast_1d(np.asarray(y, dtype=float))
    vy = np.broadcast_to(np.asarray(vy, dtype=float), y.shape)
    out = np.empty((3, *y.shape))
    lane_change_kernel(
        np.ascontiguousarray(y).reshape(-1), np.ascontiguousarray(vy).reshape(-1), float(road.lane_width),
        int(road.n_lanes), float(min_lateral_speed), out.reshape(3, -1),
    )  # fmt: skip
    return LaneChangeState(tau0=out[0], y_from=out[1], y_to=out[2])


@_jit
def _quintic_progress(frac):  # pragma: no cover - compiled
    """``τ`` with ``s(τ) = frac`` (:func:`quintic_profile`'s ``s``, the same arithmetic) by bisection on
    the monotone quintic, 40 halvings (2^-40 in τ)."""
    lo = 0.0
    hi = 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)  # in [0, 1]: quintic_profile's clip leaves it as it is
        t2 = mid * mid
        if t2 * mid * (10.0 - 15.0 * mid + 6.0 * t2) < frac:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@_jit
def lane_change_kernel(y, vy, w, n_lanes, min_lateral_speed, out):  # pragma: no cover - compiled
    """:func:`infer_lane_change` on 1-D ``y``, ``vy`` into ``out`` (3, n): ``τ0``, ``y_from``, ``y_to``
    (NaN where no lane change is in progress), element by element with the same arithmetic."""
    nan = np.nan
    for i in range(y.size):
        out[0, i] = nan
        out[1, i] = nan
        out[2, i] = nan
        yi = y[i]
        left = vy[i] > min_lateral_speed
        right = vy[i] < -min_lateral_speed
        if not (left or right):
            continue
        below = np.floor(yi / w - 0.5)  # index of the lane centre at or below y
        centre = (below + 0.5) * w
        # numpy.isclose(y, centre, atol=1e-9): |y − c| ≤ atol + rtol·|c|, rtol = 1e-5
        at_centre = abs(yi - centre) <= 1e-9 + 1e-5 * abs(centre)
        # moving left: from the centre at/below y to the next one; moving right: from the centre above
        # (or y itself when exactly on a centre) to the one below
        if left:
            from_idx = below
        elif at_centre:
            from_idx = below
        else:
            from_idx = below + 1.0
        to_idx = from_idx + 1.0 if left else from_idx - 1.0
        if not ((to_idx >= 0) and (to_idx < n_lanes) and (from_idx >= -1)):
            continue
        y_from = (from_idx + 0.5) * w
        y_to = (to_idx + 0.5) * w
        frac = min(max((yi - y_from) / (y_to - y_from), 0.0), 1.0)
        tau0 = _quintic_progress(frac)
        if tau0 < 1.0 - 1e-9:
            out[0, i] = tau0
            out[1, i] = y_from
            out[2, i] = y_to


@dataclass(frozen=True)
class RolloutResult:
    """Rollout of ``C`` candidates over ``T + 1`` time points (``t[0] = 0``).

    ``x, y, v, a, vy``: ``(C, T+1)`` float; ``lane``: ``(C, T+1)`` int (may lie outside the road).
    ``a[:, k]`` is the acceleration applied from ``t[k]`` to ``t[k+1]`` (the last column repeats it).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    v: np.ndarray
    a: np.ndarray
    vy: np.ndarray
    lane: np.ndarray


def rollout(
    x0: ArrayLike,
    y0: ArrayLike,
    v0: ArrayLike,
    decisions: ArrayLike,
    road: Road,
    *,
    decision_dt: float = 1.0,
    others: OtherTracks | None = None,
    exclude: ArrayLike | None = None,
    joint: bool = False,
    length: ArrayLike | None = None,
    desired_speed: ArrayLike | None = None,
    car_following: CarFollowingParams | None = None,
    maneuver: ManeuverParams | None = None,
    dt: float = 0.05,
    n_steps: int = 100,
    lane_change: LaneChangeState | None = None,
    initial_acceleration: ArrayLike | None = None,
) -> RolloutResult:
    """Simulate ``C`` candidate policies for ``n_steps`` steps of ``dt`` seconds.

    Parameters
    ----------
    x0, y0, v0
        ``(C,)`` initial front-bumper position (m), lateral centre (m), speed (m/s).
    decisions
        ``(C, n_dec)`` maneuver codes (:class:`Maneuver`), one per decision interval; the last one is
        held if the horizon is longer than ``n_dec·decision_dt``.
    road
        The road (lane width, lanes).
    decision_dt
        Length of a decision interval, s.
    others
        Fixed tracks of ``M`` vehicles the candidates follow (see :class:`OtherTracks`).
    exclude
        ``(C, M)`` bool, True where other ``m`` is candidate ``c`` itself (never its own leader).
    joint
        If True the candidates also react to each other (candidate ``c`` never to itself): a joint
        simulation of all of them.
    length
        ``(C,)`` candidate lengths, m (used when candidates lead each other); default 4.5 m.
    desired_speed
        ``(C,)`` speed the free-road term holds, m/s; default ``v0``.
    car_following, maneuver
        Model parameters (defaults: :class:`CarFollowingParams`, :class:`ManeuverParams`).
    dt, n_steps
        Step (s) and number of steps (the seed: 50 ms × 100 = 5 s).
    lane_change
        Lane changes already in progress at the start (see :class:`LaneChangeState` and
        :func:`infer_lane_change`); default none.
    initial_acceleration
        ``(C,)`` measured acceleration at the start, m/s², blended in with the time constant
        ``maneuver.accel_memory`` (see :class:`ManeuverParams`); default ``None``: not known, no blend
        (whatever ``accel_memory`` says).
    """
    cf = car_following or CarFollowingParams()
    mp = maneuver or ManeuverParams()
    x = np.array(x0, dtype=float).reshape(-1)
    y = np.array(y0, dtype=float).reshape(-1)
    v = np.array(v0, dtype=float).reshape(-1)
    n_c = x.size
    if y.size != n_c or v.size != n_c:
        raise ValueError("rollout: x0, y0 and v0 must have the same length")
    dec = np.asarray(decisions, dtype=int)
    if dec.ndim == 1:
        dec = dec[:, None]
    if dec.shape[0] != n_c:
        raise ValueError(f"rollout: decisions has {dec.shape[0]} rows for {n_c} candidates")
    if not (np.isfinite(x).all() and np.isfinite(y).all() and np.isfinite(v).all()):
        raise ValueError("rollout: initial states must be finite")
    if n_steps < 1 or not dt > 0 or not decision_dt > 0:
        raise ValueError("rollout: n_steps ≥ 1, dt > 0 and decision_dt > 0 are required")
    v_des = (
        v.copy()
        if desired_speed is None
        else np.broadcast_to(np.asarray(desired_speed, float), (n_c,)).copy()
    )
    own_len = (
        np.full(n_c, 4.5) if length is None else np.broadcast_to(np.asarray(length, float), (n_c,)).copy()
    )
    steps_per_dec = decision_dt / dt
    if abs(steps_per_dec - round(steps_per_dec)) > 1e-6:
        raise ValueError(f"rollout: decision_dt ({decision_dt} s) must be a multiple of dt ({dt} s)")
    if others is not None and others.n > 0:
        if others.x.shape[1] < n_steps + 1:
            raise ValueError("rollout: other tracks are shorter than the horizon")
        o_x = np.ascontiguousarray(others.x, dtype=float)
        o_lane = np.ascontiguousarray(others.lane, dtype=np.int64)
        o_v = np.ascontiguousarray(others.v, dtype=float)
        o_len = np.ascontiguousarray(others.length, dtype=float)
        excl = (
            np.zeros((n_c, others.n), dtype=np.bool_)
            if exclude is None
            else np.ascontiguousarray(exclude, dtype=np.bool_)
        )
        if excl.shape != (n_c, others.n):
            raise ValueError(f"rollout: exclude must have shape {(n_c, others.n)}")
    else:
        o_x = np.zeros((0, n_steps + 1))
        o_lane = np.zeros((0, n_steps + 1), dtype=np.int64)
        o_v = np.zeros((0, n_steps + 1))
        o_len = np.zeros(0)
        excl = np.zeros((n_c, 0), dtype=np.bool_)
    xs = np.empty((n_c, n_steps + 1))
    ys = np.empty_like(xs)
    vs = np.empty_like(xs)
    vys = np.zeros_like(xs)
    acc = np.zeros_like(xs)
    lanes = np.empty((n_c, n_steps + 1), dtype=np.int64)
    lc = LaneChangeState.none(n_c) if lane_change is None else lane_change
    lc_arrays = [np.ascontiguousarray(np.broadcast_to(np.asarray(a, float), (n_c,))) for a in
                 (lc.tau0, lc.y_from, lc.y_to)]  # fmt: skip
    a_init = (
        np.zeros(n_c)
        if initial_acceleration is None
        else np.ascontiguousarray(np.broadcast_to(np.asarray(initial_acceleration, float), (n_c,)))
    )
    if not np.isfinite(a_init).all():
        raise ValueError("rollout: initial_acceleration must be finite")
    a_w0, a_decay = mp.accel_blend(float(dt)) if initial_acceleration is not None else (0.0, 0.0)
    _rollout_kernel(
        x,
        y,
        v,
        v_des,
        own_len,
        np.ascontiguousarray(dec, dtype=np.int64),
        int(round(steps_per_dec)),
        o_x,
        o_lane,
        o_v,
        o_len,
        excl,
        bool(joint),
        cf.c1,
        cf.c2,
        cf.c_d,
        cf.c_p,
        cf.k_v,
        cf.interaction_range,
        cf.max_accel,
        cf.max_decel,
        mp.accel_shift,
        mp.decel_shift,
        mp.lane_change_duration,
        road.lane_width,
        float(dt),
        int(n_steps),
        xs,
        ys,
        vs,
        vys,
        acc,
        lanes,
        *lc_arrays,
        np.zeros(n_c, dtype=np.int64),
        np.zeros(n_c, dtype=np.int64),
        a_init,
        a_w0,
        a_decay,
        bool(mp.chain_lane_changes),
    )
    return RolloutResult(t=np.arange(n_steps + 1) * dt, x=xs, y=ys, v=vs, a=acc, vy=vys, lane=lanes)


@_jit
def _chain(t, t0, y0, y1, T, extra, t_lc):  # pragma: no cover - compiled
    """Re-time a lane change in progress (quintic from ``y0`` to ``y1`` started at ``t0``, lasting
    ``T``) at time ``t`` so that it ends ``extra`` m farther, with continuous position and lateral
    speed (see :class:`ManeuverParams`). Returns the new ``(t0, y1, T)``."""
    tau = (t - t0) / T
    if tau < 0.0:
        tau = 0.0
    elif tau > 1.0:
        tau = 1.0
    t2 = tau * tau
    span = y1 - y0
    y_now = y0 + span * t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    vy_now = span * 30.0 * t2 * (1.0 - tau) ** 2 / T
    new_span = span + extra
    frac = (y_now - y0) / new_span  # in [0, 1): the new target is farther in the same direction
    lo = 0.0
    hi = 1.0
    for _ in range(40):  # bisection on the monotone quintic
        mid = 0.5 * (lo + hi)
        m2 = mid * mid
        if m2 * mid * (10.0 - 15.0 * mid + 6.0 * m2) < frac:
            lo = mid
        else:
            hi = mid
    tau_n = 0.5 * (lo + hi)
    ds = 30.0 * tau_n * tau_n * (1.0 - tau_n) ** 2
    T_new = 2.0 * t_lc
    if abs(vy_now) > 1e-9:
        T_new = new_span * ds / vy_now
    # bounds: a two-lane change takes between one and two one-lane durations
    if T_new < t_lc:
        T_new = t_lc
    elif T_new > 2.0 * t_lc:
        T_new = 2.0 * t_lc
    return t - tau_n * T_new, y1 + extra, T_new


@_jit
def _rollout_kernel(
    x0,
    y0,
    v0,
    v_des,
    own_len,
    dec,
    steps_per_dec,
    o_x,
    o_lane,
    o_v,
    o_len,
    excl,
    joint,
    c1,
    c2,
    c_d,
    c_p,
    k_v,
    rng,
    a_max,
    b_max,
    acc_shift,
    dec_shift,
    t_lc,
    width,
    dt,
    n_steps,
    xs,
    ys,
    vs,
    vys,
    acc,
    lanes,
    lc_tau0,
    lc_from,
    lc_to,
    start,
    parent,
    a_init,
    a_w0,
    a_decay,
    chain,
):  # pragma: no cover - compiled
    """Compiled inner loop of :func:`rollout` (synchronous update of all candidates per step).

    ``lc_tau0, lc_from, lc_to``: ``(C,)`` initial lane-change state (NaN ``lc_tau0`` = not changing;
    see :class:`LaneChangeState`).

    ``start, parent``: ``(C,)`` int64 prefix sharing (not with ``joint``). A candidate with
    ``start[c] = s > 0`` has the same decisions as candidate ``parent[c]`` (which must have
    ``start = 0``) before step ``s`` and the same initial state, so its steps ``0 … s`` are copied from
    the parent instead of simulated: a policy that waits 3 s costs 2 s of simulation. All zeros: every
    candidate simulated from the start.

    ``a_init`` ``(C,)``, ``a_w0``, ``a_decay``: the measured initial acceleration and its blend weight
    ``a_w0·a_decay^k`` at step ``k`` (see :class:`ManeuverParams`; ``a_w0 = 0``: unused). ``chain``:
    same-direction lane-change decisions during a lane change extend it by a lane.
    """
    n_c = x0.shape[0]
    changing = np.zeros(n_c, dtype=np.bool_)
    lc_t0 = np.zeros(n_c)
    lc_y0 = np.zeros(n_c)
    lc_y1 = np.zeros(n_c)
    lc_T = np.full(n_c, t_lc)  # duration of each candidate's current lane change (chaining re-times it)
    ref_lane = np.zeros(n_c, dtype=np.int64)
    for c in range(n_c):
        xs[c, 0] = x0[c]
        ys[c, 0] = y0[c]
        vs[c, 0] = v0[c]
        vys[c, 0] = 0.0
        lanes[c, 0] = int(np.floor(y0[c] / width))
        tau0 = lc_tau0[c]
        if tau0 == tau0:  # not NaN: a lane change already in progress
            changing[c] = True
            lc_t0[c] = -tau0 * t_lc
            lc_y0[c] = lc_from[c]
            lc_y1[c] = lc_to[c]
            ref_lane[c] = int(np.floor(lc_to[c] / width))
            vys[c, 0] = (lc_to[c] - lc_from[c]) * 30.0 * tau0 * tau0 * (1.0 - tau0) ** 2 / t_lc
    n_o = o_x.shape[0]
    n_dec = dec.shape[1]
    # decision index and "a decision interval starts here" per step, computed once (integer division
    # by a run-time value in the inner loop costs more than the dynamics)
    dec_of_step = np.empty(n_steps, dtype=np.int64)
    starts = np.zeros(n_steps, dtype=np.bool_)
    for k in range(n_steps):
        d = k // steps_per_dec
        starts[k] = (k % steps_per_dec == 0) and d < n_dec
        dec_of_step[k] = d if d < n_dec else n_dec - 1
    inv_dt = 1.0 / dt
    inv_t_lc = 1.0 / t_lc
    # weight of the measured initial acceleration at each step
    wk = np.zeros(n_steps)
    if a_w0 > 0.0:
        w = a_w0
        for k in range(n_steps):
            wk[k] = w
            w *= a_decay
    # Without `joint` the candidates are independent: each is simulated on its own, its state in
    # local variables (_independent, same arithmetic). With `joint` every step needs all candidates'
    # previous state: all of them advance step by step together.
    # order: candidates simulated from step 0 first (the parents), then those that start later
    order = np.empty(n_c, dtype=np.int64)
    n_first = 0
    for c in range(n_c):
        if joint or start[c] <= 0:
            order[n_first] = c
            n_first += 1
    n_late = n_first
    for c in range(n_c):
        if not joint and start[c] > 0:
            order[n_late] = c
            n_late += 1
    for c in range(n_c):
        s_c = start[c]
        if joint or s_c <= 0:
            continue
        if s_c > n_steps:
            s_c = n_steps
        # the lane-change state at step s_c: replay the end-of-change test of the parent's steps
        for k in range(s_c):
            if changing[c] and (k * dt + dt - lc_t0[c]) * inv_t_lc >= 1.0:
                changing[c] = False
    if not joint:
        _independent(
            order, n_first, start, parent, dec, dec_of_step, starts, o_x, o_lane, o_v, o_len, excl, v_des,
            c1, c2, c_d, c_p, k_v, rng, a_max, b_max, acc_shift, dec_shift, width, dt, inv_dt, inv_t_lc,
            n_steps, xs, ys, vs, vys, acc, lanes, changing, lc_t0, lc_y0, lc_y1, ref_lane,
            a_init, wk, a_w0 > 0.0, chain, lc_T, t_lc,
        )  # fmt: skip
        for c in range(n_c):
            acc[c, n_steps] = acc[c, n_steps - 1]
        return
    block = n_c
    for phase in range(2):
        lo_i = 0 if phase == 0 else n_first
        hi_i = n_first if phase == 0 else n_c
        for b0 in range(lo_i, hi_i, block):
            b1 = min(b0 + block, hi_i)
            k_begin = n_steps
            for ii in range(b0, b1):
                c = order[ii]
                s_c = 0 if phase == 0 else min(start[c], n_steps)
                if s_c > 0:
                    p = parent[c]
                    for k in range(s_c + 1):
                        xs[c, k] = xs[p, k]
                        ys[c, k] = ys[p, k]
                        vs[c, k] = vs[p, k]
                        vys[c, k] = vys[p, k]
                        lanes[c, k] = lanes[p, k]
                    for k in range(s_c):
                        acc[c, k] = acc[p, k]
                if s_c < k_begin:
                    k_begin = s_c
            for k in range(k_begin, n_steps):
                for ii in range(b0, b1):
                    c = order[ii]
                    if phase == 1 and k < start[c]:
                        continue
                    t = k * dt
                    xc = xs[c, k]
                    yc = ys[c, k]
                    vc = vs[c, k]
                    code = dec[c, dec_of_step[k]]
                    cur_lane = lanes[c, k]
                    if starts[k] and (code == 3 or code == 4):
                        if not changing[c]:
                            target = cur_lane + 1 if code == 3 else cur_lane - 1
                            changing[c] = True
                            lc_t0[c] = t
                            lc_y0[c] = yc
                            lc_y1[c] = (target + 0.5) * width
                            lc_T[c] = t_lc
                            ref_lane[c] = target
                        elif chain and (code == 3) == (lc_y1[c] > lc_y0[c]):
                            d = 1 if code == 3 else -1
                            lc_t0[c], lc_y1[c], lc_T[c] = _chain(t, lc_t0[c], lc_y0[c], lc_y1[c], lc_T[c],
                                                                 d * width, t_lc)  # fmt: skip
                            ref_lane[c] += d
                    if not changing[c]:
                        ref_lane[c] = cur_lane
                    rl = ref_lane[c]
                    # nearest leader in the reference lane: fixed tracks, then (joint) other candidates
                    gap = np.inf
                    v_lead = vc
                    for m in range(n_o):
                        if excl[c, m] or o_lane[m, k] != rl:
                            continue
                        ox = o_x[m, k]
                        if ox > xc:
                            g = ox - o_len[m] - xc
                            if g < gap:
                                gap = g
                                v_lead = o_v[m, k]
                    if joint:
                        for j in range(n_c):
                            if j == c or lanes[j, k] != rl:
                                continue
                            xj = xs[j, k]
                            if xj > xc:
                                g = xj - own_len[j] - xc
                                if g < gap:
                                    gap = g
                                    v_lead = vs[j, k]
                    a = k_v * (v_des[c] - vc)
                    if gap < rng:
                        a_cf = c_d * (gap - (c1 + c2 * vc)) + c_p * (v_lead - vc)
                        if a_cf < a:
                            a = a_cf
                    if a_w0 > 0.0:
                        a = wk[k] * a_init[c] + (1.0 - wk[k]) * a
                    if code == 1:
                        a += acc_shift
                    elif code == 2:
                        a -= dec_shift
                    if a > a_max:
                        a = a_max
                    elif a < -b_max:
                        a = -b_max
                    v_new = vc + a * dt
                    if v_new < 0.0:
                        v_new = 0.0  # vehicles do not reverse
                    acc[c, k] = (v_new - vc) * inv_dt
                    xs[c, k + 1] = xc + 0.5 * (vc + v_new) * dt
                    vs[c, k + 1] = v_new
                    y_new = yc
                    vy_new = 0.0
                    if changing[c]:
                        inv_T = 1.0 / lc_T[c]
                        tau = (t + dt - lc_t0[c]) * inv_T
                        if tau >= 1.0:
                            tau = 1.0
                            changing[c] = False
                        t2 = tau * tau
                        one_m = 1.0 - tau
                        y_new = lc_y0[c] + (lc_y1[c] - lc_y0[c]) * t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
                        vy_new = (lc_y1[c] - lc_y0[c]) * 30.0 * t2 * one_m * one_m * inv_T
                    vys[c, k + 1] = vy_new
                    ys[c, k + 1] = y_new
                    # y changes only during a lane change: skip the division otherwise (same result)
                    lanes[c, k + 1] = int(np.floor(y_new / width)) if y_new != yc else cur_lane
    for c in range(n_c):
        acc[c, n_steps] = acc[c, n_steps - 1]


@_jit
def _independent(
    order, n_first, start, parent, dec, dec_of_step, starts, o_x, o_lane, o_v, o_len, excl, v_des,
    c1, c2, c_d, c_p, k_v, rng, a_max, b_max, acc_shift, dec_shift, width, dt, inv_dt, inv_t_lc,
    n_steps, xs, ys, vs, vys, acc, lanes, changing, lc_t0, lc_y0, lc_y1, ref_lane,
    a_init, wk, blend, chain, lc_T, t_lc,
):  # fmt: skip  # pragma: no cover - compiled
    """The non-joint rollout: candidate by candidate, the state carried in local variables.

    The arithmetic is that of the joint loop in :func:`_rollout_kernel` term by term (the tests check
    the two paths agree); candidates that share a prefix copy it from their parent (simulated first).
    """
    n_c = xs.shape[0]
    n_o = o_x.shape[0]
    for ii in range(n_c):
        c = order[ii]
        s_c = 0 if ii < n_first else min(start[c], n_steps)
        if s_c > 0:
            p = parent[c]
            for k in range(s_c + 1):
                xs[c, k] = xs[p, k]
                ys[c, k] = ys[p, k]
                vs[c, k] = vs[p, k]
                vys[c, k] = vys[p, k]
                lanes[c, k] = lanes[p, k]
            for k in range(s_c):
                acc[c, k] = acc[p, k]
        xc = xs[c, s_c]
        yc = ys[c, s_c]
        vc = vs[c, s_c]
        cur_lane = lanes[c, s_c]
        ch = changing[c]
        t0 = lc_t0[c]
        y0 = lc_y0[c]
        y1 = lc_y1[c]
        rl = ref_lane[c]
        vd = v_des[c]
        T = lc_T[c]
        inv_T = 1.0 / T
        ai0 = a_init[c]
        for k in range(s_c, n_steps):
            t = k * dt
            code = dec[c, dec_of_step[k]]
            if starts[k] and (code == 3 or code == 4):
                if not ch:
                    target = cur_lane + 1 if code == 3 else cur_lane - 1
                    ch = True
                    t0 = t
                    y0 = yc
                    y1 = (target + 0.5) * width
                    T = t_lc
                    inv_T = inv_t_lc
                    rl = target
                elif chain and (code == 3) == (y1 > y0):
                    d = 1 if code == 3 else -1
                    t0, y1, T = _chain(t, t0, y0, y1, T, d * width, t_lc)
                    inv_T = 1.0 / T
                    rl += d
            if not ch:
                rl = cur_lane
            gap = np.inf
            v_lead = vc
            for m in range(n_o):
                if excl[c, m] or o_lane[m, k] != rl:
                    continue
                ox = o_x[m, k]
                if ox > xc:
                    g = ox - o_len[m] - xc
                    if g < gap:
                        gap = g
                        v_lead = o_v[m, k]
            a = k_v * (vd - vc)
            if gap < rng:
                a_cf = c_d * (gap - (c1 + c2 * vc)) + c_p * (v_lead - vc)
                if a_cf < a:
                    a = a_cf
            if blend:
                a = wk[k] * ai0 + (1.0 - wk[k]) * a
            if code == 1:
                a += acc_shift
            elif code == 2:
                a -= dec_shift
            if a > a_max:
                a = a_max
            elif a < -b_max:
                a = -b_max
            v_new = vc + a * dt
            if v_new < 0.0:
                v_new = 0.0  # vehicles do not reverse
            acc[c, k] = (v_new - vc) * inv_dt
            xc = xc + 0.5 * (vc + v_new) * dt
            vc = v_new
            y_new = yc
            vy_new = 0.0
            if ch:
                tau = (t + dt - t0) * inv_T
                if tau >= 1.0:
                    tau = 1.0
                    ch = False
                t2 = tau * tau
                one_m = 1.0 - tau
                y_new = y0 + (y1 - y0) * t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
                vy_new = (y1 - y0) * 30.0 * t2 * one_m * one_m * inv_T
            if y_new != yc:
                cur_lane = int(np.floor(y_new / width))
            yc = y_new
            xs[c, k + 1] = xc
            vs[c, k + 1] = vc
            ys[c, k + 1] = yc
            vys[c, k + 1] = vy_new
            lanes[c, k + 1] = cur_lane


# Public name for compiled callers: numba code (the level-k game) calls the kernel inside its own
# compiled loop with preallocated arrays, avoiding Python overhead per call. Argument order and
# shapes are those of ``_rollout_kernel`` above; outputs are written in place.
rollout_kernel = _rollout_kernel
