"""Simulated traffic around the truck: human driver models, level-k drivers and scripted events.

Drivers
    ``idm`` — IDM car following (:func:`vehicle_models.drivers.idm_acceleration`) with per-driver
    parameters, MOBIL lane changing (:func:`vehicle_models.drivers.mobil_incentive`) evaluated every
    :attr:`TrafficConfig.mobil_period` s (staggered per vehicle) with a minimum interval between a
    driver's lane changes; lane changes follow the quintic lateral profile over a per-driver
    duration. ``level0/1/2`` — a level-k driver with that *true* level: every decision interval it
    asks a :class:`LevelKPolicy` (the level-k game of :mod:`prediction`, see :func:`levelk_policy`)
    for its maneuver and executes it with the maneuver models of :mod:`vehicle_models.maneuvers`
    (the seed's car-following law ± the accelerate/decelerate shift, quintic lane changes). A
    level-k driver also brakes as IDM would when IDM asks for more than its comfortable
    deceleration: humans of every level avoid rear-ending.

Who follows whom
    A vehicle is a leader in every lane its body overlaps by more than
    :data:`vehicle_models.roles.OCCUPANCY_OVERLAP` (a car straddling the marking is followed from
    both lanes). A vehicle that is changing lanes follows the more demanding of its current and its
    target lane's leaders. The truck is a body in this world: traffic follows it, and MOBIL checks
    the truck's braking when a car cuts in ahead of it (with a plain IDM model of the truck).

Scripted events (:class:`scenarios.suite.EventSpec`)
    ``brake`` forces a deceleration for a while, ``speed`` ramps the desired speed, ``lane_change``
    forces a lane change whatever the gaps. Vehicles with scripted lane changes do no MOBIL changes.
    Events are triggered by time only, never by the truck's state, so every controller meets the
    same events and the oracle's future of a scripted vehicle is exact.

Determinism
    Everything is a function of the initial state, the seed and the truck's trajectory; there is no
    randomness during a run (the driver parameters are drawn once). :meth:`Traffic.clone` copies
    the whole state so the simulator can roll the world forward for the oracle.

Units: SI (m, s, m/s, m/s²). Positions are front bumpers on the road's axis, lateral positions
centres from the right edge (vehicle_models.scene).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from scenarios.suite import EGO_ID, EventSpec, MergeSpec, ReplaySpec, Scenario, scenario_road
from vehicle_models.config import require
from vehicle_models.drivers import IDMParams, MOBILParams, sample_drivers
from vehicle_models.maneuvers import MANEUVER_LABELS, CarFollowingParams, ManeuverParams
from vehicle_models.roles import OCCUPANCY_OVERLAP
from vehicle_models.scene import Road, Scene, VehicleState

__all__ = [
    "Body",
    "LevelKPolicy",
    "Traffic",
    "TrafficConfig",
    "build_traffic",
    "levelk_policy",
]

IDM_DELTA = 4.0  # –, IDM free-road exponent (REFERENCES)
IDM_B_MAX = 8.0  # m/s², physical braking limit of a car
TRUCK_LENGTH = 16.5  # m, a truck in random traffic
TRUCK_WIDTH = 2.6  # m
TRUCK_MAX_SPEED = 25.0  # m/s, trucks in random traffic are limited to 90 km/h
LEVEL_OF_KIND = {"idm": -1, "level0": 0, "level1": 1, "level2": 2}
REPLAY_KIND = -2  # a vehicle that moves as recorded
# How the traffic's MOBIL models the truck's reaction to a car cutting in ahead of it (IDM).
TRUCK_IDM_A_MAX = 0.5  # m/s², a loaded truck is power-limited
TRUCK_IDM_B_COMF = 1.5  # m/s²

try:  # numba compiles the traffic step; without it the same code runs as (slow) Python
    from numba import njit as _njit

    def _jit(fn):
        return _njit(cache=True, nogil=True)(fn)
except ImportError:  # pragma: no cover - numba is a dependency; this keeps a broken install usable

    def _jit(fn):
        return fn


class LevelKPolicy(Protocol):
    """Role of the level-k game for a traffic driver: the maneuver label a driver of true ``level``
    plays for the next decision interval in ``scene`` (the true states of everybody, the truck
    included as an ordinary vehicle), given everybody's desired speed (m/s, by id)."""

    def __call__(
        self, scene: Scene, vehicle_id: int, level: int, desired_speed: Mapping[int, float] | None = None
    ) -> str: ...


