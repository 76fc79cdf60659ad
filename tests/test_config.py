"""Config loader: TOML -> frozen dataclasses, errors naming file, key, expectation."""

from __future__ import annotations

import dataclasses
import enum
import pathlib

import pytest

from skynet import config


class Policy(enum.Enum):
    HOLD = "hold"
    LAND = "land"


@dataclasses.dataclass(frozen=True)
class Inner:
    url: str
    timeout_s: float = 5.0


@dataclasses.dataclass(frozen=True)
class Outer:
    uav_id: int
    link: Inner
    policy: Policy = Policy.HOLD
    endpoints: tuple[str, ...] = ()
    home: tuple[float, float, float] | None = None
    log_dir: pathlib.Path = pathlib.Path("logs")
    verbose: bool = False


def write(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_loads_typed_dataclass(tmp_path):
    p = write(tmp_path, 'uav_id = 2\npolicy = "land"\nendpoints = ["tcp/127.0.0.1:7447"]\nhome = [1, 2.5, 3]\n'
                        'log_dir = "/tmp/x"\n[link]\nurl = "tcp:127.0.0.1:5760"\n')
    c = config.load(Outer, p)
    assert c == Outer(uav_id=2, link=Inner("tcp:127.0.0.1:5760"), policy=Policy.LAND,
                      endpoints=("tcp/127.0.0.1:7447",), home=(1.0, 2.5, 3.0), log_dir=pathlib.Path("/tmp/x"))
    assert isinstance(c.home[0], float)


@pytest.mark.parametrize("text, key, expect", [
    ('uav_id = "two"\n[link]\nurl="x"\n', "uav_id", "expected an integer"),
    ('uav_id = 1\n', "link", "missing required key"),
    ('uav_id = 1\n[link]\nurl = "x"\ntimeout_s = "soon"\n', "link.timeout_s", "expected a number"),
    ('uav_id = 1\npolicy = "explode"\n[link]\nurl = "x"\n', "policy", "one of 'hold', 'land'"),
    ('uav_id = 1\nhome = [1, 2]\n[link]\nurl = "x"\n', "home", "3 values"),
    ('uav_id = 1\nuav_idd = 2\n[link]\nurl = "x"\n', "uav_idd", "unknown key"),
    ('uav_id = 1\nverbose = 1\n[link]\nurl = "x"\n', "verbose", "expected a boolean"),
])
def test_errors_name_file_key_and_expectation(tmp_path, text, key, expect):
    p = write(tmp_path, text)
    with pytest.raises(config.ConfigError) as ei:
        config.load(Outer, p)
    assert ei.value.key == key
    assert expect in str(ei.value)
    assert str(p) in str(ei.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(config.ConfigError, match="file not found"):
        config.load(Outer, tmp_path / "nope.toml")
    with pytest.raises(config.ConfigError, match="not valid TOML"):
        config.load(Outer, write(tmp_path, "uav_id = = 3"))


def test_cli_overrides_win_but_none_is_ignored(tmp_path):
    c = config.load(Outer, write(tmp_path, 'uav_id = 1\n[link]\nurl = "x"\n'))
    c2 = config.override(c, uav_id=3, verbose=None)
    assert c2.uav_id == 3 and c2.verbose is False and c.uav_id == 1


def test_post_init_validation_becomes_config_error():
    @dataclasses.dataclass(frozen=True)
    class Positive:
        n: int

        def __post_init__(self):
            if self.n <= 0:
                raise ValueError("n must be positive")

    with pytest.raises(config.ConfigError, match="n must be positive"):
        config.build(Positive, {"n": -1}, file="f.toml", key="sec")
