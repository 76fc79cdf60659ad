"""Real-time factor and CPU of `skynet sitl` (400 Hz physics), 1, 3 and 10 vehicles in separate processes.

Each vehicle is a real `skynet sitl` process with a pymavlink client that takes off and flies back and
forth (GUIDED position+velocity targets at 20 Hz, as an agent sends) with the messages an agent asks
for streamed at the agent's rates (agent.autopilot.mavlink.DEFAULT_RATES_HZ), and its ground-truth
log on (as in a loopback run). CPU is
read from /proc/PID/stat (user + system) over the measurement window; the RTF is simulated time
(time_boot_ms) over wall time. A baseline row measures the bare physics step in-process (numpy array API
vs the scalar hot path) so that the per-step cost can be compared with the whole process.

Numbers are noisy on a shared machine: run it twice and compare ratios, not absolute values.

    .venv/bin/python bench/sitl_rtf.py [--seconds 10] [--speedup 1] [--sizes 1,3,10]

Target: 10 vehicles in real time (RTF >= 0.98) under 60 % of one core together.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from agent.autopilot.mavlink import DEFAULT_RATES_HZ

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "_procs"))
import benchlib as B  # noqa: E402

cpu_s = B.proc_cpu_s


#: GUIDED targets per second, as an agent streams them (agent [autopilot] target_rate_hz)
TARGET_RATE_HZ = 20.0
#: The back-and-forth leg flown while measuring: m each way at m/s
LEG_M, LEG_SPEED_MPS = 20.0, 3.0
#: the CPU budget of 10 vehicles in real time together: a fraction of one core
TARGET_10_CPU = 0.60
#: "real time": simulated seconds per wall second at least this (a starved pacer falls behind)
REAL_TIME_RTF = 0.98


def start(instance: int, speedup: float, truth_dir: str | None = None):
    argv = [sys.executable, "-m", "skynet.cli", "sitl", "-I", str(instance), "--port", "0",
            "--speedup", str(speedup), "--ekf-delay", "2"]
    if truth_dir is not None:
        argv += ["--truth-log", os.path.join(truth_dir, f"truth-{instance}.mcap")]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    line = p.stdout.readline().strip()
    return p, int(line.rsplit(":", 1)[1])


def fly(port: int, sysid: int, out: dict, ready: threading.Event, stop: threading.Event) -> None:
    from pymavlink import mavutil
    m = mavutil.mavlink
    c = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255)
    c.wait_heartbeat(timeout=30)
    for mid, hz in DEFAULT_RATES_HZ.items():
        c.mav.command_long_send(sysid, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, int(1e6 / hz), 0, 0, 0, 0, 0)
    while True:
        s = c.recv_match(type="STATUSTEXT", blocking=True, timeout=60)
        if s is None or "using GPS" in s.text:
            break
    c.mav.set_mode_send(sysid, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    c.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
    c.mav.command_long_send(sysid, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    c.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
    c.mav.command_long_send(sysid, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 5)
    c.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
    ready.set()
    t0 = next_target = time.monotonic()
    mask = 0b0000_1100_0000_0000  # position + velocity, no acceleration, no yaw
    while not stop.is_set():
        now = time.monotonic()
        if now >= next_target:
            next_target += 1.0 / TARGET_RATE_HZ
            # back and forth along north at LEG_SPEED_MPS, 5 m up (NED)
            phase = ((now - t0) * LEG_SPEED_MPS) % (2 * LEG_M)
            north, vn = (phase, LEG_SPEED_MPS) if phase < LEG_M else (2 * LEG_M - phase, -LEG_SPEED_MPS)
            c.mav.set_position_target_local_ned_send(0, sysid, 1, m.MAV_FRAME_LOCAL_NED, mask,
                                                     north, 0, -5, vn, 0, 0, 0, 0, 0, 0, 0)
        g = c.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.02)
        if g is not None:
            out["t_boot_ms"] = g.time_boot_ms
            out["wall"] = time.monotonic()
            out["alt_m"] = g.relative_alt / 1000
    c.close()


def run(n: int, seconds: float, speedup: float, base_instance: int, truth_dir: str | None = None) -> dict:
    procs = [start(base_instance + i, speedup, truth_dir) for i in range(n)]
    outs = [dict() for _ in procs]
    readies = [threading.Event() for _ in procs]
    stop = threading.Event()
    threads = [threading.Thread(target=fly, args=(port, base_instance + i + 1, outs[i], readies[i], stop), daemon=True)
               for i, (_, port) in enumerate(procs)]
    for t in threads:
        t.start()
    for r in readies:
        r.wait(120)
    time.sleep(4.0)  # let the takeoff finish and the legs start so the loops are all active
    c0 = [cpu_s(p.pid) for p, _ in procs]
    s0 = [(o.get("t_boot_ms", 0), o.get("wall", time.monotonic())) for o in outs]
    w0 = time.monotonic()
    time.sleep(seconds)
    w1 = time.monotonic()
    c1 = [cpu_s(p.pid) for p, _ in procs]
    s1 = [(o.get("t_boot_ms", 0), o.get("wall", w1)) for o in outs]
    stop.set()
    for t in threads:
        t.join(5)
    for p, _ in procs:
        p.terminate()
        p.wait(10)
    cpu = [(b - a) / (w1 - w0) for a, b in zip(c0, c1)]
    rtf = [((b[0] - a[0]) / 1000) / max(b[1] - a[1], 1e-9) for a, b in zip(s0, s1)]
    return {"n": n, "cpu_per_vehicle": float(np.mean(cpu)), "cpu_total": float(np.sum(cpu)),
            "rtf": float(np.mean(rtf)), "rtf_min": float(np.min(rtf)),
            "alt": [o.get("alt_m", float("nan")) for o in outs]}


def numpy_rk4_step(s, cmd, dt, p, inertia, inertia_inv):
    """The same model written the obvious numpy way (small-array ops), for comparison only."""
    from sitl import dynamics as dyn

    def deriv(s):
        att, w, f = s[6:9], s[9:12], s[12:16]
        r = dyn.rotation(att)
        acc = r[:, 2] * f.sum() / p.mass_kg - np.array([0, 0, p.g_mps2]) - (
            p.drag_lin_kgps + p.drag_quad_kgpm * np.linalg.norm(s[3:6])) * s[3:6] / p.mass_kg
        tau = dyn.body_torques(f, p) - np.cross(w, inertia @ w) - np.asarray(p.aero_friction) * w * np.abs(w)
        om = np.sqrt(np.maximum(f, 0) / p.thrust_coeff)
        om_r = -om[0] + om[1] - om[2] + om[3]
        tau = tau + p.rotor_inertia_kgm2 * om_r * np.array([w[1], -w[0], 0.0])
        return np.concatenate([s[3:6], acc, dyn.euler_rates(att, w), inertia_inv @ tau, (cmd - f) / p.motor_tau_s])

    k1 = deriv(s)
    k2 = deriv(s + 0.5 * dt * k1)
    k3 = deriv(s + 0.5 * dt * k2)
    k4 = deriv(s + dt * k3)
    return s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def step_baseline() -> tuple[float, float, float, float]:
    from sitl import dynamics as dyn
    from sitl.sim import GpsGrade, Sim, SimConfig
    p = dyn.QuadParams()
    pl = dyn.Plant(p)
    s = dyn.hover_state(p, (0, 0, 10))
    cmd = np.full(4, p.hover_thrust_n / 4)
    n = 4000
    t = time.perf_counter()
    for _ in range(n):
        s = dyn.step(s, cmd, 1 / 400, p, plant=pl)
    numpy_us = (time.perf_counter() - t) / n * 1e6
    inertia = p.inertia()
    inertia_inv = np.linalg.inv(inertia)
    s2 = dyn.hover_state(p, (0, 0, 10))
    t = time.perf_counter()
    for _ in range(n):
        s2 = numpy_rk4_step(s2, cmd, 1 / 400, p, inertia, inertia_inv)
    vector_us = (time.perf_counter() - t) / n * 1e6
    sl = list(map(float, s))
    cl = list(map(float, cmd))
    t = time.perf_counter()
    for _ in range(n):
        sl = dyn.rk4_step_list(sl, cl, 1 / 400, pl)
    list_us = (time.perf_counter() - t) / n * 1e6
    sim = Sim(SimConfig(gps=GpsGrade.RTK), np.random.default_rng(0))
    sim.arm()
    sim.start_flying()
    sim.shaper.set_position((0, 0, 5))
    t = time.perf_counter()
    for _ in range(n):
        sim.step()
    sim_us = (time.perf_counter() - t) / n * 1e6
    return vector_us, numpy_us, list_us, sim_us


def flying_second_cpu_s(reps: int = 5) -> float:
    """CPU seconds (min over ``reps``) of one simulated second of a flying vehicle in process: 400
    physics steps in 8-step slices, a new GUIDED target, and the agent's streams built and packed
    at the agent's rates plus 20 truth-log conversions to WGS84 (the pacer and sockets excluded)."""
    from pymavlink.dialects.v20 import ardupilotmega as M

    from sitl.mavlink.telemetry import Telemetry
    from sitl.sim import SimConfig
    from sitl.vehicle import Vehicle, VehicleConfig
    from skynet.frames import Origin
    v = Vehicle(VehicleConfig(sysid=1, home=Origin(-33.87, 151.19, 3.0), ekf_delay_s=0.5), SimConfig(),
                np.random.default_rng(0))
    v.advance(1.0)
    v.set_mode(4)
    v.arm()
    v.takeoff(5.0)
    v.advance(5.0)
    tel, enc = Telemetry(v, time.time()), M.MAVLink(None, 1, 1)
    best = float("inf")
    for k in range(reps):
        t = time.process_time()
        v.set_target((10.0 * (k % 2), 5.0, 6.0), (1.0, 0.5, 0.0))
        for _ in range(50):
            v.advance(8 / 400)
        for mid, hz in DEFAULT_RATES_HZ.items():
            for _ in range(int(round(hz))):
                msg = tel.build(mid)
                if msg is not None:
                    msg.pack(enc)
        for _ in range(20):
            tel.geodetic(v.sim.nav_pos_enu_m())
        best = min(best, time.process_time() - t)
    return best


