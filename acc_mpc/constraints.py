"""From predicted hypotheses to the MPC's constraint slots (parameter values, NumPy only).

Each hypothesis h — a trajectory of a vehicle that is, or may become, the truck's lead, with
probability p_h and the occupancy of the ego lane ``in_ego_lane`` computed by the predictor — becomes
one *slot* of the OCP (acc_mpc/ocp.py), resampled onto the MPC's grid ``t_k = t_plan + τ_k``,
k = 1..N:

* ``rear_hk = x_h(t_k) − length_h − x_ego(t_plan)``: rear bumper, relative to the truck at the start
  of the plan (m);
* ``stop_hk = rear_hk + v_h(t_k)² / (2·b_lead)``: the stopped-equivalent rear position (m);
* ``gap_mask_hk = 1`` where h occupies the ego lane (any occupied sample of the trajectory within
  step k counts, so a short occupancy is not lost between nodes) *and* its front is ahead of the
  truck's front (a constant-speed estimate of the truck): vehicles behind the truck are not leads;
* ``weight_h = p_h``: the gap slack's weight factor, so a likely future costs more to violate;
* ``safe_mask_hk = gap_mask_hk`` when ``p_h ≥ p_safe`` or h is the most likely hypothesis of a
  vehicle that occupies the ego lane now (a vehicle already ahead is never ignored, however its
  probability mass is split between maneuvers), else 0.

When there are more hypotheses than slots, those that never occupy the lane ahead are dropped
first, then the least likely (ties: the farther). The count dropped is reported.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vehicle_models.roles import Hypothesis

__all__ = ["SlotSet", "build_slots", "resample_occupancy"]


@dataclass(frozen=True, eq=False)
class SlotSet:
    """Slot parameters, arrays of shape ``(n_slots, N)`` (``weight``: ``(n_slots,)``); unused
    slots are zero in the masks and weight. ``used`` lists, per used slot, ``(vehicle_id, p_h,
    safety_on)``; ``dropped`` counts the hypotheses that did not fit."""

    rear: np.ndarray
    stop: np.ndarray
    gap_mask: np.ndarray
    safe_mask: np.ndarray
    weight: np.ndarray
    used: tuple[tuple[int, float, bool], ...]
    dropped: int
    v_end: np.ndarray  # (n_slots,) speed at the last node, m/s

    @property
    def n_used(self) -> int:
        return len(self.used)

    @classmethod
    def empty(cls, n_slots: int, n_nodes: int) -> SlotSet:
        far = np.full((n_slots, n_nodes), 1e3)
        zeros = np.zeros((n_slots, n_nodes))
        return cls(far, far.copy(), zeros, zeros.copy(), np.zeros(n_slots), (), 0, np.zeros(n_slots))


def resample_occupancy(h: Hypothesis, times: np.ndarray) -> np.ndarray:
    """``(len(times),)`` bool: whether h occupies the ego lane during the step ending at each time.

    Step k spans ``(times[k-1], times[k]]`` (the first starts at the trajectory's first sample or at
    ``times[0]`` minus one step); a step counts as occupied when any trajectory sample inside it is,
    or when the sample at (nearest to) its end is. Beyond the trajectory the last occupancy holds.
    """
    t = h.trajectory.t
    occ = h.in_ego_lane
    times = np.asarray(times, dtype=float)
    # nearest-sample occupancy at each node
    idx = np.clip(np.searchsorted(t, times), 0, t.size - 1)
    prev = np.clip(idx - 1, 0, t.size - 1)
    nearest = np.where(np.abs(t[prev] - times) < np.abs(t[idx] - times), prev, idx)
    out = occ[nearest].copy()
    # any occupied sample strictly inside the step
    starts = np.concatenate(
        [[times[0] - (times[1] - times[0]) if times.size > 1 else times[0] - 1.0], times[:-1]]
    )
    cum = np.concatenate([[0], np.cumsum(occ.astype(int))])
    lo = np.searchsorted(t, starts, side="right")
    hi = np.searchsorted(t, times, side="right")
    out |= (cum[hi] - cum[lo]) > 0
    return out


def _interp_rows(tq: np.ndarray, t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``np.interp(tq, t, f[r])`` for every row ``r`` of ``f`` ``(H, T)`` at once, with NumPy's own
    arithmetic (``slope·(tq − t[j]) + f[j]``, ``f[j]`` on an exact hit, the end values outside), so
    the numbers are bit-identical to one ``np.interp`` call per row."""
    n = t.size
    j = np.searchsorted(t, tq, side="right") - 1  # t[j] <= tq < t[j+1]; −1 before, n−1 at/after the end
    inside = (j >= 0) & (j < n - 1)
    jj = np.clip(j, 0, n - 2) if n > 1 else np.zeros_like(j)
    if n > 1:
        slope = (f[:, jj + 1] - f[:, jj]) / (t[jj + 1] - t[jj])
        out = slope * (tq - t[jj]) + f[:, jj]
    else:
        out = np.repeat(f[:, :1], tq.size, axis=1)
    out = np.where(inside & (t[jj] == tq), f[:, jj], out)
    out = np.where(j < 0, f[:, :1], out)
    return np.where(j >= n - 1, f[:, -1:], out)


