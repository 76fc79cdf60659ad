"""The PNG plots of the mission report (matplotlib, Agg backend).

Each plot function takes the :class:`loopback.report.read.Run` and the
output directory and returns (PNG file name relative to it, or None; a note
for the page, e.g. what is missing). :data:`PLOTS` lists them in page order.
Positions in site ENU (m); times in seconds from the run's first logged
sample.
"""

from __future__ import annotations

import math
import pathlib
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")  # files only, no display: before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.path import Path as MplPath  # noqa: E402

from skynet.pinhole import pixel_rays, quat_xyzw_to_matrix  # noqa: E402

from .metrics import (  # noqa: E402
    FORMATION_SOURCE,
    GRID_RATE_HZ,
    flight_metrics,
    pair_distances,
    uav_rcu_links,
    uav_uav_links,
)
from .read import Run  # noqa: E402

#: The thesis's link delays (Fig. 4.10, section 4.4.5): mean, std in ms.
THESIS_UAV_UAV_MS = (6.4, 3.6)
THESIS_UAV_RCU_MS = (32.6, 20.2)
#: Resolution of the PNGs (dots per inch).
PNG_DPI = 110
#: Side of the grid cells on an inspected face whose coverage by footprints is counted (m).
COVERAGE_CELL_M = 0.02
#: A defect this close to a face's plane (m) is drawn on that face.
ON_FACE_M = 0.3
#: A ray whose direction has a component toward the face's normal below this does not hit it.
FACING_MIN = 1e-6

_COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]
_PHASE_COLORS = {"preflight": "#bbbbbb", "takeoff": "#8fbbd9", "initialise": "#f2c14e", "formation": "#5aa05a",
                 "hold": "#e07b39", "land": "#6c8ebf", "done": "#444444", "abort": "#c0392b"}


def _color(uid: int) -> str:
    return _COLORS[(uid - 1) % len(_COLORS)]


def _save(fig: Any, out: pathlib.Path, name: str) -> str:
    fig.savefig(out / name, dpi=PNG_DPI, bbox_inches="tight")
    plt.close(fig)
    return name


def _t_s(run: Run, t_ns: Any) -> np.ndarray:
    t0 = run.t0_ns() or 0
    return (np.asarray(t_ns, float) - t0) / 1e9


def _obstacles_top(ax: Any, run: Run) -> None:
    if run.mission is None:
        return
    for o in run.mission.obstacles:
        ax.add_patch(plt.Circle(tuple(o.center), o.radius, color="#999999", alpha=0.5, lw=0))
        ax.annotate(o.name, tuple(o.center), fontsize=7, ha="center", va="center")
    insp = run.mission.inspection
    for s in (insp.surface if insp else ()):
        poly = np.asarray(s.polygon, float)
        ax.plot(poly[:, 0], poly[:, 1], color="#8b4513", lw=2.5)


# --------------------------------------------------------------------------- paths


def plot_paths_top(run: Run, out: pathlib.Path) -> tuple[str | None, str | None]:
    tracks = run.tracks()
    if run.plan is None and not tracks:
        return None, "neither a plan nor flown states"
    fig, ax = plt.subplots(figsize=(8, 8))
    _obstacles_top(ax, run)
    if run.plan is not None:
        c = run.plan.centroid
        ax.plot(c[:, 1], c[:, 2], color="k", lw=0.8, ls=":", label="planned centroid")
        for u in run.plan.uavs:
            ax.plot(u.samples[:, 1], u.samples[:, 2], color=_color(u.uav_id), ls="--", lw=1,
                    label=f"uav{u.uav_id} planned")
            if len(u.transfer):
                ax.plot(u.transfer[:, 1], u.transfer[:, 2], color=_color(u.uav_id), ls=":", lw=1)
        for k, r in enumerate(run.plan.iwps):
            ax.plot(r.position[0], r.position[1], "D", color="m", ms=7, label="IWP" if k == 0 else None)
            ax.annotate(r.shape, r.position[:2], fontsize=7, xytext=(5, 5), textcoords="offset points")
    for uid, tr in tracks.items():
        ax.plot(tr.pos_enu_m[:, 0], tr.pos_enu_m[:, 1], color=_color(uid), lw=1.6, label=f"uav{uid} flown")
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    note = None if tracks else "no flown states in the agent logs: planned paths only"
    return _save(fig, out, "paths_top.png"), note


