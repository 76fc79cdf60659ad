"""Reading a run directory into a :class:`Run`.

Layout read (written by ``skynet loopback``; every piece is optional)::

    RUN_DIR/plan/plan.json               the plan (skynet.plan.Plan)
    RUN_DIR/plan/mission.toml            the mission (else RUN_DIR/rcu/mission.toml, the RCU's
                                         copy, or RUN_DIR/config/rcu.toml's mission_file)
    RUN_DIR/logs/agent-uavN-*.mcap       per agent (a restarted agent writes another file)
    RUN_DIR/logs/sitl-uavN.mcap          the built-in SITL's ground truth (/uavN/sitl/truth, sitl/truth.py):
                                         when every flown UAV has one, separation, clearance, the
                                         formation's shape, tracking and lag and the flown paths come
                                         from it instead of the agents' own states
    RUN_DIR/config/agent-uavN.toml       the agents' configs: flight.time_scale (plan s per wall s)
    RUN_DIR/logs/gateway*.mcap           LinkReports on /gateway/link/report/{a}/{b}
    RUN_DIR/logs/rcu*.mcap               photo requests (camera poses) and replies
    RUN_DIR/rcu/                         the RCU store: index.sqlite (photos), detections.sqlite
    RUN_DIR/world/ground_truth.json      the synthetic defects (sitl/world.py)

Topics are those of skynet.mcaptopics (``/uavN/state``, ``/uavN/agent/phase``,
...), mesh messages JSON (skynet.mcapjson); logs written before them (the
mesh key as topic, ``/agent/*``, ``/sitl/truth``, msgpack) read the same.
What is missing is listed in ``Run.missing``, never fatal. Times are UTC ns
(MCAP log_time) unless named ``_s``; positions in the site's ENU frame (m).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import pathlib
import re
import tomllib
from typing import Any

import numpy as np

from rcu.detect import load_truth, merge
from rcu.intake import PhotoStore
from rcu.service import read_detections
from skynet import frames, keys, messages
from skynet.mcapjson import decode_logged
from skynet.mcaplog import read_messages
from skynet.mission import load_mission
from skynet.plan import Plan

#: The shared core's tolerant MCAP reader: (topic, schema name, log time ns, data) per message.
iter_mcap = read_messages

#: Where :meth:`Run.tracks` come from (``separation_source`` in the summary).
SOURCE_SIM_TRUTH = "simulation truth"
SOURCE_OWN_STATES = "agents' own states"

#: Log file names carry the UAV: agent-uav12-20261212T....mcap, sitl-uav12.mcap.
_UID_IN_NAME = re.compile(r"[a-z]+-uav(\d+)")


class ReportError(RuntimeError):
    """The run directory does not exist (everything else is reported as missing)."""


@dataclasses.dataclass(slots=True)
class Track:
    """One UAV's states as it sent them: sender time t_ns (UTC ns), ENU m."""

    t_ns: np.ndarray
    pos_enu_m: np.ndarray


@dataclasses.dataclass(slots=True)
class AgentLog:
    """What one UAV's agent logged (all its files). Times are log times (UTC ns)."""

    uav_id: int
    files: list[str] = dataclasses.field(default_factory=list)
    keeper: list[tuple[int, float, float]] = dataclasses.field(default_factory=list)   # t, err_m, s
    phases: list[tuple[int, str, str, str]] = dataclasses.field(default_factory=list)  # t, old, new, reason
    photos: dict[str, int] = dataclasses.field(default_factory=dict)                   # photo_id -> t
    guard: list[tuple[int, int, float]] = dataclasses.field(default_factory=list)      # t, neighbour, distance m
    acks: dict[str, float] = dataclasses.field(default_factory=dict)                   # photo_id -> latency s
    own_states: dict[tuple[int, int], tuple[int, tuple[float, float, float]]] = dataclasses.field(
        default_factory=dict)
    mesh_latency_ms: list[float] = dataclasses.field(default_factory=list)             # others' states
    stalls: list[float] = dataclasses.field(default_factory=list)                      # late_s of /agent/stall


