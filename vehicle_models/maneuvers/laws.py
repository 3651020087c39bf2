"""The laws of the maneuver models, each written once: car following and the quintic lane change.

Longitudinal — the seed's car-following law toward the vehicle it will follow (for a lane change, the
leader in the target lane)::

    d_ref = c1 + c2·v                               desired bumper-to-bumper gap, m
    d_err = d_ra − d_ref                            d_ra: actual gap to the leader, m
    a_cf  = c_d·d_err + c_p·(v_b − v_m)             v_b: leader speed, v_m: own speed, m/s²

combined (in the rollout kernels) with a free-road term that holds the speed the vehicle had when it
chose the maneuver, ``a_free = k_v·(v_des − v)``, as ``a_base = min(a_cf, a_free)`` when a leader is
within the interaction range and ``a_free`` otherwise (the seed's law alone would accelerate without
bound toward a distant leader; taking the minimum is the usual free-road/interaction split of IDM-type
models).

Lateral — a lane change moves the centre from its current lateral position to the target lane's centre
with the quintic ``y = y0 + (y1 − y0)·(10τ³ − 15τ⁴ + 6τ⁵)``, ``τ = (t − t_start)/T_lc`` (minimum jerk;
fits discretionary lane changes, REFERENCES), so it ends on the centre line with zero lateral speed
and acceleration.

Each law is a plain-Python function of plain arithmetic: it works on floats, NumPy arrays and CasADi
symbols alike. Its ``*_jit`` twin is the same function compiled by numba (:func:`vehicle_models.
compiled.jit`); compiled kernels call the twin, which numba inlines, so a kernel computes exactly the
operations written here, in this order. Where the project writes a law in a different floating-point
form (another association of the same products), that form is a different function, not this one:
the numbers must not change when a copy is replaced by a call.

The NumPy functions :func:`desired_gap`, :func:`car_following_acceleration` and
:func:`quintic_profile` take parameter objects and arrays (the public array API).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from vehicle_models.compiled import jit
from vehicle_models.maneuvers.params import CarFollowingParams

__all__ = [
    "car_following_accel",
    "car_following_accel_jit",
    "car_following_acceleration",
    "desired_gap",
    "lane_change_vy",
    "lane_change_vy_jit",
    "lane_change_y",
    "lane_change_y_jit",
    "maneuver_accel",
    "maneuver_accel_jit",
    "quintic_ds",
    "quintic_ds_jit",
    "quintic_profile",
    "quintic_progress",
    "quintic_s",
    "quintic_s_jit",
    "reference_gap",
    "reference_gap_jit",
]


# --- car following ----------------------------------------------------------------------------------
def reference_gap(v, c1, c2):
    """The seed's reference gap ``d_ref = c1 + c2·v`` (m) at speed ``v`` (m/s)."""
    return c1 + c2 * v


def car_following_accel(gap, v, v_lead, c1, c2, c_d, c_p):
    """The seed's law ``a_ref = c_d·(d_ra − d_ref) + c_p·(v_b − v_m)`` (m/s², unclipped) for the gap
    ``gap`` (m) to a leader at ``v_lead`` (m/s), own speed ``v`` (m/s), ``d_ref = c1 + c2·v``."""
    return c_d * (gap - (c1 + c2 * v)) + c_p * (v_lead - v)


def desired_gap(v: ArrayLike, params: CarFollowingParams):
    """The seed's reference gap ``d_ref = c1 + c2·v`` (m) at speed ``v`` (m/s), arrays."""
    return reference_gap(np.asarray(v, dtype=float), params.c1, params.c2)


def car_following_acceleration(gap: ArrayLike, v: ArrayLike, v_leader: ArrayLike, params: CarFollowingParams):
    """The seed's law ``a_ref = c_d·(d_ra − d_ref) + c_p·(v_b − v_m)`` (m/s², unclipped), arrays."""
    gap = np.asarray(gap, dtype=float)
    v = np.asarray(v, dtype=float)
    v_leader = np.asarray(v_leader, dtype=float)
    return car_following_accel(gap, v, v_leader, params.c1, params.c2, params.c_d, params.c_p)


def maneuver_accel(a, code, accel_shift, decel_shift, a_max, b_max):
    """The maneuver's acceleration (m/s²) from the car-following/free-road one ``a``: ``accelerate``
    (code 1) adds ``accel_shift``, ``decelerate`` (code 2) takes ``decel_shift`` off, then clipped to
    ``[−b_max, a_max]`` (scalars: the compiled kernels' form)."""
    if code == 1:
        a += accel_shift
    elif code == 2:
        a -= decel_shift
    if a > a_max:
        a = a_max
    elif a < -b_max:
        a = -b_max
    return a


# --- the quintic lane-change profile ------------------------------------------------------------------
def quintic_s(tau):
    """The minimum-jerk profile ``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` (τ in [0, 1], not clipped here)."""
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)


def quintic_ds(tau):
    """Its derivative ``ds/dτ = 30τ²(1 − τ)²``."""
    t2 = tau * tau
    return 30.0 * t2 * (1.0 - tau) ** 2


def lane_change_y(y_from, y_to, tau):
    """Lateral position (m) at progress ``tau`` of a lane change from ``y_from`` to ``y_to``: the form
    the rollout kernels use, ``y_from + (y_to − y_from)·τ²·τ·(10 − 15τ + 6τ²)`` (left to right)."""
    t2 = tau * tau
    return y_from + (y_to - y_from) * t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)


def lane_change_vy(y_from, y_to, tau, inv_duration):
    """Lateral speed (m/s) at progress ``tau`` of a lane change lasting ``1/inv_duration`` s: the form
    the rollout kernels use, ``(y_to − y_from)·30·τ²·(1 − τ)·(1 − τ)·inv_duration`` (left to right)."""
    t2 = tau * tau
    one_m = 1.0 - tau
    return (y_to - y_from) * 30.0 * t2 * one_m * one_m * inv_duration


def quintic_profile(tau: ArrayLike):
    """Minimum-jerk profile ``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` and its derivative ``ds/dτ``, τ clipped to [0, 1]."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return quintic_s(tau), quintic_ds(tau)


maneuver_accel_jit = jit(maneuver_accel)
reference_gap_jit = jit(reference_gap)
car_following_accel_jit = jit(car_following_accel)
quintic_s_jit = jit(quintic_s)
quintic_ds_jit = jit(quintic_ds)
lane_change_y_jit = jit(lane_change_y)
lane_change_vy_jit = jit(lane_change_vy)


@jit
def quintic_progress(frac):  # pragma: no cover - compiled
    """``τ`` with ``s(τ) = frac`` (:func:`quintic_s`, the same arithmetic) by bisection on the monotone
    quintic, 40 halvings (2^-40 in τ)."""
    lo = 0.0
    hi = 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)  # in [0, 1]: quintic_profile's clip leaves it as it is
        if quintic_s_jit(mid) < frac:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
