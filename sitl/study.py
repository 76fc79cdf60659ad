"""The attitude study of thesis section 3.6: a step from level hover to (phi, theta, psi) =
(-10, 10, 45) deg for every controller in three scenarios, with settling time (2 % band), overshoot,
steady-state error, a chattering index and the range of the adaptive gains.

As in the thesis (3.6.1, and (3.11) "u_z is assumed to balance with the gravity"), the study integrates
the rotational dynamics alone, with the control torques applied directly (no motor lag or limit): the
0.5 N m yaw disturbance of 3.6.1 is larger than the yaw torque a Solo's propellers can produce
(c * sum F ~ 0.24 N m), so the full vehicle could not reproduce that scenario. The plant is the full
rotational model of :mod:`sitl.dynamics` (gyroscopic, propeller and friction torques); controllers see
the nominal parameters.

What we find against the thesis's claims (numbers: ``skynet attitude-study``):

* AdTSM settles roll and pitch in ~0.85 s, yaw in ~1.09 s: once on the manifold (3.18) the error decays as
  exp(-lambda t), so the 2 % band takes ln(50)/lambda = 0.84 s at lambda = 4.68 and 1.02 s at
  lambda_3 = 3.84 whatever the switching law; "within one second" holds for roll and pitch only.
* The AdTSM gain stays in [2.001, 2.12] as reported, but only yaw (|sigma|^3 > eps early on) adapts; roll
  and pitch sit at alpha_m. alpha_m = 2.001 > Xi_M / mu = 2 is what makes (3.49) hold for 0.5 N m.
* AQCSM settles roll/pitch within 2 s, yaw not (~2.8 s, ~20 % overshoot). Under the 0.5 N m disturbance the
  law (3.30) with eps = 0.7 lowers alpha whenever |sigma| < eps, so the loop rests near |sigma| = eps, an
  equilibrium that cannot hold the disturbance: AQCSM with Table 3.3 values diverges there.
* Sign-based laws are run with a boundary layer of alpha dt / I (0.05 rad/s at 5 kHz): a pure sign sampled
  at dt leaves a biased limit cycle (~1 deg at 1 kHz) on this relative-degree-one manifold.

Pure: :func:`simulate` and :func:`run_study` return arrays and dicts; :func:`sitl.study_plot.plot_study` writes PNGs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sitl.control.attitude import ControllerKind, SlidingGains, make_attitude_controller
from sitl.dynamics import PAYLOAD_MAX_KG, Plant, QuadParams, rk4_attitude_list, table_3_2_delta_inertia

STEP_DEG = (-10.0, 10.0, 45.0)     # thesis 3.6.1
DISTURBANCE_NM = 0.5               # thesis 3.6.1, on each axis
SCENARIOS = ("nominal", "disturbance", "parametric")
AXES = ("roll", "pitch", "yaw")
# 5 kHz: close to the continuous-time simulation of the thesis. The sign-based laws leave a discrete
# limit cycle of size ~alpha dt / I; at 5 kHz its boundary layer (0.05 rad/s) is small enough that the
# 2 % band (0.2 deg on roll) is reachable. The SITL flies the same laws at 400 Hz with a wider layer.
STUDY_DT_S = 2e-4


@dataclasses.dataclass(frozen=True, slots=True)
class Trace:
    """One simulated step response: time (s), attitude (rad, N x 3), body rates (rad/s), torques (N m),
    adaptive gains (N x 3, NaN for fixed-gain laws)."""

    t_s: np.ndarray
    att_rad: np.ndarray
    rates_radps: np.ndarray
    torque_nm: np.ndarray
    gains: np.ndarray


def scenario_params(name: str, nominal: QuadParams) -> tuple[QuadParams, tuple]:
    """Plant parameters and constant body-torque disturbance (N m) of a scenario."""
    if name == "nominal":
        return nominal, (0.0, 0.0, 0.0)
    if name == "disturbance":
        return nominal, (DISTURBANCE_NM,) * 3
    if name == "parametric":
        return nominal.with_payload(PAYLOAD_MAX_KG, table_3_2_delta_inertia(nominal)), (0.0, 0.0, 0.0)
    raise ValueError(f"unknown scenario {name!r}; expected one of {SCENARIOS}")


def simulate(kind: ControllerKind | str, scenario: str, duration_s: float = 3.0, dt_s: float = STUDY_DT_S,
             nominal: QuadParams | None = None, step_deg=STEP_DEG) -> Trace:
    """Step response of one controller in one scenario (control and integration at ``dt_s``)."""
    nominal = nominal or QuadParams()
    plant_params, dist = scenario_params(scenario, nominal)
    plant = Plant(plant_params)
    ctrl = make_attitude_controller(kind, nominal, SlidingGains.for_dt(dt_s))
    ref = tuple(math.radians(v) for v in step_deg)
    n = int(round(duration_s / dt_s)) + 1
    t = np.arange(n) * dt_s
    att = np.zeros((n, 3))
    rates = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    gains = np.full((n, 3), np.nan)
    s = [0.0] * 6
    for k in range(n):
        att[k], rates[k] = s[0:3], s[3:6]
        u = ctrl.update((s[0], s[1], s[2]), (s[3], s[4], s[5]), ref, dt_s)
        torque[k] = u
        g = ctrl.gains
        if g is not None:
            gains[k] = g
        s = rk4_attitude_list(s, u, dt_s, plant, dist)
    return Trace(t, att, rates, torque, gains)


def metrics(trace: Trace, step_deg=STEP_DEG, band: float = 0.02, tail_s: float = 0.5) -> dict:
    """Settling time (s, last entry into the +-band*step band), overshoot (% of the step), steady-state
    error (deg, mean |e| over the last ``tail_s``), chatter (RMS of d tau/dt over all axes, N m/s) and
    the adaptive-gain range [lo, hi] (None for fixed-gain laws)."""
    t = trace.t_s
    dt = float(t[1] - t[0])
    tail = t >= t[-1] - tail_s
    settling, overshoot, sse = {}, {}, {}
    for i, axis in enumerate(AXES):
        step = math.radians(step_deg[i])
        e = trace.att_rad[:, i] - step
        outside = np.nonzero(np.abs(e) > band * abs(step))[0]
        if outside.size == 0:
            settling[axis] = 0.0
        elif outside[-1] == len(t) - 1:
            settling[axis] = float("inf")
        else:
            settling[axis] = float(t[outside[-1] + 1])
        beyond = (trace.att_rad[:, i] - step) * math.copysign(1.0, step)
        overshoot[axis] = float(max(0.0, beyond.max()) / abs(step) * 100.0)
        sse[axis] = float(np.degrees(np.abs(e[tail]).mean()))
    dtau = np.diff(trace.torque_nm, axis=0) / dt
    chatter = float(np.sqrt(np.mean(dtau ** 2)))
    finite = trace.gains[np.isfinite(trace.gains)]
    gain_range = [float(finite.min()), float(finite.max())] if finite.size else None
    return {"settling_s": settling, "overshoot_pct": overshoot, "sse_deg": sse, "chatter": chatter,
            "gain_range": gain_range}


def run_study(controllers=tuple(ControllerKind), scenarios=SCENARIOS, duration_s: float = 3.0,
              dt_s: float = STUDY_DT_S) -> tuple[dict, dict]:
    """Every controller in every scenario. Returns (the ``--json`` object, {(scenario, kind): Trace})."""
    out: dict = {"scenarios": {}}
    traces = {}
    for sc in scenarios:
        out["scenarios"][sc] = {}
        for kind in controllers:
            tr = simulate(kind, sc, duration_s, dt_s)
            traces[(sc, str(ControllerKind(kind)))] = tr
            out["scenarios"][sc][str(ControllerKind(kind))] = metrics(tr)
    return out, traces


def format_table(result: dict) -> str:
    """A plain-text table of :func:`run_study`'s result."""
    head = (f"{'scenario':<12}{'ctrl':<7}{'Ts roll':>8}{'Ts pitch':>9}{'Ts yaw':>8}{'OS% r':>7}{'OS% p':>7}"
            f"{'OS% y':>7}{'sse r':>7}{'sse p':>7}{'sse y':>7}{'chatter':>10}  gains")
    lines = [head, "-" * len(head)]
    for sc, ctrls in result["scenarios"].items():
        for kind, m in ctrls.items():
            ts, os_, ss = m["settling_s"], m["overshoot_pct"], m["sse_deg"]
            gr = "-" if m["gain_range"] is None else f"{m['gain_range'][0]:.3f}..{m['gain_range'][1]:.3f}"
            lines.append(f"{sc:<12}{kind:<7}{ts['roll']:>8.3f}{ts['pitch']:>9.3f}{ts['yaw']:>8.3f}"
                         f"{os_['roll']:>7.2f}{os_['pitch']:>7.2f}{os_['yaw']:>7.2f}"
                         f"{ss['roll']:>7.3f}{ss['pitch']:>7.3f}{ss['yaw']:>7.3f}{m['chatter']:>10.1f}  {gr}")
    return "\n".join(lines)
