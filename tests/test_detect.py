"""rcu.detect on rendered photos with known defects: the loopback's quality
contract (recall >= 0.8, precision >= 0.8 at the mission's stand-off),
localisation, merging across photos, scoring."""

from __future__ import annotations

import io
import math
import pathlib

import numpy as np
import pytest
from PIL import Image

from rcu import detect as D
from skynet import messages
from skynet.site import Site, facing, inspection_surfaces
from skynet.pinhole import camera_rotation_enu, matrix_to_quat_xyzw
from sitl.camera import CameraModel, SiteCamera
from sitl.world import DefectSpec, World

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"


def jpeg(img: np.ndarray, quality: int = 90) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, "JPEG", quality=quality)
    return buf.getvalue()


def survey(world: World, model: CameraModel, surfaces, standoff_m: float, step_m: float):
    """Photos of each inspection surface, head-on at the stand-off, on a grid
    ``step_m`` apart (the planner's primitives, eq. 4.3) around its centre:
    neighbouring photos overlap."""
    cam = SiteCamera(world, "/unused", model)
    shots = []
    for sf in surfaces:
        poly, n = np.array(sf.polygon), np.array(sf.normal)
        c = poly.mean(axis=0)
        side = np.cross([0.0, 0.0, 1.0], n)
        for du, dz in ((-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)):
            pos = c + step_m * (du * side + dz * np.array([0.0, 0.0, 1.0])) + standoff_m * n
            rot = camera_rotation_enu(math.atan2(-n[1], -n[0]), 0.0)
            img = cam.render(pos, rot, np.random.default_rng(len(shots)))
            pose = D.CameraPose(tuple(pos), matrix_to_quat_xyzw(rot), model.intrinsics,
                                model.width_px, model.height_px)
            shots.append((f"p{len(shots)}", jpeg(img), pose))
    return shots


@pytest.fixture(scope="module")
def mission():
    from skynet.mission import load_mission

    return load_mission(MISSION)


@pytest.mark.parametrize("seed", [1])
def test_recall_and_precision_on_the_demo_mission(mission, seed):
    from rcu.planning.assessment import camera_geometry

    geo = camera_geometry(mission.camera)
    world = World.from_mission(mission, seed=seed)
    model = CameraModel.from_mission(mission).scaled(640, 480)          # the demo resolution
    shots = survey(world, model, inspection_surfaces(mission.inspection), geo.d_f_m, geo.g_m[1])
    site = Site.from_mission(mission)                                   # the RCU's own geometry
    found = [f for pid, data, pose in shots for f in D.detect(data, pose, site, photo_id=pid)]
    truth = D.visible(world.ground_truth(), [p for _, _, p in shots], site)
    assert len(truth) >= 0.8 * len(world.ground_truth())               # the survey does see the surfaces
    merged = D.merge(found)
    s = D.score(merged, truth)
    assert s.recall >= 0.8 and s.precision >= 0.8, s
    # located on the surface, close to the truth
    dists = [d for _, _, d in s.matches]
    assert np.median(dists) < 0.1
    assert len(merged) < len(found)                                    # overlapping photos were merged


def test_blank_concrete_gives_no_detections():
    site = Site((facing("wall", (0.0, 5.0, 3.0), (0.0, -1.0, 0.0), 6.0, 5.0),))
    world = World.generate(site, 11, DefectSpec(cracks_per_m2=0, spalls_per_m2=0, min_per_surface=0))
    assert world.ground_truth() == ()
    model = CameraModel(640, 480, 2.92, 6.17, 4.55)
    cam = SiteCamera(world, "/unused", model)
    n_found = 0
    for i, x in enumerate((-1.5, 0.0, 1.5)):
        pos, rot = np.array([x, 3.1, 3.0]), camera_rotation_enu(math.pi / 2, 0.0)
        pose = D.CameraPose(tuple(pos), matrix_to_quat_xyzw(rot), model.intrinsics, 640, 480)
        n_found += len(D.detect(jpeg(cam.render(pos, rot, np.random.default_rng(i))), pose, site))
    assert n_found == 0


def test_a_large_jpeg_is_decoded_at_reduced_scale():
    big = np.full((3000, 4000), 128, np.uint8)
    g = D.decode_gray(jpeg(big), max_width_px=2048)
    assert g.shape == (1500, 2000) and g.dtype == np.float32
    assert g.mean() == pytest.approx(128 / 255, abs=0.01)
    with pytest.raises(D.DetectError):
        D.decode_gray(b"not a jpeg")


