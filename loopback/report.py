"""The mission report of a run directory (``skynet report RUN_DIR``).

Layout read (written by ``skynet loopback``; every piece is optional)::

    RUN_DIR/plan/plan.json               the plan (skynet.plan.Plan)
    RUN_DIR/plan/mission.toml            the mission (else RUN_DIR/rcu/mission.toml, the RCU's
                                         copy, or RUN_DIR/config/rcu.toml's mission_file)
    RUN_DIR/logs/agent-uavN-*.mcap       per agent (a restarted agent writes another file)
    RUN_DIR/logs/sitl-uavN.mcap          the built-in SITL's ground truth (/sitl/truth, sitl/truth.py):
                                         when every flown UAV has one, separation, clearance and the
                                         flown paths come from it instead of the agents' own states
    RUN_DIR/logs/gateway*.mcap           LinkReports on skynet/{site}/link/report/{a}/{b}
    RUN_DIR/logs/rcu*.mcap               photo requests (camera poses) and replies
    RUN_DIR/rcu/                         the RCU store: index.sqlite (photos), detections.sqlite
    RUN_DIR/world/ground_truth.json      the synthetic defects (sitl/world.py)

:func:`load_run` reads it all into a :class:`Run`; :func:`summarise` turns
that into the numbers ``skynet loopback --json`` prints; :func:`write_report`
writes ``RUN_DIR/report/index.html`` with the PNGs of loopback/report_plots.py
beside it. What is missing is listed on the page (``Run.missing``), never
fatal. Times are UTC ns (MCAP log_time) unless named ``_s``; positions in
the site's ENU frame (m).
"""

from __future__ import annotations

import dataclasses
import html
import json
import math
import pathlib
import re
from typing import Any

import numpy as np

from skynet import keys, messages
from skynet.mcaplog import read_messages

#: The thesis's link delays (Fig. 4.10, section 4.4.5): mean, std in ms.
THESIS_UAV_UAV_MS = (6.4, 3.6)
THESIS_UAV_RCU_MS = (32.6, 20.2)


class ReportError(RuntimeError):
    """The run directory does not exist (everything else is reported as missing)."""


# --------------------------------------------------------------------------- reading MCAP


# A tolerant MCAP reader lives in the shared core; re-exported under its old name.
iter_mcap = read_messages


# --------------------------------------------------------------------------- the run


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
            return "simulation truth"
        return "agents' own states" if any(a.own_states for a in self.agents.values()) else None

    def tracks(self) -> dict[int, Track]:
        """Each UAV's positions over time: the simulation's truth when there
        is one for every UAV (an agent starved of CPU publishes stale states
        stamped late, which would show the formation closer than it flew),
        else the states each agent published."""
        if self.track_source == "simulation truth":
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


def _read_agent(path: pathlib.Path, uid: int, a: AgentLog, site_hint: list[str]) -> None:
    for topic, schema, t, data in iter_mcap(path):
        if schema == "skynet.Event":
            try:
                ev = json.loads(data)
            except ValueError:
                continue
            if topic == "/agent/keeper":
                a.keeper.append((t, float(ev.get("err_m", math.nan)), float(ev.get("s", math.nan))))
            elif topic == "/agent/phase":
                a.phases.append((t, str(ev.get("old", "")), str(ev.get("new", "")), str(ev.get("reason", ""))))
            elif topic == "/agent/stall":
                a.stalls.append(float(ev.get("late_s", math.nan)))
            elif topic == "/agent/photo" and "photo_id" in ev:
                a.photos.setdefault(str(ev["photo_id"]), t)
            elif topic == "/agent/photo_ack" and "photo_id" in ev:
                a.acks.setdefault(str(ev["photo_id"]), float(ev.get("latency_s", math.nan)))
        elif schema == "skynet.UavState" or topic.endswith("/state"):
            try:
                st = messages.UavState.decode(data)
            except messages.WireError:
                continue
            if not site_hint:
                with _suppress():
                    site_hint.append(keys.parse(topic).site)
            if st.uav_id == uid:
                # (seq, t_ns): a restarted agent counts seq from 1 again
                a.own_states.setdefault((st.seq, st.t_ns), (st.t_ns, st.pos_enu_m))
            else:
                a.mesh_latency_ms.append((t - st.t_ns) / 1e6)


