"""The closed-loop highway simulator: one scenario, one controller, one run.

Loop (control period ``dt`` = 50 ms, 20 Hz)::

    true world at t ─► perception (range, noise, dropouts, latency, faults) ─► Observation
                     └► oracle only: the true future (see below)           ─► controller.step
    command ─► TruckPlant (10 ms substeps: lag, dead time, power and brake limits, grade)
    traffic.step(dt) with the truck as a body in it ─► collision check ─► t + dt

A run ends when the truck has driven the scenario's ``distance`` (completed), at its ``duration``
(incomplete), or at a collision (``stop_on_collision``). :func:`run_scenario` never raises for what a
controller does: an exception in ``step``, a non-finite or absurd command, a late command (injected
timeout) are recorded as faults and replaced by the simulator's safe braking
(:attr:`SimOptions.fallback_decel`) — a real truck's brake-by-wire layer does the same. It returns a
:class:`RunResult` (time series, fine plant samples, faults, metrics) and prints nothing.

The oracle's true future: simulate ahead
    The traffic is deterministic (no randomness during a run; scripted events are triggered by time,
    never by the truck). For a controller with ``needs_true_future`` the simulator clones the whole
    traffic state every :attr:`SimOptions.oracle_refresh` seconds and rolls it forward over
    ``oracle_horizon + oracle_refresh`` seconds with the truck moving at constant speed, and hands the
    controller each vehicle's resulting trajectory. For every vehicle whose motion does not depend on
    the truck — scripted vehicles, vehicles ahead whose leaders are not the truck — this *is* the future
    that then happens, exactly. The limit: decisions that react to the truck (a MOBIL driver checking
    the truck's braking before cutting in ahead of it, a follower behind the truck, a level-k driver's
    best response to the truck) are computed in the look-ahead for a truck at constant speed and can
    differ from what happens when the truck does something else. The run measures that error
    (``oracle_future_err_m``: the largest position error, over the vehicles within sensor range, of the
    oracle's prediction 5 s ahead) so the report can say how exact the upper bound was. A two-pass
    scheme (record, then replay the recording as fixed traffic) was rejected: the replayed traffic
    would no longer react to the truck at all, which is worse than a small look-ahead error.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from scenarios.perception import Perception
from scenarios.spec import (
    EGO_ID,
    SOLVER_FAULTS,
    FaultRecord,
    FaultSpec,
    PerceptionConfig,
    Scenario,
    scenario_road,
)
from scenarios.traffic import Body, LevelKPolicy, Traffic, TrafficConfig, build_traffic
from vehicle_models.config import require
from vehicle_models.fuel import CirclesFuelModel
from vehicle_models.roles import OCCUPANCY_OVERLAP, Command, Controller, Observation, Trajectory
from vehicle_models.scene import Road, VehicleState
from vehicle_models.truck import TruckParams, TruckPlant

__all__ = [
    "SERIES_COLUMNS",
    "ControlCycle",
    "CycleCommand",
    "RunResult",
    "SimOptions",
    "check_bodies",
    "controller_failed_itself",
    "finish_run",
    "grade_at",
    "record_contact",
    "run_scenario",
]

ORACLE_CHECK_HORIZON = 5.0  # s, the look-ahead whose error is reported as oracle_future_err_m
MAX_COMMAND = (-12.0, 6.0)  # m/s², a finite command outside this is absurd: recorded and clipped
LEADER_RANGE = 250.0  # m, a vehicle farther ahead is not "the leader" for the safety metrics


@dataclass(frozen=True)
class SimOptions:
    """Options of a run (SI). ``duration``/``distance`` override the scenario's (tests use short runs)."""

    dt: float = 0.05  # s, control period
    plant_substep: float = 0.01  # s, truck integration step
    duration: float | None = None  # s
    distance: float | None = None  # m
    oracle_horizon: float = 6.0  # s, ≥ the MPC horizon (5 s); sampled beyond it at constant speed
    oracle_refresh: float = 0.5  # s
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    faults: tuple[FaultSpec, ...] = ()
    fallback_decel: float = 3.0  # m/s², the simulator's safe braking when the controller fails
    timeout_hold_cycles: int = 2  # a late command holds the previous one this many cycles, then brakes
    stop_on_collision: bool = True
    record_traffic: bool = False  # keep every vehicle's true trajectory in RunResult.traffic
    truck: TruckParams = field(default_factory=TruckParams)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)

    def __post_init__(self) -> None:
        require(math.isfinite(self.dt) and 0.001 <= self.dt <= 1.0, "SimOptions", "dt", "in [0.001, 1] s")
        steps = self.dt / self.plant_substep
        require(
            self.plant_substep > 0 and abs(steps - round(steps)) < 1e-6,
            "SimOptions",
            "plant_substep",
            "a positive divisor of dt",
        )
        for name in ("duration", "distance"):
            value = getattr(self, name)
            if value is not None:
                require(math.isfinite(value) and value > 0, "SimOptions", name, "positive")
        require(self.oracle_horizon > 0 and self.oracle_refresh > 0, "SimOptions", "oracle_*", "positive")
        require(0 < self.fallback_decel <= 10, "SimOptions", "fallback_decel", "in (0, 10] m/s²")
        require(self.timeout_hold_cycles >= 0, "SimOptions", "timeout_hold_cycles", "≥ 0")
        object.__setattr__(self, "faults", tuple(self.faults))


