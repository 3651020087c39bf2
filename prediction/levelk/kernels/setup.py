"""The compiled set-up of a game: the vehicles' states and every candidate policy of each vehicle
from a scene's arrays (:func:`setup_kernel`)."""

from __future__ import annotations

import numpy as np

from vehicle_models.compiled import dependency_tag, njit
from vehicle_models.maneuvers import lane_change_kernel

__all__ = ["setup_kernel"]


def _setup_kernel_py(
    x, y, v, v_des, length, width, a, vy, lane_width, n_lanes, lc_offset, lc_speed, max_decel, max_accel,
    prune, cap, reach_left, reach_right, first_decision, decisions, intent, ego_row, steps_per_dec,
):  # pragma: no cover - compiled  # fmt: skip
    """The game's inputs from the scene's arrays, element by element with the arithmetic of the
    NumPy form it replaced (tests/prediction/test_levelk.py checks it against that form).

    Returns ``veh`` (10, m): x, y, v, desired speed, length, width, the lane change in progress
    (τ0, y_from, y_to: :func:`~vehicle_models.maneuvers.infer_lane_change`) and the measured
    acceleration clipped to the comfort range the rollouts use (noisy data has spikes); and per
    candidate — every vehicle's policies, less lane changes into lanes the road does not have
    (``prune``; repeated decisions reach ``cap`` lanes) and all but "no action" for a non-playing ego
    (``ego_row``) — ``owner``, ``policy``, ``first`` (m+1: vehicle row i owns first[i]:first[i+1]),
    ``start`` (prefix sharing: a policy that starts its maneuver at decision d is "no action", the
    vehicle's first candidate, until then, so its rollout and reward are copied up to that step),
    its decisions, intent, and ``parent`` (the vehicle's first candidate).
    """
    m = x.shape[0]
    n_pol = decisions.shape[0]
    veh = np.empty((10, m))
    vy_eff = np.empty(m)
    for i in range(m):
        veh[0, i] = x[i]
        veh[1, i] = y[i]
        veh[2, i] = v[i]
        veh[3, i] = v_des[i]
        veh[4, i] = length[i]
        veh[5, i] = width[i]
        veh[9, i] = min(max(a[i], -max_decel), max_accel)
        vyi = vy[i]
        if lc_offset > 0:
            # a lane change in progress must also have moved the vehicle off its lane centre toward
            # the marking it crosses (lateral noise of recorded positions alone does not)
            off = y[i] - (np.floor(y[i] / lane_width) + 0.5) * lane_width
            if vyi > 0.0:
                sgn = 1.0
            elif vyi < 0.0:
                sgn = -1.0
            elif vyi == 0.0:
                sgn = 0.0
            else:
                sgn = np.nan
            if not (sgn * off >= lc_offset):
                vyi = 0.0
        vy_eff[i] = vyi
    lane_change_kernel(y, vy_eff, lane_width, n_lanes, lc_speed, veh[6:9])
    allowed = np.ones((m, n_pol), dtype=np.bool_)
    n_c = 0
    for i in range(m):
        lane0 = np.int64(np.floor(y[i] / lane_width))
        for p in range(n_pol):
            ok = True
            if p > 0:
                if prune:
                    rl = min(reach_left[p], cap)
                    rr = min(reach_right[p], cap)
                    if (rl > 0 and lane0 + rl >= n_lanes) or (rr > 0 and lane0 - rr < 0):
                        ok = False
                if i == ego_row:
                    ok = False
            allowed[i, p] = ok
            if ok:
                n_c += 1
    n_dec = decisions.shape[1]
    owner = np.empty(n_c, dtype=np.int64)
    policy = np.empty(n_c, dtype=np.int64)
    first = np.zeros(m + 1, dtype=np.int64)
    start = np.empty(n_c, dtype=np.int64)
    dec = np.empty((n_c, n_dec), dtype=np.int64)
    cint = np.empty(n_c, dtype=np.int64)
    parent = np.empty(n_c, dtype=np.int64)
    c = 0
    for i in range(m):
        first[i] = c
        for p in range(n_pol):
            if allowed[i, p]:
                owner[c] = i
                policy[c] = p
                start[c] = first_decision[p] * steps_per_dec
                for d in range(n_dec):
                    dec[c, d] = decisions[p, d]
                cint[c] = intent[p]
                parent[c] = first[i]
                c += 1
    first[m] = c
    return veh, owner, policy, first, start, dec, cint, parent


# named after the code it calls in other modules, so that a stale cache entry is never served
_setup_kernel_py.__qualname__ = _setup_kernel_py.__name__ = (
    f"_setup_kernel_{dependency_tag(lane_change_kernel)}"
)
setup_kernel = njit(cache=True, nogil=True)(_setup_kernel_py)
