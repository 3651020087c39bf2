"""``levelk-acc stress``: a randomized safety sweep over situations a reasonable controller survives.

Pipeline::

    draw_case(i, seed)         scenario i from numpy.random.default_rng([seed, i]): a cut-in, a braking
       │                       lead, a cut-out revealing a slow or stopped vehicle, or random traffic;
       │                       redrawn until it meets the survivability criterion (below)
       ▼
    scenarios.evaluate         plan_runs / the local, process-pool or Dask dispatch / execute_run with
       │                       the extra metrics of :func:`stress_fields` computed where each run ran
       ▼
    OUT/runs/<case>__<controller>.json   written as each run finishes (--resume skips finished ones)
    OUT/cases.csv                        one row per case × controller (draw parameters + outcome)
    OUT/failures/<case>.toml             every case failed by some controller (a collision, a near
                                         miss, an ISO limit exceedance or an error), as a scenario
                                         file ``levelk-acc evaluate --scenario FILE`` replays exactly
    OUT/stress.json, OUT/summary.md      the criterion, the command, the per-controller table

Case ``i`` depends only on ``(seed, i)``: ``--n 1000`` begins with the cases of ``--n 100``, and a
sweep for one controller in another folder meets the same cases.

Survivability criterion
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

Outcome per run (:func:`stress_fields`): collision (front / rear / side), near miss (minimum TTC to
the true leader below 1 s), fallback cycles, ISO 15622 limit exceedances from the truck's actual
acceleration at the control rate (2 s average deceleration above 3.5 m/s² at ≥ 20 m/s … 5 m/s² at
≤ 5 m/s, 1 s average braking jerk above 2.5 m/s³ … 5 m/s³, linear in between; acceleration above
2 m/s²; limits of :class:`acc_mpc.ComfortLimits`), and the time below ISO's 0.8 s minimum time gap.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scenarios.controllers import CONTROLLER_NAMES
from scenarios.simulator import SimOptions, controller_failed_itself
from scenarios.spec import (
    EgoSpec,
    EventSpec,
    FaultSpec,
    PerceptionConfig,
    RandomTrafficSpec,
    RoadSpec,
    Scenario,
    VehicleSpec,
    write_scenarios,
)
from vehicle_models.config import require
from vehicle_models.physics import braking_distance
from vehicle_models.roles import OCCUPANCY_OVERLAP
from vehicle_models.scene import Road, lane_overlap
from vehicle_models.truck import TruckParams

__all__ = [
    "KINDS",
    "SENSORS",
    "Criterion",
    "StressCase",
    "StressResult",
    "check_survivable",
    "draw_case",
    "draw_cases",
    "draw_cases_parallel",
    "emergency_stop_position",
    "iso_metrics",
    "preview",
    "run_stress",
    "stress_fields",
]

KINDS: tuple[str, ...] = ("cut-in", "lead-brake", "cut-out", "traffic")
KIND_WEIGHTS = (0.3, 0.25, 0.2, 0.25)
NEAR_MISS_TTC = 1.0  # s, a minimum time-to-collision below this is a near miss
BRAKE_ONSET = 1.0  # m/s², a leader braking harder than this is an onset of the criterion
EGO_LANE = 1
N_LANES = 3
LANE_WIDTH = 3.7  # m
SPEED_LIMIT = 27.0  # m/s
PREVIEW_TAIL = 8.0  # s previewed past the scenario's duration (a late onset's stop fits in it)
MAX_ATTEMPTS = 200

# Realistic sensor noise (σ, SI), the `realistic` sensor of --sensor (docs/reliability.md):
# long-range automotive radar range and range-rate accuracy of the order of 0.1–0.4 m and 0.1 m/s
# (datasheet figures such as Continental ARS 408-21), lateral position from radar azimuth / camera
# fusion about 0.2–0.3 m at 50–100 m, acceleration (differentiated, filtered) about 0.3 m/s²; one
# cycle of latency for the object fusion.
REALISTIC_SENSOR = PerceptionConfig(
    position_noise=0.25,
    lateral_noise=0.2,
    speed_noise=0.15,
    accel_noise=0.3,
    lateral_speed_noise=0.1,
    latency_cycles=1,
)
SENSORS: dict[str, PerceptionConfig | None] = {"ideal": None, "realistic": REALISTIC_SENSOR}


# ------------------------------------------------------------------------------------------------
# the survivability criterion
# ------------------------------------------------------------------------------------------------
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
    from scenarios.simulator import _traffic_overlaps
    from scenarios.traffic import Body, build_traffic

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
        seen |= _traffic_overlaps(traffic)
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


def _onsets(pv: Preview) -> list[tuple[int, int, str]]:
    """``(time index, vehicle row, why)`` of every onset (see the module docstring)."""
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
    for k, j, _why in _onsets(pv):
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


# ------------------------------------------------------------------------------------------------
# drawing cases
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StressCase:
    """One drawn case: its scenario, kind, draw parameters and criterion figures."""

    index: int
    kind: str
    scenario: Scenario
    params: Mapping[str, float | int | str]
    required_decel: float  # m/s², minimal full-braking deceleration that survives every onset
    best_min_gap: float  # m, smallest gap under full braking at the truck's limit
    best_min_ttc: float  # s, smallest TTC under full braking at the truck's limit
    attempts: int  # draws until one met the criterion

    @property
    def comfort_survivable(self) -> bool:
        """Survivable within ISO 15622's 3.5 m/s² (no emergency braking needed)."""
        return self.required_decel <= Criterion().comfort_decel


