"""The agent's systemd unit as a restart policy: Restart= and RestartSec= read
from deploy/systemd/skynet-agent@.service, and systemd's rule of which exit
restarts (systemd.service(5), "Restart=").

The fault suite's agent scenario supervises the killed agent with this
policy, so the delay and the decision tested are the shipped unit's, not a
number of the harness. Where the machine runs systemd (``systemd_running``),
the same unit could be run with ``systemd-run``; this sandbox has no systemd
as PID 1, and the scenario says so in its facts.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import re
import shutil
import signal

UNIT = pathlib.Path(__file__).resolve().parents[2] / "deploy" / "systemd" / "skynet-agent@.service"

#: Signals systemd counts as a clean exit (systemd.service(5): "clean exit status"), besides exit code 0
CLEAN_SIGNALS = frozenset({signal.SIGHUP, signal.SIGINT, signal.SIGTERM, signal.SIGPIPE})
#: Restart= values and the exit classes each one restarts on (timeouts and the watchdog are not
#: produced here: a process exit is a clean exit, an unclean exit code or an unclean signal)
RESTARTS_ON = {
    "no": frozenset(),
    "always": frozenset({"clean", "code", "signal"}),
    "on-success": frozenset({"clean"}),
    "on-failure": frozenset({"code", "signal"}),
    "on-abnormal": frozenset({"signal"}),
    "on-abort": frozenset({"signal"}),
    "on-watchdog": frozenset(),
}
_TIME_UNITS_S = {"": 1.0, "s": 1.0, "sec": 1.0, "ms": 1e-3, "msec": 1e-3, "us": 1e-6, "min": 60.0, "m": 60.0}
#: systemd's RestartSec= default (100 ms), when the unit does not set it
DEFAULT_RESTART_SEC_S = 0.1


@dataclasses.dataclass(frozen=True, slots=True)
class RestartPolicy:
    restart: str        # the unit's Restart= value
    restart_sec_s: float  # the unit's RestartSec=, s

    def exit_class(self, returncode: int) -> str:
        """'clean', 'code' (non-zero exit) or 'signal' (killed by an unclean signal) for a
        ``subprocess.Popen.returncode`` (negative: killed by that signal)."""
        if returncode == 0 or (returncode < 0 and -returncode in CLEAN_SIGNALS):
            return "clean"
        return "signal" if returncode < 0 else "code"

    def restarts(self, returncode: int) -> bool:
        """Whether systemd restarts a unit whose main process exited with ``returncode``."""
        return self.exit_class(returncode) in RESTARTS_ON[self.restart]


def parse_timespan_s(text: str) -> float:
    """A systemd time span ("2", "2s", "500ms", "1min 30s") in seconds; ValueError naming it."""
    rest = text.strip()
    if not re.fullmatch(r"(\s*[0-9.]+\s*[a-z]*)+", rest):
        raise ValueError(f"time span {text!r} does not parse")
    total = 0.0
    for num, unit in re.findall(r"([0-9.]+)\s*([a-z]*)", rest):
        if unit not in _TIME_UNITS_S:
            raise ValueError(f"time span {text!r}: unknown unit {unit!r} (have {sorted(_TIME_UNITS_S)})")
        total += float(num) * _TIME_UNITS_S[unit]
    return total


def read_policy(path: pathlib.Path = UNIT) -> RestartPolicy:
    """Restart= and RestartSec= of the unit's [Service] section (the last assignment wins, as in systemd)."""
    section, restart, restart_sec = "", "no", DEFAULT_RESTART_SEC_S
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
            continue
        key, _, value = line.partition("=")
        if section != "Service":
            continue
        if key.strip() == "Restart":
            restart = value.strip()
            if restart not in RESTARTS_ON:
                raise ValueError(f"{path}: Restart={restart!r}, allowed {sorted(RESTARTS_ON)}")
        elif key.strip() == "RestartSec":
            restart_sec = parse_timespan_s(value)
    return RestartPolicy(restart, restart_sec)


def systemd_running() -> str | None:
    """None when systemd runs this machine (sd_booted: /run/systemd/system) and systemd-run
    exists; else why not, naming PID 1."""
    try:
        pid1 = pathlib.Path("/proc/1/comm").read_text().strip()
    except OSError:
        pid1 = "unknown"
    if not os.path.isdir("/run/systemd/system"):
        return f"no running systemd (PID 1 is {pid1!r}, no /run/systemd/system)"
    if shutil.which("systemd-run") is None:
        return "systemd runs but systemd-run is missing"
    return None
