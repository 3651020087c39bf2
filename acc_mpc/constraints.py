"""From predicted hypotheses to the MPC's constraint slots (parameter values; NumPy and numba).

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

A prediction is held for several control cycles (``predict_every``): :class:`HypothesisStack` stacks
its hypotheses once and the MPC keeps it while the same hypotheses come back, so each cycle only
samples the stack at its new plan time (two numba kernels, NumPy's arithmetic: the same numbers as
``Trajectory.sample`` and :func:`resample_occupancy` of each hypothesis).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vehicle_models.compiled import njit
from vehicle_models.roles import Hypothesis

__all__ = ["HypothesisStack", "SlotSet", "build_slots", "resample_occupancy"]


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


@njit(cache=True, nogil=True)
def _sample_grid(t, xv, slope, occ, cum, times, rows, x_out, v_out, o_out):  # pragma: no cover - compiled
    """Sample the ``H`` hypotheses of one grid ``t`` ``(T,)`` at ``times`` into ``rows`` of the outputs.

    ``xv`` ``(2H, T)``: positions then speeds; ``slope`` ``(2H, T−1)``: their interval slopes;
    ``occ`` ``(H, T)`` and ``cum`` ``(H, T+1)``: occupancy and its running count (a zero first).
    The arithmetic is ``np.interp``'s (``slope·(tq − t[j]) + f[j]``; ``f[j]`` on an exact hit; the end
    values outside; positions extrapolated at the end speeds) and :func:`resample_occupancy`'s."""
    n_t = t.size
    h = occ.shape[0]
    for k in range(times.size):
        tq = times[k]
        j = np.searchsorted(t, tq, side="right") - 1
        # nearest sample, and the samples strictly inside step k (times[k-1], times[k]]
        idx = min(max(np.searchsorted(t, tq), 0), n_t - 1)
        prev = min(max(idx - 1, 0), n_t - 1)
        nearest = prev if abs(t[prev] - tq) < abs(t[idx] - tq) else idx
        if k > 0:
            start = times[k - 1]
        elif times.size > 1:
            start = times[0] - (times[1] - times[0])
        else:
            start = times[0] - 1.0
        lo = np.searchsorted(t, start, side="right")
        hi = j + 1
        for r in range(h):
            for part in range(2):
                f = xv[part * h + r]
                if j < 0:
                    val = f[0]
                elif j >= n_t - 1:
                    val = f[n_t - 1]
                elif t[j] == tq:
                    val = f[j]
                else:
                    val = slope[part * h + r, j] * (tq - t[j]) + f[j]
                if part == 0:
                    if tq > t[n_t - 1]:
                        val = f[n_t - 1] + xv[h + r, n_t - 1] * (tq - t[n_t - 1])
                    elif tq < t[0]:
                        val = f[0] - xv[h + r, 0] * (t[0] - tq)
                    x_out[rows[r], k] = val
                else:
                    v_out[rows[r], k] = val
            o_out[rows[r], k] = occ[r, nearest] or (cum[r, hi] - cum[r, lo]) > 0


class _Grid:
    """The hypotheses of a :class:`HypothesisStack` that share one time grid ``t``: their rows
    ``rows`` in the stack and what sampling them needs that does not depend on the sample times."""

    def __init__(self, t: np.ndarray, rows: list[int], hyps: Sequence[Hypothesis]) -> None:
        self.t = np.ascontiguousarray(t, dtype=float)
        self.rows = np.asarray(rows, dtype=np.int64)
        # np.array of equal-length rows: np.stack's result at a third of its overhead
        xv = np.array([h.trajectory.x for h in hyps] + [h.trajectory.v for h in hyps], dtype=float)  # (2H, T)
        self.xv = xv
        self.slope = (xv[:, 1:] - xv[:, :-1]) / (t[1:] - t[:-1])  # (2H, T-1), empty for T = 1
        occ = np.array([h.in_ego_lane for h in hyps], dtype=bool)
        self.occ = occ
        cum = np.zeros((occ.shape[0], occ.shape[1] + 1), dtype=np.int64)
        np.cumsum(occ, axis=1, dtype=np.int64, out=cum[:, 1:])
        self.cum = cum

    def sample(self, times: np.ndarray, x_out: np.ndarray, v_out: np.ndarray, o_out: np.ndarray) -> None:
        """Write this grid's rows of the stack's samples at ``times``."""
        _sample_grid(self.t, self.xv, self.slope, self.occ, self.cum, times, self.rows, x_out, v_out, o_out)


