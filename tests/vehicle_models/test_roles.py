"""The producers' fast path of vehicle_models.roles: the same objects as the validating constructors."""

import dataclasses

import numpy as np
import pytest

from vehicle_models.roles import (
    _HYPOTHESIS_FIELDS,
    _TARGET_FIELDS,
    _TRAJECTORY_FIELDS,
    Hypothesis,
    TargetPrediction,
    Trajectory,
    trusted_hypothesis,
    trusted_target_prediction,
    trusted_trajectory,
)


def _arrays(n=11):
    t = 3.0 + 0.1 * np.arange(n)
    return t, 20.0 * t, np.full(n, 5.55), np.full(n, 20.0), np.ones(n, dtype=np.int64)


def _same(a, b):
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, np.ndarray):
            assert va.dtype == vb.dtype and not va.flags.writeable and not vb.flags.writeable, f.name
            np.testing.assert_array_equal(va, vb)
        elif dataclasses.is_dataclass(va):
            _same(va, vb)
        elif isinstance(va, tuple) and va and dataclasses.is_dataclass(va[0]):
            assert len(va) == len(vb)
            for x, y in zip(va, vb, strict=True):
                _same(x, y)
        else:
            assert va == vb and type(va) is type(vb), f.name


def test_the_fast_path_knows_the_fields():
    """If a role's fields change, the fast path must change with them (this test then fails)."""
    assert tuple(f.name for f in dataclasses.fields(Trajectory)) == _TRAJECTORY_FIELDS
    assert tuple(f.name for f in dataclasses.fields(Hypothesis)) == _HYPOTHESIS_FIELDS
    assert tuple(f.name for f in dataclasses.fields(TargetPrediction)) == _TARGET_FIELDS


def test_trusted_objects_are_the_validated_ones():
    t, x, y, v, lane = _arrays()
    traj = trusted_trajectory(t.copy(), x.copy(), y.copy(), v.copy(), lane.copy())
    ref = Trajectory(t=t, x=x, y=y, v=v, lane=lane)
    _same(traj, ref)
    occ = np.zeros(t.size, dtype=bool)
    occ[4:] = True
    h = trusted_hypothesis(7, 1.0 + 1e-12, traj, 4.5, 1.8, "left", occ.copy())
    h_ref = Hypothesis(7, 1.0 + 1e-12, ref, 4.5, 1.8, "left", occ)
    _same(h, h_ref)
    assert h.probability == 1.0 and h.enters_ego_lane_at == pytest.approx(t[4])
    probs = {"keep": 0.5, "accelerate": 0.1, "decelerate": 0.1, "left": 0.2, "right": 0.1}
    tp = trusted_target_prediction(7, dict(probs), (h,), ("left", "keep"), {0: 0.5, 1: 0.5})
    tp_ref = TargetPrediction(7, dict(probs), (h_ref,), ("left", "keep"), {0: 0.5, 1: 0.5})
    _same(tp, tp_ref)
    assert trusted_target_prediction(7, dict(probs), ()).belief == {}


def test_bad_input_still_gets_the_constructors_errors():
    t, x, y, v, lane = _arrays()
    traj = trusted_trajectory(t, x, y, v, lane)
    occ = np.zeros(t.size, dtype=bool)
    for p in (float("nan"), -0.1, 1.5):
        with pytest.raises(ValueError, match="probability"):
            trusted_hypothesis(1, p, traj, 4.5, 1.8, "keep", occ)
    bad = {"keep": 0.5, "accelerate": 0.1, "decelerate": 0.1, "left": 0.2, "right": 0.5}
    with pytest.raises(ValueError, match="sum to"):
        trusted_target_prediction(1, bad, ())
    with pytest.raises(ValueError, match="invalid probabilities"):
        trusted_target_prediction(1, {**bad, "right": float("nan")}, ())
    # a subset of the labels (or another order) goes through the constructor, which completes it
    tp = trusted_target_prediction(1, {"keep": 1.0}, ())
    assert tp.maneuver_probabilities == {
        "keep": 1.0,
        "accelerate": 0.0,
        "decelerate": 0.0,
        "left": 0.0,
        "right": 0.0,
    }


def test_the_optional_controller_roles():
    """What the simulator asks of a controller beyond ``step``: the MPC has the fault hooks and a
    predictor; cth has neither; a prediction-rate wrapper counts its fresh predictions."""
    from acc_mpc import make_controller
    from acc_mpc.predictors import ConstantVelocityPredictor
    from scenarios.controllers import PeriodicPredictor
    from vehicle_models.roles import (
        Controller,
        CountsPredictionRefreshes,
        FaultInjectable,
        TimeLimited,
        UsesPredictor,
    )

    mpc = make_controller("mpc-cv")
    cth = make_controller("cth")
    assert isinstance(mpc, Controller) and isinstance(cth, Controller)
    assert (
        isinstance(mpc, FaultInjectable) and isinstance(mpc, TimeLimited) and isinstance(mpc, UsesPredictor)
    )
    assert not isinstance(cth, FaultInjectable) and not isinstance(cth, TimeLimited)
    periodic = PeriodicPredictor(ConstantVelocityPredictor(), 2)
    assert isinstance(periodic, CountsPredictionRefreshes) and periodic.refreshes == 0
    assert not isinstance(ConstantVelocityPredictor(), CountsPredictionRefreshes)
