"""Candidate policies of the level-k game: short maneuver sequences over the prediction horizon.

A **policy** is one maneuver code (:class:`~vehicle_models.maneuvers.Maneuver`) per decision interval
of ``decision_dt`` seconds (default 1 s) over the horizon (default 5 s, so 5 decisions), rolled out
with the foundation's maneuver models (:func:`vehicle_models.maneuvers.rollout`): a lane-change
decision starts a lane change at the start of its interval (it then runs for the lane-change duration,
4.5 s by default, whatever the later decisions are); accelerate/decelerate shift the car-following
reference while their interval lasts; keep is "no action" (car following in the current lane).

Two families (``PolicyFamily.kind``):

``"single"`` (default; the seed's restricted family)
    "one maneuver starting at ``t_s`` ∈ {0, 1, …, start_times − 1}·decision_dt, then no action", plus
    "no action" over the whole horizon. Accelerate/decelerate are held for ``hold`` intervals
    (default 1). With the defaults (5 start times, 4 maneuvers) that is 1 + 4·5 = 21 policies per
    vehicle. Waiting is expressed by a later ``t_s``.
``"exhaustive"``
    every sequence of ``depth`` decisions over the maneuvers (5^depth), then no action. ``depth = 2``
    gives 25 policies, ``depth = 3`` 125 (slower; the cost grows linearly with the family size).

``double_lane_changes`` (``"single"`` only) adds the double lane changes: the same lane change decided
in two consecutive intervals from ``t_s`` ∈ {0, …, start_times − 2}·decision_dt (left-left,
right-right), which the maneuver models chain into one two-lane change when
``ManeuverParams.chain_lane_changes`` is on (:mod:`vehicle_models.maneuvers`); +2·(start_times − 1)
policies, pruned where two lanes to that side do not exist.

Choices (the seed does not fix them):

* **Pruning.** A policy containing a lane change toward a lane the road does not have (seen from the
  vehicle's lane at the start) is dropped before rollout: the reward's road-rule term would give it
  −w3 per step after it leaves the road, so it could never be a best response and would only cost
  time. ``prune_off_road = False`` keeps them (the reward then rules them out).
* **Labels.** A policy's *intent* is its first non-keep decision (keep for "no action"). The label a
  prediction reports for a rolled-out candidate is, by default, read from its rollout as the
  evaluation protocol would (see :mod:`prediction.levelk`); the intent is the alternative.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from vehicle_models.config import require
from vehicle_models.maneuvers import MANEUVER_LABELS, Maneuver

__all__ = ["FamilyKind", "PolicyFamily", "PolicySet", "build_policies"]

# A policy set larger than this is refused: the rollout cost grows linearly with it (5^5 = 3125
# exhaustive sequences would take seconds per cycle).
MAX_POLICIES = 1024


class FamilyKind(StrEnum):
    """Which policy family (see the module docstring)."""

    SINGLE = "single"
    EXHAUSTIVE = "exhaustive"


@dataclass(frozen=True)
class PolicyFamily:
    """The candidate policy family of every vehicle.

    Parameters
    ----------
    kind
        ``"single"`` or ``"exhaustive"`` (module docstring).
    decision_dt
        Length of one decision interval, s (a multiple of the rollout step).
    start_times
        ``single``: number of start times ``t_s = 0, decision_dt, …`` of the one maneuver.
    hold
        ``single``: number of intervals accelerate/decelerate are held.
    depth
        ``exhaustive``: number of enumerated decisions (then keep).
    maneuvers
        Labels of the maneuvers a policy may use besides keep (default all four).
    prune_off_road
        Drop policies that change into a lane the road does not have (module docstring).
    double_lane_changes
        ``single``: also the two-lane changes (module docstring).
    """

    kind: FamilyKind = FamilyKind.SINGLE
    decision_dt: float = 1.0
    start_times: int = 5
    hold: int = 1
    depth: int = 2
    maneuvers: tuple[str, ...] = ("accelerate", "decelerate", "left", "right")
    prune_off_road: bool = True
    double_lane_changes: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", FamilyKind(self.kind))
        require(
            math.isfinite(self.decision_dt) and 0 < self.decision_dt <= 10.0,
            "PolicyFamily",
            "decision_dt",
            f"in (0, 10] s, got {self.decision_dt}",
        )
        require(
            1 <= self.start_times <= 50, "PolicyFamily", "start_times", f"in [1, 50], got {self.start_times}"
        )
        require(1 <= self.hold <= 50, "PolicyFamily", "hold", f"in [1, 50], got {self.hold}")
        require(1 <= self.depth <= 4, "PolicyFamily", "depth", f"in [1, 4], got {self.depth}")
        object.__setattr__(self, "maneuvers", tuple(self.maneuvers))
        for label in self.maneuvers:
            require(
                label in MANEUVER_LABELS and label != "keep",
                "PolicyFamily",
                "maneuvers",
                f"labels among accelerate, decelerate, left, right; got {label!r}",
            )
        require(len(set(self.maneuvers)) == len(self.maneuvers), "PolicyFamily", "maneuvers", "distinct")


@dataclass(frozen=True, eq=False)
class PolicySet:
    """The policies of a family, as arrays (``P`` policies, ``D`` decisions).

    ``decisions``: ``(P, D)`` int64 maneuver codes; row 0 is always "keep throughout".
    ``intent``: ``(P,)`` int64 code of the first non-keep decision (0 = keep for "no action").
    ``uses_left``/``uses_right``: ``(P,)`` bool, whether a policy contains that lane change.
    ``first_decision``: ``(P,)`` int64 index of its first non-keep decision (0 for keep): before it,
    the policy is "keep throughout" (row 0), which the rollout uses to share that prefix.
    ``decision_dt``: s.
    """

    decisions: np.ndarray
    intent: np.ndarray
    uses_left: np.ndarray
    uses_right: np.ndarray
    first_decision: np.ndarray
    decision_dt: float
    reach_left: np.ndarray | None = None  # (P,) lanes it may move left (0–2), for pruning
    reach_right: np.ndarray | None = None

    def __len__(self) -> int:
        return self.decisions.shape[0]

    def labels(self, index: int) -> tuple[str, ...]:
        """Maneuver labels of policy ``index``, one per decision interval."""
        return tuple(MANEUVER_LABELS[int(code)] for code in self.decisions[index])


def build_policies(family: PolicyFamily, horizon: float) -> PolicySet:
    """Enumerate ``family`` over a horizon of ``horizon`` seconds (deterministic order, keep first).

    Cached: the same family and horizon give the same (read-only) :class:`PolicySet`.
    """
    return _build(family, float(horizon))


@functools.lru_cache(maxsize=64)
def _build(family: PolicyFamily, horizon: float) -> PolicySet:
    n_dec = int(round(horizon / family.decision_dt))
    require(
        n_dec >= 1 and abs(n_dec * family.decision_dt - horizon) < 1e-6,
        "PolicyFamily",
        "decision_dt",
        f"a divisor of the horizon ({horizon} s), got {family.decision_dt}",
    )
    codes = [int(Maneuver.from_label(label)) for label in family.maneuvers]
    lat_codes = (int(Maneuver.LEFT), int(Maneuver.RIGHT))
    rows: list[np.ndarray] = [np.zeros(n_dec, dtype=np.int64)]
    if family.kind is FamilyKind.SINGLE:
        require(
            family.start_times <= n_dec,
            "PolicyFamily",
            "start_times",
            f"at most the number of decisions in the horizon ({n_dec}), got {family.start_times}",
        )
        for code in codes:
            for start in range(family.start_times):
                row = np.zeros(n_dec, dtype=np.int64)
                if code in lat_codes:
                    row[start] = code
                else:
                    row[start : start + family.hold] = code
                rows.append(row)
        if family.double_lane_changes:
            for code in (c for c in codes if c in lat_codes):
                for start in range(min(family.start_times, n_dec) - 1):
                    row = np.zeros(n_dec, dtype=np.int64)
                    row[start : start + 2] = code
                    rows.append(row)
    else:
        require(
            family.depth <= n_dec,
            "PolicyFamily",
            "depth",
            f"at most the number of decisions in the horizon ({n_dec}), got {family.depth}",
        )
        for seq in itertools.product([0, *codes], repeat=family.depth):
            if not any(seq):
                continue  # keep-throughout is row 0
            row = np.zeros(n_dec, dtype=np.int64)
            row[: family.depth] = seq
            rows.append(row)
    decisions = np.ascontiguousarray(np.stack(rows))
    require(
        decisions.shape[0] <= MAX_POLICIES,
        "PolicyFamily",
        "size",
        f"at most {MAX_POLICIES} policies, got {decisions.shape[0]}",
    )
    intent = np.zeros(decisions.shape[0], dtype=np.int64)
    first = np.zeros(decisions.shape[0], dtype=np.int64)
    for p, row in enumerate(decisions.tolist()):
        nonkeep = [d for d, code in enumerate(row) if code != 0]
        first[p] = nonkeep[0] if nonkeep else 0
        intent[p] = row[nonkeep[0]] if nonkeep else 0
    uses_left = np.any(decisions == lat_codes[0], axis=1)
    uses_right = np.any(decisions == lat_codes[1], axis=1)
    # lanes a policy may move to each side (a double lane change decided twice in a row: 2)
    reach_left = np.sum(decisions == lat_codes[0], axis=1).clip(0, 2)
    reach_right = np.sum(decisions == lat_codes[1], axis=1).clip(0, 2)
    for arr in (decisions, intent, first, uses_left, uses_right, reach_left, reach_right):
        arr.setflags(write=False)
    return PolicySet(
        decisions=decisions,
        intent=intent,
        uses_left=uses_left,
        uses_right=uses_right,
        first_decision=first,
        decision_dt=family.decision_dt,
        reach_left=reach_left,
        reach_right=reach_right,
    )
