"""The compiled level-k game (Algorithm 1 bottom-up, see :mod:`prediction.levelk`): :func:`game_kernel`
and its parameter arrays, packed in one place (:func:`game_params`, index constants ``I_*``/``F_*``).
"""

from __future__ import annotations

import math

import numpy as np

from prediction.levelk.config import Aggregation, Labelling, LevelKConfig
from prediction.levelk.reward import values_kernel
from vehicle_models.compiled import dependency_tag, njit
from vehicle_models.maneuvers import rollout_kernel

__all__ = ["REUSE_FIXED_POINT", "game_kernel", "game_params"]

# The compiled game's parameters: two arrays (integers, reals) whose entries are named here once;
# :func:`game_params` packs them and :func:`game_kernel` unpacks them by these indices.
INT_PARAMS = (
    "n_levels",
    "steps_per_dec",
    "n_steps",
    "label_steps",
    "n_lanes",
    "by_maneuver",
    "normalise",
    "by_outcome",
    "chain",
    "reuse",
)
FLOAT_PARAMS = (
    "dt",
    "c1",
    "c2",
    "c_d",
    "c_p",
    "k_v",
    "interaction_range",
    "max_accel",
    "max_decel",
    "accel_shift",
    "decel_shift",
    "lane_change_duration",
    "lane_width",
    "w_collision",
    "w_safety",
    "w_road",
    "w_velocity",
    "w_lane_marking",
    "w_comfort",
    "envelope_factor",
    "envelope_time_gap",
    "discount",
    "temperature",
    "label_speed_change",
    "accel_weight0",
    "accel_decay",
)
(I_LEVELS, I_STEPS_PER_DEC, I_STEPS, I_LABEL_STEPS, I_LANES, I_BY_MANEUVER, I_NORMALISE, I_BY_OUTCOME,
 I_CHAIN, I_REUSE) = range(len(INT_PARAMS))  # fmt: skip
(F_DT, F_C1, F_C2, F_C_D, F_C_P, F_K_V, F_RANGE, F_MAX_ACCEL, F_MAX_DECEL, F_ACCEL_SHIFT, F_DECEL_SHIFT,
 F_T_LC, F_LANE_WIDTH, F_W_COLL, F_W_SAFE, F_W_ROAD, F_W_VEL, F_W_MARK, F_W_COMF, F_ENV_F, F_ENV_TG, F_GAMMA,
 F_TEMPERATURE, F_SPEED_CHANGE, F_A_W0, F_A_DECAY) = range(len(FLOAT_PARAMS))  # fmt: skip

# a level whose tracks are those of the level below is copied, not recomputed (the same numbers:
# tests/prediction/test_levelk.py switches this off to compare)
REUSE_FIXED_POINT = True


