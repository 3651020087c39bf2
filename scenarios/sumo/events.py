"""The record's scripted events, by time as in the project, applied to a running SUMO: ``brake`` →
``setSpeed`` ramping down at ``decel`` (speed mode 27: safe speed kept, so it brakes harder if its
leader demands it, its own comfort deceleration ignored), released after ``duration``; ``speed`` →
``setSpeedFactor`` ramped; ``lane_change`` → ``changeLane`` with ``maxSpeedLat = width / duration``,
whatever the gaps.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from scenarios.spec import EventSpec
from scenarios.sumo.network import SumoFrame
from scenarios.sumo.options import SPEED_MODE_ALL_CHECKS, SPEED_MODE_HARD_BRAKE

__all__ = ["SumoEvents"]


class SumoEvents:
    """The record's time-triggered events, applied to a running SUMO (main or the oracle's look-ahead).

    Plain data (deep-copied for a look-ahead): which events started, their start speeds and desired
    speeds, the lane-change requests active."""

    def __init__(
        self,
        events: Sequence[EventSpec],
        speed_limit: float,
        lane_width: float,
        speed_factor: Mapping[str, float],
    ) -> None:
        self.events = tuple(events)
        self.limit = float(speed_limit)
        self.lane_width = float(lane_width)
        self.factor = dict(speed_factor)
        self.state: dict[int, dict[str, float]] = {}
        self.speed_modes: dict[str, int] = {}  # TraCI settings a reloaded state would lose
        self.lc_requests: dict[str, tuple[int, float]] = {}  # vehicle → (target project lane, until s)

    def apply(self, api: Any, t: float, dt: float, present: set[str], frame: SumoFrame) -> None:
        """Set this cycle's commands for the step from project time ``t`` to ``t + dt``."""
        for k, ev in enumerate(self.events):
            vid = f"v{ev.vehicle}"
            if t + 1e-9 < ev.time or vid not in present:
                continue
            st = self.state.setdefault(k, {})
            if st.get("done"):
                continue
            if ev.kind == "brake":
                if "v0" not in st:
                    st["v0"] = float(api.vehicle.getSpeed(vid))
                    api.vehicle.setSpeedMode(vid, SPEED_MODE_HARD_BRAKE)
                    self.speed_modes[vid] = SPEED_MODE_HARD_BRAKE
                end = ev.time + ev.duration
                if t + dt >= end - 1e-9:
                    api.vehicle.setSpeed(vid, -1.0)  # back to its driver model
                    api.vehicle.setSpeedMode(vid, SPEED_MODE_ALL_CHECKS)
                    self.speed_modes.pop(vid, None)
                    st["done"] = 1.0
                else:
                    api.vehicle.setSpeed(vid, max(st["v0"] - ev.decel * (t + dt - ev.time), 0.0))
            elif ev.kind == "speed":
                if "f0" not in st:
                    st["f0"] = self.factor.get(vid, float(api.vehicle.getSpeedFactor(vid)))
                v0 = st["f0"] * self.limit
                target = float(ev.target_speed)  # type: ignore[arg-type]
                step = ev.rate * (t + dt - ev.time)
                v_des = min(v0 + step, target) if target >= v0 else max(v0 - step, target)
                self.factor[vid] = v_des / self.limit
                api.vehicle.setSpeedFactor(vid, max(v_des, 0.01) / self.limit)
                if v_des == target:
                    st["done"] = 1.0
            else:  # lane_change
                if "target" not in st:
                    x, y = api.vehicle.getPosition(vid)
                    lane = int(frame.project_lane_of_y(frame.to_project(x, y)[1]))
                    st["target"] = float(lane + (1 if ev.direction == "left" else -1))
                    api.vehicle.setMaxSpeedLat(vid, self.lane_width / ev.duration)
                    self.lc_requests[vid] = (int(st["target"]), ev.time + ev.duration + 5.0)
                    self._request(api, vid, int(st["target"]), ev.duration + 5.0, frame)
                st["done"] = 1.0
        for vid, (_, until) in list(self.lc_requests.items()):
            if t > until or vid not in present:
                del self.lc_requests[vid]

    @staticmethod
    def _request(api: Any, vid: str, lane: int, duration: float, frame: SumoFrame) -> None:
        edge = api.vehicle.getRoadID(vid)
        try:
            index = frame.sumo_index(edge, lane)
        except ValueError:
            return  # no such lane here (off the road, or an internal edge): the request is dropped
        api.vehicle.changeLane(vid, index, duration)

    def reapply(self, api: Any, t: float, present: set[str], frame: SumoFrame) -> None:
        """Re-issue the TraCI settings a loaded state does not keep (speed modes, lane-change requests)."""
        for vid, mode in self.speed_modes.items():
            if vid in present:
                api.vehicle.setSpeedMode(vid, mode)
        for vid, (lane, until) in self.lc_requests.items():
            if vid in present and until > t:
                self._request(api, vid, lane, until - t, frame)
