"""The ``skynet`` command.

Each package registers its own subcommands: every module named in
:data:`MODULES` has a function ``register(subparsers)`` that adds its parsers
there and binds each one to a handler with
``parser.set_defaults(func="package.module:function")``. The handler is named
by a string and imported only when its command runs, so ``skynet --help``
imports no process package, and a drone installed without the ``[rcu]`` or
``[sim]`` extra gets a clear error naming the extra for a command that needs
it. A handler takes the parsed ``argparse.Namespace`` and returns the process
exit code.

Library code raises; only this module (and the handlers it calls) exits.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from .parent import die_with_parent

#: Modules that contribute subcommands (each has ``register(subparsers)``).
#: A module that does not exist yet is skipped.
MODULES: tuple[str, ...] = (
    "agent.cli", "gateway.cli", "rcu.cli", "rcu.planning.cli", "sitl.cli", "loopback.cli", "skynet.logcli",
    "skynet.certs_cli", "view.cli", "skynet.mission_cli",
)
#: The module that registers each command: ``skynet agent ...`` builds its parser from agent.cli
#: alone, so a flying agent does not carry the planner's scipy or the certificates' cryptography
#: in its memory (tests/test_cli_commands.py keeps this table equal to what MODULES register).
COMMAND_MODULE: dict[str, str] = {
    "agent": "agent.cli", "gateway": "gateway.cli", "linkmon": "gateway.cli", "rcu": "rcu.cli",
    "plan": "rcu.planning.cli", "sitl": "sitl.cli", "attitude-study": "sitl.cli", "loopback": "loopback.cli",
    "report": "loopback.cli", "log": "skynet.logcli", "certs": "skynet.certs_cli", "view": "view.cli",
    "mission": "skynet.mission_cli",
}


#: Third-party modules of the optional extras, and the extra that installs each.
EXTRA_OF_MODULE: dict[str, str] = {
    "scipy": "rcu", "matplotlib": "rcu", "PIL": "rcu", "tqdm": "rcu",
    "pytest": "dev", "hypothesis": "dev", "foxglove": "view", "aiohttp": "view",
}


class MissingExtra(RuntimeError):
    """A command needs a dependency that this install does not have."""


def resolve(handler: str | Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """The handler function of ``"package.module:function"`` (a callable is returned as it is)."""
    if callable(handler):
        return handler
    modname, _, funcname = handler.partition(":")
    try:
        mod = importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        top = (exc.name or "").split(".")[0]
        extra = EXTRA_OF_MODULE.get(top)
        if extra is None:
            raise
        raise MissingExtra(f"this command needs {top!r}, which is not installed: "
                           f"pip install 'skynet[{extra}]'") from exc
    return getattr(mod, funcname)


def build_parser(modules: Sequence[str] = MODULES) -> argparse.ArgumentParser:
    """The parser of every command that ``modules`` register (default: all of them)."""
    parser = argparse.ArgumentParser(
        prog="skynet",
        description="SkyNet: formation flight of quadcopters for infrastructure inspection.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for modname in modules:
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name and (modname == exc.name or modname.startswith(exc.name + ".")):
                continue  # that package is not installed here (a drone has no RCU or SITL)
            raise
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    only = COMMAND_MODULE.get(argv[0]) if argv else None
    parser = build_parser((only,) if only else MODULES)
    if only and argv[0] not in next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices:
        parser = build_parser()  # that command's package is not installed here: say so below
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if argv and not argv[0].startswith("-") and argv[0] not in sub.choices:
        names = ", ".join(sorted(sub.choices))
        print(f"skynet: unknown command {argv[0]!r}; the commands are: {names}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    die_with_parent()
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0 if not argv else 2
    try:
        return int(resolve(func)(args) or 0)
    except MissingExtra as exc:
        print(f"skynet {argv[0]}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
