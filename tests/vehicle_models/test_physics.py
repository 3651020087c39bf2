import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle_models import physics

speeds = st.floats(min_value=0.0, max_value=60.0, allow_nan=False)


def test_braking_distance_closed_form():
    assert physics.braking_distance(20.0, 4.0) == pytest.approx(50.0)
    assert physics.braking_distance(20.0, 4.0, reaction_time=1.0) == pytest.approx(70.0)
    with pytest.raises(ValueError, match="decel"):
        physics.braking_distance(20.0, 0.0)


@given(speeds, speeds, st.floats(min_value=0.5, max_value=10.0))
def test_braking_distance_grows_with_speed(v1, v2, decel):
    lo, hi = sorted((v1, v2))
    assert physics.braking_distance(lo, decel) <= physics.braking_distance(hi, decel)


def test_stopped_equivalent_and_safe_distance():
    assert physics.stopped_equivalent_position(100.0, 10.0, 2.5) == pytest.approx(120.0)
    # openpilot's d_safe(v) = v²/(2·2.5) + T·v + 6
    v = 20.0
    assert physics.safe_following_distance(v, 1.45, 6.0, decel=2.5) == pytest.approx(
        v * v / 5.0 + 1.45 * v + 6.0
    )


def test_time_to_collision_and_gap():
    assert physics.time_to_collision(30.0, 25.0, 20.0) == pytest.approx(6.0)
    assert physics.time_to_collision(30.0, 20.0, 25.0) == math.inf
    assert physics.time_to_collision(-1.0, 20.0, 25.0) == 0.0
    np.testing.assert_allclose(physics.time_gap(np.array([36.0, 10.0]), np.array([20.0, 0.0])), [1.8, np.inf])
    assert physics.kinetic_energy(2.0, 3.0) == pytest.approx(9.0)
