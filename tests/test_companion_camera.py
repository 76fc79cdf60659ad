"""The companion camera (agent/camera_companion.py, camera_geotag.py, camera_sources.py): the agent takes
the plan's photos itself and geotags them from its own telemetry.

Geotagging is checked against the SITL camera's own pose (the same gimbal, the same frames) and by the
physics of a hard mount; the directory watcher on real files written while it waits; the simulated
source against the SITL camera's render (one renderer); a missing V4L2 library as a real ``skynet
agent`` refusing its config; and one loopback flight against hand-started ``skynet sitl`` vehicles
whose own camera is off.
"""

from __future__ import annotations

import asyncio
import io
import json
import math
import os
import pathlib
import subprocess
import sys
import threading
import time
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image
from pymavlink import mavutil

from agent import camera_sources
from agent.autopilot.base import VehicleState
from agent.camera_companion import CompanionCamera, library_problem, photo_from_frame
from agent.camera_geotag import MAX_EXTRAPOLATION_S, Mount, geotag
from agent.camera_simulated import SimulatedSource
from agent.camera_sources import DirectorySource, Frame, FrameRequest, FrameTimeout, jpeg_size
from agent.config import CameraBackend, CameraConfig, CameraSource
from loopback.configs import RunConfigs, camera_choice, takeoff_positions
from skynet import frames
from skynet.ports import free_run
from skynet.ardupilot import MavResult
from skynet.camera_model import CameraModel
from skynet.config import ConfigError, build
from skynet.mission import load_mission
from skynet.pinhole import quat_xyzw_to_matrix
from skynet.render import Renderer
from skynet.site import Site
from skynet.world import World
from sitl.camera import AttitudeFrame, SiteCamera

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"
ORIGIN = frames.Origin(-33.87601, 151.191182, 3.0)
#: The loopback gives up (and shuts its children down) after this, inside the test's own time limit (s)
LOOPBACK_TIMEOUT_S = 900


def jpeg_bytes(w: int = 64, h: int = 48, shade: int = 128) -> bytes:
    buf = io.BytesIO()
    Image.new("RGB", (w, h), (shade, shade, shade)).save(buf, "JPEG")
    return buf.getvalue()


def state(pos_enu_m=(10.0, 20.0, 5.0), vel_ned_mps=(0.0, 0.0, 0.0), att=(0.0, 0.0, 0.0), age_s=0.0):
    lat, lon, alt = frames.enu_to_geodetic(np.asarray(pos_enu_m, float), ORIGIN).reshape(3)
    return VehicleState(t_mono_ns=time.monotonic_ns() - int(age_s * 1e9), lat_deg=float(lat), lon_deg=float(lon),
                        alt_amsl_m=float(alt), alt_rel_m=float(pos_enu_m[2]), vel_ned_mps=vel_ned_mps,
                        att_rpy_rad=att, mode="GUIDED", custom_mode=4, armed=True, battery_pct=90.0,
                        battery_v=16.0, position_ok=True, home=None)


def request(index: int = 1, t_utc_ns: int | None = None) -> FrameRequest:
    st = state()
    pose = geotag(st.lat_deg, st.lon_deg, st.alt_amsl_m, st.vel_ned_mps, st.att_rpy_rad, ORIGIN, Mount())
    return FrameRequest(index, time.time_ns() if t_utc_ns is None else t_utc_ns, time.monotonic_ns(), pose)


