"""Benchmarks of the MPC: solve time, solver comparison, grid study, closed-loop fuel (harness).

``levelk-acc bench mpc`` calls :func:`run`: p50/p99 solve time (ms) over a few hundred closed-loop
cycles for the default solver and for ipopt, with 1, 3 and 8 prediction hypotheses, and the
objective's relative difference between them on the same problems, and the SQP's stage function
evaluated compiled and in CasADi's virtual machine (:func:`stage_function_timing`), as JSON.

How the problems are made: the truck (TruckPlant) follows a lead whose speed oscillates while two
neighbours change into its lane (acc_mpc/harness.py); a scripted predictor gives, every cycle, the
first ``n`` hypotheses of a fixed list (the lead at constant speed, braking, accelerating; each
neighbour's cut-in, early and late). The default solver drives the loop; every request it solved is
solved again by ipopt (warm-started from ipopt's own previous solution, tolerance 1e-8), so the
objectives compare on identical problems.

``python -m acc_mpc.bench --solvers`` prints the solver table of docs/mpc.md (same recorded problems,
3 hypotheses, every candidate); ``--grid`` the grid study; ``--fuel`` the harness's fuel table.
Timings are wall-clock, single-threaded, on whatever machine runs them: medians and high percentiles,
never pass/fail thresholds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from acc_mpc.config import MPCConfig
from acc_mpc.harness import (
    ScriptedCutInPredictor,
    ScriptedScenario,
    ScriptedVehicle,
    corrected_fuel,
    run_closed_loop,
    standard_scenarios,
)
from acc_mpc.mpc import LongitudinalMPC, PlanRequest, PredictiveMPC
from vehicle_models.maneuvers.laws import quintic_s
from vehicle_models.roles import (
    Hypothesis,
    ScenePrediction,
    TargetPrediction,
    Trajectory,
    lane_occupancy,
)
from vehicle_models.scene import Road, Scene

__all__ = ["BenchPredictor", "bench_scenario", "record_requests", "run", "solver_table"]

TARGET = {"hypotheses": 3, "p50_ms": 2.0, "p99_ms": 5.0, "objective_rel_diff": 0.01}


def bench_scenario(duration: float = 40.0) -> ScriptedScenario:
    """Lead with an oscillating speed; two neighbours that change into the truck's lane."""
    road = Road(n_lanes=3, speed_limit=27.0)
    accel = tuple(
        (t0, a) for i in range(int(duration // 10) + 1) for t0, a in ((10.0 * i, 0.4), (10.0 * i + 5.0, -0.4))
    )
    return ScriptedScenario(
        "bench",
        duration,
        25.0,
        23.0,
        (
            ScriptedVehicle(1, 55.0, 23.0, 1, accel=accel),
            ScriptedVehicle(2, 90.0, 22.0, 0, lane_change=(14.0, 1, 4.5)),
            ScriptedVehicle(3, 120.0, 22.5, 2, lane_change=(26.0, 1, 4.5)),
        ),
        road,
        ego_lane=1,
    )


class BenchPredictor:
    """The first ``n`` hypotheses of a fixed list, every cycle (Predictor protocol)."""

    def __init__(self, scenario: ScriptedScenario, n: int, horizon: float = 6.0) -> None:
        self.n = n
        self.horizon = horizon
        self._cut_in = ScriptedCutInPredictor(scenario, cut_in_id=2, probability=1.0, horizon=horizon)

    def reset(self) -> None:
        """Stateless."""

    def _cv(self, scene: Scene, vid: int, accel: float, p: float, label: str) -> Hypothesis:
        veh = scene.vehicle(vid)
        t = scene.time + np.arange(0.0, self.horizon + 1e-9, 0.1)
        dt = t - scene.time
        v = np.maximum(veh.v + accel * dt, 0.0)
        x = veh.x + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
        traj = Trajectory(t, x, np.full(t.size, veh.y), v, np.full(t.size, veh.lane))
        occ = lane_occupancy(traj, veh.width, scene.ego.lane, scene.road)
        return Hypothesis(vid, p, traj, veh.length, veh.width, label, occ)

    def _lane_change(self, scene: Scene, vid: int, delay: float, p: float) -> Hypothesis | None:
        veh = scene.vehicle(vid)
        road = scene.road
        t = scene.time + np.arange(0.0, self.horizon + 1e-9, 0.1)
        dt = t - scene.time
        x = veh.x + veh.v * dt
        target = scene.ego.lane
        tau = np.clip((dt - delay) / 4.5, 0.0, 1.0)
        prof = quintic_s(tau)
        y = veh.y + (float(road.lane_center(target)) - veh.y) * prof
        lane = np.clip(road.lane_of(y), 0, road.n_lanes - 1)
        traj = Trajectory(t, x, y, np.full(t.size, veh.v), lane)
        occ = lane_occupancy(traj, veh.width, target, road)
        label = "left" if target > veh.lane else "right"
        return Hypothesis(vid, p, traj, veh.length, veh.width, label, occ)

    def predict(self, scene: Scene, targets: Sequence[int] | None = None) -> ScenePrediction:
        hyps: list[Hypothesis] = []
        ego_lane = scene.ego.lane
        lead = [v for v in scene.others if v.lane == ego_lane and v.x > scene.ego.x]
        lead_id = min(lead, key=lambda v: v.x).id if lead else None
        if lead_id is not None:
            hyps += [
                self._cv(scene, lead_id, 0.0, 0.6, "keep"),
                self._cv(scene, lead_id, -1.5, 0.25, "decelerate"),
            ]
        for vid, p_early in ((2, 0.4), (3, 0.3)):
            if vid in scene and scene.vehicle(vid).lane != ego_lane and scene.vehicle(vid).x > scene.ego.x:
                hyps.append(self._lane_change(scene, vid, 0.0, p_early))
        if lead_id is not None:
            hyps.append(self._cv(scene, lead_id, 0.8, 0.15, "accelerate"))
        for vid, p_late in ((2, 0.2), (3, 0.1)):
            if vid in scene and scene.vehicle(vid).lane != ego_lane and scene.vehicle(vid).x > scene.ego.x:
                hyps.append(self._lane_change(scene, vid, 1.5, p_late))
                hyps.append(self._cv(scene, vid, -1.0, 0.05, "decelerate"))
        # vehicles in the lane that are not the lead (after a cut-in): constant velocity
        for v in lead:
            if v.id != lead_id:
                hyps.append(self._cv(scene, v.id, 0.0, 1.0, "keep"))
        hyps = [h for h in hyps if h is not None][: self.n]
        out: dict[int, TargetPrediction] = {}
        for h in hyps:
            tp = out.get(h.vehicle_id)
            prev = tp.hypotheses if tp else ()
            out[h.vehicle_id] = TargetPrediction(h.vehicle_id, {"keep": 1.0}, (*prev, h))
        return ScenePrediction(scene.time, out)


def record_requests(n_hyp: int, cycles: int, config: MPCConfig | None = None) -> tuple[list, list]:
    """Drive the bench scenario with the default MPC; returns (requests, solve results)."""
    cfg = config or MPCConfig()
    sc = bench_scenario(duration=max(cycles * 0.05, 1.0))
    ctrl = PredictiveMPC(BenchPredictor(sc, n_hyp), cfg, name=f"bench{n_hyp}")
    requests: list[PlanRequest] = []
    results = []
    plan = ctrl.mpc.plan

    def recording(req: PlanRequest):
        out = plan(req)
        requests.append(req)
        results.append(out)
        return out

    ctrl.mpc.plan = recording  # type: ignore[method-assign]
    run_closed_loop(ctrl, sc)
    return requests[:cycles], results[:cycles]


def _replay(
    requests: Sequence[PlanRequest], solver: str, config: MPCConfig | None = None, budget_s: float = math.inf
):
    """Solve ``requests`` in order with ``solver`` (its own warm-start chain); stops after
    ``budget_s`` seconds (the remaining entries are NaN / not ok)."""
    mpc = LongitudinalMPC(config or MPCConfig(), solver=solver)
    ms, f, ok = [], [], []
    t_end = time.perf_counter() + budget_s
    for req in requests:
        if time.perf_counter() > t_end:
            ms.append(math.nan)
            f.append(math.nan)
            ok.append(False)
            continue
        plan = mpc.plan(req)
        res = plan.result
        ms.append(res.solve_ms if res is not None else math.nan)
        f.append(res.f if res is not None and res.success else math.nan)
        ok.append(bool(res is not None and res.success))
    _replay.last_qp_fallbacks = getattr(mpc.solver, "fallback_count", None)
    return np.array(ms), np.array(f), np.array(ok)


def _stats(ms: np.ndarray) -> dict[str, float]:
    ms = ms[np.isfinite(ms)]
    if ms.size == 0:
        return {"p50_ms": math.nan, "p95_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
    return {
        "p50_ms": round(float(np.percentile(ms, 50)), 3),
        "p95_ms": round(float(np.percentile(ms, 95)), 3),
        "p99_ms": round(float(np.percentile(ms, 99)), 3),
        "max_ms": round(float(np.max(ms)), 3),
    }


def _rel(f: np.ndarray, f_ref: np.ndarray) -> dict[str, float]:
    good = np.isfinite(f) & np.isfinite(f_ref)
    if not good.any():
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    rel = np.abs(f[good] - f_ref[good]) / np.maximum(np.abs(f_ref[good]), 1e-9)
    return {
        "p50": float(f"{np.percentile(rel, 50):.3g}"),
        "p99": float(f"{np.percentile(rel, 99):.3g}"),
        "max": float(f"{np.max(rel):.3g}"),
    }


def _machine() -> dict[str, object]:
    import casadi

    return {
        "python": platform.python_version(),
        "casadi": casadi.__version__,
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
    }


def stage_function_timing(evaluations: int = 2000, seed: int = 0) -> dict[str, object]:
    """One evaluation of the SQP's stage function (the 20 stages' cost, rows, Jacobians and weights)
    through the buffer interface, as the solver calls it: the median µs compiled to C
    (:mod:`acc_mpc.codegen`) and in CasADi's virtual machine, on the same random inputs, and whether
    the two outputs are the same bit for bit. ``compiled`` is False where no compiler was usable
    (both figures are then the virtual machine's)."""
    from acc_mpc.codegen import bind_buffer, compiled

    fn = LongitudinalMPC().ocp.stage_function
    fast = compiled(fn)
    rng = np.random.default_rng(seed)
    z = np.asfortranarray(rng.normal(0.0, 5.0, size=(fn.size1_in(0), fn.size2_in(0))))
    p = np.asfortranarray(rng.uniform(-2.0, 30.0, size=(fn.size1_in(1), fn.size2_in(1))))
    figures: dict[str, object] = {"evaluations": int(evaluations), "compiled": fast is not fn}
    outputs = []
    for name, f in (("compiled", fast), ("virtual_machine", fn)):
        out = np.zeros((f.size1_out(0), f.size2_out(0)), order="F")
        _buffer, evaluate = bind_buffer(f, [z, p], out)
        times = np.empty(evaluations)
        for i in range(evaluations):
            t0 = time.perf_counter()
            evaluate()
            times[i] = time.perf_counter() - t0
        figures[f"{name}_us_p50"] = round(float(np.median(times)) * 1e6, 2)
        outputs.append(out)
    figures["same_numbers"] = bool(np.array_equal(outputs[0], outputs[1], equal_nan=True))
    return figures


def run(args: argparse.Namespace | None = None) -> dict[str, object]:
    """The ``levelk-acc bench mpc`` figures (see the module docstring)."""
    cycles = getattr(args, "cycles", None) or (60 if getattr(args, "quick", False) else 300)
    if cycles < 10:
        raise ValueError("bench mpc: --cycles must be at least 10")
    cfg = MPCConfig()
    cases = []
    for n_hyp in (1, 3, 8):
        reqs, results = record_requests(n_hyp, cycles, cfg)
        ms_default = np.array([r.result.solve_ms if r.result is not None else math.nan for r in results])
        f_default = np.array(
            [r.result.f if r.result is not None and r.result.success else math.nan for r in results]
        )
        ms_ipopt, f_ipopt, ok_ipopt = _replay(reqs, "ipopt", cfg)
        used = [r.slots.n_used for r in results]
        cases.append(
            {
                "hypotheses": n_hyp,
                "slots_used_median": float(np.median(used)),
                "cycles": len(reqs),
                cfg.solver: _stats(ms_default),
                "ipopt": _stats(ms_ipopt),
                "objective_rel_diff": _rel(f_default, f_ipopt),
                "fallbacks": int(sum(r.fallback is not None for r in results)),
                "ipopt_failures": int(np.sum(~ok_ipopt)),
            }
        )
    target_case = next(c for c in cases if c["hypotheses"] == TARGET["hypotheses"])
    meets = (
        target_case[cfg.solver]["p50_ms"] <= TARGET["p50_ms"]
        and target_case[cfg.solver]["p99_ms"] <= TARGET["p99_ms"]
        and target_case["objective_rel_diff"]["p99"] <= TARGET["objective_rel_diff"]
    )
    return {
        "benchmark": "mpc",
        "default_solver": cfg.solver,
        "grid": {"n_steps": cfg.n_steps, "first_step_s": cfg.first_step, "horizon_s": cfg.horizon},
        "max_hypothesis_slots": cfg.max_hypotheses,
        "cases": cases,
        "stage_function": stage_function_timing(),
        "target": TARGET,
        "meets_target": bool(meets),
        "machine": _machine(),
    }


# ------------------------------------------------------------------------------------------------
# studies for docs/mpc.md (python -m acc_mpc.bench --solvers | --grid | --fuel)
# ------------------------------------------------------------------------------------------------
SOLVER_CANDIDATES = (
    "sqp-riccati",
    "rti-riccati",
    "ipopt",
    "fatrop",
    "sqpmethod-osqp",
    "sqpmethod-piqp",
    "sqpmethod-qpoases",
    "sqpmethod-hpipm",
    "sqp-osqp",
    "sqp-qpsolvers",
    "sqp-piqp",
    "rti-piqp",
)


def solver_table(
    cycles: int = 100, n_hyp: int = 3, solvers: Sequence[str] = SOLVER_CANDIDATES, budget_s: float = 60.0
) -> dict:
    """Every candidate on the same recorded problems: time, objective vs ipopt, failures (each
    candidate gets ``budget_s`` seconds; problems it did not reach count as not solved)."""
    cfg = replace(MPCConfig(), max_hypotheses=max(n_hyp, 1))
    reqs, _ = record_requests(n_hyp, cycles, cfg)
    _, f_ref, _ = _replay(reqs, "ipopt", cfg)
    rows = []
    for name in solvers:
        t0 = time.perf_counter()
        try:
            ms, f, ok = _replay(reqs, name, cfg, budget_s=budget_s)
        except Exception as exc:
            rows.append({"solver": name, "error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:120]}"})
            continue
        stats = _stats(ms)
        rows.append(
            {
                "solver": name,
                "median_ms": stats["p50_ms"],
                "p95_ms": stats["p95_ms"],
                "max_ms": stats["max_ms"],
                "objective_rel_diff_vs_ipopt": _rel(f, f_ref),
                "solved": int(np.sum(np.isfinite(ms))),
                "qp_fallbacks_to_piqp": getattr(_replay, "last_qp_fallbacks", None),
                "failures": int(np.sum(~ok & np.isfinite(ms))),
                "wall_s": round(time.perf_counter() - t0, 1),
            }
        )
        print(json.dumps(rows[-1]), file=sys.stderr)
    return {
        "cycles": len(reqs),
        "hypotheses": n_hyp,
        "slots": cfg.max_hypotheses,
        "rows": rows,
        "machine": _machine(),
    }


GRIDS = (
    ("N=20 geometric, first 0.1 s (default)", 20, 0.1),
    ("N=50 uniform 0.1 s", 50, 0.1),
    ("N=25 uniform 0.2 s", 25, 0.2),
    ("N=12 geometric, first 0.1 s", 12, 0.1),
    ("N=10 uniform 0.5 s", 10, 0.5),
)


def grid_study(
    titles: Sequence[str] = ("lead-oscillates", "cut-in", "lead-brakes-3", "close-cut-in"),
) -> dict:
    """Closed-loop fuel, safety and solve time of mpc-oracle (the grid's effect without prediction
    errors) and mpc-cv on several grids."""
    scs = {s.title: s for s in standard_scenarios()}
    rows = []
    for label, n, first in GRIDS:
        cfg = replace(MPCConfig(), n_steps=n, first_step=first)
        for title, oracle in ((t, o) for t in titles for o in (True, False)):
            sc = scs[title]
            if oracle:
                ctrl = PredictiveMPC(None, cfg, oracle=True)
            else:
                from acc_mpc.predictors import ConstantVelocityPredictor

                ctrl = PredictiveMPC(ConstantVelocityPredictor(), cfg, name="mpc-cv")
            res = run_closed_loop(ctrl, sc)
            m = res.metrics
            rows.append(
                {
                    "grid": label,
                    "controller": ctrl.name,
                    "scenario": title,
                    "fuel_g": round(m["fuel_g"], 1),
                    "distance_m": round(m["distance_m"], 1),
                    "final_speed": round(m["final_speed"], 2),
                    "min_gap_m": round(m["min_gap_m"], 1),
                    "peak_decel": round(m["peak_decel"], 2),
                    "peak_jerk": round(m["peak_jerk"], 2),
                    "solve_ms_p50": round(m["solve_ms_p50"], 2),
                    "fallbacks": int(m["fallbacks"]),
                }
            )
            print(json.dumps(rows[-1]), file=sys.stderr)
    return {"rows": rows, "machine": _machine()}


def fuel_table() -> dict:
    """Harness fuel of every controller on every harness scenario: corrected to cth's final speed,
    per distance (the runs last the same time, not the same distance)."""
    from acc_mpc.baselines import make_controller

    rows = []
    for sc in standard_scenarios():
        ref = run_closed_loop(make_controller("cth"), sc)
        ctrls = [make_controller("cth"), make_controller("mpc-cv"), make_controller("mpc-oracle")]
        cut_in = next((v.id for v in sc.vehicles if v.lane_change is not None), None)
        if cut_in is not None:
            for p in (0.9, 0.5, 0.1):
                ctrls.append(
                    PredictiveMPC(
                        ScriptedCutInPredictor(sc, cut_in, p), MPCConfig(), name=f"mpc-scripted-p{p}"
                    )
                )
        for ctrl in ctrls:
            res = ref if ctrl.name == "cth" else run_closed_loop(ctrl, sc)
            m = res.metrics
            fc = corrected_fuel(res, ref)
            per_km = 1000.0 * fc / m["distance_m"]
            ref_per_km = 1000.0 * ref.metrics["fuel_g"] / ref.metrics["distance_m"]
            rows.append(
                {
                    "scenario": sc.title,
                    "controller": ctrl.name,
                    "fuel_g": round(m["fuel_g"], 1),
                    "fuel_corrected_g": round(fc, 1),
                    "g_per_km_corrected": round(per_km, 1),
                    "vs_cth_pct": round(100 * (per_km / ref_per_km - 1), 1),
                    "distance_m": round(m["distance_m"], 1),
                    "distance_vs_cth_pct": round(100 * (m["distance_m"] / ref.metrics["distance_m"] - 1), 2),
                    "collision": bool(m["collision"]),
                    "min_gap_m": round(m["min_gap_m"], 1),
                    "min_ttc_s": round(m["min_ttc_s"], 1) if math.isfinite(m["min_ttc_s"]) else None,
                    "peak_decel": round(m["peak_decel"], 2),
                    "peak_jerk": round(m["peak_jerk"], 2),
                    "fallbacks": int(m["fallbacks"]),
                }
            )
            print(json.dumps(rows[-1]), file=sys.stderr)
    return {
        "rows": rows,
        "fuel_model": "CirclesFuelModel",
        "correction": "η=0.40, LHV=42.8 MJ/kg",
        "machine": _machine(),
    }


class _StdoutToStderr:
    """Send file descriptor 1 to stderr while solvers that print banners at C level (qpOASES) run,
    so that stdout stays valid JSON."""

    def __enter__(self):
        sys.stdout.flush()
        self._saved = os.dup(1)
        os.dup2(2, 1)
        return self

    def __exit__(self, *exc):
        sys.stdout.flush()
        os.dup2(self._saved, 1)
        os.close(self._saved)
        return False


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m acc_mpc.bench", description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--solvers", action="store_true", help="solver comparison table")
    group.add_argument("--grid", action="store_true", help="grid study")
    group.add_argument("--fuel", action="store_true", help="harness fuel table")
    parser.add_argument("--cycles", type=int, default=None)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--only", default=None, help="comma-separated solver names (with --solvers)")
    args = parser.parse_args(argv)
    if args.solvers:
        names = tuple(args.only.split(",")) if args.only else SOLVER_CANDIDATES
        with _StdoutToStderr():
            out = solver_table(cycles=args.cycles or 100, solvers=names)
    elif args.grid:
        out = grid_study()
    elif args.fuel:
        out = fuel_table()
    else:
        out = run(args)
    json.dump(out, sys.stdout, indent=2, default=float)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