@dataclasses.dataclass(slots=True)
class Run:
    """Everything the report uses; ``missing`` lists what was not there."""

    run_dir: pathlib.Path
    plan: Any = None
    mission: Any = None
    agents: dict[int, AgentLog] = dataclasses.field(default_factory=dict)
    links: list[messages.LinkReport] = dataclasses.field(default_factory=list)
    # camera poses by photo id: rcu.intake.PhotoRecord from the store, else the Photo
    # requests in the RCU log (JPEG dropped)
    photo_poses: dict[str, Any] = dataclasses.field(default_factory=dict)
    photos_received: int | None = None
    found: list[Any] = dataclasses.field(default_factory=list)       # rcu.detect.Found
    merged: list[Any] = dataclasses.field(default_factory=list)      # rcu.detect.MergedDefect
    truth: tuple[Any, ...] | None = None
    mcap_files: list[str] = dataclasses.field(default_factory=list)
    missing: list[str] = dataclasses.field(default_factory=list)
    # the simulation's true states (t_ns, site ENU m) by UAV, from logs/sitl-uavN.mcap
    sim_truth: dict[int, list[tuple[int, tuple[float, float, float]]]] = dataclasses.field(default_factory=dict)
    # the simulation's clock (t_ns, t_sim_s) by UAV, from the same truth samples
    sim_clock: dict[int, list[tuple[int, float]]] = dataclasses.field(default_factory=dict)
    # plan seconds per wall second the agents ran at (config/agent-uavN.toml flight.time_scale)
    time_scale: float = 1.0

    @property
    def r_q_m(self) -> float | None:
        if self.mission is not None:
            return float(self.mission.formation.uav_radius)
        return None

    @property
    def track_source(self) -> str | None:
        """Where :meth:`tracks` come from: "simulation truth" when every UAV
        with an agent log has a SITL truth log, else "agents' own states"."""
        if self.sim_truth and set(self.sim_truth) >= {u for u, a in self.agents.items() if a.own_states}:
            return SOURCE_SIM_TRUTH
        return SOURCE_OWN_STATES if any(a.own_states for a in self.agents.values()) else None

    def tracks(self) -> dict[int, Track]:
        """Each UAV's positions over time: the simulation's truth when there
        is one for every UAV (an agent starved of CPU publishes stale states
        stamped late, which would show the formation closer than it flew),
        else the states each agent published."""
        if self.track_source == SOURCE_SIM_TRUTH:
            rows_of = {uid: sorted(rows) for uid, rows in self.sim_truth.items() if rows}
        else:
            rows_of = {uid: sorted(a.own_states.values()) for uid, a in self.agents.items() if a.own_states}
        return {uid: Track(np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows], float))
                for uid, rows in sorted(rows_of.items())}

    def t0_ns(self) -> int | None:
        """The earliest time in the agents' logs (the report's time zero)."""
        ts = [t for a in self.agents.values() for t in
              ([r[0] for r in a.own_states.values()] + [k[0] for k in a.keeper] + [p[0] for p in a.phases])]
        return min(ts) if ts else None


def _uid_of(name: str) -> int | None:
    m = _UID_IN_NAME.match(name)
    return int(m.group(1)) if m else None


def _logs(rd: pathlib.Path, pattern: str) -> list[pathlib.Path]:
    logs = rd / "logs"
    return sorted(logs.glob(pattern)) if logs.is_dir() else []


def load_run(run_dir: str | pathlib.Path, mission_file: str | pathlib.Path | None = None) -> Run:
    """Read what there is of a run directory (see the module docstring)."""
    rd = pathlib.Path(run_dir)
    if not rd.is_dir():
        raise ReportError(f"{rd}: not a directory")
    run = Run(rd)
    _read_plan(run)
    _read_mission(run, mission_file)
    agent_files = _logs(rd, "agent-uav*.mcap")
    site_hint: list[str] = []
    for f in agent_files:
        uid = _uid_of(f.name)
        if uid is None:
            continue
        a = run.agents.setdefault(uid, AgentLog(uid))
        a.files.append(f.name)
        _read_agent(f, uid, a, site_hint)
    if not agent_files:
        run.missing.append("logs/agent-uav*.mcap: no agent logs (no flown paths, formation error, phases)")
    _read_time_scale(run)
    sitl_files = _logs(rd, "sitl-uav*.mcap")
    if sitl_files:
        _read_sim_truth(run, sitl_files)
    gw = _logs(rd, "gateway*.mcap")
    for f in gw:
        for topic, _schema, _t, data in iter_mcap(f):
            if "/link/report/" in topic:
                with contextlib.suppress(Exception):
                    run.links.append(decode_logged(messages.LinkReport, data))
    if not gw:
        run.missing.append("logs/gateway.mcap: no gateway log (no link delay and jitter)")
    rcu_logs = _logs(rd, "rcu*.mcap")
    rcu_logs += sorted((rd / "rcu").glob("rcu*.mcap")) if (rd / "rcu").is_dir() else []
    acked = _read_rcu_logs(run, rcu_logs)
    if not rcu_logs:
        run.missing.append("logs/rcu.mcap: no RCU log (camera poses for the coverage plot)")
    run.mcap_files = [str(f.relative_to(rd)) for f in [*agent_files, *gw, *rcu_logs, *sitl_files]]
    store = rd / "rcu"
    run.photos_received = _store_count(store, run)
    if run.photos_received is None and rcu_logs:
        run.photos_received = len(acked)
    if run.photos_received is None:
        run.missing.append("rcu/: no RCU store (photos received unknown)")
    _read_detections(run, store)
    _read_truth(run)
    return run


