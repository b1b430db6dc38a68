"""Who may do what on which key: one access table keyed by the key space, turned into Zenoh ``access_control``.

Every key of ``common.runtime.keyspace.KEYS`` has one row here, and every row holds a decision for every identity
(the identities a row does not name get nothing), so a key added to the key space without a row makes
``check_complete`` (and its test) fail instead of being silently denied or allowed.

Rights, as seen by the router (which enforces them on the connection of the identity's certificate):

- ``publish``: put (and delete) samples on the key, and learn whether it has subscribers (a declared
  publisher sends nothing until the router tells it a subscriber matches);
- ``subscribe``: declare a subscriber and receive the samples;
- ``serve``: declare a queryable, receive the queries and send replies;
- ``query``: send queries, receive the replies, and learn which queryables match;
- ``token``: declare a liveliness token;
- ``watch``: subscribe to and query liveliness tokens.

A ``{service}`` chunk of a key owned by "each" service becomes the identity's own name for the rights
``publish``, ``serve`` and ``token``: a service may say it is alive, or report what it applied, only as itself.

The ROS 2 graph is outside the namespace: rmw_zenoh puts a domain's topics and services under ``<domain>/...``
and its liveliness tokens under ``@ros2_lv/<domain>/...``. ``ROS_GRAPH`` gives the gateway (``ros2``) and the ROS
nodes it serves (``rosnode``) every right on the domains a deployment names, and nobody else any: a viewer or an
operator certificate sees nothing of the ROS graph, a ROS node's certificate nothing of the namespace.
"""
from __future__ import annotations

import re
from typing import Any

from common.runtime.keyspace import KEYS
from common.security.certs import GATEWAYS, IDENTITIES, SERVICES

RIGHTS = ("publish", "subscribe", "serve", "query", "token", "watch")
_OWN = ("publish", "serve", "token")

#: Zenoh messages and flows (seen from the router) that each right allows.
MESSAGES: dict[str, list[tuple[str, str]]] = {
    "publish": [("put", "ingress"), ("delete", "ingress"), ("declare_subscriber", "egress")],
    "subscribe": [("declare_subscriber", "ingress"), ("put", "egress"), ("delete", "egress")],
    "serve": [("declare_queryable", "ingress"), ("query", "egress"), ("reply", "ingress")],
    "query": [("query", "ingress"), ("reply", "egress"), ("declare_queryable", "egress")],
    "token": [("liveliness_token", "ingress")],
    "watch": [("declare_liveliness_subscriber", "ingress"), ("liveliness_query", "ingress"),
              ("liveliness_token", "egress")],
}

#: Every message kind: what one router of a mesh may exchange with another.
MESH_MESSAGES = sorted({m for pairs in MESSAGES.values() for m, _ in pairs})

_SUB, _PUB, _SERVE, _QUERY = ("subscribe",), ("publish",), ("serve",), ("query",)
_READ_TOPIC, _READ_QUERY = _SUB, _QUERY  # the same rights, named for the "every read" of operator and viewer
_NONE: tuple[str, ...] = ()


#: identity -> rights on the ROS 2 graph of each domain the router is told about.
ROS_GRAPH: dict[str, tuple[str, ...]] = {"ros2": RIGHTS, "rosnode": RIGHTS}


def ros_graph_keys(domain: int) -> list[str]:
    """The key expressions of ROS domain ``domain`` on rmw_zenoh: data keys, their AdvancedPublisher caches and
    liveliness (``@adv`` is a verbatim chunk, which ``**`` never matches), and the graph's tokens."""
    d = int(domain)
    if not 0 <= d <= 232:
        raise ValueError(f"a ROS domain id is within [0, 232], not {domain}")
    return [f"{d}/**", f"{d}/**/@adv/**", f"@ros2_lv/{d}/**"]


