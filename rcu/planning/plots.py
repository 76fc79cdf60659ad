"""PNG plots of a plan: top view, 3-D view, convergence (like Fig. 5.6). matplotlib (Agg)."""

from __future__ import annotations

import pathlib
from collections.abc import Mapping, Sequence

import matplotlib
import numpy as np

matplotlib.use("Agg")   # files only, never a window: before pyplot is imported

import matplotlib.pyplot as plt  # noqa: E402

from skynet.mission import Mission
from skynet.plan import Plan

_COLORS = ("tab:red", "tab:green", "tab:blue", "tab:orange", "tab:purple", "tab:brown")


def top_view(m: Mission, plan: Plan, path: pathlib.Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 9))
    lo, hi = m.bounds
    ax.add_patch(plt.Rectangle(lo[:2], *(hi - lo)[:2], fill=False, ls=":", color="grey"))
    for o in m.obstacles:
        ax.add_patch(plt.Circle(o.center, o.radius, color="dimgrey", alpha=0.6))
        ax.annotate(o.name, o.center, fontsize=7, ha="center", va="center", color="white")
    if m.inspection:
        for s in m.inspection.surface:
            poly = np.array(s.polygon)
            ax.plot(poly[:, 0], poly[:, 1], color="gold", lw=3, solid_capstyle="butt")
    c = plan.centroid
    ax.plot(c[:, 1], c[:, 2], "k--", lw=1.2, label="centroid")
    ax.plot(plan.waypoints[:, 0], plan.waypoints[:, 1], "k.", ms=5)
    for u, col in zip(plan.uavs, _COLORS):
        ax.plot(u.samples[:, 1], u.samples[:, 2], color=col, lw=1, label=f"UAV {u.uav_id}")
        if len(u.transfer):
            ax.plot(u.transfer[:, 1], u.transfer[:, 2], color=col, lw=0.8, ls=":")
            ax.plot(*u.transfer[0, 1:3], marker="^", color=col)
        for tr in u.triggers:
            ax.plot(*tr.pos_enu_m[:2], marker="x", color=col, ms=4)
    for r in plan.iwps:
        ax.plot(*r.position[:2], marker="*", color="magenta", ms=14, ls="none")
        ax.annotate(f"IWP {r.shape}", r.position[:2], xytext=(6, 6), textcoords="offset points", color="magenta")
    ax.plot(*m.start[:2], "go", ms=8, label="start")
    ax.plot(*m.target[:2], "rs", ms=8, label="target")
    ax.set_aspect("equal")
    # Zoom to the flown region (paths, take-off) plus a margin, within the site.
    pts = np.vstack([c[:, 1:3]] + [u.samples[:, 1:3] for u in plan.uavs] +
                    [u.transfer[:, 1:3] for u in plan.uavs if len(u.transfer)])
    pad = 15.0
    x0, y0 = np.maximum(pts.min(axis=0) - pad, lo[:2])
    x1, y1 = np.minimum(pts.max(axis=0) + pad, hi[:2])
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ok = "feasible" if plan.feasible else "INFEASIBLE"
    ax.set_title(f"{plan.mission_id}: {plan.algorithm}, J = {plan.costs['J']:.2f} ({ok})")
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def view_3d(m: Mission, plan: Plan, path: pathlib.Path) -> None:
    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    th = np.linspace(0, 2 * np.pi, 24)
    for o in m.obstacles:
        z = np.array([0.0, o.height])
        X = o.center[0] + o.radius * np.cos(th)[None, :] * np.ones((2, 1))
        Y = o.center[1] + o.radius * np.sin(th)[None, :] * np.ones((2, 1))
        ax.plot_surface(X, Y, z[:, None] * np.ones((1, len(th))), color="grey", alpha=0.35, linewidth=0)
    c = plan.centroid
    ax.plot(c[:, 1], c[:, 2], c[:, 3], "k--", lw=1)
    for u, col in zip(plan.uavs, _COLORS):
        ax.plot(u.samples[:, 1], u.samples[:, 2], u.samples[:, 3], color=col, lw=1, label=f"UAV {u.uav_id}")
        if len(u.transfer):
            ax.plot(u.transfer[:, 1], u.transfer[:, 2], u.transfer[:, 3], color=col, lw=0.8, ls=":")
    for r in plan.iwps:
        ax.scatter(*r.position, marker="*", color="magenta", s=120)
    lo, hi = m.bounds
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("up (m)")
    ax.set_title(f"{plan.mission_id}: UAV trajectories")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def convergence(histories: Mapping[str, Sequence[float]], path: pathlib.Path, title: str = "") -> None:
    """Best cost vs iteration for one or more algorithms (Fig. 5.6)."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    lo, hi = np.inf, 0.0
    for name, h in histories.items():
        h = np.asarray(h, float)
        h = np.where(np.isfinite(h), h, np.nan)
        ax.plot(np.arange(len(h)), h, label=name)
        if np.isfinite(h).any():
            lo, hi = min(lo, np.nanmin(h)), max(hi, np.nanmax(h))
    ax.set_xlabel("iteration")
    ax.set_ylabel("best cost J")
    if lo > 0 and hi / lo > 20:      # log only when the costs span decades
        ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title or "convergence")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(m: Mission, plan: Plan, out: pathlib.Path) -> list[pathlib.Path]:
    """top.png, 3d.png, convergence.png in ``out``; returns the paths."""
    files = [out / "top.png", out / "3d.png", out / "convergence.png"]
    top_view(m, plan, files[0])
    view_3d(m, plan, files[1])
    convergence({plan.algorithm: plan.history}, files[2], f"{plan.mission_id}: convergence")
    return files