def plot_paths_3d(run: Run, out: pathlib.Path) -> tuple[str | None, str | None]:
    tracks = run.tracks()
    if run.plan is None and not tracks:
        return None, "neither a plan nor flown states"
    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    if run.mission is not None:
        th = np.linspace(0, 2 * math.pi, 24)
        for o in run.mission.obstacles:
            x = o.center[0] + o.radius * np.cos(th)
            y = o.center[1] + o.radius * np.sin(th)
            for z in (0.0, o.height):
                ax.plot(x, y, np.full_like(x, z), color="#999999", lw=0.6)
            for k in range(0, 24, 6):
                ax.plot([x[k], x[k]], [y[k], y[k]], [0, o.height], color="#999999", lw=0.6)
    if run.plan is not None:
        for u in run.plan.uavs:
            ax.plot(u.samples[:, 1], u.samples[:, 2], u.samples[:, 3], color=_color(u.uav_id), ls="--", lw=1,
                    label=f"uav{u.uav_id} planned")
    for uid, tr in tracks.items():
        p = tr.pos_enu_m
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=_color(uid), lw=1.6, label=f"uav{uid} flown")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("up (m)")
    ax.legend(fontsize=7)
    return _save(fig, out, "paths_3d.png"), None


# --------------------------------------------------------------------------- formation


def plot_formation_error(run: Run, out: pathlib.Path) -> tuple[str | None, str | None]:
    """Each member's shape error (metrics.flight_metrics, solid) and its keeper's own err_m (dotted)."""
    fm = flight_metrics(run)
    if (fm is None or not fm.n_samples) and not any(a.keeper for a in run.agents.values()):
        return None, "no instant with every UAV in FORMATION and no /agent/keeper events"
    fig, ax = plt.subplots(figsize=(10, 4))
    if fm is not None and fm.n_samples:
        t = _t_s(run, fm.t_ns)
        for n, uid in enumerate(fm.uav_ids):
            # NaN where the grid skips an instant outside FORMATION, so the line breaks there
            e = np.where(np.diff(fm.t_ns, prepend=fm.t_ns[0]) > 2e9 / GRID_RATE_HZ, np.nan, fm.shape_m[:, n])
            ax.plot(t, e, color=_color(uid), lw=1.2, label=f"uav{uid} shape error")
    for uid, a in sorted(run.agents.items()):
        if a.keeper:
            k = np.array(sorted(a.keeper), float)
            ax.plot(_t_s(run, k[:, 0]), k[:, 1], color=_color(uid), lw=0.8, ls=":", label=f"uav{uid} keeper err_m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("error (m)")
    ax.set_title(f"shape error from the {FORMATION_SOURCE.get(run.track_source, 'no positions')}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    note = None if fm is not None and fm.n_samples else "no instant with every UAV in FORMATION: keeper err_m only"
    return _save(fig, out, "formation_error.png"), note


def plot_separation(run: Run, out: pathlib.Path) -> tuple[str | None, str | None]:
    grid, dists = pair_distances(run)
    if not dists:
        return None, "fewer than two UAVs with states: no inter-UAV distances"
    fig, ax = plt.subplots(figsize=(10, 4))
    t = _t_s(run, grid)
    for (a, b), d in dists.items():
        ax.plot(t, d, lw=1, label=f"uav{a}-uav{b} (min {np.nanmin(d):.2f} m)")
    if run.r_q_m is not None:
        ax.axhline(2 * run.r_q_m, color="r", ls="--", label=f"2 r_Q = {2 * run.r_q_m:.2f} m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance (m)")
    ax.set_title(f"inter-UAV distance, from the {run.track_source}", fontsize=10)
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, out, "separation.png"), None


def plot_phases(run: Run, out: pathlib.Path) -> tuple[str | None, str | None]:
    if not any(a.phases for a in run.agents.values()):
        return None, "no /agent/phase events"
    ids = sorted(run.agents)
    t_end = max(max([p[0] for p in a.phases] + [k[0] for k in a.keeper] +
                    [s[0] for s in a.own_states.values()] or [0]) for a in run.agents.values())
    fig, ax = plt.subplots(figsize=(10, 1.2 + 0.6 * len(ids)))
    seen: set[str] = set()
    for row, uid in enumerate(ids):
        ph = sorted(run.agents[uid].phases)
        for i, (t, _old, new, _why) in enumerate(ph):
            t1 = ph[i + 1][0] if i + 1 < len(ph) else t_end
            x0, x1 = _t_s(run, [t, t1])
            ax.barh(row, max(x1 - x0, 0.05), left=x0, color=_PHASE_COLORS.get(new, "#cccccc"),
                    label=new if new not in seen else None, edgecolor="none")
            seen.add(new)
        # reconfigurations: the plan's IWP phases [t1, t4] are path progress s; the
        # keeper's s(t) maps them onto this UAV's clock
        k = np.array(run.agents[uid].keeper, float)
        if run.plan is not None and len(k) > 1:
            for r in run.plan.iwps:
                ts = [np.interp(x, k[:, 2], k[:, 0], left=np.nan, right=np.nan) for x in (r.t[0], r.t[3])]
                if all(np.isfinite(ts)):
                    a, b = _t_s(run, ts)
                    ax.plot([a, b], [row + 0.42, row + 0.42], color="m", lw=3,
                            label="reconfiguration (IWP)" if "iwp" not in seen else None)
                    ax.plot([a], [row + 0.42], "D", color="m", ms=5)
                    seen.add("iwp")
    ax.set_yticks(range(len(ids)), [f"uav{u}" for u in ids])
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7, ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.35 if len(ids) < 3 else -0.25))
    note = None
    if run.plan is not None and run.plan.iwps and "iwp" not in seen:
        note = f"the plan has {len(run.plan.iwps)} IWPs, not reached in FORMATION by any agent's log"
    return _save(fig, out, "phases.png"), note