def _row(**rights: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """A table row: every identity, with nothing for those not named."""
    unknown = set(rights) - set(IDENTITIES)
    if unknown:
        raise ValueError(f"unknown identities {sorted(unknown)}")
    return {name: tuple(rights.get(name, _NONE)) for name in IDENTITIES}


_FOLLOWERS = {"terrain": _SUB + _QUERY, "planner": _SUB + _QUERY, "step_control": _SUB + _QUERY}
# the ROS 2 gateway: a client of the planner and step control like the CLI's walk, and a sensor feed like the robot
_GATEWAY_QUERY = {"ros2": _QUERY}

#: key suffix (as in the key space) -> identity -> rights.
ACCESS: dict[str, dict[str, tuple[str, ...]]] = {
    "terrain/points": _row(terrain=_SUB, robot=_PUB, ros2=_PUB, operator=_READ_TOPIC),
    "terrain/update": _row(terrain=_PUB, planner=_SUB, step_control=_SUB, ros2=_SUB, operator=_READ_TOPIC,
                           viewer=_READ_TOPIC),
    "terrain/map": _row(terrain=_SERVE, planner=_QUERY, operator=_READ_QUERY, viewer=_READ_QUERY),
    "terrain/query": _row(terrain=_SERVE, operator=_READ_QUERY, viewer=_READ_QUERY),
    "terrain/save": _row(terrain=_SERVE, operator=_QUERY),
    "terrain/load": _row(terrain=_SERVE, operator=_QUERY),
    "terrain/clear": _row(terrain=_SERVE, operator=_QUERY),
    "terrain/status": _row(terrain=_SERVE, operator=_READ_QUERY, viewer=_READ_QUERY),
    "planner/plan": _row(planner=_SERVE, operator=_QUERY, **_GATEWAY_QUERY),
    "planner/feedback": _row(planner=_PUB, ros2=_SUB, operator=_READ_TOPIC, viewer=_READ_TOPIC),
    "planner/cancel": _row(planner=_SERVE, operator=_QUERY, **_GATEWAY_QUERY),
    "planner/edit_step": _row(planner=_SERVE, operator=_QUERY),
    "planner/update_plan": _row(planner=_SERVE, step_control=_QUERY, operator=_QUERY),
    "planner/stitch": _row(planner=_SERVE, operator=_QUERY),
    "planner/replan": _row(planner=_SERVE, operator=_QUERY),
    "planner/check_goal": _row(planner=_SERVE, operator=_QUERY, **_GATEWAY_QUERY),
    "planner/body_path": _row(planner=_SERVE, operator=_QUERY, **_GATEWAY_QUERY),
    "planner/body_path/result": _row(planner=_PUB, ros2=_SUB, operator=_READ_TOPIC, viewer=_READ_TOPIC),
    "planner/status": _row(planner=_SERVE, step_control=_QUERY, operator=_READ_QUERY, viewer=_READ_QUERY),
    "params/sets/{name}": _row(params=_SERVE, step_control=_QUERY, ros2=_QUERY, operator=_READ_QUERY,
                               viewer=_READ_QUERY),
    "params/update": _row(params=_SERVE, operator=_QUERY),
    "params/activate": _row(params=_SERVE, operator=_QUERY),
    "params/active/{role}": _row(params=_PUB + _SERVE, **_FOLLOWERS, ros2=_QUERY, operator=_SUB + _QUERY,
                                 viewer=_SUB + _QUERY),
    "params/applied/{service}": _row(**{s: _PUB + _SERVE for s in ("terrain", "planner", "step_control")},
                                     operator=_SUB + _QUERY, viewer=_SUB + _QUERY),
    "step_control/execute": _row(step_control=_SERVE, operator=_QUERY, **_GATEWAY_QUERY),
    "step_control/command": _row(step_control=_SERVE, operator=_QUERY, **_GATEWAY_QUERY),
    "step_control/emergency_stop": _row(step_control=_SERVE, operator=_QUERY, robot=_QUERY),
    "step_control/status": _row(step_control=_SERVE, operator=_READ_QUERY, viewer=_READ_QUERY),
    "step_control/navigation": _row(step_control=_SUB, operator=_PUB, ros2=_PUB),
    "step_control/feedback": _row(step_control=_PUB, ros2=_SUB, operator=_READ_TOPIC, viewer=_READ_TOPIC),
    "step_control/bridge/step": _row(step_control=_PUB, robot=_SUB, operator=_READ_TOPIC),
    "step_control/bridge/stop": _row(step_control=_PUB, robot=_SUB, operator=_READ_TOPIC),
    "step_control/bridge/done": _row(robot=_PUB, step_control=_SUB, operator=_READ_TOPIC),
    "robot/feet": _row(step_control=_PUB, robot=_PUB + _SUB, planner=_SUB, ros2=_SUB, operator=_READ_TOPIC,
                       viewer=_READ_TOPIC),
    "planner/feedback/json": _row(planner=_PUB, operator=_READ_TOPIC, viewer=_READ_TOPIC),
    "step_control/feedback/json": _row(step_control=_PUB, operator=_READ_TOPIC, viewer=_READ_TOPIC),
    "robot/feet/json": _row(step_control=_PUB, operator=_READ_TOPIC, viewer=_READ_TOPIC),
    "ros2/status": _row(ros2=_SERVE, operator=_READ_QUERY, viewer=_READ_QUERY),
    "info/{service}": _row(**{s: _SERVE for s in (*SERVICES, *GATEWAYS)}, operator=_READ_QUERY, viewer=_READ_QUERY),
    "alive/{service}": _row(**{s: ("token",) for s in (*SERVICES, *GATEWAYS)}, operator=("watch",),
                            viewer=("watch",)),
}


class AccessTableError(Exception):
    """The access table and the key space disagree, or a row is malformed."""


def check_complete() -> None:
    """Every key-space key has a row, every row is a key-space key, names every identity, with known rights."""
    keys = [k.suffix for k in KEYS]
    missing = [k for k in keys if k not in ACCESS]
    extra = [k for k in ACCESS if k not in keys]
    problems = []
    if missing:
        problems.append(f"keys without an access row: {missing}")
    if extra:
        problems.append(f"access rows for keys not in the key space: {extra}")
    for key, row in ACCESS.items():
        if set(row) != set(IDENTITIES):
            problems.append(f"{key}: identities {sorted(set(IDENTITIES) ^ set(row))} missing or unknown")
        bad = {r for rights in row.values() for r in rights if r not in RIGHTS}
        if bad:
            problems.append(f"{key}: unknown rights {sorted(bad)}")
    if problems:
        raise AccessTableError("; ".join(problems))


def _pattern(suffix: str, identity: str, right: str) -> str:
    if right in _OWN and "{service}" in suffix:
        suffix = suffix.replace("{service}", identity)
    return re.sub(r"\{[^}]+\}", "*", suffix)


def grants(identity: str) -> dict[str, set[str]]:
    """right -> key patterns (under the namespace) that ``identity`` holds it on."""
    out: dict[str, set[str]] = {r: set() for r in RIGHTS}
    for suffix, row in ACCESS.items():
        for right in row[identity]:
            out[right].add(_pattern(suffix, identity, right))
    return out


def _rule_id(identity: str, right: str) -> str:
    return f"{identity}-{right}"


def access_control(namespaces: list[str] | tuple[str, ...] = ("footstep",),
                   ros2_domains: list[int] | tuple[int, ...] = (0,)) -> dict[str, Any]:
    """The router's ``access_control`` section: default deny, one subject per identity (by certificate CN); the
    ROS 2 graph of ``ros2_domains`` for the identities of ``ROS_GRAPH``."""
    check_complete()
    rules: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    subjects = [{"id": name, "cert_common_names": [name]} for name in IDENTITIES if name != "router"]
    for subject in subjects:
        identity = subject["id"]
        ids = []
        for right, patterns in grants(identity).items():
            keys = sorted(f"{ns.strip('/')}/{p}" for ns in namespaces for p in patterns)
            if right in ROS_GRAPH.get(identity, ()):
                keys += [k for d in ros2_domains for k in ros_graph_keys(d)]
            if not keys:
                continue
            by_flow: dict[str, list[str]] = {}
            for message, flow in MESSAGES[right]:
                by_flow.setdefault(flow, []).append(message)
            for flow, messages in sorted(by_flow.items()):
                rid = f"{_rule_id(identity, right)}-{flow}"
                rules.append({"id": rid, "messages": messages, "flows": [flow], "permission": "allow",
                              "key_exprs": keys})
                ids.append(rid)
        if ids:
            policies.append({"id": f"{identity}-policy", "rules": ids, "subjects": [identity]})
    # another router of the deployment (a mesh: robot-side and operator-side routers, both holding the router
    # certificate) relays what its own clients may do, which it checks itself: it gets every message on the
    # namespaces, both ways
    subjects.append({"id": "router", "cert_common_names": ["router"]})
    mesh = sorted(f"{ns.strip('/')}/**" for ns in namespaces)
    for flow in ("ingress", "egress"):
        rules.append({"id": f"router-mesh-{flow}", "messages": MESH_MESSAGES, "flows": [flow], "permission": "allow",
                      "key_exprs": mesh})
    policies.append({"id": "router-policy", "rules": ["router-mesh-ingress", "router-mesh-egress"],
                     "subjects": ["router"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def table_markdown() -> str:
    """The access table as Markdown (identity columns, one key per line), for the docs and the closing note."""
    names = [n for n in IDENTITIES if n != "router"]
    short = {"publish": "pub", "subscribe": "sub", "serve": "serve", "query": "query", "token": "token",
             "watch": "watch"}
    lines = ["| key | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for suffix, row in ACCESS.items():
        cells = [", ".join(short[r] for r in row[n]) or "-" for n in names]
        lines.append(f"| `{{ns}}/{suffix}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)