def _car(rng: np.random.Generator) -> tuple[float, float]:
    """(length, width) m: mostly cars, sometimes a van or a truck."""
    u = rng.uniform()
    if u < 0.8:
        return 4.5, 1.8
    if u < 0.93:
        return 7.0, 2.2
    return 16.5, 2.6


def _r(value: float, nd: int = 2) -> float:
    return round(float(value), nd)


def _draw_kind(kind: str, rng: np.random.Generator, v0: float) -> tuple[dict, list, list, dict]:
    """Traffic of one kind: (scenario extras, vehicles, events, parameters)."""
    vehicles: list[VehicleSpec] = []
    events: list[EventSpec] = []
    extra: dict[str, Any] = {}
    p: dict[str, float | int | str] = {}
    side = int(rng.choice([0, 2]))
    if kind == "cut-in":
        if rng.uniform() < 0.5:  # a lead far ahead in the truck's lane
            v_lead = _r(v0 + rng.uniform(-2.0, 1.0))
            vehicles.append(
                VehicleSpec(id=1, lane=EGO_LANE, x=_r(rng.uniform(70, 150)), v=v_lead, lane_changes=False)
            )
        length, width = _car(rng)
        v_c = _r(max(3.0, v0 + rng.uniform(-8.0, 4.0)))
        x_c = _r(rng.uniform(0.0, 60.0) + length)
        t_c = _r(rng.uniform(1.0, 5.0))
        dur = _r(rng.uniform(2.0, 5.0))
        vehicles.append(
            VehicleSpec(
                id=2,
                lane=side,
                x=x_c,
                v=v_c,
                length=length,
                width=width,
                desired_speed=v_c,
                lane_changes=False,
            )
        )
        events.append(
            EventSpec(
                time=t_c,
                vehicle=2,
                kind="lane_change",
                direction="left" if side == 0 else "right",
                duration=dur,
            )
        )
        p.update(cutter_x=x_c, cutter_v=v_c, cutter_length=length, cut_time=t_c, cut_duration=dur)
        if rng.uniform() < 0.35:  # and brakes once in
            t_b = _r(t_c + dur * rng.uniform(0.5, 1.2))
            decel, bdur = _r(rng.uniform(1.5, 6.0)), _r(rng.uniform(1.0, 4.0))
            events.append(EventSpec(time=t_b, vehicle=2, kind="brake", decel=decel, duration=bdur))
            p.update(brake_time=t_b, brake_decel=decel, brake_duration=bdur)
        extra["duration"] = t_c + dur + 10.0
    elif kind == "lead-brake":
        length, width = _car(rng)
        v_l = _r(max(5.0, v0 + rng.uniform(-1.5, 0.5)))
        gap = _r(rng.uniform(0.9, 3.0) * v0)
        t_b = _r(rng.uniform(2.0, 6.0))
        decel = _r(rng.uniform(1.5, 8.0))
        to_stop = rng.uniform() < 0.3
        bdur = _r(v_l / decel + 2.0) if to_stop else _r(rng.uniform(1.0, 6.0))
        vehicles.append(
            VehicleSpec(
                id=1, lane=EGO_LANE, x=_r(gap + length), v=v_l, length=length, width=width, lane_changes=False
            )
        )
        events.append(EventSpec(time=t_b, vehicle=1, kind="brake", decel=decel, duration=bdur))
        if to_stop:  # and stays stopped
            events.append(EventSpec(time=t_b, vehicle=1, kind="speed", target_speed=0.0, rate=decel))
        if rng.uniform() < 0.35:  # a car ahead of the lead brakes first (the lead reacts as IDM does)
            d2, t2 = _r(rng.uniform(1.5, 7.0)), _r(max(0.5, t_b - rng.uniform(0.5, 2.0)))
            vehicles.append(
                VehicleSpec(
                    id=3,
                    lane=EGO_LANE,
                    x=_r(gap + length + rng.uniform(25.0, 45.0) + 4.5),
                    v=v_l,
                    lane_changes=False,
                )
            )
            events.append(
                EventSpec(time=t2, vehicle=3, kind="brake", decel=d2, duration=_r(rng.uniform(1.0, 4.0)))
            )
            p.update(front_brake_time=t2, front_brake_decel=d2)
        p.update(
            lead_gap=gap,
            lead_v=v_l,
            brake_time=t_b,
            brake_decel=decel,
            brake_duration=bdur,
            to_stop=int(to_stop),
        )
        extra["duration"] = t_b + bdur + 8.0
    elif kind == "cut-out":
        v_l = _r(v0)
        gap = _r(rng.uniform(1.0, 2.5) * v0)
        stopped = rng.uniform() < 0.4
        v_s = 0.0 if stopped else _r(rng.uniform(3.0, max(3.5, v0 - 4.0)))
        d_obst = _r(rng.uniform(90.0, 190.0))
        t_o, dur = _r(rng.uniform(0.5, 4.0)), _r(rng.uniform(2.0, 4.0))
        length, width = _car(rng)
        # the lead plans to change lanes rather than brake for the obstacle: IDM with a large
        # comfortable deceleration (it keeps its speed until it leaves)
        vehicles.append(
            VehicleSpec(
                id=1, lane=EGO_LANE, x=_r(gap + 4.5), v=v_l, a_max=2.0, b_comf=9.0, lane_changes=False
            )
        )
        vehicles.append(
            VehicleSpec(
                id=2,
                lane=EGO_LANE,
                x=_r(gap + 4.5 + d_obst + length),
                v=v_s,
                length=length,
                width=width,
                desired_speed=max(v_s, 0.1),
                lane_changes=False,
            )
        )
        events.append(
            EventSpec(
                time=t_o,
                vehicle=1,
                kind="lane_change",
                direction="left" if side == 2 else "right",
                duration=dur,
            )
        )
        p.update(
            lead_gap=gap, obstacle_distance=d_obst, obstacle_v=v_s, cut_out_time=t_o, cut_out_duration=dur
        )
        extra["duration"] = t_o + dur + (v0 - v_s) / 2.0 + 6.0
    else:  # random traffic
        n_veh = int(rng.integers(4, 13))
        mixes = ((1.0, 0.0, 0.0, 0.0), (0.5, 0.2, 0.15, 0.15), (0.25, 0.25, 0.25, 0.25))
        mix = mixes[int(rng.integers(0, len(mixes)))]
        extra["random_traffic"] = RandomTrafficSpec(
            n_vehicles=n_veh,
            ahead=200.0,
            behind=100.0,
            speed_mean=_r(v0 + rng.uniform(-3.0, 1.0)),
            level_mix=mix,
        )
        p.update(n_vehicles=n_veh, level_mix=",".join(f"{w:g}" for w in mix))
        extra["duration"] = 30.0
    return extra, vehicles, events, p


