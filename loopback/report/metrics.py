"""The numbers of a run: separation, obstacle clearance, link groups, defect scores, :func:`summarise`.

Times are UTC ns unless named ``_s``; positions in the site's ENU frame (m).
"""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np

from rcu.detect import CameraPose, score, visible
from skynet import messages
from skynet.site import Site

from .read import Run, load_run

#: The common time grid the UAVs' tracks are interpolated onto (Hz), and the
#: longest gap between two samples of a track bridged by interpolation (s).
GRID_RATE_HZ = 10.0
MAX_TRACK_GAP_S = 1.0
#: Percentiles reported for latencies.
LATENCY_PERCENTILES = (50, 99)
RCU_NODE = "rcu"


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
