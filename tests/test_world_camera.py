"""sitl.world (synthetic site, defects, ground truth) and sitl.camera (rendering, JPEG + EXIF + sidecar)."""

from __future__ import annotations

import argparse
import json
import math
import pathlib

import numpy as np
import pytest
from PIL import Image

from rcu.detect import load_truth
from skynet import frames
from skynet.site import Cylinder, Site, facing
from skynet.pinhole import camera_rotation_enu, project, quat_xyzw_to_matrix
from sitl import camera as C
from sitl.cli import add_camera_arguments
from sitl.world import DefectKind, DefectSpec, World, load_ground_truth

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"


def wall_site() -> Site:
    return Site((facing("wall", (5.0, 10.0, 3.0), (0.0, -1.0, 0.0), 8.0, 5.0),
                 Cylinder("pier", (-5.0, 0.0), 1.0, 8.0)))


def test_generation_is_seeded_and_defects_sit_on_their_surfaces():
    site = wall_site()
    spec = DefectSpec(cracks_per_m2=0.2, spalls_per_m2=0.15)
    a, b, c = World.generate(site, 4, spec), World.generate(site, 4, spec), World.generate(site, 5, spec)
    assert a.ground_truth() == b.ground_truth()
    assert a.ground_truth() != c.ground_truth()
    truth = a.ground_truth()
    kinds = {d.kind for d in truth}
    assert kinds == {DefectKind.CRACK, DefectKind.SPALL}
    for d in truth:
        np.testing.assert_allclose(site.point_at(d.surface, np.array(d.uv_m)), d.pos_enu_m, atol=1e-9)
        if d.kind is DefectKind.CRACK:
            assert 0.15 <= d.size_m <= 1.0 and 0.003 <= d.width_m <= 0.012
            length = np.sum(np.linalg.norm(np.diff(np.asarray(d.shape), axis=0), axis=1))
            assert length == pytest.approx(d.size_m)
        else:
            assert 0.08 <= d.size_m <= 0.30
            assert np.mean(d.shape[0]) == pytest.approx(d.size_m / 2)
    pos = np.array([d.pos_enu_m for d in truth])
    size = np.array([d.size_m for d in truth])
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(len(truth)) * 1e9
    assert np.all(dist > spec.separation_m + 0.5 * (size[:, None] + size[None]) - 1e-9)


def test_ground_truth_json_round_trip(tmp_path):
    w = World.generate(wall_site(), 1)
    path = tmp_path / "ground_truth.json"
    w.save_ground_truth(path)
    assert load_ground_truth(path) == w.ground_truth()
    rcu_view = load_truth(path)                       # what the RCU's scorer reads
    assert [(t.kind, t.pos_enu_m, t.size_m) for t in rcu_view] == \
        [(d.kind.value, d.pos_enu_m, d.size_m) for d in w.ground_truth()]
    assert json.loads(path.read_text())["version"] == 1


def test_world_from_the_ch6_mission_puts_defects_on_inspection_surfaces():
    from skynet.mission import load_mission

    m = load_mission(MISSION)
    w = World.from_mission(m, seed=1)
    names = {s.name for s in m.inspection.surface}
    assert {d.surface_name for d in w.ground_truth()} == names
    for name in names:
        assert sum(d.surface_name == name for d in w.ground_truth()) >= 2
    s_f = m.camera.smallest_feature_m
    assert all(d.width_m >= s_f for d in w.ground_truth() if d.kind is DefectKind.CRACK)


def test_render_shows_the_defects_where_they_are():
    """Head-on view of the wall: each defect's pixel is darker than the
    concrete around it; the sky is above the wall, the ground below."""
    site = wall_site()
    w = World.generate(site, 2, DefectSpec(cracks_per_m2=0.0, spalls_per_m2=0.1, min_per_surface=0))
    spalls = [d for d in w.ground_truth() if d.surface_name == "wall"]
    assert spalls
    model = C.CameraModel(320, 240)
    cam = C.SiteCamera(w, "/unused", model)
    d = spalls[0]
    pos = np.array(d.pos_enu_m) - np.array([0.0, 2.0, 0.0])
    rot = camera_rotation_enu(math.pi / 2, 0.0)
    img = cam.render(pos, rot).astype(float).mean(axis=2)
    (u, v), = project(np.array([d.pos_enu_m]), pos, rot, model.intrinsics)[0]
    centre = img[int(v) - 2:int(v) + 3, int(u) - 2:int(u) + 3].mean()
    ring = np.concatenate([img[int(v) - 2:int(v) + 3, int(u) + 40:int(u) + 45].ravel(),
                           img[int(v) - 2:int(v) + 3, int(u) - 45:int(u) - 40].ravel()])
    assert centre < 0.75 * ring.mean()
    # from far below the wall's middle, pitched up: sky at the top row, ground at the bottom row
    far = cam.render(np.array([5.0, -30.0, 3.0]), camera_rotation_enu(math.pi / 2, 0.0))
    top, bottom = far[0].astype(float).mean(axis=0), far[-1].astype(float).mean(axis=0)
    assert top[2] > top[0] and top.mean() > 150          # bright and blue
    assert bottom[1] > bottom[2] and bottom.mean() < 120  # dark and green


