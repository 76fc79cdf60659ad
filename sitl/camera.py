"""The SITL camera: a GoPro Hero 4 on a 1-axis (pitch) gimbal that renders
the synthetic site (sitl/world.py) by ray casting.

Pinhole model from the mission's ``[camera]`` section (resolution, focal
length, sensor size; eq. 4.1-4.2 choose the standoff from these). The gimbal
stabilises roll and pitch and follows the vehicle's yaw, like the Solo
gimbal (thesis 4.4.6): the optical axis points at the vehicle's heading,
tilted by the gimbal pitch (0 = horizontal, -pi/2 = straight down).

Frames. The vehicle pose given to :meth:`SiteCamera.capture` is in the
vehicle's home-relative ENU frame; the world is in the site ENU frame. The
camera is placed explicitly: ``home_enu_m`` is the vehicle's home in site
ENU (the SITL knows it: it spawns the vehicle there), or, with
``site_origin`` given, the WGS84 fix (lat, lon, alt above the ellipsoid) is
converted by skynet.frames instead. Attitude: ``att_rpy_rad`` is roll, pitch,
yaw with yaw in ``attitude_frame`` "enu" (0 = east, counter-clockwise: what
sitl.mavlink passes, and skynet.messages.UavState) or "ned" (compass heading).

Each capture writes ``IMG_{index:04d}.jpg`` (EXIF GPS tags, make/model,
focal length) and, first, the sidecar ``IMG_{index:04d}.json`` with the
camera pose and intrinsics: the fields of skynet.messages.Photo an agent
needs (:func:`read_capture_meta`, :meth:`Capture.photo_fields`). The same
JSON is also in the JPEG's EXIF ImageDescription, so the bytes alone carry
their pose.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import pathlib
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from skynet import frames
from skynet.fsio import atomic_write
from skynet.site import camera_rotation_enu, matrix_to_quat_xyzw, pixel_rays

if TYPE_CHECKING:       # sitl.world pulls in scipy; `skynet --help` imports this module
    import argparse

    from .world import World

META_VERSION = 1
_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_TINT_CONCRETE = np.array([1.0, 0.98, 0.94], np.float32)
_TINT_GROUND = np.array([0.80, 0.88, 0.62], np.float32)
_TINT_SKY = np.array([0.78, 0.86, 1.0], np.float32)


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
        if min(self.width_px, self.height_px) < 8 or min(self.focal_length_mm, self.sensor_width_mm,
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
    def from_mission(cls, mission_or_camera: Any) -> "CameraModel":
        """From a mission's ``[camera]`` section (duck-typed; missing keys keep
        the defaults). Accepts ``resolution`` [w, h] or width/height keys,
        focal length in mm, sensor size [w, h] in mm."""
        cam = getattr(mission_or_camera, "camera", mission_or_camera)
        if cam is None:
            return cls()

        def get(*names: str) -> Any:
            for n in names:
                v = cam.get(n) if isinstance(cam, dict) else getattr(cam, n, None)
                if v is not None:
                    return v
            return None

        kw: dict[str, Any] = {}
        res = get("resolution_px", "resolution")
        if res is not None and not isinstance(res, (int, float)):
            kw["width_px"], kw["height_px"] = int(res[0]), int(res[1])
        for key, names in (("width_px", ("width_px", "width")), ("height_px", ("height_px", "height")),
                           ("focal_length_mm", ("focal_length_mm", "focal_mm", "focal_length")),
                           ("sensor_width_mm", ("sensor_width_mm",)), ("sensor_height_mm", ("sensor_height_mm",))):
            v = get(*names)
            if v is not None:
                kw[key] = type(getattr(cls(), key))(v)
        sensor = get("sensor_size_mm", "sensor_mm", "sensor_size")
        if sensor is not None:
            if isinstance(sensor, (int, float)):
                kw["sensor_width_mm"] = float(sensor)
                w, h = kw.get("width_px", 640), kw.get("height_px", 480)
                kw["sensor_height_mm"] = float(sensor) * h / w
            else:
                kw["sensor_width_mm"], kw["sensor_height_mm"] = float(sensor[0]), float(sensor[1])
        return cls(**kw)


@dataclasses.dataclass(frozen=True, slots=True)
class Capture:
    """One photo: the file, when and where it was taken, and the camera pose.

    ``cam_quat_xyzw`` rotates camera-frame vectors (x right, y down, z
    forward) into site ENU, as skynet.messages.Photo wants; ``quat_xyzw``
    rotates the same camera frame into local NED (sitl.mavlink.CaptureResult,
    sent in CAMERA_IMAGE_CAPTURED.q). ``file_path`` and ``quat_xyzw`` make
    this a sitl.mavlink.CaptureResult by duck typing."""

    index: int
    t_ns: int
    path: pathlib.Path
    file_url: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    cam_pos_enu_m: tuple[float, float, float]
    cam_quat_xyzw: tuple[float, float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    intrinsics: tuple[float, float, float, float]
    width: int
    height: int

    @property
    def file_path(self) -> str:
        return str(self.path)

    def photo_fields(self) -> dict[str, Any]:
        """The camera fields of skynet.messages.Photo for this capture."""
        return {"cam_pos_enu_m": self.cam_pos_enu_m, "cam_quat_xyzw": self.cam_quat_xyzw,
                "intrinsics": self.intrinsics, "width": self.width, "height": self.height}

    def meta(self) -> dict[str, Any]:
        return {"version": META_VERSION, "index": self.index, "t_ns": self.t_ns,
                "lat_deg": self.lat_deg, "lon_deg": self.lon_deg, "alt_m": self.alt_m,
                "frame": "site ENU m; camera x right, y down, z forward",
                "cam_pos_enu_m": list(self.cam_pos_enu_m), "cam_quat_xyzw": list(self.cam_quat_xyzw),
                "quat_xyzw_ned": list(self.quat_xyzw), "intrinsics": list(self.intrinsics),
                "width": self.width, "height": self.height}


def read_capture_meta(jpeg_path: str | pathlib.Path) -> dict[str, Any]:
    """The sidecar metadata of a capture (``IMG_0001.jpg`` -> ``IMG_0001.json``):
    cam_pos_enu_m, cam_quat_xyzw, intrinsics, width, height, lat/lon/alt, t_ns.
    Falls back to the JSON in the JPEG's EXIF ImageDescription."""
    from PIL import Image

    p = pathlib.Path(jpeg_path)
    side = p.with_suffix(".json")
    try:
        return json.loads(side.read_text())
    except FileNotFoundError:
        pass
    with Image.open(p) as im:
        desc = im.getexif().get(0x010E)
    if not desc:
        raise CameraError(f"{p}: no sidecar {side.name} and no pose in EXIF")
    return json.loads(desc)