def game_params(
    cfg: LevelKConfig, road, n_levels: int, steps_per_dec: int, n_steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(iparams, fparams)``: the integer and real parameters of :func:`game_kernel` (named in
    :data:`INT_PARAMS` / :data:`FLOAT_PARAMS`, in that order)."""
    cf, mp, rw = cfg.car_following, cfg.maneuver, cfg.reward
    a_w0, a_decay = mp.accel_blend(cfg.dt)
    ints = {
        "n_levels": n_levels,
        "steps_per_dec": steps_per_dec,
        "n_steps": n_steps,
        "label_steps": int(round(cfg.label_horizon / cfg.dt)),
        "n_lanes": road.n_lanes,
        "by_maneuver": int(cfg.aggregation is Aggregation.MANEUVER),
        "normalise": int(cfg.reward.normalise),
        "by_outcome": int(cfg.labelling is Labelling.OUTCOME),
        "chain": int(cfg.maneuver.chain_lane_changes),
        "reuse": int(REUSE_FIXED_POINT),
    }
    floats = {
        "dt": cfg.dt,
        "c1": cf.c1,
        "c2": cf.c2,
        "c_d": cf.c_d,
        "c_p": cf.c_p,
        "k_v": cf.k_v,
        "interaction_range": cf.interaction_range,
        "max_accel": cf.max_accel,
        "max_decel": cf.max_decel,
        "accel_shift": mp.accel_shift,
        "decel_shift": mp.decel_shift,
        "lane_change_duration": mp.lane_change_duration,
        "lane_width": road.lane_width,
        "w_collision": rw.collision,
        "w_safety": rw.safety,
        "w_road": rw.road,
        "w_velocity": rw.velocity,
        "w_lane_marking": rw.lane_marking,
        "w_comfort": rw.comfort,
        "envelope_factor": rw.envelope_factor,
        "envelope_time_gap": rw.envelope_time_gap,
        "discount": rw.discount,
        "temperature": cfg.temperature,
        "label_speed_change": cfg.label_speed_change,
        "accel_weight0": a_w0,
        "accel_decay": a_decay,
    }
    return (
        np.array([ints[k] for k in INT_PARAMS], dtype=np.int64),
        np.array([floats[k] for k in FLOAT_PARAMS], dtype=float),
    )


@njit(cache=True, nogil=True, inline="always")
def _same_float(a, b):  # pragma: no cover - compiled
    """``a`` and ``b`` are the same number, zeros' signs included (NaN is never the same)."""
    return a == b and (a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b))


