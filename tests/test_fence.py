"""sitl.fence: the geofence's geometry and naming, checked against cases worked by hand."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.frames import Origin, enu_to_geodetic
from sitl.fence import FENCE_PARAMS, FenceType, Zone, breaches, fence_names, inside_polygon, inside_zone, zones_of
from sitl.mission_store import MissionItem, MissionType

HOME = Origin(-35.363261, 149.165230, 584.0)
SQUARE = np.array([[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]])
#: an L-shaped (concave) polygon: the square's north-east quarter cut out
ELL = np.array([[-10.0, -10.0], [10.0, -10.0], [10.0, 0.0], [0.0, 0.0], [0.0, 10.0], [-10.0, 10.0]])


def vertex(seq: int, east_m: float, north_m: float, n: int, cmd=M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
           p1: float | None = None) -> MissionItem:
    lat, lon, _ = enu_to_geodetic(np.array([east_m, north_m, 0.0]), HOME)
    return MissionItem(seq, M.MAV_FRAME_GLOBAL, cmd, 0, 1, float(n if p1 is None else p1), 0, 0, 0,
                       int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, MissionType.FENCE)


# no deadline: how long an example takes on a loaded 2-core machine says nothing about the geometry
@settings(deadline=None)
@given(st.floats(-9.99, 9.99), st.floats(-9.99, 9.99))
def test_points_of_a_square_are_inside_it_and_those_past_its_edge_are_not(x, y):
    assert inside_polygon((x, y), SQUARE)
    assert not inside_polygon((x + 20.0, y), SQUARE) and not inside_polygon((x, y - 20.0), SQUARE)


def test_the_cut_out_corner_of_a_concave_polygon_is_outside():
    assert inside_polygon((-5.0, 5.0), ELL) and inside_polygon((5.0, -5.0), ELL)
    assert not inside_polygon((5.0, 5.0), ELL)


def params(**kw) -> dict[str, float]:
    return {**FENCE_PARAMS, "FENCE_ENABLE": 1.0, **kw}


def test_altitude_and_circle_breaches_and_their_distance():
    assert breaches((0.0, 0.0, 50.0), params(), []) == (FenceType(0), 0.0)
    assert breaches((0.0, 0.0, 110.0), params(), []) == (FenceType.ALT_MAX, 10.0)
    # both: the distance outside is the larger of the two (1 m above, 2.65 m outside the circle)
    kind, beyond = breaches((300.0, 40.0, 101.0), params(), [])
    assert kind == FenceType.ALT_MAX | FenceType.CIRCLE and beyond == np.hypot(300.0, 40.0) - 300.0
    # disabled, or a type not configured: nothing
    assert breaches((0.0, 0.0, 110.0), params(FENCE_ENABLE=0.0), [])[0] == FenceType(0)
    assert breaches((0.0, 0.0, 110.0), params(FENCE_TYPE=2.0), [])[0] == FenceType(0)


def test_uploaded_inclusion_polygon_and_exclusion_circle():
    items = tuple(vertex(i, e, n, 4) for i, (e, n) in enumerate(SQUARE))
    items += (vertex(4, 5.0, 5.0, 0, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, p1=2.0),)
    zones, why = zones_of(items, HOME)
    assert why == "" and len(zones) == 2 and zones[0].inclusion and not zones[1].inclusion
    np.testing.assert_allclose(zones[0].vertices_xy_m, SQUARE, atol=0.02)     # degE7 is ~1 cm
    assert breaches((0.0, 0.0, 5.0), params(), zones)[0] == FenceType(0)
    assert breaches((15.0, 0.0, 5.0), params(), zones)[0] == FenceType.POLYGON   # outside the square
    assert breaches((5.5, 5.0, 5.0), params(), zones)[0] == FenceType.POLYGON    # inside the exclusion
    assert breaches((15.0, 0.0, 5.0), params(FENCE_TYPE=3.0), zones)[0] == FenceType(0)


def test_a_polygon_with_a_wrong_vertex_count_is_refused_with_its_reason():
    items = tuple(vertex(i, e, n, 5) for i, (e, n) in enumerate(SQUARE))
    zones, why = zones_of(items, HOME)
    assert zones == [] and why == "Fence item 0: bad polygon vertex count 5"
    zones, why = zones_of((vertex(0, 0, 0, 0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, p1=0.0),), HOME)
    assert "radius" in why


def test_fence_names_as_ardupilot_prints_them():
    assert fence_names(FenceType.CIRCLE) == "Circle fence"
    assert fence_names(FenceType.ALT_MAX | FenceType.CIRCLE) == "Max Alt and Circle fences"
    assert fence_names(FenceType.ALT_MAX | FenceType.CIRCLE | FenceType.POLYGON) == "Max Alt, Circle and Polygon fences"


def test_zone_circle_is_about_its_centre():
    z = Zone(True, np.array([[3.0, 4.0]]), 1.0)
    assert inside_zone((3.5, 4.5), z) and not inside_zone((0.0, 0.0), z)
