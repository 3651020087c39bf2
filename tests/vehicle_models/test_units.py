import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle_models import units

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


def test_known_values():
    assert units.ft_to_m(1.0) == pytest.approx(0.3048, abs=0)
    assert units.kmh_to_mps(90.0) == pytest.approx(25.0)
    assert units.mph_to_mps(60.0) == pytest.approx(26.8224)
    assert units.gallons_to_litres(1.0) == pytest.approx(3.785411784)
    assert units.fps_to_mps(10.0) == pytest.approx(3.048)


def test_arrays_keep_shape():
    out = units.ft_to_m(np.array([[1.0, 2.0], [3.0, 4.0]]))
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out, np.array([[1, 2], [3, 4]]) * 0.3048)


@given(finite)
def test_round_trips(value):
    for fwd, back in [
        (units.ft_to_m, units.m_to_ft),
        (units.kmh_to_mps, units.mps_to_kmh),
        (units.mph_to_mps, units.mps_to_mph),
        (units.litres_to_gallons, units.gallons_to_litres),
        (units.grams_to_litres, units.litres_to_grams),
        (units.kw_to_w, units.w_to_kw),
    ]:
        assert back(fwd(value)) == pytest.approx(value, rel=1e-12, abs=1e-9)


def test_fuel_consumption():
    # 33.16 L/100 km at 25 m/s is 6.92 g/s of diesel at 0.835 kg/L
    grams_per_100km = 6.9219 * (100e3 / 25.0)
    assert units.l_per_100km(grams_per_100km, 100e3) == pytest.approx(33.16, abs=0.01)
    assert np.isnan(units.l_per_100km(10.0, 0.0))
    # 100 km per 33.16 L is 7.09 mpg (US)
    assert units.l_per_100km_to_mpg(33.16) == pytest.approx(235.215 / 33.16, rel=1e-4)