@dataclass(frozen=True, eq=False)
class RunResult:
    """What one run produced.

    ``series``: per control cycle, arrays of equal length (``t`` s, ``x`` m, ``v`` m/s, ``a`` m/s²
    actual, ``a_cmd`` m/s² applied, ``gap`` m / ``lead_v`` m/s / ``lead_id`` of the true leader in the
    truck's lane (NaN/−1 when none), ``ttc`` s, ``time_gap`` s, ``grade`` rad, ``fuel_rate`` g/s
    (evaluation model), ``solve_ms``, ``predict_ms`` (NaN on the cycles where a prediction-rate
    wrapper reused its last prediction), ``controller_ms``, ``fallback`` (bool),
    ``fault`` (bool), ``n_perceived``). ``fine``: the plant's 10 ms samples (``t, x, v, a, grade``)
    the fuel is integrated over. ``traffic``: true trajectories per vehicle id when recorded.
    """

    scenario: Scenario
    controller: str
    seed: int
    distance_target: float
    series: Mapping[str, np.ndarray]
    fine: Mapping[str, np.ndarray]
    faults: tuple[FaultRecord, ...]
    collision: Mapping[str, float | int | str] | None
    completed: bool
    wall_s: float
    oracle_future_err_m: float
    traffic_collisions: int
    n_vehicles: int
    warnings: tuple[str, ...] = ()
    traffic: Mapping[int, Mapping[str, np.ndarray]] | None = None
    metrics: Mapping[str, object] = field(default_factory=dict)


def grade_at(profile: tuple[tuple[float, float], ...], x: float) -> float:
    """Road grade (rad) at position ``x`` (m) of a piecewise-linear profile, constant beyond its ends."""
    if not profile:
        return 0.0
    if len(profile) == 1:
        return profile[0][1]
    pos = [p for p, _ in profile]
    return float(np.interp(x, pos, [g for _, g in profile]))


def _traffic_rows(traffic: Traffic) -> np.ndarray:
    return np.column_stack(
        (traffic.ids, traffic.x, traffic.y, traffic.v, traffic.a, traffic.length, traffic.width, traffic.vy)
    )


try:  # numba compiles the per-cycle geometry checks; without it the same code runs as Python
    from numba import njit as _njit

    def _jit(fn):
        return _njit(cache=True, nogil=True)(fn)
except ImportError:  # pragma: no cover - numba is a dependency

    def _jit(fn):
        return fn


@_jit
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


@_jit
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


_HIT_KINDS = ("front", "rear", "side")


def check_bodies(ids, x, y, v, length, width, lane_width, ego_x, ego_y, lane, truck: TruckParams):
    """(gap, leader speed, leader id, hit (id, kind) or None) for the truck at ``ego_x`` in ``lane``
    among the vehicles ``ids`` (arrays of their front bumpers' ``x``, centres' ``y``, speeds ``v`` and
    body sizes); the SUMO co-simulation calls it with its own vehicles."""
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
    contact = (int(ids[hit]), _HIT_KINDS[kind]) if hit >= 0 else None
    return float(gap), float(v_lead), lead_id, contact


