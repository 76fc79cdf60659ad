"""Centroid reference and per-UAV trajectories (eqs. 4.9-4.10, 5.18, 6.6-6.9).

The optimised centroid polyline is resampled by arc length, its corners are
rounded by a moving average (odd reflection at the ends keeps start and
target exact), and it is flown at the mission's ground speed with a
trapezoidal ramp (``accel_mps2``) from and to hover. The formation heading
follows a more strongly smoothed path tangent, so the outer members' ω × r
speed stays bounded. Members: P_n = P_F + R_OF ΔT_n(t) and
V_n = V_F + R_OF dΔT_n/dt + ω × R_OF ΔT_n, where ΔT_n(t) blends to an IWP's
shape over [t1, t2] and back over [t3, t4] (6.6-6.8). Because every member
keeps its time slot, a member whose slot moves farther flies faster: the
ΔV increments of section 6.2.4 fall out of V_n and are reported.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from skynet import formation as fm

from skynet.plan import offset_at


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class CentroidRef:
    """Time-parametrised centroid reference: t (T,) s, pos/vel (T, 3) ENU, yaw and
    yaw rate (T,), arc length s (T,) m; ``path_s``/``path_xyz`` the smoothed path."""

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    s: np.ndarray
    path_s: np.ndarray
    path_xyz: np.ndarray

    def time_at_s(self, s) -> np.ndarray:
        return np.interp(s, self.s, self.t)

    def as_array(self) -> np.ndarray:
        return np.column_stack([self.t, self.pos, self.vel, self.yaw, self.yaw_rate])


def resample(points, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A polyline (N, 3) resampled at equal arc-length steps <= ``spacing_m``: (s, xyz)."""
    p = np.asarray(points, float)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    keep = np.r_[True, seg > 1e-9]
    p = p[keep]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    if s[-1] == 0:
        return np.zeros(1), p[:1]
    n = max(int(np.ceil(s[-1] / spacing_m)), 1)
    si = np.linspace(0.0, s[-1], n + 1)
    return si, np.column_stack([np.interp(si, s, p[:, k]) for k in range(3)])


def smooth(points, window: int) -> np.ndarray:
    """Moving average over ``window`` samples with odd reflection at both ends."""
    p = np.asarray(points, float)
    h = window // 2
    if h < 1 or len(p) < 3:
        return p.copy()
    h = min(h, len(p) - 1)
    head = 2 * p[0] - p[h:0:-1]
    tail = 2 * p[-1] - p[-2:-h - 2:-1]
    ext = np.vstack([head, p, tail])
    k = np.ones(2 * h + 1) / (2 * h + 1)
    return np.column_stack([np.convolve(ext[:, j], k, mode="valid") for j in range(3)])


def _trapezoid(length: float, v: float, a: float, dt: float):
    """Times, arc length and speed of a rest-to-rest trapezoidal profile."""
    if length <= 0:
        return np.zeros(1), np.zeros(1), np.zeros(1)
    t_acc = v / a
    if a * t_acc ** 2 > length:        # triangle profile
        t_acc = np.sqrt(length / a)
        v = a * t_acc
    d_acc = 0.5 * a * t_acc ** 2
    t_cruise = (length - 2 * d_acc) / v
    total = 2 * t_acc + t_cruise
    n = max(int(np.ceil(total / dt)), 2)
    t = np.linspace(0.0, total, n + 1)
    s = np.where(t < t_acc, 0.5 * a * t ** 2,
                 np.where(t < t_acc + t_cruise, d_acc + v * (t - t_acc),
                          length - 0.5 * a * np.maximum(total - t, 0) ** 2))
    sp = np.where(t < t_acc, a * t, np.where(t < t_acc + t_cruise, v, a * np.maximum(total - t, 0)))
    return t, np.clip(s, 0, length), sp


def centroid_reference(waypoints, *, speed_mps: float, accel_mps2: float, spacing_m: float = 0.25,
                       smoothing_m: float = 3.0, yaw_smoothing_m: float | None = None,
                       dt: float = 0.1) -> CentroidRef:
    """The centroid reference along ``waypoints`` (W, 3) ENU m (see module doc)."""
    s0, p0 = resample(waypoints, spacing_m)
    ps = smooth(p0, int(round(smoothing_m / spacing_m)) | 1)
    path_s, path = resample(ps, spacing_m)
    tang = np.gradient(path, path_s, axis=0) if len(path) > 1 else np.array([[0.0, 1.0, 0.0]])
    ysm = yaw_smoothing_m if yaw_smoothing_m is not None else 3 * smoothing_m
    tsm = smooth(tang, int(round(ysm / spacing_m)) | 1)
    hz = np.hypot(tsm[:, 0], tsm[:, 1])
    yaw_path = np.arctan2(tsm[:, 1], tsm[:, 0])
    good = hz > 1e-6
    if good.any():   # vertical stretches keep the last horizontal heading
        idx = np.where(good, np.arange(len(hz)), 0)
        idx = np.maximum.accumulate(idx)
        first = int(np.argmax(good))
        idx[:first] = first
        yaw_path = yaw_path[idx]
    else:
        yaw_path = np.full(len(hz), np.pi / 2)
    yaw_path = np.unwrap(yaw_path)
    t, s, sp = _trapezoid(float(path_s[-1]), speed_mps, accel_mps2, dt)
    pos = np.column_stack([np.interp(s, path_s, path[:, k]) for k in range(3)])
    tn = np.column_stack([np.interp(s, path_s, tang[:, k]) for k in range(3)])
    tn /= np.maximum(np.linalg.norm(tn, axis=1, keepdims=True), 1e-12)
    vel = tn * sp[:, None]
    yaw = np.interp(s, path_s, yaw_path)
    yaw_rate = np.gradient(yaw, t) if len(t) > 1 else np.zeros(1)
    return CentroidRef(t, pos, vel, yaw, yaw_rate, s, path_s, path)


def member_samples(ref: CentroidRef, nominal, reconfigs) -> tuple[np.ndarray, np.ndarray]:
    """(samples (T, 7) [t, x, y, z, vx, vy, vz], offsets (T, 3)) of one member flying
    slot offset ``nominal`` with ``reconfigs`` [((t1..t4), new_offset), ...]."""
    off, rate = offset_at(nominal, reconfigs, ref.t)
    pos, vel = fm.member_references(ref.pos, ref.vel, ref.yaw, ref.yaw_rate, off[:, None, :], rate[:, None, :])
    return np.column_stack([ref.t, pos[:, 0], vel[:, 0]]), off


def max_step(samples: np.ndarray) -> float:
    """Largest distance between consecutive samples' positions, m."""
    if len(samples) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(samples[:, 1:4], axis=0), axis=1).max())


def path_length_between(samples: np.ndarray, t0: float, t1: float) -> float:
    """Distance flown by a trajectory (T, 7+) between times t0 and t1, m."""
    t = samples[:, 0]
    m = (t >= t0) & (t <= t1)
    p = samples[m, 1:4]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0
