"""Per-role secure Zenoh configs: mutual TLS on every link plus the SkyNet ACL.

Usage::

    path = secure_config("uav1", "certs/", mode="peer",
                         listen=["tls/127.0.0.1:7448"], connect=["tls/127.0.0.1:7447"],
                         site="bridge", out_dir="run/config")
    cfg = config.build(MeshConfig, {"zenoh_config": path})   # mesh loads it first

The file (JSON, which is JSON5) sets ``transport.link.tls``: the site CA as
``root_ca_certificate``, the role's key and certificate for both listening
and connecting, ``enable_mtls`` (a listener demands a client certificate
signed by the site CA), ``verify_name_on_connect`` (a connector checks
the listener's SAN against the endpoint's host; the certificates carry
localhost/127.0.0.1) and ``close_link_on_expiration`` (a link closes when
the certificate it was opened with expires). ``access_control`` is the one table of skynet/acl.py,
identical on every node, which enforces it on its own links. Endpoints must
be ``tls/``: a plain ``tcp/`` listener would accept nodes without a
certificate (they would match no ACL subject and be denied everything, but
the rule is simpler: no plain links at all). A node whose TLS files sit
beside the site's CA key is refused (:func:`check_node_files`).
"""

from __future__ import annotations

import json
import os
import re
import pathlib
from collections.abc import Sequence
from typing import Any

from skynet import acl, certs, secrets
from skynet.tlsfiles import check_node_files
from skynet.fsio import atomic_write
from skynet.mesh.config import GOSSIP_AUTOCONNECT, MAX_MESSAGE_BYTES

__all__ = ["SecureConfigError", "render", "secure_config", "tls_section", "check_node_files", "examples",
           "docs_block"]

MODES = ("peer", "router", "client")
# a JSON list of strings spread over lines, to be put on one line (readable examples)
_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_SCALAR_LIST = re.compile(r'\[\s*"(?:[^"\\]|\\.)*"(?:,\s*"(?:[^"\\]|\\.)*")*\s*\]')


class SecureConfigError(ValueError):
    """A secure config cannot be built (bad mode, plain endpoint, missing or open key)."""


def tls_section(role: str, certs_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``transport.link.tls`` section for ``role`` with certificates in ``certs_dir``."""
    d = pathlib.Path(certs_dir)
    key, cert = str(d / f"{role}.key"), str(d / f"{role}.pem")
    return {
        "root_ca_certificate": str(d / "ca.pem"),
        "listen_private_key": key,
        "listen_certificate": cert,
        "connect_private_key": key,
        "connect_certificate": cert,
        "enable_mtls": True,
        "verify_name_on_connect": True,
        "close_link_on_expiration": True,
    }


def render(role: str, certs_dir: str | os.PathLike[str], *, mode: str, listen: Sequence[str] = (),
           connect: Sequence[str] = (), site: str, uavs: int, header: str = "") -> str:
    """The secure JSON5 config text for ``role`` (no file access; see
    :func:`secure_config`). ``uavs`` sizes the ACL's subjects."""
    if mode not in MODES:
        raise SecureConfigError(f"mode {mode!r} is not one of {', '.join(MODES)}")
    for ep in (*listen, *connect):
        if not ep.startswith("tls/"):
            raise SecureConfigError(f"endpoint {ep!r} is not tls/...: secure links are TLS only")
    if mode == "client" and listen:
        raise SecureConfigError("a client does not listen")
    if role not in acl.role_names(uavs):
        raise SecureConfigError(f"role {role!r} is not one of {', '.join(acl.role_names(uavs))}")
    conf: dict[str, Any] = {
        "mode": mode,
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": mode != "client",
                                                                   "autoconnect": GOSSIP_AUTOCONNECT}},
        # TLS links only, in and out: never a plain link to a gossiped tcp/ locator
        "transport": {"link": {"protocols": ["tls"], "tls": tls_section(role, certs_dir),
                               # no message above the largest legal one (a 32 MiB photo)
                               "rx": {"max_message_size": MAX_MESSAGE_BYTES}}},
        "access_control": acl.access_control(site, uavs),
    }
    text = _SCALAR_LIST.sub(lambda m: "[" + ", ".join(_STRING.findall(m.group(0))) + "]",
                            json.dumps(conf, indent=2)) + "\n"
    if header:
        text = "".join(f"// {ln}".rstrip() + "\n" for ln in header.splitlines()) + text
    return text


