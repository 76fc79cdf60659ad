"""The numbers of a run: formation shape, tracking and lag (flight.py), separation, obstacle
clearance, link groups, defect scores, :func:`summarise`.

Times are UTC ns unless named ``_s``; positions in the site's ENU frame (m).
"""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np

from rcu.detect import CameraPose, score, visible
from skynet import messages
from skynet.site import Site

from .flight import FlightMetrics, evaluate, interp_on, step_on
from .read import SOURCE_OWN_STATES, SOURCE_SIM_TRUTH, Run, load_run

#: The common time grid the UAVs' tracks are interpolated onto (Hz), and the
#: longest gap between two samples of a track bridged by interpolation (s).
GRID_RATE_HZ = 10.0
MAX_TRACK_GAP_S = 1.0
#: Percentiles reported for latencies.
LATENCY_PERCENTILES = (50, 99)
RCU_NODE = "rcu"
#: ``formation_source``: the positions the formation is judged on, by the tracks used
#: (Run.track_source): the simulation's truth, else each autopilot's telemetry as its
#: agent published it on its own state key.
FORMATION_SOURCE = {SOURCE_SIM_TRUTH: "simulation truth", SOURCE_OWN_STATES: "autopilot telemetry"}


def percentiles(values: list[float] | np.ndarray) -> dict[str, float] | None:
    """{"p50", "p99"} of the finite values (rounded to 3 decimals), None without any."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return {f"p{q}": round(float(np.percentile(v, q)), 3) for q in LATENCY_PERCENTILES}


def aligned_positions(run: Run, rate_hz: float = GRID_RATE_HZ, max_gap_s: float = MAX_TRACK_GAP_S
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
    return grid, {uid: interp_on(grid, tr.t_ns, tr.pos_enu_m, max_gap_s) for uid, tr in tracks.items()}


def flight_metrics(run: Run) -> FlightMetrics | None:
    """Shape error, tracking error and lag (flight.py) of the UAVs that flew
    (a track, an agent log and a slot in the plan), judged on their tracks
    (:meth:`Run.tracks`: the simulation's truth, else the autopilots'
    telemetry) on the 10 Hz grid of :func:`aligned_positions`. Each member's
    plan time is its keeper's ``s`` and its phase its ``/agent/phase``
    events, over wall time; the world's clock is the simulations' t_sim_s,
    else wall time times the agents' time_scale. None without a plan or a
    track."""
    if run.plan is None:
        return None
    grid, pos = aligned_positions(run)
    ids = tuple(u for u in sorted(pos) if u in run.agents and u in run.plan.uav_ids)
    if not ids or not len(grid):
        return None
    p = np.stack([pos[u] for u in ids], axis=1)
    s = np.full((len(grid), len(ids)), np.nan)
    in_formation = np.zeros((len(grid), len(ids)), bool)
    for n, u in enumerate(ids):
        a = run.agents[u]
        k = np.array(sorted((t, sv) for t, _err, sv in a.keeper), float).reshape(-1, 2)
        if len(k):
            s[:, n] = interp_on(grid, k[:, 0], k[:, 1], MAX_TRACK_GAP_S)
        ph = sorted(a.phases)
        in_formation[:, n] = step_on(grid, [x[0] for x in ph], [x[2] == messages.Phase.FORMATION.value for x in ph])
    clocks = run.sim_clock if run.track_source == SOURCE_SIM_TRUTH else {}
    if all(len(clocks.get(u, ())) > 1 for u in ids):
        clock = np.stack([interp_on(grid, [c[0] for c in clocks[u]], [c[1] for c in clocks[u]], MAX_TRACK_GAP_S)
                          for u in ids], axis=1)
    else:
        clock = np.repeat(((grid - grid[0]) / 1e9 * run.time_scale)[:, None], len(ids), axis=1)
    return evaluate(grid, p, s, in_formation, clock, run.plan, ids)


def _rms_max(values: np.ndarray) -> tuple[float | None, float | None]:
    """RMS and maximum of the finite values (rounded to 4 decimals), (None, None) without any."""
    v = np.asarray(values, float).ravel()
    v = v[np.isfinite(v)]
    if not v.size:
        return None, None
    return round(float(np.sqrt(np.mean(v ** 2))), 4), round(float(v.max()), 4)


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


def _phase_at(run: Run, uav_id: int, t_ns: int) -> str | None:
    """The phase UAV ``uav_id``'s agent had logged entering by ``t_ns`` (UTC ns), None if unknown."""
    a = run.agents.get(uav_id)
    if a is None:
        return None
    entered = [new for t, _old, new, _why in a.phases if t <= t_ns]
    return entered[-1] if entered else None


def _is_uav(name: str) -> bool:
    return name.startswith("uav") and name[3:].isdigit()


def uav_uav_links(run: Run) -> list[messages.LinkReport]:
    """LinkReports between two UAVs (with at least one probe echoed)."""
    return [r for r in run.links if _is_uav(r.a) and _is_uav(r.b) and r.n > 0]


def uav_rcu_links(run: Run) -> list[messages.LinkReport]:
    """LinkReports between a UAV and the RCU, either direction."""
    return [r for r in run.links if r.n > 0 and {r.a, r.b} & {RCU_NODE} and (_is_uav(r.a) or _is_uav(r.b))]


def score_defects(run: Run) -> Any:
    """rcu.detect.Score of the merged defects against the truth, or None."""
    if run.truth is None:
        return None
    return score(run.merged, run.truth)