def _dms(value: float) -> tuple[float, float, float]:
    v = abs(value)
    d = math.floor(v)
    m = math.floor((v - d) * 60)
    return float(d), float(m), round((v - d - m / 60) * 3600, 4)


def _exif(cap: Capture, model: CameraModel, description: str) -> Any:
    from PIL import Image

    exif = Image.Exif()
    exif[0x010F] = "GoPro"
    exif[0x0110] = "HERO4 Black (SkyNet SITL)"
    exif[0x010E] = description
    exif[0x0131] = "skynet sitl"
    ex = exif.get_ifd(0x8769)
    ex[0x920A] = float(model.focal_length_mm)               # FocalLength
    from datetime import datetime, timezone
    ts = datetime.fromtimestamp(cap.t_ns / 1e9, tz=timezone.utc).strftime("%Y:%m:%d %H:%M:%S")
    ex[0x9003] = ts                                          # DateTimeOriginal
    gps = exif.get_ifd(0x8825)
    gps[0x0000] = b"\x02\x03\x00\x00"                        # GPSVersionID 2.3
    gps[0x0001] = "N" if cap.lat_deg >= 0 else "S"
    gps[0x0002] = _dms(cap.lat_deg)
    gps[0x0003] = "E" if cap.lon_deg >= 0 else "W"
    gps[0x0004] = _dms(cap.lon_deg)
    gps[0x0005] = b"\x00" if cap.alt_m >= 0 else b"\x01"
    gps[0x0006] = abs(float(cap.alt_m))
    gps[0x0012] = "WGS-84"
    return exif


