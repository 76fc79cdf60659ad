"""`skynet loopback --secure`: the bridge mission over mutual TLS with the ACL.

Every generated mesh config is a secure one (site CA and role certificates in
RUN/certs, only tls/ endpoints), and the mission completes like the plain
one: every captured photo received, separation kept.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import tomllib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def test_secure_loopback_mission(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "skynet", "loopback", str(ROOT / "deploy/missions/bridge-ch6.toml"),
                           "--speedup", "2", "--out", str(out), "--json", "--secure", "--no-report"],
                          capture_output=True, text=True, timeout=840)
    assert proc.stdout.strip(), proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["completed"], proc.stderr[-3000:]
    assert summary["photos_captured"] > 0
    assert summary["photos_received"] == summary["photos_captured"]
    assert summary["separation_ok"] and summary["min_separation_m"] >= 2 * 0.5
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert all(code == 0 for code in summary["exit_codes"].values()), summary["exit_codes"]
    # the links really were secure: every service's mesh is a TLS-only config with the ACL
    certs = out / "certs"
    assert {"ca.pem", "gateway.pem", "rcu.pem", "gcs.pem", "uav1.pem", "uav3.key"} <= {p.name for p in certs.iterdir()}
    for name in ("site.toml", "rcu.toml", "agent-uav1.toml", "agent-uav2.toml", "agent-uav3.toml"):
        mesh = tomllib.loads((out / "config" / name).read_text())["mesh"]
        endpoints = [*mesh.get("listen", []), *mesh.get("connect", [])]
        assert endpoints and all(ep.startswith("tls/") for ep in endpoints), (name, endpoints)
        zconf = json.loads(pathlib.Path(mesh["zenoh_config"]).read_text())
        assert zconf["transport"]["link"]["protocols"] == ["tls"]
        assert zconf["transport"]["link"]["tls"]["enable_mtls"] is True
        assert zconf["access_control"]["enabled"] is True
        assert zconf["access_control"]["default_permission"] == "deny"
