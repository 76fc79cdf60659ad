"""The pinhole model of a camera (the SITL's, and the agent's companion camera), from the mission's
``[camera]`` section (eq. 4.1-4.2 choose the standoff from it)."""

from __future__ import annotations

import dataclasses

from skynet.mission import Camera as MissionCamera
from skynet.mission import Mission

#: Smallest image side, px
MIN_SIDE_PX = 8


class CameraError(RuntimeError):
    """A capture that could not be rendered or written."""


@dataclasses.dataclass(frozen=True, slots=True)
class CameraModel:
    """Pinhole camera. Defaults: a GoPro Hero 4 Black, 1/2.3" sensor of
    6.17 x 4.55 mm behind a 2.92 mm lens (the example missions' [camera];
    93 deg horizontal field of view; the thesis's "34.4 mm", section 4.5,
    would be a 35 mm-equivalent figure, not this sensor's), at the demo resolution
    640 x 480. 4000 x 3000 (12 MP) is the real sensor's."""

    width_px: int = 640
    height_px: int = 480
    focal_length_mm: float = 2.92
    sensor_width_mm: float = 6.17
    sensor_height_mm: float = 4.55

    def __post_init__(self) -> None:
        if min(self.width_px, self.height_px) < MIN_SIDE_PX or min(self.focal_length_mm, self.sensor_width_mm,
                                                         self.sensor_height_mm) <= 0:
            raise CameraError(f"invalid camera model {self}")

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels."""
        return (self.focal_length_mm / self.sensor_width_mm * self.width_px,
                self.focal_length_mm / self.sensor_height_mm * self.height_px,
                0.5 * self.width_px, 0.5 * self.height_px)

    def scaled(self, width_px: int, height_px: int) -> "CameraModel":
        return dataclasses.replace(self, width_px=int(width_px), height_px=int(height_px))

    def footprint_m(self, distance_m: float) -> tuple[float, float]:
        """Width and height of the surface patch seen perpendicularly at
        ``distance_m`` (m): a_fov of eq. 4.2 solved for a_fov."""
        return (distance_m * self.sensor_width_mm / self.focal_length_mm,
                distance_m * self.sensor_height_mm / self.focal_length_mm)

    @classmethod
    def from_spec(cls, camera: MissionCamera | None) -> "CameraModel":
        """From a mission's ``[camera]`` section: resolution (px), focal length and sensor size (mm);
        the defaults without one."""
        if camera is None:
            return cls()
        (w, h), (sw, sh) = camera.resolution_px, camera.sensor_size_mm
        return cls(int(w), int(h), float(camera.focal_length_mm), float(sw), float(sh))

    @classmethod
    def from_mission(cls, mission: Mission) -> "CameraModel":
        """The camera of ``mission`` (:meth:`from_spec` of its ``[camera]``)."""
        return cls.from_spec(mission.camera)
