"""Frames: WGS84, the site's local ENU frame, and NED.

The one place where frames are converted (ARCHITECTURE.md, "Frames and
units"). Mission files and plans use local ENU in metres with the origin at
a WGS84 point of the site; z up is height above the origin. MAVLink uses
NED and WGS84. Geodetic conversion of arrays is pymap3d's (WGS84 ellipsoid);
one point at a time, in a control loop, it is skynet.geodesy's scalar form of
the same formulas (~50x cheaper than pymap3d's array path; the two agree to
rounding, tests/test_frames.py). Functions take scalars or numpy arrays,
except the ``*_point_*`` ones.

Altitude datums: SkyNet's wire datum is height above mean sea level (AMSL,
``_amsl_m``), what MAVLink's GLOBAL_POSITION_INT gives; ``_rel_m`` is above
home, ``_ellipsoid_m`` above the WGS84 ellipsoid. The ellipsoid height is
AMSL plus the geoid separation N (``ellipsoid_from_amsl``; N is about +22 m
near Sydney). The ENU conversions here take AMSL heights for both the point
and the origin: over a site of a few km the geoid is parallel to the
ellipsoid to millimetres, so the up coordinate is exact and the horizontal
scale errs by N / R_earth (3 ppm, 3 mm per km), far below GNSS noise.

Yaw conventions: ENU yaw is measured from east, counter-clockwise (rad);
NED/compass heading from north, clockwise. ``yaw_enu = pi/2 - heading``.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pymap3d

from skynet import geodesy


@dataclasses.dataclass(frozen=True, slots=True)
class Origin:
    """The WGS84 point of the local ENU origin: latitude, longitude (deg) and
    altitude above mean sea level (m)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat_deg <= 90.0 and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"origin ({self.lat_deg}, {self.lon_deg}) is not a WGS84 lat/lon in degrees")
        if not math.isfinite(self.alt_amsl_m):
            raise ValueError("origin altitude is not finite")

    @classmethod
    def from_seq(cls, seq) -> "Origin":
        lat, lon, alt = (float(x) for x in seq)
        return cls(lat, lon, alt)


def geodetic_to_enu(lat_deg, lon_deg, alt_amsl_m, origin: Origin) -> np.ndarray:
    """WGS84 (deg, deg, m) -> local ENU (m). Returns shape (..., 3)."""
    e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_amsl_m, origin.lat_deg, origin.lon_deg,
                                origin.alt_amsl_m)
    return np.stack([np.asarray(e, float), np.asarray(n, float), np.asarray(u, float)], axis=-1)


@functools.lru_cache(maxsize=16)
def _scalar(origin: Origin) -> tuple[geodesy.GeodeticToEnu, geodesy.EnuToGeodetic]:
    return (geodesy.GeodeticToEnu(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m),
            geodesy.EnuToGeodetic(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m))


def geodetic_point_to_enu(lat_deg: float, lon_deg: float, alt_amsl_m: float, origin: Origin) -> np.ndarray:
    """One WGS84 point -> ENU (3,), m: :func:`geodetic_to_enu` in scalar math (skynet.geodesy), for
    the per-sample conversions of a control loop."""
    return np.array(_scalar(origin)[0](float(lat_deg), float(lon_deg), float(alt_amsl_m)))


def enu_point_to_geodetic(pos_enu_m, origin: Origin) -> tuple[float, float, float]:
    """One ENU point (m) -> (lat deg, lon deg, alt AMSL m): :func:`enu_to_geodetic` in scalar math."""
    e, n, u = pos_enu_m
    return _scalar(origin)[1](float(e), float(n), float(u))


def enu_to_geodetic(pos_enu_m, origin: Origin) -> np.ndarray:
    """Local ENU (..., 3) in m -> WGS84 (lat deg, lon deg, alt AMSL m), shape (..., 3)."""
    p = np.asarray(pos_enu_m, float)
    lat, lon, alt = pymap3d.enu2geodetic(p[..., 0], p[..., 1], p[..., 2],
                                         origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
    return np.stack([np.asarray(lat, float), np.asarray(lon, float), np.asarray(alt, float)], axis=-1)


def geodetic_to_ned(lat_deg, lon_deg, alt_amsl_m, origin: Origin) -> np.ndarray:
    """WGS84 -> NED (m) about ``origin``. Returns shape (..., 3)."""
    return enu_to_ned(geodetic_to_enu(lat_deg, lon_deg, alt_amsl_m, origin))


def ned_to_geodetic(pos_ned_m, origin: Origin) -> np.ndarray:
    """NED (m) about ``origin`` -> WGS84 (lat deg, lon deg, alt AMSL m)."""
    return enu_to_geodetic(ned_to_enu(pos_ned_m), origin)


def enu_to_ned(v_enu) -> np.ndarray:
    """Vector(s) in ENU -> NED: (e, n, u) -> (n, e, -u). Positions, velocities alike."""
    v = np.asarray(v_enu, float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v_ned) -> np.ndarray:
    """Vector(s) in NED -> ENU: (n, e, d) -> (e, n, -d)."""
    v = np.asarray(v_ned, float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def heading_to_yaw_enu(heading_rad):
    """Compass heading (from north, clockwise) -> ENU yaw (from east, CCW), wrapped to (-pi, pi]."""
    return wrap_pi(np.pi / 2 - np.asarray(heading_rad, float))


def yaw_enu_to_heading(yaw_enu_rad):
    """ENU yaw -> compass heading in [0, 2 pi)."""
    return np.mod(np.pi / 2 - np.asarray(yaw_enu_rad, float), 2 * np.pi)


def wrap_pi(a):
    """Wrap angle(s) to (-pi, pi]."""
    a = np.asarray(a, float)
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def ellipsoid_from_amsl(alt_amsl_m, geoid_separation_m):
    """Height above the WGS84 ellipsoid (m) of an AMSL altitude, with the geoid separation N (m)."""
    return np.asarray(alt_amsl_m, float) + geoid_separation_m


def amsl_from_ellipsoid(alt_ellipsoid_m, geoid_separation_m):
    """AMSL altitude (m) of a height above the WGS84 ellipsoid, with the geoid separation N (m)."""
    return np.asarray(alt_ellipsoid_m, float) - geoid_separation_m