# --------------------------------------------------------------------------- links


def plot_links(run: Run, out: pathlib.Path) -> tuple[str | None, str | None]:
    """Delay and jitter histograms, UAV-UAV and UAV-RCU, like Fig. 4.10."""
    groups = {"UAV⇄UAV": uav_uav_links(run), "UAV⇄RCU": uav_rcu_links(run)}
    if not any(groups.values()):
        return None, "no LinkReports in the gateway log"
    thesis = {"UAV⇄UAV": THESIS_UAV_UAV_MS, "UAV⇄RCU": THESIS_UAV_RCU_MS}
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for col, (name, reps) in enumerate(groups.items()):
        for row, (field, label) in enumerate((("delay_ms", "delay (RTT/2, ms)"), ("jitter_ms", "jitter (std, ms)"))):
            ax = axes[row, col]
            v = np.array([getattr(r, field) for r in reps], float)
            if v.size == 0:
                ax.text(0.5, 0.5, f"no {name} reports", ha="center", transform=ax.transAxes)
                ax.set_axis_off()
                continue
            ax.hist(v, bins=min(40, max(5, v.size // 3)), color="#4c72b0", alpha=0.8,
                    label=f"ours: {v.mean():.1f} ± {v.std():.1f} ms (n={v.size})")
            m, s = thesis[name]
            if field == "delay_ms":
                ax.axvline(m, color="r", ls="--", label=f"thesis: {m} ± {s} ms")
                ax.axvspan(max(0.0, m - s), m + s, color="r", alpha=0.08)
            else:  # the thesis's ± is the delay's standard deviation: our jitter
                ax.axvline(s, color="r", ls="--", label=f"thesis delay std: {s} ms")
            ax.set_title(f"{name} {field.split('_')[0]}", fontsize=10)
            ax.set_xlabel(label)
            ax.set_ylabel("reports")
            ax.legend(fontsize=8)
    fig.tight_layout()
    note = None if groups["UAV⇄RCU"] else "no UAV⇄RCU link reports (is the RCU's link monitor running?)"
    return _save(fig, out, "links.png"), note


# --------------------------------------------------------------------------- coverage


def _surface_frame(s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    poly = np.asarray(s.polygon, float)
    n = np.asarray(s.normal, float)
    n = n / np.linalg.norm(n)
    up = np.array([0.0, 0.0, 1.0]) - n[2] * n      # "up the face", unless the face is horizontal
    if np.linalg.norm(up) < 1e-6:
        u = poly[1] - poly[0]
        u = u / np.linalg.norm(u)
        return poly[0], u, np.cross(n, u), n
    v = up / np.linalg.norm(up)
    return poly[0], np.cross(v, n), v, n


def _footprint(photo: Any, origin: np.ndarray, u: np.ndarray, v: np.ndarray, n: np.ndarray) -> np.ndarray | None:
    """The photo's image corners cast onto the surface's plane, in its (u, v) m; None if it looks away."""
    w, h = photo.width, photo.height
    rays = pixel_rays(quat_xyzw_to_matrix(photo.cam_quat_xyzw), photo.intrinsics,
                      np.array([0.0, w, w, 0.0]), np.array([0.0, 0.0, h, h]))
    c = np.asarray(photo.cam_pos_enu_m, float)
    den = rays @ n
    if np.any(den >= -FACING_MIN):   # a corner ray parallel to or away from the face
        return None
    t = ((origin - c) @ n) / den
    pts = c + t[:, None] * rays
    return np.stack([(pts - origin) @ u, (pts - origin) @ v], axis=1)


def plot_coverage(run: Run, out: pathlib.Path) -> tuple[str | None, str | None]:
    insp = run.mission.inspection if run.mission is not None else None
    surfaces = list(insp.surface) if insp else []
    poses = list(run.photo_poses.values())
    if not surfaces:
        return _coverage_triggers(run, out)
    fig, axes = plt.subplots(1, len(surfaces), figsize=(4 * len(surfaces), 5), squeeze=False)
    notes = []
    for ax, s in zip(axes[0], surfaces):
        o, u, v, n = _surface_frame(s)
        poly = np.asarray(s.polygon, float)
        puv = np.stack([(poly - o) @ u, (poly - o) @ v], axis=1)
        ax.fill(puv[:, 0], puv[:, 1], color="#dddddd", label="surface")
        # coverage: fraction of a grid of COVERAGE_CELL_M cells on the face inside at least one footprint
        lo, hi = puv.min(0), puv.max(0)
        gu, gv = np.meshgrid(np.arange(lo[0], hi[0], COVERAGE_CELL_M), np.arange(lo[1], hi[1], COVERAGE_CELL_M))
        pts = np.stack([gu.ravel(), gv.ravel()], 1)
        inside = MplPath(puv).contains_points(pts)
        covered = np.zeros(len(pts), bool)
        k = 0
        for ph in poses:
            fp = _footprint(ph, o, u, v, n)
            if fp is None or not _overlaps(fp, lo, hi):
                continue
            covered |= MplPath(fp).contains_points(pts)
            ax.fill(fp[:, 0], fp[:, 1], color=_color(ph.uav_id), alpha=0.12, lw=0.6, ec=_color(ph.uav_id))
            k += 1
        frac = float(covered[inside].mean()) if inside.any() else 0.0
        n_trig = 0
        for uav in (run.plan.uavs if run.plan is not None else ()):
            for tr in uav.triggers:               # where each planned photo's optical axis meets the face
                if tr.surface != s.name:
                    continue
                d = np.array([math.cos(tr.pitch_rad) * math.cos(tr.yaw_rad),
                              math.cos(tr.pitch_rad) * math.sin(tr.yaw_rad), math.sin(tr.pitch_rad)])
                den = float(d @ n)
                if den >= -FACING_MIN:
                    continue
                hit = np.asarray(tr.pos_enu_m, float) + float((o - np.asarray(tr.pos_enu_m)) @ n) / den * d
                ax.plot((hit - o) @ u, (hit - o) @ v, "+", color=_color(uav.uav_id), ms=9, mew=1.5,
                        label="planned trigger" if n_trig == 0 else None)
                n_trig += 1
        for t in (run.truth or ()):
            p = np.asarray(t.pos_enu_m, float)
            if abs((p - o) @ n) < ON_FACE_M:
                ax.plot((p - o) @ u, (p - o) @ v, "x", color="k", ms=6)
        for m in run.merged:
            p = np.asarray(m.pos_enu_m, float)
            if abs((p - o) @ n) < ON_FACE_M:
                ax.plot((p - o) @ u, (p - o) @ v, "o", mfc="none", color="r", ms=8)
        ax.set_title(f"{s.name}\n{k} photos, {100 * frac:.0f} % covered", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(lo[0] - 1, hi[0] + 1)
        ax.set_ylim(lo[1] - 1, hi[1] + 1)
        ax.set_xlabel("along the face (m)")
        notes.append(f"{s.name}: {100 * frac:.0f} %")
    axes[0][0].set_ylabel("up the face (m)")
    fig.suptitle("camera footprints (filled), planned triggers (+), true defects (x), defects found (o)",
                 fontsize=10)
    note = "coverage " + "; ".join(notes)
    if not poses:
        note = "no photo poses in the RCU log: no footprints. " + note
    return _save(fig, out, "coverage.png"), note


def _overlaps(fp: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    return bool(np.all(fp.max(0) >= lo) and np.all(fp.min(0) <= hi))


def _coverage_triggers(run: Run, out: pathlib.Path) -> tuple[str | None, str | None]:
    """Without inspection surfaces: trigger points and camera positions in a top view."""
    poses = list(run.photo_poses.values())
    if run.plan is None and not poses:
        return None, "no inspection surfaces, no plan triggers and no photo poses"
    fig, ax = plt.subplots(figsize=(7, 7))
    _obstacles_top(ax, run)
    if run.plan is not None:
        for u in run.plan.uavs:
            if u.triggers:
                p = np.array([t.pos_enu_m for t in u.triggers])
                ax.plot(p[:, 0], p[:, 1], "+", color=_color(u.uav_id), label=f"uav{u.uav_id} planned triggers")
    for ph in poses:
        ax.plot(ph.cam_pos_enu_m[0], ph.cam_pos_enu_m[1], ".", color=_color(ph.uav_id))
    ax.set_aspect("equal")
    ax.legend(fontsize=7)
    return _save(fig, out, "coverage.png"), "no inspection surfaces in the mission: trigger points only"


#: (section title, intro text, function) in page order.
PLOTS = (
    ("Planned vs flown paths (top view)", "Planned per-UAV trajectories (dashed) and the flown positions "
     "(solid: the simulation's truth when every UAV has one, else the UavStates the agents sent; see "
     "separation_source); obstacles in grey, inspected surfaces in brown, IWPs as diamonds.", plot_paths_top),
    ("Planned vs flown paths (3D)", "The same in 3D, obstacles as cylinders.", plot_paths_3d),
    ("Formation error", "Solid: each UAV's shape error while every UAV is in FORMATION, the plan's shape at "
     "the shared plan time fitted over translation and yaw to the flown positions (formation_source). "
     "Dotted: each agent's own distance from its reference (/agent/keeper err_m), which it slows when lagging.",
     plot_formation_error),
    ("Inter-UAV distances", "Pairwise distances of the flown positions (separation_source) on a common 10 Hz "
     "grid, against 2 r_Q.", plot_separation),
    ("Phase timeline", "Mission phases per UAV; the plan's reconfigurations [t1, t4] placed with each agent's "
     "path progress.", plot_phases),
    ("Link delay and jitter", "Histograms of the link monitor's reports (delay = RTT/2, jitter = std), "
     "UAV⇄UAV and UAV⇄RCU, against the thesis's Fig. 4.10.", plot_links),
    ("Photo coverage", "Camera footprints of the photos the RCU received, cast onto each inspected surface.",
     plot_coverage),
)
