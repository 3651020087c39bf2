"""Reward of a joint state (eq. 1) and the discounted horizon value (eq. 2)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from prediction.levelk.reward import (
    RewardConfig,
    desired_speeds,
    discount_weights,
    horizon_values,
    state_rewards,
)
from vehicle_models.config import ConfigError, dataclass_from_mapping
from vehicle_models.scene import Road

ROAD = Road(3, lane_width=3.7, speed_limit=25.0)
W = 3.7


def one_step(x, y, v, a, ox, oy, ov=20.0, cfg=None, length=4.5, width=1.8, v_des=25.0):
    """Terms for one candidate, one other, one time step."""
    return state_rewards(
        np.array([[x]]),
        np.array([[y]]),
        np.array([[v]]),
        np.array([[a]]),
        length,
        width,
        v_des,
        np.array([[ox]]),
        np.array([[oy]]),
        np.array([[ov]]),
        np.array([4.5]),
        np.array([1.8]),
        ROAD,
        cfg or RewardConfig(),
    )


def test_collision_envelope_and_free_closed_forms():
    cfg = RewardConfig()
    centre = 1.5 * W
    # bodies overlap longitudinally (other's rear at 8 − 4.5 = 3.5 < our front 5) in the same lane
    t = one_step(5.0, centre, 20.0, 0.0, 8.0, centre)
    assert t["Rc"][0, 0] == -1 and t["Rs"][0, 0] == -1
    # a 0.5 m gap: no collision, but the 1.25× envelopes (0.5625 m each end) overlap
    t = one_step(5.0, centre, 20.0, 0.0, 5.0 + 4.5 + 0.5, centre)
    assert t["Rc"][0, 0] == 0 and t["Rs"][0, 0] == -1
    # a 1.2 m gap: clear of both (envelopes need 1.125 m)
    t = one_step(5.0, centre, 20.0, 0.0, 5.0 + 4.5 + 1.2, centre)
    assert t["Rc"][0, 0] == 0 and t["Rs"][0, 0] == 0
    # side by side in adjacent lanes: centres 3.7 m apart > 1.25·1.8 = 2.25 m
    t = one_step(5.0, centre, 20.0, 0.0, 5.0, centre + W)
    assert t["Rc"][0, 0] == 0 and t["Rs"][0, 0] == 0
    # laterally 2.0 m apart: envelopes (2.25 m) overlap, bodies (1.8 m) do not
    t = one_step(5.0, centre, 20.0, 0.0, 5.0, centre + 2.0)
    assert t["Rc"][0, 0] == 0 and t["Rs"][0, 0] == -1
    # velocity objective and effort: Rf = 1 − |20 − 25|/25 = 0.8, Ra = −(1.5)²
    t = one_step(5.0, centre, 20.0, 1.5, 100.0, centre)
    assert t["Rf"][0, 0] == pytest.approx(0.8)
    assert t["Ra"][0, 0] == pytest.approx(-2.25)
    assert t["C"][0, 0] == pytest.approx(cfg.velocity * 0.8 - cfg.comfort * 2.25)


def test_road_rule_and_lane_marking():
    # straddling the marking between lanes 0 and 1: y = 3.7, body 2.8–4.6
    t = one_step(0.0, W, 20.0, 0.0, 100.0, 0.5 * W)
    assert t["Rm"][0, 0] == -1 and t["Ro"][0, 0] == 0
    # off the road on the right (y = 0.5, body from −0.4)
    t = one_step(0.0, 0.5, 20.0, 0.0, 100.0, 0.5 * W)
    assert t["Ro"][0, 0] == -1 and t["Rm"][0, 0] == 0
    # in a lane that does not exist (a 4th lane on a 3-lane road)
    t = one_step(0.0, 3.5 * W, 20.0, 0.0, 100.0, 0.5 * W)
    assert t["Ro"][0, 0] == -1


def test_velocity_term_peaks_at_desired_speed_and_is_floored():
    cfg = RewardConfig()
    rf = [
        one_step(0.0, 0.5 * W, v, 0.0, 300.0, 0.5 * W, cfg=cfg)["Rf"][0, 0]
        for v in (0.0, 12.5, 25.0, 30.0, 80.0)
    ]
    np.testing.assert_allclose(rf, [0.0, 0.5, 1.0, 0.8, -1.0])


def test_time_gap_stretches_envelope_forward():
    centre = 0.5 * W
    gap = 5.0  # m of bumper gap at 20 m/s
    base = one_step(0.0, centre, 20.0, 0.0, gap + 4.5, centre)
    stretched = one_step(0.0, centre, 20.0, 0.0, gap + 4.5, centre, cfg=RewardConfig(envelope_time_gap=0.5))
    assert base["Rs"][0, 0] == 0 and stretched["Rs"][0, 0] == -1


def test_discounted_normalised_value_closed_form():
    """A constant per-step reward C gives V = C when normalised and C·Σγ^(t−1) otherwise."""
    T = 100
    cfg = RewardConfig(discount=0.95)
    x = np.tile(np.arange(T + 1) * 1.0, (1, 1))
    y = np.full((1, T + 1), 0.5 * W)
    v = np.full((1, T + 1), 20.0)
    a = np.zeros((1, T + 1))
    empty = np.zeros((0, T + 1))
    args = (
        x,
        y,
        v,
        a,
        np.array([-1]),
        np.array([4.5]),
        np.array([1.8]),
        np.array([25.0]),
        empty,
        empty,
        empty,
    )
    val = horizon_values(*args, np.zeros(0), np.zeros(0), ROAD, cfg)
    assert val[0] == pytest.approx(cfg.velocity * 0.8)
    raw = horizon_values(*args, np.zeros(0), np.zeros(0), ROAD, RewardConfig(discount=0.95, normalise=False))
    assert raw[0] == pytest.approx(cfg.velocity * 0.8 * discount_weights(T, 0.95).sum())
    assert discount_weights(3, 0.5).tolist() == [1.0, 0.5, 0.25]


@settings(max_examples=25)
@given(seed=st.integers(0, 10_000), n_c=st.integers(1, 6), n_o=st.integers(0, 4))
def test_compiled_values_equal_numpy_reference(seed, n_c, n_o):
    rng = np.random.default_rng(seed)
    T = 30
    cfg = RewardConfig(envelope_time_gap=float(rng.uniform(0, 1)), discount=0.97)
    x = rng.uniform(0, 40, (n_c, 1)) + np.cumsum(rng.uniform(0.5, 1.5, (n_c, T + 1)), axis=1)
    y = rng.uniform(-0.5, 3.2 * W, (n_c, 1)) + np.cumsum(rng.normal(0, 0.05, (n_c, T + 1)), axis=1)
    v = rng.uniform(5, 35, (n_c, T + 1))
    a = rng.normal(0, 1, (n_c, T + 1))
    ox = rng.uniform(0, 60, (n_o, 1)) + np.cumsum(rng.uniform(0.5, 1.5, (n_o, T + 1)), axis=1)
    oy = np.repeat(rng.uniform(0, 3 * W, (n_o, 1)), T + 1, axis=1)
    ov = rng.uniform(5, 35, (n_o, T + 1))
    ol, ow = rng.uniform(4, 17, n_o), rng.uniform(1.6, 2.6, n_o)
    lengths, widths, vdes = rng.uniform(4, 17, n_c), rng.uniform(1.6, 2.6, n_c), rng.uniform(15, 30, n_c)
    owner = rng.integers(-1, max(n_o, 1), n_c) if n_o else np.full(n_c, -1)
    got = horizon_values(x, y, v, a, owner, lengths, widths, vdes, ox, oy, ov, ol, ow, ROAD, cfg)
    w = discount_weights(T, cfg.discount)
    for c in range(n_c):
        keep = [j for j in range(n_o) if j != owner[c]]
        terms = state_rewards(
            x[c : c + 1, 1:], y[c : c + 1, 1:], v[c : c + 1, 1:], a[c : c + 1, :-1], lengths[c], widths[c],
            vdes[c], ox[keep, 1:], oy[keep, 1:], ov[keep, 1:], ol[keep], ow[keep], ROAD, cfg,
        )  # fmt: skip
        expected = float(np.sum(w * terms["C"][0]) / w.sum())
        assert got[c] == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_desired_speed_rule():
    np.testing.assert_allclose(desired_speeds([10.0, 30.0], ROAD, RewardConfig()), [25.0, 30.0])
    np.testing.assert_allclose(
        desired_speeds([10.0, 0.0], ROAD, RewardConfig(desired_speed_factor=0.0)), [10.0, 1.0]
    )


def test_config_validation():
    with pytest.raises(ValueError, match="discount"):
        RewardConfig(discount=1.5)
    with pytest.raises(ValueError, match="collision"):
        RewardConfig(collision=-1.0)
    with pytest.raises(ValueError, match="envelope_factor"):
        RewardConfig(envelope_factor=0.9)
    with pytest.raises(ConfigError, match="unknown key"):
        dataclass_from_mapping(RewardConfig, {"colision": 1.0}, "levelk.toml")
