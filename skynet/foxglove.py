"""The Foxglove well-known schemas SkyNet's MCAP logs write, as JSON schemas.

Field names after github.com/foxglove/foxglove-sdk schemas/jsonschema;
optional fields we do not write are left out. skynet.mcaplog writes these
messages; Foxglove opens them without plugins.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from typing import Any


class LogLevel(enum.IntEnum):
    """foxglove.LogLevel."""

    UNKNOWN = 0
    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4
    FATAL = 5


_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3 = {"title": "foxglove.Vector3", "type": "object",
         "properties": {a: {"type": "number"} for a in "xyz"}, "required": ["x", "y", "z"]}
_QUAT = {"title": "foxglove.Quaternion", "type": "object",
         "properties": {a: {"type": "number"} for a in "xyzw"},
         "required": ["x", "y", "z", "w"]}


_NUMBERS = {"type": "array", "items": {"type": "number"}}
_OBJECTS = {"type": "array", "items": {"type": "object"}}


def _enum(title: str, names: Sequence[str]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


#: JSON schemas of the Foxglove well-known types we write (field names after
#: github.com/foxglove/foxglove-sdk schemas/jsonschema; optional fields we do
#: not write are left out).
FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.LocationFix": {
        "title": "foxglove.LocationFix", "type": "object",
        "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"},
            "latitude": {"type": "number"}, "longitude": {"type": "number"},
            "altitude": {"type": "number"},
            "position_covariance": {"type": "array", "items": {"type": "number"},
                                    "minItems": 9, "maxItems": 9},
            "position_covariance_type": _enum(
                "foxglove.PositionCovarianceType",
                ["UNKNOWN", "APPROXIMATED", "DIAGONAL_KNOWN", "KNOWN"]),
            "heading": {"type": "number"},
            "velocity": _VEC3,
        },
        "required": ["timestamp", "frame_id", "latitude", "longitude", "altitude",
                     "position_covariance", "position_covariance_type"],
    },
    "foxglove.PosesInFrame": {
        "title": "foxglove.PosesInFrame", "type": "object",
        "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"},
            "poses": {"type": "array", "items": {
                "title": "foxglove.Pose", "type": "object",
                "properties": {"position": _VEC3, "orientation": _QUAT},
                "required": ["position", "orientation"]}},
        },
        "required": ["timestamp", "frame_id", "poses"],
    },
    "foxglove.CompressedImage": {
        "title": "foxglove.CompressedImage", "type": "object",
        "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"},
            "data": {"type": "string", "contentEncoding": "base64"},
            "format": {"type": "string"},
        },
        "required": ["timestamp", "frame_id", "data", "format"],
    },
    "foxglove.Log": {
        "title": "foxglove.Log", "type": "object",
        "properties": {
            "timestamp": _TIME,
            "level": _enum("foxglove.LogLevel", [m.name for m in LogLevel]),
            "message": {"type": "string"}, "name": {"type": "string"},
            "file": {"type": "string"}, "line": {"type": "integer", "minimum": 0},
        },
        "required": ["timestamp", "level", "message", "name", "file", "line"],
    },
    "foxglove.FrameTransform": {
        "title": "foxglove.FrameTransform", "type": "object",
        "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                       "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT},
        "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
    },
    "foxglove.CameraCalibration": {
        "title": "foxglove.CameraCalibration", "type": "object",
        "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"},
            "width": {"type": "integer", "minimum": 0}, "height": {"type": "integer", "minimum": 0},
            "distortion_model": {"type": "string"}, "D": _NUMBERS,
            "K": {**_NUMBERS, "minItems": 9, "maxItems": 9}, "R": {**_NUMBERS, "minItems": 9, "maxItems": 9},
            "P": {**_NUMBERS, "minItems": 12, "maxItems": 12},
        },
        "required": ["timestamp", "frame_id", "width", "height", "distortion_model", "D", "K", "R", "P"],
    },
    # the nested primitives' fields are those of the official schema; left as objects here
    "foxglove.ImageAnnotations": {
        "title": "foxglove.ImageAnnotations", "type": "object",
        "properties": {k: _OBJECTS for k in ("circles", "points", "texts")},
        "required": ["circles", "points", "texts"],
    },
    "foxglove.SceneUpdate": {
        "title": "foxglove.SceneUpdate", "type": "object",
        "properties": {"deletions": _OBJECTS, "entities": _OBJECTS},
        "required": ["deletions", "entities"],
    },
    "skynet.Event": {"title": "skynet.Event", "type": "object"},
}

