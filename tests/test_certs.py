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
    expected = {"ca.pem"} | {f"{n}.{x}" for n in ROLES for x in ("pem", "key")}
    assert {p.name for p in d.iterdir()} == expected  # no ca.key among the node files
    ca_dir = tmp_path / "certs-ca-private"
    assert {p.name for p in ca_dir.iterdir()} == {"ca.key", "ca.pem"}
    assert stat.S_IMODE(ca_dir.stat().st_mode) == 0o700
    assert stat.S_IMODE((ca_dir / "ca.key").stat().st_mode) == 0o600
    assert (ca_dir / "ca.pem").read_bytes() == (d / "ca.pem").read_bytes()
    ca_key = serialization.load_pem_private_key((ca_dir / "ca.key").read_bytes(), None)
    assert ca_key.public_key().public_numbers() == _cert(d / "ca.pem").public_key().public_numbers()
    assert str(ca_dir / "ca.key") in r.stdout and "offline" in r.stdout
    assert "825 days" in r.stdout and "3650 days" in r.stdout  # validity stated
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


def _sans(path) -> set[str]:
    san = _cert(path).extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    return set(san.get_values_for_type(x509.DNSName)) | {str(ip) for ip in san.get_values_for_type(x509.IPAddress)}


def test_sans_are_per_role(tmp_path):
    d = tmp_path / "c"
    r = _skynet("certs", "init", str(d), "--site", "bridge", "--uavs", "2",
                "--san", "gateway=gw.site.example", "--san", "rcu=10.0.0.5", "--san", "gateway=192.168.50.1")
    assert r.returncode == 0, r.stderr
    assert {"gw.site.example", "192.168.50.1"} <= _sans(d / "gateway.pem")
    assert "10.0.0.5" in _sans(d / "rcu.pem") and "gw.site.example" not in _sans(d / "rcu.pem")
    for role in ("uav1", "uav2", "gcs"):  # a UAV's certificate cannot pose as the gateway's host
        assert _sans(d / f"{role}.pem") == {"localhost", "127.0.0.1", "::1"}, role
    s = certs.create_site(tmp_path / "py", "bridge", 1, sans={"gateway": ["gw.site.example"]})
    assert "gw.site.example" in _sans(s.cert("gateway")) and "gw.site.example" not in _sans(s.cert("uav1"))


def test_a_san_without_role_is_refused(tmp_path):
    r = _skynet("certs", "init", str(tmp_path / "c"), "--site", "bridge", "--san", "gw.site.example")
    assert r.returncode == 2
    assert "--san" in r.stderr and "ROLE=HOST" in r.stderr and "pose as" in r.stderr
    assert not (tmp_path / "c").exists()
    r = _skynet("certs", "init", str(tmp_path / "c"), "--site", "bridge", "--san", "pilot=h.example")
    assert r.returncode == 2 and "--san" in r.stderr
    r = _skynet("certs", "init", str(tmp_path / "c"), "--site", "bridge", "--uavs", "2", "--san", "uav3=h")
    assert r.returncode == 1 and "uav3" in r.stderr
    with pytest.raises(certs.CertError, match="map a role"):
        certs.create_site(tmp_path / "py", "bridge", 1, sans=("gw.site.example",))
    with pytest.raises(certs.CertError, match="list of host"):
        certs.create_site(tmp_path / "py", "bridge", 1, sans={"gateway": "gw.site.example"})


def test_ca_dir_option_and_refusals(tmp_path):
    d, cad = tmp_path / "certs", tmp_path / "vault" / "ca"
    r = _skynet("certs", "init", str(d), "--site", "bridge", "--uavs", "1", "--ca-dir", str(cad))
    assert r.returncode == 0, r.stderr
    assert (cad / "ca.key").is_file() and not (d / "ca.key").exists()
    assert not (tmp_path / "certs-ca-private").exists() and str(cad) in r.stdout
    for bad in (d, d / "private"):  # beside the node keys, or inside their directory
        with pytest.raises(certs.CertError, match="must not sit beside"):
            certs.create_site(tmp_path / "certs", "bridge", 1, ca_dir=bad, overwrite=True)
    # replacing a site removes a CA key left among the node files
    (d / "ca.key").write_bytes((cad / "ca.key").read_bytes())
    certs.create_site(d, "bridge", 1, ca_dir=cad, overwrite=True)
    assert not (d / "ca.key").exists()


