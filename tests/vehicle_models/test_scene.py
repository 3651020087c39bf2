import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle_models.scene import Exit, LaneNumbering, Road, Scene, VehicleState, lane_overlap


def veh(i, x, lane=1, v=25.0, **kw):
    road = Road(3)
    return VehicleState(id=i, x=x, y=float(road.lane_center(lane)), lane=lane, v=v, **kw)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("x", math.nan, "x must be finite"),
        ("v", math.inf, "v must be finite"),
        ("v", -1.0, "v must be ≥ 0"),
        ("length", -4.5, "length must be positive"),
        ("width", 0.0, "width must be positive"),
        ("a", "fast", "a must be a number"),
    ],
)
def test_vehicle_validation_names_the_field(field, value, match):
    kwargs = dict(id=1, x=0.0, y=5.5, lane=1, v=20.0)
    kwargs[field] = value
    with pytest.raises(ValueError, match=match):
        VehicleState(**kwargs)


def test_scene_validation():
    road = Road(3)
    with pytest.raises(ValueError, match="duplicate vehicle id 1"):
        Scene(0.0, road, (veh(1, 0.0), veh(1, 30.0)))
    with pytest.raises(ValueError, match=r"lane 3.*does not have"):
        Scene(0.0, road, (VehicleState(id=1, x=0, y=12.0, lane=3, v=20.0),))
    with pytest.raises(ValueError, match="ego_id 7"):
        Scene(0.0, road, (veh(1, 0.0),), ego_id=7)
    with pytest.raises(ValueError, match="time must be finite"):
        Scene(math.nan, road, ())
    with pytest.raises(ValueError, match="n_lanes must be at least 1"):
        Road(0)
    with pytest.raises(ValueError, match="lane_width must be positive"):
        Road(2, lane_width=-3.0)