class _suppress:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> bool:
        return exc[0] is not None and issubclass(exc[0], Exception)  # type: ignore[arg-type]


def _uid_of(name: str) -> int | None:
    # agent-uav12-20261212T....mcap, sitl-uav12.mcap
    m = re.match(r"[a-z]+-uav(\d+)", name)
    return int(m.group(1)) if m else None


def load_run(run_dir: str | pathlib.Path, mission_file: str | pathlib.Path | None = None) -> Run:
    """Read what there is of a run directory (see the module docstring)."""
    rd = pathlib.Path(run_dir)
    if not rd.is_dir():
        raise ReportError(f"{rd}: not a directory")
    run = Run(rd)
    # plan and mission
    for p in (rd / "plan" / "plan.json", rd / "rcu" / "plan.json"):
        if p.exists():
            try:
                from skynet.plan import Plan

                run.plan = Plan.from_json(p.read_text())
                break
            except (ValueError, KeyError, TypeError) as exc:
                run.missing.append(f"{p.relative_to(rd)} unreadable: {exc}")
    if run.plan is None:
        run.missing.append("plan/plan.json: no plan (planned paths, IWPs and trigger points not shown)")
    cands = [pathlib.Path(mission_file)] if mission_file else []
    cands += [rd / "plan" / "mission.toml", rd / "rcu" / "mission.toml"]
    cfg = rd / "config" / "rcu.toml"   # the loopback's RCU config names the mission file
    if cfg.exists():
        import tomllib

        with _suppress():
            mf = tomllib.loads(cfg.read_text()).get("mission_file")
            if mf:
                cands.append(pathlib.Path(mf))
    for p in cands:
        if p.exists():
            try:
                from skynet.mission import load_mission

                run.mission = load_mission(p)
                break
            except ValueError as exc:
                run.missing.append(f"{p}: {exc}")
    if run.mission is None:
        run.missing.append("mission file: none found (obstacles, r_Q and surfaces not known)")
    logs = rd / "logs"
    site_hint: list[str] = []
    agent_files = sorted(logs.glob("agent-uav*.mcap")) if logs.is_dir() else []
    for f in agent_files:
        uid = _uid_of(f.name)
        if uid is None:
            continue
        a = run.agents.setdefault(uid, AgentLog(uid))
        a.files.append(f.name)
        _read_agent(f, uid, a, site_hint)
    if not agent_files:
        run.missing.append("logs/agent-uav*.mcap: no agent logs (no flown paths, formation error, phases)")
    sitl_files = sorted(logs.glob("sitl-uav*.mcap")) if logs.is_dir() else []
    if sitl_files:
        _read_sim_truth(run, sitl_files)
    gw = sorted(logs.glob("gateway*.mcap")) if logs.is_dir() else []
    for f in gw:
        for topic, _schema, _t, data in iter_mcap(f):
            if "/link/report/" in topic:
                with _suppress():
                    run.links.append(messages.LinkReport.decode(data))
    if not gw:
        run.missing.append("logs/gateway.mcap: no gateway log (no link delay and jitter)")
    rcu_logs = sorted(logs.glob("rcu*.mcap")) if logs.is_dir() else []
    rcu_logs += sorted((rd / "rcu").glob("rcu*.mcap")) if (rd / "rcu").is_dir() else []
    acked: set[str] = set()
    for f in rcu_logs:
        for topic, schema, _t, data in iter_mcap(f):
            if schema == "skynet.Photo" and "/photo/" in topic:
                with _suppress():
                    ph = messages.Photo.decode(data)
                    run.photo_poses.setdefault(ph.photo_id, dataclasses.replace(ph, jpeg=b""))
            elif schema == "skynet.PhotoAck":
                with _suppress():
                    ack = messages.PhotoAck.decode(data)
                    if ack.stored:
                        acked.add(ack.photo_id)
    if not rcu_logs:
        run.missing.append("logs/rcu.mcap: no RCU log (camera poses for the coverage plot)")
    run.mcap_files = [str(f.relative_to(rd)) for f in [*agent_files, *gw, *rcu_logs, *sitl_files]]
    # the store
    store = rd / "rcu"
    run.photos_received = _store_count(store, run)
    if run.photos_received is None and rcu_logs:
        run.photos_received = len(acked)
    if run.photos_received is None:
        run.missing.append("rcu/: no RCU store (photos received unknown)")
    from rcu.detect import load_truth, merge
    from rcu.service import read_detections

    try:
        run.found = read_detections(store)
    except Exception as exc:  # noqa: BLE001 - a damaged index is reported, not fatal
        run.missing.append(f"rcu/detections.sqlite unreadable: {exc}")
    if not (store / "detections.sqlite").exists():
        run.missing.append("rcu/detections.sqlite: no detections indexed")
    run.merged = merge(run.found)
    gt = rd / "world" / "ground_truth.json"
    if gt.exists():
        try:
            run.truth = load_truth(gt)
        except (ValueError, KeyError) as exc:
            run.missing.append(f"world/ground_truth.json unreadable: {exc}")
    else:
        run.missing.append("world/ground_truth.json: no ground truth (recall and precision unknown)")
    return run