def visible_truth(run: Run) -> list[Any] | None:
    """The true defects inside at least one received photo and not hidden
    (rcu.detect.visible): the ones the detector could have found. None
    without truth, mission or photo poses."""
    if run.truth is None or run.mission is None or not run.photo_poses:
        return None
    poses = [CameraPose.of(p) for p in run.photo_poses.values()]
    return visible(run.truth, poses, Site.from_mission(run.mission))


def summarise(run_dir: str | pathlib.Path, run: Run | None = None) -> dict[str, Any]:
    """The numbers of a run (None where the run directory cannot tell):

    * ``formation_rms_m``, ``formation_max_m``: the formation's shape
      error: at each 10 Hz instant with every member in FORMATION, the
      plan's shape at the shared plan time fitted to the members' positions
      over translation and yaw; RMS and maximum over members and instants of
      each member's residual (flight.py);
    * ``tracking_rms_m``, ``tracking_max_m``: the members' centroid against
      the plan's at the shared plan time, same instants;
    * ``lag_s``: at the last of those instants, the time elapsed since the
      first (the world's clock, in plan seconds) minus the plan time gained
      since; positive = behind the plan;
    * ``formation_source``: the positions these are judged on, "simulation
      truth" (the SITLs' truth logs) or "autopilot telemetry" (each agent's
      own UavState on its own state key, e.g. ``--autopilot external``);
      ``formation_samples`` the number of instants;
    * ``keeper_rms_m``, ``keeper_max_m``: RMS and maximum of the agents' own
      formation error (``/agent/keeper`` err_m: the distance to a reference
      the keeper slows when its vehicle lags, so not a measure of the flight);
    * ``min_separation_m``: smallest distance between two UAVs, from their
      tracks (:meth:`Run.tracks`: the SITL's truth, else their own
      UavStates) interpolated onto a 10 Hz grid; ``separation_ok`` is
      min_separation >= 2 r_Q; ``min_separation_pair`` the two UAV ids and
      ``min_separation_at_s`` when (s since the first sample of the tracks),
      ``min_separation_phases`` the two agents' phases then;
      ``separation_source`` names the tracks used (also for the clearance);
    * ``guard_actions`` {count, closest_m, pairs}: the times an agent's separation
      guard (agent/guard.py) started acting, the distance it measured then and
      the pairs;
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
    fm = flight_metrics(run)
    scored = fm is not None and fm.n_samples > 0
    out["formation_rms_m"], out["formation_max_m"] = _rms_max(fm.shape_m if scored else [])
    out["tracking_rms_m"], out["tracking_max_m"] = _rms_max(fm.tracking_m if scored else [])
    out["lag_s"] = round(float(fm.lag_s[-1]), 3) if scored else None
    out["formation_source"] = FORMATION_SOURCE.get(run.track_source)
    out["formation_samples"] = fm.n_samples if fm is not None else 0
    out["keeper_rms_m"], out["keeper_max_m"] = _rms_max([k[1] for a in run.agents.values() for k in a.keeper])
    grid, dists = pair_distances(run)
    mins = {pair: float(np.nanmin(d)) for pair, d in dists.items() if np.isfinite(d).any()}
    out["min_separation_m"] = round(min(mins.values()), 4) if mins else None
    closest = min(mins, key=mins.get) if mins else None
    out["min_separation_pair"] = list(closest) if closest else None
    out["min_separation_at_s"] = (round(float(grid[int(np.nanargmin(dists[closest]))] - grid[0]) / 1e9, 2)
                                  if closest else None)
    out["min_separation_phases"] = ([_phase_at(run, m, int(grid[int(np.nanargmin(dists[closest]))])) for m in closest]
                                    if closest else None)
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
    acts = [(uid, g) for uid, a in run.agents.items() for g in a.guard]
    out["guard_actions"] = {"count": len(acts),
                            "closest_m": round(min(g[2] for _, g in acts), 3) if acts else None,
                            "pairs": sorted({tuple(sorted((uid, g[1]))) for uid, g in acts})}
    out["photos_captured"] = len({p for a in run.agents.values() for p in a.photos})
    out["photos_received"] = run.photos_received
    sc = score_defects(run)
    out["defects_truth"] = len(run.truth) if run.truth is not None else None
    out["defects_found"] = len(run.merged)
    out["recall"] = round(sc.recall, 4) if sc is not None else None
    out["precision"] = round(sc.precision, 4) if sc is not None else None
    vis = visible_truth(run)
    out["defects_visible"] = len(vis) if vis is not None else None
    out["recall_visible"] = round(score(run.merged, vis).recall, 4) if vis is not None else None
    out["mesh_latency_ms"] = percentiles([x for a in run.agents.values() for x in a.mesh_latency_ms])
    rcu_links = [r.delay_ms for r in uav_rcu_links(run)]
    if rcu_links:
        out["rcu_latency_ms"], out["rcu_latency_source"] = percentiles(rcu_links), "link monitor delay (RTT/2)"
    else:
        acks = [1e3 * v for a in run.agents.values() for v in a.acks.values()]
        out["rcu_latency_ms"] = percentiles(acks)
        out["rcu_latency_source"] = "photo ack latency (send to durable-store ack)" if acks else None
    stalls = [x for a in run.agents.values() for x in a.stalls]
    out["agent_stalls"] = {"count": len(stalls), "worst_s": round(max(stalls), 3) if stalls else 0.0}
    out["mcap_files"] = list(run.mcap_files)
    return out
