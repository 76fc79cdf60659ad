"""Offline end to end: the ch6 plan's camera triggers, rendered by the SITL
camera at the planned poses, give the RCU's detector what the loopback
needs (recall >= 0.8, precision >= 0.8 on the synthetic defects) and
cover the inspection surfaces.

Each trigger is rendered the way `skynet sitl` renders a capture: the SITL
camera (sitl/camera.py) at the demo resolution, gimbal level, yaw = the
trigger's (the agent flies it), mount offset and JPEG included; the UAV is
taken to be exactly at its planned position (perfect tracking), plus one
run with the UAVs lagging behind the plan along the track, as the loopback
flies them.
"""

from __future__ import annotations

import io
import math
import pathlib
import time

import numpy as np
import pytest
from PIL import Image

from rcu import detect as D
from rcu.planning import plan_mission
from skynet.mission import load_mission
from skynet.site import Site
from skynet.pinhole import project
from sitl.camera import DEMO_RESOLUTION, CameraModel, SiteCamera
from sitl.world import World

MISSION = pathlib.Path(__file__).resolve().parents[1] / "deploy" / "missions" / "bridge-ch6.toml"


@pytest.fixture(scope="module")
def setup():
    m = load_mission(MISSION)
    plan = plan_mission(m)
    world = World.from_mission(m, seed=1)
    model = CameraModel.from_mission(m).scaled(*DEMO_RESOLUTION)
    return m, plan, world, model


def shoot(plan, world, model, lag_m: float = 0.0):
    """(photo id, JPEG bytes, pose) for every planned trigger; ``lag_m`` moves
    each UAV back along its planned velocity."""
    cam = SiteCamera(world, "/unused", model)          # home = site origin: poses are site ENU
    shots = []
    for u in plan.uavs:
        for k, tr in enumerate(u.triggers):
            pos = np.asarray(tr.pos_enu_m, float)
            if lag_m:
                i = int(np.argmin(np.abs(u.samples[:, 0] - tr.t_s)))
                v = u.samples[i, 4:7]
                pos = pos - lag_m * v / max(float(np.linalg.norm(v)), 1e-9)
            cam_pos, rot = cam.pose(pos, (0.0, 0.0, tr.yaw_rad))
            img = cam.render(cam_pos, rot, np.random.default_rng([u.uav_id, k]))
            buf = io.BytesIO()
            Image.fromarray(img, "RGB").save(buf, "JPEG", quality=cam.jpeg_quality)
            from skynet.pinhole import matrix_to_quat_xyzw
            pose = D.CameraPose(tuple(map(float, cam_pos)), matrix_to_quat_xyzw(rot), model.intrinsics,
                                model.width_px, model.height_px)
            shots.append((f"uav{u.uav_id}/{k}", buf.getvalue(), pose))
    return shots


def coverage(m, site: Site, poses, step_m: float = 0.05, margin_px: float = 8.0, min_cos: float = 0.5) -> dict:
    """Fraction of each inspection surface (a ``step_m`` grid) inside at least
    one photo (``margin_px`` from its border), unoccluded and seen within
    acos(min_cos) of head-on: the same test as rcu.detect.visible."""
    out = {}
    for s in m.inspection.surface:
        si = site.index(s.name)
        poly = site.surfaces[si]
        uv = poly.uv_polygon_m
        lo, hi = uv.min(0), uv.max(0)
        g = np.array([(a, b) for a in np.arange(lo[0] + step_m / 2, hi[0], step_m)
                      for b in np.arange(lo[1] + step_m / 2, hi[1], step_m)])
        g = g[poly.contains_uv(g)]
        pts = poly.point_at(g)
        seen = np.zeros(len(pts), bool)
        for pose in poses:
            px, depth = project(pts, pose.cam_pos_enu_m, pose.rotation, pose.intrinsics)
            inside = ((depth > 0) & (px[:, 0] >= margin_px) & (px[:, 0] <= pose.width - margin_px)
                      & (px[:, 1] >= margin_px) & (px[:, 1] <= pose.height - margin_px))
            idx = np.flatnonzero(inside & ~seen)
            if idx.size == 0:
                continue
            dirs = pts[idx] - np.asarray(pose.cam_pos_enu_m)
            hits = site.raycast(np.asarray(pose.cam_pos_enu_m), dirs)
            ok = (hits.surface == si) & (np.abs(np.sum(hits.normal * dirs, 1)) / np.linalg.norm(dirs, axis=1)
                                         >= min_cos)
            seen[idx[ok]] = True
        out[s.name] = float(seen.mean())
    return out


