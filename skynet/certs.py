"""A site's certificate authority and per-role certificates (Zenoh mutual TLS).

``create_site(dir, site, uavs)`` writes, for site ``site``::

    DIR/ca.pem              the site CA certificate (public; every node trusts it)
    DIR/<role>.pem          the role's certificate, CN = role name
    DIR/<role>.key          its private key (0600)
    CADIR/ca.key            the CA private key (0600; keep CADIR offline)
    CADIR/ca.pem            a copy of the CA certificate

for the roles ``uav1..uavN``, ``gateway``, ``rcu`` and ``gcs``. CADIR
(mode 0700) defaults to ``DIR/../<DIR name>-ca-private`` and is never DIR
or inside it, so no copy of DIR, and no node configured from it, holds the
CA key; a node refuses to start if it finds one (:func:`check_node_files`).

The common name is what Zenoh's access control matches
(``cert_common_names``, see skynet/acl.py). Each role certificate is good
for both TLS server and client authentication (a peer listens and connects)
and carries the SANs ``localhost``, ``127.0.0.1`` and ``::1`` so loopback
links verify, plus the host names or addresses given for that role only
(``sans={"gateway": ["gw.site.example"]}``): a SAN on every certificate
would let any node, a UAV say, pose as the gateway's host. Role
certificates are valid ``days`` (default 825), the CA ten years.

:func:`renew` re-issues one role's key and certificate from the kept CA key;
:func:`bundle` copies the three files one node needs. Keys are ECDSA P-256.
Nothing here shells out to openssl.
"""

from __future__ import annotations

import dataclasses
import datetime
import ipaddress
import os
import pathlib
import re
from collections.abc import Mapping, Sequence
from typing import Any

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from skynet import secrets
from skynet.fsio import atomic_write
from skynet.tlsfiles import CA_KEY, CertError, check_node_files

__all__ = ["CertError", "SiteCerts", "CertInfo", "roles", "create_site", "load_site", "common_name",
           "cert_info", "default_ca_dir", "parse_role_san", "renew", "bundle", "check_node_files",
           "DEFAULT_DAYS", "CA_DAYS", "CA_KEY"]

#: Fixed (non-UAV) roles, in the order they are written.
FIXED_ROLES = ("gateway", "rcu", "gcs")
LOOPBACK_SANS = ("localhost", "127.0.0.1", "::1")
#: Validity of a role certificate (days) unless told otherwise.
DEFAULT_DAYS = 825
#: Validity of the site CA (days): ten years.
CA_DAYS = 3650
CA_CERT = "ca.pem"
#: Certificates start this long before their creation, for clocks slightly behind.
_BACKDATE = datetime.timedelta(minutes=5)
_ROLE = re.compile(r"uav[1-9][0-9]*|" + "|".join(FIXED_ROLES))
_KEY_MODE, _CERT_MODE, _DIR_MODE = 0o600, 0o644, 0o700


@dataclasses.dataclass(frozen=True, slots=True)
class SiteCerts:
    """Paths of one site's certificate files (see the module docstring).
    ``ca_dir`` is known only to the machine that created the site."""

    dir: pathlib.Path
    site: str
    roles: tuple[str, ...]
    ca_dir: pathlib.Path | None = None

    @property
    def ca(self) -> pathlib.Path:
        return self.dir / CA_CERT

    @property
    def ca_key(self) -> pathlib.Path | None:
        return None if self.ca_dir is None else self.ca_dir / CA_KEY

    def cert(self, role: str) -> pathlib.Path:
        return self.dir / f"{role}.pem"

    def key(self, role: str) -> pathlib.Path:
        return self.dir / f"{role}.key"


@dataclasses.dataclass(frozen=True, slots=True)
class CertInfo:
    """What a certificate says: its common name, end of validity (UTC) and SANs."""

    common_name: str
    not_after: datetime.datetime
    sans: tuple[str, ...]


def roles(uavs: int) -> tuple[str, ...]:
    """The role names for ``uavs`` UAVs: uav1..uavN, gateway, rcu, gcs."""
    if not isinstance(uavs, int) or not 1 <= uavs <= 255:
        raise CertError(f"uavs {uavs!r} is not an integer in 1..255")
    return tuple(f"uav{i}" for i in range(1, uavs + 1)) + FIXED_ROLES


