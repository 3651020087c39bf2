"""The vectorised rollout of the maneuver models: many candidate policies simulated in one call.

Policies are decision sequences: row ``c`` of ``decisions`` gives one maneuver per decision interval.
A lane-change decision starts a lane change at the beginning of its interval unless one is already
in progress (then it is ignored, or with ``ManeuverParams.chain_lane_changes`` extended by a lane);
accelerate/decelerate apply while their interval lasts. The longitudinal law is the car-following
law of :mod:`vehicle_models.maneuvers.laws` with the free-road term, shifted by ``± accel_shift`` /
``decel_shift`` and clipped to the comfort limits ``[−max_decel, max_accel]``; the lateral motion is
the quintic lane-change profile.

:func:`rollout` simulates many candidates × ``n_steps`` steps of ``dt`` in one call, vectorised over
candidates; the vehicles they react to are either fixed tracks (the others' predicted trajectories) or
the candidates themselves (``joint=True``: every vehicle reacts to the others as they move).
:func:`rollout_kernel` is its compiled inner loop, public for compiled callers: numba code (the
level-k game) calls it inside its own compiled loop with preallocated arrays, avoiding Python
overhead per call; outputs are written in place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

import vehicle_models.maneuvers.lane_change as lane_change_module
import vehicle_models.maneuvers.laws as laws_module
from vehicle_models.compiled import jit
from vehicle_models.maneuvers.lane_change import LaneChangeState, chain_lane_change
from vehicle_models.maneuvers.laws import (
    car_following_accel_jit,
    lane_change_vy_jit,
    lane_change_y_jit,
    maneuver_accel_jit,
)
from vehicle_models.maneuvers.params import CarFollowingParams, KernelModelArgs, ManeuverParams
from vehicle_models.scene import Road

__all__ = ["OtherTracks", "RolloutResult", "rollout", "rollout_kernel"]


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
    rollout_kernel(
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
        *KernelModelArgs.of(cf, mp, road.lane_width),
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


@jit
def track_leader(o_x, o_lane, o_v, o_len, excl, c, k, lane, xc, vc):  # pragma: no cover - compiled
    """The nearest fixed track ahead of candidate ``c`` in ``lane`` at step ``k`` (front bumper ``xc``):
    ``(gap m, its speed m/s)``, ``(inf, vc)`` when none; tracks ``excl[c]`` marks are skipped."""
    gap = np.inf
    v_lead = vc
    for m in range(o_x.shape[0]):
        if excl[c, m] or o_lane[m, k] != lane:
            continue
        ox = o_x[m, k]
        if ox > xc:
            g = ox - o_len[m] - xc
            if g < gap:
                gap = g
                v_lead = o_v[m, k]
    return gap, v_lead


@jit(depends=(laws_module, lane_change_module))
def rollout_kernel(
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

    ``c1 … width``: the model parameters, :class:`~vehicle_models.maneuvers.params.KernelModelArgs`
    (callers build them with ``*KernelModelArgs.of(cf, mp, lane_width)``).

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
            vys[c, 0] = lane_change_vy_jit(lc_from[c], lc_to[c], tau0, 1.0 / t_lc)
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
                            lc_t0[c], lc_y1[c], lc_T[c] = chain_lane_change(
                                t, lc_t0[c], lc_y0[c], lc_y1[c], lc_T[c], d * width, t_lc
                            )
                            ref_lane[c] += d
                    if not changing[c]:
                        ref_lane[c] = cur_lane
                    rl = ref_lane[c]
                    # nearest leader in the reference lane: fixed tracks, then (joint) other candidates
                    gap, v_lead = track_leader(o_x, o_lane, o_v, o_len, excl, c, k, rl, xc, vc)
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
                        a_cf = car_following_accel_jit(gap, vc, v_lead, c1, c2, c_d, c_p)
                        if a_cf < a:
                            a = a_cf
                    if a_w0 > 0.0:
                        a = wk[k] * a_init[c] + (1.0 - wk[k]) * a
                    a = maneuver_accel_jit(a, code, acc_shift, dec_shift, a_max, b_max)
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
                        y_new = lane_change_y_jit(lc_y0[c], lc_y1[c], tau)
                        vy_new = lane_change_vy_jit(lc_y0[c], lc_y1[c], tau, inv_T)
                    vys[c, k + 1] = vy_new
                    ys[c, k + 1] = y_new
                    # y changes only during a lane change: skip the division otherwise (same result)
                    lanes[c, k + 1] = int(np.floor(y_new / width)) if y_new != yc else cur_lane
    for c in range(n_c):
        acc[c, n_steps] = acc[c, n_steps - 1]


@jit(depends=(laws_module, lane_change_module))
def _independent(
    order, n_first, start, parent, dec, dec_of_step, starts, o_x, o_lane, o_v, o_len, excl, v_des,
    c1, c2, c_d, c_p, k_v, rng, a_max, b_max, acc_shift, dec_shift, width, dt, inv_dt, inv_t_lc,
    n_steps, xs, ys, vs, vys, acc, lanes, changing, lc_t0, lc_y0, lc_y1, ref_lane,
    a_init, wk, blend, chain, lc_T, t_lc,
):  # fmt: skip  # pragma: no cover - compiled
    """The non-joint rollout: candidate by candidate, the state carried in local variables.

    The arithmetic is that of the joint loop in :func:`rollout_kernel` term by term (the tests check
    the two paths agree); candidates that share a prefix copy it from their parent (simulated first).
    """
    n_c = xs.shape[0]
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
                    t0, y1, T = chain_lane_change(t, t0, y0, y1, T, d * width, t_lc)
                    inv_T = 1.0 / T
                    rl += d
            if not ch:
                rl = cur_lane
            gap, v_lead = track_leader(o_x, o_lane, o_v, o_len, excl, c, k, rl, xc, vc)
            a = k_v * (vd - vc)
            if gap < rng:
                a_cf = car_following_accel_jit(gap, vc, v_lead, c1, c2, c_d, c_p)
                if a_cf < a:
                    a = a_cf
            if blend:
                a = wk[k] * ai0 + (1.0 - wk[k]) * a
            a = maneuver_accel_jit(a, code, acc_shift, dec_shift, a_max, b_max)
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
                y_new = lane_change_y_jit(y0, y1, tau)
                vy_new = lane_change_vy_jit(y0, y1, tau, inv_T)
            if y_new != yc:
                cur_lane = int(np.floor(y_new / width))
            yc = y_new
            xs[c, k + 1] = xc
            vs[c, k + 1] = vc
            ys[c, k + 1] = yc
            vys[c, k + 1] = vy_new
            lanes[c, k + 1] = cur_lane