def _read_sim_truth(run: Run, files: list[pathlib.Path]) -> None:
    """/sitl/truth of each logs/sitl-uavN.mcap, converted to the site's ENU frame."""
    from skynet import frames

    if run.mission is None:
        run.missing.append("logs/sitl-uav*.mcap: no mission, so no site origin to place the truth in")
        return
    origin = frames.Origin.from_seq(run.mission.site.origin)
    for f in files:
        uid = _uid_of(f.name)
        if uid is None:
            continue
        rows: list[tuple[int, tuple[float, float, float]]] = []
        for topic, _schema, t, data in iter_mcap(f):
            if topic != "/sitl/truth":
                continue
            with _suppress():
                ev = json.loads(data)
                rows.append((t, (float(ev["lat_deg"]), float(ev["lon_deg"]), float(ev["alt_m"]))))
        if rows:
            geo = np.array([r[1] for r in rows], float)
            enu = np.atleast_2d(frames.geodetic_to_enu(geo[:, 0], geo[:, 1], geo[:, 2], origin))
            run.sim_truth[uid] = [(t, tuple(float(x) for x in p)) for (t, _), p in zip(rows, enu)]


def _store_count(store: pathlib.Path, run: Run) -> int | None:
    """Photos in the RCU store (rcu.intake's index.sqlite), None without
    one; the store's camera poses replace those read from the RCU log."""
    if not (store / "index.sqlite").exists():
        return None
    try:
        from rcu.intake import PhotoStore

        with PhotoStore(store) as ps:
            for rec in ps.records():
                run.photo_poses[rec.photo_id] = rec
            return int(ps.count())
    except Exception as exc:  # noqa: BLE001 - a damaged index: fall back to the RCU log
        run.missing.append(f"rcu/index.sqlite unreadable: {exc}")
        return None


# --------------------------------------------------------------------------- numbers


def _pct(values: list[float] | np.ndarray) -> dict[str, float] | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return {"p50": round(float(np.percentile(v, 50)), 3), "p99": round(float(np.percentile(v, 99)), 3)}