def _check_world(traffic: Traffic, ego_x: float, ego_y: float, lane: int, truck: TruckParams):
    """:func:`check_bodies` for the project's traffic."""
    t = traffic
    return check_bodies(t.ids, t.x, t.y, t.v, t.length, t.width, t.road.lane_width, ego_x, ego_y, lane, truck)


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


def _traffic_overlaps(traffic: Traffic) -> set[tuple[int, int]]:
    """Pairs of traffic vehicles whose bodies overlap (diagnostic: the traffic model's own crashes)."""
    if traffic.n < 2:
        return set()
    both = _traffic_overlap_matrix(traffic.x, traffic.y, traffic.length, traffic.width)
    if not both.any():
        return set()
    ii, jj = np.nonzero(both)
    return {(int(traffic.ids[i]), int(traffic.ids[j])) for i, j in zip(ii, jj, strict=True)}


class _Oracle:
    """Simulate-ahead true future for the oracle controller (see the module docstring)."""

    def __init__(self, options: SimOptions) -> None:
        self.options = options
        self.next_refresh = -math.inf
        self.future: dict[int, Trajectory] = {}
        self.checks: dict[int, dict[int, float]] = {}  # cycle index → {vehicle id: predicted x}
        self.max_error = math.nan

    def update(self, k: int, t: float, traffic: Traffic, body: Body, dt: float) -> Mapping[int, Trajectory]:
        if t < self.next_refresh - 1e-9:
            return self.future
        self.next_refresh = t + self.options.oracle_refresh
        n_steps = int(math.ceil((self.options.oracle_horizon + self.options.oracle_refresh) / dt))
        fork = traffic.clone()
        n = fork.n
        xs = np.empty((n, n_steps + 1))
        ys = np.empty_like(xs)
        vs = np.empty_like(xs)
        xs[:, 0], ys[:, 0], vs[:, 0] = fork.x, fork.y, fork.v
        ego_x = body.x
        for s in range(n_steps):
            fork.step(dt, Body(ego_x, body.y, body.v, 0.0, body.length, body.width, body.set_speed))
            ego_x += body.v * dt
            xs[:, s + 1], ys[:, s + 1], vs[:, s + 1] = fork.x, fork.y, fork.v
        times = t + np.arange(n_steps + 1) * dt
        lane_w = traffic.road.lane_width
        lanes = np.clip(np.floor(ys / lane_w).astype(int), 0, traffic.road.n_lanes - 1)
        self.future = {
            int(vid): Trajectory(t=times, x=xs[i], y=ys[i], v=vs[i], lane=lanes[i])
            for i, vid in enumerate(fork.ids)
        }
        check = int(round(ORACLE_CHECK_HORIZON / dt))
        if check <= n_steps:
            self.checks[k + check] = {int(vid): float(xs[i, check]) for i, vid in enumerate(fork.ids)}
        return self.future

    def verify(self, k: int, traffic: Traffic, ego_x: float, sensor_range: tuple[float, float]) -> None:
        predicted = self.checks.pop(k, None)
        if predicted is None:
            return
        for i, vid in enumerate(traffic.ids):
            dx = traffic.x[i] - ego_x
            if int(vid) in predicted and -sensor_range[1] <= dx <= sensor_range[0]:
                err = abs(predicted[int(vid)] - traffic.x[i])
                self.max_error = err if math.isnan(self.max_error) else max(self.max_error, err)


def run_faults(
    scenario: Scenario, road: Road, controller: Controller, opts: SimOptions, seed: int
) -> tuple[Perception, tuple[FaultSpec, ...], SolverFaults]:
    """A run's perception, its faults and its solver-fault hooks: the options' faults and sensor
    model, with a scenario's own (a stress case's file carries them) added to / taking the place of
    them. Both simulators (this one and scenarios.sumo) build a run's faults here."""
    all_faults = tuple(opts.faults) + tuple(scenario.faults)
    sensor = scenario.perception if scenario.perception is not None else opts.perception
    perception = Perception(road, sensor, all_faults, seed=seed * 1_000_003 + scenario.seed)
    solver = SolverFaults(controller, tuple(f for f in all_faults if f.kind in SOLVER_FAULTS), seed)
    return perception, all_faults, solver


