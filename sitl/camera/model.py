"""The pinhole model of the SITL camera: :mod:`skynet.camera_model`, shared with the agent's companion camera."""

from skynet.camera_model import MIN_SIDE_PX, CameraError, CameraModel

__all__ = ["MIN_SIDE_PX", "CameraError", "CameraModel"]
