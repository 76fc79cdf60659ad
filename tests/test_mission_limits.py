"""Absurd mission values are refused at load time, naming the key (skynet/mission_limits.py).

Each value below was accepted by the loader before the limits existed, and
would then have exhausted the planner's memory or time. ``skynet plan`` and
``skynet loopback`` exit 2 naming the key; the RCU plans through the same
loader, so it refuses the same files.
"""

from __future__ import annotations

import pathlib
import re
import subprocess
import sys

import pytest

from skynet.mission import MissionError, load_mission
from skynet.mission_limits import LIMITS

ROOT = pathlib.Path(__file__).resolve().parents[1]
CH6 = ROOT / "deploy" / "missions" / "bridge-ch6.toml"

ABSURD = [
    ("planner", "particles", "1000000000", "planner.particles"),
    ("planner", "iterations", "1000000000000", "planner.iterations"),
    ("planner", "waypoints", "10000000", "planner.waypoints"),
    ("planner", "seed", "-1", "planner.seed"),
    ("mission", "ground_speed_mps", "1e-300", "mission.ground_speed_mps"),
]


def with_value(tmp: pathlib.Path, table: str, key: str, value: str) -> pathlib.Path:
    text = CH6.read_text()
    # the key's line inside the [table] section (up to the next section header)
    pattern = re.compile(rf"(^\[{table}\]\n(?:(?!\[).*\n)*?{key}\s*=\s*)[^\n#]+", re.M)
    assert pattern.search(text), f"{key} not in [{table}] of {CH6.name}"
    path = tmp / f"{table}-{key}.toml"
    path.write_text(pattern.sub(lambda m: m.group(1) + value, text, count=1))
    return path


@pytest.mark.parametrize("table,key,value,named", ABSURD)
def test_the_loader_refuses_an_absurd_value_naming_the_key(tmp_path, table, key, value, named):
    with pytest.raises(MissionError, match=re.escape(named)):
        load_mission(with_value(tmp_path, table, key, value))


@pytest.mark.parametrize("command", [["plan"], ["loopback", "--no-report", "--timeout", "30"]])
def test_the_cli_exits_2_naming_the_key(tmp_path, command):
    bad = with_value(tmp_path, "planner", "particles", "1000000000")
    argv = [sys.executable, "-m", "skynet", command[0], str(bad), *command[1:]]
    if command[0] == "loopback":
        argv += ["--out", str(tmp_path / "run")]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "planner.particles" in r.stderr


def test_every_limit_admits_the_shipped_missions():
    for path in sorted((ROOT / "deploy" / "missions").glob("*.toml")):
        load_mission(path)                          # raises on any violation
    assert len({lim.key for lim in LIMITS}) == len(LIMITS)


def test_a_ceiling_below_the_agents_transfer_layers_is_refused(tmp_path):
    """The agents climb to one transfer layer each above the highest slot (agent/initcheck/routes.py)
    and hold wherever they leave the bounds: a site whose ceiling a layer would pass never completes."""
    text = CH6.read_text()
    # ch6 starts at 10 m with three UAVs: layers at 12.6, 15.2 and 17.8 m; a 16 m ceiling cuts the top one
    low = re.sub(r"bounds_max\s*=\s*\[([^,\]]+),([^,\]]+),[^\]]*\]", r"bounds_max = [\1,\2, 16.0]", text, count=1)
    low = re.sub(r"altitude\s*=\s*\[[^\]]*\]", "altitude = [7.0, 15.0]", low, count=1)
    path = tmp_path / "low-ceiling.toml"
    path.write_text(low)
    with pytest.raises(MissionError, match="site.bounds_max.*transfer layer"):
        load_mission(path)
    load_mission(CH6)                                # its 20 m ceiling leaves room
