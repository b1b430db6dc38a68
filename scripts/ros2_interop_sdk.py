"""Check the gateway against an implementation nobody here wrote: zenoh-ros2-sdk (robotis) plays RViz.

Run it against `footstep up --ros2` with zenoh-ros2-sdk installed in its own environment (it is not a dev
dependency: it loads message definitions from a directory or downloads them from git at run time):

    footstep up --ros2 --listen tcp/127.0.0.1:7461 &
    python scripts/ros2_interop_sdk.py --port 7461 --messages /path/to/share   # share/<pkg>/msg/*.msg

It publishes a flat-ground PointCloud2 on /points and a PoseStamped on /goal_pose with the SDK, and waits, with the
SDK's subscribers, for the nav_msgs/Path on /footstep_plan and for the walk state to say FINISHED. It imports
nothing of this project. Exit 0 when the robot walked to the goal.
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import numpy as np


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, default=7447)
    p.add_argument("--messages", required=True, help="a directory with <pkg>/msg/<Type>.msg (e.g. a ROS share/)")
    p.add_argument("--goal", type=float, nargs=2, default=(1.5, 0.0))
    p.add_argument("--timeout", type=float, default=60.0)
    args = p.parse_args()
    from zenoh_ros2_sdk import ROS2Publisher, ROS2Subscriber
    from zenoh_ros2_sdk.message_registry import get_registry
    reg = get_registry(args.messages)
    M = reg.get_message_class
    kw = {"router_ip": "127.0.0.1", "router_port": args.port}
    got_path, finished = threading.Event(), threading.Event()
    seen: dict = {}

    def on_path(msg) -> None:
        seen["path"] = [(p.pose.position.x, p.pose.position.y, p.header.frame_id) for p in msg.poses]
        got_path.set()

    def on_state(msg) -> None:
        seen.setdefault("states", []).append(json.loads(msg.data).get("state"))
        if seen["states"][-1] == "FINISHED":
            finished.set()

    subs = [ROS2Subscriber("/footstep_plan", "nav_msgs/msg/Path", on_path, node_name="sdk_rviz", **kw),
            ROS2Subscriber("/footstep_walk_state", "std_msgs/msg/String", on_state, node_name="sdk_rviz", **kw)]
    cloud = ROS2Publisher("/points", "sensor_msgs/msg/PointCloud2", node_name="sdk_lidar", **kw)
    goal = ROS2Publisher("/goal_pose", "geometry_msgs/msg/PoseStamped", node_name="sdk_rviz", **kw)
    xs, ys = np.meshgrid(np.arange(-1.0, args.goal[0] + 1.5, 0.01), np.arange(-1.0, 1.0, 0.01))
    pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1).astype("<f4")
    time.sleep(1.0)
    now = time.time()
    header = M("std_msgs/msg/Header")(stamp=M("builtin_interfaces/msg/Time")(sec=int(now), nanosec=int((now % 1) * 1e9)),
                                      frame_id="world")
    fields = [M("sensor_msgs/msg/PointField")(name=c, offset=4 * i, datatype=7, count=1) for i, c in enumerate("xyz")]
    for _ in range(5):
        cloud.publish(header=header, height=1, width=len(pts), fields=fields, is_bigendian=False, point_step=12,
                      row_step=12 * len(pts), data=np.frombuffer(pts.tobytes(), dtype=np.uint8), is_dense=True)
        time.sleep(0.3)
    time.sleep(1.0)
    pose = M("geometry_msgs/msg/Pose")(position=M("geometry_msgs/msg/Point")(x=args.goal[0], y=args.goal[1], z=0.0),
                                       orientation=M("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0))
    goal.publish(header=header, pose=pose)
    ok = got_path.wait(args.timeout) and finished.wait(args.timeout)
    print(json.dumps({"path_poses": len(seen.get("path", [])), "last_pose": (seen.get("path") or [None])[-1],
                      "walk_states": sorted(set(seen.get("states", []))), "walked": ok}))
    for e in [*subs, cloud, goal]:
        e.close()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
