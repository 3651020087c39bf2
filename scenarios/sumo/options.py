"""How a co-simulation runs (:class:`SumoOptions`) and the constants of SUMO's control interface the
project uses (the truck's id and emission class, speed and lane-change modes)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle_models.config import require

__all__ = [
    "LANE_CHANGE_MODE_DEFAULT",
    "LANE_CHANGE_MODE_OFF",
    "MG_PER_G",
    "SPEED_MODE_ALL_CHECKS",
    "SPEED_MODE_HARD_BRAKE",
    "SPEED_MODE_OFF",
    "TRUCK_EMISSION_CLASS",
    "TRUCK_ID",
    "SumoOptions",
]

TRUCK_ID = "truck"
TRUCK_EMISSION_CLASS = "HBEFA4/TT_AT_gt20-28t_Euro-VI_D-E"
SPEED_MODE_ALL_CHECKS = 31  # SUMO's default: safe speed, accel/decel limits, right of way, red lights
SPEED_MODE_HARD_BRAKE = 27  # as 31 but the vType's deceleration limit off (bit 2): a scripted hard brake
SPEED_MODE_OFF = 0  # the truck: no SUMO check at all, the plant decides
LANE_CHANGE_MODE_OFF = 0  # no autonomous lane change; TraCI requests executed whatever the gaps
LANE_CHANGE_MODE_DEFAULT = 1621  # SUMO's default (LC2013 strategic, cooperative, speed gain, keep right)
MG_PER_G = 1000.0


@dataclass(frozen=True)
class SumoOptions:
    """How the co-simulation runs (SI). The defaults are those of the SUMO suite in docs/sumo.md."""

    backend: str = "auto"  # auto (libsumo, else traci) | libsumo | traci
    emission_class: str = TRUCK_EMISSION_CLASS
    upstream: float = 200.0  # m of road behind the last record vehicle behind the truck
    downstream: float = 900.0  # m of road beyond the scenario distance plus the farthest vehicle ahead
    native_insert_at: float = 1200.0  # m from the road's start where the truck joins native traffic
    native_gap: float = 30.0  # m, the least clearance ahead of the truck's front when it joins (also behind)
    oracle_radius: float = 400.0  # m around the truck whose vehicles the oracle's look-ahead follows
    keep_files: str | None = None  # folder to keep the generated SUMO files in (default: a temp folder)

    def __post_init__(self) -> None:
        require(
            self.backend in ("auto", "libsumo", "traci"), "SumoOptions", "backend", "auto, libsumo or traci"
        )
        require(self.emission_class.count("/") == 1, "SumoOptions", "emission_class", "'MODEL/CLASS'")
        for name in ("upstream", "downstream", "native_insert_at", "native_gap", "oracle_radius"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, "SumoOptions", name, "positive")