class SolverFaults:
    """Solver faults of a run (``solver_failure``, ``solver_random_failure``, ``solver_timeout``),
    applied through the controller's own hooks before each step: ``fail_next(1, reason)`` makes the
    MPC's next solve fail, ``set_time_limit(ms)`` gives its solver a time limit (``None`` restores
    the configured one). The MPC answers with its own fallback (``Command.fallback``), which the run
    counts. A controller without the hooks (``cth``) is unaffected: the fault is recorded once per
    window as not applied. Random failures draw from a generator seeded by the run's seed."""

    def __init__(self, controller: Controller, specs: tuple[FaultSpec, ...], seed: int) -> None:
        self.controller = controller
        self.specs = specs
        self._rng = np.random.default_rng([int(seed), 0x50F7])
        self._limit: float | None = None
        self._told: set[int] = set()

    def before_step(self, t: float) -> list[FaultRecord]:
        if not self.specs:
            return []
        out: list[FaultRecord] = []
        fail = getattr(self.controller, "fail_next", None)
        set_limit = getattr(self.controller, "set_time_limit", None)
        limit: float | None = None
        for i, f in enumerate(self.specs):
            if not f.active(t):
                continue
            hook = set_limit if f.kind == "solver_timeout" else fail
            if hook is None:
                if i not in self._told:
                    self._told.add(i)
                    out.append(FaultRecord(t, f.kind, -1, "not applied: the controller has no solver hook"))
                continue
            if f.kind == "solver_timeout":
                limit = f.value if limit is None else min(limit, f.value)
                out.append(FaultRecord(t, f.kind, -1, f"solve time limit {f.value:g} ms"))
            elif f.kind == "solver_failure" or self._rng.random() < f.value:
                fail(1, f"injected {f.kind.replace('_', ' ')}")
                out.append(FaultRecord(t, f.kind, -1, "solve made to fail"))
        if set_limit is not None and limit != self._limit:
            set_limit(limit)
            self._limit = limit
        return out

    def finish(self) -> None:
        """Restore the controller's configured time limit."""
        set_limit = getattr(self.controller, "set_time_limit", None)
        if set_limit is not None and self._limit is not None:
            set_limit(None)
            self._limit = None


def _safe_step(controller: Controller, obs: Observation) -> tuple[Command | None, str | None, float]:
    """Call the controller; return (command or None, error text, wall ms). Never raises."""
    t0 = _time.perf_counter()
    try:
        cmd = controller.step(obs)
    except Exception as exc:  # the simulator must survive any controller bug
        return None, f"{type(exc).__name__}: {exc}", (_time.perf_counter() - t0) * 1e3
    ms = (_time.perf_counter() - t0) * 1e3
    if not isinstance(cmd, Command):
        return None, f"step returned {type(cmd).__name__}, not a Command", ms
    return cmd, None, ms


CONTROLLER_FAULTS = ("controller_error", "controller_timeout")
# the detail of a controller fault the run injected (FaultSpec), as opposed to one of the controller's own
INJECTED_FAILURE = "injected controller failure"
INJECTED_TIMEOUT = "injected timeout: command arrived late"


def controller_failed_itself(fault: FaultRecord) -> bool:
    """Whether ``fault`` is the controller's own failure — its step raised or returned no ``Command``
    and the simulator braked in its place — rather than an injected one (a bug to count, not a test)."""
    return fault.kind == "controller_error" and fault.detail != INJECTED_FAILURE


# RunResult.series, per control cycle (``fuel_rate`` is added from these at the end of a run)
SERIES_COLUMNS = (
    "t",
    "x",
    "v",
    "a",
    "a_cmd",
    "gap",
    "lead_v",
    "lead_id",
    "grade",
    "solve_ms",
    "predict_ms",
    "controller_ms",
    "fallback",
    "fault",
    "n_perceived",
)


