"""The survivability criterion of the stress sweep: which drawn cases a reasonable controller
can be asked to survive.

A case is kept only if a truck that (1) drives at no more than its set speed (+
:attr:`Criterion.overspeed`) until something happens and (2) then, after the reaction time
``t_r = dt + dead_time + actuator_lag (+ perception latency, + the longest blinding fault)`` =
0.55 s with the default :class:`~vehicle_models.truck.TruckParams`, brakes at the truck's maximum
deceleration (``TruckParams.max_brake_decel`` = 5 m/s²) keeps a gap of at least
:attr:`Criterion.margin` = 2 m *and* a time-to-collision of at least 1 s to the vehicle it then
follows. "Something happens" (an *onset*) is: the first leader at t = 0, a new leader (a cut-in,
or a cut-out revealing a slower vehicle: the nearest vehicle occupying the truck's lane changes),
the leader starting to brake harder than 1 m/s², and the leader braking harder by another
1 m/s² than at the last onset (a lead that eases into a hard stop). The leader's future is the
one the traffic model really produces, previewed by running the scenario's traffic against a
ghost truck at that speed bound (the vehicles ahead do not react to the truck, so for the
scripted kinds the preview is exact; for random traffic, whose lane changes do react to the
truck, it is approximate). Full
braking to a stop maximises the gap and the time-to-collision at every instant, so the check is
exact for that start state: :func:`emergency_stop_position` is the braking distance of
:func:`vehicle_models.physics.braking_distance` along time. The minimal deceleration that passes
the same check is stored per case (``required_decel``): a case that needs more than ISO 15622's
3.5 m/s² is survivable only with emergency braking beyond the ACC comfort limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scenarios.sim import traffic_overlaps
from scenarios.spec import Scenario
from scenarios.traffic import Body, build_traffic
from vehicle_models.config import require
from vehicle_models.physics import braking_distance
from vehicle_models.roles import OCCUPANCY_OVERLAP
from vehicle_models.scene import Road, lane_overlap
from vehicle_models.truck import TruckParams

__all__ = [
    "NEAR_MISS_TTC",
    "Criterion",
    "Preview",
    "check_survivable",
    "emergency_stop_position",
    "enters_beside",
    "onsets",
    "preview",
    "required_decel",
]

NEAR_MISS_TTC = 1.0  # s, a minimum time-to-collision below this is a near miss
BRAKE_ONSET = 1.0  # m/s², a leader braking harder than this is an onset of the criterion
PREVIEW_TAIL = 8.0  # s previewed past the scenario's duration (a late onset's stop fits in it)


@dataclass(frozen=True)
class Criterion:
    """Which drawn cases are kept (see the module docstring). SI units."""

    decel: float = TruckParams().max_brake_decel  # m/s², the truck's full braking
    reaction_time: float = 0.05 + TruckParams().dead_time + TruckParams().actuator_lag  # s: a cycle + lag
    margin: float = 2.0  # m, gap left at the closest point
    min_ttc: float = NEAR_MISS_TTC  # s, time-to-collision kept under full braking
    overspeed: float = 0.5  # m/s, the truck is assumed at most this above its set speed
    comfort_decel: float = 3.5  # m/s², ISO 15622's ACC limit above 20 m/s

    def __post_init__(self) -> None:
        for name in ("decel", "comfort_decel"):
            value = getattr(self, name)
            require(math.isfinite(value) and 0 < value <= 12, "Criterion", name, "in (0, 12] m/s²")
        for name in ("reaction_time", "margin", "min_ttc", "overspeed"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, "Criterion", name, "≥ 0")


def emergency_stop_position(t: np.ndarray, v0: float, decel: float, reaction_time: float) -> np.ndarray:
    """Position (m, from 0 at ``t`` = 0) and speed (m/s) of a truck at ``v0`` (m/s) that keeps its
    speed for ``reaction_time`` (s) and then brakes at ``decel`` (m/s²) to a stop; ``t`` ``(T,)`` s.

    Returns a ``(2, T)`` array ``(x, v)``; the final position is
    ``vehicle_models.physics.braking_distance(v0, decel, reaction_time)``.
    """
    t = np.asarray(t, dtype=float)
    tau = np.clip(t - reaction_time, 0.0, v0 / decel)
    x = v0 * np.minimum(t, reaction_time) + v0 * tau - 0.5 * decel * tau * tau
    v = np.where(t <= reaction_time, v0, np.maximum(v0 - decel * tau, 0.0))
    stop = braking_distance(v0, decel, reaction_time)
    x = np.minimum(x, stop)
    return np.vstack((x, v))


@dataclass(frozen=True, eq=False)
class Preview:
    """The traffic of a case previewed against the ghost truck: ``t`` ``(T,)`` s; ``x``, ``v``, ``a``,
    ``occupies`` ``(n, T)`` (front bumper m, m/s, m/s², whether the body overlaps the truck's lane
    by > 0.3 m); ``length`` ``(n,)`` m; ``ghost_x`` ``(T,)`` m and ``ghost_v`` m/s; ``ids`` ``(n,)``;
    ``traffic_collisions``: pairs of traffic vehicles that touched; ``v0`` the truck's initial speed."""

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    occupies: np.ndarray
    length: np.ndarray
    ids: np.ndarray
    ghost_x: np.ndarray
    ghost_v: float
    traffic_collisions: int
    v0: float = math.nan  # m/s, the truck's initial speed (enters_beside)


