"""The shipped systemd units (deploy/systemd), checked by systemd's own tools.

``systemd-analyze verify`` must print nothing at all: it exits 0 even for a
value it cannot parse (it warns "Failed to parse ..., ignoring" and drops the
setting), so a clean exit code alone proves little. ``systemd-analyze
security`` scores each unit's exposure; the units are hardened to the
policy below. systemd-analyze comes with Debian's systemd package (a dev
requirement, installed by .ci/run); a machine without it fails here, it does
not skip.
"""

from __future__ import annotations

import pathlib
import re
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
UNITS = ("skynet-agent@.service", "skynet-gateway.service", "skynet-rcu.service")
#: Highest acceptable `systemd-analyze security` exposure (0 = locked down, 10 = fully exposed):
#: 2 is the bottom of systemd's "OK" band; what is left open (network, the host's root
#: directory) is what an agent, a router and a server need.
MAX_EXPOSURE = 2.0
#: Each process's memory cap: the agent fits a 1 GiB board with its 768 MiB, the RCU plans and
#: detects within 4 GiB, and a flood of input gets the unit killed and restarted, not the machine.
MEMORY_MAX = {"skynet-agent@.service": "768M", "skynet-gateway.service": "512M", "skynet-rcu.service": "4G"}


def _analyze() -> str:
    exe = shutil.which("systemd-analyze")
    assert exe, "systemd-analyze not found: install Debian's systemd package (see .ci/run)"
    return exe


def _installed_copy(name: str, tmp: pathlib.Path, text: str | None = None) -> pathlib.Path:
    """The unit with ExecStart pointing at this venv's skynet (verify checks the binary exists);
    a template is instantiated as @1."""
    unit = (ROOT / "deploy" / "systemd" / name).read_text() if text is None else text
    exe = pathlib.Path(sys.executable).parent / "skynet"
    assert exe.exists(), f"{exe} missing: the project is not installed in this venv"
    path = tmp / name.replace("@.", "@1.")
    path.write_text(unit.replace("/opt/skynet/.venv/bin/skynet", str(exe)))
    return path


def _verify(path: pathlib.Path) -> str:
    r = subprocess.run([_analyze(), "verify", str(path)], capture_output=True, text=True, timeout=60)
    return (r.stdout + r.stderr).strip() if r.returncode == 0 else f"exit {r.returncode}: {r.stderr}"


@pytest.mark.parametrize("name", UNITS)
def test_unit_verifies_without_a_single_warning(name, tmp_path):
    assert _verify(_installed_copy(name, tmp_path)) == ""


def test_the_verify_check_catches_a_value_systemd_ignores(tmp_path):
    """The check above can fail: a bad WatchdogSec exits 0 with only a warning."""
    text = (ROOT / "deploy" / "systemd" / "skynet-gateway.service").read_text()
    bad = re.sub(r"WatchdogSec=\S+", "WatchdogSec=bogus", text)
    assert "Failed to parse" in _verify(_installed_copy("skynet-gateway.service", tmp_path, bad))


@pytest.mark.parametrize("name", UNITS)
def test_unit_is_hardened(name, tmp_path):
    path = _installed_copy(name, tmp_path)
    r = subprocess.run([_analyze(), "security", "--offline=true", str(path)], capture_output=True,
                       text=True, timeout=60)
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", r.stdout + r.stderr)
    assert m, r.stdout + r.stderr
    assert float(m.group(1)) <= MAX_EXPOSURE, r.stdout
    text = path.read_text()
    for line in ("UMask=0077", "LogsDirectoryMode=0700", f"MemoryMax={MEMORY_MAX[name]}",
                 "CapabilityBoundingSet=\n", "PrivateDevices=yes", "ProtectKernelTunables=yes",
                 "ProtectKernelModules=yes", "ProtectControlGroups=yes", "RestrictNamespaces=yes",
                 "RestrictAddressFamilies=AF_UNIX AF_INET AF_INET6", "SystemCallFilter=@system-service",
                 "LockPersonality=yes", "Type=notify", "WatchdogSec=", "Restart=on-failure"):
        assert line in text, f"{name}: {line.strip()} missing"
    if "StateDirectory=" in text:
        assert "StateDirectoryMode=0700" in text


@pytest.mark.parametrize("name", UNITS)
def test_stop_timeout_outlasts_the_drain(name):
    """systemd must not SIGKILL a process that is still making its vehicle safe or flushing."""
    text = (ROOT / "deploy" / "systemd" / name).read_text()
    stop_s = int(re.search(r"TimeoutStopSec=(\d+)", text).group(1))
    # agent: hold/land by policy (up to 30 s) + MCAP drain; gateway: router close + MCAP drain;
    # rcu: the detection backlog's drain_timeout_s (60 s, deploy/etc/rcu.toml) + MCAP drain
    needed = {"skynet-agent@.service": 30 + 5, "skynet-gateway.service": 5 + 30,
              "skynet-rcu.service": 60 + 5}[name]
    assert stop_s > needed


@pytest.mark.parametrize("name", UNITS)
def test_bad_input_is_not_restarted_forever(name, tmp_path):
    """A broken config exits 2 (tests/test_behaviour_cli_errors.py); restarting every 2 s cannot
    fix it and would bury its error in the journal, so the unit stops there."""
    text = (ROOT / "deploy" / "systemd" / name).read_text()
    assert re.search(r"^RestartPreventExitStatus=2$", text, re.M), text
    # systemd's own parse takes the setting (verify prints a warning for a value it drops)
    assert _verify(_installed_copy(name, tmp_path)) == ""
