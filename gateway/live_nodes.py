"""Which nodes of a site are up, from their liveliness tokens
(``skynet/{site}/alive/{role}/{id}``): the peers a link monitor probes."""

from __future__ import annotations

from skynet import keys


def node_name(key: str) -> str | None:
    """The node name of a liveliness key (``alive/uav/3`` -> ``uav3``,
    ``alive/rcu/*`` -> ``rcu``); None for the gateway and anything else."""
    try:
        k = keys.parse(key)
    except keys.KeyExprError:
        return None
    if k.kind != "alive":
        return None
    if k.role == "uav":
        return f"uav{k.ident}"
    if k.role == "rcu":
        return "rcu"
    return None


class LiveNodes:
    """Node name -> its live liveliness keys; a node is up while it has one."""

    def __init__(self) -> None:
        self._keys: dict[str, set[str]] = {}

    def update(self, name: str, key: str, alive: bool) -> None:
        ks = self._keys.setdefault(name, set())
        (ks.add if alive else ks.discard)(key)

    def names(self) -> list[str]:
        """The nodes that are up, sorted."""
        return sorted(n for n, ks in self._keys.items() if ks)