class _LevelKBestResponse:
    """:func:`prediction.levelk.best_response` as a traffic driver's policy (picklable)."""

    def __init__(self) -> None:
        from prediction import levelk

        self._best_response = levelk.best_response

    def __call__(
        self, scene: Scene, vehicle_id: int, level: int, desired_speed: Mapping[int, float] | None = None
    ) -> str:
        return self._best_response(scene, vehicle_id, level, desired_speed=desired_speed).first

    def decide_all(
        self,
        scene: Scene,
        requests: Sequence[tuple[int, int]],
        desired_speed: Mapping[int, float] | None = None,
    ) -> dict[int, str]:
        """Every requested ``(vehicle id, level)`` decision from one bottom-up solve of the scene's game
        (levels 0…max requested) when the scene is small enough to be one game, which is what
        :func:`prediction.levelk.best_response` solves for each of them; else one call each."""
        from dataclasses import replace

        from prediction.levelk import LevelKConfig, solve_levels

        cfg = LevelKConfig()
        if len(scene) > cfg.neighbourhood.max_vehicles or len(requests) < 2:
            return {vid: self(scene, vid, lvl, desired_speed) for vid, lvl in requests}
        top = max(lvl for _, lvl in requests)
        sol = solve_levels(scene, replace(cfg, levels=int(top)), desired_speed=desired_speed)
        return {vid: sol.policy_of(vid, lvl).first for vid, lvl in requests}

    def __reduce__(self):
        return (_LevelKBestResponse, ())


def levelk_policy() -> LevelKPolicy:
    """The project's level-k best response (``prediction.levelk.best_response``) as the policy of
    level-k traffic drivers. Raises ``RuntimeError`` saying what to do when it is not available."""
    try:
        return _LevelKBestResponse()
    except (ImportError, AttributeError) as exc:  # pragma: no cover - depends on the installed tree
        raise RuntimeError(
            "level-k traffic drivers need prediction.levelk.best_response (the level-k game), which is "
            f"not importable: {exc}. Use driver = 'idm' or install the full project."
        ) from None


@dataclass(frozen=True)
class TrafficConfig:
    """Parameters of the traffic simulation (SI)."""

    mobil_period: float = 0.5  # s, how often a driver reconsiders its lane
    decision_interval: float = 1.0  # s, level-k drivers choose a maneuver this often
    lane_change_duration: tuple[float, float] = (4.0, 6.0)  # s, per-driver range (REFERENCES: 4–6 s)
    truck_idm_time_gap: float = 1.5  # s, how the traffic's MOBIL models the truck's reaction
    mobil: MOBILParams = field(default_factory=MOBILParams)
    car_following: CarFollowingParams = field(default_factory=CarFollowingParams)
    maneuver: ManeuverParams = field(default_factory=ManeuverParams)

    def __post_init__(self) -> None:
        require(self.mobil_period > 0, "TrafficConfig", "mobil_period", "positive")
        require(self.decision_interval > 0, "TrafficConfig", "decision_interval", "positive")
        lo, hi = self.lane_change_duration
        require(1.0 <= lo <= hi <= 15.0, "TrafficConfig", "lane_change_duration", "1 ≤ lo ≤ hi ≤ 15 s")


@dataclass(frozen=True)
class Body:
    """The truck as the traffic sees it: front bumper ``x`` (m), centre ``y`` (m), speed ``v`` (m/s),
    acceleration ``a`` (m/s²), size (m), and the set speed the traffic assumes it holds (m/s)."""

    x: float
    y: float
    v: float
    a: float
    length: float
    width: float
    set_speed: float