def default_ca_dir(directory: str | os.PathLike[str]) -> pathlib.Path:
    """Where the CA key of the site in ``directory`` goes unless told:
    ``<parent>/<name>-ca-private``, beside ``directory``, not in it."""
    d = pathlib.Path(directory).resolve()
    return d.parent / f"{d.name}-ca-private"


def parse_role_san(text: str) -> tuple[str, str]:
    """``"gateway=gw.site.example"`` -> ``("gateway", "gw.site.example")``.
    A bare host is refused: every role would carry it, so any node could pose as it."""
    role, sep, host = text.partition("=")
    role, host = role.strip(), host.strip()
    if not sep:
        raise CertError(f"{text!r} names no role: write ROLE=HOST (e.g. gateway={text}); a SAN given to "
                        "every role's certificate would let any node, a UAV say, pose as that host")
    if not _ROLE.fullmatch(role):
        raise CertError(f"{text!r}: role {role!r} is not uavN, {', '.join(FIXED_ROLES)}")
    if not host:
        raise CertError(f"{text!r}: no host name or address after '='")
    return role, host


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _san(names: Sequence[str]) -> x509.SubjectAlternativeName:
    out: list[x509.GeneralName] = []
    for n in names:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            out.append(x509.DNSName(n))
    return x509.SubjectAlternativeName(out)


def _role_sans(sans: Mapping[str, Sequence[str]] | None, rs: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """Each role's SANs: the loopback ones plus those ``sans`` gives it."""
    sans = {} if sans is None else sans
    if not isinstance(sans, Mapping):
        raise CertError("sans must map a role to its host names, e.g. {'gateway': ['gw.site.example']}")
    for role, hosts in sans.items():
        if role not in rs:
            raise CertError(f"sans: role {role!r} is not one of {', '.join(rs)}")
        if isinstance(hosts, str) or not all(isinstance(h, str) and h for h in hosts):
            raise CertError(f"sans[{role!r}]: {hosts!r} is not a list of host names or addresses")
    return {r: tuple(dict.fromkeys(LOOPBACK_SANS + tuple(sans.get(r, ())))) for r in rs}


def _check_ca_dir(d: pathlib.Path, ca_dir: pathlib.Path) -> None:
    if ca_dir == d or d in ca_dir.parents:
        raise CertError(f"CA directory {ca_dir} is {d} or inside it: the CA key must not sit beside "
                        "the node keys (a copy of the directory would carry it)")


def _create_ca(site: str, now: datetime.datetime) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "SkyNet"),
                      x509.NameAttribute(NameOID.COMMON_NAME, f"SkyNet {site} CA")])
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=CA_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False,
                                         encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    return key, cert


def _issue(ca_key: ec.EllipticCurvePrivateKey, ca: x509.Certificate, subject: x509.Name,
           sans: Sequence[str], days: int, now: datetime.datetime) -> tuple[bytes, bytes]:
    """A new key and its certificate (PEMs) for ``subject``, signed by the CA;
    valid ``days`` but never past the CA's own end."""
    if not isinstance(days, int) or days < 1:
        raise CertError(f"days {days!r} is not a positive integer")
    key = ec.generate_private_key(ec.SECP256R1())
    not_after = min(now + datetime.timedelta(days=days), ca.not_valid_after_utc)
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(ca.subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now).not_valid_after(not_after)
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
    return _key_pem(key), _pem(cert)


