"""The SkyNet access rules: ONE table in code, rendered as the Zenoh
``access_control`` config (:func:`access_control`) and as the Markdown table
of docs/security.md (:func:`markdown`), so the docs and the configs cannot
drift apart.

Subjects are the certificate common names of skynet/certs.py (``uav1`` ..
``uavN``, ``gateway``, ``rcu``, ``gcs``), matched on mutually authenticated
TLS links; the default is deny. Each :class:`Grant` gives a role one
:class:`Operation` on key expressions relative to ``skynet/{site}/``, with
``{n}`` the UAV's number and ``{me}`` the role name. An action expands into
Zenoh ACL rules on the messages and flows of :data:`ACTION_MESSAGES`, seen
from the node that enforces them (every SkyNet node does: each enforces on
its own links, see docs/security.md):

* ``publish``: ingress ``put``/``delete`` from the subject.
* ``subscribe``: ingress ``declare_subscriber`` from the subject, egress
  ``put``/``delete`` to it (it only receives what it may read).
* ``query``: ingress ``query`` from the subject, egress ``reply`` to it.
* ``answer``: ingress ``declare_queryable`` and ``reply`` from the subject,
  egress ``query`` to it.
* ``token``: ingress ``liveliness_token`` from the subject.
* ``watch``: ingress ``declare_liveliness_subscriber``/``liveliness_query``
  from the subject, egress ``liveliness_token`` to it.
* ``relay`` (the gateway router only): every message, both flows. Zenoh
  does not tell a relayed message's origin, so a node trusts what its
  router forwards; the router checks each message where it enters the mesh.

Declarations towards any authenticated subject (egress ``declare_*`` and
``liveliness_query``) are allowed on ``skynet/{site}/**`` so routing works;
they reveal interest, not data. Zenoh matches a rule only if its key
expression *includes* the message's, so queries to one UAV's ``cmd`` must
use the concrete key (``keys.uav_cmd``), as the services do.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

from skynet import keys

__all__ = ["Operation", "Grant", "TABLE", "ACTION_MESSAGES", "role_names", "grants_for",
           "access_control", "markdown", "AclError"]


class AclError(ValueError):
    """Bad input to the rule generator (site, UAV count, role)."""


class Operation(enum.Enum):
    PUBLISH = "publish"
    SUBSCRIBE = "subscribe"
    QUERY = "query"
    ANSWER = "answer"
    TOKEN = "token"
    WATCH = "watch"
    RELAY = "relay"


_ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")

#: (flow, Zenoh messages) per action, from the enforcing node's point of view.
ACTION_MESSAGES: dict[Operation, tuple[tuple[str, tuple[str, ...]], ...]] = {
    Operation.PUBLISH: (("ingress", ("put", "delete")),),
    Operation.SUBSCRIBE: (("ingress", ("declare_subscriber",)), ("egress", ("put", "delete"))),
    Operation.QUERY: (("ingress", ("query",)), ("egress", ("reply",))),
    Operation.ANSWER: (("ingress", ("declare_queryable", "reply")), ("egress", ("query",))),
    Operation.TOKEN: (("ingress", ("liveliness_token",)),),
    Operation.WATCH: (("ingress", ("declare_liveliness_subscriber", "liveliness_query")),
                   ("egress", ("liveliness_token",))),
    Operation.RELAY: (("ingress", _ALL_MESSAGES), ("egress", _ALL_MESSAGES)),
}

#: Declarations any authenticated subject may be sent (egress).
_DECLARATIONS = ("declare_subscriber", "declare_queryable", "declare_liveliness_subscriber",
                 "liveliness_query")


@dataclasses.dataclass(frozen=True, slots=True)
class Grant:
    """Role ``role`` (``uav{n}`` stands for every UAV) may ``action`` on
    ``key_exprs`` (relative to ``skynet/{site}/``); ``why`` for the docs."""

    role: str
    action: Operation
    key_exprs: tuple[str, ...]
    why: str


def _link(me: str) -> list[Grant]:
    # skynet/linkmon/monitor.py: probes link/probe/<origin>/<target>, echoes
    # link/echo/<origin>/<responder>, reports link/report/<me>/<peer>
    return [
        Grant(me, Operation.PUBLISH, ("link/probe/{me}/*", "link/echo/*/{me}", "link/report/{me}/*"),
              "its own link probes, echoes and reports"),
        Grant(me, Operation.SUBSCRIBE, ("link/probe/*/{me}", "link/echo/{me}/*"),
              "probes sent to it and echoes of its probes"),
    ]


#: THE access table. Anything not granted here is denied.
TABLE: tuple[Grant, ...] = (
    Grant("uav{n}", Operation.PUBLISH, ("uav/{n}/state", "uav/{n}/status"), "its own state and status"),
    Grant("uav{n}", Operation.SUBSCRIBE, ("uav/*/state", "uav/*/status"), "the other UAVs' state and status"),
    Grant("uav{n}", Operation.QUERY, ("plan/**",), "fetch the mission plan"),
    Grant("uav{n}", Operation.QUERY, ("uav/{n}/photo/*",), "deliver its photos to the RCU (query with payload)"),
    Grant("uav{n}", Operation.ANSWER, ("uav/{n}/cmd",), "accept commands for itself"),
    Grant("uav{n}", Operation.TOKEN, ("alive/uav/{n}",), "its liveliness token"),
    Grant("uav{n}", Operation.WATCH, ("alive/**",), "who is alive"),
    *_link("uav{n}"),
    Grant("gateway", Operation.RELAY, ("**",), "route the site's traffic (checked where it enters)"),
    Grant("gateway", Operation.TOKEN, ("alive/gateway/*",), "its liveliness token"),
    Grant("gateway", Operation.WATCH, ("alive/**",), "who is alive"),
    Grant("gateway", Operation.SUBSCRIBE, ("link/report/**",), "collect link reports"),
    *_link("gateway"),
    Grant("rcu", Operation.PUBLISH, ("rcu/**",), "detections and other RCU results"),
    Grant("rcu", Operation.ANSWER, ("plan/**",), "serve mission plans"),
    Grant("rcu", Operation.ANSWER, ("uav/*/photo/*",), "photo intake"),
    Grant("rcu", Operation.TOKEN, ("alive/rcu/*",), "its liveliness token"),
    Grant("rcu", Operation.WATCH, ("alive/**",), "who is alive"),
    *_link("rcu"),
    Grant("gcs", Operation.SUBSCRIBE, ("**",), "read everything of the site"),
    Grant("gcs", Operation.QUERY, ("uav/*/cmd",), "command UAVs"),
    Grant("gcs", Operation.QUERY, ("plan/**",), "view mission plans"),
    Grant("gcs", Operation.TOKEN, ("alive/gcs/*",), "its liveliness token"),
    Grant("gcs", Operation.WATCH, ("alive/**",), "who is alive"),
    *_link("gcs"),
)


def role_names(uavs: int) -> tuple[str, ...]:
    """uav1..uavN, gateway, rcu, gcs (the certificate common names)."""
    if not isinstance(uavs, int) or isinstance(uavs, bool) or not 1 <= uavs <= 255:
        raise AclError(f"uavs {uavs!r} is not an integer in 1..255")
    return tuple(f"uav{i}" for i in range(1, uavs + 1)) + ("gateway", "rcu", "gcs")


def _expand(g: Grant, role: str, site: str) -> tuple[str, ...]:
    n = role[3:] if role.startswith("uav") and role[3:].isdigit() else ""
    out = []
    for k in g.key_exprs:
        rel = k.replace("{n}", n).replace("{me}", role)
        out.append(f"{keys.ROOT}/{site}/{rel}")
    return tuple(out)


def grants_for(role: str, site: str) -> list[tuple[Operation, tuple[str, ...]]]:
    """(action, absolute key expressions) granted to ``role`` on ``site``."""
    keys.alive(site, "x", 0)  # validates the site as a key chunk
    is_uav = role.startswith("uav") and role[3:].isdigit()
    out = []
    for g in TABLE:
        if g.role == role or (is_uav and g.role == "uav{n}"):
            out.append((g.action, _expand(g, role, site)))
    if not out:
        raise AclError(f"role {role!r} has no grants (roles: uavN, gateway, rcu, gcs)")
    return out


def access_control(site: str, uavs: int) -> dict[str, Any]:
    """The Zenoh 1.x ``access_control`` section for a site of ``uavs`` UAVs:
    default deny, one subject per role (``cert_common_names``), rules per
    (role, action, flow). The same section goes into every node's config."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    decl_id = "declarations-to-any-role"
    rules.append({"id": decl_id, "permission": "allow", "flows": ["egress"],
                  "messages": list(_DECLARATIONS), "key_exprs": [f"{keys.ROOT}/{site}/**"]})
    for role in role_names(uavs):
        subjects.append({"id": role, "cert_common_names": [role]})
        ids = [decl_id]
        merged: dict[tuple[str, tuple[str, ...]], list[str]] = {}
        for action, kexprs in grants_for(role, site):
            for flow, msgs in ACTION_MESSAGES[action]:
                merged.setdefault((flow, msgs), []).extend(kexprs)
        for i, ((flow, msgs), kexprs) in enumerate(merged.items()):
            rid = f"{role}-{flow}-{i}"
            rules.append({"id": rid, "permission": "allow", "flows": [flow], "messages": list(msgs),
                          "key_exprs": list(dict.fromkeys(kexprs))})
            ids.append(rid)
        policies.append({"id": f"{role}-policy", "subjects": [role], "rules": ids})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def markdown() -> str:
    """The access table as Markdown (keys relative to ``skynet/{site}/``)."""
    lines = ["| role | may | key expressions (under `skynet/{site}/`) | why |",
             "|---|---|---|---|"]
    for g in TABLE:
        ks = ", ".join(f"`{k}`" for k in g.key_exprs)
        lines.append(f"| {g.role} | {g.action.value} | {ks} | {g.why} |")
    lines.append("")
    lines.append("| action | enforced as Zenoh ACL messages (on the enforcing node) |")
    lines.append("|---|---|")
    for a, flows in ACTION_MESSAGES.items():
        desc = "; ".join(f"{flow} " + ", ".join(f"`{m}`" for m in msgs) for flow, msgs in flows)
        lines.append(f"| {a.value} | {desc} |")
    lines.append("")
    lines.append("Anything else is denied (`default_permission: deny`). Declarations "
                 "(" + ", ".join(f"`{m}`" for m in _DECLARATIONS) + ") may be sent to any "
                 "authenticated role on `skynet/{site}/**`.")
    return "\n".join(lines) + "\n"