class Traffic:
    """The traffic vehicles of one run, as arrays (row ``i`` = vehicle ``ids[i]``).

    ``reset`` is implicit in construction; :meth:`step` advances by ``dt`` given the truck's body;
    :meth:`states` returns the true states; :meth:`clone` copies everything for a look-ahead.
    """

    def __init__(
        self,
        road: Road,
        *,
        ids: np.ndarray,
        x: np.ndarray,
        y: np.ndarray,
        v: np.ndarray,
        length: np.ndarray,
        width: np.ndarray,
        kind: np.ndarray,
        v0: np.ndarray,
        time_gap: np.ndarray,
        a_max: np.ndarray,
        b_comf: np.ndarray,
        s0: np.ndarray,
        politeness: np.ndarray,
        mobil_on: np.ndarray,
        lc_duration: np.ndarray,
        events: Sequence[EventSpec] = (),
        merge: MergeSpec | None = None,
        config: TrafficConfig | None = None,
        policy: LevelKPolicy | None = None,
        time: float = 0.0,
        replay: Mapping[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] | None = None,
    ) -> None:
        self.road = road
        self.config = config or TrafficConfig()
        self.merge = merge
        self.ids = np.asarray(ids, dtype=int)
        n = self.ids.size
        self.n = n
        f = lambda a: np.array(a, dtype=float).reshape(n)  # noqa: E731
        self.x, self.y, self.v = f(x), f(y), f(v)
        self.a = np.zeros(n)
        self.vy = np.zeros(n)
        self.length, self.width = f(length), f(width)
        self.kind = np.array(kind, dtype=np.int64).reshape(n)  # -1 idm, k ≥ 0 level-k
        self.v0, self.time_gap, self.a_max = f(v0), f(time_gap), f(a_max)
        self.b_comf, self.s0, self.politeness = f(b_comf), f(s0), f(politeness)
        self.mobil_on = np.array(mobil_on, dtype=bool).reshape(n)
        self.lc_duration = f(lc_duration)
        # lane-change state
        self.lc_active = np.zeros(n, dtype=bool)
        self.lc_t0 = np.zeros(n)
        self.lc_y0 = np.zeros(n)
        self.lc_y1 = np.zeros(n)
        self.lc_T = np.ones(n)
        self.lc_target = self.lane.astype(np.int64)
        self.last_lc = np.full(n, -math.inf)
        # scripted state
        self.brake_until = np.full(n, -math.inf)
        self.brake_decel = np.zeros(n)
        self.v0_target = self.v0.copy()
        self.v0_rate = np.ones(n)
        self.pending_lc: list[tuple[int, int, float]] = []  # (row, direction ±1, duration)
        self.events = sorted(events, key=lambda e: e.time)
        self._next_event = 0
        # level-k decisions
        self.maneuver = np.zeros(n, dtype=np.int64)  # Maneuver code being executed
        self.maneuver_v_des = self.v0.copy()
        self.next_decision = np.zeros(n)
        self.policy = policy
        self._has_levelk = bool(np.any(self.kind >= 0))
        if self._has_levelk and policy is None:
            raise ValueError("Traffic: level-k drivers need a LevelKPolicy (see traffic.levelk_policy)")
        self._row = {int(i): r for r, i in enumerate(self.ids)}
        # recorded vehicles: row → (t, x, v, a) arrays on the scenario clock
        self.replay = dict(replay or {})
        self.time = float(time)
        self.warnings: list[str] = []
        # stagger MOBIL checks so drivers do not all decide on the same step
        period = self.config.mobil_period
        self.next_mobil = (np.arange(n) % 10) * period / 10.0

    # --- views ----------------------------------------------------------------------------------
    @property
    def lane(self) -> np.ndarray:
        """Lane of each vehicle's centre, clipped to the road (int array)."""
        return np.clip(np.floor(self.y / self.road.lane_width).astype(int), 0, self.road.n_lanes - 1)

    def row(self, vehicle_id: int) -> int:
        return self._row[vehicle_id]

    def states(self) -> tuple[VehicleState, ...]:
        """True states of the traffic vehicles (speeds ≥ 0, lanes on the road)."""
        lanes = self.lane
        return tuple(
            VehicleState(
                id=int(self.ids[i]),
                x=float(self.x[i]),
                y=float(self.y[i]),
                lane=int(lanes[i]),
                v=float(self.v[i]),
                a=float(self.a[i]),
                length=float(self.length[i]),
                width=float(self.width[i]),
                vy=float(self.vy[i]),
            )
            for i in range(self.n)
        )

    def clone(self) -> Traffic:
        """An independent copy of the whole state (the policy object is shared: it is stateless)."""
        new = object.__new__(Traffic)
        for key, value in self.__dict__.items():
            if isinstance(value, np.ndarray):
                setattr(new, key, value.copy())
            elif isinstance(value, list):
                setattr(new, key, list(value))
            else:
                setattr(new, key, value)
        return new

    # --- stepping -------------------------------------------------------------------------------
    def _apply_events(self, t: float, dt: float) -> None:
        while self._next_event < len(self.events) and self.events[self._next_event].time < t + dt - 1e-9:
            ev = self.events[self._next_event]
            self._next_event += 1
            r = self._row[ev.vehicle]
            if ev.kind == "brake":
                self.brake_until[r] = ev.time + ev.duration
                self.brake_decel[r] = ev.decel
            elif ev.kind == "speed":
                self.v0_target[r] = float(ev.target_speed)  # type: ignore[arg-type]
                self.v0_rate[r] = ev.rate
            else:
                self.pending_lc.append((r, 1 if ev.direction == "left" else -1, ev.duration))
        if not self.pending_lc:
            return
        still: list[tuple[int, int, float]] = []
        for r, direction, duration in self.pending_lc:
            if self.lc_active[r]:
                still.append((r, direction, duration))  # starts once the current change ends
                continue
            if not self._start_lane_change(r, direction, duration, t):
                self.warnings.append(
                    f"t={t:.2f}: scripted lane change of vehicle {self.ids[r]} "
                    "to a lane the road does not have"
                )
        self.pending_lc = still

    def _start_lane_change(self, r: int, direction: int, duration: float, t: float) -> bool:
        target = int(self.lane[r]) + direction
        if not self.road.has_lane(target):
            return False
        self.lc_active[r] = True
        self.lc_t0[r] = t
        self.lc_y0[r] = self.y[r]
        self.lc_y1[r] = (target + 0.5) * self.road.lane_width
        self.lc_T[r] = duration
        self.lc_target[r] = target
        return True

    def step(self, dt: float, ego: Body | None) -> None:
        """Advance every vehicle by ``dt`` s (synchronous update), the truck seen as ``ego``."""
        t = self.time
        if self.n == 0:
            self.time = t + dt
            return
        self._apply_events(t, dt)
        if (self.v0_target != self.v0).any():  # desired-speed ramps of `speed` events
            diff = self.v0_target - self.v0
            self.v0 = self.v0 + np.sign(diff) * np.minimum(np.abs(diff), self.v0_rate * dt)
        if self._has_levelk:
            self._levelk_decisions(t, ego)
        cfg = self.config
        cf, mp, mob = cfg.car_following, cfg.maneuver, cfg.mobil
        m = self.merge
        if ego is None:
            ego_args = (False, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0)
        else:
            ego_args = (True, ego.x, ego.y, max(ego.v, 0.0), ego.length, ego.width, max(ego.set_speed, 0.1))
        _step_kernel(
            self.x,
            self.y,
            self.v,
            self.a,
            self.vy,
            self.length,
            self.width,
            self.kind,
            self.v0,
            self.time_gap,
            self.a_max,
            self.b_comf,
            self.s0,
            self.politeness,
            self.mobil_on,
            self.lc_duration,
            self.lc_active,
            self.lc_t0,
            self.lc_y0,
            self.lc_y1,
            self.lc_T,
            self.lc_target,
            self.last_lc,
            self.brake_until,
            self.brake_decel,
            self.maneuver,
            self.next_mobil,
            float(t),
            float(dt),
            *ego_args,
            cfg.truck_idm_time_gap,
            TRUCK_IDM_A_MAX,
            TRUCK_IDM_B_COMF,
            int(self.road.n_lanes),
            float(self.road.lane_width),
            OCCUPANCY_OVERLAP,
            -1 if m is None else int(m.lane),
            0.0 if m is None else float(m.end),
            1.0 if m is None else float(m.zone),
            0.0 if m is None else float(m.urgency),
            mob.b_safe,
            mob.threshold,
            mob.right_bias,
            mob.min_interval,
            cfg.mobil_period,
            IDM_DELTA,
            IDM_B_MAX,
            cf.c1,
            cf.c2,
            cf.c_d,
            cf.c_p,
            cf.k_v,
            cf.interaction_range,
            cf.max_accel,
            cf.max_decel,
            mp.accel_shift,
            mp.decel_shift,
        )
        for r, (tt, xx, vv, aa) in self.replay.items():
            self._replay_state(r, t + dt, tt, xx, vv, aa)
        self.time = t + dt

    def _replay_state(self, r: int, t: float, tt, xx, vv, aa) -> None:
        """Recorded state at ``t`` (linear interpolation; constant speed after the recording)."""
        if t <= tt[-1]:
            self.x[r] = float(np.interp(t, tt, xx))
            self.v[r] = max(float(np.interp(t, tt, vv)), 0.0)
            self.a[r] = float(np.interp(t, tt, aa))
        else:
            self.x[r] = float(xx[-1] + vv[-1] * (t - tt[-1]))
            self.v[r] = max(float(vv[-1]), 0.0)
            self.a[r] = 0.0

    # --- level-k drivers -------------------------------------------------------------------------
    def _scene_for_policy(self, ego: Body | None) -> Scene:
        vehicles = list(self.states())
        if ego is not None:
            lane = int(np.clip(math.floor(ego.y / self.road.lane_width), 0, self.road.n_lanes - 1))
            vehicles.append(
                VehicleState(
                    id=EGO_ID,
                    x=ego.x,
                    y=ego.y,
                    lane=lane,
                    v=max(ego.v, 0.0),
                    a=ego.a,
                    length=ego.length,
                    width=ego.width,
                )
            )
        return Scene(time=self.time, road=self.road, vehicles=tuple(vehicles), ego_id=None)

    def _levelk_decisions(self, t: float, ego: Body | None) -> None:
        due = (self.kind >= 0) & (t >= self.next_decision - 1e-9)
        if not np.any(due):
            return
        scene = self._scene_for_policy(ego)
        desired = {int(vid): float(v0) for vid, v0 in zip(self.ids, self.v0, strict=True)}
        if ego is not None:
            desired[EGO_ID] = float(ego.set_speed)
        assert self.policy is not None
        rows = np.flatnonzero(due)
        batch: dict[int, str] = {}
        decide_all = getattr(self.policy, "decide_all", None)
        if decide_all is not None and rows.size > 1:
            try:
                batch = decide_all(scene, [(int(self.ids[r]), int(self.kind[r])) for r in rows], desired)
            except Exception as exc:  # fall back to one call per driver below
                self.warnings.append(f"t={t:.2f}: batched level-k decisions failed: {exc}")
        for r in rows:
            self.next_decision[r] = t + self.config.decision_interval
            vid = int(self.ids[r])
            try:
                label = batch[vid] if vid in batch else self.policy(scene, vid, int(self.kind[r]), desired)
                code = MANEUVER_LABELS.index(label)
            except Exception as exc:  # a broken policy must not stop the traffic: keep the lane
                self.warnings.append(f"t={t:.2f}: level-k policy failed for vehicle {self.ids[r]}: {exc}")
                code = 0
            self.maneuver[r] = code
            if code in (3, 4) and not self.lc_active[r]:
                direction = 1 if code == 3 else -1
                if self.merge is None or int(self.lane[r]) + direction != self.merge.lane:
                    self._start_lane_change(r, direction, self.config.maneuver.lane_change_duration, t)


