"""ENU (m) about a fixed origin <-> WGS84 (lat deg, lon deg, height m) for one point, in scalar math.

The same formulas as :func:`skynet.frames.enu_to_geodetic` and :func:`skynet.frames.geodetic_to_enu`
(pymap3d: ENU <-> ECEF about the origin, ECEF -> geodetic by You (2000), without iterations), so they
agree to rounding; but with the origin's ECEF position and rotation computed once, and plain floats
instead of numpy arrays. The simulator converts its position for every GLOBAL_POSITION_INT,
GPS_RAW_INT and truth sample (~40 a second per vehicle), the agent every telemetry sample and every
target it sends: pymap3d's array path costs ~0.3 ms each, this ~5 us.

As in skynet.frames, the origin's altitude is taken as its height over the ellipsoid (the ENU frame's
datum); callers add their own datum offsets.
"""

from __future__ import annotations

import math

#: WGS84 semi-axes, m
WGS84_A_M = 6378137.0
WGS84_B_M = 6356752.31424518


class EnuToGeodetic:
    """Converts positions about a fixed origin (lat deg, lon deg, height m)."""

    __slots__ = ("_x0", "_y0", "_z0", "_slat", "_clat", "_slon", "_clon")

    def __init__(self, lat_deg: float, lon_deg: float, h_m: float) -> None:
        a, b = WGS84_A_M, WGS84_B_M
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        self._slat, self._clat = math.sin(lat), math.cos(lat)
        self._slon, self._clon = math.sin(lon), math.cos(lon)
        n = a * a / math.hypot(a * self._clat, b * self._slat)
        self._x0 = (n + h_m) * self._clat * self._clon
        self._y0 = (n + h_m) * self._clat * self._slon
        self._z0 = (n * (b / a) ** 2 + h_m) * self._slat

    def __call__(self, e_m: float, n_m: float, u_m: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, height m) of the ENU point (m)."""
        t = self._clat * u_m - self._slat * n_m
        z = self._z0 + self._slat * u_m + self._clat * n_m
        x = self._x0 + self._clon * t - self._slon * e_m
        y = self._y0 + self._slon * t + self._clon * e_m
        return ecef_to_geodetic(x, y, z)


class GeodeticToEnu:
    """Converts WGS84 points (lat deg, lon deg, height m) to ENU (m) about a fixed origin."""

    __slots__ = ("_x0", "_y0", "_z0", "_slat", "_clat", "_slon", "_clon")

    def __init__(self, lat_deg: float, lon_deg: float, h_m: float) -> None:
        self._x0, self._y0, self._z0 = geodetic_to_ecef(lat_deg, lon_deg, h_m)
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        self._slat, self._clat = math.sin(lat), math.cos(lat)
        self._slon, self._clon = math.sin(lon), math.cos(lon)

    def __call__(self, lat_deg: float, lon_deg: float, h_m: float) -> tuple[float, float, float]:
        """(east, north, up) m of the WGS84 point."""
        x, y, z = geodetic_to_ecef(lat_deg, lon_deg, h_m)
        dx, dy, dz = x - self._x0, y - self._y0, z - self._z0
        t = self._clon * dx + self._slon * dy
        return (-self._slon * dx + self._clon * dy,
                -self._slat * t + self._clat * dz,
                self._clat * t + self._slat * dz)


def geodetic_to_ecef(lat_deg: float, lon_deg: float, h_m: float) -> tuple[float, float, float]:
    """WGS84 (lat deg, lon deg, height m) -> ECEF (m)."""
    a, b = WGS84_A_M, WGS84_B_M
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    slat, clat = math.sin(lat), math.cos(lat)
    n = a * a / math.hypot(a * clat, b * slat)
    return ((n + h_m) * clat * math.cos(lon), (n + h_m) * clat * math.sin(lon), (n * (b / a) ** 2 + h_m) * slat)


def ecef_to_geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """ECEF (m) -> (lat deg, lon deg, height m): You (2000), eqns 4a-4c, 7 and 13, as pymap3d."""
    a, b = WGS84_A_M, WGS84_B_M
    r2 = x * x + y * y + z * z
    e2 = a * a - b * b
    e = math.sqrt(e2)
    u = math.sqrt(0.5 * (r2 - e2) + 0.5 * math.hypot(r2 - e2, 2.0 * e * z))
    hxy = math.hypot(x, y)
    hue = math.hypot(u, e)
    if u == 0.0 or hxy == 0.0:
        beta = 0.0 if z == 0.0 else math.copysign(math.pi / 2, z)
    else:
        beta = math.atan(hue / u * z / hxy)
        beta += ((b * u - a * hue + e2) * math.sin(beta)) / (a * hue / math.cos(beta) - e2 * math.cos(beta))
    lat = math.atan(a / b * math.tan(beta))
    lon = math.atan2(y, x)
    h = math.hypot(z - b * math.sin(beta), hxy - a * math.cos(beta))
    if (x * x + y * y) / (a * a) + z * z / (b * b) < 1.0:
        h = -h
    return math.degrees(lat), math.degrees(lon), h
