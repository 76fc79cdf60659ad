"""Benchmark: defect detection time per photo (and SITL render time) at the
demo resolution and at the GoPro's 12 MP.

Photos are rendered head-on at the mission's stand-off (eq. 4.2) along the
inspection surfaces of bridge-ch6, encoded as JPEG (quality 90), then
detected with rcu.detect. The baseline beside it is a plain full-size
Pillow decode of the same JPEG: the floor any detector pays. The machine
may be shared: numbers are noisy; compare ratios.

    .venv/bin/python bench/photo_detect.py [--frames N] [--big-frames M] [--json]
"""

from __future__ import annotations

import argparse
import io
import json
import math
import pathlib
import statistics
import sys
import time

import numpy as np
from PIL import Image

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default=str(ROOT / "deploy" / "missions" / "bridge-ch6.toml"))
    ap.add_argument("--frames", type=int, default=8, help="photos at the demo resolution (default %(default)s)")
    ap.add_argument("--big-frames", type=int, default=2, help="photos at 4000x3000 (default %(default)s)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from rcu import detect as D
    from rcu.planning.assessment import camera_geometry
    from skynet.mission import load_mission
    from skynet.site import Site, inspection_surfaces
    from skynet.pinhole import camera_rotation_enu, matrix_to_quat_xyzw
    from sitl.camera import DEMO_RESOLUTION, CameraModel, SiteCamera
    from sitl.world import World

    mission = load_mission(args.mission)
    geo = camera_geometry(mission.camera)
    world = World.from_mission(mission, seed=1)
    site = Site.from_mission(mission)
    poses = []
    for sf in inspection_surfaces(mission.inspection):
        poly, n = np.array(sf.polygon), np.array(sf.normal)
        c = poly.mean(axis=0)
        for z in np.arange(poly[:, 2].min() + 0.6, poly[:, 2].max() - 0.3, geo.g_m[1]):
            poses.append((np.array([c[0], c[1], z]) + geo.d_f_m * n,
                          camera_rotation_enu(math.atan2(-n[1], -n[0]), 0.0)))
    rows = []
    for (w, h), frames in ((DEMO_RESOLUTION, args.frames), (tuple(mission.camera.resolution_px), args.big_frames)):
        if frames <= 0:
            continue
        model = CameraModel.from_mission(mission).scaled(w, h)
        cam = SiteCamera(world, "/unused", model)
        t_render, t_decode, t_detect, sizes, n_def = [], [], [], [], 0
        for i in range(frames):
            pos, rot = poses[i % len(poses)]
            t0 = time.perf_counter()
            img = cam.render(pos, rot, np.random.default_rng(i))
            t_render.append(time.perf_counter() - t0)
            buf = io.BytesIO()
            Image.fromarray(img).save(buf, "JPEG", quality=90)
            data = buf.getvalue()
            sizes.append(len(data))
            t0 = time.perf_counter()
            np.asarray(Image.open(io.BytesIO(data)).convert("L"))
            t_decode.append(time.perf_counter() - t0)
            pose = D.CameraPose(tuple(pos), matrix_to_quat_xyzw(rot), model.intrinsics, w, h)
            t0 = time.perf_counter()
            n_def += len(D.detect(data, pose, site))
            t_detect.append(time.perf_counter() - t0)
        rows.append({"resolution": f"{w}x{h}", "frames": frames, "jpeg_kb": statistics.mean(sizes) / 1024,
                     "render_s": statistics.median(t_render), "decode_s": statistics.median(t_decode),
                     "detect_s": statistics.median(t_detect), "detect_max_s": max(t_detect),
                     "defects_per_photo": n_def / frames})
    if args.json:
        print(json.dumps(rows))
        return 0
    print("photo detection (rcu.detect), median per photo; baseline = full Pillow decode of the same JPEG")
    print("shared machine: noisy, compare the ratio column")
    hdr = f"{'resolution':>11} {'n':>3} {'JPEG kB':>8} {'render s':>9} {'decode s':>9} {'detect s':>9} " \
          f"{'max s':>7} {'detect/decode':>13} {'defects':>8}"
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        print(f"{r['resolution']:>11} {r['frames']:>3} {r['jpeg_kb']:>8.0f} {r['render_s']:>9.3f} "
              f"{r['decode_s']:>9.3f} {r['detect_s']:>9.3f} {r['detect_max_s']:>7.3f} "
              f"{r['detect_s'] / r['decode_s']:>13.1f} {r['defects_per_photo']:>8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