def _read_plan(run: Run) -> None:
    rd = run.run_dir
    for p in (rd / "plan" / "plan.json", rd / "rcu" / "plan.json"):
        if p.exists():
            try:
                run.plan = Plan.from_json(p.read_text())
                break
            except (ValueError, KeyError, TypeError) as exc:
                run.missing.append(f"{p.relative_to(rd)} unreadable: {exc}")
    if run.plan is None:
        run.missing.append("plan/plan.json: no plan (planned paths, IWPs and trigger points not shown)")


def _read_mission(run: Run, mission_file: str | pathlib.Path | None) -> None:
    rd = run.run_dir
    cands = [pathlib.Path(mission_file)] if mission_file else []
    cands += [rd / "plan" / "mission.toml", rd / "rcu" / "mission.toml"]
    cfg = rd / "config" / "rcu.toml"   # the loopback's RCU config names the mission file
    if cfg.exists():
        with contextlib.suppress(Exception):
            mf = tomllib.loads(cfg.read_text()).get("mission_file")
            if mf:
                cands.append(pathlib.Path(mf))
    for p in cands:
        if p.exists():
            try:
                run.mission = load_mission(p)
                break
            except ValueError as exc:
                run.missing.append(f"{p}: {exc}")
    if run.mission is None:
        run.missing.append("mission file: none found (obstacles, r_Q and surfaces not known)")


def _read_agent(path: pathlib.Path, uid: int, a: AgentLog, site_hint: list[str]) -> None:
    for topic, schema, t, data in iter_mcap(path):
        if schema == "skynet.Event":
            try:
                ev = json.loads(data)
            except ValueError:
                continue
            if topic.endswith("/agent/keeper"):
                a.keeper.append((t, float(ev.get("err_m", math.nan)), float(ev.get("s", math.nan))))
            elif topic.endswith("/agent/phase"):
                a.phases.append((t, str(ev.get("old", "")), str(ev.get("new", "")), str(ev.get("reason", ""))))
            elif topic.endswith("/agent/stall"):
                a.stalls.append(float(ev.get("late_s", math.nan)))
            elif topic.endswith("/agent/guard") and ev.get("uav") is not None:
                a.guard.append((t, int(ev["uav"]), float(ev.get("distance_m", math.nan))))
            elif topic.endswith("/agent/photo") and "photo_id" in ev:
                a.photos.setdefault(str(ev["photo_id"]), t)
            elif topic.endswith("/agent/photo_ack") and "photo_id" in ev:
                a.acks.setdefault(str(ev["photo_id"]), float(ev.get("latency_s", math.nan)))
        elif schema == "skynet.UavState" or topic.endswith("/state"):
            try:
                st = decode_logged(messages.UavState, data)
            except messages.WireError:
                continue
            if not site_hint:
                with contextlib.suppress(Exception):
                    site_hint.append(keys.parse(topic).site)
            if st.uav_id == uid:
                # its autopilot's telemetry only on its own state key; (seq, t_ns): a
                # restarted agent counts seq from 1 again
                if _state_key_uav(topic) == uid:
                    a.own_states.setdefault((st.seq, st.t_ns), (st.t_ns, st.pos_enu_m))
            else:
                a.mesh_latency_ms.append((t - st.t_ns) / 1e6)


def _state_key_uav(topic: str) -> int | None:
    """The UAV whose own state topic ``topic`` is (its autopilot's telemetry: ``/uavN/state``,
    or the state key in older logs), None for another topic (a neighbour's)."""
    parts = topic.split("/")
    if len(parts) == 3 and parts[0] == "" and parts[2] == "state" and parts[1].startswith("uav"):
        with contextlib.suppress(ValueError):
            return int(parts[1][3:])
    try:
        k = keys.parse(topic)
    except keys.KeyExprError:
        return None
    return k.uav_id if k.kind == "state" else None


