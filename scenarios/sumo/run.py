"""Running one scenario in SUMO (:func:`run_sumo_scenario`): the files generated, SUMO started, the
truck inserted, the frame's origin set, then the one loop (:func:`scenarios.sim.loop.run_loop`) over
:class:`scenarios.sumo.world.SumoWorld`."""

from __future__ import annotations

import dataclasses
import tempfile
import time as _time
from pathlib import Path
from typing import Any

from scenarios.sim.loop import run_loop
from scenarios.sim.options import SimOptions
from scenarios.sim.result import RunResult
from scenarios.spec import Scenario
from scenarios.sumo.backend import SumoError, SumoSim, choose_backend, require_sumo
from scenarios.sumo.demand import Demand, format_number, record_demand, record_extent
from scenarios.sumo.network import SumoNetwork, build_network
from scenarios.sumo.options import LANE_CHANGE_MODE_OFF, SPEED_MODE_OFF, TRUCK_ID, SumoOptions
from scenarios.sumo.oracle import SumoOracle
from scenarios.sumo.suite import write_native_demand
from scenarios.sumo.world import SumoWorld, insert_truck_native
from vehicle_models.roles import Controller

__all__ = ["run_sumo_scenario", "sumo_args"]


def sumo_args(
    network: SumoNetwork, demand: Demand, seed: int, dt: float, log: Path, with_state: bool
) -> list[str]:
    """The ``sumo`` command line of a run (``with_state``: its states can be saved for the oracle)."""
    args = [
        "--net-file",
        str(network.net_file),
        "--route-files",
        str(demand.routes_file),
        "--step-length",
        format_number(dt),
        "--begin",
        "0",
        "--seed",
        str(int(seed) % (2**31 - 1)),
        "--lanechange.duration",
        "4",  # continuous lane changes (lateral speed per vType: maxSpeedLat)
        "--collision.action",
        "warn",
        "--collision.check-junctions",
        "true",
        "--time-to-teleport",
        "-1",
        "--max-depart-delay",
        "10",
        "--no-step-log",
        "true",
        "--duration-log.disable",
        "true",
        "--no-warnings",
        "true",
        "--error-log",
        str(log),
        "--device.rerouting.probability",
        "0",
    ]
    if with_state:
        args += ["--save-state.rng", "true", "--save-state.precision", "10"]
    return args


def run_sumo_scenario(
    scenario: Scenario,
    controller: Controller,
    *,
    seed: int = 0,
    options: SimOptions | None = None,
    sumo_options: SumoOptions | None = None,
) -> RunResult:
    """Run ``controller`` through ``scenario`` in SUMO (see :mod:`scenarios.sumo`); the same contract as
    :func:`scenarios.sim.loop.run_scenario`: the controller is ``reset()`` first, nothing a controller
    does raises, and the :class:`RunResult` carries its metrics — with ``sumo_fuel_g`` (SUMO's HBEFA4
    fuel up to the distance), ``sumo_emission_class``, ``sumo_position_error_m`` /
    ``sumo_speed_error_mps`` (largest distance between SUMO's truck and the plant's) and ``sumo_backend``
    added. Raises :class:`SumoNotAvailable` without SUMO, ``ValueError`` for a scenario SUMO cannot
    represent and :class:`SumoError` when SUMO itself fails."""
    require_sumo()
    opts = options or SimOptions()
    sopts = sumo_options or SumoOptions()
    native = getattr(scenario, "sumo", None)
    if scenario.replay is not None:
        raise ValueError("SUMO co-simulation: replay scenarios have no SUMO driver (the leader is recorded)")
    backend = choose_backend(sopts.backend)
    tmp = None
    if sopts.keep_files:
        folder = Path(sopts.keep_files)
        folder.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="levelk-sumo-")
        folder = Path(tmp.name)
    try:
        return _run(scenario, controller, seed, opts, sopts, native, backend, folder)
    finally:
        if tmp is not None:
            tmp.cleanup()


def _run(
    scenario: Scenario,
    controller: Controller,
    seed: int,
    opts: SimOptions,
    sopts: SumoOptions,
    native: Any,
    backend: str,
    folder: Path,
) -> RunResult:
    wall0 = _time.perf_counter()
    dt = opts.dt
    distance = opts.distance if opts.distance is not None else scenario.distance
    truck = opts.truck
    road_spec = scenario.road
    lane_w = road_spec.lane_width
    if native is not None:
        x_origin_guess = sopts.native_insert_at
        ahead = 0.0
    else:
        behind, ahead = record_extent(scenario, opts)
        x_origin_guess = behind + sopts.upstream
    length = x_origin_guess + 150.0 + max(distance, 1.0) + ahead + sopts.downstream
    merge = None
    if scenario.merge is not None:
        merge = (scenario.merge.lane, x_origin_guess + scenario.merge.end)
    network = build_network(road_spec.n_lanes, lane_w, road_spec.speed_limit, length, folder, merge)
    sumo_seed = int(seed) * 1_000_003 + int(scenario.seed)
    warnings: list[str] = []
    if any(abs(g) > 0 for _, g in scenario.grade_profile):
        # the plant and the controller drive on the scenario's grade; SUMO's generated road is flat
        warnings.append("SUMO's network is flat: its fuel figure (sumo_fuel_g) ignores the scenario's grade")
    if native is not None:
        demand = write_native_demand(scenario, native, seed, network, folder, opts, sopts)
    else:
        demand = record_demand(scenario, seed, network, x_origin_guess, folder, opts, sopts)
    is_oracle = bool(getattr(controller, "needs_true_future", False))
    args = sumo_args(network, demand, sumo_seed, dt, folder / "sumo-errors.log", with_state=is_oracle)
    sim = SumoSim(args, backend)
    oracle: SumoOracle | None = None
    try:
        api = sim.api
        if native is not None:
            warm_steps = int(round(native.warmup / dt))
            for _ in range(warm_steps):
                api.simulationStep()
            x_origin = insert_truck_native(api, network, scenario, sopts, truck.length)
            api.simulationStep()
        else:
            x_origin = x_origin_guess
            api.simulationStep()  # inserts the record's vehicles at their depart positions
        if TRUCK_ID not in api.vehicle.getIDList():
            raise SumoError(f"SUMO did not insert the truck (see {folder / 'sumo-errors.log'})")
        frame = dataclasses.replace(
            network.frame, x_origin=x_origin, time_origin=float(api.simulation.getTime())
        )
        api.vehicle.setSpeedMode(TRUCK_ID, SPEED_MODE_OFF)
        api.vehicle.setLaneChangeMode(TRUCK_ID, LANE_CHANGE_MODE_OFF)
        present = set(api.vehicle.getIDList())
        for vid in demand.lc_off & present:
            api.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE_OFF)
        if is_oracle:
            oracle = SumoOracle(args, folder / "oracle-state.xml", opts, sopts.oracle_radius)
        world = SumoWorld(scenario, api, sim.backend, network, frame, demand, opts, sopts, oracle, warnings)
        return run_loop(world, scenario, controller, seed=seed, options=opts, wall0=wall0)
    finally:
        if oracle is not None:
            oracle.close()
        sim.close()
