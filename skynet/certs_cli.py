"""``skynet certs``: create a site's certificates and secure Zenoh configs.

    skynet certs init DIR --site NAME --uavs 3 [--san HOST ...] [--force]
    skynet certs zenoh-config DIR --role uav1 --mode peer --site NAME
                 [--listen tls/H:P ...] [--connect tls/H:P ...] [--out run/config]
"""

from __future__ import annotations

import argparse
import sys

from skynet import acl, certs, keys, secure


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("certs", help="site CA, role certificates and secure Zenoh configs")
    sub = p.add_subparsers(dest="certs_cmd", required=True)
    i = sub.add_parser("init", help="create a site CA and certificates for uav1..N, gateway, rcu, gcs")
    i.add_argument("dir", help="directory for ca.pem, ca.key and <role>.pem/.key")
    i.add_argument("--site", required=True, help="site name (a key chunk)")
    i.add_argument("--uavs", type=int, default=3, help="number of UAVs (default 3)")
    i.add_argument("--san", action="append", default=[],
                   help="extra subject alt name (host or IP) for every role certificate")
    i.add_argument("--days", type=int, default=825, help="role certificate validity in days")
    i.add_argument("--force", action="store_true", help="replace existing certificates")
    i.set_defaults(func=_init)
    z = sub.add_parser("zenoh-config", help="write a role's secure Zenoh config (mTLS + ACL)")
    z.add_argument("dir", help="the certificates directory")
    z.add_argument("--role", required=True, help="uavN, gateway, rcu or gcs")
    z.add_argument("--mode", choices=("peer", "router", "client"), required=True)
    z.add_argument("--site", required=True)
    z.add_argument("--listen", action="append", default=[], help="tls/HOST:PORT (repeatable)")
    z.add_argument("--connect", action="append", default=[], help="tls/HOST:PORT (repeatable)")
    z.add_argument("--out", default="run/config", help="output directory (default run/config)")
    z.set_defaults(func=_zenoh_config)


def _init(args: argparse.Namespace) -> int:
    try:
        keys.alive(args.site, "x", 0)
        s = certs.create_site(args.dir, args.site, args.uavs, days=args.days,
                              extra_sans=tuple(args.san), overwrite=args.force)
    except (certs.CertError, keys.KeyExprError, OSError, ValueError) as exc:
        print(f"skynet certs init: {exc}", file=sys.stderr)
        return 1
    print(f"site {s.site}: CA {s.ca} (keep {s.dir / 'ca.key'} offline)")
    for r in s.roles:
        print(f"  {r:8s} {s.cert(r)}  {s.key(r)} (0600)")
    return 0


def _zenoh_config(args: argparse.Namespace) -> int:
    try:
        path = secure.secure_config(args.role, args.dir, args.mode, args.listen, args.connect,
                                    args.site, args.out)
    except (secure.SecureConfigError, acl.AclError, OSError) as exc:
        print(f"skynet certs zenoh-config: {exc}", file=sys.stderr)
        return 1
    print(path)
    return 0