def _draw_faults(rng: np.random.Generator, duration: float) -> tuple[tuple[FaultSpec, ...], float]:
    """A few random faults over the case (``--faults``) and the longest time they can blind the
    controller (added to the criterion's reaction time)."""
    kinds = (
        "dropout",
        "nan",
        "absurd",
        "latency",
        "solver_failure",
        "solver_random_failure",
        "solver_timeout",
        "controller_error",
        "controller_timeout",
    )
    out: list[FaultSpec] = []
    blind = 0.0
    for _ in range(int(rng.integers(1, 4))):
        kind = str(rng.choice(kinds))
        start = _r(rng.uniform(0.5, max(1.0, duration - 3.0)))
        length = _r(rng.uniform(0.2, 1.0))
        value, fld = 0.0, "v"
        if kind == "latency":
            value = float(rng.integers(1, 5))
            blind = max(blind, value * 0.05)
        elif kind == "absurd":
            fld = str(rng.choice(["x", "v", "a"]))
            value = {"x": 1e4, "v": 500.0, "a": -80.0}[fld]
            blind = max(blind, length)
        elif kind == "nan":
            fld = str(rng.choice(["x", "y", "v", "a", "vy"]))
            blind = max(blind, length)
        elif kind == "solver_random_failure":
            value = _r(rng.uniform(0.1, 0.5))
            blind = max(blind, length)
        elif kind == "solver_timeout":
            value = 0.001  # ms: every solve in the window runs out of time
            blind = max(blind, length)
        else:
            blind = max(blind, length)
        out.append(FaultSpec(kind=kind, start=start, end=_r(start + length), field=fld, value=value))
    return tuple(out), blind


