"""skynet certs: the site CA, per-role certificates (CN = role) and key modes."""

from __future__ import annotations

import json
import stat
import subprocess
import sys

import pytest
from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from skynet import certs

ROLES = ("uav1", "uav2", "uav3", "gateway", "rcu", "gcs")


def _skynet(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "skynet", *argv], capture_output=True, text=True,
                          timeout=60)


def _cert(path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_cli_init_creates_ca_and_role_certificates(tmp_path):
    d = tmp_path / "certs"
    r = _skynet("certs", "init", str(d), "--site", "bridge", "--uavs", "3")
    assert r.returncode == 0, r.stderr
    expected = {"ca.pem", "ca.key"} | {f"{n}.{x}" for n in ROLES for x in ("pem", "key")}
    assert {p.name for p in d.iterdir()} == expected
    ca = _cert(d / "ca.pem")
    bc = ca.extensions.get_extension_for_class(x509.BasicConstraints).value
    assert bc.ca is True
    for role in ROLES:
        c = _cert(d / f"{role}.pem")
        assert c.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == role
        assert certs.common_name(d / f"{role}.pem") == role
        c.verify_directly_issued_by(ca)  # raises if not signed by the site CA
        san = c.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert "localhost" in san.get_values_for_type(x509.DNSName)
        assert "127.0.0.1" in {str(ip) for ip in san.get_values_for_type(x509.IPAddress)}
        eku = c.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(eku)
        key = serialization.load_pem_private_key((d / f"{role}.key").read_bytes(), None)
        assert key.public_key().public_numbers() == c.public_key().public_numbers()
    for p in d.iterdir():
        mode = stat.S_IMODE(p.stat().st_mode)
        if p.suffix == ".key":
            assert mode == 0o600, f"{p.name}: {mode:o}"
        else:
            assert mode & 0o077 == 0o044  # certificates are public
    assert "uav2" in r.stdout and "0600" in r.stdout


def test_cli_refuses_to_overwrite_and_bad_site(tmp_path):
    d = tmp_path / "c"
    assert _skynet("certs", "init", str(d), "--site", "bridge", "--uavs", "1").returncode == 0
    before = (d / "ca.pem").read_bytes()
    r = _skynet("certs", "init", str(d), "--site", "bridge", "--uavs", "1")
    assert r.returncode == 1 and "exists already" in r.stderr
    assert (d / "ca.pem").read_bytes() == before
    r = _skynet("certs", "init", str(d), "--site", "bridge", "--uavs", "1", "--force")
    assert r.returncode == 0 and (d / "ca.pem").read_bytes() != before
    r = _skynet("certs", "init", str(tmp_path / "x"), "--site", "a/b")
    assert r.returncode == 1 and "site" in r.stderr
    r = _skynet("certs", "init", str(tmp_path / "y"), "--site", "s", "--uavs", "0")
    assert r.returncode == 1 and "uavs" in r.stderr


def test_another_site_ca_does_not_sign_our_roles(tmp_path):
    a = certs.create_site(tmp_path / "a", "bridge", 1)
    b = certs.create_site(tmp_path / "b", "bridge", 1)
    with pytest.raises((InvalidSignature, ValueError)):
        _cert(b.cert("uav1")).verify_directly_issued_by(_cert(a.ca))
    assert certs.load_site(a.dir, "bridge").roles == ("uav1", "gateway", "rcu", "gcs")
    with pytest.raises(certs.CertError, match="ca.pem"):
        certs.load_site(tmp_path / "none", "bridge")


def test_extra_sans(tmp_path):
    s = certs.create_site(tmp_path, "bridge", 1, extra_sans=("gw.site.example", "192.168.50.1"))
    san = _cert(s.cert("gateway")).extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "gw.site.example" in san.get_values_for_type(x509.DNSName)
    assert "192.168.50.1" in {str(ip) for ip in san.get_values_for_type(x509.IPAddress)}


def test_cli_zenoh_config(tmp_path):
    d = tmp_path / "c"
    assert _skynet("certs", "init", str(d), "--site", "bridge", "--uavs", "2").returncode == 0
    r = _skynet("certs", "zenoh-config", str(d), "--role", "uav2", "--mode", "peer", "--site", "bridge",
                "--listen", "tls/127.0.0.1:7448", "--connect", "tls/127.0.0.1:7447",
                "--out", str(tmp_path / "run"))
    assert r.returncode == 0, r.stderr
    conf = json.loads((tmp_path / "run" / "zenoh-uav2.json5").read_text())
    assert conf["transport"]["link"]["tls"]["connect_certificate"] == str(d.resolve() / "uav2.pem")
    assert conf["listen"]["endpoints"] == ["tls/127.0.0.1:7448"]
    r = _skynet("certs", "zenoh-config", str(d), "--role", "uav2", "--mode", "peer", "--site", "bridge",
                "--listen", "tcp/127.0.0.1:7448", "--out", str(tmp_path / "run"))
    assert r.returncode == 1 and "tls" in r.stderr
