"""skynet.site: ray casting on cylinders and polygons, camera geometry."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skynet.pinhole import camera_rotation_enu, matrix_to_quat_xyzw, pixel_rays, project, quat_xyzw_to_matrix
from skynet.site import Cylinder, Polygon, Site, SiteError, facing, rectangle

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_cylinder_hit_point_normal_and_uv():
    site = Site((Cylinder("p", (0.0, 0.0), 1.0, 8.0),))
    h = site.raycast(np.array([5.0, 0.0, 1.0]), np.array([[-1.0, 0.0, 0.0]]))
    assert h.surface[0] == 0
    assert h.t[0] == pytest.approx(4.0)
    np.testing.assert_allclose(h.point_enu_m[0], [1.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(h.normal[0], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(h.uv_m[0], [0.0, 1.0], atol=1e-12)
    # a quarter turn round: u = r * pi/2
    h = site.raycast(np.array([0.0, 5.0, 2.0]), np.array([[0.0, -1.0, 0.0]]))
    np.testing.assert_allclose(h.uv_m[0], [math.pi / 2, 2.0], atol=1e-12)


def test_cylinder_misses_above_beside_and_behind():
    site = Site((Cylinder("p", (0.0, 0.0), 1.0, 8.0, base_z_m=1.0),))
    o = np.array([5.0, 0.0, 0.0])
    d = np.array([[-1.0, 0.0, 3.0], [-1.0, 0.0, 0.1], [-1.0, 0.1, 0.5], [1.0, 0.0, 0.0], [-1.0, 1.0, 0.5]])
    h = site.raycast(o, d)
    # over the top (z = 12 at x = 1); under the base (z = 0.4 < 1); hits; points away; passes beside
    assert h.surface.tolist() == [-1, -1, 0, -1, -1]
    assert np.isinf(h.t[[0, 1, 3, 4]]).all()


def test_rectangle_front_and_back_hit_and_outline():
    r = rectangle("wall", (0.0, 10.0, 0.0), (10.0, 0.0, 0.0), (0.0, 0.0, 6.0))
    np.testing.assert_allclose(r.normal, [0.0, -1.0, 0.0], atol=1e-12)   # edge_u x edge_v
    site = Site((r,))
    o = np.array([[3.0, 0.0, 2.0], [3.0, 20.0, 2.0], [12.0, 0.0, 2.0], [3.0, 0.0, 7.0]])
    d = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    h = site.raycast(o, d)
    assert h.surface.tolist() == [0, 0, -1, -1]          # front, back (occludes too), outside x, above
    np.testing.assert_allclose(h.uv_m[0], [3.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(h.t[:2], [10.0, 10.0])


def test_nearest_surface_wins_and_culling_agrees_with_per_ray_origins():
    site = Site((Cylinder("far", (20.0, 4.0), 2.0, 10.0), Cylinder("near", (10.0, 0.0), 1.0, 10.0),
                 facing("face", (5.0, 0.0, 5.0), (-1.0, 0.0, 0.0), 1.0, 1.0)))
    o = np.array([0.0, 0.0, 3.0])
    rng = np.random.default_rng(0)
    d = np.column_stack([np.ones(2000), rng.uniform(-0.4, 0.4, 2000), rng.uniform(-0.3, 0.6, 2000)])
    shared = site.raycast(o, d)
    each = site.raycast(np.tile(o, (len(d), 1)), d)      # no culling path
    np.testing.assert_array_equal(shared.surface, each.surface)
    np.testing.assert_allclose(shared.t[shared.hit], each.t[each.hit])
    assert {0, 1, 2} <= set(shared.surface.tolist())
    straight = site.raycast(o, np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 2.0 / 5.0]]))
    assert straight.surface.tolist() == [1, 2]           # the face at x=5 (z 4.5..5.5) hides the pier


@settings(max_examples=60, deadline=None)
@given(th=st.floats(0.0, 2 * math.pi), z=st.floats(0.1, 7.9), dist=st.floats(0.5, 30.0),
       elev=st.floats(-0.7, 0.7), side=st.floats(-0.9, 0.9))
def test_cylinder_hits_lie_on_the_surface(th, z, dist, elev, side):
    cyl = Cylinder("p", (3.0, -2.0), 1.5, 8.0)
    site = Site((cyl,))
    target = cyl.point_at(np.array([1.5 * th * (1 + 0 * side), z]))
    n = cyl.normal_at(np.array([1.5 * th, z]))
    tangent = np.array([-n[1], n[0], 0.0])
    view = n * math.cos(side) + tangent * math.sin(side)
    origin = target + dist * (view + np.array([0.0, 0.0, elev]))
    h = site.raycast(origin, (target - origin)[None])
    assert h.surface[0] == 0
    p = h.point_enu_m[0]
    assert math.hypot(p[0] - 3.0, p[1] + 2.0) == pytest.approx(1.5, abs=1e-9)
    np.testing.assert_allclose(cyl.point_at(h.uv_m[0]), p, atol=1e-9)
    np.testing.assert_allclose(p, target, atol=1e-6)     # the target faces the ray: nothing in front


def test_polygon_checks_and_concave_outline():
    with pytest.raises(SiteError):
        Polygon("line", ((0, 0, 0), (1, 0, 0), (2, 0, 0)))
    with pytest.raises(SiteError):
        Polygon("warped", ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 1)))
    # an L shape in the z = 0 plane, normal up
    ell = Polygon("L", ((0, 0, 0), (2, 0, 0), (2, 1, 0), (1, 1, 0), (1, 2, 0), (0, 2, 0)))
    np.testing.assert_allclose(ell.normal, [0, 0, 1], atol=1e-12)
    site = Site((ell,))
    o = np.array([[0.5, 0.5, 5.0], [1.5, 1.5, 5.0], [0.5, 1.5, 5.0]])
    h = site.raycast(o, np.array([[0.0, 0.0, -1.0]] * 3))
    assert h.surface.tolist() == [0, -1, 0]


def test_camera_rotation_axes_and_quaternions():
    r = camera_rotation_enu(0.0, 0.0)
    np.testing.assert_allclose(r[:, 2], [1, 0, 0], atol=1e-12)     # optical axis east
    np.testing.assert_allclose(r[:, 1], [0, 0, -1], atol=1e-12)    # image down = ENU down
    np.testing.assert_allclose(r[:, 0], [0, -1, 0], atol=1e-12)    # image right = south
    r = camera_rotation_enu(math.pi / 2, -math.pi / 2)
    np.testing.assert_allclose(r[:, 2], [0, 0, -1], atol=1e-12)    # looking straight down
    rng = np.random.default_rng(1)
    for _ in range(20):
        r = camera_rotation_enu(*rng.uniform(-3, 3, 2), rng.uniform(-1, 1))
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(quat_xyzw_to_matrix(matrix_to_quat_xyzw(r)), r, atol=1e-12)


def test_pixel_rays_and_project_are_inverse():
    r = camera_rotation_enu(0.7, -0.2)
    intr = (500.0, 510.0, 320.0, 240.0)
    cols, rows = np.array([0.5, 320.0, 639.5]), np.array([0.5, 240.0, 479.5])
    d = pixel_rays(r, intr, cols, rows)
    pos = np.array([1.0, 2.0, 3.0])
    px, depth = project(pos + 4.0 * d, pos, r, intr)
    np.testing.assert_allclose(px, np.column_stack([cols, rows]), atol=1e-9)
    np.testing.assert_allclose(depth, 4.0)
    np.testing.assert_allclose(d[1], r[:, 2])                      # principal point = optical axis


def test_site_from_the_ch6_mission():
    from skynet.mission import load_mission

    m = load_mission(ROOT / "deploy" / "missions" / "bridge-ch6.toml")
    site = Site.from_mission(m)
    cyl = [s for s in site.surfaces if isinstance(s, Cylinder)]
    polys = [s for s in site.surfaces if isinstance(s, Polygon)]
    assert len(cyl) == len(m.obstacles)
    assert len(polys) == len(m.inspection.surface)
    for sf in m.inspection.surface:
        p = site.surfaces[site.index(sf.name)]
        np.testing.assert_allclose(p.normal, sf.normal, atol=1e-9)
    # a ray from west of pier 5's face, flying east, meets the face
    h = site.raycast(np.array([46.0, 70.5, 10.0]), np.array([[1.0, 0.0, 0.0]]))
    assert site.surfaces[h.surface[0]].name == "pier 5 west face"
    assert h.t[0] == pytest.approx(2.0)