def _sample_on_nodes(hyps: Sequence[Hypothesis], times: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(x, v, occupancy)``, each ``(len(hyps), len(times))``: ``Trajectory.sample`` and
    :func:`resample_occupancy` of every hypothesis at ``times``, computed for all hypotheses that
    share one time grid together (the predictors give every hypothesis of a cycle the same grid) —
    the same numbers, a few array operations instead of a dozen per hypothesis."""
    n_t = np.asarray(times).size
    x_out = np.empty((len(hyps), n_t))
    v_out = np.empty((len(hyps), n_t))
    o_out = np.empty((len(hyps), n_t), dtype=bool)
    groups: dict[tuple[float, float, int], list[int]] = {}
    for k, h in enumerate(hyps):
        t = h.trajectory.t
        groups.setdefault((float(t[0]), float(t[-1]), t.size), []).append(k)
    for members in groups.values():
        t = hyps[members[0]].trajectory.t
        same = [k for k in members if np.array_equal(hyps[k].trajectory.t, t)]
        for k in members:
            if k not in same:  # a grid of its own: one at a time
                h = hyps[k]
                x_out[k], _, v_out[k] = h.trajectory.sample(times)
                o_out[k] = resample_occupancy(h, times)
        xs = np.stack([hyps[k].trajectory.x for k in same])
        vs = np.stack([hyps[k].trajectory.v for k in same])
        x = _interp_rows(times, t, xs)
        after = times > t[-1]
        before = times < t[0]
        x = np.where(after, xs[:, -1:] + vs[:, -1:] * (times - t[-1]), x)
        x_out[same] = np.where(before, xs[:, :1] - vs[:, :1] * (t[0] - times), x)
        v_out[same] = _interp_rows(times, t, vs)
        o_out[same] = _occupancy_rows(t, np.stack([hyps[k].in_ego_lane for k in same]), times)
    return x_out, v_out, o_out


def _occupancy_rows(t: np.ndarray, occ: np.ndarray, times: np.ndarray) -> np.ndarray:
    """:func:`resample_occupancy` for the rows of ``occ`` ``(H, T)`` on the common grid ``t``."""
    idx = np.clip(np.searchsorted(t, times), 0, t.size - 1)
    prev = np.clip(idx - 1, 0, t.size - 1)
    nearest = np.where(np.abs(t[prev] - times) < np.abs(t[idx] - times), prev, idx)
    out = occ[:, nearest].copy()
    starts = np.concatenate(
        [[times[0] - (times[1] - times[0]) if times.size > 1 else times[0] - 1.0], times[:-1]]
    )
    cum = np.concatenate([np.zeros((occ.shape[0], 1), dtype=int), np.cumsum(occ.astype(int), axis=1)], axis=1)
    lo = np.searchsorted(t, starts, side="right")
    hi = np.searchsorted(t, times, side="right")
    out |= (cum[:, hi] - cum[:, lo]) > 0
    return out


def build_slots(
    hypotheses: Sequence[Hypothesis],
    *,
    plan_time: float,
    nodes: np.ndarray,
    ego_x: float,
    ego_v: float,
    n_slots: int,
    safety_probability: float,
    lead_safe_decel: float,
    current_lane_vehicles: Sequence[int] = (),
) -> SlotSet:
    """The slots for ``hypotheses`` on the grid ``plan_time + nodes[1:]`` (nodes ``(N+1,)``, s).

    ``ego_x``, ``ego_v``: the truck's position (m) and speed (m/s) at ``plan_time``;
    ``current_lane_vehicles``: ids of vehicles occupying the ego lane ahead now (their most likely
    hypothesis always gets the safety constraint).
    """
    n = len(nodes) - 1
    times = plan_time + np.asarray(nodes[1:], dtype=float)
    ego_front = ego_x + ego_v * np.asarray(nodes[1:], dtype=float)
    out = SlotSet.empty(n_slots, n)
    # never in the ego lane: its mask below would be all False, so it is skipped unsampled
    live = [i for i, h in enumerate(hypotheses) if h.probability > 0.0 and h.in_ego_lane.any()]
    if not live:
        return out
    x, v, occ = _sample_on_nodes([hypotheses[i] for i in live], times)  # (L, N) each
    mask = occ & (x > ego_front)
    ahead = mask.any(axis=1)
    rows = np.flatnonzero(ahead)
    if rows.size == 0:  # in the lane only behind the truck: no lead
        return out
    lengths = np.array([hypotheses[live[r]].length for r in rows])
    rear = x[rows] - lengths[:, None] - ego_x
    v = np.maximum(v[rows], 0.0)
    mask = mask[rows]
    nearest = np.min(np.where(mask, rear, np.inf), axis=1)
    best_of: dict[int, tuple[float, int]] = {}
    for r in range(rows.size):
        i = live[rows[r]]
        h = hypotheses[i]
        if h.vehicle_id not in best_of or h.probability > best_of[h.vehicle_id][0]:
            best_of[h.vehicle_id] = (h.probability, i)
    in_lane = set(current_lane_vehicles)
    most_likely = {best_of[vid][1] for vid in in_lane if vid in best_of}
    # likeliest first; among equals the nearest (smallest rear position where it occupies the lane)
    order = sorted(
        range(rows.size), key=lambda r: (-hypotheses[live[rows[r]]].probability, float(nearest[r]))
    )
    kept, dropped = order[:n_slots], max(0, rows.size - n_slots)
    k = len(kept)
    m = mask[kept]
    probs = np.array([hypotheses[live[rows[r]]].probability for r in kept])
    safety_on = [
        bool(p >= safety_probability or live[rows[r]] in most_likely)
        for r, p in zip(kept, probs, strict=True)
    ]
    out.rear[:k] = np.where(m, rear[kept], 1e3)
    out.stop[:k] = np.where(m, rear[kept] + v[kept] * v[kept] / (2.0 * lead_safe_decel), 1e3)
    out.gap_mask[:k] = m
    out.safe_mask[:k] = m & np.array(safety_on, dtype=bool)[:, None]
    out.weight[:k] = probs
    out.v_end[:k] = v[kept, -1]
    used = tuple(
        (hypotheses[live[rows[r]]].vehicle_id, float(p), on)
        for r, p, on in zip(kept, probs, safety_on, strict=True)
    )
    return SlotSet(out.rear, out.stop, out.gap_mask, out.safe_mask, out.weight, used, dropped, out.v_end)
