"""The ROS 2 types the gateway speaks: rosbags' typestore, plus ``footstep_msgs`` and the service and action types
rosbags does not have, with their RIHS01 type hashes.

rosbags serialises CDR and hashes message types; a service or action type is hashed the way rosidl does it, as a
message-like type whose fields are its parts (``request_message``/``response_message``/``event_message``, and
``goal``/``result``/``feedback``/``send_goal_service``/``get_result_service``/``feedback_message``). The
``footstep_msgs`` definitions are read from the colcon package shipped beside this module, so the files a ROS 2
user builds and the hashes the gateway announces come from one source.
"""
from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from services.ros2.wire import HUMBLE_HASH

PACKAGE_DIR = Path(__file__).resolve().parent / "footstep_msgs"
HASH_FILE = PACKAGE_DIR / "type_hashes.json"
ACTION = "footstep_msgs/action/PlanFootsteps"
#: Nav2's walk action, served beside PlanFootsteps (its definition: ``nav2_msgs/action/NavigateToPose.action``).
NAVIGATE = "nav2_msgs/action/NavigateToPose"
NAV2_DIR = Path(__file__).resolve().parent / "nav2_msgs"
NAV2_FILE = NAV2_DIR / "action" / "NavigateToPose.action"
NAV2_HASH_FILE = NAV2_DIR / "type_hashes.json"
#: Humble's NavigateToPose result, before Nav2 gave it error_code and error_msg (Iron on).
NAV2_HUMBLE_RESULT = "std_msgs/Empty result"
#: The standard types the gateway uses, by role.
POINTS = "sensor_msgs/msg/PointCloud2"
POSE = "geometry_msgs/msg/PoseStamped"
PATH = "nav_msgs/msg/Path"
MARKERS = "visualization_msgs/msg/MarkerArray"
STRING = "std_msgs/msg/String"
TF = "tf2_msgs/msg/TFMessage"
CANCEL = "action_msgs/srv/CancelGoal"
STATUS = "action_msgs/msg/GoalStatusArray"
DISTROS = {"jazzy": Stores.ROS2_JAZZY, "kilted": Stores.ROS2_KILTED, "humble": Stores.ROS2_HUMBLE}
_SERVICE_EVENT_INFO = "service_msgs/msg/ServiceEventInfo"


def service_definitions(srv: str, request: str, response: str) -> dict[str, Any]:
    """rosbags definitions of service ``srv`` (``pkg/srv/Name`` or an action's ``pkg/action/Name_SendGoal``) and its
    implicit Request/Response/Event types."""
    defs: dict[str, Any] = {}
    defs.update(get_types_from_msg(request, f"{srv}_Request"))
    defs.update(get_types_from_msg(response, f"{srv}_Response"))
    defs.update(get_types_from_msg(f"{_SERVICE_EVENT_INFO} info\n{srv}_Request[<=1] request\n"
                                   f"{srv}_Response[<=1] response", f"{srv}_Event"))
    defs.update(get_types_from_msg(f"{srv}_Request request_message\n{srv}_Response response_message\n"
                                   f"{srv}_Event event_message", srv))
    return _srv_names(defs)


def _srv_names(value: Any) -> Any:
    """rosbags files every type it parses under ``msg`` or ``action``; put ``pkg/srv/msg/X`` back to ``pkg/srv/X``."""
    if isinstance(value, str):
        return value.replace("/srv/msg/", "/srv/")
    if isinstance(value, tuple):
        return tuple(_srv_names(v) for v in value)
    if isinstance(value, list):
        return [_srv_names(v) for v in value]
    if isinstance(value, dict):
        return {_srv_names(k): _srv_names(v) for k, v in value.items()}
    return value


def action_definitions(action: str, goal: str, result: str, feedback: str) -> dict[str, Any]:
    """rosbags definitions of ``pkg/action/Name`` and the types rosidl derives from it (the two services, the
    feedback message and the action type itself)."""
    defs: dict[str, Any] = {}
    for part, text in (("Goal", goal), ("Result", result), ("Feedback", feedback)):
        defs.update(get_types_from_msg(text, f"{action}_{part}"))
    uuid = "unique_identifier_msgs/msg/UUID goal_id"
    defs.update(service_definitions(f"{action}_SendGoal", f"{uuid}\n{action}_Goal goal",
                                    "bool accepted\nbuiltin_interfaces/msg/Time stamp"))
    defs.update(service_definitions(f"{action}_GetResult", uuid, f"int8 status\n{action}_Result result"))
    defs.update(get_types_from_msg(f"{uuid}\n{action}_Feedback feedback", f"{action}_FeedbackMessage"))
    defs.update(get_types_from_msg(
        f"{action}_Goal goal\n{action}_Result result\n{action}_Feedback feedback\n"
        f"{action}_SendGoal send_goal_service\n{action}_GetResult get_result_service\n"
        f"{action}_FeedbackMessage feedback_message", action))
    return defs


def split_action(text: str) -> tuple[str, str, str]:
    """The goal, result and feedback parts of an ``.action`` file."""
    parts = [p for p in _split_lines(text)]
    if len(parts) != 3:
        raise ValueError(f"an action definition has 3 parts separated by '---', not {len(parts)}")
    return parts[0], parts[1], parts[2]


