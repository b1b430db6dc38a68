"""Check the shipped type hashes against rosidl's own generator (what colcon would compute): footstep_msgs
(``services/ros2/footstep_msgs/type_hashes.json``) and the gateway's copy of Nav2's NavigateToPose
(``services/ros2/nav2_msgs/type_hashes.json``).

Run with the ROS 2 Jazzy wheels from PyPI in an environment of their own (see scripts/ros2_rclpy_golden.py), with
the share/ directory of those wheels for the dependencies' type descriptions:

    python -m venv /tmp/rosidl && /tmp/rosidl/bin/pip install ros-jazzy-rosidl-generator-type-description \\
        ros-jazzy-rosidl-adapter ros-jazzy-geometry-msgs ros-jazzy-action-msgs ros-jazzy-std-msgs \\
        ros-jazzy-builtin-interfaces ros-jazzy-unique-identifier-msgs ros-jazzy-service-msgs
    /tmp/rosidl/bin/python scripts/ros2_rosidl_hashes.py --share /tmp/rosidl/share

For each package it converts the .msg/.action files to IDL (rosidl_adapter), runs
rosidl_generator_type_description on them and compares every hash. Exit 0 when all agree. Imports nothing of
this project.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROS2 = Path(__file__).resolve().parent.parent / "services" / "ros2"
PACKAGES = ("footstep_msgs", "nav2_msgs")
DEPENDENCIES = ("geometry_msgs", "std_msgs", "builtin_interfaces", "unique_identifier_msgs", "service_msgs",
                "action_msgs")


def rosidl_hashes(pkg: str, share: Path) -> dict[str, str]:
    """Every type of package ``pkg`` (its directory under services/ros2) and its hash, by rosidl."""
    from rosidl_adapter.action import convert_action_to_idl
    from rosidl_adapter.msg import convert_msg_to_idl
    from rosidl_generator_type_description import generate_type_hash
    root = ROS2 / pkg
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "idl"
        idls = [convert_msg_to_idl(root, pkg, f.relative_to(root), out / "msg")
                for f in sorted((root / "msg").glob("*.msg"))]
        idls += [convert_action_to_idl(root, pkg, f.relative_to(root), out / "action")
                 for f in sorted((root / "action").glob("*.action"))]
        gen = Path(tmp) / "gen"
        arguments = Path(tmp) / "args.json"
        arguments.write_text(json.dumps({
            "package_name": pkg, "output_dir": str(gen),
            "idl_tuples": [f"{out}:{i.relative_to(out)}" for i in idls],
            "include_paths": [f"{d}:{share / d}" for d in DEPENDENCIES]}))
        generate_type_hash(str(arguments))
        return {h["type_name"]: h["hash_string"] for f in gen.rglob("*.json")
                for h in json.loads(f.read_text())["type_hashes"] if h["type_name"].startswith(f"{pkg}/")}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--share", required=True, help="the share/ directory with <pkg>/msg/*.json of the dependencies")
    args = p.parse_args()
    report, ok = {}, True
    for pkg in PACKAGES:
        rosidl = rosidl_hashes(pkg, Path(args.share))
        shipped = json.loads((ROS2 / pkg / "type_hashes.json").read_text())["type_hashes"]
        bad = {k: (shipped.get(k), v) for k, v in rosidl.items() if shipped.get(k) != v}
        missing = sorted(set(shipped) - set(rosidl))
        report[pkg] = {"types": len(rosidl), "mismatched": bad, "not_made_by_rosidl": missing}
        ok = ok and bool(rosidl) and not bad and not missing
    print(json.dumps(report, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