@dataclass(frozen=True)
class CycleCommand:
    """What one control cycle applied: ``accel`` m/s² (after the fault handling and clipping),
    ``fallback`` (the controller's or the simulator's), ``fault`` (anything recorded this cycle), and
    the controller's timings in ms (``predict_ms`` NaN when a prediction-rate wrapper reused its last
    prediction)."""

    accel: float
    fallback: bool
    fault: bool
    solve_ms: float
    predict_ms: float
    controller_ms: float


class ControlCycle:
    """The control cycle the project's simulator and the SUMO co-simulation (:mod:`scenarios.sumo`)
    share: injected controller faults, the solver faults' hooks (``solver_faults``), the guarded
    ``controller.step``, a late command held for :attr:`SimOptions.timeout_hold_cycles` then the
    safe braking, an absurd command clipped to :data:`MAX_COMMAND`, and the series columns
    (:data:`SERIES_COLUMNS` and ``extra_columns``). Fault records go to ``faults``, the run's list."""

    def __init__(
        self,
        controller: Controller,
        options: SimOptions,
        fault_specs: tuple[FaultSpec, ...],
        faults: list[FaultRecord],
        *,
        solver_faults: SolverFaults | None = None,
        extra_columns: tuple[str, ...] = (),
    ) -> None:
        self.controller = controller
        self.options = options
        self.controller_faults = tuple(f for f in fault_specs if f.kind in CONTROLLER_FAULTS)
        self.solver_faults = solver_faults
        self.faults = faults
        self.cols: dict[str, list] = {k: [] for k in SERIES_COLUMNS + tuple(extra_columns)}
        self._last_cmd = 0.0
        self._late_cycles = 0
        self._last_refreshes = None  # fresh predictions so far (scenarios.controllers.PeriodicPredictor)

    def command(self, t: float, obs: Observation, fault_now: bool) -> CycleCommand:
        """Step the controller on ``obs`` at ``t``; ``fault_now``: a fault was already recorded this cycle."""
        opts = self.options
        injected = next((f for f in self.controller_faults if f.active(t)), None)
        cmd: Command | None
        if injected is not None and injected.kind == "controller_error":
            cmd, err, ms = None, INJECTED_FAILURE, 0.0
        else:
            if self.solver_faults is not None:
                solver_seen = self.solver_faults.before_step(t)
                self.faults.extend(solver_seen)
                fault_now = fault_now or bool(solver_seen)
            cmd, err, ms = _safe_step(self.controller, obs)
            if injected is not None and injected.kind == "controller_timeout" and cmd is not None:
                cmd, err = None, INJECTED_TIMEOUT
        if cmd is None:
            fault_now = True
            self._late_cycles += 1
            timeout = err == INJECTED_TIMEOUT
            kind = "controller_timeout" if timeout else "controller_error"
            self.faults.append(FaultRecord(t, kind, -1, err or ""))
            if timeout and self._late_cycles <= opts.timeout_hold_cycles:
                a_cmd = self._last_cmd  # hold the last command for a cycle or two
            else:
                a_cmd = -opts.fallback_decel
            fallback = True
            solve_ms = predict_ms = math.nan
        else:
            self._late_cycles = 0
            a_cmd = float(cmd.accel)
            if not (MAX_COMMAND[0] <= a_cmd <= MAX_COMMAND[1]):
                self.faults.append(FaultRecord(t, "command_out_of_range", -1, f"{a_cmd:.3g} m/s² clipped"))
                a_cmd = float(np.clip(a_cmd, *MAX_COMMAND))
                fault_now = True
            fallback = cmd.fallback is not None
            solve_ms, predict_ms = float(cmd.solve_ms), float(cmd.predict_ms)
            refreshes = getattr(getattr(self.controller, "predictor", None), "refreshes", None)
            if refreshes is not None:  # a PeriodicPredictor: time only the cycles it predicted
                if refreshes == self._last_refreshes:
                    predict_ms = math.nan
                self._last_refreshes = refreshes
        self._last_cmd = a_cmd
        return CycleCommand(a_cmd, fallback, fault_now, solve_ms, predict_ms, ms)

    def record(
        self,
        t: float,
        x: float,
        v: float,
        a: float,
        gap: float,
        lead_v: float,
        lead_id: int,
        grade: float,
        cycle: CycleCommand | None = None,
        n_perceived: int = 0,
        **extra: float,
    ) -> None:
        """Append one row of the series; ``cycle`` ``None``: the final sample (state only)."""
        nan = math.nan
        row = {
            "t": t,
            "x": x,
            "v": v,
            "a": a,
            "a_cmd": cycle.accel if cycle is not None else nan,
            "gap": gap,
            "lead_v": lead_v,
            "lead_id": lead_id,
            "grade": grade,
            "solve_ms": cycle.solve_ms if cycle is not None else nan,
            "predict_ms": cycle.predict_ms if cycle is not None else nan,
            "controller_ms": cycle.controller_ms if cycle is not None else nan,
            "fallback": cycle.fallback if cycle is not None else False,
            "fault": cycle.fault if cycle is not None else False,
            "n_perceived": n_perceived,
            **extra,
        }
        for key, column in self.cols.items():
            column.append(row[key])

    def series(self) -> dict[str, np.ndarray]:
        """The recorded columns as arrays, with ``fuel_rate`` (g/s, the evaluation fuel model) added."""
        series = {key: np.asarray(values) for key, values in self.cols.items()}
        series["lead_id"] = series["lead_id"].astype(int)
        series["fallback"] = series["fallback"].astype(bool)
        series["fault"] = series["fault"].astype(bool)
        series["fuel_rate"] = np.asarray(
            CirclesFuelModel().fuel_rate(series["v"], np.nan_to_num(series["a"]), series["grade"]),
            dtype=float,
        )
        return series