class HypothesisStack:
    """The hypotheses of one prediction that can constrain the truck — those with ``p > 0`` that
    occupy the ego lane somewhere (any other would give an all-False mask) — stacked once for
    sampling: what :func:`build_slots` needs of them that does not depend on the plan time.

    A predictor's :class:`~vehicle_models.roles.ScenePrediction` is held for several control cycles
    (``predict_every``); the MPC keeps its stack while the hypotheses are the same objects
    (:meth:`same_as`) and samples it at each cycle's new plan time. Sampling gives the numbers of
    ``Trajectory.sample`` and :func:`resample_occupancy` of each hypothesis exactly (the
    hypotheses of one grid together: a few array operations instead of a dozen per hypothesis).
    """

    def __init__(self, hypotheses: Sequence[Hypothesis]) -> None:
        self.hypotheses = tuple(hypotheses)
        hyps = self.hypotheses
        self.live = [i for i, h in enumerate(hyps) if h.probability > 0.0 and np.count_nonzero(h.in_ego_lane)]
        live = [self.hypotheses[i] for i in self.live]
        self.lengths = np.array([h.length for h in live], dtype=float)
        self.probabilities = [h.probability for h in live]
        self.vehicle_ids = [h.vehicle_id for h in live]
        self._grids: list[_Grid] = []
        self._own: list[int] = []  # rows with a grid of their own: sampled one at a time
        groups: dict[tuple[float, float, int], list[int]] = {}
        for k, h in enumerate(live):
            t = h.trajectory.t
            groups.setdefault((float(t[0]), float(t[-1]), t.size), []).append(k)
        for members in groups.values():
            t = live[members[0]].trajectory.t
            # one predictor's hypotheses usually share the very array: no comparison needed then
            same = [k for k in members if (tk := live[k].trajectory.t) is t or np.array_equal(tk, t)]
            self._own.extend(k for k in members if k not in same)
            self._grids.append(_Grid(t, same, [live[k] for k in same]))

    def __len__(self) -> int:
        return len(self.live)

    def same_as(self, hypotheses: Sequence[Hypothesis]) -> bool:
        """Whether ``hypotheses`` are this stack's, the same objects in the same order (they are
        immutable: frozen, read-only arrays)."""
        return len(hypotheses) == len(self.hypotheses) and all(
            a is b for a, b in zip(hypotheses, self.hypotheses, strict=True)
        )

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, v, occupancy)``, each ``(len(self), len(times))``, of the live hypotheses at ``times``."""
        times = np.asarray(times, dtype=float)
        n_t = times.size
        n = len(self.live)
        x_out = np.empty((n, n_t))
        v_out = np.empty((n, n_t))
        o_out = np.empty((n, n_t), dtype=bool)
        for k in self._own:
            h = self.hypotheses[self.live[k]]
            x_out[k], _, v_out[k] = h.trajectory.sample(times)
            o_out[k] = resample_occupancy(h, times)
        for grid in self._grids:
            grid.sample(times, x_out, v_out, o_out)
        return x_out, v_out, o_out


@njit(cache=True, nogil=True)
def _lead_rows(
    x, v, occ, tau, ego_x, ego_v, lengths, b_lead, rear, stop, mask, v_end, nearest, ahead
):  # pragma: no cover
    """Per live hypothesis (rows of the samples ``x, v, occ`` ``(L, N)``) on the nodes ``tau``: where
    it is a lead (``mask``: in the ego lane and ahead of the truck's front, a constant-speed
    estimate), its rear ``x − length − ego_x`` and stopped-equivalent rear ``rear + v²/(2·b_lead)``
    there (1e3 elsewhere; v clipped at 0), its speed at the last node, its nearest rear where it
    is a lead (+inf if nowhere) and whether it is one anywhere (``ahead``)."""
    two_b = 2.0 * b_lead
    for r in range(x.shape[0]):
        near = np.inf
        any_lead = False
        for k in range(x.shape[1]):
            vk = v[r, k]
            if vk < 0.0:
                vk = 0.0
            lead = occ[r, k] and x[r, k] > ego_x + ego_v * tau[k]
            mask[r, k] = lead
            if lead:
                rr = x[r, k] - lengths[r] - ego_x
                rear[r, k] = rr
                stop[r, k] = rr + vk * vk / two_b
                any_lead = True
                if rr < near:
                    near = rr
            else:
                rear[r, k] = 1e3
                stop[r, k] = 1e3
            if k == x.shape[1] - 1:
                v_end[r] = vk
        nearest[r] = near
        ahead[r] = any_lead


def build_slots(
    hypotheses: Sequence[Hypothesis] | HypothesisStack,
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
    """The slots for ``hypotheses`` (or their :class:`HypothesisStack`, kept across the cycles of one
    prediction) on the grid ``plan_time + nodes[1:]`` (nodes ``(N+1,)``, s).

    ``ego_x``, ``ego_v``: the truck's position (m) and speed (m/s) at ``plan_time``;
    ``current_lane_vehicles``: ids of vehicles occupying the ego lane ahead now (their most likely
    hypothesis always gets the safety constraint).
    """
    stack = hypotheses if isinstance(hypotheses, HypothesisStack) else HypothesisStack(hypotheses)
    n = len(nodes) - 1
    out = SlotSet.empty(n_slots, n)
    if not len(stack):  # nothing ever in the ego lane
        return out
    tau = np.asarray(nodes[1:], dtype=float)
    x, v, occ = stack.sample(plan_time + tau)  # (L, N) each
    n_live = len(stack)
    rear = np.empty((n_live, n))
    stop = np.empty((n_live, n))
    mask = np.empty((n_live, n), dtype=bool)
    v_end = np.empty(n_live)
    nearest = np.empty(n_live)
    ahead = np.empty(n_live, dtype=bool)
    _lead_rows(
        x, v, occ, tau, ego_x, ego_v, stack.lengths, lead_safe_decel, rear, stop, mask, v_end, nearest, ahead
    )
    rows_l = np.flatnonzero(ahead).tolist()
    if not rows_l:  # in the lane only behind the truck: no lead
        return out
    probs_all, ids_all = stack.probabilities, stack.vehicle_ids
    best_of: dict[int, tuple[float, int]] = {}
    for r in rows_l:
        vid, p = ids_all[r], probs_all[r]
        if vid not in best_of or p > best_of[vid][0]:
            best_of[vid] = (p, r)
    most_likely = {best_of[vid][1] for vid in set(current_lane_vehicles) if vid in best_of}
    # likeliest first; among equals the nearest (smallest rear position where it occupies the lane)
    kept = sorted(rows_l, key=lambda r: (-probs_all[r], float(nearest[r])))[:n_slots]
    dropped = max(0, len(rows_l) - n_slots)
    k = len(kept)
    probs = [probs_all[r] for r in kept]
    safety_on = [bool(p >= safety_probability or r in most_likely) for r, p in zip(kept, probs, strict=True)]
    m = mask[kept]
    out.rear[:k] = rear[kept]
    out.stop[:k] = stop[kept]
    out.gap_mask[:k] = m
    out.safe_mask[:k] = m & np.array(safety_on, dtype=bool)[:, None]
    out.weight[:k] = probs
    out.v_end[:k] = v_end[kept]
    used = tuple((ids_all[r], float(p), on) for r, p, on in zip(kept, probs, safety_on, strict=True))
    return SlotSet(out.rear, out.stop, out.gap_mask, out.safe_mask, out.weight, used, dropped, out.v_end)