# ------------------------------------------------------------------------------------------- geotagging
@pytest.mark.parametrize("heading_deg,pitch_deg", [(0.0, 0.0), (90.0, -30.0), (215.0, -90.0), (-40.0, -12.5)])
def test_a_gimbal_geotag_is_the_pose_the_sitl_camera_renders_from(heading_deg, pitch_deg):
    """The companion's stabilised mount and the SITL camera (a Solo gimbal) place and turn the camera
    the same way for the same vehicle pose: one world seen from one pose."""
    pos = np.array([12.0, -7.0, 6.5])
    att = (math.radians(4.0), math.radians(-6.0), math.radians(heading_deg))    # roll, pitch, heading (NED)
    st = state(pos, att=att)
    mount = Mount(pitch_rad=math.radians(pitch_deg))
    pose = geotag(st.lat_deg, st.lon_deg, st.alt_amsl_m, st.vel_ned_mps, att, ORIGIN, mount)
    world = World(Site.from_mission(load_mission(MISSION)), (), 1)
    sitl_cam = SiteCamera(world, "/unused", attitude_frame=AttitudeFrame.NED, gimbal_pitch_rad=math.radians(pitch_deg))
    cam_pos, rot = sitl_cam.pose(pos, att)
    # 1 mm: the WGS84 round trip of pymap3d is exact to far below this
    assert np.allclose(pose.cam_pos_enu_m, cam_pos, atol=1e-3)
    assert np.allclose(pose.rot_cam_to_enu, rot, atol=1e-9)
    assert np.allclose(pose.pos_enu_m, pos, atol=1e-3)


def test_a_hard_mounted_camera_tilts_with_the_vehicle_and_a_gimbal_does_not():
    """Nose down 10 deg (NED pitch -10 deg), heading east: the board camera looks 10 deg below the
    horizon, the gimbal's stays level; at level attitude both look the same way."""
    level, nose_down = (0.0, 0.0, math.pi / 2), (0.0, math.radians(-10.0), math.pi / 2)
    st = state()
    fix = (st.lat_deg, st.lon_deg, st.alt_amsl_m, (0.0, 0.0, 0.0))
    gimbal, hard = Mount(stabilised=True), Mount(stabilised=False)
    assert np.allclose(geotag(*fix, level, ORIGIN, gimbal).rot_cam_to_enu,
                       geotag(*fix, level, ORIGIN, hard).rot_cam_to_enu, atol=1e-12)
    axis_hard = geotag(*fix, nose_down, ORIGIN, hard).rot_cam_to_enu[:, 2]
    axis_gimbal = geotag(*fix, nose_down, ORIGIN, gimbal).rot_cam_to_enu[:, 2]
    assert math.degrees(math.asin(axis_hard[2])) == pytest.approx(-10.0, abs=1e-9)
    assert axis_hard[0] > 0.98                      # still facing east (the heading)
    assert np.allclose(axis_gimbal, [1.0, 0.0, 0.0], atol=1e-12)
    # rolled right 20 deg: the hard mount's image x axis (right) dips 20 deg below the horizon
    rolled = geotag(*fix, (math.radians(20.0), 0.0, math.pi / 2), ORIGIN, hard).rot_cam_to_enu
    assert math.degrees(math.asin(-rolled[2, 0])) == pytest.approx(20.0, abs=1e-9)


def test_the_position_is_carried_on_by_the_velocity_to_the_shutter_moment_and_no_further_than_the_bound():
    st = state((0.0, 0.0, 10.0))
    fix = (st.lat_deg, st.lon_deg, st.alt_amsl_m)
    north_5 = (5.0, 0.0, 0.0)                        # NED: 5 m/s north
    p = geotag(*fix, north_5, (0.0, 0.0, 0.0), ORIGIN, Mount(), age_s=0.2).pos_enu_m
    assert p == pytest.approx((0.0, 1.0, 10.0), abs=1e-3)      # 0.2 s x 5 m/s
    p = geotag(*fix, north_5, (0.0, 0.0, 0.0), ORIGIN, Mount(), age_s=3.0).pos_enu_m
    assert p[1] == pytest.approx(5.0 * MAX_EXTRAPOLATION_S, abs=1e-3)


def test_a_companion_photo_carries_the_geotag_and_the_lens_at_the_frame_size():
    req = request(7)
    lens = CameraModel()                                           # 640 x 480 GoPro
    frame = Frame(jpeg_bytes(320, 240), 320, 240, "test")
    header = {"sender": "uav1", "seq": 1, "t_ns": time.time_ns()}
    photo = photo_from_frame(req, frame, lens, uav_id=1, mission_id="m", flight="f", header=header)
    assert photo.photo_id == "m/1/f/7" and photo.photo_seq == 7
    assert np.allclose(quat_xyzw_to_matrix(photo.cam_quat_xyzw), req.pose.rot_cam_to_enu, atol=1e-9)
    assert photo.intrinsics == pytest.approx(lens.scaled(320, 240).intrinsics)
    assert photo.intrinsics[0] == pytest.approx(lens.intrinsics[0] / 2)   # half the pixels, half the focal px
    assert (photo.width, photo.height) == jpeg_size(photo.jpeg) == (320, 240)


