"""The laws written once (vehicle_models/maneuvers/laws.py, vehicle_models/physics.stopping_point): the
plain-Python form, its compiled twin, the NumPy array form and the CasADi form give the same numbers,
and the one numba import (vehicle_models/compiled.py)."""

import importlib

import casadi as ca
import numpy as np
import pytest

from vehicle_models import compiled
from vehicle_models.maneuvers import CarFollowingParams, KernelModelArgs, ManeuverParams, laws
from vehicle_models.physics import stopping_point

RNG = np.random.default_rng(11)
N = 300


def _casadi(fn, n_args, values):
    """``fn`` evaluated through a CasADi SX function of ``n_args`` scalar symbols, on each row."""
    xs = [ca.SX.sym(f"x{i}") for i in range(n_args)]
    f = ca.Function("f", xs, [fn(*xs)])
    return np.array([float(f(*row)) for row in values])


def _check(fn, fn_jit, columns):
    """Plain on floats, compiled on floats, plain on arrays and CasADi: all equal bit for bit."""
    rows = list(zip(*columns, strict=True))
    plain = np.array([fn(*map(float, row)) for row in rows])
    jitted = np.array([fn_jit(*map(float, row)) for row in rows])
    arrays = fn(*columns)
    np.testing.assert_array_equal(jitted, plain)
    np.testing.assert_array_equal(arrays, plain)
    np.testing.assert_array_equal(_casadi(fn, len(columns), rows), plain)


def test_car_following_law_forms_agree():
    gap, v, vl = RNG.uniform(-5, 150, N), RNG.uniform(0, 35, N), RNG.uniform(0, 35, N)
    c = [np.full(N, x) for x in RNG.uniform([0.5, 0.5, 0.01, 0.1], [3.0, 2.5, 0.5, 1.0], (4,))]
    _check(laws.car_following_accel, laws.car_following_accel_jit, [gap, v, vl, *c])
    _check(laws.reference_gap, laws.reference_gap_jit, [v, c[0], c[1]])


def test_car_following_array_api_is_the_law():
    cf = CarFollowingParams()
    gap, v, vl = RNG.uniform(-5, 150, N), RNG.uniform(0, 35, N), RNG.uniform(0, 35, N)
    expected = cf.c_d * (gap - (cf.c1 + cf.c2 * v)) + cf.c_p * (vl - v)
    np.testing.assert_array_equal(laws.car_following_acceleration(gap, v, vl, cf), expected)
    np.testing.assert_array_equal(laws.desired_gap(v, cf), cf.c1 + cf.c2 * v)


def test_quintic_forms_agree():
    tau = RNG.uniform(0.0, 1.0, N)
    y0, y1 = RNG.uniform(-2, 12, N), RNG.uniform(-2, 12, N)
    inv_t = 1.0 / RNG.uniform(2.0, 9.0, N)
    _check(laws.quintic_s, laws.quintic_s_jit, [tau])
    _check(laws.quintic_ds, laws.quintic_ds_jit, [tau])
    _check(laws.lane_change_y, laws.lane_change_y_jit, [y0, y1, tau])
    _check(laws.lane_change_vy, laws.lane_change_vy_jit, [y0, y1, tau, inv_t])
    s, ds = laws.quintic_profile(np.concatenate([tau, [-0.5, 1.5]]))
    np.testing.assert_array_equal(s[:N], laws.quintic_s(tau))
    np.testing.assert_array_equal(ds[:N], laws.quintic_ds(tau))
    assert (s[-2], s[-1], ds[-2], ds[-1]) == (0.0, 1.0, 0.0, 0.0)  # τ clipped to [0, 1]


def test_quintic_progress_inverts_the_profile():
    tau = RNG.uniform(0.0, 1.0, 50)
    back = np.array([laws.quintic_progress(float(s)) for s in laws.quintic_s(tau)])
    np.testing.assert_allclose(back, tau, atol=1e-9)


def test_stopping_point_forms_agree():
    s, v = RNG.uniform(-50, 50, N), RNG.uniform(0, 35, N)
    tr, b, m = np.full(N, 0.8), np.full(N, 3.5), np.full(N, 2.0)
    rows = list(zip(s, v, tr, b, m, strict=True))
    plain = np.array([stopping_point(*map(float, r)) for r in rows])
    np.testing.assert_array_equal(stopping_point(s, v, 0.8, 3.5, 2.0), plain)
    np.testing.assert_array_equal(_casadi(stopping_point, 5, rows), plain)
    np.testing.assert_array_equal(plain, s + 0.8 * v + v * v / (2.0 * 3.5) + 2.0)


def test_kernel_model_args_are_the_kernels_order():
    cf, mp = CarFollowingParams(c1=1.5), ManeuverParams(lane_change_duration=5.0)
    args = KernelModelArgs.of(cf, mp, 3.5)
    assert args[:4] == (1.5, cf.c2, cf.c_d, cf.c_p)
    assert args.lane_change_duration == 5.0 and args[-1] == 3.5 and len(args) == 12


def test_njit_fallback_keeps_both_decorator_forms(monkeypatch):
    monkeypatch.setattr(compiled, "numba_njit", None)

    def f(x):
        return x + 1

    assert compiled.njit(f) is f
    assert compiled.njit(cache=True, nogil=True)(f) is f
    assert compiled.jit(f) is f


def test_source_tag_follows_the_sources(tmp_path, monkeypatch):
    pkg = tmp_path / "tagpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("tagpkg")
    before = compiled.source_tag(mod)
    assert compiled.source_files(mod) == [pkg / "__init__.py", pkg / "a.py"]
    (pkg / "a.py").write_text("X = 2\n")
    assert compiled.source_tag(mod) != before
    assert len(before) == 12


def test_maneuver_accel_shifts_by_maneuver_and_clips_compiled_as_plain():
    from vehicle_models.maneuvers.laws import maneuver_accel, maneuver_accel_jit

    rng = np.random.default_rng(3)
    for _ in range(200):
        a, sa, sd = rng.normal(0.0, 2.0), rng.uniform(0, 1), rng.uniform(0, 1)
        code = int(rng.integers(0, 5))
        assert maneuver_accel_jit(a, code, sa, sd, 1.5, 4.0) == maneuver_accel(a, code, sa, sd, 1.5, 4.0)
    assert maneuver_accel(0.2, 1, 0.5, 0.7, 1.5, 4.0) == pytest.approx(0.7)  # accelerate adds its shift
    assert maneuver_accel(0.2, 2, 0.5, 0.7, 1.5, 4.0) == pytest.approx(-0.5)  # decelerate takes its off
    assert maneuver_accel(0.2, 0, 0.5, 0.7, 1.5, 4.0) == 0.2  # keep and lane changes: unchanged
    assert (
        maneuver_accel(3.0, 1, 0.5, 0.7, 1.5, 4.0) == 1.5
        and maneuver_accel(-9.0, 2, 0.5, 0.7, 1.5, 4.0) == -4.0
    )
