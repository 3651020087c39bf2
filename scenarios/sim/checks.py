"""The geometry the loop checks every cycle: the truck's leader in its lane, a body touching the
truck, and traffic vehicles overlapping each other (the traffic model's own crashes).

Compiled with numba; the same code runs as Python without it. Both worlds call these with their
vehicles' arrays (front bumpers' ``x``, centres' ``y``, speeds, body sizes).
"""

from __future__ import annotations

import numpy as np

from scenarios.perception import FaultRecord
from scenarios.sim.options import LEADER_RANGE
from vehicle_models.roles import OCCUPANCY_OVERLAP
from vehicle_models.truck import TruckParams

__all__ = ["HIT_KINDS", "check_bodies", "overlapping_pairs", "record_contact", "traffic_overlaps"]

from vehicle_models.compiled import njit


@njit(cache=True, nogil=True)
def _world_checks(
    tx, ty, tv, tlen, tw, ex, ey, elen, ewid, lane, lane_w, occ_min, leader_range
):  # pragma: no cover
    """Leader of the truck in its lane and the first body overlapping the truck's.

    Returns ``(gap m, leader speed m/s, leader row, hit row, hit kind)``: gap/speed NaN and row −1
    when no vehicle ahead occupies the lane within ``leader_range``; hit kind 0 front (the truck ran
    into it), 1 rear (it ran into the truck), 2 side; hit row −1 when nothing touches the truck.
    """
    best = np.inf
    v_lead = np.nan
    j_lead = -1
    hit = -1
    kind = -1
    lo = lane * lane_w
    hi = lo + lane_w
    for j in range(tx.shape[0]):
        top = ty[j] + 0.5 * tw[j]
        bot = ty[j] - 0.5 * tw[j]
        ov = (top if top < hi else hi) - (bot if bot > lo else lo)
        if ov > occ_min and tx[j] > ex and tx[j] - ex < leader_range:
            g = tx[j] - tlen[j] - ex
            if g < best:
                best = g
                v_lead = tv[j]
                j_lead = j
        if hit < 0 and tx[j] > ex - elen and tx[j] - tlen[j] < ex and abs(ty[j] - ey) < 0.5 * (tw[j] + ewid):
            hit = j
            if tx[j] - tlen[j] >= ex - 1.0:
                kind = 0
            elif tx[j] <= ex - elen + 1.0:
                kind = 1
            else:
                kind = 2
    if j_lead < 0:
        best = np.nan
    return best, v_lead, j_lead, hit, kind


@njit(cache=True, nogil=True)
def _traffic_overlap_matrix(tx, ty, tlen, tw):  # pragma: no cover - compiled
    """``(n, n)`` bool, upper triangle: pairs of traffic vehicles whose bodies overlap."""
    n = tx.shape[0]
    out = np.zeros((n, n), dtype=np.bool_)
    for i in range(n):
        for j in range(i + 1, n):
            if (
                tx[i] > tx[j] - tlen[j]
                and tx[i] - tlen[i] < tx[j]
                and abs(ty[i] - ty[j]) < 0.5 * (tw[i] + tw[j])
            ):
                out[i, j] = True
    return out


HIT_KINDS = ("front", "rear", "side")  # what check_bodies' contact kind names


def check_bodies(ids, x, y, v, length, width, lane_width, ego_x, ego_y, lane, truck: TruckParams):
    """(gap, leader speed, leader id, hit (id, kind) or None) for the truck at ``ego_x`` in ``lane``
    among the vehicles ``ids`` (arrays of their front bumpers' ``x``, centres' ``y``, speeds ``v`` and
    body sizes)."""
    gap, v_lead, j, hit, kind = _world_checks(
        x,
        y,
        v,
        length,
        width,
        float(ego_x),
        float(ego_y),
        float(truck.length),
        float(truck.width),
        int(lane),
        float(lane_width),
        OCCUPANCY_OVERLAP,
        LEADER_RANGE,
    )
    lead_id = int(ids[j]) if j >= 0 else -1
    contact = (int(ids[hit]), HIT_KINDS[kind]) if hit >= 0 else None
    return float(gap), float(v_lead), lead_id, contact


def record_contact(
    contact: tuple[int, str] | None, t: float, touching: set[int], faults: list[FaultRecord]
) -> dict[str, float | int | str] | None:
    """A contact of the truck at ``t`` (``check_bodies``' hit) with a vehicle it was not touching yet:
    recorded in ``faults`` and ``touching``, returned as a collision (``time_s``, ``vehicle``,
    ``kind``); ``None`` when there is none new."""
    if contact is None or contact[0] in touching:
        return None
    vid, kind = contact
    touching.add(vid)
    faults.append(FaultRecord(t, "collision", vid, kind))
    return {"time_s": t, "vehicle": vid, "kind": kind}


def overlapping_pairs(ids, x, y, length, width) -> set[tuple[int, int]]:
    """Pairs of vehicle ids (arrays as in :func:`check_bodies`) whose bodies overlap."""
    if len(ids) < 2:
        return set()
    both = _traffic_overlap_matrix(x, y, length, width)
    if not both.any():
        return set()
    ii, jj = np.nonzero(both)
    return {(int(ids[i]), int(ids[j])) for i, j in zip(ii, jj, strict=True)}


def traffic_overlaps(traffic) -> set[tuple[int, int]]:
    """Pairs of vehicles of the project's traffic (:class:`scenarios.traffic.Traffic`) whose bodies
    overlap (diagnostic: the traffic model's own crashes)."""
    if traffic.n < 2:
        return set()
    return overlapping_pairs(traffic.ids, traffic.x, traffic.y, traffic.length, traffic.width)
