"""The traffic's compiled kernel: one synchronous step of every traffic vehicle (numba; plain Python
without it).

:func:`step_kernel` computes every vehicle's acceleration (IDM for ``idm`` drivers, the seed's
car-following law with the maneuver shift for level-k drivers, braking as IDM would in an emergency,
scripted brakes), the MOBIL lane-change decisions of the IDM drivers whose turn it is, and the
ballistic longitudinal / quintic lateral update. :func:`idm` is the IDM acceleration it uses, the
same formula as :func:`vehicle_models.drivers.idm_acceleration`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["idm", "step_kernel"]

from vehicle_models.compiled import njit
from vehicle_models.maneuvers import laws
from vehicle_models.maneuvers.laws import (
    car_following_accel_jit,
    lane_change_vy_jit,
    lane_change_y_jit,
    maneuver_accel_jit,
)


@njit(cache=True, nogil=True)
def idm(v, gap, v_lead, v0, T, a_max, b_comf, s0, delta, b_max):  # pragma: no cover - compiled
    """IDM, the same formula as vehicle_models.drivers.idm_acceleration (m/s²)."""
    if v < 0.0:
        v = 0.0
    if v0 < 0.1:
        v0 = 0.1  # a desired speed of 0 (a stop event) must not divide by zero
    dyn = v * T + v * (v - v_lead) / (2.0 * math.sqrt(a_max * b_comf))
    s_star = s0 + (dyn if dyn > 0.0 else 0.0)
    if math.isinf(gap):
        inter = 0.0
    else:
        s = gap if gap > 0.1 else 0.1  # contact: the interaction term dominates, no division by zero
        inter = (s_star / s) ** 2
    out = a_max * (1.0 - (v / v0) ** delta - inter)
    return out if out > -b_max else -b_max


@njit(cache=True, nogil=True)
def _leader(i_self, qx, lane, bx, bv, blen, occ):  # pragma: no cover - compiled
    """(gap m, leader speed m/s, body index) of the nearest body ahead of ``qx`` occupying ``lane``."""
    best = np.inf
    v_lead = 0.0
    jb = -1
    for j in range(bx.shape[0]):
        if j == i_self or not occ[j, lane] or bx[j] <= qx:
            continue
        g = bx[j] - blen[j] - qx
        if g < best:
            best = g
            v_lead = bv[j]
            jb = j
    return best, v_lead, jb


@njit(cache=True, nogil=True)
def _follower(i_self, qx, lane, bx, occ):  # pragma: no cover - compiled
    """Body index of the nearest body at or behind ``qx`` occupying ``lane`` (−1 if none)."""
    best = -np.inf
    jb = -1
    for j in range(bx.shape[0]):
        if j == i_self or not occ[j, lane] or bx[j] > qx:
            continue
        if bx[j] > best:
            best = bx[j]
            jb = j
    return jb


@njit(cache=True, nogil=True, depends=(laws,))
def step_kernel(
    x, y, v, a, vy, length, width, kind, v0, T, amax, bcomf, s0, polite, mobil_on, lc_dur,
    lc_active, lc_t0, lc_y0, lc_y1, lc_T, lc_target, last_lc, brake_until, brake_decel, maneuver, next_mobil,
    t, dt, has_ego, ex, ey, ev, elen, ewid, eset, e_T, e_a, e_b,
    n_lanes, lane_w, occ_min, merge_lane, merge_end, merge_zone, merge_urgency,
    b_safe, mob_threshold, right_bias, min_interval, mobil_period, delta, b_max,
    c1, c2, c_d, c_p, k_v, cf_range, cf_amax, cf_bmax, acc_shift, dec_shift,
):  # pragma: no cover - compiled  # fmt: skip
    """One synchronous step of every traffic vehicle, in place: IDM/level-k accelerations, MOBIL lane
    changes of the IDM drivers whose turn it is, then the ballistic longitudinal and quintic lateral
    update (see :meth:`scenarios.traffic.Traffic.step` for the arguments' meaning)."""
    n = x.shape[0]
    nb = n + 1 if has_ego else n
    ego_j = n if has_ego else -2
    bx = np.empty(nb)
    by = np.empty(nb)
    bv = np.empty(nb)
    blen = np.empty(nb)
    bw = np.empty(nb)
    for i in range(n):
        bx[i] = x[i]
        by[i] = y[i]
        bv[i] = v[i]
        blen[i] = length[i]
        bw[i] = width[i]
    if has_ego:
        bx[n] = ex
        by[n] = ey
        bv[n] = ev
        blen[n] = elen
        bw[n] = ewid
    occ = np.zeros((nb, n_lanes), dtype=np.bool_)
    for j in range(nb):
        for lane in range(n_lanes):
            lo = lane * lane_w
            hi = lo + lane_w
            top = by[j] + 0.5 * bw[j]
            bot = by[j] - 0.5 * bw[j]
            ov = (top if top < hi else hi) - (bot if bot > lo else lo)
            occ[j, lane] = ov > occ_min
    lanes = np.empty(n, dtype=np.int64)
    for i in range(n):
        li = int(math.floor(y[i] / lane_w))
        lanes[i] = 0 if li < 0 else (n_lanes - 1 if li > n_lanes - 1 else li)
    acc = np.empty(n)
    idm_acc = np.empty(n)
    for i in range(n):
        g, vl, _ = _leader(i, x[i], lanes[i], bx, bv, blen, occ)
        ai = idm(v[i], g, vl, v0[i], T[i], amax[i], bcomf[i], s0[i], delta, b_max)
        ref = lanes[i]
        if lc_active[i]:
            ref = lc_target[i]
            g2, vl2, _ = _leader(i, x[i], ref, bx, bv, blen, occ)
            a2 = idm(v[i], g2, vl2, v0[i], T[i], amax[i], bcomf[i], s0[i], delta, b_max)
            if a2 < ai:
                ai = a2
        if merge_lane >= 0 and lanes[i] == merge_lane and x[i] < merge_end:
            a3 = idm(v[i], merge_end - x[i], 0.0, v0[i], T[i], amax[i], bcomf[i], s0[i], delta, b_max)
            if a3 < ai:
                ai = a3  # an ending lane: stop at its end rather than drive off it
        idm_acc[i] = ai
        if kind[i] >= 0:
            # level-k driver: the maneuver models of vehicle_models.maneuvers
            g, vl, _ = _leader(i, x[i], ref, bx, bv, blen, occ)
            am = k_v * (v0[i] - v[i])
            if g < cf_range:
                a_cf = car_following_accel_jit(g, v[i], vl, c1, c2, c_d, c_p)
                if a_cf < am:
                    am = a_cf
            am = maneuver_accel_jit(am, maneuver[i], acc_shift, dec_shift, cf_amax, cf_bmax)
            if ai < -bcomf[i] and ai < am:
                am = ai  # every human avoids rear-ending: brake as IDM would in an emergency
            acc[i] = am
        else:
            acc[i] = ai
        if t < brake_until[i] and -brake_decel[i] < acc[i]:
            acc[i] = -brake_decel[i]

    # MOBIL lane-change decisions of IDM drivers whose turn it is
    for i in range(n):
        if kind[i] != -1 or t < next_mobil[i]:
            continue
        next_mobil[i] += mobil_period
        if not mobil_on[i] or lc_active[i] or t - last_lc[i] < min_interval:
            continue
        best_inc = -np.inf
        best_dir = 0
        for d in (1, -1):
            target = lanes[i] + d
            if target < 0 or target >= n_lanes or target == merge_lane:
                continue
            # physical room: no body in the target lane overlaps ours longitudinally
            blocked = False
            for j in range(nb):
                if j != i and occ[j, target] and bx[j] - blen[j] < x[i] and bx[j] > x[i] - length[i]:
                    blocked = True
                    break
            if blocked:
                continue
            g_nl, v_nl, _ = _leader(i, x[i], target, bx, bv, blen, occ)
            a_c = idm_acc[i]
            a_c_new = idm(v[i], g_nl, v_nl, v0[i], T[i], amax[i], bcomf[i], s0[i], delta, b_max)
            nf = _follower(i, x[i], target, bx, occ)
            a_n = 0.0
            a_n_new = 0.0
            if nf >= 0:
                g_old = x[i] + g_nl - bx[nf] if not math.isinf(g_nl) else np.inf
                g_new = x[i] - length[i] - bx[nf]
                if nf == ego_j:
                    a_n = idm(bv[nf], g_old, v_nl, eset, e_T, e_a, e_b, 2.0, delta, b_max)
                    a_n_new = idm(bv[nf], g_new, v[i], eset, e_T, e_a, e_b, 2.0, delta, b_max)
                else:
                    a_n = idm(bv[nf], g_old, v_nl, v0[nf], T[nf], amax[nf], bcomf[nf], s0[nf], delta, b_max)
                    a_n_new = idm(
                        bv[nf], g_new, v[i], v0[nf], T[nf], amax[nf], bcomf[nf], s0[nf], delta, b_max
                    )
            of = _follower(i, x[i], lanes[i], bx, occ)
            a_o = 0.0
            a_o_new = 0.0
            if of >= 0:
                g_l, v_l, _ = _leader(i, x[i], lanes[i], bx, bv, blen, occ)
                g_old = x[i] - length[i] - bx[of]
                g_new = g_l + x[i] - bx[of] if not math.isinf(g_l) else np.inf
                if of == ego_j:
                    a_o = idm(bv[of], g_old, v[i], eset, e_T, e_a, e_b, 2.0, delta, b_max)
                    a_o_new = idm(bv[of], g_new, v_l, eset, e_T, e_a, e_b, 2.0, delta, b_max)
                else:
                    a_o = idm(bv[of], g_old, v[i], v0[of], T[of], amax[of], bcomf[of], s0[of], delta, b_max)
                    a_o_new = idm(
                        bv[of], g_new, v_l, v0[of], T[of], amax[of], bcomf[of], s0[of], delta, b_max
                    )
            # MOBIL (vehicle_models.drivers.mobil_incentive), with the keep-right bias
            inc = (a_c_new - a_c) + polite[i] * ((a_n_new - a_n) + (a_o_new - a_o))
            inc += right_bias if d < 0 else -right_bias
            if merge_lane >= 0 and lanes[i] == merge_lane and x[i] < merge_end:
                # mandatory change: urgency grows linearly over the zone before the lane ends
                close = (merge_end - x[i]) / merge_zone
                close = 0.0 if close < 0.0 else (1.0 if close > 1.0 else close)
                inc += merge_urgency * (1.0 - close)
            if a_n_new >= -b_safe and inc > mob_threshold and inc > best_inc:
                best_inc = inc
                best_dir = d
        if best_dir != 0:
            target = lanes[i] + best_dir
            lc_active[i] = True
            lc_t0[i] = t
            lc_y0[i] = y[i]
            lc_y1[i] = (target + 0.5) * lane_w
            lc_T[i] = lc_dur[i]
            lc_target[i] = target

    # ballistic longitudinal update (vehicles do not reverse); quintic lateral profile
    for i in range(n):
        if kind[i] == -2:
            continue  # recorded vehicles are moved by the caller
        v_new = v[i] + acc[i] * dt
        if v_new < 0.0:
            v_new = 0.0
        a[i] = (v_new - v[i]) / dt
        x[i] += 0.5 * (v[i] + v_new) * dt
        v[i] = v_new
        if lc_active[i]:
            tau = (t + dt - lc_t0[i]) / lc_T[i]
            if tau >= 1.0:
                tau = 1.0
            y[i] = lane_change_y_jit(lc_y0[i], lc_y1[i], tau)
            vy[i] = lane_change_vy_jit(lc_y0[i], lc_y1[i], tau, 1.0 / lc_T[i])
            if tau >= 1.0:
                lc_active[i] = False
                vy[i] = 0.0
                y[i] = lc_y1[i]
                last_lc[i] = t + dt