# ------------------------------------------------------------------------------------------------
# Compiled kernel: one synchronous step of every traffic vehicle (numba; plain Python without it).
# ------------------------------------------------------------------------------------------------
@_jit
def _idm(v, gap, v_lead, v0, T, a_max, b_comf, s0, delta, b_max):  # pragma: no cover - compiled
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


@_jit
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


@_jit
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


@_jit
def _step_kernel(
    x, y, v, a, vy, length, width, kind, v0, T, amax, bcomf, s0, polite, mobil_on, lc_dur,
    lc_active, lc_t0, lc_y0, lc_y1, lc_T, lc_target, last_lc, brake_until, brake_decel, maneuver, next_mobil,
    t, dt, has_ego, ex, ey, ev, elen, ewid, eset, e_T, e_a, e_b,
    n_lanes, lane_w, occ_min, merge_lane, merge_end, merge_zone, merge_urgency,
    b_safe, mob_threshold, right_bias, min_interval, mobil_period, delta, b_max,
    c1, c2, c_d, c_p, k_v, cf_range, cf_amax, cf_bmax, acc_shift, dec_shift,
):  # pragma: no cover - compiled  # fmt: skip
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
        ai = _idm(v[i], g, vl, v0[i], T[i], amax[i], bcomf[i], s0[i], delta, b_max)
        ref = lanes[i]
        if lc_active[i]:
            ref = lc_target[i]
            g2, vl2, _ = _leader(i, x[i], ref, bx, bv, blen, occ)
            a2 = _idm(v[i], g2, vl2, v0[i], T[i], amax[i], bcomf[i], s0[i], delta, b_max)
            if a2 < ai:
                ai = a2
        if merge_lane >= 0 and lanes[i] == merge_lane and x[i] < merge_end:
            a3 = _idm(v[i], merge_end - x[i], 0.0, v0[i], T[i], amax[i], bcomf[i], s0[i], delta, b_max)
            if a3 < ai:
                ai = a3  # an ending lane: stop at its end rather than drive off it
        idm_acc[i] = ai
        if kind[i] >= 0:
            # level-k driver: the maneuver models of vehicle_models.maneuvers
            g, vl, _ = _leader(i, x[i], ref, bx, bv, blen, occ)
            am = k_v * (v0[i] - v[i])
            if g < cf_range:
                a_cf = c_d * (g - (c1 + c2 * v[i])) + c_p * (vl - v[i])
                if a_cf < am:
                    am = a_cf
            if maneuver[i] == 1:
                am += acc_shift
            elif maneuver[i] == 2:
                am -= dec_shift
            if am > cf_amax:
                am = cf_amax
            elif am < -cf_bmax:
                am = -cf_bmax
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
            a_c_new = _idm(v[i], g_nl, v_nl, v0[i], T[i], amax[i], bcomf[i], s0[i], delta, b_max)
            nf = _follower(i, x[i], target, bx, occ)
            a_n = 0.0
            a_n_new = 0.0
            if nf >= 0:
                g_old = x[i] + g_nl - bx[nf] if not math.isinf(g_nl) else np.inf
                g_new = x[i] - length[i] - bx[nf]
                if nf == ego_j:
                    a_n = _idm(bv[nf], g_old, v_nl, eset, e_T, e_a, e_b, 2.0, delta, b_max)
                    a_n_new = _idm(bv[nf], g_new, v[i], eset, e_T, e_a, e_b, 2.0, delta, b_max)
                else:
                    a_n = _idm(bv[nf], g_old, v_nl, v0[nf], T[nf], amax[nf], bcomf[nf], s0[nf], delta, b_max)
                    a_n_new = _idm(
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
                    a_o = _idm(bv[of], g_old, v[i], eset, e_T, e_a, e_b, 2.0, delta, b_max)
                    a_o_new = _idm(bv[of], g_new, v_l, eset, e_T, e_a, e_b, 2.0, delta, b_max)
                else:
                    a_o = _idm(bv[of], g_old, v[i], v0[of], T[of], amax[of], bcomf[of], s0[of], delta, b_max)
                    a_o_new = _idm(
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
            t2 = tau * tau
            s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
            ds = 30.0 * t2 * (1.0 - tau) ** 2
            y[i] = lc_y0[i] + (lc_y1[i] - lc_y0[i]) * s
            vy[i] = (lc_y1[i] - lc_y0[i]) * ds / lc_T[i]
            if tau >= 1.0:
                lc_active[i] = False
                vy[i] = 0.0
                y[i] = lc_y1[i]
                last_lc[i] = t + dt


# ------------------------------------------------------------------------------------------------
def _driver_table(scenario: Scenario, rng: np.random.Generator, config: TrafficConfig, ego_set_speed: float):
    """Per-vehicle initial states and parameters of the scenario's traffic (listed + random)."""
    road = scenario.road
    rows: list[dict] = []
    idm = IDMParams()
    lo, hi = config.lane_change_duration
    scripted_lc = {e.vehicle for e in scenario.events if e.kind == "lane_change"}
    for spec in scenario.vehicles:
        rows.append(
            {
                "id": spec.id,
                "x": spec.x,
                "lane": spec.lane,
                "v": spec.v,
                "length": spec.length,
                "width": spec.width,
                "kind": LEVEL_OF_KIND[spec.driver],
                "v0": spec.desired_speed if spec.desired_speed is not None else max(spec.v, 1.0),
                "time_gap": spec.time_gap if spec.time_gap is not None else idm.time_gap,
                "a_max": spec.a_max if spec.a_max is not None else idm.a_max,
                "b_comf": spec.b_comf if spec.b_comf is not None else idm.b_comf,
                "s0": spec.s0 if spec.s0 is not None else idm.s0,
                "politeness": spec.politeness,
                "mobil_on": spec.lane_changes and spec.id not in scripted_lc,
                "lc_duration": 0.5 * (lo + hi),
            }
        )
    rt = scenario.random_traffic
    if rt is not None and rt.n_vehicles > 0:
        lanes = rt.lanes or tuple(range(road.n_lanes))
        if scenario.merge is not None:
            lanes = tuple(lane for lane in lanes if lane != scenario.merge.lane) or lanes
        params = sample_drivers(rt.n_vehicles, rng)
        speed_factor = np.exp(
            np.clip(
                rng.normal(0.0, rt.speed_spread, rt.n_vehicles), -2 * rt.speed_spread, 2 * rt.speed_spread
            )
        )
        is_truck = rng.uniform(size=rt.n_vehicles) < rt.truck_fraction
        mix = np.asarray(rt.level_mix) / np.sum(rt.level_mix)
        kinds = rng.choice(np.array([-1, 0, 1, 2]), size=rt.n_vehicles, p=mix)
        lc_dur = rng.uniform(lo, hi, rt.n_vehicles)
        next_id = max([r["id"] for r in rows], default=0) + 1
        placed = [(r["lane"], r["x"], r["length"]) for r in rows]
        for k in range(rt.n_vehicles):
            length = TRUCK_LENGTH if is_truck[k] else 4.5
            width = TRUCK_WIDTH if is_truck[k] else 1.8
            v0 = rt.speed_mean * speed_factor[k]
            if is_truck[k]:
                v0 = min(v0, TRUCK_MAX_SPEED)
            for _attempt in range(200):
                lane = int(rng.choice(lanes))
                x = float(rng.uniform(-rt.behind, rt.ahead))
                if not _clear(lane, x, length, placed, rt.min_spacing, scenario, ego_set_speed):
                    continue
                break
            else:
                continue  # no room: the traffic is simply lighter (the suite's titles say the intent)
            placed.append((lane, x, length))
            rows.append(
                {
                    "id": next_id,
                    "x": x,
                    "lane": lane,
                    "v": v0,
                    "length": length,
                    "width": width,
                    "kind": int(kinds[k]),
                    "v0": v0,
                    "time_gap": float(params["time_gap"][k]),
                    "a_max": float(params["a_max"][k]) * (0.5 if is_truck[k] else 1.0),
                    "b_comf": float(params["b_comf"][k]),
                    "s0": float(params["s0"][k]),
                    "politeness": float(params["politeness"][k]),
                    "mobil_on": True,
                    "lc_duration": float(lc_dur[k]),
                }
            )
            next_id += 1
    return rows


def _clear(lane, x, length, placed, spacing, scenario: Scenario, ego_speed: float) -> bool:
    """Whether a vehicle at ``x`` in ``lane`` keeps ``spacing`` from the others and room to the truck."""
    for other_lane, ox, olen in placed:
        if other_lane == lane and abs(ox - x) < max(spacing, olen + length + 5.0):
            return False
    if lane == scenario.ego.lane:
        ego_len = TRUCK_LENGTH
        ahead_ok = x - length > max(spacing, 1.2 * ego_speed)  # at least a 1.2 s gap ahead of the truck
        behind_ok = x < -ego_len - max(spacing, 20.0)
        if not (ahead_ok or behind_ok):
            return False
    if scenario.merge is not None and lane == scenario.merge.lane and x > scenario.merge.end - 50.0:
        return False
    return True


@functools.lru_cache(maxsize=4)
def _load_pairs(path: str):
    from prediction.calibrate import load_pairs

    return load_pairs(path)


def replay_pair(replay: ReplaySpec) -> dict[str, np.ndarray | float]:
    """The recorded pair of ``replay`` from its start time: ``t`` (s, from 0), follower ``x_f``/``v_f``,
    leader ``x_l``/``v_l``/``a_l`` (m, m/s, m/s²; the leader's acceleration is a backward difference
    of its speed) and ``length_l`` (m). Raises ``ValueError`` naming the file and the pair."""
    pairs = _load_pairs(str(replay.source))
    if replay.pair not in pairs.ids:
        raise ValueError(f"{replay.source}: no pair {replay.pair!r} (pairs: {', '.join(pairs.ids[:8])}, …)")
    k = pairs.ids.index(replay.pair)
    n = int(pairs.n[k])
    t = np.arange(n) * pairs.dt
    keep = t >= replay.start - 1e-9
    if np.count_nonzero(keep) < 20:
        raise ValueError(
            f"{replay.source}: pair {replay.pair} has under 2 s of data after t = {replay.start} s"
        )
    v_l = pairs.vl[k, :n]
    a_l = np.concatenate(([0.0], np.diff(v_l) / pairs.dt))
    sl = np.flatnonzero(keep)
    return {
        "t": t[sl] - t[sl[0]],
        "x_f": pairs.x[k, sl],
        "v_f": np.maximum(pairs.v[k, sl], 0.0),
        "x_l": pairs.xl[k, sl],
        "v_l": np.maximum(v_l[sl], 0.0),
        "a_l": a_l[sl],
        "length_l": float(pairs.ll[k]),
    }


def build_traffic(
    scenario: Scenario,
    seed: int = 0,
    *,
    x_offset: float = 0.0,
    config: TrafficConfig | None = None,
    policy: LevelKPolicy | None = None,
) -> Traffic:
    """The traffic of ``scenario`` for evaluation seed ``seed``.

    Driver parameters and random placements come from ``numpy.random.default_rng([seed,
    scenario.seed])``: the same seeds give the same traffic for every controller. ``x_offset`` (m) is
    the truck's start position (traffic positions are relative to it). A ``policy`` is needed only if
    there are level-k drivers; by default :func:`levelk_policy` is used for them.
    """
    config = config or TrafficConfig()
    rng = np.random.default_rng([int(seed), int(scenario.seed)])
    rows = _driver_table(scenario, rng, config, scenario.ego.speed)
    replay: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
    if scenario.replay is not None:
        rec = replay_pair(scenario.replay)
        offset = float(rec["x_f"][0])  # type: ignore[index]
        x_l = np.asarray(rec["x_l"]) - offset
        replay[len(rows)] = (np.asarray(rec["t"]), x_l, np.asarray(rec["v_l"]), np.asarray(rec["a_l"]))
        rows.append(
            {
                "id": max([r["id"] for r in rows], default=0) + 1,
                "x": float(x_l[0]),
                "lane": scenario.ego.lane,
                "v": float(rec["v_l"][0]),  # type: ignore[index]
                "length": float(rec["length_l"]),  # type: ignore[arg-type]
                "width": 1.8,
                "kind": REPLAY_KIND,
                "v0": max(float(rec["v_l"][0]), 1.0),  # type: ignore[index]
                "time_gap": 1.5,
                "a_max": 1.0,
                "b_comf": 2.0,
                "s0": 2.0,
                "politeness": 0.0,
                "mobil_on": False,
                "lc_duration": 5.0,
            }
        )
    road = scenario_road(scenario)  # with the merge lane's end (issue 9: level-k drivers see it)
    if x_offset and scenario.merge is not None:
        ends = tuple(e + x_offset if math.isfinite(e) else e for e in road.lane_ends)
        road = Road(n_lanes=road.n_lanes, lane_width=road.lane_width, speed_limit=road.speed_limit,
                    lane_ends=ends)  # fmt: skip
    if any(r["kind"] >= 0 for r in rows) and policy is None:
        policy = levelk_policy()

    def col(key, dtype=float):
        return np.array([r[key] for r in rows], dtype=dtype)

    merge = scenario.merge
    if merge is not None and x_offset:
        merge = MergeSpec(lane=merge.lane, end=merge.end + x_offset, zone=merge.zone, urgency=merge.urgency)
    return Traffic(
        road,
        ids=col("id", int),
        x=col("x") + x_offset,
        y=(col("lane") + 0.5) * road.lane_width,
        v=col("v"),
        length=col("length"),
        width=col("width"),
        kind=col("kind", int),
        v0=col("v0"),
        time_gap=col("time_gap"),
        a_max=col("a_max"),
        b_comf=col("b_comf"),
        s0=col("s0"),
        politeness=col("politeness"),
        mobil_on=col("mobil_on", bool),
        lc_duration=col("lc_duration"),
        events=scenario.events,
        merge=merge,
        config=config,
        policy=policy,
        replay=replay,
    )