def aligned_positions(run: Run, rate_hz: float = 10.0, max_gap_s: float = 1.0
                      ) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """The UAVs' positions on one time grid (UTC ns, ``rate_hz``): linear
    interpolation of each track; NaN outside a track or across a gap longer
    than ``max_gap_s``."""
    tracks = run.tracks()
    if not tracks:
        return np.zeros(0, np.int64), {}
    t_lo = min(int(tr.t_ns[0]) for tr in tracks.values())
    t_hi = max(int(tr.t_ns[-1]) for tr in tracks.values())
    grid = np.arange(t_lo, t_hi + 1, int(1e9 / rate_hz), dtype=np.int64)
    out = {}
    for uid, tr in tracks.items():
        t = tr.t_ns.astype(float)
        p = np.stack([np.interp(grid.astype(float), t, tr.pos_enu_m[:, k], left=np.nan, right=np.nan)
                      for k in range(3)], axis=1)
        if len(t) > 1:
            j = np.clip(np.searchsorted(t, grid, side="right"), 1, len(t) - 1)
            gap = (t[j] - t[j - 1]) > max_gap_s * 1e9
            p[gap & (grid > t[0]) & (grid < t[-1])] = np.nan
        out[uid] = p
    return grid, out


def pair_distances(run: Run) -> tuple[np.ndarray, dict[tuple[int, int], np.ndarray]]:
    """Time grid (UTC ns) and the distance (m) of every UAV pair on it."""
    grid, pos = aligned_positions(run)
    ids = sorted(pos)
    return grid, {(a, b): np.linalg.norm(pos[a] - pos[b], axis=1)
                  for i, a in enumerate(ids) for b in ids[i + 1:]}


def obstacle_clearance(pos_enu_m: np.ndarray, obstacles: Any, r_q_m: float) -> np.ndarray:
    """Per position: the distance (m) from the UAV's hull (radius ``r_q_m``)
    to the nearest obstacle cylinder (solid, from the ground to its height);
    negative means overlap."""
    p = np.asarray(pos_enu_m, float).reshape(-1, 3)
    best = np.full(len(p), np.inf)
    for o in obstacles:
        dxy = np.linalg.norm(p[:, :2] - np.asarray(o.center, float), axis=1) - float(o.radius)
        dz = p[:, 2] - float(o.height)
        d = np.where(dz <= 0, dxy, np.hypot(np.maximum(dxy, 0.0), dz))  # above the top: to its rim
        best = np.minimum(best, d)
    return best - r_q_m


def _is_uav(name: str) -> bool:
    return name.startswith("uav") and name[3:].isdigit()


def uav_uav_links(run: Run) -> list[messages.LinkReport]:
    """LinkReports between two UAVs (with at least one probe echoed)."""
    return [r for r in run.links if _is_uav(r.a) and _is_uav(r.b) and r.n > 0]


def uav_rcu_links(run: Run) -> list[messages.LinkReport]:
    """LinkReports between a UAV and the RCU, either direction."""
    return [r for r in run.links if r.n > 0 and {r.a, r.b} & {"rcu"} and (_is_uav(r.a) or _is_uav(r.b))]


def score_defects(run: Run) -> Any:
    """rcu.detect.Score of the merged defects against the truth, or None."""
    if run.truth is None:
        return None
    from rcu.detect import score

    return score(run.merged, run.truth)


def visible_truth(run: Run) -> list[Any] | None:
    """The true defects inside at least one received photo and not hidden
    (rcu.detect.visible): the ones the detector could have found. None
    without truth, mission or photo poses."""
    if run.truth is None or run.mission is None or not run.photo_poses:
        return None
    from rcu.detect import CameraPose, visible
    from skynet.site import Site

    poses = [CameraPose.of(p) for p in run.photo_poses.values()]
    return visible(run.truth, poses, Site.from_mission(run.mission))


