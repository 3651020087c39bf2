import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle_models.truck import TruckParams, TruckPlant


def run(plant, a_cmd, seconds, dt=0.05, grade=0.0):
    states = []
    for _ in range(int(round(seconds / dt))):
        states.append(plant.step(a_cmd, dt, grade))
    return states


def test_steady_cruise_holds_speed():
    plant = TruckPlant()
    plant.reset(0.0, 25.0)
    s = run(plant, 0.0, 20.0)[-1]
    assert s.v == pytest.approx(25.0, abs=1e-6)
    assert s.x == pytest.approx(500.0, rel=1e-6)
    # the force holding 25 m/s equals drag + rolling resistance
    p = plant.params
    assert s.force == pytest.approx(0.5 * 1.2 * 6.0 * 625 + p.mass * 9.81 * 0.006, rel=1e-9)


def test_power_limit_at_speed():
    """Asking for 2 m/s² at 25 m/s gives only what 210 kW can: about 0.18 m/s²."""
    plant = TruckPlant()
    plant.reset(0.0, 25.0)
    s = run(plant, 2.0, 3.0)[-1]
    p = plant.params
    assert s.a == pytest.approx(float(p.max_acceleration(s.v)), rel=1e-3)
    assert s.a < 0.2
    assert s.power <= p.max_power * (1 + 1e-3)  # force is clipped at the substep's start speed


def test_power_limit_closed_form():
    p = TruckParams()
    v = 20.0
    expected = (p.max_power / v - 0.5 * p.air_density * p.cd_a * v * v - p.mass * 9.81 * p.crr) / (
        p.mass * p.inertia_factor
    )
    assert p.max_acceleration(v) == pytest.approx(expected)
    # low speed: the traction limit, not the power limit
    assert p.max_drive_force(2.0) == p.max_traction_force


def test_actuator_lag_and_dead_time():
    p = TruckParams(actuator_lag=0.4, dead_time=0.1)
    plant = TruckPlant(p, substep=0.005)
    plant.reset(0.0, 15.0)
    a_target = -1.0
    states = run(plant, a_target, 2.0, dt=0.005)
    t = np.arange(1, len(states) + 1) * 0.005
    a = np.array([s.a for s in states])
    assert np.all(np.abs(a[t <= 0.1 - 1e-9]) < 1e-6)  # nothing happens during the dead time
    # one time constant after the dead time, 1 − e⁻¹ = 63 % of the step (resistances vary a little)
    i = int(np.argmin(np.abs(t - 0.5)))
    assert a[i] / a_target == pytest.approx(1 - np.exp(-1), abs=0.03)


def test_brake_limit_and_stop():
    plant = TruckPlant()
    plant.reset(0.0, 20.0)
    states = run(plant, -9.0, 10.0)
    a = np.array([s.a for s in states])
    assert a.min() >= -plant.params.max_brake_decel - 1e-9
    assert states[-1].v == 0.0
    assert states[-1].a == 0.0


@given(
    v0=st.floats(0.0, 35.0),
    cmds=st.lists(st.floats(-10.0, 3.0), min_size=1, max_size=40),
    grade=st.floats(-0.05, 0.05),
)
def test_speed_never_negative(v0, cmds, grade):
    plant = TruckPlant()
    plant.reset(0.0, v0, grade=grade)
    x_prev = 0.0
    for a in cmds:
        s = plant.step(a, 0.05, grade)
        assert s.v >= 0.0
        assert s.x >= x_prev - 1e-12  # never rolls backwards
        x_prev = s.x


def test_bad_input():
    plant = TruckPlant()
    with pytest.raises(ValueError, match="a_cmd must be finite"):
        plant.step(float("nan"), 0.05)
    with pytest.raises(ValueError, match="v must be ≥ 0"):
        plant.reset(0.0, -1.0)
    with pytest.raises(ValueError, match=r"TruckParams\.mass"):
        TruckParams(mass=-1.0)
