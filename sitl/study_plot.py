"""PNG figures of the attitude study (:mod:`sitl.study`), like the thesis's Fig. 3.3-3.17."""

from __future__ import annotations

import pathlib

import matplotlib
import numpy as np

from sitl.control.attitude import ControllerKind
from sitl.study import AXES, SCENARIOS, STEP_DEG

matplotlib.use("Agg")   # files only, no display; must precede pyplot's import
import matplotlib.pyplot as plt  # noqa: E402


def plot_study(traces: dict, out_dir) -> list:
    """PNG figures like Fig. 3.3-3.17: per scenario, angles and rates of all controllers; torques;
    adaptive gains. Returns the written paths."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    scenarios = sorted({sc for sc, _ in traces}, key=SCENARIOS.index)
    kinds = [k for k in (str(c) for c in ControllerKind) if any(kk == k for _, kk in traces)]
    for sc in scenarios:
        fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
        for kind in kinds:
            tr = traces[(sc, kind)]
            for i in range(3):
                axes[0, i].plot(tr.t_s, np.degrees(tr.att_rad[:, i]), label=kind)
                axes[1, i].plot(tr.t_s, np.degrees(tr.rates_radps[:, i]), label=kind)
        for i, axis in enumerate(AXES):
            axes[0, i].axhline(STEP_DEG[i], color="k", lw=0.6, ls="--")
            axes[0, i].set_title(f"{axis} angle (deg)")
            axes[1, i].set_title(f"{'pqr'[i].upper()} body rate (deg/s)")
            axes[1, i].set_xlabel("t (s)")
        axes[0, 0].legend(loc="best", fontsize=8)
        fig.suptitle(f"Attitude step response, {sc} (cf. Fig. 3.3, 3.5, 3.6, 3.14-3.16)")
        fig.tight_layout()
        p = out / f"attitude_{sc}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)
        fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        for kind in kinds:
            tr = traces[(sc, kind)]
            for i in range(3):
                axes[i].plot(tr.t_s, tr.torque_nm[:, i], label=kind, lw=0.7)
        for i, axis in enumerate(AXES):
            axes[i].set_ylabel(f"u_{axis} (N m)")
            axes[i].set_xlim(0, 1.0)
        axes[-1].set_xlabel("t (s)")
        axes[0].legend(loc="best", fontsize=8)
        fig.suptitle(f"Control torques, {sc}, first second (cf. Fig. 3.4, 3.9, 3.13)")
        fig.tight_layout()
        p = out / f"torque_{sc}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)
    fig, axes = plt.subplots(2, 3, figsize=(13, 6), sharex=True)
    for j, kind in enumerate(("adtsm", "aqcsm")):
        for i, axis in enumerate(AXES):
            for sc in scenarios:
                if (sc, kind) in traces:
                    axes[j, i].plot(traces[(sc, kind)].t_s, traces[(sc, kind)].gains[:, i], label=sc, lw=0.8)
            axes[j, i].set_title(f"{kind} alpha_{i + 1} ({axis})")
        axes[j, 0].legend(fontsize=8)
    for i in range(3):
        axes[1, i].set_xlabel("t (s)")
    fig.suptitle("Adaptive gains (cf. Fig. 3.7; AdTSM band 2.001-2.12 of Table 3.4)")
    fig.tight_layout()
    p = out / "adaptive_gains.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    paths.append(p)
    return paths