def finish_run(
    scenario: Scenario,
    controller: Controller,
    seed: int,
    distance: float,
    cycle: ControlCycle,
    fine: Mapping[str, list[float]],
    faults: list[FaultRecord],
    record: Mapping[int, Mapping[str, list[float]]] | None,
    *,
    collision: Mapping[str, float | int | str] | None,
    completed: bool,
    wall0: float,
    oracle_future_err_m: float,
    traffic_collisions: int,
    n_vehicles: int,
    warnings: Sequence[str],
) -> RunResult:
    """The :class:`RunResult` of a run (both runners'): the recorded lists as arrays, the wall time
    since ``wall0`` (``perf_counter``), :func:`scenarios.metrics.run_metrics` filled in; the
    controller's solver time limit, if a fault changed it, is restored."""
    from scenarios.metrics import run_metrics

    if cycle.solver_faults is not None:
        cycle.solver_faults.finish()
    traffic_record = None
    if record is not None:
        traffic_record = {vid: {key: np.asarray(v) for key, v in rec.items()} for vid, rec in record.items()}
    result = RunResult(
        scenario=scenario,
        controller=str(getattr(controller, "name", type(controller).__name__)),
        seed=int(seed),
        distance_target=float(distance),
        series=cycle.series(),
        fine={key: np.asarray(values, dtype=float) for key, values in fine.items()},
        faults=tuple(faults),
        collision=collision,
        completed=completed,
        wall_s=_time.perf_counter() - wall0,
        oracle_future_err_m=oracle_future_err_m,
        traffic_collisions=traffic_collisions,
        n_vehicles=n_vehicles,
        warnings=tuple(warnings),
        traffic=traffic_record,
    )
    object.__setattr__(result, "metrics", run_metrics(result))
    return result


