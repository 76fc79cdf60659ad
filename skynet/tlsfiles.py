"""Where a node's TLS files may sit: the one check a mesh node runs on every open, without the
certificate library (``cryptography`` is for ``skynet certs``; a drone's agent need not load it).

Re-exported by skynet.certs, whose module docstring describes the site's certificate files.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping
from typing import Any

#: File name of the CA private key (only ever in the CA directory).
CA_KEY = "ca.key"
#: transport/link/tls keys naming a node's certificate or key file.
_TLS_FILE_KEYS = ("root_ca_certificate", "listen_private_key", "listen_certificate",
                  "connect_private_key", "connect_certificate")


class CertError(RuntimeError):
    """Certificates cannot be created or loaded (exists already, bad input, CA key misplaced)."""


def check_node_files(tls: Mapping[str, Any]) -> None:
    """Raise :class:`CertError` if a ``ca.key`` sits in the directory of any
    file named by the Zenoh ``transport/link/tls`` section ``tls`` (root CA
    certificate, role key and certificate): a node holding the CA key can
    mint any role's certificate, so it must live offline."""
    dirs = dict.fromkeys(pathlib.Path(p).parent for k in _TLS_FILE_KEYS
                         if isinstance(p := tls.get(k), str) and p)
    for parent in dirs:
        if (parent / CA_KEY).exists():
            raise CertError(f"{parent / CA_KEY}: the site's CA private key sits among this node's TLS "
                            f"files; move it to the offline CA directory (skynet certs init --ca-dir) "
                            "and give the node only its bundle (skynet certs bundle)")
