"""The constant-time-gap baseline's gains: closed-loop and string stability, checked with python-control.

The truck's command acts through a 0.1 s dead time (Padé, order 3) and a 0.4 s lag; string stability
is ``|Γ(jω)| ≤ 1`` at all frequencies for the gap-error transfer of identical followers.
"""

from __future__ import annotations

import numpy as np
import pytest

from acc_mpc.baselines import CTHConfig, cth_gap_error_transfer, design_cth_gains, string_stability_peak
from vehicle_models.truck import TruckParams

TRUCK = TruckParams()


def _gamma(kp: float, kv: float, h: float, lag: float = TRUCK.actuator_lag, dead: float = TRUCK.dead_time):
    return cth_gap_error_transfer(kp, kv, h, lag, dead)


def test_default_gains_are_string_stable_with_lag_and_dead_time():
    cfg = CTHConfig()
    gamma = _gamma(cfg.kp, cfg.kv, cfg.time_gap)
    assert string_stability_peak(gamma) <= 1.0 + 1e-6
    # Γ(0) = 1: the gap error passes unchanged at very low frequency, it is never amplified
    assert abs(gamma(1e-6j)) == pytest.approx(1.0, abs=1e-6)
    poles = np.asarray(gamma.poles())
    assert np.all(poles.real < 0)  # closed loop stable
    own = poles[np.abs(poles) < 10]  # the truck's poles (Padé poles are far left)
    assert np.min(-own.real / np.abs(own)) >= 0.5  # well damped


def test_string_instability_is_detected_for_too_short_a_gap():
    cfg = CTHConfig()
    # h below 2·(lag + dead time) = 1 s: the same gains amplify gap errors along a string
    assert string_stability_peak(_gamma(cfg.kp, cfg.kv, 0.6)) > 1.05
    # and the truck's lag and dead time matter: stiffer gains that are string stable for an ideal
    # vehicle amplify gap errors on this truck
    assert string_stability_peak(_gamma(0.6, 1.0, 1.0, lag=0.0, dead=0.0)) <= 1.0 + 1e-6
    assert string_stability_peak(_gamma(0.6, 1.0, 1.0)) > 1.02


def test_design_returns_string_stable_gains_and_refuses_impossible_gaps():
    kp, kv, peak = design_cth_gains(
        1.8,
        TRUCK.actuator_lag,
        TRUCK.dead_time,
        kp_grid=np.array([0.1, 0.2, 0.28]),
        kv_grid=np.array([0.35, 0.6]),
    )
    assert peak <= 1.0 + 1e-6
    assert string_stability_peak(_gamma(kp, kv, 1.8)) <= 1.0 + 1e-6
    # the defaults are the design's result on its full grid (see acc_mpc/baselines.py)
    assert (kp, kv) == (CTHConfig().kp, CTHConfig().kv)
    with pytest.raises(ValueError, match="string-stable"):
        design_cth_gains(
            0.5, TRUCK.actuator_lag, TRUCK.dead_time, kp_grid=np.array([0.2]), kv_grid=np.array([0.5])
        )