def draw_case(
    index: int,
    seed: int = 0,
    *,
    criterion: Criterion | None = None,
    sensor: str = "ideal",
    faults: bool = False,
) -> StressCase:
    """Case ``index`` of the sweep with seed ``seed`` (see the module docstring)."""
    crit = criterion or Criterion()
    if sensor not in SENSORS:
        raise ValueError(f"--sensor must be one of {', '.join(SENSORS)}, got {sensor!r}")
    rng = np.random.default_rng([int(seed), int(index), 0x57E55])
    kind = str(rng.choice(KINDS, p=KIND_WEIGHTS))
    perception = SENSORS[sensor]
    latency = 0.05 * (perception.latency_cycles if perception is not None else 0)
    for attempt in range(1, MAX_ATTEMPTS + 1):
        v0 = _r(rng.uniform(16.0, 26.0))
        extra, vehicles, events, params = _draw_kind(kind, rng, v0)
        duration = _r(min(extra.pop("duration"), 60.0), 1)
        fault_specs, blind = _draw_faults(rng, duration) if faults else ((), 0.0)
        try:
            sc = Scenario(
                title=f"stress {index:04d} {kind}",
                description="",
                distance=50_000.0,  # the run ends at `duration`: there is no fuel window in a stress case
                duration=duration,
                road=RoadSpec(n_lanes=N_LANES, lane_width=LANE_WIDTH, speed_limit=SPEED_LIMIT),
                ego=EgoSpec(lane=EGO_LANE, speed=v0, set_speed=v0),
                vehicles=tuple(vehicles),
                events=tuple(events),
                seed=int(rng.integers(0, 2**31 - 1)),
                tags=("stress", kind),
                faults=fault_specs,
                perception=perception,
                **extra,
            )
        except ValueError:
            continue  # an impossible placement (bodies overlapping at t = 0): draw again
        pv = preview(sc, crit)
        extra_reaction = latency + blind
        ok, gap, ttc = check_survivable(pv, crit, extra_reaction=extra_reaction)
        if not ok:
            continue
        need = required_decel(pv, crit, extra_reaction)
        comfort = need <= crit.comfort_decel
        params = {"v0": v0, **params, "faults": ";".join(f.kind for f in fault_specs)}
        text = ", ".join(f"{k}={v}" for k, v in params.items() if v != "")
        sc = sc.with_(
            description=(
                f"Stress case {index} of seed {seed} ({kind}; {text}). Survivable by full braking: "
                f"needs {need:.2f} m/s² after a {crit.reaction_time + extra_reaction:.2f} s reaction, "
                f"keeps {gap:.1f} m and TTC {min(ttc, 99.0):.2f} s at {crit.decel:g} m/s²."
            ),
            tags=("stress", kind, "comfort-survivable" if comfort else "needs-emergency-braking"),
        )
        return StressCase(index, kind, sc, params, need, gap, ttc, attempt)
    raise RuntimeError(
        f"stress case {index} (seed {seed}, {kind}): no survivable draw in {MAX_ATTEMPTS} tries"
    )


def draw_cases(n: int, seed: int = 0, **kwargs: Any) -> list[StressCase]:
    """Cases ``0 … n−1`` (see :func:`draw_case`)."""
    return [draw_case(i, seed, **kwargs) for i in range(n)]


# ------------------------------------------------------------------------------------------------
# outcome of a run
# ------------------------------------------------------------------------------------------------
def _moving_mean(values: np.ndarray, window: int) -> np.ndarray:
    if values.size < window or window < 1:
        return np.empty(0)
    c = np.concatenate(([0.0], np.cumsum(values)))
    return (c[window:] - c[:-window]) / window


