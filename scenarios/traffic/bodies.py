"""The traffic vehicles of one run as arrays, stepped synchronously with the truck as a body among them.

:class:`Traffic` holds every vehicle's state (position, lateral position, speed, driver parameters,
lane-change, scripted and level-k decision state), applies the scripted events, asks the level-k
policy for the decisions that are due, and advances everybody with the compiled
:func:`scenarios.traffic.kernels.step_kernel`; recorded vehicles follow their recording.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from scenarios.spec import (
    EGO_ID,
    IDM_B_MAX,
    IDM_DELTA,
    TRUCK_IDM_A_MAX,
    TRUCK_IDM_B_COMF,
    Body,
    EventSpec,
    MergeSpec,
    TrafficConfig,
)
from scenarios.traffic.kernels import step_kernel
from scenarios.traffic.policies import LevelKPolicy
from vehicle_models.maneuvers import MANEUVER_LABELS
from vehicle_models.roles import OCCUPANCY_OVERLAP
from vehicle_models.scene import Road, Scene, VehicleState

__all__ = ["Traffic"]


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
        step_kernel(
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
