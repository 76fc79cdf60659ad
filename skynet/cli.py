"""The ``skynet`` command.

Each package registers its own subcommands: every module named in
:data:`MODULES` has a function ``register(subparsers)`` that adds its parsers there and binds each one to a
handler with ``parser.set_defaults(func=handler)``. A handler takes the
parsed ``argparse.Namespace`` and returns the process exit code.

Library code raises; only this module (and the handlers it calls) exits.
Heavy imports (numpy, zenoh, matplotlib) belong inside handlers so that
``skynet --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: Modules that contribute subcommands (each has ``register(subparsers)``).
#: A module that does not exist yet is skipped.
MODULES: tuple[str, ...] = (
    "agent.cli", "gateway.cli", "rcu.cli", "rcu.planning.cli", "sitl.cli", "loopback.cli", "skynet.logcli",
    "skynet.certs_cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="skynet",
        description="SkyNet: formation flight of quadcopters for infrastructure inspection.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for modname in MODULES:
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name == modname:  # the package has no CLI (yet)
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if argv and not argv[0].startswith("-") and argv[0] not in sub.choices:
        names = ", ".join(sorted(sub.choices))
        print(f"skynet: unknown command {argv[0]!r}; the commands are: {names}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0 if not argv else 2
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