def evaluate(m, plan, world, model, lag_m: float = 0.0):
    shots = shoot(plan, world, model, lag_m)
    site = Site.from_mission(m)                                   # the RCU's own geometry
    found = [f for pid, data, pose in shots for f in D.detect(data, pose, site, photo_id=pid)]
    merged = D.merge(found)
    return shots, D.score(merged, world.ground_truth()), coverage(m, site, [p for _, _, p in shots])


def test_planned_photos_find_the_defects_and_cover_the_surfaces(setup):
    m, plan, world, model = setup
    t0 = time.perf_counter()
    shots, s, cov = evaluate(m, plan, world, model)
    elapsed = time.perf_counter() - t0
    per_uav = {u.uav_id: len(u.triggers) for u in plan.uavs}
    print(f"\nphotos per UAV {per_uav}, truth {s.n_truth}, found {s.n_found}, recall {s.recall:.2f}, "
          f"precision {s.precision:.2f}, coverage {cov}, render+detect {elapsed:.1f} s")
    assert s.n_truth >= 10                                         # enough defects for the ratios to mean something
    assert s.recall >= 0.8 and s.precision >= 0.8, s
    assert all(c >= 0.9 for c in cov.values()), cov
    # every surface is photographed, and more than one UAV takes photos
    assert {t.surface for u in plan.uavs for t in u.triggers} == {x.name for x in m.inspection.surface}
    assert sum(1 for n in per_uav.values() if n) >= 2
    planned = {e["name"]: e["coverage"] for e in plan.assessment["surfaces"]}
    assert all(c >= 0.9 for c in planned.values()), planned


def test_tracking_lag_along_the_path_still_finds_most_defects(setup):
    """The loopback's UAVs trail their reference by about a metre; the photos
    still overlap enough to find the defects."""
    m, plan, world, model = setup
    _, s, cov = evaluate(m, plan, world, model, lag_m=1.5)
    print(f"\nlag 1.5 m: recall {s.recall:.2f}, precision {s.precision:.2f}, coverage {cov}")
    assert s.recall >= 0.8 and s.precision >= 0.8, s


def test_triggers_are_achievable_by_the_vehicle(setup):
    """Level gimbal (the SITL default), camera facing each surface, and time to
    yaw between consecutive triggers of different yaw (agent: yaw = next trigger's)."""
    from rcu.planning.assessment import YAW_LEAD_S, YAW_RATE_RADPS

    m, plan, _, _ = setup
    normals = {s.name: np.asarray(s.normal, float) / np.linalg.norm(s.normal) for s in m.inspection.surface}
    for u in plan.uavs:
        for a, b in zip(u.triggers, u.triggers[1:]):
            dyaw = abs((a.yaw_rad - b.yaw_rad + math.pi) % (2 * math.pi) - math.pi)
            assert b.t_s - a.t_s >= YAW_LEAD_S + dyaw / YAW_RATE_RADPS - 1e-9 or dyaw < 1e-6
        for t in u.triggers:
            n = normals[t.surface]
            assert t.pitch_rad == 0.0
            assert math.cos(t.yaw_rad) * -n[0] + math.sin(t.yaw_rad) * -n[1] == pytest.approx(1.0)