def summarise(run_dir: str | pathlib.Path, run: Run | None = None) -> dict[str, Any]:
    """The numbers of a run (None where the run directory cannot tell):

    * ``formation_rms_m``, ``formation_max_m``: RMS and maximum of the
      agents' formation error (``/agent/keeper`` err_m, in FORMATION);
    * ``min_separation_m``: smallest distance between two UAVs, from their
      tracks (:meth:`Run.tracks`: the SITL's truth, else their own
      UavStates) interpolated onto a 10 Hz grid; ``separation_ok`` is
      min_separation >= 2 r_Q; ``separation_source`` names the tracks used
      (also for the clearance);
    * ``min_obstacle_clearance_m``: smallest hull-to-obstacle distance
      (states vs the mission's cylinders, minus r_Q); ``clearance_ok`` >= 0;
    * ``photos_captured`` (distinct photo ids of ``/agent/photo`` events),
      ``photos_received`` (photos in the RCU store; the RCU log's stored
      acks if the store has no index);
    * ``defects_truth``, ``defects_found`` (merged across photos),
      ``recall``, ``precision`` (rcu.detect.score against every true
      defect); ``defects_visible`` (true defects inside a received photo
      and not occluded, rcu.detect.visible) and ``recall_visible``
      against those;
    * ``mesh_latency_ms`` {p50, p99}: a UavState's sender time t_ns against
      the receiving agent's log time (same host clock in the loopback);
    * ``rcu_latency_ms`` {p50, p99} and ``rcu_latency_source``: the link
      monitor's UAV-RCU delay (RTT/2) when the gateway logged LinkReports
      with the RCU, else the agents' photo ack latency (send to ack);
    * ``agent_stalls`` {count, worst_s}: control ticks the agents ran late
      by more than agent.service.STALL_REPORT_S (event loop starved);
    * ``mcap_files``: the MCAP files read (relative to RUN_DIR).
    """
    run = run or load_run(run_dir)
    out: dict[str, Any] = {}
    err = np.array([k[1] for a in run.agents.values() for k in a.keeper], float)
    err = err[np.isfinite(err)]
    out["formation_rms_m"] = round(float(np.sqrt(np.mean(err ** 2))), 4) if err.size else None
    out["formation_max_m"] = round(float(err.max()), 4) if err.size else None
    _, dists = pair_distances(run)
    mins = [float(np.nanmin(d)) for d in dists.values() if np.isfinite(d).any()]
    out["min_separation_m"] = round(min(mins), 4) if mins else None
    r_q = run.r_q_m
    out["r_q_m"] = r_q
    out["separation_ok"] = (out["min_separation_m"] >= 2 * r_q
                            if out["min_separation_m"] is not None and r_q is not None else None)
    out["separation_source"] = run.track_source
    tracks = run.tracks()
    if tracks and run.mission is not None and run.mission.obstacles:
        allpos = np.concatenate([tr.pos_enu_m for tr in tracks.values()])
        out["min_obstacle_clearance_m"] = round(float(obstacle_clearance(allpos, run.mission.obstacles,
                                                                         r_q or 0.0).min()), 4)
        out["clearance_ok"] = out["min_obstacle_clearance_m"] >= 0.0
    else:
        out["min_obstacle_clearance_m"] = None
        out["clearance_ok"] = None
    out["photos_captured"] = len({p for a in run.agents.values() for p in a.photos})
    out["photos_received"] = run.photos_received
    sc = score_defects(run)
    out["defects_truth"] = len(run.truth) if run.truth is not None else None
    out["defects_found"] = len(run.merged)
    out["recall"] = round(sc.recall, 4) if sc is not None else None
    out["precision"] = round(sc.precision, 4) if sc is not None else None
    vis = visible_truth(run)
    out["defects_visible"] = len(vis) if vis is not None else None
    if vis is not None:
        from rcu.detect import score

        out["recall_visible"] = round(score(run.merged, vis).recall, 4)
    else:
        out["recall_visible"] = None
    out["mesh_latency_ms"] = _pct([x for a in run.agents.values() for x in a.mesh_latency_ms])
    rcu_links = [r.delay_ms for r in uav_rcu_links(run)]
    if rcu_links:
        out["rcu_latency_ms"], out["rcu_latency_source"] = _pct(rcu_links), "link monitor delay (RTT/2)"
    else:
        acks = [1e3 * v for a in run.agents.values() for v in a.acks.values()]
        out["rcu_latency_ms"] = _pct(acks)
        out["rcu_latency_source"] = "photo ack latency (send to durable-store ack)" if acks else None
    stalls = [x for a in run.agents.values() for x in a.stalls]
    out["agent_stalls"] = {"count": len(stalls), "worst_s": round(max(stalls), 3) if stalls else 0.0}
    out["mcap_files"] = list(run.mcap_files)
    return out