def _split_lines(text: str) -> list[str]:
    parts, cur = [], []
    for line in text.splitlines():
        if line.strip() == "---":
            parts.append("\n".join(cur))
            cur = []
        else:
            cur.append(line)
    parts.append("\n".join(cur))
    return parts


def _fix_char(ts: Typestore) -> None:
    """rosbags keeps ROS 1's ``char`` in ROS 2 types; rosidl reads it as ``uint8`` (same byte on the wire), and the
    type hash of every type using it (``service_msgs/msg/ServiceEventInfo``, so every service) depends on that."""
    ts.fielddefs = dict(ts.fielddefs)
    for name, (consts, fields) in list(ts.fielddefs.items()):
        if "'char'" in repr(fields):
            ts.fielddefs[name] = (consts, [(n, _char_to_uint8(desc)) for n, desc in fields])


def _char_to_uint8(desc: Any) -> Any:
    if isinstance(desc, tuple):
        return tuple("uint8" if d == "char" else _char_to_uint8(d) for d in desc)
    return desc


def navigate_definitions(distro: str = "jazzy") -> dict[str, Any]:
    """``nav2_msgs/action/NavigateToPose`` and its derived types as ``distro``'s Nav2 defines them."""
    goal, result, feedback = split_action(NAV2_FILE.read_text(encoding="utf-8"))
    return action_definitions(NAVIGATE, goal, NAV2_HUMBLE_RESULT if distro == "humble" else result, feedback)


def footstep_definitions() -> dict[str, Any]:
    """``footstep_msgs`` from the shipped package's ``.msg`` and ``.action`` files."""
    defs: dict[str, Any] = {}
    for f in sorted((PACKAGE_DIR / "msg").glob("*.msg")):
        defs.update(get_types_from_msg(f.read_text(encoding="utf-8"), f"footstep_msgs/msg/{f.stem}"))
    for f in sorted((PACKAGE_DIR / "action").glob("*.action")):
        defs.update(action_definitions(f"footstep_msgs/action/{f.stem}", *split_action(f.read_text(encoding="utf-8"))))
    return defs


@functools.cache
def typestore(distro: str = "jazzy") -> Typestore:
    """The distro's standard types plus footstep_msgs, NavigateToPose, CancelGoal and their service/action parts."""
    if distro not in DISTROS:
        raise ValueError(f"ROS 2 distro {distro!r} is not one of {', '.join(DISTROS)}")
    ts = get_typestore(DISTROS[distro])
    _fix_char(ts)
    defs = footstep_definitions()
    defs.update(navigate_definitions(distro))
    defs.update(service_definitions(CANCEL, "action_msgs/msg/GoalInfo goal_info",
                                    "int8 ERROR_NONE=0\nint8 ERROR_REJECTED=1\nint8 ERROR_UNKNOWN_GOAL_ID=2\n"
                                    "int8 ERROR_GOAL_TERMINATED=3\nint8 return_code\n"
                                    "action_msgs/msg/GoalInfo[] goals_canceling"))
    ts.register(_resolvable({k: v for k, v in defs.items() if k not in ts.fielddefs}, set(ts.fielddefs)))
    return ts


def _resolvable(defs: dict[str, Any], known: set[str]) -> dict[str, Any]:
    """``defs`` without the types that name a type nobody defines (Humble has no ``service_msgs``, so no service
    Event types, and no service or action hash either: it only needs the request, response and action parts)."""
    defs = dict(defs)
    while True:
        names = known | set(defs)
        missing = [k for k, (_, fields) in defs.items() if any(t not in names for t in _nested(fields))]
        if not missing:
            return defs
        for k in missing:
            del defs[k]


def _nested(value: Any) -> list[str]:
    """The message type names a rosbags field list refers to."""
    out: list[str] = []
    if isinstance(value, (list, tuple)):
        if len(value) == 2 and getattr(value[0], "name", None) == "NAME" and isinstance(value[1], str):
            return [value[1]]
        for v in value:
            out.extend(_nested(v))
    return out


def type_hash(type_name: str, distro: str = "jazzy") -> str:
    """The RIHS01 hash rmw_zenoh puts in keys and tokens (Humble: its placeholder)."""
    if distro == "humble":
        return HUMBLE_HASH
    return typestore(distro).hash_rihs01(type_name)


def footstep_hashes(distro: str = "jazzy") -> dict[str, str]:
    """Every footstep_msgs type and its hash, as the hash file lists them."""
    return {name: type_hash(name, distro) for name in sorted(footstep_definitions())}


def navigate_hashes(distro: str = "jazzy") -> dict[str, str]:
    """Every NavigateToPose type and its hash (Jazzy and Kilted agree), as its hash file lists them."""
    return {name: type_hash(name, distro) for name in sorted(navigate_definitions(distro))}


def write_hash_file(path: Path = HASH_FILE, hashes: dict[str, str] | None = None) -> None:
    """Regenerate ``footstep_msgs/type_hashes.json`` (``python -m services.ros2.types``), or ``path`` with
    ``hashes``."""
    doc = {"generated_by": "python -m services.ros2.types", "type_hashes": footstep_hashes() if hashes is None
           else hashes}
    path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    write_hash_file()
    write_hash_file(NAV2_HASH_FILE, navigate_hashes())
    print(f"wrote {HASH_FILE} and {NAV2_HASH_FILE}")
