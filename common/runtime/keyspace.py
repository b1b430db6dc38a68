"""The key space: every key under ``{ns}``, who owns it, what it carries and how large a payload may be.

This table is the single source for the size limits the decode guard applies, for the generated key-space
reference (``docs/keyspace.md``) and for the access-control rules of a secured deployment, so a new key
cannot be added in one place and forgotten in another.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

KIB = 1024
MIB = 1024 * KIB

#: Payload overhead allowed on top of a point cloud's float32/float64 data (metadata, sensor origin).
POINTS_OVERHEAD = 64 * KIB
#: Points a cloud may carry unless the terrain role's parameters say otherwise (``terrain/max_points``).
DEFAULT_MAX_POINTS = 2_000_000


@dataclass(frozen=True)
class KeySpec:
    """One key (``suffix`` under ``{ns}``; ``{name}`` parts match one chunk) of the framework."""

    suffix: str
    kind: str  # queryable | publisher | subscriber | publisher + queryable | liveliness token | bridge
    owner: str  # the service that declares it ("each" for every service, "robot" for the robot side)
    purpose: str
    max_bytes: int = 64 * KIB  # the largest payload its receiver accepts (request, sample)

    @property
    def pattern(self) -> str:
        """The Zenoh key expression of the suffix, with every ``{name}`` chunk as ``*``."""
        return re.sub(r"\{[^}]+\}", "*", self.suffix)

    def matches(self, suffix: str) -> bool:
        """Whether a concrete (or wildcard) suffix is this key."""
        own = self.pattern.split("/")
        other = suffix.split("/")
        return len(own) == len(other) and all(a == "*" or a == b or b == "*" for a, b in zip(own, other))


KEYS: tuple[KeySpec, ...] = (
    KeySpec("terrain/points", "subscriber", "terrain", "point clouds in (world frame, with sensor origin)",
            DEFAULT_MAX_POINTS * 16 + POINTS_OVERHEAD),
    KeySpec("terrain/update", "publisher", "terrain",
            "incremental map updates (changed cells, quantised and compressed; map version)",
            64 * MIB),
    KeySpec("terrain/map", "queryable", "terrain", "full snapshot for late joiners (versioned)"),
    KeySpec("terrain/query", "queryable", "terrain", "height / normal / support at given positions", 4 * MIB),
    KeySpec("terrain/save", "queryable", "terrain", "save the map under a name in the service's state directory"),
    KeySpec("terrain/load", "queryable", "terrain", "load a map saved under a name"),
    KeySpec("terrain/clear", "queryable", "terrain",
            "empty the map (a new map id, so replicas resync); operator only"),
    KeySpec("terrain/status", "queryable", "terrain",
            "fusion metrics, map version, active parameter set, where a restored map came from"),
    KeySpec("planner/plan", "queryable", "planner", "StepPlanRequest -> StepPlanResult", 1 * MIB),
    KeySpec("planner/feedback", "publisher", "planner", "progress: expansions, best plan so far, epsilon, time",
            16 * MIB),
    KeySpec("planner/cancel", "queryable", "planner", "preempt a running request by id"),
    KeySpec("planner/edit_step", "queryable", "planner", "operator: edit one step, re-aligned to the terrain",
            16 * MIB),
    KeySpec("planner/update_plan", "queryable", "planner", "operator: re-align and re-check a whole plan",
            16 * MIB),
    KeySpec("planner/stitch", "queryable", "planner", "operator: stitch two plans at a pivot step", 16 * MIB),
    KeySpec("planner/replan", "queryable", "planner",
            "operator: replan from and/or to a step, keeping the other steps", 16 * MIB),
    KeySpec("planner/check_goal", "queryable", "planner",
            "which candidate goals a plan would accept now (navigation picks the farthest)", 1 * MIB),
    KeySpec("planner/body_path", "queryable", "planner",
            "a path for the robot's body through waypoints to a goal, over the map's traversability", 256 * KIB),
    KeySpec("planner/body_path/result", "publisher", "planner", "the latest body path, as the query's reply",
            4 * MIB),
    KeySpec("planner/status", "queryable", "planner",
            "running and queued requests, parameter set, plugins, terrain version"),
    KeySpec("params/sets/{name}", "queryable", "params", "get one set (`*` lists all)"),
    KeySpec("params/update", "queryable", "params", "create/modify a set, durable before the reply",
            1 * MIB + 16 * KIB),
    KeySpec("params/activate", "queryable", "params", "make a set active for a service role"),
    KeySpec("params/active/{role}", "publisher + queryable", "params",
            "the param-set message; roles `planner`, `terrain`, `step_control`", 2 * MIB),
    KeySpec("params/applied/{service}", "publisher + queryable", "each",
            "what a service did with the last param-set message of its role: applied, or refused and why"),
    KeySpec("step_control/execute", "queryable", "step_control", "execute or update (stitch) a plan", 16 * MIB),
    KeySpec("step_control/command", "queryable", "step_control", "pause, resume, stop"),
    KeySpec("step_control/emergency_stop", "queryable", "step_control",
            "halt now (a key of its own, so the robot identity may stop the walk and do nothing else)"),
    KeySpec("step_control/status", "queryable", "step_control", "state and feedback, for read-only clients"),
    KeySpec("step_control/navigation", "subscriber", "step_control",
            "progress of the client walking the robot to a goal (replans, waits, distance to go), repeated in "
            "the feedback", 64 * KIB),
    KeySpec("step_control/feedback", "publisher", "step_control", "state, queue, indices, per-step status",
            4 * MIB),
    KeySpec("step_control/bridge/step", "bridge", "step_control",
            "the Zenoh bridge controller: the next step for an external walking controller (a newer one with the same "
            "index replaces it until the controller starts it)", 1 * MIB),
    KeySpec("step_control/bridge/stop", "bridge", "step_control",
            "the Zenoh bridge controller: stop (or emergency stop) the external walking controller, or withdraw the "
            "steps after `after` that it has not started"),
    KeySpec("step_control/bridge/done", "bridge", "robot",
            "the external walking controller reports a step started `{index, started: true}` or done "
            "`{index, ok?, message?, foot?}` (`foot`: where it actually landed)"),
    KeySpec("robot/feet", "publisher", "step_control", "the robot's current feet as they actually landed (start of the next plan)"),
    KeySpec("planner/feedback/json", "publisher", "planner",
            "planner/feedback as JSON, published while anyone subscribes", 16 * MIB),
    KeySpec("step_control/feedback/json", "publisher", "step_control",
            "step_control/feedback as JSON, published while anyone subscribes", 4 * MIB),
    KeySpec("robot/feet/json", "publisher", "step_control", "robot/feet as JSON, published while anyone subscribes"),
    KeySpec("ros2/status", "queryable", "ros2",
            "the ROS 2 gateway's counters: clouds forwarded, goals, samples dropped and why, the last goal's timing"),
    KeySpec("info/{service}", "queryable", "each", "who a service is: version, pid, host, uptime"),
    KeySpec("alive/{service}", "liveliness token", "each", "who is up"),
)


class UnknownKey(KeyError):
    """A suffix that is not in the key space."""


def spec(suffix: str) -> KeySpec:
    """The table entry of a key suffix (concrete or with ``*`` chunks); UnknownKey if it has none."""
    for k in KEYS:
        if k.matches(suffix):
            return k
    raise UnknownKey(f"{suffix!r} is not in the key space (common/runtime/keyspace.py)")


def max_bytes(suffix: str, default: int = 64 * KIB) -> int:
    """The payload limit of a key; ``default`` for keys outside the table (a plugin's own keys)."""
    try:
        return spec(suffix).max_bytes
    except UnknownKey:
        return default
