"""Write tests/ros2/golden_cdr.json: reference CDR bytes made by ROS 2 itself (rclpy's serialize_message, Jazzy).

Run with the ROS 2 Jazzy wheels from PyPI in an environment of their own (they bring their own numpy, empy, ...):

    python -m venv /tmp/rclpy && /tmp/rclpy/bin/pip install ros-jazzy-rclpy ros-jazzy-rmw-fastrtps-cpp \\
        ros-jazzy-geometry-msgs ros-jazzy-nav-msgs ros-jazzy-visualization-msgs ros-jazzy-sensor-msgs
    /tmp/rclpy/bin/python scripts/ros2_rclpy_golden.py

Each case is a message the gateway reads (RViz's goal, a driver's cloud) or one it must write for a fixed plan
(its Path, its MarkerArray, its walk state), built here with ROS's own message classes; tests/ros2/test_cdr.py
checks rosbags reads them and the gateway writes exactly these bytes. Imports nothing of this project.
"""
from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3
from nav_msgs.msg import Path as RosPath
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header, String
from visualization_msgs.msg import Marker, MarkerArray

OUT = Path(__file__).resolve().parent.parent / "tests" / "ros2" / "golden_cdr.json"
STAMP = (1_700_000_000, 5)
#: the plan the gateway is given in the test: (index, leg, x, y, z, qz, qw, risk, valid); unit quaternions exact
#: in float64, as the project normalises every quaternion it reads
PLAN = [(0, "left", 0.0, 0.11, 0.0, 0.0, 1.0, 0.0, True), (1, "right", 0.0, -0.11, 0.0, 0.0, 1.0, 0.0, True),
        (2, "left", 0.3, 0.12, 0.05, 0.6, 0.8, 0.25, True),
        (3, "right", 0.55, -0.1, 0.05, 0.0, 1.0, 0.5, False)]


def header(frame: str = "world", stamp: tuple[int, int] = STAMP) -> Header:
    return Header(stamp=Time(sec=stamp[0], nanosec=stamp[1]), frame_id=frame)


def pose(x: float, y: float, z: float, qz: float, qw: float) -> Pose:
    return Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=0.0, y=0.0, z=qz, w=qw))


def cases() -> dict[str, tuple[str, object]]:
    goal = PoseStamped(header=header(), pose=pose(1.5, -0.25, 0.0, 0.3826834324, 0.9238795325))
    pts = [(0.5, 0.0, 0.01), (1.0, 0.25, -0.02), (2.0, -1.0, 0.3)]
    data = b"".join(struct.pack("<fffI", *p, 7) for p in pts)
    cloud = PointCloud2(header=header(), height=1, width=3, is_bigendian=False, point_step=16, row_step=48,
                        fields=[PointField(name=c, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                                for i, c in enumerate("xyz")] +
                               [PointField(name="intensity", offset=12, datatype=PointField.UINT32, count=1)],
                        data=list(data), is_dense=True)
    path = RosPath(header=header(), poses=[PoseStamped(header=header(), pose=pose(*s[2:7])) for s in PLAN])
    markers = [Marker(header=header(), ns="footsteps", id=0, type=Marker.CUBE, action=Marker.DELETEALL,
                      scale=Vector3(x=1.0, y=1.0, z=1.0), color=ColorRGBA(r=0.0, g=0.0, b=0.0, a=0.0))]
    markers[0].texture.header = header("", (0, 0))
    for s in PLAN:
        risk = s[7] if s[8] else 1.0
        m = Marker(header=header(), ns="footsteps", id=s[0], type=Marker.CUBE, action=Marker.ADD, pose=pose(*s[2:7]),
                   scale=Vector3(x=0.26, y=0.14, z=0.02), color=ColorRGBA(r=risk, g=1.0 - risk, b=0.0, a=0.85),
                   text=s[1])
        m.texture.header = header("", (0, 0))
        markers.append(m)
    state = String(data=json.dumps({"currently_executing": 3, "error_code": None, "first_changeable": 4,
                                    "last_performed": 2, "message": "", "plan_id": "p1", "queue_size": 2,
                                    "state": "ACTIVE", "stopped": False, "walk_id": 1}, sort_keys=True))
    return {"goal": ("geometry_msgs/msg/PoseStamped", goal), "cloud": ("sensor_msgs/msg/PointCloud2", cloud),
            "path": ("nav_msgs/msg/Path", path), "markers": ("visualization_msgs/msg/MarkerArray",
                                                             MarkerArray(markers=markers)),
            "walk_state": ("std_msgs/msg/String", state)}


def main() -> int:
    doc = {"generated_by": "scripts/ros2_rclpy_golden.py (rclpy serialize_message, ROS 2 Jazzy wheels)",
           "stamp": list(STAMP), "plan": [list(s) for s in PLAN],
           "cases": {k: {"type": t, "cdr": serialize_message(m).hex()} for k, (t, m) in cases().items()}}
    OUT.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