# --------------------------------------------------------------------------- HTML


_CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{margin-top:1.6em;border-bottom:1px solid #ccc}table{border-collapse:collapse}
td,th{border:1px solid #ccc;padding:3px 8px;font-size:.9em}th{background:#f3f3f3}
img{max-width:100%;border:1px solid #eee}.miss{color:#a40}.ok{color:#070}.bad{color:#b00}"""


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list):
        return f"{len(v)} files"
    return str(v)


def _defect_table(run: Run) -> str:
    sc = score_defects(run)
    rows = ["<tr><th>truth id</th><th>kind</th><th>true ENU (m)</th><th>size (m)</th>"
            "<th>found ENU (m)</th><th>found kind</th><th>distance (m)</th><th>photos</th></tr>"]
    vec = lambda p: "(" + ", ".join(f"{x:.2f}" for x in p) + ")"  # noqa: E731
    if sc is None:
        for m in run.merged:
            rows.append(f"<tr><td>—</td><td>—</td><td>—</td><td>{m.size_m:.2f}</td><td>{vec(m.pos_enu_m)}</td>"
                        f"<td>{html.escape(m.kind)}</td><td>—</td><td>{len(m.photo_ids)}</td></tr>")
        return "<table>" + "".join(rows) + "</table>"
    by_truth = {i: (j, d) for i, j, d in sc.matches}
    for i, t in enumerate(run.truth):
        kind = getattr(t.kind, "value", t.kind)
        if i in by_truth:
            j, d = by_truth[i]
            m = run.merged[j]
            rows.append(f"<tr><td>{t.id}</td><td>{kind}</td><td>{vec(t.pos_enu_m)}</td><td>{t.size_m:.2f}</td>"
                        f"<td>{vec(m.pos_enu_m)}</td><td>{html.escape(m.kind)}</td>"
                        f"<td class=ok>{d:.3f}</td><td>{len(m.photo_ids)}</td></tr>")
        else:
            rows.append(f"<tr><td>{t.id}</td><td>{kind}</td><td>{vec(t.pos_enu_m)}</td><td>{t.size_m:.2f}</td>"
                        "<td class=bad>not found</td><td></td><td></td><td></td></tr>")
    matched = {j for _, j, _ in sc.matches}
    for j, m in enumerate(run.merged):
        if j not in matched:
            rows.append(f"<tr><td class=bad>false positive</td><td></td><td></td><td>{m.size_m:.2f}</td>"
                        f"<td>{vec(m.pos_enu_m)}</td><td>{html.escape(m.kind)}</td><td></td>"
                        f"<td>{len(m.photo_ids)}</td></tr>")
    return (f"<p>{sc.true_positives} of {sc.n_truth} true defects found (recall {sc.recall:.2f}); "
            f"{sc.true_positives} of {sc.n_found} found defects are real (precision {sc.precision:.2f}). "
            "A match is the same kind within 0.15 m + half the true size (rcu.detect.score).</p>"
            "<table>" + "".join(rows) + "</table>")


def _uav_table(run: Run) -> str:
    """Per UAV: log files, states, formation samples, photos captured and acknowledged, last phase."""
    if not run.agents:
        return ""
    rows = ["<h2>Per UAV</h2><table><tr><th>UAV</th><th>log files</th><th>own states</th>"
            "<th>keeper samples</th><th>RMS error (m)</th><th>photos captured</th><th>photos acked</th>"
            "<th>ack latency p50 (ms)</th><th>stalls (worst, s)</th><th>last phase</th></tr>"]
    for uid, a in sorted(run.agents.items()):
        err = np.array([k[1] for k in a.keeper], float)
        rms = f"{math.sqrt(float(np.nanmean(err ** 2))):.3f}" if err.size else "—"
        lat = _pct([1e3 * v for v in a.acks.values()])
        last = max(a.phases)[2] if a.phases else "—"
        rows.append(f"<tr><td>uav{uid}</td><td>{len(a.files)}</td><td>{len(a.own_states)}</td>"
                    f"<td>{len(a.keeper)}</td><td>{rms}</td><td>{len(a.photos)}</td><td>{len(a.acks)}</td>"
                    f"<td>{lat['p50'] if lat else '—'}</td>"
                    f"<td>{len(a.stalls)}{f' ({max(a.stalls):.2f})' if a.stalls else ''}</td>"
                    f"<td>{html.escape(last)}</td></tr>")
    return "".join(rows) + "</table>"


def write_report(run_dir: str | pathlib.Path, out_dir: str | pathlib.Path | None = None,
                 mission_file: str | pathlib.Path | None = None) -> pathlib.Path:
    """Write ``index.html`` and its PNGs into ``out_dir`` (default
    RUN_DIR/report); returns the index path."""
    from . import report_plots as rp

    run = load_run(run_dir, mission_file)
    out = pathlib.Path(out_dir) if out_dir else run.run_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(run_dir, run)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    for old in out.glob("*.png"):   # a plot that fails now must not show an old run's picture
        old.unlink()
    sections: list[tuple[str, str, str | None, str]] = []  # title, intro, png, note
    for title, intro, fn in rp.PLOTS:
        try:
            png, note = fn(run, out)
        except Exception as exc:  # noqa: BLE001 - one broken plot must not lose the report
            png, note = None, f"plot failed: {type(exc).__name__}: {exc}"
        sections.append((title, intro, png, note))
    name = run.plan.mission_id if run.plan is not None else (run.mission.id if run.mission else run.run_dir.name)
    parts = [f"<!doctype html><html><head><meta charset=utf-8><title>SkyNet report {html.escape(name)}</title>"
             f"<style>{_CSS}</style></head><body><h1>SkyNet mission report: {html.escape(name)}</h1>",
             f"<p>Run directory <code>{html.escape(str(run.run_dir))}</code>; "
             f"{len(run.agents)} UAV logs, {len(run.mcap_files)} MCAP files.</p>",
             "<h2>Summary</h2><table>"]
    parts += [f"<tr><th>{html.escape(k)}</th><td>{html.escape(_fmt(v))}</td></tr>" for k, v in summary.items()]
    parts.append("</table>")
    if run.missing:
        parts.append("<h2>Missing from this run</h2><ul>"
                     + "".join(f"<li class=miss>{html.escape(m)}</li>" for m in run.missing) + "</ul>")
    for title, intro, png, note in sections:
        parts.append(f"<h2>{html.escape(title)}</h2><p>{html.escape(intro)}</p>")
        if png:
            parts.append(f'<p><img src="{html.escape(png)}" alt="{html.escape(title)}"></p>')
        if note:
            parts.append(f"<p class=miss>{html.escape(note)}</p>")
    parts.append(_uav_table(run))
    parts.append("<h2>Defects found against the ground truth</h2>")
    parts.append(_defect_table(run) if (run.merged or run.truth) else
                 "<p class=miss>No defects found and no ground truth.</p>")
    parts.append("</body></html>")
    index = out / "index.html"
    index.write_text("\n".join(parts))
    return index
