import numpy as np
import pytest

from vehicle_models.fuel import CirclesFuelModel, FuelModel, PowerFuelModel
from vehicle_models.units import kmh_to_mps


def test_circles_published_points():
    m = CirclesFuelModel()
    assert float(m.fuel_rate(kmh_to_mps(72), 0.0)) == pytest.approx(4.43, abs=0.005)
    assert float(m.fuel_rate(kmh_to_mps(90), 0.0)) == pytest.approx(6.92, abs=0.005)
    assert m.feasible_acceleration(25.0) == pytest.approx(0.17, abs=0.005)
    assert m.feasible_acceleration(20.0) == pytest.approx(0.32, abs=0.005)
    assert float(m.fuel_rate(0.0, 0.0)) == pytest.approx(0.2384)


def test_circles_floor_and_vectorised():
    m = CirclesFuelModel()
    v = np.linspace(5, 30, 11)
    a = np.linspace(-2, 1, 11)
    out = m.fuel_rate(v, a)
    assert out.shape == (11,)
    assert np.all(out >= 0.49109 + 0.025152 * v - 1e-12)
    # uphill costs more than flat at the same speed
    assert float(m.fuel_rate(20, 0, 0.02)) > float(m.fuel_rate(20, 0, 0.0))


def test_planning_agrees_on_cruise_but_is_another_model():
    ev, pl = CirclesFuelModel(), PowerFuelModel()
    v = np.linspace(15.0, 30.0, 31)
    rel = pl.fuel_rate(v, 0.0) / ev.fuel_rate(v, 0.0) - 1.0
    assert np.max(np.abs(rel)) < 0.15
    # different shape off cruise: braking costs the polynomial its floor, the power model its idle
    assert abs(float(pl.fuel_rate(20.0, -1.0)) - float(ev.fuel_rate(20.0, -1.0))) > 0.3


def test_planning_monotone_and_casadi_matches():
    pl = PowerFuelModel()
    a = np.linspace(-1.5, 1.0, 50)
    rate = pl.fuel_rate(20.0, a)
    assert np.all(np.diff(rate) > 0)  # more acceleration always costs more fuel
    f = pl.casadi_function()
    for v, acc, th in [(20.0, 0.3, 0.0), (10.0, -0.5, 0.01), (28.0, 0.0, -0.02)]:
        assert float(f(v, acc, th)) == pytest.approx(float(pl.fuel_rate(v, acc, th)), rel=1e-12)


def test_planning_is_twice_differentiable():
    import casadi as ca

    pl = PowerFuelModel()
    v, a = ca.SX.sym("v"), ca.SX.sym("a")
    expr = pl.casadi_function()(v, a, 0.0)
    grad = ca.Function("g", [v, a], [ca.gradient(expr, ca.vertcat(v, a))])
    hess = ca.Function("h", [v, a], [ca.hessian(expr, ca.vertcat(v, a))[0]])
    # Around zero wheel power (the kink of max(P, 0), a ≈ −0.11 m/s² at 20 m/s) the gradient changes
    # continuously — a plain max() would jump by α1·m_eff·v ≈ 36 g/s per m/s² there — and the
    # Hessian is finite and agrees with a finite difference of the gradient.
    accs = np.arange(-0.3, 0.1, 0.0005)
    gs = np.array([np.array(grad(20.0, x)).ravel() for x in accs])
    jumps = np.abs(np.diff(gs[:, 1]))
    assert np.max(jumps) < 0.02 * (gs[:, 1].max() - gs[:, 1].min())
    for x in (-0.2, -0.11, -0.05, 0.05):
        h = float(np.array(hess(20.0, x))[1, 1])
        fd = (
            float(np.array(grad(20.0, x + 1e-6))[1, 0]) - float(np.array(grad(20.0, x - 1e-6))[1, 0])
        ) / 2e-6
        assert np.isfinite(h)
        assert h == pytest.approx(fd, rel=1e-4)


def test_protocol():
    assert isinstance(CirclesFuelModel(), FuelModel)
    assert isinstance(PowerFuelModel(), FuelModel)