def run_scenario(
    scenario: Scenario,
    controller: Controller,
    *,
    seed: int = 0,
    options: SimOptions | None = None,
    policy: LevelKPolicy | None = None,
) -> RunResult:
    """Run ``controller`` through ``scenario`` once (evaluation seed ``seed``); see the module docstring.

    The controller is ``reset()`` first. Returns a :class:`RunResult` with its metrics filled in.
    """
    opts = options or SimOptions()
    wall0 = _time.perf_counter()
    dt = opts.dt
    duration = opts.duration if opts.duration is not None else scenario.duration
    distance = opts.distance if opts.distance is not None else scenario.distance
    road = scenario_road(scenario)  # issue 9: with its map features (a merge lane's end)
    truck = opts.truck
    ego_y = (scenario.ego.lane + 0.5) * road.lane_width
    traffic = build_traffic(scenario, seed, config=opts.traffic, policy=policy)
    perception, all_faults, solver_faults = run_faults(scenario, road, controller, opts, seed)
    plant = TruckPlant(truck, substep=opts.plant_substep)
    grade0 = grade_at(scenario.grade_profile, 0.0)
    state = plant.reset(0.0, scenario.ego.speed, 0.0, grade0)
    controller.reset()
    oracle = _Oracle(opts) if getattr(controller, "needs_true_future", False) else None
    n_sub = int(round(dt / opts.plant_substep))

    fine = {
        k: [v] for k, v in (("t", 0.0), ("x", state.x), ("v", state.v), ("a", state.a), ("grade", grade0))
    }
    faults: list[FaultRecord] = []
    cycle = ControlCycle(controller, opts, all_faults, faults, solver_faults=solver_faults)
    record: dict[int, dict[str, list[float]]] | None = {} if opts.record_traffic else None
    collision = None
    touching: set[int] = set()
    stopped = False
    completed = False
    seen_overlaps: set[tuple[int, int]] = set()
    traffic_collisions = 0
    n_max = int(math.floor(duration / dt + 1e-9))
    t = 0.0
    for k in range(n_max + 1):
        t = k * dt
        grade = grade_at(scenario.grade_profile, state.x)
        gap, lead_v, lead_id, _ = _check_world(traffic, state.x, ego_y, scenario.ego.lane, truck)
        if record is not None:
            for i, vid in enumerate(traffic.ids):
                rec = record.setdefault(int(vid), {"t": [], "x": [], "y": [], "v": [], "a": []})
                for key, arr in (
                    ("t", None),
                    ("x", traffic.x),
                    ("y", traffic.y),
                    ("v", traffic.v),
                    ("a", traffic.a),
                ):
                    rec[key].append(t if arr is None else float(arr[i]))
        if oracle is not None:
            oracle.verify(
                k, traffic, state.x, (perception.config.range_ahead, perception.config.range_behind)
            )
        if k == n_max or completed or stopped:
            # final sample: state only
            cycle.record(t, state.x, state.v, state.a, gap, lead_v, lead_id, grade)
            break

        ego_state = VehicleState(
            id=EGO_ID,
            x=state.x,
            y=ego_y,
            lane=scenario.ego.lane,
            v=max(state.v, 0.0),
            a=state.a,
            length=truck.length,
            width=truck.width,
        )
        scene, seen = perception.measure(t, ego_state, _traffic_rows(traffic))
        faults.extend(seen)
        body = Body(state.x, ego_y, state.v, state.a, truck.length, truck.width, scenario.ego.set_speed)
        true_future = oracle.update(k, t, traffic, body, dt) if oracle is not None else None
        obs = Observation(
            scene=scene, set_speed=scenario.ego.set_speed, dt=dt, grade=grade, true_future=true_future
        )

        applied = cycle.command(t, obs, fault_now=bool(seen))
        a_cmd = applied.accel
        cycle.record(t, state.x, state.v, state.a, gap, lead_v, lead_id, grade, applied, len(scene) - 1)

        # the plant at its own, finer step (fuel is integrated over these samples)
        for s in range(n_sub):
            g = grade_at(scenario.grade_profile, state.x)
            state = plant.step(a_cmd, opts.plant_substep, g)
            fine["t"].append(t + (s + 1) * opts.plant_substep)
            fine["x"].append(state.x)
            fine["v"].append(state.v)
            fine["a"].append(state.a)
            fine["grade"].append(g)
        traffic.step(dt, body)

        _, _, _, hit = _check_world(traffic, state.x, ego_y, scenario.ego.lane, truck)
        new = record_contact(hit, t + dt, touching, faults)
        if new is not None:
            collision = collision or new
            stopped = opts.stop_on_collision
        overlaps = _traffic_overlaps(traffic)
        traffic_collisions += len(overlaps - seen_overlaps)
        seen_overlaps |= overlaps
        if state.x >= distance:
            completed = True

    return finish_run(
        scenario,
        controller,
        seed,
        distance,
        cycle,
        fine,
        faults,
        record,
        collision=collision,
        completed=completed,
        wall0=wall0,
        oracle_future_err_m=oracle.max_error if oracle is not None else math.nan,
        traffic_collisions=traffic_collisions,
        n_vehicles=traffic.n,
        warnings=traffic.warnings,
    )