def preview(scenario: Scenario, criterion: Criterion | None = None, dt: float = 0.05) -> Preview:
    """Run the scenario's traffic (evaluation seed 0) against a ghost truck at the speed bound."""
    crit = criterion or Criterion()
    traffic = build_traffic(scenario, 0)
    road = Road(
        n_lanes=scenario.road.n_lanes,
        lane_width=scenario.road.lane_width,
        speed_limit=scenario.road.speed_limit,
    )
    v_g = max(scenario.ego.speed, scenario.ego.set_speed) + crit.overspeed
    ego_y = (scenario.ego.lane + 0.5) * road.lane_width
    n_steps = int(math.ceil((scenario.duration + PREVIEW_TAIL) / dt))
    n = traffic.n
    xs, ys, vs, acc = (np.empty((n, n_steps + 1)) for _ in range(4))
    seen: set[tuple[int, int]] = set()
    for k in range(n_steps + 1):
        xs[:, k], ys[:, k], vs[:, k], acc[:, k] = traffic.x, traffic.y, traffic.v, traffic.a
        if k == n_steps:
            break
        body = Body(v_g * k * dt, ego_y, v_g, 0.0, 16.5, 2.6, scenario.ego.set_speed)
        traffic.step(dt, body)
        seen |= traffic_overlaps(traffic)
    t = np.arange(n_steps + 1) * dt
    occ = lane_overlap(ys, traffic.width[:, None], scenario.ego.lane, road) > OCCUPANCY_OVERLAP
    return Preview(
        t,
        xs,
        vs,
        acc,
        occ,
        traffic.length.copy(),
        traffic.ids.copy(),
        v_g * t,
        v_g,
        len(seen),
        scenario.ego.speed,
    )


def onsets(pv: Preview) -> list[tuple[int, int, str]]:
    """``(time index, vehicle row, why)`` of every onset of ``pv`` (see the module docstring)."""
    ahead = pv.occupies & (pv.x > pv.ghost_x[None, :])
    gaps = np.where(ahead, pv.x - pv.length[:, None] - pv.ghost_x[None, :], np.inf)
    if gaps.shape[0] == 0:
        return []
    leader = np.where(np.isfinite(gaps.min(axis=0)), gaps.argmin(axis=0), -1)
    out: list[tuple[int, int, str]] = []
    prev = -1
    worst: float | None = None  # the leader's hardest braking (m/s²) since its last onset, None: not braking
    for k, j in enumerate(leader.tolist()):
        if j < 0:
            prev, worst = -1, None
            continue
        decel = float(-pv.a[j, k])
        braking = decel > BRAKE_ONSET
        if j != prev:
            out.append((k, j, "first leader" if k == 0 else "new leader"))
            worst = decel if braking else None
        elif braking and (worst is None or decel > worst + BRAKE_ONSET):
            # the leader starts braking, or brakes harder by another 1 m/s² than when the truck last had
            # cause to react: new information, a new onset
            out.append((k, j, "leader brakes"))
            worst = decel
        elif not braking:
            worst = None
        prev = j
    return out