def create_site(directory: str | os.PathLike[str], site: str, uavs: int, *,
                days: int = DEFAULT_DAYS, sans: Mapping[str, Sequence[str]] | None = None,
                ca_dir: str | os.PathLike[str] | None = None, overwrite: bool = False) -> SiteCerts:
    """Create the site CA and one certificate per role.

    ``directory`` (created with mode 0700 if missing) receives ca.pem and
    the role files, ``ca_dir`` (default :func:`default_ca_dir`, mode 0700)
    the CA key and a copy of ca.pem. ``sans`` maps a role to its extra
    host names or addresses. ``days``: validity of the role certificates
    (the CA gets :data:`CA_DAYS`). Refuses to overwrite existing files
    unless ``overwrite``, which also removes a ``ca.key`` found in
    ``directory`` (every node configured from it would refuse to start).
    """
    rs = roles(uavs)
    per_role = _role_sans(sans, rs)
    d = pathlib.Path(directory).resolve()
    cad = default_ca_dir(d) if ca_dir is None else pathlib.Path(ca_dir).resolve()
    _check_ca_dir(d, cad)
    targets = [d / CA_CERT, d / CA_KEY, cad / CA_KEY, cad / CA_CERT]
    targets += [d / f"{r}.{x}" for r in rs for x in ("pem", "key")]
    existing = [p for p in targets if p.exists()]
    if existing and not overwrite:
        raise CertError(f"{existing[0]}: exists already (pass overwrite to replace the site's certificates)")
    d.mkdir(parents=True, exist_ok=True, mode=_DIR_MODE)
    cad.mkdir(parents=True, exist_ok=True, mode=_DIR_MODE)
    os.chmod(cad, _DIR_MODE)
    (d / CA_KEY).unlink(missing_ok=True)
    now = datetime.datetime.now(datetime.timezone.utc) - _BACKDATE
    ca_key, ca = _create_ca(site, now)
    atomic_write(cad / CA_KEY, _key_pem(ca_key), mode=_KEY_MODE)
    atomic_write(cad / CA_CERT, _pem(ca), mode=_CERT_MODE)
    atomic_write(d / CA_CERT, _pem(ca), mode=_CERT_MODE)
    for role in rs:
        subject = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"SkyNet {site}"),
                             x509.NameAttribute(NameOID.COMMON_NAME, role)])
        key_pem, cert_pem = _issue(ca_key, ca, subject, per_role[role], days, now)
        atomic_write(d / f"{role}.key", key_pem, mode=_KEY_MODE)
        atomic_write(d / f"{role}.pem", cert_pem, mode=_CERT_MODE)
    return SiteCerts(d, site, rs, cad)