class SiteCamera:
    """Renders the world from a vehicle's pose and writes geotagged JPEGs.

    ``home_enu_m``: the vehicle's home-relative frame origin in site ENU (m).
    ``site_origin``: if given, the capture's WGS84 fix places the camera
    instead (via skynet.frames). ``mount_offset_m``: camera position relative
    to the vehicle centre in the vehicle's yaw frame (forward, left, up), m.
    """

    def __init__(self, world: World, out_dir: str | pathlib.Path, model: CameraModel = CameraModel(), *,
                 home_enu_m: Sequence[float] = (0.0, 0.0, 0.0), site_origin: frames.Origin | None = None,
                 gimbal_pitch_rad: float = 0.0, attitude_frame: str = "enu",
                 mount_offset_m: Sequence[float] = (0.05, 0.0, -0.1), noise: float = 0.008,
                 jpeg_quality: int = 90, seed: int = 0) -> None:
        if attitude_frame not in ("ned", "enu"):
            raise CameraError(f"attitude_frame must be 'ned' or 'enu', not {attitude_frame!r}")
        self.world = world
        self.out_dir = pathlib.Path(out_dir)
        self.model = model
        self.home_enu_m = np.asarray(home_enu_m, float)
        self.site_origin = site_origin
        self.gimbal_pitch_rad = float(gimbal_pitch_rad)
        self.attitude_frame = attitude_frame
        self.mount_offset_m = np.asarray(mount_offset_m, float)
        self.noise = float(noise)
        self.jpeg_quality = int(jpeg_quality)
        self.seed = int(seed)
        self._grid: tuple[np.ndarray, np.ndarray] | None = None

    # ---- gimbal ---------------------------------------------------------

    def set_gimbal_pitch(self, pitch_rad: float) -> None:
        """Gimbal pitch (rad, 0 = horizontal, negative = down), clamped to the
        Solo gimbal's range [-90 deg, 0 deg]."""
        self.gimbal_pitch_rad = float(np.clip(pitch_rad, -math.pi / 2, 0.0))

    # ---- pose -----------------------------------------------------------

    def pose(self, pos_enu_m: Sequence[float], att_rpy_rad: Sequence[float],
             lat_deg: float | None = None, lon_deg: float | None = None,
             alt_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Camera position in site ENU (3,) m and camera -> ENU rotation (3, 3)
        for a vehicle at home-relative ENU ``pos_enu_m`` with ``att_rpy_rad``."""
        yaw = float(att_rpy_rad[2])
        yaw_enu = frames.heading_to_yaw_enu(yaw) if self.attitude_frame == "ned" else frames.wrap_pi(yaw)
        if self.site_origin is not None and lat_deg is not None:
            body = frames.geodetic_to_enu(lat_deg, lon_deg, alt_m, self.site_origin).reshape(3)
        else:
            body = self.home_enu_m + np.asarray(pos_enu_m, float)
        c, s = math.cos(yaw_enu), math.sin(yaw_enu)
        f, l, u = self.mount_offset_m
        cam = body + np.array([c * f - s * l, s * f + c * l, u])
        return cam, camera_rotation_enu(yaw_enu, self.gimbal_pitch_rad)

    # ---- rendering ------------------------------------------------------

    def _pixels(self) -> tuple[np.ndarray, np.ndarray]:
        if self._grid is None:
            w, h = self.model.width_px, self.model.height_px
            rows, cols = np.mgrid[0:h, 0:w]
            self._grid = (cols.ravel() + 0.5, rows.ravel() + 0.5)
        return self._grid

    CHUNK_PX = 1 << 18      # pixels shaded at once: bounds memory at 12 MP, keeps arrays in cache

    def render(self, cam_pos_enu_m: np.ndarray, rot_cam_to_enu: np.ndarray,
               rng: np.random.Generator | None = None) -> np.ndarray:
        """RGB image (H, W, 3) uint8 of the world from a camera pose (site ENU)."""
        w, h = self.model.width_px, self.model.height_px
        cols, rows = self._pixels()
        origin = np.asarray(cam_pos_enu_m, float)
        out = np.empty((w * h, 3), np.uint8)
        for a in range(0, w * h, self.CHUNK_PX):
            b = min(a + self.CHUNK_PX, w * h)
            rgb = self._shade(origin, pixel_rays(rot_cam_to_enu, self.model.intrinsics, cols[a:b], rows[a:b]))
            if rng is not None and self.noise > 0:
                rgb += rng.normal(0.0, self.noise, (b - a, 1)).astype(np.float32)
            out[a:b] = (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
        return out.reshape(h, w, 3)

    def _shade(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Linear RGB (N, 3) float32 seen along rays ``dirs`` from ``origin``."""
        hits = self.world.site.raycast(origin, dirs)
        n = dirs.shape[0]
        rgb = np.empty((n, 3), np.float32)
        norm_d = np.sqrt(dirs[:, 0] ** 2 + dirs[:, 1] ** 2 + dirs[:, 2] ** 2)
        fpix = 1.0 / self.model.intrinsics[0]
        hit = hits.hit
        idx = np.flatnonzero(hit)
        if idx.size:
            nrm = hits.normal[idx]
            d = dirs[idx]
            cos_i = (nrm[:, 0] * d[:, 0] + nrm[:, 1] * d[:, 1] + nrm[:, 2] * d[:, 2]) / norm_d[idx]
            sun = self.world.sun_dir_enu
            n_sun = nrm[:, 0] * sun[0] + nrm[:, 1] * sun[1] + nrm[:, 2] * sun[2]
            n_sun = np.where(cos_i > 0, -n_sun, n_sun)         # back face of a thin polygon
            # pixel footprint on the surface: depth x angular pixel size / obliquity
            fp = hits.t[idx] * fpix / np.maximum(np.abs(cos_i), 0.25)
            alb = self.world.albedo(hits.surface[idx], hits.uv_m[idx], fp)
            light = 1.25 * (0.7 + 0.3 * np.maximum(0.0, n_sun))  # exposure x (ambient + sun)
            rgb[idx] = (alb * light.astype(np.float32))[:, None] * _TINT_CONCRETE
        miss = np.flatnonzero(~hit)
        if miss.size:
            down = dirs[miss, 2] < -1e-6
            gi = miss[down] if origin[2] > 0 else miss[:0]
            if gi.size:
                t = -origin[2] / dirs[gi, 2]
                xy = origin[:2] + t[:, None] * dirs[gi, :2]
                rgb[gi] = (0.85 * self.world.ground_albedo(xy, t * norm_d[gi] * fpix))[:, None] * _TINT_GROUND
            si = miss[~down] if origin[2] > 0 else miss
            el = np.clip(dirs[si, 2] / norm_d[si], 0.0, 1.0)
            rgb[si] = (0.78 + 0.15 * el)[:, None] * _TINT_SKY
        return rgb

    # ---- capture --------------------------------------------------------

    def capture(self, index: int, t_ns: int, pos_enu_m: Sequence[float], att_rpy_rad: Sequence[float],
                lat: float, lon: float, alt: float) -> Capture:
        """Render and write photo ``index`` taken at ``t_ns`` (UTC ns) by a
        vehicle at home-relative ENU ``pos_enu_m`` (m) with ``att_rpy_rad``
        and WGS84 fix (lat, lon deg; alt m above the ellipsoid). Returns the
        :class:`Capture` (file path and url, camera pose for MAVLink and the
        Photo message)."""
        cam_pos, rot = self.pose(pos_enu_m, att_rpy_rad, lat, lon, alt)
        rng = np.random.default_rng([self.seed, int(index)])
        img = self.render(cam_pos, rot, rng)
        from PIL import Image

        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = (self.out_dir / f"IMG_{int(index):04d}.jpg").resolve()
        cap = Capture(int(index), int(t_ns), path, path.as_uri(), float(lat), float(lon), float(alt),
                      tuple(map(float, cam_pos)), matrix_to_quat_xyzw(rot), matrix_to_quat_xyzw(_ENU_TO_NED @ rot),
                      tuple(map(float, self.model.intrinsics)), self.model.width_px, self.model.height_px)
        meta = json.dumps(cap.meta())
        buf = io.BytesIO()
        try:
            Image.fromarray(img, "RGB").save(buf, "JPEG", quality=self.jpeg_quality,
                                             exif=_exif(cap, self.model, meta))
            atomic_write(path.with_suffix(".json"), meta.encode())
            atomic_write(path, buf.getvalue())
        except OSError as exc:
            raise CameraError(f"cannot write {path}: {exc}") from exc
        return cap


# ---- `skynet sitl` hooks (sitl/cli.py calls these; keep them light) ----------

DEMO_RESOLUTION = (640, 480)


def add_arguments(parser: "argparse.ArgumentParser") -> None:
    """The camera options of ``skynet sitl``."""
    g = parser.add_argument_group("camera", "a GoPro on a pitch gimbal rendering the mission's synthetic site")
    g.add_argument("--camera-mission", metavar="MISSION.toml", default=None,
                   help="render this mission's structures and defects; without it the vehicle has no camera")
    g.add_argument("--camera-dir", metavar="DIR", default="photos",
                   help="where IMG_NNNN.jpg and IMG_NNNN.json go (default %(default)s)")
    g.add_argument("--world-seed", type=int, default=1, metavar="N",
                   help="seed of the synthetic defects; the same as the loopback's ground truth (default %(default)s)")
    g.add_argument("--camera-resolution", default=f"{DEMO_RESOLUTION[0]}x{DEMO_RESOLUTION[1]}", metavar="WxH",
                   help="image size; 'mission' for the [camera] section's (e.g. 4000x3000); the field of view "
                        "stays the mission's (default %(default)s)")
    g.add_argument("--gimbal-pitch-deg", type=float, default=0.0, metavar="DEG",
                   help="gimbal pitch, 0 = horizontal, -90 = down (default %(default)s)")


def camera_from_args(args: "argparse.Namespace", home: frames.Origin, instance: int) -> SiteCamera | None:
    """The camera of SITL instance ``instance`` with home ``home`` (WGS84), or
    None without ``--camera-mission``. Its home offset in site ENU is the home
    fix converted about the mission's site origin."""
    path = getattr(args, "camera_mission", None)
    if not path:
        return None
    from skynet.mission import load_mission   # the mission format lives with the planner

    from .world import World

    mission = load_mission(path)
    origin = frames.Origin.from_seq(mission.site.origin)
    home_enu = frames.geodetic_to_enu(home.lat_deg, home.lon_deg, home.alt_m, origin).reshape(3)
    model = CameraModel.from_mission(mission)
    res = str(getattr(args, "camera_resolution", "") or "").lower()
    if res != "mission":
        try:
            w, h = (int(v) for v in (res or "x".join(map(str, DEMO_RESOLUTION))).split("x"))
        except ValueError:
            raise CameraError(f"--camera-resolution {res!r} is not WxH or 'mission'") from None
        model = model.scaled(w, h)
    world = World.from_mission(mission, seed=int(getattr(args, "world_seed", 1)))
    world.mip                       # build the texture now, not during the first capture
    cam = SiteCamera(world, pathlib.Path(getattr(args, "camera_dir", "photos")), model, home_enu_m=home_enu,
                     attitude_frame="enu", seed=int(getattr(args, "world_seed", 1)) * 1000 + int(instance))
    cam.set_gimbal_pitch(math.radians(float(getattr(args, "gimbal_pitch_deg", 0.0))))
    return cam
