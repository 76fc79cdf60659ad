"""Frames: ENU <-> WGS84 <-> NED round trips against pymap3d's ellipsoid."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from skynet import frames

origin = frames.Origin(-33.852, 151.2108, 20.0)  # Sydney Harbour Bridge, roughly
coord = st.floats(-2000, 2000, allow_nan=False)


@settings(max_examples=100)
@given(coord, coord, st.floats(-50, 500))
def test_enu_geodetic_round_trip(e, n, u):
    g = frames.enu_to_geodetic([e, n, u], origin)
    back = frames.geodetic_to_enu(g[0], g[1], g[2], origin)
    np.testing.assert_allclose(back, [e, n, u], atol=1e-6)


@settings(max_examples=200)
@given(coord, coord, st.floats(-50, 500), st.floats(-80, 80), st.floats(-179, 179))
def test_the_scalar_point_conversions_agree_with_pymap3d(e, n, u, lat0, lon0):
    """skynet.geodesy's scalar path (the agent's and the SITL's per-sample conversions) against
    pymap3d's arrays, anywhere on the ellipsoid: to 1 mm and 1e-8 deg (~1 mm), both ways."""
    o = frames.Origin(lat0, lon0, 100.0)
    np.testing.assert_allclose(frames.enu_point_to_geodetic([e, n, u], o), frames.enu_to_geodetic([e, n, u], o),
                               rtol=0, atol=1e-8)
    g = frames.enu_to_geodetic([e, n, u], o)
    np.testing.assert_allclose(frames.geodetic_point_to_enu(*g, o), frames.geodetic_to_enu(*g, o), rtol=0, atol=1e-3)


def test_known_offsets():
    # 1 m north is ~1/111 km of latitude; east shrinks with cos(lat)
    g = frames.enu_to_geodetic([0.0, 111.0, 0.0], origin)
    assert g[0] - origin.lat_deg == pytest.approx(0.001, rel=0.01)
    g = frames.enu_to_geodetic([100.0, 0.0, 0.0], origin)
    assert (g[1] - origin.lon_deg) * 111320 * np.cos(np.radians(origin.lat_deg)) == pytest.approx(100, rel=0.01)


def test_ned_enu_swap_and_vectorised():
    v = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, -6.0]])
    ned = frames.enu_to_ned(v)
    np.testing.assert_array_equal(ned, [[2.0, 1.0, -3.0], [5.0, 4.0, 6.0]])
    np.testing.assert_array_equal(frames.ned_to_enu(ned), v)
    g = frames.ned_to_geodetic([10.0, 20.0, -5.0], origin)
    np.testing.assert_allclose(frames.geodetic_to_ned(*g, origin), [10.0, 20.0, -5.0], atol=1e-6)
    np.testing.assert_allclose(frames.geodetic_to_enu(*g, origin), [20.0, 10.0, 5.0], atol=1e-6)


@given(st.floats(-10, 10))
def test_yaw_heading(h):
    y = frames.heading_to_yaw_enu(h)
    assert -np.pi < y <= np.pi
    assert np.cos(frames.yaw_enu_to_heading(y) - h) == pytest.approx(1.0)


def test_origin_validation():
    with pytest.raises(ValueError):
        frames.Origin(95.0, 0.0, 0.0)
