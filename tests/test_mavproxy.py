"""The ground station users use, MAVProxy (from PyPI), driven through its stdin against a real
`skynet sitl` process: a 3-waypoint mission uploaded with `wp load` and flown in AUTO, the parameter
download, and no false "fence breach".

The flight is judged on the SITL's ground-truth log, not on what MAVProxy prints. Speedup 1: MAVProxy's
own timers (its MAVFTP timeout, its retries) run on the wall clock, so the session is the one a user
would see.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from skynet.mcaplog import read_messages

pytest.importorskip("MAVProxy", reason="MAVProxy is in the dev extra: pip install -e '.[dev]'")

HOME = (-35.363261, 149.165230, 584.0)
M_PER_DEG_LAT = 111_320.0
M_PER_DEG_LON = M_PER_DEG_LAT * math.cos(math.radians(HOME[0]))
#: the waypoints, (east, north, up) m about home: a 20 m square's three far corners at 10 m
WAYPOINTS_ENU_M = [(0.0, 20.0, 10.0), (20.0, 20.0, 10.0), (20.0, 0.0, 10.0)]
#: ArduCopter 4.6 downloads 1397 parameters over MAVFTP in 2 s; a client waits 3 s at most
PARAM_DOWNLOAD_LIMIT_S = 3.0


class Lines:
    """A process's stdout, line by line, each with the monotonic time it arrived."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.lines: list[tuple[float, str]] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line.rstrip()))

    def wait(self, needle: str, timeout: float) -> float:
        """The arrival time of the first line containing ``needle``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for t, line in list(self.lines):
                if needle in line:
                    return t
            time.sleep(0.05)
        raise AssertionError(f"no line with {needle!r} in {timeout} s; got:\n" + self.text())

    def text(self) -> str:
        return "\n".join(line for _t, line in self.lines)


def mission_file(path: pathlib.Path) -> None:
    """A QGC WPL 110 file: home, a takeoff to 10 m, the three waypoints (altitudes above home)."""
    rows = [f"0\t1\t0\t16\t0\t0\t0\t0\t{HOME[0]:.7f}\t{HOME[1]:.7f}\t{HOME[2]:.1f}\t1",
            "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1"]
    for i, (e, n, u) in enumerate(WAYPOINTS_ENU_M):
        lat, lon = HOME[0] + n / M_PER_DEG_LAT, HOME[1] + e / M_PER_DEG_LON
        rows.append(f"{i + 2}\t0\t3\t16\t0\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t{u:.1f}\t1")
    path.write_text("QGC WPL 110\n" + "\n".join(rows) + "\n")


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def test_mavproxy_flies_a_mission_downloads_parameters_and_sees_no_false_fence_breach(tmp_path):
    mavproxy = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable)) or shutil.which("mavproxy.py")
    assert mavproxy, "mavproxy.py not found next to the interpreter"
    truth_path = tmp_path / "truth.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    sitl = subprocess.Popen([sys.executable, "-m", "skynet.cli", "sitl", "-I", "3", "--port", "0", "--ekf-delay", "3",
                             "--no-rc-mode-switch", "--truth-log", str(truth_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    gcs = None
    try:
        port = int(sitl.stdout.readline().strip().rsplit(":", 1)[1])
        mission_file(tmp_path / "mission.txt")
        gcs = subprocess.Popen([mavproxy, "--master", f"tcp:127.0.0.1:{port}", "--no-state",
                                "--state-basedir", str(tmp_path / "mavproxy")],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env=env, cwd=tmp_path)
        out = Lines(gcs)

        def send(cmd: str) -> None:
            gcs.stdin.write(cmd + "\n")
            gcs.stdin.flush()

        # MAVProxy asks for the parameters as soon as it sees the vehicle (MAVFTP first)
        t_vehicle = out.wait("Detected vehicle", 60)
        t_params = out.wait("Received ", 60)
        param_download_s = t_params - t_vehicle
        send(f"wp load {tmp_path / 'mission.txt'}")
        out.wait("Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 30)
        send("wp list")
        out.wait("Requesting 5 waypoints", 30)
        send("mode guided")
        out.wait("Mode GUIDED", 30)
        # arming waits for the EKF (3 s of simulated time after boot): retry until MAVProxy reports it
        for _ in range(10):
            send("arm throttle")
            try:
                out.wait("COMPONENT_ARM_DISARM: ACCEPTED", 3)
                break
            except AssertionError:
                continue
        send("mode auto")
        out.wait("Mode AUTO", 30)
        # takeoff 10 s, three 20 m legs of ~6 s each: ArduCopter's timings, with room for a loaded machine
        out.wait("Reached command #4", 180)
    finally:
        if gcs is not None:
            stop(gcs)
        stop(sitl)
    rows = [json.loads(d) for topic, _s, _t, d in read_messages(truth_path) if topic.endswith("/sitl/truth")]  # /uavN/sitl/truth
    pos = np.array([r["pos_enu_m"] for r in rows])
    in_auto = np.array([r["mode"] == "AUTO" for r in rows])
    for wp in WAYPOINTS_ENU_M:
        closest = np.min(np.linalg.norm(pos[in_auto] - wp, axis=1))
        # WPNAV_RADIUS (2 m) plus the RTK position error AUTO steers on (~2 cm)
        assert closest < 2.1, f"the vehicle passed {closest:.2f} m from waypoint {wp}"
    print(f"MAVProxy: parameters in {param_download_s:.2f} s; closest pass per waypoint (m): "
          f"{[round(float(np.min(np.linalg.norm(pos[in_auto] - wp, axis=1))), 2) for wp in WAYPOINTS_ENU_M]}")
    assert "fence breach" not in out.text(), "MAVProxy announced a fence breach on a vehicle with no fence"
    assert param_download_s < PARAM_DOWNLOAD_LIMIT_S, (
        f"MAVProxy's parameter download took {param_download_s:.1f} s:\n{out.text()}")