def test_the_simulated_source_renders_what_the_sitl_camera_renders():
    """One renderer (skynet/render.py): the same world from the same pose gives the same pixels."""
    mission = load_mission(MISSION)
    world = World.from_mission(mission, seed=3)
    model = CameraModel.from_mission(mission).scaled(80, 60)
    pos, rot = np.array([30.0, 60.0, 5.0]), SiteCamera(world, "/unused", model).pose((30, 60, 5), (0, 0, 1.2))[1]
    a = SiteCamera(world, "/unused", model).render(pos, rot, np.random.default_rng([5, 2]))
    b = Renderer(world, model).render(pos, rot, np.random.default_rng([5, 2]))
    assert np.array_equal(a, b)
    assert a.std() > 1.0                               # a picture, not a blank


# ------------------------------------------------------------------------------------------- directory watcher
def _write_later(path: pathlib.Path, data: bytes, delay_s: float, halves_gap_s: float = 0.0) -> threading.Thread:
    def run():
        time.sleep(delay_s)
        with open(path, "wb") as fh:
            if halves_gap_s:
                fh.write(data[:len(data) // 2])
                fh.flush()
                time.sleep(halves_gap_s)
                fh.write(data[len(data) // 2:])
            else:
                fh.write(data)
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


async def test_the_jpeg_that_appears_after_the_trigger_is_its_frame_and_older_ones_are_not(tmp_path):
    dcim = tmp_path / "DCIM" / "100GOPRO"
    dcim.mkdir(parents=True)
    (dcim / "GOPR0001.JPG").write_bytes(jpeg_bytes(shade=10))       # on the card before the flight
    async with DirectorySource(tmp_path, timeout_s=5.0) as src:
        new = jpeg_bytes(96, 72, shade=200)
        writer = _write_later(dcim / "GOPR0002.JPG", new, 0.3)
        frame = await src.grab(request(1))
        writer.join()
    assert frame.jpeg == new and (frame.width, frame.height) == (96, 72)
    assert frame.origin.endswith("GOPR0002.JPG")


async def test_a_jpeg_still_being_written_is_taken_only_once_whole(tmp_path):
    data = jpeg_bytes(200, 150)
    async with DirectorySource(tmp_path, timeout_s=5.0, poll_s=0.05) as src:
        # half the file, then a 0.6 s pause (several polls) before the rest: a camera writing slowly
        writer = _write_later(tmp_path / "IMG_0001.jpg", data, 0.1, halves_gap_s=0.6)
        frame = await src.grab(request(1))
        writer.join()
    assert frame.jpeg == data


async def test_no_file_within_the_timeout_is_a_missed_trigger_with_a_warning_and_the_next_one_still_works(
        tmp_path, caplog):
    src = DirectorySource(tmp_path, timeout_s=0.5, poll_s=0.05)
    cam = CompanionCamera(CameraConfig(backend=CameraBackend.COMPANION, source=CameraSource.DIRECTORY,
                                       directory=tmp_path), src, CameraModel(), triggers=(), origin=ORIGIN,
                          state=lambda: state())
    got, missed = [], []

    async def on_frame(req, frame):
        got.append((req.index, frame))

    task = asyncio.create_task(cam.run(on_frame, lambda req, why: missed.append((req.index, why))))
    await asyncio.sleep(0.2)
    assert cam.trigger(1, 1) is None                  # nothing will come for this one
    t0 = time.monotonic()
    while not missed and time.monotonic() - t0 < 5.0:
        await asyncio.sleep(0.05)
    assert missed and missed[0][0] == 1 and "no new JPEG" in missed[0][1] and str(tmp_path) in missed[0][1]
    assert cam.trigger(2, 2) is None
    (tmp_path / "IMG_0002.jpg").write_bytes(jpeg_bytes())
    while not got and time.monotonic() - t0 < 10.0:
        await asyncio.sleep(0.05)
    task.cancel()
    assert [i for i, _ in got] == [2]


async def test_a_file_written_well_before_its_trigger_is_not_taken_for_it(tmp_path, caplog):
    async with DirectorySource(tmp_path, timeout_s=0.4, poll_s=0.05) as src:
        old = tmp_path / "IMG_0001.jpg"
        old.write_bytes(jpeg_bytes())
        ten_s_ago = time.time() - 10.0              # 10 s: well past STALE_SLACK_S
        os.utime(old, (ten_s_ago, ten_s_ago))
        with pytest.raises(FrameTimeout):
            await src.grab(request(1))
    assert "before the trigger" in caplog.text


async def test_a_missing_directory_is_named():
    with pytest.raises(camera_sources.CameraSourceError, match="no/such/dir"):
        async with DirectorySource("/no/such/dir", timeout_s=1.0):
            pass


# ------------------------------------------------------------------------------------------- config, extras
def test_a_directory_source_without_a_directory_is_refused_naming_the_key():
    with pytest.raises(ConfigError, match="camera.directory"):
        build(CameraConfig, {"backend": "companion", "source": "directory"}, file="x.toml", key="camera")


@pytest.mark.skipif(camera_sources.Device is not None, reason="linuxpy is installed here")
def test_v4l2_without_linuxpy_is_refused_at_start_naming_the_extra(tmp_path):
    cfg = tmp_path / "agent.toml"
    cfg.write_text('uav_id = 1\nsite = "s"\nmission = "m"\n[camera]\nbackend = "companion"\nsource = "v4l2"\n')
    assert "skynet[camera]" in library_problem(build(CameraConfig, {"backend": "companion", "source": "v4l2"}))
    proc = subprocess.run([sys.executable, "-m", "skynet", "agent", "--config", str(cfg)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "camera.source" in proc.stderr and "pip install 'skynet[camera]'" in proc.stderr


async def test_the_simulated_source_opens_renders_and_encodes(tmp_path):
    mission = load_mission(MISSION)
    model = CameraModel.from_mission(mission).scaled(64, 48)
    req = request(1)
    async with SimulatedSource(MISSION, 1, model, noise_seed=9, jpeg_quality=95) as src:
        frame = await src.grab(req)
    assert jpeg_size(frame.jpeg) == (64, 48) == (frame.width, frame.height)
    # what the worker rendered is the renderer's picture of that world from that pose
    here = Renderer(World.from_mission(mission, seed=1), model).render(
        np.asarray(req.pose.cam_pos_enu_m), req.pose.rot_cam_to_enu, np.random.default_rng([9, 1]))
    got = np.asarray(Image.open(io.BytesIO(frame.jpeg)).convert("RGB"), float)
    assert np.abs(got - here).mean() < 3.0            # JPEG q95 keeps the mean error to ~1 grey level


# ------------------------------------------------------------------------------------------- the loopback's choice
@pytest.mark.parametrize("autopilot,camera,expected", [("builtin", None, "autopilot"), ("external", None, "companion"),
                                                        ("builtin", "companion", "companion"),
                                                        ("external", "autopilot", "autopilot")])
def test_the_loopback_gives_the_agents_a_simulated_companion_camera_exactly_when_chosen(
        tmp_path, autopilot, camera, expected):
    choice = camera_choice(SimpleNamespace(autopilot=autopilot, camera=camera))
    assert choice == expected
    cfgs = RunConfigs(tmp_path, load_mission(MISSION), MISSION, [1, 2], speedup=2.0, seed=4, camera=choice)
    cfgs.config_dir.mkdir()
    agent = tomllib.loads(cfgs.write_agent(1, "tcp:127.0.0.1:5760", [], []).read_text())
    sitl = cfgs.sitl_argv(1, 5760, (-33.0, 151.0, 3.0))
    if expected == "companion":
        assert agent["camera"] == {"backend": "companion", "source": "simulated", "mission_file": str(MISSION),
                                   "world_seed": 4}
        assert "--camera-mission" not in sitl          # one camera per drone: the SITL's is off
    else:
        assert "camera" not in agent
        assert sitl[sitl.index("--camera-mission") + 1] == str(MISSION)


# ------------------------------------------------------------------------------------------- a flight
def _camera_refused(port: int) -> int:
    """MAV_CMD_IMAGE_START_CAPTURE to the vehicle on ``port``: its COMMAND_ACK result."""
    m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=250)
    try:
        hb = m.wait_heartbeat(timeout=30)
        assert hb is not None
        for _ in range(3):
            m.mav.command_long_send(m.target_system, m.target_component,
                                    mavutil.mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 0, 1, 0, 0, 0, 0)
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            if ack is not None and ack.command == mavutil.mavlink.MAV_CMD_IMAGE_START_CAPTURE:
                return ack.result
        raise AssertionError("no COMMAND_ACK for MAV_CMD_IMAGE_START_CAPTURE")
    finally:
        m.close()


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_a_loopback_flight_against_camera_less_sitls_takes_its_photos_with_the_companion_camera(
        spawn, tmp_path):
    mission = load_mission(MISSION)
    # real time: with 2x, on this 2-core machine shared at a load of 60-130, the agents starved into
    # "neighbour lost" holds and the run outlived its time limit; 1x flew (11/11 photos, recall 1.0)
    n, speedup = 3, 1.0
    origin = frames.Origin.from_seq(mission.site.origin)
    base = free_run(n)
    sitls = []
    for k, pos in enumerate(takeoff_positions(mission, n)):
        lat, lon, alt = frames.enu_to_geodetic(pos, origin)
        argv = ["-m", "skynet", "sitl", "-I", str(k), "--port", str(base + k), "--speedup", str(speedup),
                f"--home={lat:.9f},{lon:.9f},{alt:.3f},0", "--seed", str(10 + k)]
        if mission.site.geoid_separation_m is not None:
            argv += ["--geoid-separation-m", f"{mission.site.geoid_separation_m:g}"]
        sitls.append(spawn(sys.executable, *argv))        # no --camera-mission: no camera on the vehicle
    for p in sitls:
        p.wait_line("sitl", timeout=60)
    # the vehicles really have no camera: the autopilot's camera trigger is refused
    assert _camera_refused(base) == MavResult.UNSUPPORTED
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "skynet", "loopback", str(MISSION), "--autopilot", "external",
                           "--port-base", str(base), "--port-step", "1", "--speedup", str(speedup),
                           "--out", str(out), "--json", "--timeout", str(LOOPBACK_TIMEOUT_S)],
                          capture_output=True, text=True, timeout=LOOPBACK_TIMEOUT_S + 300)   # + its shutdown
    assert proc.stdout.strip(), proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    print(json.dumps(summary, indent=1))
    assert summary["completed"], proc.stderr[-3000:]
    agent_cfg = (out / "config" / "agent-uav1.toml").read_text()
    assert 'backend = "companion"' in agent_cfg and 'source = "simulated"' in agent_cfg
    assert summary["photos_captured"] > 0
    # every photo the agents took is in the RCU's store (counted from the store, not the agents)
    assert summary["photos_received"] == summary["photos_captured"]
    assert summary["defects_found"] > 0 and summary["recall"] > 0
    # every process exited cleanly; the loopback's own exit code also judges separation, which with
    # --autopilot external is measured on the agents' published states (no simulation truth) and is
    # not this test's subject (0.32 m in a run whose agents stalled 3.8 s under a load of 60+)
    assert all(code == 0 for code in summary["exit_codes"].values()), summary["exit_codes"]
    # and still no camera on the vehicle after the flight: the photos were the agents' own
    assert _camera_refused(base + 1) == MavResult.UNSUPPORTED
    assert not any((out / "photos").rglob("*.jpg"))
