"""Check services/ros2/footstep_msgs/type_hashes.json against rosidl's own generator (what colcon would compute).

Run with the ROS 2 Jazzy wheels from PyPI in an environment of their own (see scripts/ros2_rclpy_golden.py), with
the share/ directory of those wheels for the dependencies' type descriptions:

    /tmp/rclpy/bin/python scripts/ros2_rosidl_hashes.py --share /tmp/rclpy/share

It converts the package's .msg/.action files to IDL (rosidl_adapter), runs rosidl_generator_type_description
on them and compares every footstep_msgs hash. Exit 0 when all agree. Imports nothing of this project.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "services" / "ros2" / "footstep_msgs"
DEPENDENCIES = ("geometry_msgs", "std_msgs", "builtin_interfaces", "unique_identifier_msgs", "service_msgs",
                "action_msgs")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--share", required=True, help="the share/ directory with <pkg>/msg/*.json of the dependencies")
    args = p.parse_args()
    from rosidl_adapter.action import convert_action_to_idl
    from rosidl_adapter.msg import convert_msg_to_idl
    from rosidl_generator_type_description import generate_type_hash
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "idl"
        idls = [convert_msg_to_idl(PKG, "footstep_msgs", f.relative_to(PKG), out / "msg")
                for f in sorted((PKG / "msg").glob("*.msg"))]
        idls += [convert_action_to_idl(PKG, "footstep_msgs", f.relative_to(PKG), out / "action")
                 for f in sorted((PKG / "action").glob("*.action"))]
        gen = Path(tmp) / "gen"
        arguments = Path(tmp) / "args.json"
        arguments.write_text(json.dumps({
            "package_name": "footstep_msgs", "output_dir": str(gen),
            "idl_tuples": [f"{out}:{i.relative_to(out)}" for i in idls],
            "include_paths": [f"{d}:{Path(args.share) / d}" for d in DEPENDENCIES]}))
        generate_type_hash(str(arguments))
        rosidl = {h["type_name"]: h["hash_string"] for f in gen.rglob("*.json")
                  for h in json.loads(f.read_text())["type_hashes"] if h["type_name"].startswith("footstep_msgs/")}
    shipped = json.loads((PKG / "type_hashes.json").read_text())["type_hashes"]
    bad = {k: (shipped.get(k), v) for k, v in rosidl.items() if shipped.get(k) != v}
    missing = sorted(set(shipped) - set(rosidl))
    print(json.dumps({"types": len(rosidl), "mismatched": bad, "not_made_by_rosidl": missing}, indent=1))
    return 0 if rosidl and not bad and not missing else 1


if __name__ == "__main__":
    sys.exit(main())
