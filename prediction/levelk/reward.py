"""Reward of a joint state (seed eq. 1) and the discounted horizon value (eq. 2).

For vehicle ``i`` in the joint state ``s_t`` (its own state and every other vehicle's)::

    C(s_t) = w1·Rc + w2·Rs + w3·Ro + w4·Rf  (+ w5·Rm + w6·Ra, see below)

    Rc = −1  if i's body overlaps another body (collision)
    Rs = −1  if i's safety envelope overlaps another's (envelope = body scaled by `envelope_factor`,
             1.25 in the seed, about the body centre, in length and in width)
    Ro = −1  if i's body leaves the carriageway (off the road, or into a lane that does not exist),
             or breaks a map rule (see "Map features" below)
    Rf = 1 − |v − v_des| / v_des, floored at −1: rewards higher velocity up to the desired speed
    Rm = −1  if i's body straddles a lane marking (Tian et al. 2022's "lane marking" term)
    Ra = −(a / 1 m/s²)²: effort / comfort

and the horizon value of a candidate rollout (eq. 2) over ``T`` steps of ``dt`` (the seed: 100 × 50 ms)::

    V = Σ_{t=1..T} γ^{t−1}·C(s_t)   [ / Σ_{t=1..T} γ^{t−1}  when `normalise` ]

Choices and their reasons (all configurable in :class:`RewardConfig`):

* **Weights.** Ratios from Tian et al. (../shared/REFERENCES.md: collision 1000, off-road 500, safety
  zone 100, lane marking 50, speed 1 + progress 5): collision 1000, safety envelope 100, road rule 500.
  The velocity weight (10 on a term in [−1, 1]) and the lane-marking weight (3) are set together with
  the quantal temperature (0.2, :class:`~prediction.levelk.LevelKConfig`): a lane change straddles a
  marking for ≈ 1.4 s, −3 × 0.28 ≈ −0.84 on the averaged value, so it pays off when it gains about
  8 % of the desired speed over the horizon, and a free vehicle on an empty road is given ≈ 1.5 %
  probability of a lane change to each side (real traffic: a few % of frames, REFERENCES). Safety
  terms dominate the velocity term by two orders of magnitude, so no best response accepts a
  predicted collision to gain speed.
* **Two terms beyond the seed's four.** Without the marking term, keep and a lane change onto an
  equally free lane tie (same velocity), and a quantal response would predict lane changes for every
  free vehicle. Without the effort term, "accelerate" ties with or beats "keep" whenever a vehicle is
  below its desired speed. Both are small (set ``lane_marking = comfort = 0`` for the seed's four).
* **Map features** (:class:`~vehicle_models.scene.Road`: lanes that start or end, exits). Each
  vehicle has a ``[start, end]`` interval per lane (:meth:`~vehicle_models.scene.Road.lane_bounds`:
  through traffic, or bound for an exit): ``Ro = −1`` while any part of its body is in a lane whose
  end its front bumper has passed (it is still in an ending lane past its end: a merge, a lane drop, an
  exit-only lane for through traffic, a through lane for an exit-bound vehicle past its exit), or
  while its body straddles the marking between two lanes where one of them has not joined the road
  yet (crossing the gore of an on-ramp). With ``lane_end_lookahead`` (default) a body still entirely in
  an ending lane also breaks the rule once it is past its *last exit point*: closer to the end than a
  lane change started now would need to get the body out (``x + v·t_out > end``, ``t_out`` the time
  the lane-change profile takes to move the body out of the lane: 2.9 s for a 1.8 m car in a 3.7 m
  lane with the 4.5 s change). Without it a rollout could slow down just enough to reach the end only
  after the 5 s horizon, which no driver in an ending lane does. No special case makes anybody
  change lanes: the rollouts that leave an ending lane in time are simply the ones that do not pay
  ``w3`` per step, so the
  mandatory lane change emerges from the game (and ``w3 = 500`` against the safety envelope's 100 and
  the collision's 1000 says how hard a driver squeezes in before giving up).
* **Desired speed** ``v_des = max(v0, desired_speed_factor · speed_limit)`` per vehicle, also used as
  the free-road speed of the rollouts (a driver stuck behind a slow leader wants the speed limit,
  not the speed it was forced down to). ``desired_speed_factor = 0`` uses each vehicle's current
  speed. Callers that know a vehicle's desired speed (a simulator) pass it explicitly.
* **Envelope.** The seed's static envelope is small at highway speed (0.56 m in front of a 4.5 m car);
  ``envelope_time_gap`` (s, default 0 = the seed) stretches each envelope forward by ``time_gap·v``.
* **Discount** ``γ = 0.99`` per 50 ms step (the last step of a 5 s horizon still weighs 0.37):
  Tian's 0.8 per 0.25 s (0.956 per 50 ms) would discount everything beyond ≈ 1 s, making a lane
  change that pays after 2 s invisible.
* **Normalisation** by the sum of discount weights does not change any arg-max; it puts values in
  reward-per-step units, so the quantal temperature has the same meaning whatever the horizon and γ.
* **Acceleration of a state**: the acceleration applied during the step that led to it.

:func:`state_rewards` is the NumPy reference (per step, per term: readable, tested against closed
forms); :func:`horizon_values` the compiled version the game uses; the tests check they agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from vehicle_models.compiled import njit
from vehicle_models.config import require
from vehicle_models.maneuvers.laws import quintic_s
from vehicle_models.scene import Road

__all__ = [
    "DesiredSpeedConfig",
    "DesiredSpeedMode",
    "RewardConfig",
    "desired_speeds",
    "horizon_values",
    "leave_times",
    "observed_desired_speeds",
    "state_rewards",
    "values_kernel",
]

ACCEL_REF = 1.0  # m/s², acceleration that costs one unit of the effort term


@dataclass(frozen=True)
class RewardConfig:
    """Weights and shape of the reward (module docstring gives the reasons for the defaults)."""

    collision: float = 1000.0  # w1
    safety: float = 100.0  # w2
    road: float = 500.0  # w3
    velocity: float = 10.0  # w4
    lane_marking: float = 3.0  # w5
    comfort: float = 0.1  # w6, per (m/s²)²
    envelope_factor: float = 1.25  # –, envelope = factor × body, length and width
    envelope_time_gap: float = 0.0  # s, forward stretch of the envelope per m/s of speed
    discount: float = 0.99  # γ per rollout step
    normalise: bool = True
    desired_speed_factor: float = 1.0  # v_des = max(v0, factor · speed limit)
    lane_end_lookahead: bool = True  # an ending lane past its last exit point breaks the road rule

    def __post_init__(self) -> None:
        for name in ("collision", "safety", "road", "velocity", "lane_marking", "comfort"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, "RewardConfig", name, f"≥ 0, got {value}")
        require(
            math.isfinite(self.envelope_factor) and 1.0 <= self.envelope_factor <= 5.0,
            "RewardConfig",
            "envelope_factor",
            f"in [1, 5], got {self.envelope_factor}",
        )
        require(
            math.isfinite(self.envelope_time_gap) and 0 <= self.envelope_time_gap <= 5.0,
            "RewardConfig",
            "envelope_time_gap",
            f"in [0, 5] s, got {self.envelope_time_gap}",
        )
        require(
            math.isfinite(self.discount) and 0 < self.discount <= 1,
            "RewardConfig",
            "discount",
            f"in (0, 1], got {self.discount}",
        )
        require(
            math.isfinite(self.desired_speed_factor) and 0 <= self.desired_speed_factor <= 2,
            "RewardConfig",
            "desired_speed_factor",
            f"in [0, 2], got {self.desired_speed_factor}",
        )


def desired_speeds(
    v0: np.ndarray, road: Road, config: RewardConfig, lane: np.ndarray | None = None
) -> np.ndarray:
    """``v_des = max(v0, desired_speed_factor · speed_limit)`` (m/s), floored at 1 m/s (Rf divides).

    With ``lane`` (internal lanes, like ``v0``) the limit is each lane's own (``Road.lane_speed_limits``)."""
    v0 = np.asarray(v0, dtype=float)
    limit = road.speed_limit if lane is None else road.lane_speed_limit(np.asarray(lane))
    return np.maximum(np.maximum(v0, config.desired_speed_factor * limit), 1.0)


