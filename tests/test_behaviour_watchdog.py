"""The systemd watchdog of `skynet agent` and `skynet gateway`, as systemd runs them.

Each real process gets a real $NOTIFY_SOCKET (an AF_UNIX datagram socket the test binds),
WATCHDOG_USEC and WATCHDOG_PID = its own pid (set by a shell that then execs it, as systemd
sets it to the main pid). READY=1 and WATCHDOG=1 arrive; SIGSTOP (a hung process: its event
loop runs nothing) and no ping arrives for several intervals, so systemd would kill and restart
it; SIGCONT and the pings resume.
"""

from __future__ import annotations

import pathlib
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest

from skynet import frames

ROOT = pathlib.Path(__file__).resolve().parent
WATCHDOG_USEC = 1_000_000            # WatchdogSec=1 s: the lifecycle pings every 0.5 s (half of it)
PING_S = WATCHDOG_USEC / 2e6
STOPPED_S = 5 * PING_S               # > 2 intervals: systemd (WatchdogSec = 2 pings) would have fired
pytestmark = pytest.mark.timeout(180)


class NotifySocket:
    """systemd's side of sd_notify: a bound datagram socket collecting messages."""

    def __init__(self) -> None:
        # a short path: AF_UNIX paths are limited to 108 bytes
        self.path = pathlib.Path(tempfile.mkdtemp(prefix="wd-", dir="/tmp")) / "notify"
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(self.path))

    def recv_until(self, text: str, timeout_s: float) -> list[str]:
        """Messages until one contains ``text``; AssertionError after ``timeout_s``."""
        got: list[str] = []
        deadline = time.monotonic() + timeout_s
        while not any(text in m for m in got):
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {text!r} within {timeout_s} s; heard {got}")
            self.sock.settimeout(left)
            try:
                got.append(self.sock.recv(4096).decode())
            except TimeoutError:
                continue
        return got

    def drain(self) -> list[str]:
        """Whatever is queued now, without waiting."""
        out = []
        self.sock.setblocking(False)
        try:
            while True:
                out.append(self.sock.recv(4096).decode())
        except BlockingIOError:
            return out
        finally:
            self.sock.setblocking(True)

    def close(self) -> None:
        self.sock.close()
        self.path.unlink(missing_ok=True)
        self.path.parent.rmdir()

    def env(self) -> dict[str, str]:
        return {"NOTIFY_SOCKET": str(self.path), "WATCHDOG_USEC": str(WATCHDOG_USEC)}


def as_main_pid(*argv: str) -> list[str]:
    """argv run by a shell that sets WATCHDOG_PID to its own pid and execs it (the pid stays)."""
    return ["sh", "-c", 'WATCHDOG_PID=$$ exec "$0" "$@"', *argv]


def wait_stopped(pid: int, timeout_s: float = 5.0) -> None:
    """Until the kernel shows the process stopped (state T): SIGSTOP is delivered asynchronously."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "T":
            return
        time.sleep(0.01)
    raise AssertionError(f"pid {pid} not stopped")


def hang_and_resume(proc, notify: NotifySocket) -> None:
    """The watchdog pings, stop while the process is stopped, and resume after SIGCONT."""
    first = notify.recv_until("WATCHDOG=1", 10 * PING_S)
    assert any("WATCHDOG=1" in m for m in first)
    # two more, each within an interval and a half (an idle loop; the slack is the machine's load)
    for _ in range(2):
        notify.recv_until("WATCHDOG=1", 3 * PING_S)
    proc.signal(signal.SIGSTOP)
    wait_stopped(proc.popen.pid)
    notify.drain()                       # pings sent before the stop took hold
    time.sleep(STOPPED_S)
    assert [m for m in notify.drain() if "WATCHDOG=1" in m] == [], "a stopped process pinged"
    proc.signal(signal.SIGCONT)
    t0 = time.monotonic()
    notify.recv_until("WATCHDOG=1", 3 * PING_S)   # the overdue sleep returns at once
    resumed_s = time.monotonic() - t0
    notify.recv_until("WATCHDOG=1", 3 * PING_S)   # and the next follows on schedule
    print(f"pings resumed {resumed_s:.2f} s after SIGCONT")


def test_agent_watchdog_stops_when_the_process_hangs_and_resumes(spawn, free_ports, tmp_path):
    from loopback.toml_writer import toml_text
    from rcu.planning.pipeline import plan_mission
    from skynet.mission import load_mission

    plan = plan_mission(load_mission(ROOT / "data" / "mission-solo.toml"))
    sitl_port, agent_port = free_ports(2)
    lat, lon, alt = frames.enu_to_geodetic(plan.uav(1).takeoff, frames.Origin.from_seq(plan.origin))
    sitl = spawn(sys.executable, "-m", "skynet", "sitl", "-I", "71", "--port", str(sitl_port), "--speedup", "4",
                 "--ekf-delay", "2", f"--home={lat:.9f},{lon:.9f},{alt:.3f},0")
    sitl.wait_line("sitl", 60)
    (tmp_path / "plan.json").write_text(plan.to_json())
    cfg = {"uav_id": 1, "site": plan.site, "mission": plan.mission_id, "members": [1],
           "plan_file": str(tmp_path / "plan.json"), "autopilot": {"url": f"tcp:127.0.0.1:{sitl_port}"},
           "mesh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{agent_port}"]},
           "photos": {"queue_dir": str(tmp_path / "queue")}, "log": {"dir": str(tmp_path / "logs")}}
    (tmp_path / "agent.toml").write_text(toml_text(cfg))
    notify = NotifySocket()
    try:
        agent = spawn(*as_main_pid(sys.executable, "-m", "skynet", "agent", "--config", str(tmp_path / "agent.toml")),
                      env=notify.env())
        assert any("READY=1" in m for m in notify.recv_until("READY=1", 90))
        hang_and_resume(agent, notify)
        agent.signal(signal.SIGTERM)
        assert agent.popen.wait(30) == 0
        assert any("STOPPING=1" in m for m in notify.drain())
    finally:
        notify.close()


def test_gateway_watchdog_stops_when_the_process_hangs_and_resumes(spawn, free_port, tmp_path):
    site = tmp_path / "site.toml"
    site.write_text(f'site = "wd"\n[mesh]\nlisten = ["tcp/127.0.0.1:{free_port}"]\nallow_insecure = true\n'
                    f'[log]\ndir = "{tmp_path / "log"}"\n')
    notify = NotifySocket()
    try:
        gw = spawn(*as_main_pid(sys.executable, "-m", "skynet", "gateway", "--config", str(site),
                                "--out", str(tmp_path / "out")), env=notify.env())
        assert any("READY=1" in m for m in notify.recv_until("READY=1", 60))
        hang_and_resume(gw, notify)
        gw.signal(signal.SIGTERM)
        assert gw.popen.wait(60) == 0
    finally:
        notify.close()


def test_watchdog_pid_is_the_process_itself():
    # the wrapper above really hands the exec'd process its own pid
    code = "import os; print(os.environ['WATCHDOG_PID'] == str(os.getpid()))"
    r = subprocess.run(as_main_pid(sys.executable, "-c", code), capture_output=True, text=True, timeout=30)
    assert r.stdout.strip() == "True", r.stderr
