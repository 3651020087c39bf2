"""A small closed-loop test harness for the controllers of acc_mpc: the truck plant and scripted traffic.

This is *not* the project's simulator (:mod:`scenarios.sim.loop` is, with perception, faults, the
traffic model or SUMO): ``acc_mpc`` may not import ``scenarios``, and this harness exists so that
acc_mpc's tests and benchmark (``bench mpc`` records its solver problems here) can drive
:class:`~vehicle_models.truck.TruckPlant` with any :class:`~vehicle_models.roles.Controller`
against a few scripted vehicles (a lead with a speed profile, a neighbour that cuts in), perfectly
perceived, and measure fuel with the *evaluation* model :class:`~vehicle_models.fuel.CirclesFuelModel`,
corrected for the final kinetic energy as in ../shared/DESIGN.md (η = 0.40, LHV = 42.8 MJ/kg).

Scripted vehicles follow precomputed trajectories (acceleration segments, optional quintic lane
change), so the true future the oracle needs is exact.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from acc_mpc.predictors import vehicles_in_ego_lane
from vehicle_models.fuel import CirclesFuelModel
from vehicle_models.maneuvers import quintic_profile
from vehicle_models.roles import (
    Controller,
    Hypothesis,
    Observation,
    ScenePrediction,
    TargetPrediction,
    Trajectory,
    lane_occupancy,
)
from vehicle_models.scene import Road, Scene, VehicleState, lane_overlap
from vehicle_models.truck import TruckParams, TruckPlant
from vehicle_models.units import DIESEL_LHV

__all__ = [
    "HarnessResult",
    "ScriptedCutInPredictor",
    "ScriptedScenario",
    "ScriptedVehicle",
    "corrected_fuel",
    "run_closed_loop",
    "standard_scenarios",
]

EGO_ID = 0
TANK_TO_WHEEL = 0.40  # –, η of the kinetic-energy correction (DESIGN.md)
SAMPLE_DT = 0.05  # s, step of the precomputed scripted trajectories


@dataclass(frozen=True)
class ScriptedVehicle:
    """A vehicle driven by a script.

    ``accel`` is a sequence of ``(t_start, a)`` segments (m/s², held until the next start; speed is
    clipped at 0 and at ``v_max``); ``lane_change`` an optional ``(t_start, target_lane, duration)``.
    """

    id: int
    x0: float  # m, front bumper at t = 0
    v0: float  # m/s
    lane: int
    accel: tuple[tuple[float, float], ...] = ()
    lane_change: tuple[float, int, float] | None = None
    length: float = 4.5
    width: float = 1.8
    v_max: float = 40.0

    def trajectory(self, road: Road, duration: float, dt: float = SAMPLE_DT) -> Trajectory:
        n = int(round(duration / dt)) + 1
        t = np.arange(n) * dt
        a = np.zeros(n)
        for t0, acc in sorted(self.accel):
            a[t >= t0] = acc
        v = np.empty(n)
        x = np.empty(n)
        v[0], x[0] = self.v0, self.x0
        for i in range(1, n):
            v_new = min(max(v[i - 1] + a[i - 1] * dt, 0.0), self.v_max)
            x[i] = x[i - 1] + 0.5 * (v[i - 1] + v_new) * dt
            v[i] = v_new
        y = np.full(n, float(road.lane_center(self.lane)))
        if self.lane_change is not None:
            t0, target, dur = self.lane_change
            tau = np.clip((t - t0) / dur, 0.0, 1.0)
            y = y + (float(road.lane_center(target)) - y) * quintic_profile(tau)[0]
        lane = np.clip(road.lane_of(y), 0, road.n_lanes - 1)
        return Trajectory(t=t, x=x, y=y, v=v, lane=lane)


@dataclass(frozen=True)
class ScriptedScenario:
    """A titled scripted scenario: the truck starts at x = 0 in ``ego_lane`` at ``ego_v0``."""

    title: str
    duration: float  # s
    set_speed: float  # m/s
    ego_v0: float  # m/s
    vehicles: tuple[ScriptedVehicle, ...] = ()
    road: Road = field(default_factory=lambda: Road(n_lanes=2, speed_limit=27.0))
    ego_lane: int = 0
    dt: float = 0.05  # s, control period
    grade: float = 0.0  # rad


@dataclass
class HarnessResult:
    """Time series (arrays of shape ``(n,)``) and summary metrics of one closed-loop run."""

    controller: str
    scenario: str
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    a_cmd: np.ndarray
    gap: np.ndarray  # m, to the vehicle occupying the lane ahead (inf when none)
    lead_v: np.ndarray  # m/s (nan when none)
    fallback: list[str | None]
    solve_ms: np.ndarray
    fuel_rate: np.ndarray  # g/s, evaluation model
    metrics: dict[str, float]


class ScriptedCutInPredictor:
    """Predictor for the harness: every vehicle occupying the ego lane at constant velocity (p = 1),
    and for ``cut_in_id`` while it is not yet in the lane its true future with probability ``p``
    (the alternative, staying in its lane, needs no constraint). Implements the Predictor protocol."""

    def __init__(self, scenario: ScriptedScenario, cut_in_id: int, probability: float, horizon: float = 6.0):
        self._traj = {
            v.id: v.trajectory(scenario.road, scenario.duration + horizon + 1.0) for v in scenario.vehicles
        }
        self._vehicles = {v.id: v for v in scenario.vehicles}
        self.cut_in_id = cut_in_id
        self.probability = probability
        self.horizon = horizon

    def reset(self) -> None:
        """Stateless."""

    def predict(self, scene: Scene, targets: Sequence[int] | None = None) -> ScenePrediction:
        ego = scene.ego
        out: dict[int, TargetPrediction] = {}
        in_lane = {v.id for v in vehicles_in_ego_lane(scene)}
        for veh in scene.others:
            hyps = []
            if veh.id in in_lane:
                traj = Trajectory.constant_velocity(
                    scene.time, veh.x, veh.y, veh.v, veh.lane, self.horizon, 0.1
                )
                occ = lane_occupancy(traj, veh.width, ego.lane, scene.road)
                hyps.append(Hypothesis(veh.id, 1.0, traj, veh.length, veh.width, "keep", occ))
                probs = {"keep": 1.0}
            elif veh.id == self.cut_in_id:
                full = self._traj[veh.id]
                sel = (full.t >= scene.time - 1e-9) & (full.t <= scene.time + self.horizon + 1e-9)
                traj = Trajectory(full.t[sel], full.x[sel], full.y[sel], full.v[sel], full.lane[sel])
                occ = lane_occupancy(traj, veh.width, ego.lane, scene.road)
                label = "left" if self._vehicles[veh.id].lane < ego.lane else "right"
                hyps.append(Hypothesis(veh.id, self.probability, traj, veh.length, veh.width, label, occ))
                probs = {label: self.probability, "keep": 1.0 - self.probability}
            else:
                continue
            out[veh.id] = TargetPrediction(veh.id, probs, tuple(hyps))
        return ScenePrediction(scene.time, out)


def _scene(sc: ScriptedScenario, t: float, ego: VehicleState, trajs, k: int) -> Scene:
    vehicles = [ego]
    for veh in sc.vehicles:
        tr = trajs[veh.id]
        lane = int(np.clip(sc.road.lane_of(tr.y[k]), 0, sc.road.n_lanes - 1))
        vehicles.append(
            VehicleState(
                id=veh.id,
                x=float(tr.x[k]),
                y=float(tr.y[k]),
                lane=lane,
                v=float(tr.v[k]),
                a=float((tr.v[min(k + 1, tr.v.size - 1)] - tr.v[k]) / SAMPLE_DT),
                length=veh.length,
                width=veh.width,
                vy=float((tr.y[min(k + 1, tr.y.size - 1)] - tr.y[k]) / SAMPLE_DT),
            )
        )
    return Scene(time=t, road=sc.road, vehicles=tuple(vehicles), ego_id=EGO_ID)


def run_closed_loop(
    controller: Controller,
    scenario: ScriptedScenario,
    truck: TruckParams | None = None,
    horizon: float = 6.0,
) -> HarnessResult:
    """Drive the truck plant with ``controller`` through the scripted ``scenario`` (the harness's own
    small loop: perfect perception, no faults, one plant step per control period, the scripted
    trajectories as the oracle's exact future)."""
    sc = scenario
    truck = truck or TruckParams()
    if abs(sc.dt / SAMPLE_DT - round(sc.dt / SAMPLE_DT)) > 1e-9:
        raise ValueError("run_closed_loop: scenario.dt must be a multiple of 0.05 s")
    stride = int(round(sc.dt / SAMPLE_DT))
    trajs = {v.id: v.trajectory(sc.road, sc.duration + horizon + 1.0) for v in sc.vehicles}
    plant = TruckPlant(truck)
    state = plant.reset(0.0, sc.ego_v0, 0.0, sc.grade)
    controller.reset()
    n = int(round(sc.duration / sc.dt))
    rec = {k: np.full(n, np.nan) for k in ("t", "x", "v", "a", "a_cmd", "gap", "lead_v", "solve_ms")}
    fallbacks: list[str | None] = []
    ego_y = float(sc.road.lane_center(sc.ego_lane))
    n_future = int(round(horizon / SAMPLE_DT)) + 1
    collided = False
    for i in range(n):
        t = i * sc.dt
        k = i * stride
        ego = VehicleState(
            id=EGO_ID,
            x=state.x,
            y=ego_y,
            lane=sc.ego_lane,
            v=state.v,
            a=state.a,
            length=truck.length,
            width=truck.width,
        )
        scene = _scene(sc, t, ego, trajs, k)
        future = None
        if controller.needs_true_future:
            future = {
                vid: Trajectory(
                    tr.t[k : k + n_future],
                    tr.x[k : k + n_future],
                    tr.y[k : k + n_future],
                    tr.v[k : k + n_future],
                    tr.lane[k : k + n_future],
                )
                for vid, tr in trajs.items()
            }
        obs = Observation(scene=scene, set_speed=sc.set_speed, dt=sc.dt, grade=sc.grade, true_future=future)
        cmd = controller.step(obs)
        lane_vehicles = vehicles_in_ego_lane(scene)
        lead = lane_vehicles[0] if lane_vehicles else None
        rec["t"][i], rec["x"][i], rec["v"][i], rec["a"][i] = t, state.x, state.v, state.a
        rec["a_cmd"][i], rec["solve_ms"][i] = cmd.accel, cmd.solve_ms
        rec["gap"][i] = (lead.rear - state.x) if lead is not None else np.inf
        rec["lead_v"][i] = lead.v if lead is not None else np.nan
        fallbacks.append(cmd.fallback)
        # a vehicle overlapping the lane whose body overlaps the truck's is a collision
        for other in scene.others:
            if (
                float(lane_overlap(other.y, other.width, sc.ego_lane, sc.road)) > 0.0
                and other.rear < state.x < other.x + truck.length
            ):
                collided = True
        state = plant.step(cmd.accel, sc.dt, sc.grade)
    fuel_model = CirclesFuelModel()
    rate = fuel_model.fuel_rate(rec["v"], rec["a"], sc.grade)
    metrics = _metrics(rec, rate, sc, truck, collided, fallbacks)
    return HarnessResult(
        controller=getattr(controller, "name", type(controller).__name__),
        scenario=sc.title,
        t=rec["t"],
        x=rec["x"],
        v=rec["v"],
        a=rec["a"],
        a_cmd=rec["a_cmd"],
        gap=rec["gap"],
        lead_v=rec["lead_v"],
        fallback=fallbacks,
        solve_ms=rec["solve_ms"],
        fuel_rate=rate,
        metrics=metrics,
    )


def _metrics(
    rec, rate, sc: ScriptedScenario, truck: TruckParams, collided: bool, fallbacks
) -> dict[str, float]:
    dt = sc.dt
    v, a, gap = rec["v"], rec["a"], rec["gap"]
    fuel = float(np.sum(rate) * dt)
    jerk = np.diff(a) / dt
    window = max(1, int(round(2.0 / dt)))
    avg_decel = -np.convolve(a, np.ones(window) / window, mode="valid")
    closing = v - np.nan_to_num(rec["lead_v"], nan=0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where((closing > 1e-6) & np.isfinite(gap), gap / closing, np.inf)
        tgap = np.where(np.isfinite(gap) & (v > 1.0), gap / np.maximum(v, 1e-6), np.inf)
    high = v > 20.0
    return {
        "fuel_g": fuel,
        "distance_m": float(rec["x"][-1] - rec["x"][0] + v[-1] * dt),
        "final_speed": float(v[-1]),
        "mean_speed": float(np.mean(v)),
        "collision": float(collided or np.nanmin(gap) <= 0.0),
        "min_gap_m": float(np.nanmin(gap)) if np.isfinite(np.nanmin(gap)) else math.inf,
        "min_ttc_s": float(np.min(ttc)),
        "time_below_0p8s_gap_s": float(np.sum(tgap < 0.8) * dt),
        "peak_decel": float(max(0.0, -np.min(a))),
        "peak_decel_2s_avg": float(max(0.0, np.max(avg_decel))) if avg_decel.size else 0.0,
        "peak_jerk": float(np.max(np.abs(jerk))) if jerk.size else 0.0,
        "peak_braking_jerk_above_20": float(np.max(-jerk[high[:-1]], initial=0.0)) if jerk.size else 0.0,
        "fallbacks": float(sum(f is not None for f in fallbacks)),
        "solve_ms_p50": float(np.nanmedian(rec["solve_ms"]))
        if np.any(np.isfinite(rec["solve_ms"]))
        else math.nan,
        "solve_ms_p99": float(np.nanpercentile(rec["solve_ms"], 99))
        if np.any(np.isfinite(rec["solve_ms"]))
        else math.nan,
        "max_power_excess_w": float(
            np.max((truck.effective_mass * a + truck.resistance_force(v, sc.grade)) * v - truck.max_power)
        ),
    }


def corrected_fuel(
    result: HarnessResult, reference: HarnessResult, truck: TruckParams | None = None
) -> float:
    """Fuel (g) corrected to the reference run's final speed (DESIGN.md):
    ``fuel + ½·m·(v_ref_end² − v_end²) / (η·LHV)``, η = 0.40, LHV = 42.8 MJ/kg."""
    m = (truck or TruckParams()).mass
    v_ref, v_end = reference.metrics["final_speed"], result.metrics["final_speed"]
    return result.metrics["fuel_g"] + 0.5 * m * (v_ref**2 - v_end**2) / (TANK_TO_WHEEL * DIESEL_LHV) * 1000.0


def standard_scenarios() -> list[ScriptedScenario]:
    """The harness's scenario table (titles are test ids)."""
    road = Road(n_lanes=2, speed_limit=27.0)
    return [
        ScriptedScenario("free-road", 60.0, 25.0, 20.0, (), road),
        ScriptedScenario("steady-following", 60.0, 25.0, 20.0, (ScriptedVehicle(1, 46.0, 20.0, 0),), road),
        ScriptedScenario(
            "lead-brakes-3",
            40.0,
            25.0,
            25.0,
            (ScriptedVehicle(1, 5.0 + 1.8 * 25.0 + 4.5, 25.0, 0, accel=((10.0, -3.0),)),),
            road,
        ),
        ScriptedScenario(
            "lead-oscillates",
            120.0,
            25.0,
            22.0,
            (
                ScriptedVehicle(
                    1,
                    50.0,
                    22.0,
                    0,
                    accel=tuple(
                        (t0, a)
                        for i in range(12)
                        for t0, a in (
                            ((10.0 * i), 0.5),
                            ((10.0 * i + 4.0), 0.0),
                            ((10.0 * i + 5.0), -0.5),
                            ((10.0 * i + 9.0), 0.0),
                        )
                    ),
                ),
            ),
            road,
        ),
        ScriptedScenario(
            "cut-in",
            50.0,
            25.0,
            24.0,
            (
                ScriptedVehicle(1, 200.0, 24.0, 0),
                ScriptedVehicle(2, 70.0, 22.0, 1, lane_change=(10.0, 0, 4.5)),
            ),
            road,
        ),
        ScriptedScenario(
            "close-cut-in",
            40.0,
            25.0,
            24.0,
            (
                ScriptedVehicle(1, 200.0, 24.0, 0),
                ScriptedVehicle(2, 40.0, 22.0, 1, lane_change=(8.0, 0, 4.5)),
            ),
            road,
        ),
    ]