def leave_times(width: np.ndarray, lane_width: float, lane_change_duration: float) -> np.ndarray:
    """Time (s) the quintic lane-change profile takes to move a body of ``width`` (m) entirely out of
    a lane of ``lane_width`` (m) when it starts at the lane centre: ``T_lc·τ`` with
    ``s(τ) = (lane_width + width) / (2·lane_width)``."""
    frac = np.clip((lane_width + np.asarray(width, dtype=float)) / (2.0 * lane_width), 0.0, 1.0)
    lo = np.zeros_like(frac)
    hi = np.ones_like(frac)
    for _ in range(40):  # bisection on the monotone profile
        mid = 0.5 * (lo + hi)
        s = quintic_s(mid)
        lo = np.where(s < frac, mid, lo)
        hi = np.where(s < frac, hi, mid)
    return lane_change_duration * 0.5 * (lo + hi)


def _bounds_arrays(lane_bounds, n_c: int, n_lanes: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(C, n_lanes)`` lane starts and ends of each candidate from ``None`` (no features), an
    ``(n_lanes, 2)`` table (all candidates) or a ``(C, n_lanes, 2)`` one; and whether any is finite."""
    if lane_bounds is None:
        return np.full((n_c, n_lanes), -np.inf), np.full((n_c, n_lanes), np.inf), False
    b = np.asarray(lane_bounds, dtype=float)
    b = np.broadcast_to(b, (n_c, n_lanes, 2)) if b.ndim == 2 else b
    if b.shape != (n_c, n_lanes, 2):
        raise ValueError(f"lane_bounds must be ({n_lanes}, 2) or ({n_c}, {n_lanes}, 2), got {b.shape}")
    lo = np.ascontiguousarray(b[..., 0])
    hi = np.ascontiguousarray(b[..., 1])
    return lo, hi, bool(np.isfinite(lo).any() or np.isfinite(hi).any())


class DesiredSpeedMode(StrEnum):
    """Where an observed vehicle's desired speed comes from (:class:`DesiredSpeedConfig`)."""

    LIMIT = "limit"
    OBSERVED = "observed"


@dataclass(frozen=True)
class DesiredSpeedConfig:
    """The desired speed ``v_des`` of vehicles whose driver's own is not known (recorded or perceived
    traffic; a simulator passes its drivers' own).

    ``mode = "limit"``: ``max(v, desired_speed_factor · speed limit)`` (:func:`desired_speeds`): every
    driver wants the limit, so a vehicle below it is predicted to speed up whenever nothing visible
    stops it — in congested traffic, or at the downstream edge of a recorded section whose leaders
    are not seen, that is most vehicles. ``mode = "observed"`` (:func:`observed_desired_speeds`):
    what the vehicle itself showed recently and what its lane ahead flows at::

        v_des = max(v, q-quantile of its own speeds over the last `window` s,
                    mean speed of the vehicles ahead in its lane within `flow_distance` m) + margin

    (the flow of the adjacent lanes too with ``flow_lanes = 1``). The margin lets the free-road term
    hold a steady driver's speed with a small push; the flow term lets a driver close up on a faster
    leader (the car-following law is capped by the free-road term). Floored at 1 m/s (Rf divides).
    """

    mode: DesiredSpeedMode = DesiredSpeedMode.OBSERVED
    window: float = 10.0  # s of the vehicle's own speed history
    quantile: float = 0.9
    flow_distance: float = 60.0  # m ahead
    flow_lanes: int = 0  # 0: own lane; 1: and the adjacent lanes
    margin: float = 0.5  # m/s

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", DesiredSpeedMode(self.mode))
        require(
            math.isfinite(self.window) and 0 <= self.window <= 120,
            "DesiredSpeedConfig",
            "window",
            f"in [0, 120] s, got {self.window}",
        )
        require(0 <= self.quantile <= 1, "DesiredSpeedConfig", "quantile", f"in [0, 1], got {self.quantile}")
        require(
            math.isfinite(self.flow_distance) and self.flow_distance >= 0,
            "DesiredSpeedConfig",
            "flow_distance",
            "≥ 0 m",
        )
        require(self.flow_lanes in (0, 1), "DesiredSpeedConfig", "flow_lanes", "0 or 1")
        require(
            math.isfinite(self.margin) and 0 <= self.margin <= 10,
            "DesiredSpeedConfig",
            "margin",
            f"in [0, 10] m/s, got {self.margin}",
        )


def observed_desired_speeds(
    x: np.ndarray,
    lane: np.ndarray,
    v: np.ndarray,
    config: DesiredSpeedConfig,
    recent: np.ndarray | None = None,
) -> np.ndarray:
    """``(m,)`` desired speeds (m/s) of ``"observed"`` mode (see :class:`DesiredSpeedConfig`).

    ``x`` (m), ``lane``, ``v`` (m/s): ``(m,)`` the vehicles of one scene; ``recent``: ``(m,)`` the
    ``quantile`` of each one's own speeds over the window (NaN or absent: none known).
    """
    x = np.asarray(x, dtype=float)
    lane = np.asarray(lane)
    v = np.asarray(v, dtype=float)
    out = v.copy()
    if recent is not None:
        rec = np.asarray(recent, dtype=float)
        out = np.where(np.isfinite(rec), np.maximum(out, rec), out)
    if x.size > 1 and config.flow_distance > 0:
        dx = x[None, :] - x[:, None]  # (i, j): how far j is ahead of i
        near_lane = np.abs(lane[None, :] - lane[:, None]) <= config.flow_lanes
        ahead = near_lane & (dx > 0) & (dx <= config.flow_distance)
        n = ahead.sum(axis=1)
        flow = np.where(n > 0, (ahead * v[None, :]).sum(axis=1) / np.maximum(n, 1), 0.0)
        out = np.maximum(out, flow)
    return np.maximum(out + config.margin, 1.0)


def state_rewards(
    x: np.ndarray,
    y: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    length: float,
    width: float,
    v_des: float,
    others_x: np.ndarray,
    others_y: np.ndarray,
    others_v: np.ndarray,
    others_length: np.ndarray,
    others_width: np.ndarray,
    road: Road,
    config: RewardConfig,
    lane_bounds: np.ndarray | None = None,
    leave_time: float = 0.0,
) -> dict[str, np.ndarray]:
    """Per-step reward terms of one vehicle against fixed others (NumPy reference of eq. 1).

    Parameters
    ----------
    x, y, v, a
        ``(C, T)`` candidate states: front bumper (m), lateral centre (m), speed (m/s), acceleration
        applied during the step into the state (m/s²).
    length, width, v_des
        The vehicle's body (m) and desired speed (m/s).
    others_x, others_y, others_v
        ``(M, T)`` the other vehicles' states at the same times.
    others_length, others_width
        ``(M,)`` their bodies, m.
    lane_bounds
        ``(n_lanes, 2)`` ``[start, end]`` of each lane for this vehicle (``Road.lane_bounds``);
        default: the road's own (through traffic).
    leave_time
        s, the time a lane change takes to move the body out of its lane (:func:`leave_times`), for
        the last-exit-point rule (``config.lane_end_lookahead``; 0: not applied).

    Returns
    -------
    dict
        ``Rc, Rs, Ro, Rf, Rm, Ra`` (each ``(C, T)``, the unweighted terms) and ``C`` (weighted sum).
    """
    x, y, v, a = (np.atleast_2d(np.asarray(arr, dtype=float)) for arr in (x, y, v, a))
    ox, oy, ov = (np.atleast_2d(np.asarray(arr, dtype=float))[None] for arr in (others_x, others_y, others_v))
    ol = np.asarray(others_length, dtype=float).reshape(1, -1, 1)
    ow = np.asarray(others_width, dtype=float).reshape(1, -1, 1)
    f = config.envelope_factor
    tg = config.envelope_time_gap
    xi, yi, vi = x[:, None, :], y[:, None, :], v[:, None, :]
    lat = np.abs(yi - oy)
    body_lat = lat < 0.5 * (width + ow)
    body_lon = (xi - length < ox) & (ox - ol < xi)
    collide = np.any(body_lat & body_lon, axis=1)
    env_lat = lat < 0.5 * f * (width + ow)
    grow_i = 0.5 * (f - 1.0) * length
    grow_j = 0.5 * (f - 1.0) * ol
    rear_i, front_i = xi - length - grow_i, xi + grow_i + tg * vi
    rear_j, front_j = ox - ol - grow_j, ox + grow_j + tg * ov
    envelope = np.any(env_lat & (rear_i < front_j) & (rear_j < front_i), axis=1)
    lo, hi = y - 0.5 * width, y + 0.5 * width
    off_road = (lo < 0.0) | (hi > road.n_lanes * road.lane_width)
    lane_lo = np.floor(lo / road.lane_width)
    lane_hi = np.floor(hi / road.lane_width)
    straddle = ~off_road & (lane_lo != lane_hi)
    bounds = road.lane_bounds() if lane_bounds is None else np.asarray(lane_bounds, dtype=float)
    rule = off_road.copy()
    n = road.n_lanes
    look = leave_time if config.lane_end_lookahead else 0.0
    for lane in range(n):
        in_lane = ~off_road & (lane_lo <= lane) & (np.minimum(lane_hi, n - 1) >= lane)
        rule |= in_lane & (x > bounds[lane, 1])  # still in an ending lane past its end
        if look > 0:  # entirely in it past its last exit point
            rule |= ~off_road & (lane_lo == lane) & (lane_hi == lane) & (x + v * look > bounds[lane, 1])
        if lane + 1 < n:  # on the marking between `lane` and `lane + 1` before both have joined
            on_marking = ~off_road & (lane_lo <= lane) & (lane_hi >= lane + 1)
            rule |= on_marking & (x < max(bounds[lane, 0], bounds[lane + 1, 0]))
    terms = {
        "Rc": -collide.astype(float),
        "Rs": -envelope.astype(float),
        "Ro": -rule.astype(float),
        "Rf": np.maximum(1.0 - np.abs(v - v_des) / v_des, -1.0),
        "Rm": -straddle.astype(float),
        "Ra": -((a / ACCEL_REF) ** 2),
    }
    terms["C"] = (
        config.collision * terms["Rc"]
        + config.safety * terms["Rs"]
        + config.road * terms["Ro"]
        + config.velocity * terms["Rf"]
        + config.lane_marking * terms["Rm"]
        + config.comfort * terms["Ra"]
    )
    return terms


def discount_weights(n_steps: int, discount: float) -> np.ndarray:
    """``(n_steps,)`` weights ``γ^{t−1}``, t = 1..n_steps."""
    return discount ** np.arange(n_steps, dtype=float)


def horizon_values(
    x: np.ndarray,
    y: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    owner: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    v_des: np.ndarray,
    others_x: np.ndarray,
    others_y: np.ndarray,
    others_v: np.ndarray,
    others_length: np.ndarray,
    others_width: np.ndarray,
    road: Road,
    config: RewardConfig,
    lane_bounds: np.ndarray | None = None,
    leave_time: float | np.ndarray = 0.0,
) -> np.ndarray:
    """Discounted horizon values (eq. 2) of ``C`` candidate rollouts against ``M`` fixed tracks.

    ``x, y, v, a``: ``(C, T+1)`` rollouts (column 0 is the common start and is not scored; ``a[:, k]``
    is applied from step ``k`` to ``k+1``). ``owner``: ``(C,)`` row of the others arrays that is the
    candidate's own vehicle (ignored as an obstacle; −1 for none). ``length, width, v_des``: ``(C,)``.
    ``others_*``: ``(M, T+1)`` and ``(M,)``. ``lane_bounds``: ``(n_lanes, 2)`` or ``(C, n_lanes, 2)``
    lane intervals (default: the road's own); ``leave_time`` (s, scalar or ``(C,)``): see
    :func:`state_rewards`. Returns ``(C,)``.
    """
    n_c = np.asarray(x).shape[0]
    if lane_bounds is None and road.has_features:
        lane_bounds = road.lane_bounds()
    b_lo, b_hi, has_bounds = _bounds_arrays(lane_bounds, n_c, road.n_lanes)
    out = np.empty(n_c)
    values_kernel(
        np.ascontiguousarray(x, dtype=float),
        np.ascontiguousarray(y, dtype=float),
        np.ascontiguousarray(v, dtype=float),
        np.ascontiguousarray(a, dtype=float),
        np.ascontiguousarray(owner, dtype=np.int64),
        np.ascontiguousarray(length, dtype=float),
        np.ascontiguousarray(width, dtype=float),
        np.ascontiguousarray(v_des, dtype=float),
        np.ascontiguousarray(np.asarray(others_x, dtype=float).T),
        np.ascontiguousarray(np.asarray(others_y, dtype=float).T),
        np.ascontiguousarray(np.asarray(others_v, dtype=float).T),
        np.ascontiguousarray(others_length, dtype=float),
        np.ascontiguousarray(others_width, dtype=float),
        *reward_parameters(road, config),
        np.zeros(n_c, dtype=np.int64),
        np.zeros(n_c, dtype=np.int64),
        np.empty(np.asarray(x).shape),
        out,
        b_lo,
        b_hi,
        has_bounds,
        np.broadcast_to(np.asarray(leave_time, dtype=float) * bool(config.lane_end_lookahead), (n_c,)).copy(),
    )
    return out


def reward_parameters(road: Road, config: RewardConfig) -> tuple:
    """The scalar arguments of the compiled kernel, in order."""
    return (
        int(road.n_lanes),
        float(road.lane_width),
        config.collision,
        config.safety,
        config.road,
        config.velocity,
        config.lane_marking,
        config.comfort,
        config.envelope_factor,
        config.envelope_time_gap,
        config.discount,
        bool(config.normalise),
    )


# The kernels use NumPy's floating-point error model (no zero checks in the loops; the same numbers).
@njit(cache=True, nogil=True, error_model="numpy")
def values_kernel(
    x,
    y,
    v,
    a,
    owner,
    length,
    width,
    v_des,
    oxT,
    oyT,
    ovT,
    o_len,
    o_wid,
    n_lanes,
    lane_width,
    w_coll,
    w_safe,
    w_road,
    w_vel,
    w_mark,
    w_comf,
    env_f,
    env_tg,
    gamma,
    normalise,
    start,
    parent,
    cum,
    out,
    b_lo,
    b_hi,
    has_bounds,
    leave_t,
):  # pragma: no cover - compiled
    """Compiled eq. 1–2 (same terms as :func:`state_rewards`). ``o*T`` are ``(T+1, M)`` (time-major).

    ``start, parent``: ``(C,)`` prefix sharing as in :func:`vehicle_models.maneuvers.rollout_kernel`:
    a candidate whose states up to step ``start[c]`` are those of ``parent[c]`` takes the parent's
    partial sum up to there (all zeros: every candidate scored from the start). ``cum``: ``(C, T+1)``
    scratch (the running discounted sums). ``b_lo, b_hi``: ``(C, n_lanes)`` each candidate's lane
    starts and ends (map features, checked only when ``has_bounds``); ``leave_t`` ``(C,)`` each
    one's lane-leaving time for the last-exit-point rule (0: not applied).
    """
    bounds = np.zeros((3, b_lo.shape[0], 0))
    if has_bounds:
        bounds = np.empty((3, b_lo.shape[0], b_lo.shape[1]))
        bounds[0] = b_lo
        bounds[1] = b_hi
        for c in range(b_lo.shape[0]):
            bounds[2, c, :] = leave_t[c]
    _values_body(x, y, v, a, owner, length, width, v_des, oxT, oyT, ovT, o_len, o_wid, n_lanes,
                 lane_width, w_coll, w_safe, w_road, w_vel, w_mark, w_comf, env_f, env_tg, gamma, normalise,
                 start, parent, cum, out, bounds)  # fmt: skip


@njit(cache=True, nogil=True, error_model="numpy")
def _values_body(x, y, v, a, owner, length, width, v_des, oxT, oyT, ovT, o_len, o_wid, n_lanes,
                 lane_width, w_coll, w_safe, w_road, w_vel, w_mark, w_comf, env_f, env_tg, gamma, normalise,
                 start, parent, cum, out, bounds):  # fmt: skip  # pragma: no cover - compiled
    """The body of :func:`values_kernel`; ``bounds`` ``(3, C, n_lanes)`` or ``(3, C, 0)``."""
    n_c, n_t = x.shape
    n_o = oxT.shape[1]
    road_w = n_lanes * lane_width
    inv_lw = 1.0 / lane_width
    grow_f = 0.5 * (env_f - 1.0)
    # cum[c, t]: discounted sum over steps 1..t
    powers = np.zeros(n_t)  # γ^(t−1) for t = 1..T
    wsum = 0.0
    g = 1.0
    for t in range(1, n_t):
        powers[t] = g
        wsum += g
        g *= gamma
    # swept extent of every other's envelope over the horizon, for a conservative pre-filter: a pair
    # whose swept extents never overlap cannot overlap at any one time (same result, fewer pairs)
    o_ylo = np.empty(n_o)
    o_yhi = np.empty(n_o)
    o_xlo = np.empty(n_o)
    o_xhi = np.empty(n_o)
    for j in range(n_o):
        gj = grow_f * o_len[j]
        o_ylo[j] = np.inf
        o_yhi[j] = -np.inf
        o_xlo[j] = np.inf
        o_xhi[j] = -np.inf
        for t in range(1, n_t):
            yj = oyT[t, j]
            xj = oxT[t, j]
            o_ylo[j] = min(o_ylo[j], yj)
            o_yhi[j] = max(o_yhi[j], yj)
            o_xlo[j] = min(o_xlo[j], xj - o_len[j] - gj)
            o_xhi[j] = max(o_xhi[j], xj + gj + env_tg * ovT[t, j])
    near = np.empty(n_o, dtype=np.int64)
    for phase in range(2):
        for c in range(n_c):
            s_c = start[c]
            if (phase == 0) != (s_c <= 0):
                continue
            if s_c >= n_t:
                s_c = n_t - 1
            n_near = _near_others(c, s_c, x, y, v, owner, length, width, o_wid, o_ylo, o_yhi, o_xlo,
                                  o_xhi, grow_f, env_f, env_tg, near)  # fmt: skip
            _score(c, s_c, parent[c], x, y, v, a, length, width, v_des, oxT, oyT, ovT, o_len,
                   o_wid, near, n_near, road_w, inv_lw, w_coll, w_safe, w_road, w_vel, w_mark,
                   w_comf, env_f, env_tg, powers, cum, bounds)  # fmt: skip
            out[c] = cum[c, n_t - 1] / wsum if normalise else cum[c, n_t - 1]


@njit(cache=True, nogil=True, error_model="numpy")
def _near_others(c, s_c, x, y, v, owner, length, width, o_wid, o_ylo, o_yhi, o_xlo, o_xhi, grow_f,
                 env_f, env_tg, near):  # fmt: skip  # pragma: no cover - compiled
    """Write into ``near`` the others whose swept envelope can meet candidate ``c``'s; return how many."""
    n_t = x.shape[1]
    li = length[c]
    gi = grow_f * li
    ylo = np.inf
    yhi = -np.inf
    xlo = np.inf
    xhi = -np.inf
    for t in range(s_c + 1, n_t):
        yi = y[c, t]
        xi = x[c, t]
        ylo = min(ylo, yi)
        yhi = max(yhi, yi)
        xlo = min(xlo, xi - li - gi)
        xhi = max(xhi, xi + gi + env_tg * v[c, t])
    n = 0
    for j in range(o_ylo.shape[0]):
        if j == owner[c]:
            continue
        reach = env_f * 0.5 * (width[c] + o_wid[j])
        if ylo - reach < o_yhi[j] and o_ylo[j] - reach < yhi and xlo < o_xhi[j] and o_xlo[j] < xhi:
            near[n] = j
            n += 1
    return n


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _score(c, s_c, p, x, y, v, a, length, width, v_des, oxT, oyT, ovT, o_len, o_wid, near, n_near,
           road_w, inv_lw, w_coll, w_safe, w_road, w_vel, w_mark, w_comf, env_f, env_tg,
           powers, cum, bounds):  # fmt: skip  # pragma: no cover - compiled
    """Fill ``cum[c, s_c+1:]`` (and take ``cum[c, :s_c+1]`` from the parent when ``s_c > 0``).

    ``bounds``: ``(3, C, n_lanes)`` lane starts, ends and the candidate's lane-leaving time, or
    ``(3, C, 0)``: no map features.
    (numba inlines at most 33 arguments: ``grow_f`` is recomputed here rather than passed.)"""
    n_t = x.shape[1]
    grow_f = 0.5 * (env_f - 1.0)
    if s_c > 0:
        for t in range(s_c + 1):
            cum[c, t] = cum[p, t]
        total = cum[c, s_c]
    else:
        cum[c, 0] = 0.0
        total = 0.0
    li = length[c]
    wi = width[c]
    vd = v_des[c]
    gi = grow_f * li
    for t in range(s_c + 1, n_t):
        xi = x[c, t]
        yi = y[c, t]
        vi = v[c, t]
        r = 0.0
        lo = yi - 0.5 * wi
        hi = yi + 0.5 * wi
        if lo < 0.0 or hi > road_w:
            r -= w_road
        else:
            l_lo = int(lo * inv_lw)  # on the road, so lo ≥ 0: int() is floor()
            l_hi = int(hi * inv_lw)
            if l_lo != l_hi:
                r -= w_mark
            n_b = bounds.shape[2]
            if n_b > 0:
                top = l_hi if l_hi < n_b else n_b - 1
                broken = False
                for ln in range(l_lo, top + 1):
                    if xi > bounds[1, c, ln]:
                        broken = True  # still in an ending lane past its end
                        break
                    if l_lo == l_hi and xi + vi * bounds[2, c, ln] > bounds[1, c, ln]:
                        broken = True  # entirely in it, past its last exit point
                        break
                if not broken:
                    for ln in range(l_lo, l_hi):  # markings the body straddles
                        if ln + 1 < n_b and (xi < bounds[0, c, ln] or xi < bounds[0, c, ln + 1]):
                            broken = True  # crossing toward a lane that has not joined yet
                            break
                if broken:
                    r -= w_road
        rf = 1.0 - abs(vi - vd) / vd
        if rf < -1.0:
            rf = -1.0
        r += w_vel * rf
        ai = a[c, t - 1]
        r -= w_comf * ai * ai
        rear_i = xi - li - gi
        front_i = xi + gi + env_tg * vi
        coll = False
        env = False
        for jj in range(n_near):
            j = near[jj]
            lat = abs(yi - oyT[t, j])
            half_w = 0.5 * (wi + o_wid[j])
            if lat >= env_f * half_w:
                continue
            xj = oxT[t, j]
            lj = o_len[j]
            gj = grow_f * lj
            if rear_i < xj + gj + env_tg * ovT[t, j] and xj - lj - gj < front_i:
                env = True
                if lat < half_w and xi - li < xj and xj - lj < xi:
                    coll = True
                    break
        if coll:
            r -= w_coll
        if env:
            r -= w_safe
        total += powers[t] * r
        cum[c, t] = total