def iso_metrics(t: np.ndarray, v: np.ndarray, a: np.ndarray) -> dict[str, float | bool]:
    """ISO 15622 limit checks on a run's actual motion (``(N,)`` s, m/s, m/s² at the control rate).

    ``iso_decel_2s_mps2``: the largest 2 s average deceleration; ``iso_decel_excess_mps2``: the
    largest amount by which it exceeds the speed-dependent limit (≤ 0 when within it);
    ``iso_jerk_1s_mps3`` / ``iso_jerk_excess_mps3``: the same for the 1 s average braking jerk (the
    rate at which the deceleration grows); ``iso_accel_mps2``: the largest 2 s average acceleration
    (limit 2 m/s²); ``iso_decel_exceeded``, ``iso_jerk_exceeded``, ``iso_accel_exceeded``.
    """
    from acc_mpc.config import ComfortLimits

    lim = ComfortLimits()
    t, v, a = (np.asarray(arr, dtype=float) for arr in (t, v, a))
    ok = np.isfinite(a) & np.isfinite(v)
    t, v, a = t[ok], v[ok], a[ok]
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.05
    speeds = (lim.low_speed, lim.high_speed)
    w2, w1 = max(1, int(round(2.0 / dt))), max(1, int(round(1.0 / dt)))
    out: dict[str, float | bool] = {}
    a2, v2 = _moving_mean(a, w2), _moving_mean(v, w2)
    if a2.size:
        decel_limit = np.interp(v2, speeds, (lim.decel_low_speed, lim.decel_high_speed))
        out["iso_decel_2s_mps2"] = float(max(0.0, -a2.min()))
        out["iso_decel_excess_mps2"] = float(np.max(-a2 - decel_limit))
        out["iso_accel_mps2"] = float(max(0.0, a2.max()))
    else:
        out.update(iso_decel_2s_mps2=math.nan, iso_decel_excess_mps2=math.nan, iso_accel_mps2=math.nan)
    if a.size > w1:
        jerk = -(a[w1:] - a[:-w1]) / (w1 * dt)  # > 0: braking harder
        v1 = 0.5 * (v[w1:] + v[:-w1])
        jerk_limit = np.interp(v1, speeds, (lim.jerk_low_speed, lim.jerk_high_speed))
        out["iso_jerk_1s_mps3"] = float(max(0.0, jerk.max()))
        out["iso_jerk_excess_mps3"] = float(np.max(jerk - jerk_limit))
    else:
        out.update(iso_jerk_1s_mps3=math.nan, iso_jerk_excess_mps3=math.nan)
    out["iso_decel_exceeded"] = bool(out["iso_decel_excess_mps2"] > 1e-9)
    out["iso_jerk_exceeded"] = bool(out["iso_jerk_excess_mps3"] > 1e-9)
    out["iso_accel_exceeded"] = bool(out["iso_accel_mps2"] > lim.max_accel + 1e-9)
    return out


def stress_fields(result: Any) -> dict[str, Any]:
    """Extra row fields of a stress run (the ``post`` hook of :func:`scenarios.evaluate.execute_run`,
    computed where the run ran, on the full-rate series)."""
    s = result.series
    out: dict[str, Any] = dict(iso_metrics(s["t"], s["v"], s["a"]))
    m = result.metrics
    ttc = float(m.get("min_ttc_s", math.inf))
    out["near_miss"] = bool(ttc < NEAR_MISS_TTC)
    out["fallback_runs"] = bool(np.any(np.asarray(s["fallback"], dtype=bool)))
    # the controller itself failed (raised, or returned no Command: a bug; the simulator braked in
    # its place), not an injected fault
    out["controller_failed"] = any(controller_failed_itself(f) for f in result.faults)
    return out


# ------------------------------------------------------------------------------------------------
# the sweep
# ------------------------------------------------------------------------------------------------
CASE_COLUMNS = (
    "index",
    "kind",
    "controller",
    "status",
    "outcome",
    "error",
    "collision",
    "collision_kind",
    "collision_time_s",
    "near_miss",
    "min_gap_m",
    "min_ttc_s",
    "time_below_0p8s_gap_s",
    "peak_decel_mps2",
    "iso_decel_2s_mps2",
    "iso_jerk_1s_mps3",
    "iso_accel_mps2",
    "iso_decel_exceeded",
    "iso_jerk_exceeded",
    "iso_accel_exceeded",
    "fallbacks",
    "fallback_runs",
    "controller_failed",
    "faults",
    "fault_kinds",
    "required_decel",
    "best_min_ttc_s",
    "comfort_survivable",
    "params",
    "key",
)


def outcome(row: Mapping[str, Any]) -> str:
    """``error``, ``collision``, ``near-miss``, ``iso`` (a limit exceeded) or ``ok``."""
    if row.get("status") == "error":
        return "error"
    if bool(row.get("collision")):
        return "collision"
    if bool(row.get("near_miss")):
        return "near-miss"
    if any(bool(row.get(k)) for k in ("iso_decel_exceeded", "iso_jerk_exceeded", "iso_accel_exceeded")):
        return "iso"
    return "ok"


@dataclass(frozen=True)
class StressResult:
    """What :func:`run_stress` wrote: the case rows, the per-controller table, the files."""

    rows: list[dict[str, Any]]
    table: dict[str, dict[str, Any]]
    cases: list[StressCase]
    out_dir: Path
    failures: list[Path] = field(default_factory=list)
    ran: int = 0
    skipped: int = 0


def _as_bool(value: Any) -> bool:
    if isinstance(value, str):
        return value.lower() == "true"
    return (
        bool(value) if value is not None and not (isinstance(value, float) and math.isnan(value)) else False
    )


