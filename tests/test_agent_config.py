"""The shipped agent config loads; mistakes name the key."""

import pathlib

import pytest

from agent import config
from skynet.config import ConfigError

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_example_config_loads():
    cfg = config.load(ROOT / "deploy/etc/agent-uav1.toml")
    assert cfg.uav_id == 1 and cfg.autopilot.url.startswith("tcp:")
    assert cfg.failsafe.after_hold is config.AfterHold.CONTINUE


def test_bad_values_are_named(tmp_path):
    p = tmp_path / "a.toml"
    p.write_text('uav_id = 1\nsite = "b"\nmission = "m"\n[autopilot]\nbackend = "dji"\n')
    with pytest.raises(ConfigError, match=r"autopilot.backend.*'pymavlink', 'mavsdk'"):
        config.load(p)
    p.write_text('uav_id = 0\nsite = "b"\nmission = "m"\n')
    with pytest.raises(ConfigError, match="uav_id 0"):
        config.load(p)
    p.write_text('uav_id = 1\nsite = "b"\nmission = "m"\n[mesh]\nlisten = ["127.0.0.1:7447"]\n')
    with pytest.raises(ConfigError, match="mesh"):
        config.load(p)


def test_a_connect_list_too_short_to_reach_the_lower_drones_is_named(tmp_path):
    """Peers meet only on links one of them dials (skynet/mesh/config.py GOSSIP_AUTOCONNECT): a
    drone dialling the gateway alone would never hear uav1 and uav2."""
    p = tmp_path / "a.toml"
    p.write_text('uav_id = 3\nsite = "b"\nmission = "m"\n[mesh]\nconnect = ["tcp/127.0.0.1:7447"]\n')
    short = config.dial_shortfall(config.load(p), (1, 2, 3))
    assert short is not None and "1 endpoint(s)" in short and "uav1, uav2" in short
    p.write_text('uav_id = 3\nsite = "b"\nmission = "m"\n[mesh]\nconnect = ["tcp/127.0.0.1:7447", '
                 '"tcp/127.0.0.1:7461", "tcp/127.0.0.1:7462"]\n')
    assert config.dial_shortfall(config.load(p), (1, 2, 3)) is None
    # the lowest id dials the gateway alone, as the shipped example does
    assert config.dial_shortfall(config.load(ROOT / "deploy/etc/agent-uav1.toml"), (1, 2, 3)) is None
