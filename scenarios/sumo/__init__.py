"""Co-simulation with Eclipse SUMO: the truck driven by the project's controllers in SUMO's traffic.

``levelk-acc evaluate --simulator sumo`` (and any caller of :func:`run_sumo_scenario`, which has the
signature of :func:`scenarios.sim.loop.run_scenario` and returns the same
:class:`~scenarios.sim.result.RunResult`) replaces the project's own traffic by SUMO's: its drivers
(Krauss or IDM car following, LC2013 lane changing) and its heavy-duty emission model were written
by others, so a controller is no longer graded only against drivers built from the project's models.

What the project generates (all files in a temporary folder per run)
    * the network: a straight multi-lane highway along +x (plain node/edge/connection XML turned into
      ``road.net.xml`` by SUMO's ``netconvert``); an on-ramp merge is a lane drop (the record's
      ``merge`` lane ends at ``end``: two edges, the second without that lane; only the rightmost or
      the leftmost lane can end);
    * the routes and demand (``road.rou.xml``): for a project scenario record, one vehicle and one
      vType per vehicle of the record's traffic — listed *and* seeded random vehicles, drawn with the
      same generator and seeds as the project's simulator (the traffic's own driver table), so
      both simulators start from the same scene; for a SUMO-native scenario
      (:mod:`scenarios.sumo.suite`) flows per lane with a ``vTypeDistribution`` of Krauss drivers whose
      ``sigma``, ``tau``, ``lcAssertive``, … are spread (no project model shapes them), simulated for a
      warm-up before the truck is inserted into a gap.

Record vehicles in SUMO
    * ``idm`` drivers → SUMO's IDM with the record's parameters (``accel = a_max``, ``decel = b_comf``,
      ``tau = time_gap``, ``minGap = s0``, ``delta = 4``) and desired speed (``speedFactor = v0 /
      speed limit``); lane changes by LC2013 with ``lcCooperative = 2·politeness``.
    * level-k drivers (``level0/1/2``) cannot exist in SUMO (no game is played): they get the same IDM
      and an LC2013 personality standing for the level: level-0 pushy (``lcAssertive`` 2,
      ``lcCooperative`` 0.1, ``lcSpeedGain`` 2), level-1 middle (1.2, 0.6, 1.2), level-2 cautious
      (0.8, 1.0, 0.8).
    * lane changes are continuous (``--lanechange.duration`` on, the lateral speed of each vehicle
      ``maxSpeedLat = lane width / its lane-change duration``; SUMO's profile is linear, not quintic);
      a vehicle without lane changes, or with scripted ones, has ``laneChangeMode 0``.
    * scripted events, by time as in the project: ``brake`` → ``setSpeed`` ramping down at ``decel``
      (speed mode 27: safe speed kept, so it brakes harder if its leader demands it, its own comfort
      deceleration ignored), released after ``duration``; ``speed`` → ``setSpeedFactor`` ramped;
      ``lane_change`` → ``changeLane`` with ``maxSpeedLat = width / duration``, whatever the gaps.
    * record vehicles are inserted with ``insertionChecks="none"``: the record's initial scene is
      honoured exactly, even where SUMO would call it unsafe.
    * replays (a recorded NGSIM leader) are refused: there is no SUMO driver in them.

The modules: :mod:`~scenarios.sumo.backend` (is SUMO installed, a running simulation),
:mod:`~scenarios.sumo.options`, :mod:`~scenarios.sumo.network` (the network and the frame),
:mod:`~scenarios.sumo.demand` (a record's vehicles), :mod:`~scenarios.sumo.suite` (SUMO-native
scenarios and their flows), :mod:`~scenarios.sumo.events`, :mod:`~scenarios.sumo.oracle`,
:mod:`~scenarios.sumo.world` (SUMO as the loop's world), :mod:`~scenarios.sumo.run`.

Each 50 ms cycle (SUMO's step length is the control period; the loop is :mod:`scenarios.sim.loop`'s)
    1. **Truth** from SUMO: every vehicle's ``getPosition`` (the front bumper's centre in network
       coordinates, lateral offset of a lane change included), speed, acceleration, length, width; the
       lateral speed is the change of ``y`` over the step.
    2. **Frame conversion, in one place** (:class:`SumoFrame`): project ``x`` = network ``x`` − the
       truck's network ``x`` at t = 0 (both front bumpers), project ``y`` = network ``y`` − the road's
       right edge (lanes spread to the right of the edge line, so the right edge is
       ``−n_lanes·width``), project time = SUMO time − SUMO time at the truck's t = 0; lanes from ``y``
       (0 = rightmost, as SUMO's lane index 0 on the full-width edge; after a lane drop on the right
       SUMO's index shifts by one, the project's lane does not). The frame is read from the generated
       network itself (its lane shapes, parsed with :mod:`defusedxml`).
    3. **Perception** (:class:`scenarios.perception.Perception`, the same sensor model, noise and fault
       options as the project's simulator) turns the truth into the controller's ``Scene``.
    4. **Controller** ``step`` (timed; the same safe-step rules: an exception, an absurd command, an
       injected controller fault → the simulator's safe braking).
    5. **Plant**: the project's :class:`~vehicle_models.truck.TruckPlant` (lag, dead time, power and
       brake limits) integrates the command over five 10 ms substeps, and the truck in SUMO is set to
       the plant's state: ``moveToXY`` to the plant's position and ``setSpeed`` to its speed, with
       speed mode 0 and lane-change mode 0 — SUMO's own car following of the truck is off and both
       simulators drive the *same* truck; only the traffic differs. Each cycle checks that SUMO's
       truck is where the plant is (``sumo_position_error_m``).
    6. ``simulationStep``; collisions are checked geometrically as in the project's simulator (SUMO's
       ``--collision.action warn`` only reports its own).

Fuel, twice
    The project's evaluation model (CIRCLES Class 8, :func:`scenarios.metrics.run_metrics`, over the
    plant's 10 ms samples) and SUMO's own emission model for the truck: ``emissionClass``
    :data:`TRUCK_EMISSION_CLASS` = ``HBEFA4/TT_AT_gt20-28t_Euro-VI_D-E`` (HBEFA 4.2 articulated
    tractor-trailer, 20–28 t, Euro VI D–E: the mass class of the project's 25.1 t truck; SUMO 1.28's
    default model family; the PHEMlight heavy-duty data are not shipped with the PyPI wheel).
    ``traci.vehicle.getFuelConsumption`` returns mg/s for the last step (SUMO ≥ 1.14; the wheel's
    ``emissions.volumetric-fuel`` option is off), integrated here over the steps up to the scenario
    distance (``sumo_fuel_g``). Both get the same kinetic-energy correction in the report.

Grade and map features
    The scenario's grade profile drives the plant and the controller, as in the project's simulator;
    SUMO's generated network is flat, so SUMO's own fuel figure ignores the grade (the run's warnings
    say so). The truck's perception is told the road with its merge lane's end in the run's frame
    (:func:`scenarios.sumo.world.sumo_road`).

The oracle's true future in SUMO
    Every :attr:`SimOptions.oracle_refresh` s the main simulation saves its state (``saveState``, RNG
    included, full precision) and a *second* SUMO (``traci``, its own process) loads it and runs
    ``oracle_horizon + oracle_refresh`` s ahead with the truck at constant speed; the main run itself
    is never reloaded (SUMO's state files do not restore every lane-change internal exactly, and a
    reload would perturb the oracle's own traffic). The look-ahead is therefore SUMO's own prediction
    of SUMO's traffic, exact only as far as the state restores and the truck holds its speed; with
    Krauss ``sigma > 0`` the drivers are random and no look-ahead can be exact. The run measures it
    (``oracle_future_err_m``, as in the project's simulator).

Headless through ``libsumo`` (in process, fast) with a ``traci`` fallback (a ``sumo`` process over a
socket); never the GUI. Install: ``pip install "levelk-acc[sumo]"``.
"""

from scenarios.sumo.backend import (
    INSTALL_HINT,
    SumoError,
    SumoNotAvailable,
    require_sumo,
    sumo_available,
    sumo_versions,
)
from scenarios.sumo.network import SumoFrame, SumoNetwork, build_network
from scenarios.sumo.options import TRUCK_EMISSION_CLASS, SumoOptions
from scenarios.sumo.run import run_sumo_scenario
from scenarios.sumo.world import SumoWorld, sumo_fuel_to

__all__ = [
    "INSTALL_HINT",
    "TRUCK_EMISSION_CLASS",
    "SumoError",
    "SumoFrame",
    "SumoNetwork",
    "SumoNotAvailable",
    "SumoOptions",
    "SumoWorld",
    "build_network",
    "require_sumo",
    "run_sumo_scenario",
    "sumo_available",
    "sumo_fuel_to",
    "sumo_versions",
]