def summarise_stress(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """Per-controller table: runs, errors, collisions (by kind), near misses, fallbacks, ISO
    exceedances (all cases, and among the cases survivable within 3.5 m/s²), minimum gap and TTC."""
    table: dict[str, dict[str, Any]] = {}
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]
        ran = [r for r in mine if r.get("status") != "error"]
        comfort = [r for r in ran if _as_bool(r.get("comfort_survivable"))]

        def count(rs: Sequence[Mapping[str, Any]], key: str) -> int:
            return sum(1 for r in rs if _as_bool(r.get(key)))

        kinds: dict[str, int] = {}
        for r in ran:
            if _as_bool(r.get("collision")):
                kinds[str(r.get("collision_kind"))] = kinds.get(str(r.get("collision_kind")), 0) + 1
        gaps = [float(r["min_gap_m"]) for r in ran if _finite(r.get("min_gap_m"))]
        ttcs = [
            float(r["min_ttc_s"]) for r in ran if r.get("min_ttc_s") is not None and not _nan(r["min_ttc_s"])
        ]
        table[c] = {
            "runs": len(mine),
            "errors": len(mine) - len(ran),
            "collisions": count(ran, "collision"),
            "collision_kinds": kinds,
            "near_misses": count(ran, "near_miss"),
            "fallback_runs": count(ran, "fallback_runs"),
            "controller_failed_runs": count(ran, "controller_failed"),
            "fallback_cycles": int(sum(int(float(r.get("fallbacks") or 0)) for r in ran)),
            "iso_decel_exceeded": count(ran, "iso_decel_exceeded"),
            "iso_jerk_exceeded": count(ran, "iso_jerk_exceeded"),
            "iso_accel_exceeded": count(ran, "iso_accel_exceeded"),
            "comfort_cases": len(comfort),
            "iso_decel_exceeded_comfort_cases": count(comfort, "iso_decel_exceeded"),
            "min_gap_m": min(gaps) if gaps else math.nan,
            "min_ttc_s": min(ttcs) if ttcs else math.nan,
            "time_below_0p8s_gap_s": float(
                sum(float(r["time_below_0p8s_gap_s"]) for r in ran if _finite(r.get("time_below_0p8s_gap_s")))
            ),
        }
    return table


def _finite(value: Any) -> bool:
    try:
        return value is not None and math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _nan(value: Any) -> bool:
    try:
        return math.isnan(float(value))
    except (TypeError, ValueError):
        return True


def table_markdown(table: Mapping[str, Mapping[str, Any]]) -> str:
    """The per-controller table as Markdown."""
    head = (
        "| controller | runs | errors | collisions | near misses (TTC < 1 s) | runs with fallbacks "
        "(cycles) | runs where the controller itself failed | ISO decel > limit (2 s avg) | "
        "ISO decel > limit, comfort-survivable cases | "
        "ISO jerk > limit (1 s avg) | accel > 2 m/s² | min gap m | min TTC s |"
    )
    lines = [head, "|" + "---|" * 13]
    for c, e in table.items():
        kinds = ", ".join(f"{k} {v}" for k, v in sorted(e["collision_kinds"].items()))
        coll = f"{e['collisions']}" + (f" ({kinds})" if kinds else "")
        lines.append(
            f"| {c} | {e['runs']} | {e['errors']} | {coll} | {e['near_misses']} | "
            f"{e['fallback_runs']} ({e['fallback_cycles']}) | {e.get('controller_failed_runs', 0)} | "
            f"{e['iso_decel_exceeded']} | "
            f"{e['iso_decel_exceeded_comfort_cases']} of {e['comfort_cases']} | {e['iso_jerk_exceeded']} | "
            f"{e['iso_accel_exceeded']} | {_fmt(e['min_gap_m'], 1)} | {_fmt(e['min_ttc_s'], 2)} |"
        )
    return "\n".join(lines)


def _fmt(value: Any, nd: int) -> str:
    if not _finite(value):
        return "–" if _nan(value) else "∞"
    return f"{float(value):.{nd}f}"


def _case_row(case: StressCase, row: Mapping[str, Any]) -> dict[str, Any]:
    out = {k: row.get(k, "") for k in CASE_COLUMNS}
    out.update(
        index=case.index,
        kind=case.kind,
        outcome=outcome(row),
        required_decel=case.required_decel,
        best_min_ttc_s=case.best_min_ttc,
        comfort_survivable=case.comfort_survivable,
        params=";".join(f"{k}={v}" for k, v in case.params.items()),
    )
    return out


def _write_cases_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    from scenarios.evaluate import write_csv

    write_csv(path, sorted(rows, key=lambda r: (int(r["index"]), str(r["controller"]))), CASE_COLUMNS)


def parse_stress_controllers(text: str) -> tuple[str, ...]:
    """``"cth,mpc-levelk"`` → names, checked (no baseline is added: a stress sweep compares none)."""
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    unknown = [n for n in names if n not in CONTROLLER_NAMES]
    if unknown:
        raise ValueError(f"--controllers: unknown {', '.join(unknown)}; known: {', '.join(CONTROLLER_NAMES)}")
    if not names:
        raise ValueError("--controllers: give at least one controller")
    return names