def test_bundle_holds_only_the_nodes_files(tmp_path):
    d = tmp_path / "certs"
    assert _skynet("certs", "init", str(d), "--site", "bridge", "--uavs", "2").returncode == 0
    out = tmp_path / "bundle-uav1"
    r = _skynet("certs", "bundle", str(d), "--role", "uav1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert {p.name for p in out.iterdir()} == {"ca.pem", "uav1.pem", "uav1.key"}
    for name in ("ca.pem", "uav1.pem", "uav1.key"):
        assert (out / name).read_bytes() == (d / name).read_bytes()
        assert str(out / name) in r.stdout
    assert stat.S_IMODE((out / "uav1.key").stat().st_mode) == 0o600
    assert stat.S_IMODE(out.stat().st_mode) == 0o700
    r = _skynet("certs", "bundle", str(d), "--role", "uav3", "--out", str(tmp_path / "b3"))
    assert r.returncode == 1 and "uav3" in r.stderr
    # a key that is not the certificate's is not bundled
    (d / "uav2.key").write_bytes((d / "uav1.key").read_bytes())
    with pytest.raises(certs.CertError, match="not the private key"):
        certs.bundle(d, "uav2", tmp_path / "b2")


def test_zenoh_config_from_a_bundle_needs_the_uav_count(tmp_path):
    d, out = tmp_path / "certs", tmp_path / "b"
    certs.create_site(d, "bridge", 3)
    certs.bundle(d, "uav2", out)
    args = ("certs", "zenoh-config", str(out), "--role", "uav2", "--mode", "peer", "--site", "bridge",
            "--out", str(tmp_path / "run"))
    r = _skynet(*args)
    assert r.returncode == 1 and "--uavs" in r.stderr
    r = _skynet(*args, "--uavs", "3")
    assert r.returncode == 0, r.stderr
    conf = json.loads((tmp_path / "run" / "zenoh-uav2.json5").read_text())
    assert {s["id"] for s in conf["access_control"]["subjects"]} == set(ROLES)
    assert conf["transport"]["link"]["tls"]["root_ca_certificate"] == str(out.resolve() / "ca.pem")


def test_renew_reissues_one_role_from_the_kept_ca(tmp_path):
    d = tmp_path / "certs"
    s = certs.create_site(d, "bridge", 2, sans={"gateway": ["gw.site.example"]}, days=10)
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    r = _skynet("certs", "renew", str(d), "--role", "gateway", "--days", "400")
    assert r.returncode == 0, r.stderr
    new = _cert(d / "gateway.pem")
    new.verify_directly_issued_by(_cert(d / "ca.pem"))
    assert certs.common_name(d / "gateway.pem") == "gateway"
    assert "gw.site.example" in _sans(d / "gateway.pem")  # SANs kept
    assert 399 <= (new.not_valid_after_utc - new.not_valid_before_utc).days <= 400
    assert (d / "gateway.key").read_bytes() != before["gateway.key"]  # a new key pair
    key = serialization.load_pem_private_key((d / "gateway.key").read_bytes(), None)
    assert key.public_key().public_numbers() == new.public_key().public_numbers()
    assert stat.S_IMODE((d / "gateway.key").stat().st_mode) == 0o600
    for name, data in before.items():  # nothing else changed
        if not name.startswith("gateway."):
            assert (d / name).read_bytes() == data, name
    r = _skynet("certs", "renew", str(d), "--role", "rcu", "--san", "rcu=10.0.0.7")
    assert r.returncode == 0, r.stderr
    assert "10.0.0.7" in _sans(d / "rcu.pem") and "localhost" in _sans(d / "rcu.pem")
    r = _skynet("certs", "renew", str(d), "--role", "rcu", "--san", "gateway=x.example")
    assert r.returncode == 2 and "--san" in r.stderr
    # another site's CA cannot renew this site's certificates
    other = certs.create_site(tmp_path / "other", "bridge", 1)
    with pytest.raises(certs.CertError, match="not the CA certificate"):
        certs.renew(d, "uav1", ca_dir=other.ca_dir)
    with pytest.raises(certs.CertError, match="no certificate"):
        certs.renew(d, "uav3", ca_dir=s.ca_dir)


def test_a_node_refuses_a_ca_key_among_its_files(tmp_path):
    s = certs.create_site(tmp_path / "certs", "bridge", 1)
    tls = {"root_ca_certificate": str(s.ca), "listen_private_key": str(s.key("uav1")),
           "connect_certificate": str(s.cert("uav1")), "enable_mtls": True}
    certs.check_node_files(tls)  # the CA key is elsewhere
    (s.dir / "ca.key").write_bytes(s.ca_key.read_bytes())
    with pytest.raises(certs.CertError, match="ca.key"):
        certs.check_node_files(tls)
    # beside the role key alone (CA certificate elsewhere) is refused as well
    trust = tmp_path / "trust"
    trust.mkdir()
    (trust / "ca.pem").write_bytes(s.ca.read_bytes())
    with pytest.raises(certs.CertError, match=str(s.dir / "ca.key")):
        certs.check_node_files({"root_ca_certificate": str(trust / "ca.pem"),
                                "listen_private_key": str(s.key("uav1"))})
    certs.check_node_files({"root_ca_certificate": str(trust / "ca.pem")})
    certs.check_node_files({})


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
