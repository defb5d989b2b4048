"""gcs_bridge.model.geodesy: the local NED frame on the sphere about an origin."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcs_bridge.model.geodesy import EARTH_RADIUS_M, PX4_SITL_ORIGIN, GeodeticOrigin

ORIGIN = GeodeticOrigin(*PX4_SITL_ORIGIN)


def test_the_origin_maps_to_itself_and_down_is_lower():
    assert ORIGIN.to_geodetic(0.0, 0.0, 2.5) == (47.397742, 8.545594, 488.0 - 2.5)


def test_a_kilometre_north_and_east_are_the_arcs_they_should_be():
    lat, lon, _ = ORIGIN.to_geodetic(1000.0, 0.0, 0.0)
    assert lat - ORIGIN.latitude_deg == pytest.approx(math.degrees(1000.0 / EARTH_RADIUS_M), rel=1e-9)
    assert lon == pytest.approx(ORIGIN.longitude_deg, abs=1e-12)
    lat, lon, _ = ORIGIN.to_geodetic(0.0, 1000.0, 0.0)
    expected = math.degrees(1000.0 / (EARTH_RADIUS_M * math.cos(math.radians(ORIGIN.latitude_deg))))
    assert lon - ORIGIN.longitude_deg == pytest.approx(expected, rel=1e-6)   # a great circle, not a parallel
    assert lat < ORIGIN.latitude_deg              # due east, the great circle has its vertex here: it drops south


@given(st.floats(-5e4, 5e4), st.floats(-5e4, 5e4), st.floats(-500, 500),
       st.floats(-80, 80), st.floats(-179, 179))
def test_local_and_geodetic_round_trip(north, east, down, lat0, lon0):
    origin = GeodeticOrigin(lat0, lon0, 10.0)
    back = origin.to_local(*origin.to_geodetic(north, east, down))
    assert back == pytest.approx((north, east, down), abs=1e-5)


@pytest.mark.parametrize("lat, lon, alt", [(90.0, 0.0, 0.0), (0.0, 181.0, 0.0), (math.nan, 0.0, 0.0),
                                           (0.0, 0.0, math.inf)])
def test_an_impossible_origin_is_refused(lat, lon, alt):
    with pytest.raises(ValueError, match="origin"):
        GeodeticOrigin(lat, lon, alt)
