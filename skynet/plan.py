"""The plan the RCU serves and the agents fly (``plan.json``), with pure lookup helpers.

Frames and units: local ENU of the site (m, z up, origin = ``Plan.origin``
as WGS84 lat deg, lon deg, alt m); times in seconds from the formation's
start at ``mission.start`` (t = 0). Velocities m/s, angles rad (ENU yaw
from east, counter-clockwise).

Per UAV, ``samples`` are rows [t, x, y, z, vx, vy, vz] spaced <= 0.5 m along
the UAV's path. The centroid reference has rows
[t, x, y, z, vx, vy, vz, yaw, yaw_rate] (yaw is the formation heading, the
ENU yaw of the formation frame's forward axis y_F). An agent's target at
time t is ``centroid + R_OF(yaw) · offset(uav, t)`` (eqs. 5.18, 6.8); the
offset is time-varying during a reconfiguration [t1, t4] around an IWP and
is evaluated analytically by :meth:`Plan.offset`.

``to_json()`` / ``from_json()`` are lossless (floats are written with
``repr`` precision, arrays as nested lists); ``from_json()`` raises
:class:`PlanError` naming the field for a malformed plan.

:meth:`Plan.validate` is the check an agent runs on a plan it receives: every
number finite, timestamps increasing, its own uav id present, and the origin
and bounds inside the :class:`SiteLimits` of the agent's own config.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np

from skynet.formation import Shape, yaw_rotation
from skynet.plan_check import PlanError, SiteLimits, validate

SCHEMA = "skynet.plan/1"
__all__ = ["SCHEMA", "Plan", "PlanError", "Reconfiguration", "SiteLimits", "Trigger", "UavPlan", "offset_at",
           "smoothstep"]


def smoothstep(u):
    """3u² - 2u³ on [0, 1] (clamped) and its derivative du -> d/du."""
    u = np.clip(np.asarray(u, float), 0.0, 1.0)
    return u * u * (3 - 2 * u), 6 * u * (1 - u)


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class Reconfiguration:
    """One IWP as flown: ``position`` (ENU m, z = the centroid's altitude there),
    ``shape`` (a :class:`skynet.formation.Shape`: alignment, rotation or shrink), the obstacle pair and gap (m),
    phase times t1..t4 (s; transformation [t1, t2], hold, reconfiguration back
    [t3, t4], section 6.2.2), new slot offsets per UAV id (formation frame, m), and
    per UAV the extra distances Δd (m) and speed increments ΔV (m/s) over
    [t1, t2] and [t3, t4] (section 6.2.4)."""

    position: tuple[float, float, float]
    shape: Shape
    obstacles: tuple[str, str]
    gap_m: float
    t: tuple[float, float, float, float]
    offsets: dict[int, tuple[float, float, float]]
    delta_d_m: dict[int, tuple[float, float]]
    delta_v_mps: dict[int, tuple[float, float]]

    def __post_init__(self) -> None:
        object.__setattr__(self, "shape", Shape(self.shape))   # raises ValueError for an unknown shape


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class Trigger:
    """A photo: time (s), UAV position (ENU m), camera yaw/pitch (rad, ENU yaw from
    east; pitch positive up) facing ``surface``, distance to the surface (m)."""

    t_s: float
    pos_enu_m: tuple[float, float, float]
    yaw_rad: float
    pitch_rad: float
    surface: str
    distance_m: float


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class UavPlan:
    """One UAV: ``slot`` (row of the mission's offsets it flies), nominal ``offset``
    (formation frame, m), ``samples`` (T, 7) [t, x, y, z, vx, vy, vz], ``takeoff``
    position (ENU m or None), ``transfer`` (K, 4) [t, x, y, z] from take-off to the
    slot at the start (t from the transfer start, s), camera ``triggers``."""

    uav_id: int
    slot: int
    offset: tuple[float, float, float]
    samples: np.ndarray
    takeoff: tuple[float, float, float] | None
    transfer: np.ndarray
    triggers: tuple[Trigger, ...]


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class Plan:
    """A complete plan; see the module docstring for frames and units.

    ``waypoints`` (W, 3) are the optimised centroid waypoints incl. start and
    target; ``centroid`` (T, 9) the time-parametrised centroid reference;
    ``costs`` holds J, J1 (length m), J2 (violation), J3 (altitude), JR, the
    initial cost and the β weights; ``history`` the best cost per iteration;
    ``feasibility`` the independent check's result (``feasible``,
    ``worst_violation``, ``margins``); ``assessment`` the task assessment
    (a_fov, d_f, g, coverage); ``initialisation`` the slot assignment and
    crossing counts.
    """

    mission_id: str
    site: str
    origin: tuple[float, float, float]
    ground_speed_mps: float
    algorithm: str
    seed: int | None
    waypoints: np.ndarray
    centroid: np.ndarray
    uavs: tuple[UavPlan, ...]
    iwps: tuple[Reconfiguration, ...]
    costs: dict[str, Any]
    history: np.ndarray
    evaluations: int
    elapsed_s: float
    iterations_to_converge: int
    feasibility: dict[str, Any]
    assessment: dict[str, Any]
    initialisation: dict[str, Any]
    #: the site bounds (ENU m), the UAV radius r_Q (m) and the altitude band (m),
    #: so an agent can check its failsafes with the plan alone
    bounds_min: tuple[float, float, float] | None = None
    bounds_max: tuple[float, float, float] | None = None
    uav_radius_m: float = 0.5
    altitude: tuple[float, float] | None = None

    # --- lookups an agent calls every control tick ----------------------------------------
    @property
    def duration_s(self) -> float:
        """Formation flight time from start (t = 0) to target, s."""
        return float(self.centroid[-1, 0])

    @property
    def uav_ids(self) -> tuple[int, ...]:
        return tuple(u.uav_id for u in self.uavs)

    @property
    def feasible(self) -> bool:
        return bool(self.feasibility.get("feasible", False))

    def uav(self, uav_id: int) -> UavPlan:
        for u in self.uavs:
            if u.uav_id == uav_id:
                return u
        raise KeyError(f"no UAV {uav_id} in plan {self.mission_id!r} (have {self.uav_ids})")

    def reference(self, uav_id: int, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(pos_enu_m (3,), vel_enu_mps (3,)) of ``uav_id`` at ``t_s``, interpolated
        linearly; clamped to the first/last sample (velocity zero outside)."""
        return _interp(self.uav(uav_id).samples, t_s)

    def centroid_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(pos_enu_m, vel_enu_mps, yaw_rad, yaw_rate_rps) of the formation centroid."""
        c = self.centroid
        pos, vel = _interp(c[:, :7], t_s)
        t = float(np.clip(t_s, c[0, 0], c[-1, 0]))
        yaw = float(np.interp(t, c[:, 0], c[:, 7]))
        rate = float(np.interp(t, c[:, 0], c[:, 8])) if c[0, 0] <= t_s <= c[-1, 0] else 0.0
        return pos, vel, float(np.arctan2(np.sin(yaw), np.cos(yaw))), rate

    def r_of(self, t_s: float) -> np.ndarray:
        """R_OF (3, 3) at ``t_s``: the yaw-only formation attitude (skynet.formation)."""
        return yaw_rotation(self.centroid_reference(t_s)[2])

    def offset(self, uav_id: int, t_s) -> np.ndarray:
        """ΔT_n(t) of ``uav_id`` in the formation frame (m), (3,) or (T, 3) for an
        array of times: nominal, blended to an IWP's shape over [t1, t2], held,
        and back over [t3, t4] (smoothstep)."""
        return offset_at(self.uav(uav_id).offset, [(r.t, r.offsets[uav_id]) for r in self.iwps], t_s)[0]

    # --- validation on receipt --------------------------------------------------------------
    def validate(self, limits: SiteLimits | None = None, uav_id: int | None = None) -> None:
        """Raise PlanError (naming the field) unless every number is finite, the
        timestamps increase, ``uav_id`` has a trajectory, and the origin and every
        bound and position lie inside ``limits`` (skynet.plan_check)."""
        validate(self, limits, uav_id)

    # --- serialisation ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "mission_id": self.mission_id, "site": self.site, "origin": list(self.origin),
            "ground_speed_mps": self.ground_speed_mps, "algorithm": self.algorithm, "seed": self.seed,
            "duration_s": self.duration_s,
            "centroid": {"waypoints": self.waypoints.tolist(),
                         "columns": ["t", "x", "y", "z", "vx", "vy", "vz", "yaw", "yaw_rate"],
                         "samples": self.centroid.tolist()},
            "uavs": [{"id": u.uav_id, "slot": u.slot, "offset": list(u.offset),
                      "columns": ["t", "x", "y", "z", "vx", "vy", "vz"], "samples": u.samples.tolist(),
                      "takeoff": None if u.takeoff is None else list(u.takeoff),
                      "transfer": u.transfer.tolist(),
                      "triggers": [{"t": tr.t_s, "position": list(tr.pos_enu_m), "yaw": tr.yaw_rad,
                                    "pitch": tr.pitch_rad, "surface": tr.surface, "distance_m": tr.distance_m}
                                   for tr in u.triggers]}
                     for u in self.uavs],
            "iwps": [{"position": list(r.position), "shape": r.shape, "obstacles": list(r.obstacles),
                      "gap_m": r.gap_m, "t": list(r.t),
                      "offsets": {str(k): list(v) for k, v in r.offsets.items()},
                      "delta_d_m": {str(k): list(v) for k, v in r.delta_d_m.items()},
                      "delta_v_mps": {str(k): list(v) for k, v in r.delta_v_mps.items()}}
                     for r in self.iwps],
            "costs": self.costs, "history": self.history.tolist(), "evaluations": self.evaluations,
            "elapsed_s": self.elapsed_s, "iterations_to_converge": self.iterations_to_converge,
            "feasibility": self.feasibility, "assessment": self.assessment,
            "initialisation": self.initialisation,
            "site_bounds": None if self.bounds_min is None else {"min": list(self.bounds_min),
                                                                  "max": list(self.bounds_max)},
            "uav_radius_m": self.uav_radius_m,
            "altitude": None if self.altitude is None else list(self.altitude),
        }

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Plan":
        """The plan of a decoded plan.json; PlanError names a missing or malformed field."""
        if not isinstance(d, dict):
            raise PlanError("plan", f"expected a JSON object, got {type(d).__name__}")
        if d.get("schema") != SCHEMA:
            raise PlanError("schema", f"not a {SCHEMA} plan (schema {d.get('schema')!r})")
        try:
            return cls._from_dict(d)
        except KeyError as exc:
            raise PlanError(str(exc.args[0]), "missing") from None
        except (TypeError, ValueError, AttributeError, IndexError) as exc:
            raise PlanError("plan", f"malformed: {exc}") from None

    @classmethod
    def _from_dict(cls, d: dict[str, Any]) -> "Plan":
        uavs = tuple(UavPlan(
            int(u["id"]), int(u["slot"]), tuple(u["offset"]), np.array(u["samples"], float).reshape(-1, 7),
            None if u["takeoff"] is None else tuple(u["takeoff"]),
            np.array(u["transfer"], float).reshape(-1, 4),
            tuple(Trigger(float(t["t"]), tuple(t["position"]), float(t["yaw"]), float(t["pitch"]),
                          t["surface"], float(t["distance_m"])) for t in u["triggers"]))
            for u in d["uavs"])
        iwps = tuple(Reconfiguration(
            tuple(r["position"]), r["shape"], tuple(r["obstacles"]), float(r["gap_m"]), tuple(r["t"]),
            {int(k): tuple(v) for k, v in r["offsets"].items()},
            {int(k): tuple(v) for k, v in r["delta_d_m"].items()},
            {int(k): tuple(v) for k, v in r["delta_v_mps"].items()}) for r in d["iwps"])
        c = d["centroid"]
        return cls(d["mission_id"], d["site"], tuple(d["origin"]), float(d["ground_speed_mps"]),
                   d["algorithm"], d["seed"], np.array(c["waypoints"], float).reshape(-1, 3),
                   np.array(c["samples"], float).reshape(-1, 9), uavs, iwps, d["costs"],
                   np.array(d["history"], float), int(d["evaluations"]), float(d["elapsed_s"]),
                   int(d["iterations_to_converge"]), d["feasibility"], d["assessment"], d["initialisation"],
                   bounds_min=tuple(d["site_bounds"]["min"]) if d.get("site_bounds") else None,
                   bounds_max=tuple(d["site_bounds"]["max"]) if d.get("site_bounds") else None,
                   uav_radius_m=float(d.get("uav_radius_m", 0.5)),
                   altitude=tuple(d["altitude"]) if d.get("altitude") else None)

    @classmethod
    def from_json(cls, text: str | bytes) -> "Plan":
        try:
            return cls.from_dict(json.loads(text))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PlanError("plan", f"not JSON: {exc}") from None


def offset_at(nominal, reconfigs, t_s) -> tuple[np.ndarray, np.ndarray]:
    """ΔT(t) and dΔT/dt for one UAV (formation frame, m and m/s).

    ``reconfigs`` is a sequence of ((t1, t2, t3, t4), new_offset). Scalars give
    (3,) arrays, an array of T times gives (T, 3).
    """
    t = np.asarray(t_s, float)
    nom = np.asarray(nominal, float)
    off = np.broadcast_to(nom, t.shape + (3,)).copy()
    rate = np.zeros_like(off)
    for (t1, t2, t3, t4), new in reconfigs:
        delta = np.asarray(new, float) - nom
        up, dup = smoothstep((t - t1) / max(t2 - t1, 1e-9))
        dn, ddn = smoothstep((t - t3) / max(t4 - t3, 1e-9))
        w = up - dn
        dw = np.where((t >= t1) & (t <= t2), dup / max(t2 - t1, 1e-9), 0.0) \
            - np.where((t >= t3) & (t <= t4), ddn / max(t4 - t3, 1e-9), 0.0)
        off += w[..., None] * delta
        rate += dw[..., None] * delta
    return off, rate


def _interp(samples: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    t = samples[:, 0]
    if t_s <= t[0]:
        return samples[0, 1:4].copy(), np.zeros(3)
    if t_s >= t[-1]:
        return samples[-1, 1:4].copy(), np.zeros(3)
    i = int(np.searchsorted(t, t_s, side="right")) - 1
    a = (t_s - t[i]) / (t[i + 1] - t[i])
    row = samples[i, 1:7] + a * (samples[i + 1, 1:7] - samples[i, 1:7])
    return row[:3].copy(), row[3:6].copy()
