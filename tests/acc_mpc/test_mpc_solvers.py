"""The OCP, its constraint slots and its solvers: closed forms, agreement with ipopt, invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from acc_mpc.config import MPCConfig
from acc_mpc.constraints import build_slots, resample_occupancy
from acc_mpc.mpc import LongitudinalMPC, plan_request_from_state
from acc_mpc.ocp import OCP, A, S, V, discretisation, make_grid
from vehicle_models.fuel import PowerFuelModel
from vehicle_models.roles import Hypothesis, Trajectory
from vehicle_models.truck import TruckParams

TRUCK = TruckParams()


def _lead(
    gap: float, v: float, t0: float = 0.0, p: float = 1.0, vid: int = 1, accel: float = 0.0
) -> Hypothesis:
    t = t0 + np.arange(0.0, 6.01, 0.1)
    vv = np.maximum(v + accel * (t - t0), 0.0)
    x = gap + 4.5 + np.concatenate([[0.0], np.cumsum(0.5 * (vv[1:] + vv[:-1]) * 0.1)])
    traj = Trajectory(t, x, np.full(t.size, 1.85), vv, np.zeros(t.size, int))
    return Hypothesis(vid, p, traj, 4.5, 1.8, "keep", np.ones(t.size, bool))


def _cut_in(gap: float, v: float, enter: float, p: float, vid: int = 2) -> Hypothesis:
    t = np.arange(0.0, 6.01, 0.1)
    x = gap + 4.5 + v * t
    traj = Trajectory(t, x, np.full(t.size, 5.55), np.full(t.size, v), np.ones(t.size, int))
    return Hypothesis(vid, p, traj, 4.5, 1.8, "right", t >= enter)


# --- model and grid ------------------------------------------------------------------------------
@pytest.mark.parametrize("h, tau", [(0.1, 0.4), (0.5, 0.4), (0.3, 0.0)])
def test_discretisation_is_the_matrix_exponential(h, tau):
    a_mat, b_vec = discretisation(h, tau)
    if tau > 0:
        cont = np.zeros((4, 4))
        cont[0, 1] = cont[1, 2] = 1.0
        cont[2, 2], cont[2, 3] = -1.0 / tau, 1.0 / tau
        expm = scipy.linalg.expm(cont * h)
        np.testing.assert_allclose(a_mat, expm[:3, :3], atol=1e-12)
        np.testing.assert_allclose(b_vec, expm[:3, 3], atol=1e-12)
    else:  # no lag: the command is the acceleration
        np.testing.assert_allclose(b_vec, [h * h / 2, h, 1.0], atol=1e-12)
        np.testing.assert_allclose(a_mat[:2, :2], [[1, h], [0, 1]], atol=1e-12)


def test_grid_sums_to_horizon_and_grows():
    steps = make_grid(5.0, 20, 0.1)
    assert steps.size == 20 and steps[0] == pytest.approx(0.1, rel=1e-6)
    assert steps.sum() == pytest.approx(5.0, abs=1e-12)
    assert np.all(np.diff(steps) > 0)
    np.testing.assert_allclose(make_grid(5.0, 25, 0.2), 0.2)
    with pytest.raises(ValueError):
        make_grid(5.0, 20, 0.3)


@pytest.fixture(scope="module")
def ocp3():
    return OCP(MPCConfig(), 3)


def test_fuel_rows_are_the_planning_model(ocp3):
    """Each stage's fuel cost (slacks at their optimum) is PowerFuelModel with the exact max(P, 0)
    at the mid-step speed and acceleration."""
    ocp = ocp3
    rng = np.random.default_rng(3)
    pm = ocp.stage_parameters()
    lay = ocp.stage_layout
    fm = PowerFuelModel(truck=TRUCK)
    xs = np.column_stack([np.zeros(21), rng.uniform(5, 30, 21), rng.uniform(-2, 0.5, 21)])
    u = rng.uniform(-3, 0.5, 20)
    z = np.vstack([xs[:-1].T, u[None, :]])
    out = np.asarray(ocp.stage_function(z, pm)).reshape(ocp.n_stage_out, -1, order="F")
    rows = out[ocp.stage_outputs["rows"]]
    drive = ocp.rows.index("fuel_drive")
    brake = ocp.rows.index("fuel_brake")
    for k, h in enumerate(ocp.steps):
        a_half, b_half = discretisation(h / 2, TRUCK.actuator_lag)
        mid = a_half @ xs[k] + b_half * u[k]
        power = float(fm.wheel_power(mid[V], mid[A]))
        np.testing.assert_allclose(-rows[drive, k] * 1000.0, power, rtol=1e-9, atol=1e-6)
        assert rows[brake, k] == 0.0  # the braking-power row is off while its weight is 0 (default)
        p_plus = max(power, 0.0)
        sigma = max(-rows[drive, k], 0.0)
        rho = out[ocp.stage_outputs["rho"], k][drive]
        big_r = out[ocp.stage_outputs["R"], k][drive]
        fuel_cost = rho * sigma + 0.5 * big_r * sigma**2 + h * fm.alpha0
        np.testing.assert_allclose(
            fuel_cost, h * (fm.alpha0 + fm.alpha1 * p_plus + fm.alpha2 * p_plus**2), rtol=1e-9
        )
    assert pm[lay.slice("h"), :].sum() == pytest.approx(5.0)


# --- constraint slots ----------------------------------------------------------------------------
def _slots(hyps, nodes, **options):
    """build_slots for a truck at x = 0 m, 20 m/s at t = 0, 3 slots, leads braking at 6 m/s²."""
    kw = dict(plan_time=0.0, ego_x=0.0, ego_v=20.0, n_slots=3, lead_safe_decel=6.0)
    return build_slots(hyps, nodes=nodes, **(kw | options))


def test_slots_mask_occupancy_and_ignore_vehicles_behind(ocp3):
    nodes = ocp3.nodes
    lead = _lead(40.0, 20.0)
    cut = _cut_in(30.0, 20.0, enter=2.0, p=0.6)
    behind = _lead(-30.0, 30.0, vid=5)  # overtakes from behind: never a lead in the horizon ahead...
    slots = _slots([cut, lead, behind], nodes, safety_probability=0.2, current_lane_vehicles=[1])
    ids = [u[0] for u in slots.used]
    assert ids[0] == 1 and 2 in ids  # likeliest first
    # ...until it is ahead of the truck: then it counts (front ahead of the truck's front)
    h_behind = ids.index(5) if 5 in ids else None
    if h_behind is not None:
        ahead = behind.trajectory.sample(nodes[1:])[0] > 20.0 * nodes[1:]
        np.testing.assert_array_equal(slots.gap_mask[h_behind] > 0, ahead)
    h_cut = ids.index(2)
    # occupied from 2.0 s, counted from the node whose nearest trajectory sample (0.1 s apart) is occupied
    np.testing.assert_array_equal(slots.gap_mask[h_cut] > 0, nodes[1:] > 1.95)
    np.testing.assert_allclose(
        slots.stop[h_cut][slots.gap_mask[h_cut] > 0],
        (slots.rear[h_cut] + 20.0**2 / 12.0)[slots.gap_mask[h_cut] > 0],
    )
    assert slots.used[h_cut][2] is True  # p = 0.6 ≥ p_safe: safety constraint on


def test_slots_when_every_lane_occupant_is_behind_the_truck(ocp3):
    """A slower car alongside predicted to merge in behind the truck: in the lane, never ahead.
    This raised a TypeError (an empty float array in a boolean mask) and the controller fell back to
    braking — the four side collisions of the second stress sweep."""
    beside = _cut_in(-8.0, 14.0, enter=1.0, p=0.6)  # rear 8 m behind the truck's front, slower
    slots = _slots([beside], ocp3.nodes, safety_probability=0.2)
    assert slots.n_used == 0 and slots.dropped == 0
    assert not slots.gap_mask.any() and not slots.safe_mask.any()


def test_short_occupancy_between_nodes_is_not_lost():
    t = np.arange(0.0, 6.01, 0.05)
    traj = Trajectory(t, 50 + 20 * t, np.full(t.size, 1.85), np.full(t.size, 20.0), np.zeros(t.size, int))
    occ = (t > 3.02) & (t < 3.08)  # one sample, between two nodes of a coarse grid
    hyp = Hypothesis(1, 0.5, traj, 4.5, 1.8, "keep", occ)
    nodes = np.array([2.5, 3.0, 3.5, 4.0])
    np.testing.assert_array_equal(resample_occupancy(hyp, nodes), [False, False, True, False])


def test_safety_flag_and_dropping(ocp3):
    hyps = [_lead(40.0, 20.0, p=0.1 + 0.05 * i, vid=1) for i in range(5)]  # split mass, all < 0.35
    slots = _slots(hyps, ocp3.nodes, safety_probability=0.5, current_lane_vehicles=[1])
    assert slots.dropped == 2 and slots.n_used == 3
    probs = [u[1] for u in slots.used]
    assert probs == sorted(probs, reverse=True)
    # below p_safe, but the most likely future of a vehicle already in the lane keeps its safety row
    assert [u[2] for u in slots.used] == [True, False, False]


# --- solvers ---------------------------------------------------------------------------------------
REQUESTS = {
    "free road": plan_request_from_state(0.0, 0.0, 20.0, 0.0, 25.0),
    "following": plan_request_from_state(0.0, 0.0, 22.0, 0.0, 25.0, [_lead(42.0, 20.0)], [1]),
    "lead braking": plan_request_from_state(0.0, 0.0, 25.0, 0.0, 25.0, [_lead(40.0, 25.0, accel=-4.0)], [1]),
    "cut-in": plan_request_from_state(
        0.0, 0.0, 24.0, 0.0, 25.0, [_lead(90.0, 24.0), _cut_in(30.0, 22.0, 2.0, 0.7)], [1]
    ),
    "too close": plan_request_from_state(0.0, 0.0, 25.0, -0.5, 25.0, [_lead(12.0, 20.0)], [1]),
}


@pytest.fixture(scope="module")
def solvers():
    cfg = MPCConfig(max_hypotheses=3, max_iter=30, tolerance=1e-6)
    return {name: LongitudinalMPC(cfg, solver=name) for name in ("sqp-riccati", "ipopt", "sqp-piqp")}


@pytest.mark.parametrize("case", list(REQUESTS))
def test_solvers_agree_with_ipopt(solvers, case):
    req = REQUESTS[case]
    plans = {}
    for name, mpc in solvers.items():
        mpc.reset()
        plan = mpc.plan(req)
        assert plan.result is not None and plan.result.success, (name, plan.result and plan.result.status)
        plans[name] = plan
    f_ref = plans["ipopt"].objective
    for name in ("sqp-riccati", "sqp-piqp"):
        assert plans[name].objective == pytest.approx(f_ref, rel=1e-4), name
        np.testing.assert_allclose(plans[name].commands, plans["ipopt"].commands, atol=2e-2)


def test_riccati_objective_is_the_nlp_objective(solvers):
    mpc = solvers["sqp-riccati"]
    mpc.reset()
    req = REQUESTS["cut-in"]
    plan = mpc.plan(req)
    p, _, _ = mpc.parameters(req)
    f_nlp = float(mpc.ocp.functions["f"](plan.result.w, p))
    assert plan.objective == pytest.approx(f_nlp, rel=1e-10)


def test_default_mpc_respects_power_limit_and_bounds():
    mpc = LongitudinalMPC(MPCConfig(max_hypotheses=2))

    @settings(max_examples=12, deadline=None)
    @given(
        v=st.floats(0.0, 30.0),
        a=st.floats(-3.0, 1.0),
        gap=st.one_of(st.none(), st.floats(3.0, 120.0)),
        v_lead=st.floats(0.0, 30.0),
    )
    def check(v, a, gap, v_lead):
        mpc.reset()
        hyps = [] if gap is None else [_lead(gap, v_lead)]
        plan = mpc.plan(plan_request_from_state(0.0, 0.0, v, a, 25.0, hyps, [1] if hyps else []))
        u = plan.commands
        assert np.all(np.isfinite(u)) and np.all(np.isfinite(plan.states))
        assert np.all(u >= -TRUCK.max_brake_decel - 1e-6) and np.all(u <= 2.0 + 1e-6)
        if plan.fallback is None:
            v_nodes = np.maximum(plan.states[:-1, V], 0.0)
            v_c = TRUCK.max_power / TRUCK.max_traction_force
            a_max = (TRUCK.max_power / np.sqrt(v_nodes**2 + v_c**2) - TRUCK.resistance_force(v_nodes)) / (
                TRUCK.effective_mass
            )
            assert np.all(u <= a_max + 1e-3)
            assert plan.states[0, S] == 0.0

    check()


def test_solve_is_deterministic_and_warm_start_changes_nothing_at_a_fixed_point():
    mpc = LongitudinalMPC(MPCConfig(max_hypotheses=2, max_iter=20, tolerance=1e-7))
    req = REQUESTS["following"]
    first = mpc.plan(req)
    again = mpc.plan(req)  # warm-started from its own solution, shift 0
    np.testing.assert_allclose(again.commands, first.commands, atol=1e-5)
    assert math.isclose(again.objective, first.objective, rel_tol=1e-8)


def test_held_hypotheses_are_stacked_once_and_give_the_slots_of_a_fresh_build():
    """The MPC keeps a prediction's HypothesisStack while the same hypotheses come back (a held
    prediction) and samples it at each cycle's plan time: the slots are those of building from the
    hypotheses afresh, bit for bit; other hypotheses get a new stack."""
    mpc = LongitudinalMPC(MPCConfig(max_hypotheses=3))
    held = (_lead(30.0, 18.0), _cut_in(15.0, 17.0, 1.2, 0.4), _cut_in(60.0, 25.0, 9.0, 0.3, vid=3))
    stacks = []
    for k in range(4):
        t = 0.05 * k
        req = plan_request_from_state(t, 20.0 * t, 20.0, 0.0, 25.0, held, [1])
        _, _, slots = mpc.parameters(req)
        stacks.append(mpc._stack)
        fresh = build_slots(
            list(held),
            plan_time=req.plan_time,
            nodes=mpc.ocp.nodes,
            ego_x=20.0 * t,
            ego_v=20.0,
            n_slots=mpc.ocp.n_slots,
            safety_probability=mpc.config.safety_probability,
            lead_safe_decel=mpc.config.lead_safe_decel,
            current_lane_vehicles=[1],
        )
        for name in ("rear", "stop", "gap_mask", "safe_mask", "weight", "v_end"):
            np.testing.assert_array_equal(getattr(slots, name), getattr(fresh, name))
        assert slots.used == fresh.used and slots.dropped == fresh.dropped
    assert all(s is stacks[0] for s in stacks)
    assert len(stacks[0]) == 2  # the third never occupies the lane within its trajectory's 6 s
    other = (_lead(30.0, 18.0),)
    mpc.parameters(plan_request_from_state(0.2, 4.0, 20.0, 0.0, 25.0, other, [1]))
    assert mpc._stack is not stacks[0] and mpc._stack.same_as(other)
