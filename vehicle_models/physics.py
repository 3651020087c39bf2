"""Named physics used by the predictor, the MPC, the baselines and the metrics.

Small pure functions, each with its unit, each tested against its closed form. All accept floats or
NumPy arrays (broadcasting).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from vehicle_models.units import GRAVITY

__all__ = [
    "braking_distance",
    "kinetic_energy",
    "safe_following_distance",
    "stopped_equivalent_position",
    "stopping_point",
    "time_gap",
    "time_to_collision",
]


def _out(a: np.ndarray):
    return float(a) if a.ndim == 0 else a


def braking_distance(v: ArrayLike, decel: ArrayLike, reaction_time: ArrayLike = 0.0):
    """Distance (m) to stop from speed ``v`` (m/s) at constant deceleration ``decel`` (m/s², > 0),
    after travelling at ``v`` for ``reaction_time`` (s): ``v·t_r + v² / (2·decel)``."""
    v = np.maximum(np.asarray(v, dtype=float), 0.0)
    decel = np.asarray(decel, dtype=float)
    if np.any(decel <= 0):
        raise ValueError("braking_distance: decel must be positive (m/s²)")
    return _out(v * np.asarray(reaction_time, dtype=float) + v * v / (2.0 * decel))


def stopping_point(s, v, reaction_time, decel, margin):
    """Where a vehicle at ``s`` (m) moving at ``v`` (m/s) has stopped, plus ``margin`` (m), if it keeps
    its speed for ``reaction_time`` (s) and then brakes at ``decel`` (m/s², > 0):
    ``s + t_r·v + v²/(2·decel) + margin``, summed left to right.

    Plain arithmetic: floats, NumPy arrays and CasADi symbols alike (the MPC's safety rows and its
    fallback's margin check); nothing is clipped or checked (``v`` is taken as it is, unlike
    :func:`braking_distance`).
    """
    return s + reaction_time * v + v * v / (2.0 * decel) + margin


def stopped_equivalent_position(x_lead: ArrayLike, v_lead: ArrayLike, decel: ArrayLike):
    """Position (m) at which a lead at ``x_lead`` moving at ``v_lead`` would stand still if it braked
    at ``decel`` (m/s²): ``x_lead + v_lead² / (2·decel)``.

    Treating the lead as a stopped obstacle there keeps the follower able to stop behind it whatever
    the lead does (openpilot's stopped-equivalence idea).
    """
    return _out(np.asarray(x_lead, dtype=float) + braking_distance(v_lead, decel))


def safe_following_distance(
    v: ArrayLike, time_gap_s: ArrayLike, standstill: ArrayLike, decel: ArrayLike | None = None
):
    """Desired bumper-to-bumper distance (m) at speed ``v`` (m/s): ``d0 + T·v`` and, when ``decel``
    (m/s²) is given, plus the own braking distance ``v²/(2·decel)`` (openpilot's ``d_safe``)."""
    v = np.maximum(np.asarray(v, dtype=float), 0.0)
    d = np.asarray(standstill, dtype=float) + np.asarray(time_gap_s, dtype=float) * v
    if decel is not None:
        d = d + braking_distance(v, decel)
    return _out(np.asarray(d, dtype=float))


def time_gap(gap: ArrayLike, v_follower: ArrayLike):
    """Time gap (s): bumper-to-bumper gap (m) over the follower's speed (m/s); ``inf`` at standstill."""
    gap = np.asarray(gap, dtype=float)
    v = np.asarray(v_follower, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(v > 1e-6, gap / np.where(v > 1e-6, v, 1.0), np.inf)
    return _out(out)


def time_to_collision(gap: ArrayLike, v_follower: ArrayLike, v_lead: ArrayLike):
    """Time to collision (s) at constant speeds: ``gap / (v_follower − v_lead)`` when closing,
    ``inf`` when not closing, 0 when already touching (gap ≤ 0)."""
    gap = np.asarray(gap, dtype=float)
    closing = np.asarray(v_follower, dtype=float) - np.asarray(v_lead, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing > 1e-9, gap / np.where(closing > 1e-9, closing, 1.0), np.inf)
    ttc = np.where(gap <= 0.0, 0.0, ttc)
    return _out(ttc)


def kinetic_energy(mass: ArrayLike, v: ArrayLike):
    """Kinetic energy (J) of ``mass`` (kg) at speed ``v`` (m/s)."""
    v = np.asarray(v, dtype=float)
    return _out(0.5 * np.asarray(mass, dtype=float) * v * v)


def grade_force(mass: ArrayLike, grade: ArrayLike):
    """Gravity force along the road (N, resisting when climbing) on ``grade`` (rad)."""
    return _out(np.asarray(mass, dtype=float) * GRAVITY * np.sin(np.asarray(grade, dtype=float)))