def check_survivable(
    pv: Preview, criterion: Criterion, decel: float | None = None, extra_reaction: float = 0.0
) -> tuple[bool, float, float]:
    """Whether every onset of ``pv`` is survivable at ``decel`` (default ``criterion.decel``).

    Returns ``(ok, smallest gap m, smallest TTC s)`` over all onsets under full braking.
    """
    b = criterion.decel if decel is None else decel
    t_r = criterion.reaction_time + extra_reaction
    min_gap, min_ttc = math.inf, math.inf
    for k, j, _why in onsets(pv):
        rel_t = pv.t[k:] - pv.t[k]
        truck = emergency_stop_position(rel_t, pv.ghost_v, b, t_r)
        x_truck = pv.ghost_x[k] + truck[0]
        inside = pv.occupies[j, k:]
        if not inside.all():  # the threat counts while it stays in the truck's lane
            inside = np.cumprod(inside).astype(bool)
        gap = (pv.x[j, k:] - pv.length[j] - x_truck)[inside]
        closing = (truck[1] - pv.v[j, k:])[inside]
        with np.errstate(divide="ignore", invalid="ignore"):
            ttc = np.where(closing > 1e-9, gap / np.where(closing > 1e-9, closing, 1.0), np.inf)
        ttc = np.where(gap <= 0, 0.0, ttc)
        if gap.size:
            min_gap = min(min_gap, float(gap.min()))
            min_ttc = min(min_ttc, float(ttc.min()))
    ok = min_gap >= criterion.margin and min_ttc >= criterion.min_ttc and pv.traffic_collisions == 0
    return ok and not enters_beside(pv, criterion), min_gap, min_ttc


def enters_beside(pv: Preview, criterion: Criterion) -> bool:
    """Whether some vehicle moves into the truck's lane beside it: when its body starts to overlap the
    lane it overlaps, longitudinally (with ``criterion.margin``), the body of the ghost truck or of a
    truck that kept its initial speed ``v0``.

    The ghost drives at the speed bound from the start, so a slower car that merges into the space
    the ghost has already left looks harmless — but a truck still at its initial speed (power-limited
    trucks gain speed slowly) is beside it then, and no braking avoids being hit from the side. A
    case where that happens is not one a reasonable controller can be asked to survive."""
    if pv.x.shape[0] == 0:
        return False
    truck_length = TruckParams().length  # the ghost is the default truck
    starts = pv.occupies[:, 1:] & ~pv.occupies[:, :-1]
    rows, cols = np.nonzero(starts)
    for j, k in zip(rows.tolist(), (cols + 1).tolist(), strict=True):
        front, rear = pv.x[j, k], pv.x[j, k] - pv.length[j]
        for truck_front in (pv.ghost_x[k], pv.v0 * pv.t[k]):
            if (
                rear < truck_front + criterion.margin
                and front > truck_front - truck_length - criterion.margin
            ):
                return True
    return False


def required_decel(pv: Preview, criterion: Criterion, extra_reaction: float = 0.0) -> float:
    """The smallest deceleration (m/s², to 0.01) at which every onset is survivable (bisection);
    ``inf`` when even ``criterion.decel`` is not enough."""
    if not check_survivable(pv, criterion, criterion.decel, extra_reaction)[0]:
        return math.inf
    lo, hi = 0.05, criterion.decel
    if check_survivable(pv, criterion, lo, extra_reaction)[0]:
        return lo
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        if check_survivable(pv, criterion, mid, extra_reaction)[0]:
            hi = mid
        else:
            lo = mid
    return hi
