"""`skynet view`'s access rules, on a real view process: off loopback the page needs the
printed token; a command needs the token always; a bad command is refused with its reason;
every command is logged with the client's address. Plus the pure [HOST:]PORT and config rules.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import urllib.error
import urllib.request

import pytest

from skynet.ports import free_ports
from view.access import TOKEN_HEADER, Access
from view.config import parse_host_port

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy/missions/bridge-ch6.toml"
pytest.importorskip("foxglove")
#: Seconds for the view to open its Zenoh session and both servers (a peer opens without anyone listening).
READY_TIMEOUT_S = 60.0


def _http(url: str, body: dict | None = None, token: str | None = None) -> tuple[int, str]:
    headers = {"Content-Type": "application/json"} | ({TOKEN_HEADER: token} if token else {})
    req = urllib.request.Request(url, data=json.dumps(body).encode() if body is not None else None, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read().decode()


@pytest.fixture
def view_off_loopback(tmp_path):
    """A view listening on all interfaces (so: token required), alone on a peer session."""
    web, fox, peer = free_ports(3)
    cfg = tmp_path / "view.toml"
    cfg.write_text(f'mission = "{MISSION}"\nlisten = "0.0.0.0:{web}"\nfoxglove = "127.0.0.1:{fox}"\n'
                   f'log_dir = "{tmp_path}"\n[mesh]\nmode = "peer"\nlisten = ["tcp/127.0.0.1:{peer}"]\n'
                   'connect = ["tcp/127.0.0.1:9"]\n')
    err = open(tmp_path / "view.stderr", "w")
    proc = subprocess.Popen([sys.executable, "-m", "skynet", "view", "--config", str(cfg)], stdout=subprocess.PIPE,
                            stderr=err, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("view ready "), (tmp_path / "view.stderr").read_text()
        yield line.split()[2], web, tmp_path / "view.stderr", proc
    finally:
        proc.terminate()
        assert proc.wait(timeout=READY_TIMEOUT_S) == 0
        err.close()


def test_view_off_loopback_needs_the_token(view_off_loopback):
    url, web, err, _proc = view_off_loopback
    token = url.partition("?token=")[2]
    assert url == f"http://127.0.0.1:{web}/?token={token}" and len(token) >= 32
    base = f"http://127.0.0.1:{web}"
    assert _http(base + "/")[0] == 403
    assert _http(base + "/?token=wrong")[0] == 403
    assert _http(base + "/api/snapshot")[0] == 403
    status, page = _http(url)
    assert status == 200 and json.dumps(token) in page           # the page carries the token for its commands
    status, snap = _http(f"{base}/api/snapshot?token={token}")
    assert status == 200 and json.loads(snap)["mission"] == "bridge-ch6"
    # a command needs the token in its header, even from a page that could load
    assert _http(base + "/api/cmd", {"uav": 1, "action": "hold"})[0] == 403
    status, text = _http(base + "/api/cmd", {"uav": 1, "action": "takeoff"}, token)
    assert status == 400 and "takeoff" in text
    status, text = _http(base + "/api/cmd", {"uav": 0, "action": "hold"}, token)
    assert status == 400 and "1..255" in text
    # nobody answers uav7's cmd queryable here: the reply says so, and the command is logged
    status, text = _http(base + "/api/cmd", {"uav": 7, "action": "land"}, token)
    assert status == 200
    (reply,) = json.loads(text)["replies"]
    assert reply["uav"] == 7 and reply["accepted"] is False and "no reply" in reply["message"]
    assert "command from 127.0.0.1: land uav7 -> refused" in err.read_text()


def test_host_port_and_loopback():
    assert parse_host_port("8080") == parse_host_port("127.0.0.1:8080")
    assert parse_host_port("127.0.0.1:8080").loopback and parse_host_port("[::1]:80").loopback
    assert not parse_host_port("0.0.0.0:8080").loopback and not parse_host_port("192.168.50.2:1").loopback
    for bad in ("x:http", "127.0.0.1:70000", ""):
        with pytest.raises(ValueError, match="PORT|port"):
            parse_host_port(bad, "listen")


def test_access_rules():
    on_lo, off_lo = Access("t0k", view_needs_token=False), Access("t0k", view_needs_token=True)
    assert on_lo.may_view(None) and not off_lo.may_view(None) and off_lo.may_view("t0k")
    assert not on_lo.may_command(None) and not on_lo.may_command("t0") and on_lo.may_command("t0k")


def test_view_bad_config_is_named(tmp_path):
    cfg = tmp_path / "view.toml"
    cfg.write_text('site = "bridge"\nlisten = "0.0.0.0:http"\n[mesh]\nconnect = ["tcp/127.0.0.1:7447"]\n')
    proc = subprocess.run([sys.executable, "-m", "skynet", "view", "--config", str(cfg)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "listen" in proc.stderr and str(cfg) in proc.stderr, proc.stderr
    proc = subprocess.run([sys.executable, "-m", "skynet", "view", "--site", "bridge"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "--connect" in proc.stderr, proc.stderr