def _game_kernel_py(
    veh,
    owner,
    first,
    dec,
    intent,
    start,
    parent,
    iparams,
    fparams,
    keep,
    KL,
    traj,
    LN,
    scratch,
    values,
    labels,
    probs,
    man_probs,
    best,
    b_lo,
    b_hi,
    has_bounds,
    leave_t,
):  # pragma: no cover - compiled
    """Algorithm 1 bottom-up for all vehicles and levels (see the module docstring)."""
    vx = veh[0]
    vy = veh[1]
    vv = veh[2]
    vdes = veh[3]
    vlen = veh[4]
    vwid = veh[5]
    lc_tau0 = veh[6]
    lc_from = veh[7]
    lc_to = veh[8]
    a_meas = veh[9]
    n_levels = iparams[I_LEVELS]
    steps_per_dec = iparams[I_STEPS_PER_DEC]
    n_steps = iparams[I_STEPS]
    label_steps = iparams[I_LABEL_STEPS]
    n_lanes = iparams[I_LANES]
    by_maneuver = iparams[I_BY_MANEUVER] != 0
    normalise = iparams[I_NORMALISE] != 0
    by_outcome = iparams[I_BY_OUTCOME] != 0
    chain = iparams[I_CHAIN] != 0
    reuse = iparams[I_REUSE] != 0
    dt = fparams[F_DT]
    c1 = fparams[F_C1]
    c2 = fparams[F_C2]
    c_d = fparams[F_C_D]
    c_p = fparams[F_C_P]
    k_v = fparams[F_K_V]
    rng = fparams[F_RANGE]
    a_max = fparams[F_MAX_ACCEL]
    b_max = fparams[F_MAX_DECEL]
    acc_shift = fparams[F_ACCEL_SHIFT]
    dec_shift = fparams[F_DECEL_SHIFT]
    t_lc = fparams[F_T_LC]
    lane_width = fparams[F_LANE_WIDTH]
    w_coll = fparams[F_W_COLL]
    w_safe = fparams[F_W_SAFE]
    w_road = fparams[F_W_ROAD]
    w_vel = fparams[F_W_VEL]
    w_mark = fparams[F_W_MARK]
    w_comf = fparams[F_W_COMF]
    env_f = fparams[F_ENV_F]
    env_tg = fparams[F_ENV_TG]
    gamma = fparams[F_GAMMA]
    temperature = fparams[F_TEMPERATURE]
    speed_change = fparams[F_SPEED_CHANGE]
    a_w0 = fparams[F_A_W0]
    a_decay = fparams[F_A_DECAY]
    KX = keep[0]
    KY = keep[1]
    KV = keep[2]
    KVY = keep[3]
    KA = keep[4]
    X = traj[0]
    Y = traj[1]
    V = traj[2]
    VYs = scratch[0]  # lateral speed and acceleration of the level being computed
    As = scratch[1]
    cum = scratch[2]
    m = vx.shape[0]
    n_c = owner.shape[0]
    nt = n_steps + 1
    # 1. "no action" joint rollout of every vehicle
    keep_dec = np.zeros((m, 1), dtype=np.int64)
    no_x = np.zeros((0, nt))
    no_lane = np.zeros((0, nt), dtype=np.int64)
    no_len = np.zeros(0)
    rollout_kernel(
        vx, vy, vv, vdes, vlen, keep_dec, steps_per_dec, no_x, no_lane, no_x, no_len,
        np.zeros((m, 0), dtype=np.bool_), True, c1, c2, c_d, c_p, k_v, rng, a_max, b_max,
        acc_shift, dec_shift, t_lc, lane_width, dt, n_steps, KX, KY, KV, KVY, KA, KL,
        lc_tau0, lc_from, lc_to, np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64),
        a_meas, a_w0, a_decay, chain,
    )  # fmt: skip
    # candidates' initial states
    cx = np.empty(n_c)
    cy = np.empty(n_c)
    cv = np.empty(n_c)
    cdes = np.empty(n_c)
    clen = np.empty(n_c)
    cwid = np.empty(n_c)
    ctau = np.empty(n_c)
    cfrom = np.empty(n_c)
    cto = np.empty(n_c)
    ca0 = np.empty(n_c)
    excl = np.zeros((n_c, m), dtype=np.bool_)
    for c in range(n_c):
        i = owner[c]
        cx[c] = vx[i]
        cy[c] = vy[i]
        cv[c] = vv[i]
        cdes[c] = vdes[i]
        clen[c] = vlen[i]
        cwid[c] = vwid[i]
        ctau[c] = lc_tau0[i]
        cfrom[c] = lc_from[i]
        cto[c] = lc_to[i]
        ca0[c] = a_meas[i]
        excl[c, i] = True
    ox = np.empty((m, nt))
    oy = np.empty((m, nt))
    ov = np.empty((m, nt))
    olane = np.empty((m, nt), dtype=np.int64)
    exps = np.empty(n_c)
    lab_val = np.empty(5)
    lab_sum = np.empty(5)
    lab_w = np.empty(5)
    for lev in range(n_levels):
        # the others' tracks: "no action" for level 0, their level-(k−1) best responses above
        if lev == 0:
            ox[:, :] = KX
            oy[:, :] = KY
            ov[:, :] = KV
            olane[:, :] = KL
        else:
            same = True
            for i in range(m):
                b = best[lev - 1, i]
                for s in range(nt):
                    if same and not (
                        _same_float(X[lev - 1, b, s], ox[i, s])
                        and _same_float(Y[lev - 1, b, s], oy[i, s])
                        and _same_float(V[lev - 1, b, s], ov[i, s])
                        and LN[lev - 1, b, s] == olane[i, s]
                    ):
                        same = False
                    ox[i, s] = X[lev - 1, b, s]
                    oy[i, s] = Y[lev - 1, b, s]
                    ov[i, s] = V[lev - 1, b, s]
                    olane[i, s] = LN[lev - 1, b, s]
            if same and reuse:
                # every track is bit for bit the one level k−1 played against (the best responses
                # reproduce the tracks: a fixed point, common above level 1): its rollouts, values,
                # labels and responses are those of level k−1, since nothing else depends on the level
                X[lev] = X[lev - 1]
                Y[lev] = Y[lev - 1]
                V[lev] = V[lev - 1]
                LN[lev] = LN[lev - 1]
                values[lev] = values[lev - 1]
                labels[lev] = labels[lev - 1]
                probs[lev] = probs[lev - 1]
                man_probs[lev] = man_probs[lev - 1]
                best[lev] = best[lev - 1]
                continue
        Xl = X[lev]
        Yl = Y[lev]
        Vl = V[lev]
        Al = As
        Ll = LN[lev]
        rollout_kernel(
            cx, cy, cv, cdes, clen, dec, steps_per_dec, ox, olane, ov, vlen, excl, False,
            c1, c2, c_d, c_p, k_v, rng, a_max, b_max, acc_shift, dec_shift, t_lc, lane_width, dt,
            n_steps, Xl, Yl, Vl, VYs, Al, Ll, ctau, cfrom, cto, start, parent, ca0, a_w0, a_decay, chain,
        )  # fmt: skip
        vals = values[lev]
        values_kernel(
            Xl, Yl, Vl, Al, owner, clen, cwid, cdes,
            np.ascontiguousarray(ox.T), np.ascontiguousarray(oy.T), np.ascontiguousarray(ov.T),
            vlen, vwid, n_lanes, lane_width, w_coll, w_safe, w_road, w_vel, w_mark, w_comf,
            env_f, env_tg, gamma, normalise, start, parent, cum, vals, b_lo, b_hi, has_bounds, leave_t,
        )  # fmt: skip
        # labels: a lane crossing within the label horizon, else the speed change over it (outcome)
        # or the policy's intent
        for c in range(n_c):
            lab = -1
            l0 = Ll[c, 0]
            for s in range(1, label_steps + 1):
                if Ll[c, s] != l0:
                    lab = 3 if Ll[c, s] > l0 else 4
                    break
            if lab < 0:
                if by_outcome:
                    dv = Vl[c, label_steps] - Vl[c, 0]
                    lab = 1 if dv >= speed_change else (2 if dv <= -speed_change else 0)
                else:
                    lab = intent[c]
            labels[lev, c] = lab
        # best responses and quantal responses, vehicle by vehicle
        for i in range(m):
            s0 = first[i]
            s1 = first[i + 1]
            b = s0
            for c in range(s0 + 1, s1):
                if vals[c] > vals[b]:
                    b = c
            best[lev, i] = b
            for j in range(5):
                man_probs[lev, i, j] = 0.0
            if by_maneuver:
                for j in range(5):
                    lab_val[j] = -np.inf
                    lab_sum[j] = 0.0
                for c in range(s0, s1):
                    j = labels[lev, c]
                    if vals[c] > lab_val[j]:
                        lab_val[j] = vals[c]
                top = vals[b]
                total = 0.0
                for j in range(5):
                    if lab_val[j] > -np.inf:
                        lab_w[j] = np.exp((lab_val[j] - top) / temperature)
                    else:
                        lab_w[j] = 0.0
                    total += lab_w[j]
                for j in range(5):
                    man_probs[lev, i, j] = lab_w[j] / total
                for c in range(s0, s1):
                    j = labels[lev, c]
                    exps[c] = np.exp((vals[c] - lab_val[j]) / temperature)
                    lab_sum[j] += exps[c]
                for c in range(s0, s1):
                    j = labels[lev, c]
                    probs[lev, c] = man_probs[lev, i, j] * exps[c] / lab_sum[j]
            else:
                top = vals[b]
                total = 0.0
                for c in range(s0, s1):
                    exps[c] = np.exp((vals[c] - top) / temperature)
                    total += exps[c]
                for c in range(s0, s1):
                    probs[lev, c] = exps[c] / total
                    man_probs[lev, i, labels[lev, c]] += probs[lev, c]


# named after the code it calls in other modules, so that a stale cache entry is never served
_game_kernel_py.__qualname__ = _game_kernel_py.__name__ = (
    f"_game_kernel_{dependency_tag(rollout_kernel, values_kernel)}"
)
game_kernel = njit(cache=True, nogil=True, error_model="numpy")(_game_kernel_py)
