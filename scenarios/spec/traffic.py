"""Parameters of the simulated traffic and the truck's body as the traffic sees it (plain records).

:class:`TrafficConfig` holds the traffic simulation's parameters (MOBIL period, level-k decision
interval, lane-change durations, the car-following and maneuver models of the level-k drivers); the
module constants are the traffic's fixed model values and the driver-kind codes of its arrays.
:class:`Body` is what the simulator hands the traffic each step. The traffic itself is
:mod:`scenarios.traffic`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from vehicle_models.config import require
from vehicle_models.drivers import MOBILParams
from vehicle_models.maneuvers import CarFollowingParams, ManeuverParams

__all__ = [
    "IDM_B_MAX",
    "IDM_DELTA",
    "LEVEL_OF_KIND",
    "REPLAY_KIND",
    "TRUCK_IDM_A_MAX",
    "TRUCK_IDM_B_COMF",
    "TRUCK_LENGTH",
    "TRUCK_MAX_SPEED",
    "TRUCK_WIDTH",
    "Body",
    "TrafficConfig",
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