def _load_cert(path: pathlib.Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except OSError as exc:
        raise CertError(f"{path}: cannot read certificate ({exc.strerror})") from None
    except ValueError as exc:
        raise CertError(f"{path}: not a PEM certificate ({exc})") from None


def _load_key(path: pathlib.Path) -> Any:
    try:
        data = secrets.read_secret_file(path)
    except secrets.SecretFileError as exc:
        raise CertError(str(exc)) from None
    try:
        return serialization.load_pem_private_key(data, None)
    except (ValueError, TypeError) as exc:
        raise CertError(f"{path}: not an unencrypted PEM private key ({exc})") from None


def _check_pair(key: Any, cert: x509.Certificate, cert_path: pathlib.Path, key_path: pathlib.Path) -> None:
    if key.public_key().public_numbers() != cert.public_key().public_numbers():
        raise CertError(f"{key_path} is not the private key of {cert_path}")


def _check_signed(cert: x509.Certificate, ca: x509.Certificate, cert_path: pathlib.Path,
                  ca_path: pathlib.Path) -> None:
    try:
        cert.verify_directly_issued_by(ca)
    except (InvalidSignature, ValueError, TypeError):
        raise CertError(f"{cert_path} is not signed by the CA {ca_path}") from None


def cert_info(cert_pem: str | os.PathLike[str]) -> CertInfo:
    """Common name, end of validity and SANs of the PEM certificate file ``cert_pem``."""
    cert = _load_cert(pathlib.Path(cert_pem))
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if not attrs:
        raise CertError(f"{cert_pem}: certificate has no common name")
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        names = tuple(str(g.value) for g in san)
    except x509.ExtensionNotFound:
        names = ()
    return CertInfo(str(attrs[0].value), cert.not_valid_after_utc, names)


def common_name(cert_pem: str | os.PathLike[str]) -> str:
    """The subject common name of the PEM certificate file ``cert_pem``."""
    return cert_info(cert_pem).common_name


def load_site(directory: str | os.PathLike[str], site: str) -> SiteCerts:
    """The :class:`SiteCerts` of an existing directory (roles found from its
    ``*.pem`` files); raises CertError if the CA is missing."""
    d = pathlib.Path(directory)
    if not (d / CA_CERT).is_file():
        raise CertError(f"{d}: no ca.pem (create the site with: skynet certs init {d} --site {site})")
    found = sorted(p.stem for p in d.glob("*.pem") if p.stem != "ca" and (d / f"{p.stem}.key").is_file())
    uav = sorted((r for r in found if r.startswith("uav") and r[3:].isdigit()), key=lambda r: int(r[3:]))
    return SiteCerts(d, site, tuple(uav) + tuple(r for r in FIXED_ROLES if r in found))


def renew(directory: str | os.PathLike[str], role: str, *, ca_dir: str | os.PathLike[str] | None = None,
          days: int = DEFAULT_DAYS, sans: Sequence[str] | None = None) -> CertInfo:
    """Re-issue ``role``'s key and certificate in ``directory`` from the CA
    key in ``ca_dir`` (default :func:`default_ca_dir`); return the new
    certificate's :class:`CertInfo`.

    The subject stays; the SANs stay unless ``sans`` (that role's extra
    host names) is given; the key pair is new. ``directory``'s ca.pem must
    be the CA of ``ca_dir`` and the old certificate signed by it, so a
    renewed node still links with the others. Validity ``days``, never past
    the CA's end.
    """
    d = pathlib.Path(directory).resolve()
    cad = default_ca_dir(d) if ca_dir is None else pathlib.Path(ca_dir).resolve()
    _check_ca_dir(d, cad)
    if not _ROLE.fullmatch(role):
        raise CertError(f"role {role!r} is not uavN, {', '.join(FIXED_ROLES)}")
    ca = _load_cert(cad / CA_CERT)
    if _load_cert(d / CA_CERT) != ca:
        raise CertError(f"{d / CA_CERT} is not the CA certificate of {cad} (renew with the CA that "
                        "signed the site, or create a new site with skynet certs init)")
    ca_key = _load_key(cad / CA_KEY)
    _check_pair(ca_key, ca, cad / CA_CERT, cad / CA_KEY)
    cert_path, key_path = d / f"{role}.pem", d / f"{role}.key"
    if not cert_path.is_file():
        raise CertError(f"{cert_path}: no certificate for role {role!r} to renew")
    old = _load_cert(cert_path)
    _check_signed(old, ca, cert_path, d / CA_CERT)
    names = cert_info(cert_path).sans if sans is None else _role_sans({role: sans}, (role,))[role]
    now = datetime.datetime.now(datetime.timezone.utc) - _BACKDATE
    key_pem, cert_pem = _issue(ca_key, ca, old.subject, names, days, now)
    atomic_write(key_path, key_pem, mode=_KEY_MODE)
    atomic_write(cert_path, cert_pem, mode=_CERT_MODE)
    return cert_info(cert_path)


def bundle(directory: str | os.PathLike[str], role: str, out_dir: str | os.PathLike[str]) -> tuple[pathlib.Path, ...]:
    """Copy what the node of ``role`` needs, and nothing else, into
    ``out_dir`` (created 0700): ca.pem, ``<role>.pem`` and ``<role>.key``
    (0600). Checks first that the key matches the certificate and the
    certificate is signed by the site CA. Returns the written paths."""
    d, out = pathlib.Path(directory).resolve(), pathlib.Path(out_dir).resolve()
    if out == d:
        raise CertError(f"bundle directory {out} is the site directory: give another --out")
    if (out / CA_KEY).exists():
        raise CertError(f"{out / CA_KEY}: a CA key in the bundle directory; a node refuses to start "
                        "with it: move it to the offline CA directory")
    ca_path, cert_path, key_path = d / CA_CERT, d / f"{role}.pem", d / f"{role}.key"
    if not cert_path.is_file() or not key_path.is_file():
        raise CertError(f"{d}: no certificate and key for role {role!r}")
    ca, cert, key = _load_cert(ca_path), _load_cert(cert_path), _load_key(key_path)
    _check_pair(key, cert, cert_path, key_path)
    _check_signed(cert, ca, cert_path, ca_path)
    out.mkdir(parents=True, exist_ok=True, mode=_DIR_MODE)
    written = (atomic_write(out / CA_CERT, ca_path.read_bytes(), mode=_CERT_MODE),
               atomic_write(out / cert_path.name, cert_path.read_bytes(), mode=_CERT_MODE),
               atomic_write(out / key_path.name, key_path.read_bytes(), mode=_KEY_MODE))
    return written
