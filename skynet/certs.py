"""A site's certificate authority and per-role certificates (Zenoh mutual TLS).

``create_site(dir, site, uavs)`` writes, for site ``site``::

    DIR/ca.pem              the site CA certificate (public; every node trusts it)
    DIR/ca.key              the CA private key (0600; keep it offline)
    DIR/<role>.pem          the role's certificate, CN = role name
    DIR/<role>.key          its private key (0600)

for the roles ``uav1..uavN``, ``gateway``, ``rcu`` and ``gcs``. The common
name is what Zenoh's access control matches (``cert_common_names``, see
skynet/acl.py). Each role certificate is good for both TLS server and client
authentication (a peer listens and connects) and carries the SANs
``localhost``, ``127.0.0.1`` and ``::1`` so loopback links verify, plus any
``extra_sans`` (the node's real host names or addresses). Keys are ECDSA
P-256. Nothing here shells out to openssl.
"""

from __future__ import annotations

import dataclasses
import datetime
import ipaddress
import os
import pathlib

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

__all__ = ["CertError", "SiteCerts", "roles", "create_site", "load_site", "common_name"]

#: Fixed (non-UAV) roles, in the order they are written.
FIXED_ROLES = ("gateway", "rcu", "gcs")
LOOPBACK_SANS = ("localhost", "127.0.0.1", "::1")


class CertError(RuntimeError):
    """Certificates cannot be created or loaded (exists already, bad input)."""


@dataclasses.dataclass(frozen=True, slots=True)
class SiteCerts:
    """Paths of one site's certificate files (see the module docstring)."""

    dir: pathlib.Path
    site: str
    roles: tuple[str, ...]

    @property
    def ca(self) -> pathlib.Path:
        return self.dir / "ca.pem"

    def cert(self, role: str) -> pathlib.Path:
        return self.dir / f"{role}.pem"

    def key(self, role: str) -> pathlib.Path:
        return self.dir / f"{role}.key"


def roles(uavs: int) -> tuple[str, ...]:
    """The role names for ``uavs`` UAVs: uav1..uavN, gateway, rcu, gcs."""
    if not isinstance(uavs, int) or not 1 <= uavs <= 255:
        raise CertError(f"uavs {uavs!r} is not an integer in 1..255")
    return tuple(f"uav{i}" for i in range(1, uavs + 1)) + FIXED_ROLES


def _write(path: pathlib.Path, data: bytes, mode: int) -> None:
    # create with the final mode so a key is never readable by others, even briefly
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)
    os.chmod(path, mode)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _san(names: tuple[str, ...]) -> x509.SubjectAlternativeName:
    out: list[x509.GeneralName] = []
    for n in names:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            out.append(x509.DNSName(n))
    return x509.SubjectAlternativeName(out)


def create_site(directory: str | os.PathLike[str], site: str, uavs: int, *,
                days: int = 825, extra_sans: tuple[str, ...] = (),
                overwrite: bool = False) -> SiteCerts:
    """Create the site CA and one certificate per role in ``directory``
    (created with mode 0700 if missing). ``days`` validity of the role
    certificates (the CA gets ten years). Refuses to overwrite existing
    files unless ``overwrite``."""
    rs = roles(uavs)
    d = pathlib.Path(directory)
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    targets = [d / "ca.pem", d / "ca.key"] + [d / f"{r}.{x}" for r in rs for x in ("pem", "key")]
    existing = [p for p in targets if p.exists()]
    if existing and not overwrite:
        raise CertError(f"{existing[0]}: exists already (pass overwrite to replace the site's certificates)")
    now = datetime.datetime.now(datetime.timezone.utc) - datetime.timedelta(minutes=5)

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "SkyNet"),
                         x509.NameAttribute(NameOID.COMMON_NAME, f"SkyNet {site} CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=3650))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False,
                                       data_encipherment=False, key_agreement=False,
                                       encipher_only=False, decipher_only=False), critical=True)
          .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
          .sign(ca_key, hashes.SHA256()))
    _write(d / "ca.key", _key_pem(ca_key), 0o600)
    _write(d / "ca.pem", ca.public_bytes(serialization.Encoding.PEM), 0o644)

    sans = tuple(dict.fromkeys(LOOPBACK_SANS + tuple(extra_sans)))
    for role in rs:
        key = ec.generate_private_key(ec.SECP256R1())
        name = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"SkyNet {site}"),
                          x509.NameAttribute(NameOID.COMMON_NAME, role)])
        cert = (x509.CertificateBuilder().subject_name(name).issuer_name(ca_name)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=days))
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=True, key_encipherment=False,
                                             content_commitment=False, data_encipherment=False,
                                             key_agreement=True, key_cert_sign=False, crl_sign=False,
                                             encipher_only=False, decipher_only=False), critical=True)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                .add_extension(_san(sans), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        _write(d / f"{role}.key", _key_pem(key), 0o600)
        _write(d / f"{role}.pem", cert.public_bytes(serialization.Encoding.PEM), 0o644)
    return SiteCerts(d, site, rs)


def common_name(cert_pem: str | os.PathLike[str]) -> str:
    """The subject common name of the PEM certificate file ``cert_pem``."""
    cert = x509.load_pem_x509_certificate(pathlib.Path(cert_pem).read_bytes())
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if not attrs:
        raise CertError(f"{cert_pem}: certificate has no common name")
    return str(attrs[0].value)


def load_site(directory: str | os.PathLike[str], site: str) -> SiteCerts:
    """The :class:`SiteCerts` of an existing directory (roles found from its
    ``*.pem`` files); raises CertError if the CA is missing."""
    d = pathlib.Path(directory)
    if not (d / "ca.pem").is_file():
        raise CertError(f"{d}: no ca.pem (create the site with: skynet certs init {d} --site {site})")
    found = sorted(p.stem for p in d.glob("*.pem") if p.stem != "ca" and (d / f"{p.stem}.key").is_file())
    uav = sorted((r for r in found if r.startswith("uav") and r[3:].isdigit()), key=lambda r: int(r[3:]))
    return SiteCerts(d, site, tuple(uav) + tuple(r for r in FIXED_ROLES if r in found))