def run_stress(
    n: int,
    seed: int,
    controllers: Sequence[str],
    out_dir: str | Path,
    *,
    workers: int = 1,
    resume: bool = False,
    backend: str = "local",
    scheduler: str | None = None,
    model: str | None = None,
    sensor: str = "ideal",
    faults: bool = False,
    criterion: Criterion | None = None,
    factory: Callable[[Any], Any] | None = None,
    progress: bool = False,
    command: str = "",
    start: int = 0,
    simulator: str = "project",
    controller_options: Mapping[str, Mapping[str, Any]] | None = None,
) -> StressResult:
    """Draw cases ``start … start+n−1`` and run every controller through each (see the module
    docstring), in the project's simulator or (``simulator="sumo"``, issue 8) in SUMO. Prints
    nothing except the optional tqdm progress bar (stderr). ``controller_options``: per controller,
    options other than its defaults (``--set``; written into ``stress.json``)."""
    from scenarios.evaluate import RUNS_DIR, _atomic_json, _dispatch, finished_run, plan_runs

    if n < 1:
        raise ValueError(f"--n must be at least 1, got {n}")
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    if backend not in ("local", "dask"):
        raise ValueError(f"--backend must be 'local' or 'dask', got {backend!r}")
    if simulator == "sumo":
        from scenarios.sumo import require_sumo

        require_sumo()  # before drawing: without SUMO say how to install it, at once
    from scenarios.report import provenance, utc_now

    # the code that runs is the code at the start: record it then (the tree may change during a sweep)
    prov = provenance(model=model, seed=seed, extra={"command": command})
    controllers = list(controllers)
    crit = criterion or Criterion()
    wall0 = _time.perf_counter()
    cases = draw_cases_parallel(
        range(start, start + n), seed, crit, sensor, faults, workers if backend == "local" else 1, progress
    )
    draw_s = _time.perf_counter() - wall0
    by_title = {c.scenario.title: c for c in cases}
    out = Path(out_dir)
    runs_dir = out / RUNS_DIR
    if runs_dir.exists() and not resume:
        shutil.rmtree(runs_dir)
    fail_dir = out / "failures"
    if fail_dir.exists() and not resume:
        shutil.rmtree(fail_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    # evaluation seed 0: `levelk-acc evaluate --scenario FILE` (default --seed 0) replays a case exactly
    specs = plan_runs(
        [c.scenario for c in cases],
        controllers,
        seed=0,
        options=SimOptions(),
        model=model,
        controller_options=controller_options,
        simulator=simulator,
    )
    rows: dict[str, dict[str, Any]] = {}
    todo = []
    for spec in specs:
        existing = finished_run(runs_dir, spec) if resume else None
        if existing is not None:
            rows[spec.key] = _case_row(by_title[spec.scenario.title], existing["row"])
            continue
        todo.append(spec)
    skipped = len(rows)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=skipped, desc="stress", unit="run", dynamic_ncols=True)
    ran = 0
    results = _dispatch(
        todo, backend=backend, workers=workers, scheduler=scheduler, factory=factory, post=stress_fields
    )
    try:
        for result in results:
            row = result["row"]
            case = by_title[row["scenario"]]
            verdict = outcome(row)
            if verdict == "ok":  # a passing run keeps its row; the series of failures are kept for study
                result = {**result, "series": {}, "timing": {}}
            _atomic_json(runs_dir / f"{result['key']}.json", result)
            rows[result["key"]] = _case_row(case, row)
            ran += 1
            if ran % 25 == 0:
                _write_cases_csv(out / "cases.csv", list(rows.values()))
            if bar is not None:
                bar.set_postfix_str(f"{row['controller']} · case {case.index} · {verdict}")
                bar.update(1)
    finally:
        results.close()  # an interrupted sweep stops its workers now; finished runs are on disk
        if bar is not None:
            bar.close()
    all_rows = list(rows.values())
    _write_cases_csv(out / "cases.csv", all_rows)
    table = summarise_stress(all_rows, controllers)
    failures = _write_failures(fail_dir, cases, all_rows)
    doc = {
        "command": command,
        "n": n,
        "start": start,
        "seed": seed,
        "sensor": sensor,
        "faults": faults,
        "simulator": simulator,
        "criterion": {k: getattr(crit, k) for k in crit.__dataclass_fields__},
        "controllers": controllers,
        "controller_options": {k: dict(v) for k, v in (controller_options or {}).items()},
        "runs_planned": len(specs),
        "runs_finished": len(all_rows),
        "draw_wall_s": draw_s,
        "wall_s": _time.perf_counter() - wall0,
        "kinds": {k: sum(1 for c in cases if c.kind == k) for k in KINDS},
        "comfort_survivable_cases": sum(1 for c in cases if c.comfort_survivable),
        "draw_attempts": sum(c.attempts for c in cases),
        "table": table,
        "failures": [str(p.relative_to(out)) for p in failures],
    }
    doc["provenance"] = {**prov, "finished_utc": utc_now()}
    _atomic_json(out / "stress.json", doc)
    (out / "summary.md").write_text(summary_markdown(doc), encoding="utf-8")
    return StressResult(all_rows, table, cases, out, failures, ran, skipped)