def _read_time_scale(run: Run) -> None:
    """flight.time_scale of the agents' configs (they share one); 1 without any."""
    cfg = run.run_dir / "config"
    for f in sorted(cfg.glob("agent-uav*.toml")) if cfg.is_dir() else []:
        with contextlib.suppress(Exception):
            ts = float(tomllib.loads(f.read_text()).get("flight", {}).get("time_scale", 1.0))
            if math.isfinite(ts) and ts > 0:
                run.time_scale = ts
                return


def _read_sim_truth(run: Run, files: list[pathlib.Path]) -> None:
    """/sitl/truth of each logs/sitl-uavN.mcap, converted to the site's ENU
    frame, and the simulation's clock t_sim_s at each sample."""
    if run.mission is None:
        run.missing.append("logs/sitl-uav*.mcap: no mission, so no site origin to place the truth in")
        return
    origin = frames.Origin.from_seq(run.mission.site.origin)
    for f in files:
        uid = _uid_of(f.name)
        if uid is None:
            continue
        rows: list[tuple[int, tuple[float, float, float]]] = []
        clock: list[tuple[int, float]] = []
        for topic, _schema, t, data in iter_mcap(f):
            if not topic.endswith("/sitl/truth"):
                continue
            with contextlib.suppress(Exception):
                ev = json.loads(data)
                rows.append((t, (float(ev["lat_deg"]), float(ev["lon_deg"]), float(ev["alt_m"]))))
                if "t_sim_s" in ev:
                    clock.append((t, float(ev["t_sim_s"])))
        if clock:
            run.sim_clock[uid] = sorted(clock)
        if rows:
            geo = np.array([r[1] for r in rows], float)
            enu = np.atleast_2d(frames.geodetic_to_enu(geo[:, 0], geo[:, 1], geo[:, 2], origin))
            run.sim_truth[uid] = [(t, tuple(float(x) for x in p)) for (t, _), p in zip(rows, enu)]


def _read_rcu_logs(run: Run, files: list[pathlib.Path]) -> set[str]:
    """Camera poses of the Photo requests the RCU logged; the ids of the photos it acked as stored."""
    acked: set[str] = set()
    for f in files:
        for topic, schema, _t, data in iter_mcap(f):
            if schema == "skynet.Photo":
                with contextlib.suppress(Exception):
                    ph = decode_logged(messages.Photo, data)
                    run.photo_poses.setdefault(ph.photo_id, dataclasses.replace(ph, jpeg=b""))
            elif schema == "skynet.PhotoAck":
                with contextlib.suppress(Exception):
                    ack = decode_logged(messages.PhotoAck, data)
                    if ack.stored:
                        acked.add(ack.photo_id)
    return acked


def _store_count(store: pathlib.Path, run: Run) -> int | None:
    """Photos in the RCU store (rcu.intake's index.sqlite), None without
    one; the store's camera poses replace those read from the RCU log."""
    if not (store / "index.sqlite").exists():
        return None
    try:
        with PhotoStore(store) as ps:
            for rec in ps.records():
                run.photo_poses[rec.photo_id] = rec
            return int(ps.count())
    except Exception as exc:  # noqa: BLE001 - a damaged index: fall back to the RCU log
        run.missing.append(f"rcu/index.sqlite unreadable: {exc}")
        return None


def _read_detections(run: Run, store: pathlib.Path) -> None:
    """The RCU's indexed detections, merged across photos."""
    try:
        run.found = read_detections(store)
    except Exception as exc:  # noqa: BLE001 - a damaged index is reported, not fatal
        run.missing.append(f"rcu/detections.sqlite unreadable: {exc}")
    if not (store / "detections.sqlite").exists():
        run.missing.append("rcu/detections.sqlite: no detections indexed")
    run.merged = merge(run.found)


def _read_truth(run: Run) -> None:
    gt = run.run_dir / "world" / "ground_truth.json"
    if gt.exists():
        try:
            run.truth = load_truth(gt)
        except (ValueError, KeyError) as exc:
            run.missing.append(f"world/ground_truth.json unreadable: {exc}")
    else:
        run.missing.append("world/ground_truth.json: no ground truth (recall and precision unknown)")