def secure_config(role: str, certs_dir: str | os.PathLike[str], mode: str,
                  listen: Sequence[str], connect: Sequence[str], site: str,
                  out_dir: str | os.PathLike[str] = "run/config", *, uavs: int | None = None) -> pathlib.Path:
    """Write ``out_dir/zenoh-<role>.json5`` for ``role`` and return its path.

    Checks that the CA, the role's certificate and its private key exist,
    that the key is not readable by group/others (:mod:`skynet.secrets`) and
    that no CA key sits among them (:func:`check_node_files`). ``uavs``
    defaults to the number of uavN certificates in ``certs_dir``; a node's
    bundle (one role only, see ``skynet certs bundle``) needs it given, as
    every node's ACL must name the site's UAVs.
    """
    d = pathlib.Path(certs_dir).resolve()
    try:
        site_certs = certs.load_site(d, site)
        check_node_files(tls_section(role, d))
    except certs.CertError as exc:
        raise SecureConfigError(str(exc)) from None
    if role not in site_certs.roles:
        raise SecureConfigError(f"{d}: no certificate and key for role {role!r} "
                                f"(have: {', '.join(site_certs.roles) or 'none'})")
    try:
        secrets.check_secret_file(site_certs.key(role))
    except secrets.SecretFileError as exc:
        raise SecureConfigError(str(exc)) from None
    if uavs is None:
        if len(site_certs.roles) == 1:
            raise SecureConfigError(f"{d} holds only {role}'s certificate (a node bundle): give the "
                                    "site's number of UAVs (uavs, --uavs) so the ACL names them all")
        uavs = sum(1 for r in site_certs.roles if r.startswith("uav")) or 1
    text = render(role, d, mode=mode, listen=listen, connect=connect, site=site, uavs=uavs)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"zenoh-{role}.json5"
    return atomic_write(path, text)


# --------------------------------------------------------------------------- generated files

#: deploy/zenoh/secure-*.json5: (role, mode, listen, connect) of the examples.
_EXAMPLES = {
    "secure-router.json5": ("gateway", "router", ["tls/0.0.0.0:7447"], []),
    "secure-peer.json5": ("uav1", "peer", ["tls/0.0.0.0:7448"], ["tls/192.168.50.1:7447"]),
    "secure-client.json5": ("rcu", "client", [], ["tls/gateway.example.net:7447"]),
}
_EXAMPLE_CERTS = "/etc/skynet/certs"
_DOC_BEGIN = "<!-- BEGIN generated by python -m skynet.secure: do not edit -->"
_DOC_END = "<!-- END generated -->"


def examples() -> dict[str, str]:
    """The texts of deploy/zenoh/secure-*.json5 (site "bridge", 3 UAVs)."""
    out = {}
    for name, (role, mode, listen, connect) in _EXAMPLES.items():
        header = (f"Secure Zenoh config of role {role} ({mode}) for site bridge with 3 UAVs.\n"
                  "GENERATED by `python -m skynet.secure` from skynet/secure.py and skynet/acl.py:\n"
                  "do not edit (tests/test_secure_mesh.py checks it). On each node, from its bundle\n"
                  f"(skynet certs bundle), write yours with `skynet certs zenoh-config {_EXAMPLE_CERTS}\n"
                  f"--role {role} --mode {mode} --site SITE --uavs N ...`.")
        out[name] = render(role, _EXAMPLE_CERTS, mode=mode, listen=listen, connect=connect,
                           site="bridge", uavs=3, header=header)
    return out


def docs_block() -> str:
    """The generated part of docs/security.md (the access table)."""
    return f"{_DOC_BEGIN}\n{acl.markdown()}{_DOC_END}"


def _write_generated(root: pathlib.Path) -> None:
    for name, text in examples().items():
        (root / "deploy" / "zenoh" / name).write_text(text)
    doc = root / "docs" / "security.md"
    text = doc.read_text()
    a, b = text.index(_DOC_BEGIN), text.index(_DOC_END) + len(_DOC_END)
    doc.write_text(text[:a] + docs_block() + text[b:])


if __name__ == "__main__":
    _write_generated(pathlib.Path(__file__).resolve().parents[1])
