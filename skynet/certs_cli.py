"""``skynet certs``: create a site's certificates, bundle and renew them, and
write secure Zenoh configs.

    skynet certs init DIR --site NAME --uavs 3 [--san ROLE=HOST ...] [--days D]
                 [--ca-dir CADIR] [--force]
    skynet certs bundle DIR --role uav1 --out BUNDLE_DIR
    skynet certs renew DIR --role uav1 [--ca-dir CADIR] [--days D] [--san uav1=HOST ...]
    skynet certs zenoh-config DIR --role uav1 --mode peer --site NAME [--uavs N]
                 [--listen tls/H:P ...] [--connect tls/H:P ...] [--out run/config]
"""

from __future__ import annotations

import argparse
import datetime
import sys

from skynet import acl, certs, keys, secure


def _role_san(text: str) -> tuple[str, str]:
    try:
        return certs.parse_role_san(text)
    except certs.CertError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("certs", help="site CA, role certificates and secure Zenoh configs")
    sub = p.add_subparsers(dest="certs_cmd", required=True)
    i = sub.add_parser("init", help="create a site CA and certificates for uav1..N, gateway, rcu, gcs")
    i.add_argument("dir", help="directory for ca.pem and <role>.pem/.key (what the nodes get)")
    i.add_argument("--site", required=True, help="site name (a key chunk)")
    i.add_argument("--uavs", type=int, default=3, help="number of UAVs (default 3)")
    i.add_argument("--san", action="append", default=[], type=_role_san, metavar="ROLE=HOST",
                   help="subject alt name (host or IP) for ROLE's certificate only (repeatable)")
    i.add_argument("--days", type=int, default=certs.DEFAULT_DAYS,
                   help=f"role certificate validity in days (default {certs.DEFAULT_DAYS}; the CA: "
                        f"{certs.CA_DAYS})")
    i.add_argument("--ca-dir", help="directory for the CA key, kept offline (default DIR/../<DIR name>-ca-private)")
    i.add_argument("--force", action="store_true", help="replace existing certificates")
    i.set_defaults(func=_init)
    b = sub.add_parser("bundle", help="copy one node's files (ca.pem, its certificate and key) to a directory")
    b.add_argument("dir", help="the certificates directory")
    b.add_argument("--role", required=True, help="uavN, gateway, rcu or gcs")
    b.add_argument("--out", required=True, help="the bundle directory (created 0700)")
    b.set_defaults(func=_bundle)
    r = sub.add_parser("renew", help="re-issue one role's key and certificate from the offline CA key")
    r.add_argument("dir", help="the certificates directory")
    r.add_argument("--role", required=True, help="uavN, gateway, rcu or gcs")
    r.add_argument("--ca-dir", help="the CA directory (default DIR/../<DIR name>-ca-private)")
    r.add_argument("--days", type=int, default=certs.DEFAULT_DAYS,
                   help=f"validity in days (default {certs.DEFAULT_DAYS})")
    r.add_argument("--san", action="append", default=[], type=_role_san, metavar="ROLE=HOST",
                   help="replace the certificate's extra SANs (ROLE must be --role; repeatable)")
    r.set_defaults(func=_renew)
    z = sub.add_parser("zenoh-config", help="write a role's secure Zenoh config (mTLS + ACL)")
    z.add_argument("dir", help="the certificates directory (or the node's bundle)")
    z.add_argument("--role", required=True, help="uavN, gateway, rcu or gcs")
    z.add_argument("--mode", choices=("peer", "router", "client"), required=True)
    z.add_argument("--site", required=True)
    z.add_argument("--uavs", type=int, help="the site's number of UAVs (default: the uavN certificates "
                                            "in DIR; required for a bundle)")
    z.add_argument("--listen", action="append", default=[], help="tls/HOST:PORT (repeatable)")
    z.add_argument("--connect", action="append", default=[], help="tls/HOST:PORT (repeatable)")
    z.add_argument("--out", default="run/config", help="output directory (default run/config)")
    z.set_defaults(func=_zenoh_config)


def _date(t: datetime.datetime) -> str:
    return t.strftime("%Y-%m-%d %H:%M UTC")


def _init(args: argparse.Namespace) -> int:
    sans: dict[str, list[str]] = {}
    for role, host in args.san:
        sans.setdefault(role, []).append(host)
    try:
        keys.alive(args.site, "x", 0)
        s = certs.create_site(args.dir, args.site, args.uavs, days=args.days, sans=sans,
                              ca_dir=args.ca_dir, overwrite=args.force)
        ca = certs.cert_info(s.ca)
        infos = {r: certs.cert_info(s.cert(r)) for r in s.roles}
    except (certs.CertError, keys.KeyExprError, OSError, ValueError) as exc:
        print(f"skynet certs init: {exc}", file=sys.stderr)
        return 1
    print(f"site {s.site}: CA certificate {s.ca} (valid {certs.CA_DAYS} days, until {_date(ca.not_after)})")
    print(f"CA private key: {s.ca_key} (with a copy of ca.pem, directory 0700). Keep {s.ca_dir} offline: "
          "it is needed only to renew certificates (skynet certs renew) and no node may hold it.")
    print(f"role certificates, valid {args.days} days:")
    for r in s.roles:
        print(f"  {r:8s} {s.cert(r)}  {s.key(r)} (0600)  until {_date(infos[r].not_after)}  "
              f"SANs {', '.join(infos[r].sans)}")
    print(f"give each node its own files: skynet certs bundle {s.dir} --role ROLE --out BUNDLE_DIR")
    return 0


def _bundle(args: argparse.Namespace) -> int:
    try:
        paths = certs.bundle(args.dir, args.role, args.out)
    except (certs.CertError, OSError) as exc:
        print(f"skynet certs bundle: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0


def _renew(args: argparse.Namespace) -> int:
    other = [role for role, _ in args.san if role != args.role]
    if other:
        print(f"skynet certs renew: --san {other[0]}=...: renew changes only --role {args.role}'s certificate",
              file=sys.stderr)
        return 2
    sans = [host for _, host in args.san] if args.san else None
    try:
        info = certs.renew(args.dir, args.role, ca_dir=args.ca_dir, days=args.days, sans=sans)
    except (certs.CertError, OSError) as exc:
        print(f"skynet certs renew: {exc}", file=sys.stderr)
        return 1
    print(f"{args.role}: new key and certificate in {args.dir}, valid until {_date(info.not_after)}, "
          f"SANs {', '.join(info.sans)}")
    print(f"distribute: skynet certs bundle {args.dir} --role {args.role} --out BUNDLE_DIR, then restart "
          "the node's unit")
    return 0


def _zenoh_config(args: argparse.Namespace) -> int:
    try:
        path = secure.secure_config(args.role, args.dir, args.mode, args.listen, args.connect,
                                    args.site, args.out, uavs=args.uavs)
    except (secure.SecureConfigError, acl.AclError, OSError) as exc:
        print(f"skynet certs zenoh-config: {exc}", file=sys.stderr)
        return 1
    print(path)
    return 0