def draw_cases_parallel(
    indices: Sequence[int],
    seed: int,
    criterion: Criterion,
    sensor: str,
    faults: bool,
    workers: int = 1,
    progress: bool = False,
) -> list[StressCase]:
    """:func:`draw_case` for each index, in ``workers`` spawned processes when more than one (a case
    depends only on ``(seed, i)``, so the cases are the same whoever draws them; drawing checks the
    survivability criterion on previewed traffic, about 0.1–1 s a case)."""
    import functools

    draw = functools.partial(draw_case, seed=seed, criterion=criterion, sensor=sensor, faults=faults)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(indices), desc="drawing cases", unit="case", dynamic_ncols=True)
    try:
        if workers <= 1 or len(indices) < 2 * workers:
            out = []
            for i in indices:
                out.append(draw(i))
                if bar is not None:
                    bar.update(1)
            return out
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            out = []
            for case in pool.map(draw, indices, chunksize=4):
                out.append(case)
                if bar is not None:
                    bar.update(1)
            return out
    finally:
        if bar is not None:
            bar.close()


def _write_failures(
    folder: Path, cases: Sequence[StressCase], rows: Sequence[Mapping[str, Any]]
) -> list[Path]:
    """One scenario file per case that some controller failed, and ``index.csv`` saying who failed how."""
    failing: dict[int, list[tuple[str, str]]] = {}
    for r in rows:
        verdict = str(r["outcome"])
        if verdict != "ok":
            failing.setdefault(int(r["index"]), []).append((str(r["controller"]), verdict))
    if not failing:
        return []
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    index_rows = []
    for case in cases:
        if case.index not in failing:
            continue
        path = write_scenarios(folder / f"{case.scenario.slug}.toml", [case.scenario])
        paths.append(path)
        for controller, verdict in sorted(failing[case.index]):
            index_rows.append(
                {
                    "index": case.index,
                    "kind": case.kind,
                    "controller": controller,
                    "outcome": verdict,
                    "file": path.name,
                }
            )
    with (folder / "index.csv").open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=["index", "kind", "controller", "outcome", "file"])
        writer.writeheader()
        writer.writerows(index_rows)
    return paths


def summary_markdown(doc: Mapping[str, Any]) -> str:
    """The sweep's summary page (criterion, command, table)."""
    crit = doc["criterion"]
    lines = [
        "# Stress sweep",
        "",
        f"Command: `{doc['command']}`" if doc.get("command") else "",
        "",
        f"{doc['n']} cases (seed {doc['seed']}, sensor {doc['sensor']}, "
        f"faults {'on' if doc['faults'] else 'off'}, simulator {doc.get('simulator', 'project')}): "
        + ", ".join(f"{k} {v}" for k, v in doc["kinds"].items())
        + f"; {doc['comfort_survivable_cases']} survivable within {crit['comfort_decel']} m/s². "
        f"{doc['runs_finished']} of {doc['runs_planned']} runs finished.",
        "",
        f"Criterion: full braking at {crit['decel']} m/s² after {crit['reaction_time']:.2f} s keeps "
        f"≥ {crit['margin']} m and TTC ≥ {crit['min_ttc']} s at every onset.",
        "",
        table_markdown(doc["table"]),
        "",
        f"Failing cases written: {len(doc['failures'])} (failures/index.csv).",
        "",
    ]
    return "\n".join(lines)


def stress_command(args: Any, command: str = "") -> StressResult:
    """``levelk-acc stress`` from parsed arguments (see scenarios.cli)."""
    from scenarios.evaluate import parse_controller_options, resolve_model

    controllers = parse_stress_controllers(args.controllers)
    controller_options = parse_controller_options(getattr(args, "set", []) or [], controllers)
    model, _source = resolve_model(args, controllers)
    return run_stress(
        args.n,
        args.seed,
        controllers,
        args.out,
        workers=args.workers,
        resume=args.resume,
        backend=args.backend,
        scheduler=args.scheduler,
        model=model,
        sensor=args.sensor,
        faults=args.faults,
        progress=not args.no_progress,
        command=command,
        start=args.start,
        simulator=getattr(args, "simulator", "project"),
        controller_options=controller_options,
    )


def read_stress(out_dir: str | Path) -> dict[str, Any]:
    """The ``stress.json`` of a finished sweep."""
    return json.loads((Path(out_dir) / "stress.json").read_text(encoding="utf-8"))
