"""The SITL camera: a GoPro Hero 4 on a pitch gimbal rendering the mission's synthetic site.

model (the pinhole from the mission's ``[camera]``) -> site_camera (pose, ray-cast rendering) -> capture
(the record, sidecar JSON and geotagged JPEG); setup builds a vehicle's camera from ``skynet sitl``'s
arguments.
"""

from sitl.camera.capture import META_VERSION, Capture, read_capture_meta, write_capture
from sitl.camera.model import CameraError, CameraModel
from sitl.camera.setup import camera_from_args
from sitl.camera.site_camera import AttitudeFrame, SiteCamera
from sitl.defaults import DEMO_RESOLUTION

__all__ = ["DEMO_RESOLUTION", "META_VERSION", "AttitudeFrame", "CameraError", "CameraModel", "Capture",
           "SiteCamera", "camera_from_args", "read_capture_meta", "write_capture"]
