"""``levelk-acc bench sim``: the closed loop's real-time factor (simulated seconds per wall second).

The product (``mpc-levelk``: the MPC with the fused SVM + level-k predictor, with its default options;
the level-k predictor alone when no default fusion model is cached yet — the output says which)
drives a three-lane highway with 8 traffic vehicles (IDM/MOBIL and level-k drivers), single-threaded
(BLAS pools limited to one thread), after a short untimed warm-up (JIT caches, solver build).

Reported: the real-time factor (target ≥ 20×) from wall time, and the same from this thread's CPU
time (``cpu_realtime_factor``: on a shared machine the wall clock also counts the time the thread
waited for a core; the load average at start and end is printed beside them); per control cycle the
wall time of the controller, of its MPC solve (as the solver reports it) and of the rest of the
simulation (p50/p99/mean ms; the real-time factor follows the means); and per *prediction* — the
cycles on which the predictor ran (every ``predict_every``-th) — its time and the level-k
predictor's share of it (``levelk_ms_*``, timed around its ``predict`` for this benchmark only), plus
the number of level-k games per prediction, and the MPC's SQP iterations per cycle and interior-point
iterations per QP (from each command's ``info``).

``python -m scenarios.bench [--cycles N] [--seed S] [--predict-every N] [--levelk-scope all|ego-game]``
runs the same benchmark with other ``mpc-levelk`` options (docs/performance.md uses it to measure
them side by side).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from scenarios.metrics import percentile
from scenarios.sim import SimOptions, run_scenario
from scenarios.spec import EgoSpec, RandomTrafficSpec, RoadSpec, Scenario

__all__ = ["bench_scenario", "bench_sim", "run"]

TARGET_RTF = 20.0
N_TRAFFIC = 8


def bench_scenario(duration: float, seed: int = 0) -> Scenario:
    """Three lanes, 8 random vehicles (half IDM/MOBIL, half level-k), the truck at 23 m/s."""
    return Scenario(
        title="bench: highway, 8 vehicles",
        description="real-time factor benchmark",
        distance=10_000.0,  # never reached: the run lasts `duration`
        duration=duration,
        road=RoadSpec(n_lanes=3, speed_limit=27.8),
        ego=EgoSpec(lane=1, speed=23.0, set_speed=25.0),
        random_traffic=RandomTrafficSpec(
            n_vehicles=N_TRAFFIC, ahead=220.0, behind=100.0, speed_mean=24.0, level_mix=(0.5, 0.2, 0.15, 0.15)
        ),
        seed=seed,
    )


def _stats(values, digits: int = 3) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"p50": math.nan, "p99": math.nan, "mean": math.nan}
    return {
        "p50": round(percentile(v, 50), digits),
        "p99": round(percentile(v, 99), digits),
        "mean": round(float(v.mean()), digits),
    }


def _find(obj: Any, cls_name: str, depth: int = 4) -> Any:
    """The first object of class ``cls_name`` down the chain of ``.predictor`` / ``.levelk``."""
    for _ in range(depth):
        if obj is None or type(obj).__name__ == cls_name:
            return obj
        obj = getattr(obj, "predictor", None) or getattr(obj, "levelk", None)
    return obj if obj is not None and type(obj).__name__ == cls_name else None


def _timed(obj: Any, name: str, log: list[float]) -> None:
    """Wrap ``obj.name`` (an instance attribute, this object only) to append its wall ms to ``log``."""
    inner = getattr(obj, name)

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            log.append((time.perf_counter() - t0) * 1e3)

    setattr(obj, name, wrapper)


def bench_sim(
    cycles: int = 1200, seed: int = 0, options: Mapping[str, Any] | None = None, model: str | None = "default"
) -> dict[str, Any]:
    """The benchmark of the module docstring: ``cycles`` control cycles of ``mpc-levelk`` with
    ``options`` (its controller options; default: the product's), the default fusion model
    (``model="default"``) or ``model`` (a file, ``None``: level-k alone)."""
    from scenarios.campaign import limit_threads
    from scenarios.controllers import ControllerSpec, build_controller
    from scenarios.default_model import default_model_path

    limit_threads()
    dt = SimOptions().dt
    if model == "default":
        model_path = default_model_path(train=False)
        model = str(model_path) if model_path.is_file() else None
    spec = ControllerSpec("mpc-levelk", model=model, options=dict(options or {}))
    # warm-up: numba caches, CasADi problem build, first solves
    run_scenario(bench_scenario(2.0, seed), build_controller(spec), seed=seed)
    controller = build_controller(spec)
    predict_ms: list[float] = []
    levelk_ms: list[float] = []
    games: list[int] = []
    top = getattr(controller, "predictor", None)
    fresh = _find(top, "FusedPredictor") or _find(top, "LevelKPredictor")
    levelk = _find(top, "LevelKPredictor")
    if fresh is not None:
        _timed(fresh, "predict", predict_ms)
    if levelk is not None:
        _timed(levelk, "predict", levelk_ms)
        inner = levelk.predict

        def count_games(*args, **kwargs):
            out = inner(*args, **kwargs)
            games.append(len(getattr(levelk, "last_solutions", ())))
            return out

        levelk.predict = count_games
    sqp_iters: list[float] = []
    qp_iters: list[float] = []
    step = controller.step

    def count_iterations(obs):
        cmd = step(obs)
        info = getattr(cmd, "info", None) or {}
        if "iterations" in info:
            sqp_iters.append(info["iterations"])
            qp_iters.append(info.get("qp_iterations", math.nan))
        return cmd

    controller.step = count_iterations
    scenario = bench_scenario(cycles * dt, seed)
    load_start = os.getloadavg()
    t0, c0 = time.perf_counter(), time.thread_time()
    result = run_scenario(scenario, controller, seed=seed)
    wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    load_end = os.getloadavg()
    s = result.series
    sim_time = float(s["t"][-1] - s["t"][0])
    ctrl_ms = np.asarray(s["controller_ms"], dtype=float)
    n = int(np.count_nonzero(np.isfinite(ctrl_ms)))
    other_ms = (wall * 1e3 - float(np.nansum(ctrl_ms))) / max(n, 1)
    rtf = sim_time / wall if wall > 0 else math.nan
    ctrl, solve = _stats(ctrl_ms), _stats(s["solve_ms"])
    pred, lk = _stats(predict_ms), _stats(levelk_ms)
    opts = dict(spec.options)
    return {
        "target": "sim",
        "controller": "mpc-levelk",
        "options": opts,
        "predictor": "fused SVM + level-k (default model)"
        if model
        else "level-k alone (no cached fusion model)",
        "model": model,
        "traffic_vehicles": int(result.n_vehicles),
        "cycles": n,
        "simulated_s": round(sim_time, 3),
        "wall_s": round(wall, 3),
        "realtime_factor": round(rtf, 2),
        "cpu_realtime_factor": round(sim_time / cpu, 2) if cpu > 0 else math.nan,
        "target_realtime_factor": TARGET_RTF,
        "meets_target": bool(rtf >= TARGET_RTF),
        "load_average_1min": [round(load_start[0], 2), round(load_end[0], 2)],
        "controller_ms_p50": ctrl["p50"],
        "controller_ms_p99": ctrl["p99"],
        "controller_ms_mean": ctrl["mean"],
        "solve_ms_p50": solve["p50"],
        "solve_ms_p99": solve["p99"],
        "solve_ms_mean": solve["mean"],
        "predictions": len(predict_ms),
        "predict_ms_p50": pred["p50"],
        "predict_ms_p99": pred["p99"],
        "predict_ms_mean": pred["mean"],
        "levelk_ms_p50": lk["p50"],
        "levelk_ms_p99": lk["p99"],
        "levelk_ms_mean": lk["mean"],
        "levelk_games_per_prediction": round(float(np.mean(games)), 2) if games else math.nan,
        "sqp_iterations_per_cycle": round(float(np.mean(sqp_iters)), 2) if sqp_iters else math.nan,
        "qp_iterations_per_sqp_iteration": round(float(np.nansum(qp_iters) / np.sum(sqp_iters)), 1)
        if sqp_iters
        else math.nan,
        "simulation_ms_per_cycle": round(other_ms, 3),
        "fallbacks": int(np.count_nonzero(s["fallback"])),
        "single_threaded": True,
    }


def run(args: Any) -> dict[str, Any]:
    """Benchmark entry point for ``levelk-acc bench sim`` (``args.cycles``, ``args.seed``, ``args.quick``)."""
    cycles = (
        args.cycles if getattr(args, "cycles", None) else (200 if getattr(args, "quick", False) else 1200)
    )
    return bench_sim(int(cycles), int(getattr(args, "seed", 0) or 0))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="bench sim with other mpc-levelk options")
    ap.add_argument("--cycles", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--predict-every", type=int, default=None)
    ap.add_argument("--levelk-scope", default=None, choices=("all", "ego-game"))
    ap.add_argument("--model", default="default", help="fusion model file ('default': the cached one)")
    args = ap.parse_args(argv)
    options: dict[str, Any] = {}
    if args.predict_every is not None:
        options["predict_every"] = args.predict_every
    if args.levelk_scope is not None:
        options["levelk_scope"] = args.levelk_scope
    print(json.dumps(bench_sim(args.cycles, args.seed, options, args.model), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