def test_capture_writes_geotagged_jpeg_and_sidecar(tmp_path):
    w = World.generate(wall_site(), 3)
    home = np.array([2.0, 3.0, 0.0])
    cam = C.SiteCamera(w, tmp_path, C.CameraModel(160, 120), home_enu_m=home)
    cam.set_gimbal_pitch(math.radians(-20))
    cap = cam.capture(7, 1_700_000_000_123_000_000, np.array([1.0, 2.0, 5.0]), np.array([0.05, -0.1, math.pi / 2]),
                      -33.875, 151.1915, 30.5)
    assert cap.path == tmp_path.resolve() / "IMG_0007.jpg" and cap.file_url.startswith("file:///")
    assert cap.file_path == str(cap.path)
    # camera placed at home + vehicle position (+ a few cm of mount offset), facing north, 20 deg down
    assert np.linalg.norm(np.array(cap.cam_pos_enu_m) - (home + [1.0, 2.0, 5.0])) < 0.2
    r = quat_xyzw_to_matrix(cap.cam_quat_xyzw)
    np.testing.assert_allclose(r[:, 2], [0.0, math.cos(math.radians(20)), -math.sin(math.radians(20))], atol=1e-9)
    # the NED quaternion is the same rotation expressed in NED
    r_ned = quat_xyzw_to_matrix(cap.quat_xyzw)
    np.testing.assert_allclose(r_ned[:, 2], frames.enu_to_ned(r[:, 2]), atol=1e-9)
    with Image.open(cap.path) as im:
        assert im.size == (160, 120) and im.format == "JPEG"
        exif = im.getexif()
        gps = exif.get_ifd(0x8825)
    lat = sum(float(x) / 60 ** i for i, x in enumerate(gps[2])) * (-1 if gps[1] == "S" else 1)
    lon = sum(float(x) / 60 ** i for i, x in enumerate(gps[4])) * (-1 if gps[3] == "W" else 1)
    assert lat == pytest.approx(-33.875, abs=1e-6) and lon == pytest.approx(151.1915, abs=1e-6)
    assert float(gps[6]) == pytest.approx(30.5)
    meta = C.read_capture_meta(cap.path)
    assert meta == json.loads(cap.path.with_suffix(".json").read_text())
    for k, v in cap.photo_fields().items():
        assert tuple(meta[k]) == tuple(v) if isinstance(v, tuple) else meta[k] == v
    cap.path.with_suffix(".json").unlink()                 # EXIF fallback carries the same pose
    assert C.read_capture_meta(cap.path)["cam_quat_xyzw"] == meta["cam_quat_xyzw"]


def test_camera_from_sitl_arguments_places_the_vehicle_home_in_the_site(tmp_path):
    from skynet.mission import load_mission

    m = load_mission(MISSION)
    origin = frames.Origin.from_seq(m.site.origin)
    home_enu = np.array([44.0, 40.0, 0.0])
    lat, lon, alt = frames.enu_to_geodetic(home_enu, origin)
    parser = argparse.ArgumentParser()
    add_camera_arguments(parser)
    assert C.camera_from_args(parser.parse_args([]), frames.Origin(lat, lon, alt), 0) is None
    args = parser.parse_args(["--camera-mission", str(MISSION), "--camera-dir", str(tmp_path), "--world-seed", "1"])
    cam = C.camera_from_args(args, frames.Origin(lat, lon, alt), 0)
    np.testing.assert_allclose(cam.home_enu_m, home_enu, atol=1e-3)
    assert (cam.model.width_px, cam.model.height_px) == C.DEMO_RESOLUTION
    assert cam.model.focal_length_mm == m.camera.focal_length_mm
    assert cam.world.ground_truth() == World.from_mission(m, seed=1).ground_truth()
    # the vehicle 1.9 m west of pier 5's face, yaw east: the face fills the middle of the image
    rel = np.array([46.1, 70.0, 10.0]) - home_enu
    cap = cam.capture(0, 0, rel, np.zeros(3), lat, lon, alt + 10)
    img = np.asarray(Image.open(cap.path).convert("L"), float)
    assert cap.path.parent == tmp_path.resolve()
    assert 100 < img[200:280, 280:360].mean() < 200       # concrete, not sky (~220) or ground (~60)


def test_sitl_answers_image_capture_with_a_rendered_photo(tmp_path, spawn, free_port):
    """A real `skynet sitl` with the camera: MAV_CMD_IMAGE_START_CAPTURE ->
    CAMERA_IMAGE_CAPTURED naming the JPEG, whose sidecar pose matches q."""
    from pymavlink import mavutil

    skynet = pathlib.Path(__import__("sys").executable).with_name("skynet")
    proc = spawn(str(skynet), "sitl", "-I", "9", "--port", str(free_port), "--camera-mission", str(MISSION),
                 "--camera-dir", str(tmp_path), "--home=-33.8756,151.1916,25,0")
    proc.wait_line("sitl 9 ready", timeout=60)
    m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{free_port}", source_system=255)
    try:
        assert m.wait_heartbeat(timeout=30) is not None
        m.mav.command_long_send(m.target_system, 0, mavutil.mavlink.MAV_CMD_IMAGE_START_CAPTURE,
                                0, 0, 0, 1, 0, 0, 0, 0)
        cap = m.recv_match(type="CAMERA_IMAGE_CAPTURED", blocking=True, timeout=60)
    finally:
        m.close()
    assert cap is not None and cap.capture_result == 1 and cap.image_index == 0
    path = pathlib.Path(cap.file_url)
    assert path.parent == tmp_path.resolve() and path.exists()
    meta = C.read_capture_meta(path)
    w, x, y, z = cap.q
    np.testing.assert_allclose([x, y, z, w], meta["quat_xyzw_ned"], atol=1e-6)
    # heading north at boot: the optical axis points north (ENU +y), level
    r = quat_xyzw_to_matrix(meta["cam_quat_xyzw"])
    np.testing.assert_allclose(r[:, 2], [0.0, 1.0, 0.0], atol=0.05)
    with Image.open(path) as im:
        assert im.size == C.DEMO_RESOLUTION
