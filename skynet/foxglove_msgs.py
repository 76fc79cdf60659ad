"""Foxglove well-known messages as JSON-ready dicts (pure: no I/O).

Field names after the official schemas (github.com/foxglove/foxglove-sdk,
schemas/jsonschema). Each builder returns ``(schema name, message)`` for
:meth:`skynet.mcaplog.McapLog.foxglove`. Frames: ``site`` is the site's
local ENU (m, z up); ``uavN`` a drone's body (x forward, y left, z up);
``uavN_camera`` its camera (x right, y down, z along the optical axis).
Times are UTC ns in, ``{sec, nsec}`` out.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

Msg = tuple[str, dict[str, Any]]
Vec = Sequence[float]
Quat = tuple[float, float, float, float]

IDENTITY: Quat = (0.0, 0.0, 0.0, 1.0)
#: SceneEntity.lifetime of an entity that stays until replaced (zero duration)
FOREVER = {"sec": 0, "nsec": 0}
#: PointsAnnotation.type LINE_LOOP
LINE_LOOP = 2
#: LinePrimitive.type LINE_STRIP
LINE_STRIP = 0


def stamp(t_ns: int) -> dict[str, int]:
    t = int(t_ns)
    return {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def quat_rpy(roll: float, pitch: float, yaw: float) -> Quat:
    """Attitude roll, pitch, yaw (rad, z-y-x order) as a quaternion (x, y, z, w)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def quat_conj(q: Quat) -> Quat:
    return (-q[0], -q[1], -q[2], q[3])


def rotate(q: Quat, v: Vec) -> tuple[float, float, float]:
    """Vector ``v`` rotated by unit quaternion ``q``."""
    x, y, z, _ = quat_mul(quat_mul(q, (float(v[0]), float(v[1]), float(v[2]), 0.0)), quat_conj(q))
    return (x, y, z)


def relative_pose(parent_pos: Vec, parent_q: Quat, child_pos: Vec, child_q: Quat) -> tuple[tuple, Quat]:
    """The child's pose in the parent's frame, both given in a common frame."""
    inv = quat_conj(parent_q)
    d = [float(c) - float(p) for c, p in zip(child_pos, parent_pos)]
    return rotate(inv, d), quat_mul(inv, child_q)


def vec3(v: Vec) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def quat(q: Sequence[float]) -> dict[str, float]:
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def pose(pos: Vec, q: Sequence[float] = IDENTITY) -> dict[str, Any]:
    return {"position": vec3(pos), "orientation": quat(q)}


def color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def frame_transform(t_ns: int, parent: str, child: str, translation: Vec, rotation: Sequence[float]) -> Msg:
    """foxglove.FrameTransform: ``child`` placed in ``parent``."""
    return "foxglove.FrameTransform", {"timestamp": stamp(t_ns), "parent_frame_id": parent,
                                       "child_frame_id": child, "translation": vec3(translation),
                                       "rotation": quat(rotation)}


def poses_in_frame(t_ns: int, frame: str, poses: Iterable[tuple[Vec, Sequence[float]]]) -> Msg:
    """foxglove.PosesInFrame (a trail)."""
    return "foxglove.PosesInFrame", {"timestamp": stamp(t_ns), "frame_id": frame,
                                     "poses": [pose(p, q) for p, q in poses]}


def camera_calibration(t_ns: int, frame: str, width: int, height: int,
                       intrinsics: Sequence[float]) -> Msg:
    """foxglove.CameraCalibration of a distortion-free pinhole camera (fx, fy, cx, cy in px)."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    return "foxglove.CameraCalibration", {
        "timestamp": stamp(t_ns), "frame_id": frame, "width": int(width), "height": int(height),
        "distortion_model": "plumb_bob", "D": [0.0] * 5,
        "K": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]}


def image_annotations(t_ns: int, boxes: Iterable[tuple[Sequence[float], str]]) -> Msg:
    """foxglove.ImageAnnotations: each (x0, y0, x1, y1) pixel box as a closed outline with its label."""
    ts = stamp(t_ns)
    red = color(1.0, 0.2, 0.1)
    points, texts = [], []
    for (x0, y0, x1, y1), label in boxes:
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        points.append({"timestamp": ts, "type": LINE_LOOP,
                       "points": [{"x": float(x), "y": float(y)} for x, y in corners],
                       "outline_color": red, "outline_colors": [], "fill_color": color(0, 0, 0, 0),
                       "thickness": 2.0})
        texts.append({"timestamp": ts, "position": {"x": float(x0), "y": float(y0)}, "text": label,
                      "font_size": 14.0, "text_color": red, "background_color": color(0, 0, 0, 0.6)})
    return "foxglove.ImageAnnotations", {"circles": [], "points": points, "texts": texts}


# ------------------------------------------------------------------- scene entities
def entity(t_ns: int, frame: str, ident: str, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    """A foxglove.SceneEntity that stays until replaced (same ``ident``)."""
    out: dict[str, Any] = {"timestamp": stamp(t_ns), "frame_id": frame, "id": ident, "lifetime": FOREVER,
                           "frame_locked": True, "metadata": []}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        out[kind] = primitives.get(kind, [])
    return out


def cube(center: Vec, size: Vec, rgba: dict[str, float], q: Sequence[float] = IDENTITY) -> dict[str, Any]:
    return {"pose": pose(center, q), "size": vec3(size), "color": rgba}


def sphere(center: Vec, diameter_m: float, rgba: dict[str, float]) -> dict[str, Any]:
    return {"pose": pose(center), "size": vec3((diameter_m,) * 3), "color": rgba}


def cylinder(base_center: Vec, radius_m: float, height_m: float, rgba: dict[str, float]) -> dict[str, Any]:
    x, y, z = (float(v) for v in base_center)
    return {"pose": pose((x, y, z + height_m / 2)), "size": vec3((2 * radius_m, 2 * radius_m, height_m)),
            "bottom_scale": 1.0, "top_scale": 1.0, "color": rgba}


def line(points: np.ndarray | Sequence[Vec], rgba: dict[str, float], width_m: float = 0.1,
         closed: bool = False) -> dict[str, Any]:
    pts = [vec3(p) for p in points]
    if closed and pts:
        pts.append(pts[0])
    return {"type": LINE_STRIP, "pose": pose((0, 0, 0)), "thickness": width_m, "scale_invariant": False,
            "points": pts, "color": rgba, "colors": [], "indices": []}


def arrow(base: Vec, q: Sequence[float], length_m: float, rgba: dict[str, float]) -> dict[str, Any]:
    return {"pose": pose(base, q), "shaft_length": 0.7 * length_m, "shaft_diameter": 0.08,
            "head_length": 0.3 * length_m, "head_diameter": 0.2, "color": rgba}


def text(pos: Vec, label: str, rgba: dict[str, float], size_px: float = 14.0) -> dict[str, Any]:
    return {"pose": pose(pos), "billboard": True, "font_size": size_px, "scale_invariant": True,
            "color": rgba, "text": label}


def scene_update(entities: list[dict[str, Any]]) -> Msg:
    """foxglove.SceneUpdate adding or replacing ``entities``."""
    return "foxglove.SceneUpdate", {"deletions": [], "entities": entities}