def load_line() -> str:
    """The machine's load while measuring (it is shared): 1-minute load average over the cores."""
    return f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="measurement window per run (wall s)")
    ap.add_argument("--speedup", type=float, default=1.0, help="speedup of the runs (1 = real time)")
    ap.add_argument("--sizes", default="1,3,10", help="vehicle counts to run, comma-separated")
    ap.add_argument("--no-truth", action="store_true", help="without the ground-truth logs")
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    vector_us, numpy_us, list_us, sim_us = step_baseline()
    print("in-process step cost (one 400 Hz step); ratio against the plain-numpy baseline")
    print(f"  {'variant':<42}{'us/step':>9}{'core at 400 Hz':>16}{'ratio':>8}")
    for name, us in (("baseline: RK4 with numpy small-array ops", vector_us),
                     ("dynamics.step (array API over hot path)", numpy_us),
                     ("rk4_step_list (scalar hot path)", list_us),
                     ("Sim.step (physics + both control loops)", sim_us)):
        print(f"  {name:<42}{us:>9.1f}{us * 400 / 1e6 * 100:>15.1f}%{us / vector_us:>8.2f}")
    fly_s = flying_second_cpu_s()
    print(f"  {'one flying second in process (+ streams)':<42}{fly_s * 1e3:>8.1f}ms{fly_s * 100:>15.1f}%")
    print()
    rows = []
    with tempfile.TemporaryDirectory(prefix="sitl-rtf-") as truth_dir:
        base = 40
        for n in sizes:
            rows.append(run(n, args.seconds, args.speedup, base, None if args.no_truth else truth_dir))
            rows[-1]["load"] = load_line()
            base += n
    one = rows[0]["cpu_per_vehicle"]
    print(f"skynet sitl processes at --speedup {args.speedup:g}, 400 Hz physics, the agent's streams "
          f"({len(DEFAULT_RATES_HZ)} messages), GUIDED targets at {TARGET_RATE_HZ:g} Hz, "
          f"{'no truth log' if args.no_truth else 'truth log on'}, {args.seconds:g} s window")
    print(f"  {'vehicles':>8}{'RTF':>8}{'RTF min':>9}{'CPU/vehicle':>13}{'CPU total':>11}{'ratio/vehicle':>15}"
          f"{'max RTF est.':>14}  machine")
    for r in rows:
        est = args.speedup / r["cpu_per_vehicle"] if r["cpu_per_vehicle"] > 0 else float("inf")
        print(f"  {r['n']:>8}{r['rtf']:>8.3f}{r['rtf_min']:>9.3f}{r['cpu_per_vehicle'] * 100:>12.1f}%"
              f"{r['cpu_total'] * 100:>10.1f}%{r['cpu_per_vehicle'] / one:>15.2f}{est:>14.1f}  {r['load']}")
    ten = next((r for r in rows if r["n"] == 10), None)
    if ten is None or args.speedup != 1.0:
        print("\ntarget (10 vehicles in real time under 60 % of one core together): n/a for these runs")
    else:
        met = ten["cpu_total"] <= TARGET_10_CPU and ten["rtf_min"] >= REAL_TIME_RTF
        print(f"\ntarget (10 vehicles in real time under 60 % of one core together): {'met' if met else 'NOT met'}"
              f" ({ten['cpu_total'] * 100:.0f} %, slowest RTF {ten['rtf_min']:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
