"""Compiled per-target passes over a solved game: eqs. 3–4 and the hypotheses (:func:`targets_kernel`),
the candidates' maneuver-sequence codes (:func:`sequence_kernel`)."""

from __future__ import annotations

import numpy as np

from vehicle_models.compiled import njit

__all__ = ["sequence_kernel", "targets_kernel"]


@njit(cache=True, nogil=True)
def sequence_kernel(rows, first, p_level, probabilities, LN, V, spd, n_dec, thr, codes, weights, counts,
                     best):  # fmt: skip  # pragma: no cover - compiled
    """Token-sequence codes (:meth:`LevelKSolution.candidate_tokens`, as base-5 numbers) and weights
    ``P(k)·π^k(c)`` of every candidate of each target (``codes``/``weights`` ``(n, ≥ L·C_i)``, ``counts``
    per target) and its most probable code (``best``; ties: the smaller code, as :func:`group_sequences`)."""
    n = rows.shape[0]
    n_lev = LN.shape[0]
    base = np.empty(n_dec, dtype=np.int64)
    b = 1
    for j in range(n_dec):
        base[j] = b
        b *= 5
    for t in range(n):
        i = rows[t]
        k = 0
        for lev in range(n_lev):
            for c in range(first[i], first[i + 1]):
                code = 0
                for j in range(n_dec):
                    s0 = j * spd
                    tok = -1
                    for st in range(s0 + 1, s0 + spd + 1):
                        d = LN[lev, c, st] - LN[lev, c, st - 1]
                        if d != 0:
                            tok = 3 if d > 0 else 4
                            break
                    if tok < 0:
                        dv = V[lev, c, s0 + spd] - V[lev, c, s0]
                        tok = 1 if dv >= thr else (2 if dv <= -thr else 0)
                    code += tok * base[j]
                codes[t, k] = code
                weights[t, k] = p_level[t, lev] * probabilities[lev, c]
                k += 1
        counts[t] = k
        best_code = -1
        best_w = -1.0
        for a in range(k):
            ca = codes[t, a]
            seen = False
            for a2 in range(a):
                if codes[t, a2] == ca:
                    seen = True
                    break
            if seen:
                continue
            tot = 0.0
            for a2 in range(a, k):
                if codes[t, a2] == ca:
                    tot += weights[t, a2]
            if tot > best_w or (tot == best_w and ca < best_code):
                best_w = tot
                best_code = ca
        best[t] = best_code


@njit(cache=True, nogil=True)
def targets_kernel(
    p_level,
    rows,
    first,
    probabilities,
    labels,
    man_probs,
    X,
    Y,
    V,
    LN,
    widths,
    ego_lo,
    ego_hi,
    min_overlap,
    min_prob,
    probs,
    h_label,
    seq_cand,
    hx,
    hy,
    hv,
    hlane,
    hocc,
):  # pragma: no cover - compiled
    """Eqs. 3–4 and the hypotheses of ``n`` targets (see :meth:`LevelKSolution.target_predictions`).

    Per target: ``probs = Σ_k P(k)·p^k``; maneuvers in decreasing probability (ties in label order)
    get a hypothesis while fewer than ``H`` are taken and, after the first, their probability is at
    least ``min_prob``; each hypothesis is the most probable (level, candidate) with that label, its
    rollout copied out with its ego-lane occupancy (the body overlaps ``[ego_lo, ego_hi]`` by more than
    ``min_overlap``, as ``vehicle_models.roles.lane_occupancy``). ``h_label`` is −1 past the last one.
    """
    n, L = p_level.shape
    H = h_label.shape[1]
    nt = X.shape[2]
    has_ego = ego_lo == ego_lo  # NaN bounds: the scene has no ego
    rep_l = np.empty(5, dtype=np.int64)
    rep_c = np.empty(5, dtype=np.int64)
    rep_w = np.empty(5)
    taken = np.zeros(5, dtype=np.bool_)
    for t in range(n):
        i = rows[t]
        total = 0.0
        for j in range(5):
            acc = 0.0
            for k in range(L):
                acc += p_level[t, k] * man_probs[k, i, j]
            if acc < 0.0:
                acc = 0.0
            probs[t, j] = acc
            total += acc
        for j in range(5):
            probs[t, j] /= total
            rep_w[j] = -1.0
            rep_l[j] = -1
            rep_c[j] = -1
            taken[j] = False
        best_w = -1.0
        seq_cand[t] = first[i]
        for k in range(L):
            for c in range(first[i], first[i + 1]):
                w = p_level[t, k] * probabilities[k, c]
                j = labels[k, c]
                if w > rep_w[j]:
                    rep_w[j] = w
                    rep_l[j] = k
                    rep_c[j] = c
                if w > best_w:
                    best_w = w
                    seq_cand[t] = c
        n_h = 0
        for rank in range(5):
            # the most probable maneuver not yet considered (first in label order on ties)
            j_best = -1
            for j in range(5):
                if not taken[j] and (j_best < 0 or probs[t, j] > probs[t, j_best]):
                    j_best = j
            taken[j_best] = True
            pj = probs[t, j_best]
            if n_h >= H or pj <= 0.0 or (rank > 0 and pj < min_prob):
                break
            if rep_c[j_best] < 0:
                continue  # no candidate carries this maneuver
            k = rep_l[j_best]
            c = rep_c[j_best]
            half = 0.5 * widths[t]
            for s in range(nt):
                y = Y[k, c, s]
                hx[t, n_h, s] = X[k, c, s]
                hy[t, n_h, s] = y
                hv[t, n_h, s] = V[k, c, s]
                hlane[t, n_h, s] = LN[k, c, s]
                if has_ego:
                    hocc[t, n_h, s] = min(y + half, ego_hi) - max(y - half, ego_lo) > min_overlap
                else:
                    hocc[t, n_h, s] = False
            h_label[t, n_h] = j_best
            n_h += 1
        for h in range(n_h, H):
            h_label[t, h] = -1