def png_bomb(side_px: int) -> bytes:
    """A grey PNG of side_px x side_px black pixels, built row by row (this process never
    holds the image): zlib packs the rows to a few hundred KB."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    z = zlib.compressobj(9)
    row = b"\x00" * (side_px + 1)                      # filter byte 0, then the row
    idat = b"".join(z.compress(row) for _ in range(side_px)) + z.flush()
    ihdr = struct.pack(">IIBBBBB", side_px, side_px, 8, 0, 0, 0, 0)   # 8-bit grey
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def jpeg_claiming(width_px: int, height_px: int) -> bytes:
    """A real 16x16 JPEG whose frame header (SOF0) is rewritten to claim width x height."""
    data = bytearray(jpeg(np.full((16, 16), 128, np.uint8)))
    i = data.index(b"\xff\xc0")                        # SOF0: marker, length(2), precision(1), height, width
    data[i + 5:i + 9] = height_px.to_bytes(2, "big") + width_px.to_bytes(2, "big")
    return bytes(data)


def _decode_in_child(tmp_path, data: bytes) -> dict:
    """decode_gray(data) in a fresh interpreter: its error and how much its peak RSS grew (MB)."""
    import json
    import subprocess
    import sys

    f = tmp_path / "payload.bin"
    f.write_bytes(data)
    code = f"""
import json, pathlib, resource
from rcu import detect
data = pathlib.Path({str(f)!r}).read_bytes()
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    detect.decode_gray(data)
    err = ""
except detect.DetectError as exc:
    err = str(exc)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({{"error": err, "grew_mb": (after - before) / 1024}}))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_png_decompression_bomb_is_refused_before_decoding(tmp_path):
    bomb = png_bomb(12_000)
    assert len(bomb) < 400_000            # a tiny file ...
    got = _decode_in_child(tmp_path, bomb)  # ... that decodes to 144 MB of grey, 576 MB as float32
    assert "not a JPEG" in got["error"]
    # a decode of 12000 x 12000 needs at least 144 MB (one byte a pixel): 32 MB is far below that
    assert got["grew_mb"] < 32, got


def test_a_jpeg_header_claiming_too_many_pixels_is_refused_before_decoding(tmp_path):
    # 60 MP (over our cap, under Pillow's refusal at twice it), 144 MP, the most a JPEG header can say
    for w, h in ((10_000, 6_000), (12_000, 12_000), (65_000, 65_000)):
        got = _decode_in_child(tmp_path, jpeg_claiming(w, h))
        assert "pixels" in got["error"] and "not decoded" in got["error"], got
        assert got["grew_mb"] < 32, got    # 1/8 of 12000 x 12000 alone is 2.25 MB; nothing was decoded
        assert str(D.MAX_PHOTO_PIXELS) in got["error"], got
    # the cap itself: a 12 MP camera's photo is far inside it; Pillow's own guard is set to it
    assert 4000 * 3000 < D.MAX_PHOTO_PIXELS and Image.MAX_IMAGE_PIXELS == D.MAX_PHOTO_PIXELS


def test_only_jpeg_is_decoded():
    small = np.full((32, 48), 100, np.uint8)
    for fmt in ("PNG", "BMP", "TIFF", "GIF"):
        buf = io.BytesIO()
        Image.fromarray(small).save(buf, fmt)
        with pytest.raises(D.DetectError, match="not a JPEG"):
            D.decode_gray(buf.getvalue())
    assert D.decode_gray(jpeg(small)).shape == (32, 48)


def test_pose_and_image_size_must_agree():
    site = Site((facing("wall", (0.0, 5.0, 3.0), (0.0, -1.0, 0.0), 6.0, 5.0),))
    pose = D.CameraPose((0.0, 3.0, 3.0), matrix_to_quat_xyzw(camera_rotation_enu(math.pi / 2, 0.0)),
                        (300.0, 300.0, 320.0, 240.0), 640, 480)
    with pytest.raises(D.DetectError):
        D.detect(jpeg(np.full((100, 100), 128, np.uint8)), pose, site)


