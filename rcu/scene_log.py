"""The site and what the RCU found, in its MCAP for Foxglove's 3D and image panels.

* ``/rcu/scene`` foxglove.SceneUpdate in frame ``site`` (ENU m): once the
  plan is ready, the mission's obstacles (cylinders), inspection surfaces
  (outlines), the planned centroid path and each UAV's path, the slots (each
  UAV's first planned position) and the IWPs; after every detection with
  defects, all defects found so far (spheres of their size, labelled).
* ``/uavN/camera/annotations`` foxglove.ImageAnnotations: the defect boxes of
  each photo, stamped (and logged) at the photo's capture time, so Foxglove's
  image panel shows them over the image of ``/uavN/camera/image``.
"""

from __future__ import annotations

import time

import numpy as np

from skynet import foxglove_msgs as fx
from skynet import messages
from skynet.mcaplog import McapLog
from skynet.mcaptopics import SITE_FRAME, uav_topic
from skynet.mission import Mission
from skynet.plan import Plan

SCENE_TOPIC = "/rcu/scene"
OBSTACLE_RGBA = fx.color(0.55, 0.45, 0.35, 0.8)
SURFACE_RGBA = fx.color(0.9, 0.7, 0.1, 0.9)
CENTROID_RGBA = fx.color(1.0, 1.0, 1.0, 0.8)
PATH_RGBA = fx.color(0.2, 0.8, 0.3, 0.6)
SLOT_RGBA = fx.color(0.2, 0.8, 0.3, 0.4)
IWP_RGBA = fx.color(0.8, 0.3, 0.9, 0.8)
DEFECT_RGBA = fx.color(1.0, 0.15, 0.1, 0.9)
#: Drawn diameter (m) of an IWP marker and the smallest drawn defect (a 1 cm crack would not show).
IWP_MARKER_M = 1.0
MIN_DEFECT_DRAWN_M = 0.3
LINE_M = 0.08


def plan_entities(t_ns: int, mission: Mission | None, plan: Plan) -> list[dict]:
    """Obstacles, surfaces, paths, slots and IWPs as scene entities (frame ``site``)."""
    out = []
    if mission is not None:
        for o in mission.obstacles:
            out.append(fx.entity(t_ns, SITE_FRAME, f"obstacle/{o.name}", cylinders=[
                fx.cylinder((o.center[0], o.center[1], 0.0), o.radius, o.height, OBSTACLE_RGBA)],
                texts=[fx.text((o.center[0], o.center[1], o.height + 0.5), o.name, OBSTACLE_RGBA)]))
        for s in (mission.inspection.surface if mission.inspection is not None else ()):
            out.append(fx.entity(t_ns, SITE_FRAME, f"surface/{s.name}",
                                 lines=[fx.line(s.polygon, SURFACE_RGBA, LINE_M, closed=True)]))
    out.append(fx.entity(t_ns, SITE_FRAME, "plan/centroid",
                         lines=[fx.line(np.asarray(plan.centroid)[:, 1:4], CENTROID_RGBA, LINE_M)]))
    for up in plan.uavs:
        if not len(up.samples):
            continue
        xyz = np.asarray(up.samples[:, 1:4], float)
        out.append(fx.entity(t_ns, SITE_FRAME, f"plan/uav{up.uav_id}",
                             lines=[fx.line(xyz, PATH_RGBA, LINE_M)],
                             spheres=[fx.sphere(xyz[0], 2 * plan.uav_radius_m, SLOT_RGBA)],
                             texts=[fx.text(xyz[0] + (0, 0, 0.6), f"slot {up.slot}: uav{up.uav_id}", SLOT_RGBA)]))
    for i, r in enumerate(plan.iwps):
        out.append(fx.entity(t_ns, SITE_FRAME, f"plan/iwp{i}",
                             spheres=[fx.sphere(r.position, IWP_MARKER_M, IWP_RGBA)],
                             texts=[fx.text(np.add(r.position, (0, 0, 0.8)), f"IWP {i}: {r.shape.value}",
                                            IWP_RGBA)]))
    return out


def log_plan_scene(mcap: McapLog, mission: Mission | None, plan: Plan) -> None:
    t = time.time_ns()
    mcap.foxglove(SCENE_TOPIC, t, *fx.scene_update(plan_entities(t, mission, plan)))


class DefectScene:
    """Every defect found so far, as one scene entity sent again with each new one."""

    def __init__(self) -> None:
        self.defects: list[messages.Defect] = []

    def add(self, mcap: McapLog, photo: messages.Photo, defects: list[messages.Defect]) -> None:
        t = time.time_ns()
        boxes = [(d.bbox_px, f"{d.kind} {d.score:.2f}") for d in defects]
        mcap.foxglove(uav_topic(photo.uav_id, "camera", "annotations"), photo.capture_t_ns,
                      *fx.image_annotations(photo.capture_t_ns, boxes))
        if not defects:
            return
        self.defects.extend(defects)
        spheres = [fx.sphere(d.pos_enu_m, max(d.size_m, MIN_DEFECT_DRAWN_M), DEFECT_RGBA) for d in self.defects]
        texts = [fx.text(np.add(d.pos_enu_m, (0, 0, 0.4)), d.kind, DEFECT_RGBA) for d in self.defects]
        mcap.foxglove(SCENE_TOPIC, t, *fx.scene_update([fx.entity(t, SITE_FRAME, "defects",
                                                                  spheres=spheres, texts=texts)]))
