"""read_secret_file: refuses key files open to group/others, names file and mode."""

from __future__ import annotations

import os

import pytest

from skynet import certs, secure
from skynet.secrets import SecretFileError, check_secret_file, read_secret_file

KEY = b"\x01" * 32


def _file(tmp_path, mode: int, data: bytes = KEY):
    p = tmp_path / "signing.key"
    p.write_bytes(data)
    os.chmod(p, mode)
    return p


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660, 0o602])
def test_refuses_files_open_to_group_or_others(tmp_path, mode):
    p = _file(tmp_path, mode)
    with pytest.raises(SecretFileError) as e:
        read_secret_file(p)
    msg = str(e.value)
    assert str(p) in msg and f"{mode:04o}" in msg and "chmod 600" in msg
    assert KEY.hex() not in msg and "\x01" not in msg  # never the contents


@pytest.mark.parametrize("mode", [0o600, 0o400])
def test_reads_private_files(tmp_path, mode):
    p = _file(tmp_path, mode)
    assert read_secret_file(p, size=32) == KEY
    assert check_secret_file(p) == p


def test_size_missing_and_not_a_file(tmp_path):
    p = _file(tmp_path, 0o600, b"short")
    with pytest.raises(SecretFileError, match="holds 5 bytes, expected 32"):
        read_secret_file(p, size=32)
    with pytest.raises(SecretFileError, match="cannot read"):
        read_secret_file(tmp_path / "missing.key")
    d = tmp_path / "dir"
    d.mkdir(mode=0o700)
    with pytest.raises(SecretFileError, match="not a regular file"):
        read_secret_file(d)


def test_secure_config_refuses_an_open_tls_key(tmp_path):
    s = certs.create_site(tmp_path / "c", "bridge", 1)
    os.chmod(s.key("uav1"), 0o644)
    with pytest.raises(secure.SecureConfigError, match="0644"):
        secure.secure_config("uav1", s.dir, "peer", ["tls/127.0.0.1:1"], [], "bridge", tmp_path / "out")
    assert not (tmp_path / "out" / "zenoh-uav1.json5").exists()