def test_camera_pose_from_a_photo_message():
    p = messages.Photo(sender="uav1", seq=1, t_ns=1, uav_id=1, photo_seq=1, photo_id="m/1/1", mission_id="m",
                       capture_t_ns=1, lat_deg=0.0, lon_deg=0.0, alt_amsl_m=0.0, pos_enu_m=(0.0, 0.0, 0.0),
                       att_rpy_rad=(0.0, 0.0, 0.0), cam_pos_enu_m=(1.0, 2.0, 3.0), cam_quat_xyzw=(0.0, 0.0, 0.0, 1.0),
                       intrinsics=(300.0, 301.0, 320.0, 240.0), width=640, height=480, jpeg=b"")
    pose = D.CameraPose.of(p)
    assert pose == D.CameraPose((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), (300.0, 301.0, 320.0, 240.0), 640, 480)
    np.testing.assert_allclose(pose.rotation, np.eye(3))


def found(pid, kind, pos, size=0.2, partial=False, view_cos=1.0):
    return D.Found(pid, messages.Defect(kind=kind, bbox_px=(0, 0, 1, 1), pos_enu_m=pos, size_m=size, score=0.9),
                   partial, view_cos)


def test_merge_joins_views_of_one_defect_and_keeps_others_apart():
    fs = [found("a", "spall", (0.0, 0.0, 5.0)), found("b", "spall", (0.03, 0.0, 5.02)),
          found("c", "crack", (0.05, 0.0, 4.98), partial=True),            # same place, partial view: outvoted
          found("b", "crack", (1.0, 0.0, 5.0), size=0.5),
          found("d", "spall", (3.0, 0.0, 5.0))]
    merged = sorted(D.merge(fs), key=lambda m: m.pos_enu_m[0])
    assert [m.kind for m in merged] == ["spall", "crack", "spall"]
    assert merged[0].photo_ids == ("a", "b", "c")
    assert merged[0].pos_enu_m[0] == pytest.approx(0.02, abs=0.02)
    assert merged[1].photo_ids == ("b",) and merged[1].size_m == 0.5
    # oblique views count less than head-on ones
    m2 = D.merge([found("a", "crack", (0, 0, 0), view_cos=0.5), found("b", "crack", (0, 0, 0), view_cos=0.5),
                  found("c", "spall", (0, 0, 0), view_cos=1.0)])
    assert [m.kind for m in m2] == ["spall"]
    assert D.merge([]) == []


def test_score_counts_matches_one_to_one():
    truth = [D.TruthDefect(0, "crack", (0.0, 0.0, 0.0), 0.4), D.TruthDefect(1, "spall", (2.0, 0.0, 0.0), 0.2),
             D.TruthDefect(2, "spall", (4.0, 0.0, 0.0), 0.2)]
    got = [found("a", "crack", (0.1, 0.0, 0.0)).defect, found("a", "crack", (0.05, 0.0, 0.0)).defect,
           found("a", "crack", (2.0, 0.0, 0.0)).defect, found("a", "spall", (9.0, 0.0, 0.0)).defect]
    s = D.score(got, truth)
    assert (s.true_positives, s.n_truth, s.n_found) == (1, 3, 4)
    assert s.recall == pytest.approx(1 / 3) and s.precision == pytest.approx(1 / 4)
    assert s.matches[0][:2] == (0, 1)                                    # nearest first
    assert D.score(got, truth, match_kind=False).true_positives == 2
    assert D.score([], []).recall == 1.0


def test_visible_needs_the_frame_a_clear_line_of_sight_and_a_facing_view():
    site = Site((facing("front", (0.0, 5.0, 3.0), (0.0, -1.0, 0.0), 2.0, 2.0),
                 facing("back", (0.0, 8.0, 3.0), (0.0, -1.0, 0.0), 10.0, 6.0)))
    truth = [D.TruthDefect(0, "spall", (0.0, 5.0, 3.0), 0.2),           # on the front panel
             D.TruthDefect(1, "spall", (0.0, 8.0, 3.0), 0.2),           # behind it
             D.TruthDefect(2, "spall", (2.5, 8.0, 3.0), 0.2),           # beside it, in view
             D.TruthDefect(3, "spall", (40.0, 8.0, 3.0), 0.2)]          # out of frame
    rot = camera_rotation_enu(math.pi / 2, 0.0)
    pose = D.CameraPose((0.0, 2.0, 3.0), matrix_to_quat_xyzw(rot), (300.0, 300.0, 320.0, 240.0), 640, 480)
    assert [t.id for t in D.visible(truth, [pose], site)] == [0, 2]
    # seen nearly edge-on from far to the side: not an inspection view
    grazing = D.CameraPose((30.0, 7.0, 3.0), matrix_to_quat_xyzw(camera_rotation_enu(math.pi, 0.0)),
                           (300.0, 300.0, 320.0, 240.0), 640, 480)
    assert D.visible([truth[2]], [grazing], site) == []
