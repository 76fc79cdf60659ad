"""The Foxglove live connection: the official Foxglove SDK's WebSocket
server with, per UAV, a LocationFix on ``/uavN/fix``, a FrameTransform
``site`` -> ``uavN`` on ``/uavN/tf``, and one SceneUpdate on ``/scene`` with
the drones and the mission's obstacles (frame ``site``: the site's local
ENU, m). Open it in Foxglove with "Open connection" ws://HOST:PORT.
"""

from __future__ import annotations

import math
from typing import Any

import foxglove
from foxglove.channels import FrameTransformChannel, LocationFixChannel, SceneUpdateChannel
from foxglove.messages import (ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform,
                               LocationFix, Pose, Quaternion, SceneEntity, SceneUpdate, TextPrimitive,
                               Timestamp, Vector3)

from skynet.mission import Mission

SITE_FRAME = "site"
SCENE_TOPIC = "/scene"
#: Drawn size of a drone (m): a Solo is ~0.5 m across its motors.
DRONE_SIZE_M = (0.5, 0.5, 0.2)
ARROW_LENGTH_M = 1.2
DRONE_COLOR = Color(r=0.1, g=0.5, b=0.95, a=1.0)
STALE_COLOR = Color(r=0.6, g=0.6, b=0.6, a=1.0)
OBSTACLE_COLOR = Color(r=0.55, g=0.45, b=0.35, a=0.8)


def fix_topic(uid: int) -> str:
    return f"/uav{uid}/fix"


def tf_topic(uid: int) -> str:
    return f"/uav{uid}/tf"


def _quat_rpy(roll: float, pitch: float, yaw: float) -> Quaternion:
    """ENU body attitude (rad) as a quaternion (z-y-x order)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return Quaternion(x=sr * cp * cy - cr * sp * sy, y=cr * sp * cy + sr * cp * sy,
                      z=cr * cp * sy - sr * sp * cy, w=cr * cp * cy + sr * sp * sy)


def _pose(x: float, y: float, z: float, q: Quaternion | None = None) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=q or Quaternion(w=1.0))


class FoxgloveLive:
    """The SDK server and our channels; :meth:`publish` sends one frame of the picture."""

    def __init__(self, host: str, port: int, mission: Mission | None) -> None:
        self.server = foxglove.start_server(name="skynet view", host=host, port=port)
        self.mission = mission
        self.fix: dict[int, LocationFixChannel] = {}
        self.tf: dict[int, FrameTransformChannel] = {}
        self.scene = SceneUpdateChannel(SCENE_TOPIC)
        self.frames = 0

    @property
    def port(self) -> int:
        return self.server.port

    def _obstacles(self, ts: Timestamp) -> list[SceneEntity]:
        if self.mission is None:
            return []
        return [SceneEntity(timestamp=ts, frame_id=SITE_FRAME, id=f"obstacle/{o.name}", cylinders=[
            CylinderPrimitive(pose=_pose(o.center[0], o.center[1], o.height / 2),
                              size=Vector3(x=2 * o.radius, y=2 * o.radius, z=o.height),
                              bottom_scale=1.0, top_scale=1.0, color=OBSTACLE_COLOR)])
            for o in self.mission.obstacles]

    def publish(self, rows: list[dict[str, Any]], t_ns: int) -> None:
        """One LocationFix and FrameTransform per UAV with a state, and the scene."""
        ts = Timestamp.from_epoch_secs(t_ns / 1e9)
        entities = self._obstacles(ts)
        for r in rows:
            if "pos" not in r or None in r["pos"]:
                continue
            uid, (x, y, z), yaw = r["id"], r["pos"], r["yaw"] or 0.0
            name = f"uav{uid}"
            if uid not in self.fix:
                self.fix[uid] = LocationFixChannel(fix_topic(uid))
                self.tf[uid] = FrameTransformChannel(tf_topic(uid))
            q = _quat_rpy(0.0, 0.0, yaw)
            self.fix[uid].log(LocationFix(timestamp=ts, frame_id=name, latitude=r["lat"], longitude=r["lon"],
                                          altitude=r["alt"] or 0.0), log_time=t_ns)
            self.tf[uid].log(FrameTransform(timestamp=ts, parent_frame_id=SITE_FRAME, child_frame_id=name,
                                            translation=Vector3(x=x, y=y, z=z), rotation=q), log_time=t_ns)
            color = STALE_COLOR if r.get("stale") else DRONE_COLOR
            entities.append(SceneEntity(
                timestamp=ts, frame_id=SITE_FRAME, id=name,
                cubes=[CubePrimitive(pose=_pose(x, y, z, q), size=Vector3(x=DRONE_SIZE_M[0], y=DRONE_SIZE_M[1],
                                                                          z=DRONE_SIZE_M[2]), color=color)],
                arrows=[ArrowPrimitive(pose=_pose(x, y, z, q), shaft_length=ARROW_LENGTH_M * 0.7,
                                       shaft_diameter=0.08, head_length=ARROW_LENGTH_M * 0.3, head_diameter=0.2,
                                       color=color)],
                texts=[TextPrimitive(pose=_pose(x, y, z + 0.6), billboard=True, font_size=14.0,
                                     scale_invariant=True, color=color, text=f"{name} {r['phase']}")]))
        self.scene.log(SceneUpdate(entities=entities), log_time=t_ns)
        self.frames += 1

    def close(self) -> None:
        self.server.stop()
