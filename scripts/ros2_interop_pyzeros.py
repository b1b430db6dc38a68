"""Check the gateway against pyzeros, an rmw_zenoh implementation nobody here wrote, with its own CDR
(cyclonedds-idl) and its own type hashes (ros2_pyterfaces): it plays a lidar driver and RViz.

Run it against `footstep up --ros2`, with pyzeros installed in an environment of its own (not a dev dependency):

    footstep up --ros2 --listen tcp/127.0.0.1:7461 &
    python scripts/ros2_interop_pyzeros.py --port 7461

It publishes a flat-ground PointCloud2 on /points and a PoseStamped on /goal_pose, and waits for the Path, the
MarkerArray and the walk state's FINISHED with pyzeros subscriptions. Imports nothing of this project.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time

import numpy as np
import zenoh


async def run(args: argparse.Namespace) -> dict:
    import pyzeros
    from ros2_pyterfaces.cyclone.builtin_interfaces.msg import Time
    from ros2_pyterfaces.cyclone.geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
    from ros2_pyterfaces.cyclone.nav_msgs.msg import Path
    from ros2_pyterfaces.cyclone.sensor_msgs.msg import PointCloud2, PointField
    from ros2_pyterfaces.cyclone.std_msgs.msg import Header, String
    from ros2_pyterfaces.cyclone.visualization_msgs.msg import MarkerArray

    def header() -> Header:
        now = time.time()
        return Header(stamp=Time(sec=int(now), nanosec=int((now % 1) * 1e9)), frame_id="world")

    seen: dict = {"states": []}
    got_path, got_markers, finished = asyncio.Event(), asyncio.Event(), asyncio.Event()

    async def follow(sub, on) -> None:
        async for msg in sub.listen_reliable():
            on(msg)

    def on_path(msg) -> None:
        seen["path"] = [(p.pose.position.x, p.pose.position.y, p.header.frame_id) for p in msg.poses]
        got_path.set()

    def on_markers(msg) -> None:
        seen["markers"] = [(m.action, m.text, round(m.color.r, 2)) for m in msg.markers]
        got_markers.set()

    def on_state(msg) -> None:
        seen["states"].append(json.loads(msg.data).get("state"))
        if seen["states"][-1] == "FINISHED":
            finished.set()

    tasks = [asyncio.create_task(follow(pyzeros.Sub(Path, "/footstep_plan"), on_path)),
             asyncio.create_task(follow(pyzeros.Sub(MarkerArray, "/footstep_markers"), on_markers)),
             asyncio.create_task(follow(pyzeros.Sub(String, "/footstep_walk_state"), on_state))]
    clouds = pyzeros.Pub(PointCloud2, "/points")
    goals = pyzeros.Pub(PoseStamped, "/goal_pose")
    await asyncio.sleep(1.0)
    xs, ys = np.meshgrid(np.arange(-1.0, args.goal[0] + 1.5, 0.01), np.arange(-1.0, 1.0, 0.01))
    pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1).astype("<f4")
    fields = [PointField(name=c, offset=4 * i, datatype=7, count=1) for i, c in enumerate("xyz")]
    for _ in range(5):
        clouds.publish(PointCloud2(header=header(), height=1, width=len(pts), fields=fields, is_bigendian=False,
                                   point_step=12, row_step=12 * len(pts), data=pts.tobytes(), is_dense=True))
        await asyncio.sleep(0.3)
    await asyncio.sleep(1.0)
    goals.publish(PoseStamped(header=header(), pose=Pose(position=Point(x=args.goal[0], y=args.goal[1], z=0.0),
                                                          orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))))
    try:
        await asyncio.wait_for(asyncio.gather(got_path.wait(), got_markers.wait(), finished.wait()), args.timeout)
        seen["walked"] = True
    except TimeoutError:
        seen["walked"] = False
    for t in tasks:
        t.cancel()
    return seen


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, default=7447)
    p.add_argument("--goal", type=float, nargs=2, default=(1.5, 0.0))
    p.add_argument("--timeout", type=float, default=60.0)
    args = p.parse_args()
    import pyzeros
    conf = zenoh.Config.from_json5(json.dumps({"mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{args.port}"]},
                                               "scouting": {"multicast": {"enabled": False}}}))
    session = zenoh.open(conf)
    with pyzeros.auto_context(node="pyzeros_rviz", zenoh_session=session):
        seen = asyncio.run(run(args))
    session.close()
    print(json.dumps({"path_poses": len(seen.get("path", [])), "last_pose": (seen.get("path") or [None])[-1],
                      "markers": len(seen.get("markers", [])), "walk_states": sorted(set(seen["states"])),
                      "walked": seen["walked"]}))
    return 0 if seen["walked"] else 1


if __name__ == "__main__":
    sys.exit(main())