def test_immutable():
    s = Scene(0.0, Road(3), (veh(1, 0.0),), ego_id=1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.time = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.ego.v = 3.0  # type: ignore[misc]


def test_neighbours_and_gap():
    s = Scene(0.0, Road(3), (veh(1, 0.0), veh(2, 50.0), veh(3, 30.0, lane=2), veh(4, -20.0)), ego_id=1)
    assert s.leader_of(1).id == 2
    assert s.leader_of(1, lane=2).id == 3
    assert s.leader_of(2) is None
    assert s.follower_of(1).id == 4
    assert s.gap_to(1, 2) == pytest.approx(50.0 - 4.5)
    sub = s.within(1, ahead=40.0, behind=10.0, lateral=4.0)
    assert set(sub.ids) == {1, 3}
    arr = s.arrays()
    assert list(arr.ids) == [1, 2, 3, 4]
    assert arr.x[s.index_of(3)] == 30.0


def test_lane_labels():
    ngsim = Road(6, numbering=LaneNumbering.LEFT_IS_ONE)
    assert ngsim.lane_from_label(1) == 5  # leftmost
    assert ngsim.lane_from_label(6) == 0  # rightmost
    assert ngsim.label_of_lane(ngsim.lane_from_label(3)) == 3
    with pytest.raises(ValueError, match="lane label 7 does not exist"):
        ngsim.lane_from_label(7)
    assert Road(3, numbering="right_is_one").lane_from_label(1) == 0


def test_lane_geometry():
    road = Road(3, lane_width=3.5)
    assert road.lane_center(0) == pytest.approx(1.75)
    assert int(road.lane_of(5.0)) == 1
    assert lane_overlap(3.5, 2.0, 1, road) == pytest.approx(1.0)
    assert lane_overlap(1.75, 1.8, 1, road) == pytest.approx(0.0)
    assert bool(road.on_road(1.0, 1.8)) and not bool(road.on_road(0.5, 1.8))


@given(
    x=st.floats(allow_nan=True, allow_infinity=True),
    v=st.floats(allow_nan=True, allow_infinity=True),
    length=st.floats(allow_nan=True, allow_infinity=True),
    lane=st.integers(-3, 6),
)
def test_scene_constructor_fuzz(x, v, length, lane):
    """Any input either builds a valid scene or raises ValueError; never anything else."""
    road = Road(3)
    try:
        s = Scene(0.0, road, (VehicleState(id=1, x=x, y=1.0, lane=lane, v=v, length=length),))
    except ValueError:
        return
    veh = s.vehicles[0]
    assert math.isfinite(veh.x) and veh.v >= 0 and veh.length > 0 and road.has_lane(veh.lane)


# ------------------------------------------------------------------------------------------------
# map features: lanes that start or end, exits and forks, per-lane speed limits
# ------------------------------------------------------------------------------------------------
def test_road_without_features_is_the_plain_road():
    road = Road(3)
    assert not road.has_features
    assert road.lane_start(0) == -math.inf and road.lane_end(2) == math.inf
    assert road.lane_speed_limit(1) == road.speed_limit
    bounds = road.lane_bounds()
    assert bounds.shape == (3, 2)
    assert (bounds[:, 0] == -math.inf).all() and (bounds[:, 1] == math.inf).all()
    assert Road(3) == Road(3, lane_starts=(), lane_ends=(), lane_speed_limits=(), exits=())


def test_road_features():
    inf = math.inf
    road = Road(
        3,
        lane_starts=(100.0, -inf, -inf),  # an on-ramp lane joins at 100 m…
        lane_ends=(400.0, inf, inf),  # …and ends at 400 m
        lane_speed_limits=(20.0, 27.8, 27.8),
        exits=(Exit("airport", 900.0, (0, 1)),),
    )
    assert road.has_features
    assert list(road.lane_exists_at([0, 0, 0, 1], [50.0, 150.0, 450.0, 450.0])) == [False, True, False, True]
    assert road.lane_speed_limit(0) == 20.0
    np.testing.assert_array_equal(road.lane_speed_limit(np.array([0, 2])), [20.0, 27.8])
    through = road.lane_bounds()
    np.testing.assert_array_equal(through[:, 1], [400.0, inf, inf])
    bound = road.lane_bounds("airport")  # the exit's lanes lead to it; the others end at it
    np.testing.assert_array_equal(bound[:, 1], [inf, inf, 900.0])
    assert road.exit_named("airport").lanes == (0, 1)
    with pytest.raises(KeyError, match=r"no exit 'zoo'.*airport"):
        road.exit_named("zoo")
    hash(road)  # still hashable (frozen, tuples)
    assert Exit("a", 1.0, [1, 0]).lanes == (0, 1)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"lane_ends": (100.0, 200.0)}, "lane_ends has 2 values for 3 lanes"),
        ({"lane_ends": (math.nan, math.inf, math.inf)}, r"lane_ends\[0\] must be finite or inf"),
        ({"lane_starts": (math.inf, 0.0, 0.0)}, r"lane_starts\[0\] must be finite or -inf"),
        ({"lane_starts": (500.0, 0.0, 0.0), "lane_ends": (400.0, 900.0, 900.0)}, "lane 0 starts at 500"),
        ({"lane_speed_limits": (20.0, -1.0, 20.0)}, r"lane_speed_limits\[1\] must be positive"),
        ({"lane_speed_limits": (20.0, "fast", 20.0)}, r"lane_speed_limits\[1\] must be a number"),
        ({"exits": (Exit("a", 10.0, (3,)),)}, "lane 3 does not exist"),
        ({"exits": (Exit("a", 10.0, (0,)), Exit("a", 20.0, (1,)))}, "two exits named 'a'"),
        ({"exits": ("a",)}, r"exits\[0\] must be an Exit"),
        ({"lane_ends": 5.0}, "lane_ends must be a sequence"),
    ],
)
def test_road_feature_validation_names_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Road(3, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"name": "", "position": 1.0, "lanes": (0,)}, "name must be a non-empty string"),
        ({"name": "a", "position": math.nan, "lanes": (0,)}, "position must be finite"),
        ({"name": "a", "position": 1.0, "lanes": ()}, "at least one lane"),
        ({"name": "a", "position": 1.0, "lanes": (0, 0)}, "a lane twice"),
        ({"name": "a", "position": 1.0, "lanes": (0.5,)}, "must hold integers"),
    ],
)
def test_exit_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Exit(**kwargs)
