"""Lane changes in progress: their state, how they are inferred from measurements, and chaining.

A vehicle moving sideways is taken to be on the quintic profile of :mod:`vehicle_models.maneuvers.laws`
between two lane centres (:func:`infer_lane_change`, compiled as :func:`lane_change_kernel` for the
level-k set-up); :class:`LaneChangeState` carries such changes into a rollout. A lane change to a lane
the road does not have is *not* prevented by the maneuver models: the vehicle leaves the road and the
level-k reward punishes it, as the seed's road-rule term intends. :func:`chain_lane_change` re-times a
change in progress when a second same-direction decision extends it by a lane
(``ManeuverParams.chain_lane_changes``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

import vehicle_models.maneuvers.laws as laws_module
from vehicle_models.compiled import jit
from vehicle_models.config import require
from vehicle_models.maneuvers.laws import (
    lane_change_vy_jit,
    lane_change_y_jit,
    quintic_ds_jit,
    quintic_progress,
)
from vehicle_models.scene import Road

__all__ = ["LaneChangeState", "chain_lane_change", "infer_lane_change", "lane_change_kernel"]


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


@jit(depends=(laws_module,))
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
        tau0 = quintic_progress(frac)
        if tau0 < 1.0 - 1e-9:
            out[0, i] = tau0
            out[1, i] = y_from
            out[2, i] = y_to


@jit(depends=(laws_module,))
def chain_lane_change(t, t0, y0, y1, T, extra, t_lc):  # pragma: no cover - compiled
    """Re-time a lane change in progress (quintic from ``y0`` to ``y1`` started at ``t0``, lasting
    ``T``) at time ``t`` so that it ends ``extra`` m farther, with continuous position and lateral
    speed (see :class:`ManeuverParams`). Returns the new ``(t0, y1, T)``."""
    tau = (t - t0) / T
    if tau < 0.0:
        tau = 0.0
    elif tau > 1.0:
        tau = 1.0
    span = y1 - y0
    y_now = lane_change_y_jit(y0, y1, tau)
    vy_now = lane_change_vy_jit(y0, y1, tau, 1.0 / T)
    new_span = span + extra
    frac = (y_now - y0) / new_span  # in [0, 1): the new target is farther in the same direction
    tau_n = quintic_progress(frac)
    ds = quintic_ds_jit(tau_n)
    T_new = 2.0 * t_lc
    if abs(vy_now) > 1e-9:
        T_new = new_span * ds / vy_now
    # bounds: a two-lane change takes between one and two one-lane durations
    if T_new < t_lc:
        T_new = t_lc
    elif T_new > 2.0 * t_lc:
        T_new = 2.0 * t_lc
    return t - tau_n * T_new, y1 + extra, T_new
