"""Check the gateway's TF against pyzeros, an rmw_zenoh implementation nobody here wrote (its own CDR through
cyclonedds-idl, its own type hashes through ros2_pyterfaces): it plays the robot's TF publishers and its lidar.

Run it against `footstep up --ros2`, with pyzeros installed in an environment of its own (not a dev dependency):

    footstep up --ros2 --listen tcp/127.0.0.1:7461 &
    python scripts/ros2_interop_tf_pyzeros.py --port 7461 --namespace footstep

With pyzeros it publishes a static base_link -> lidar_link (pitched down) and a dynamic world -> base_link on
/tf_static and /tf, a floor with a box as a PointCloud2 in lidar_link, and reads l_sole, r_sole and
base_footprint back from /tf. Then it asks the terrain (a plain Zenoh query in JSON) for the map, clears it,
sends the same floor in world and compares the two maps. pyzeros has no transient-local publisher yet, so its
/tf_static is volatile and re-sent every 0.5 s (the gateway's transient-local subscription takes live samples
too). Imports nothing of this project. Exit 0 when the maps agree (p95 <= 5 mm) and the sole frames came back.
"""

import argparse
import asyncio
import json
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

MOUNT = ([0.12, 0.0, 0.45], 0.5)  # lidar on base_link: offset (m), pitch down (rad)
BASE = ([0.3, -0.2, 1.05], 0.3)   # base_link in world: position (m), yaw (rad)


def quat_pitch(a: float) -> list[float]:
    return [0.0, float(np.sin(a / 2)), 0.0, float(np.cos(a / 2))]


def quat_yaw(a: float) -> list[float]:
    return [0.0, 0.0, float(np.sin(a / 2)), float(np.cos(a / 2))]


def rot_pitch(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_yaw(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def floor() -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(-0.6, 3.0, 0.02) + 0.01, np.arange(-1.2, 1.2, 0.02) + 0.01)
    z = np.where((xs > 1.6) & (xs < 2.0) & (np.abs(ys) < 0.3), 0.15, 0.0)
    return np.stack([xs.ravel(), ys.ravel(), z.ravel()], axis=1)


def in_lidar(world: np.ndarray) -> np.ndarray:
    """World points in lidar_link: the inverse of world <- base_link <- lidar_link, computed here by hand."""
    r = rot_yaw(BASE[1]) @ rot_pitch(MOUNT[1])
    t = np.asarray(BASE[0]) + rot_yaw(BASE[1]) @ np.asarray(MOUNT[0])
    return (world - t) @ r


def query(session: zenoh.Session, key: str, req: dict, timeout: float = 10.0) -> dict:
    for r in session.get(key, payload=json.dumps(req).encode(), encoding=zenoh.Encoding.APPLICATION_JSON,
                         timeout=timeout):
        if r.ok is not None:
            return json.loads(r.ok.payload.to_bytes())
        raise RuntimeError(f"{key}: {r.err.payload.to_bytes()[:300]!r}")
    raise RuntimeError(f"{key}: no reply")


async def run(args: argparse.Namespace, session: zenoh.Session) -> dict:
    import pyzeros
    from ros2_pyterfaces.cyclone.builtin_interfaces.msg import Time
    from ros2_pyterfaces.cyclone.geometry_msgs.msg import Quaternion, Transform, TransformStamped, Vector3
    from ros2_pyterfaces.cyclone.idl import IdlStruct, types
    from ros2_pyterfaces.cyclone.sensor_msgs.msg import PointCloud2, PointField
    from ros2_pyterfaces.cyclone.std_msgs.msg import Header

    @dataclass
    class TFMessage(IdlStruct, typename="tf2_msgs/msg/TFMessage"):
        transforms: types.sequence[TransformStamped] = field(default_factory=list)

    def header(frame: str, stamp_ns: int | None = None) -> Header:
        sec, nsec = divmod(time.time_ns() if stamp_ns is None else stamp_ns, 1_000_000_000)
        return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame)

    def ts(parent: str, child: str, t: list[float], q: list[float]) -> TransformStamped:
        return TransformStamped(header=header(parent), child_frame_id=child,
                                transform=Transform(translation=Vector3(x=t[0], y=t[1], z=t[2]),
                                                    rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))

    ns = args.namespace
    static, dynamic = pyzeros.Pub(TFMessage, "/tf_static"), pyzeros.Pub(TFMessage, "/tf")
    clouds = pyzeros.Pub(PointCloud2, "/points")
    soles: dict = {}

    async def read_tf() -> None:
        async for msg in pyzeros.Sub(TFMessage, "/tf").listen_reliable():
            for t in msg.transforms:
                if t.child_frame_id in ("l_sole", "r_sole", "base_footprint"):
                    v = t.transform.translation
                    soles[t.child_frame_id] = (t.header.frame_id, [v.x, v.y, v.z])

    async def broadcast() -> None:
        n = 0
        while True:
            dynamic.publish(TFMessage(transforms=[ts("world", "base_link", BASE[0], quat_yaw(BASE[1]))]))
            if n % 10 == 0:
                static.publish(TFMessage(transforms=[ts("base_link", "lidar_link", MOUNT[0], quat_pitch(MOUNT[1]))]))
            n += 1
            await asyncio.sleep(0.05)

    tasks = [asyncio.create_task(read_tf()), asyncio.create_task(broadcast())]
    await asyncio.sleep(1.5)
    fields = [PointField(name=c, offset=4 * i, datatype=7, count=1) for i, c in enumerate("xyz")]
    world = floor()
    xs, ys = np.meshgrid(np.arange(-0.4, 2.8, 0.05), np.arange(-1.0, 1.0, 0.05))
    grid = np.stack([xs.ravel(), ys.ravel()], axis=1).tolist()

    async def map_of(points: np.ndarray, frame: str) -> np.ndarray:
        query(session, f"{ns}/terrain/clear", {})
        version = query(session, f"{ns}/terrain/status", {}).get("version", 0)
        pts = points.astype("<f4")
        for _ in range(3):
            clouds.publish(PointCloud2(header=header(frame), height=1, width=len(pts), fields=fields,
                                       is_bigendian=False, point_step=12, row_step=12 * len(pts), data=pts.tobytes(),
                                       is_dense=True))
            await asyncio.sleep(0.4)
        deadline = time.monotonic() + 30
        while query(session, f"{ns}/terrain/status", {}).get("version", 0) <= version:
            if time.monotonic() > deadline:
                raise RuntimeError(f"no map from the {frame} cloud")
            await asyncio.sleep(0.2)
        await asyncio.sleep(2.0)
        out = query(session, f"{ns}/terrain/query", {"positions": grid, "fields": ["height", "known"],
                                                     "format": "list"})
        h = np.array([np.nan if v is None else v for v in out["height"]], dtype=float)
        return np.where(np.asarray(out["known"], bool), h, np.nan)

    via_tf = await map_of(in_lidar(world), "lidar_link")
    in_world = await map_of(world, "world")
    deadline = time.monotonic() + 5
    while len(soles) < 3 and time.monotonic() < deadline:
        await asyncio.sleep(0.1)
    for t in tasks:
        t.cancel()
    both = np.isfinite(via_tf) & np.isfinite(in_world)
    diff = np.abs(via_tf[both] - in_world[both])
    status = query(session, f"{ns}/ros2/status", {})
    return {"cells_via_tf": int(np.isfinite(via_tf).sum()), "cells_world": int(np.isfinite(in_world).sum()),
            "cells_both": int(both.sum()), "p95_mm": round(float(np.percentile(diff, 95)) * 1e3, 3) if both.any()
            else None, "max_mm": round(float(diff.max()) * 1e3, 3) if both.any() else None, "soles": soles,
            "clouds_via_tf": status.get("clouds_via_tf"), "tf_received": (status.get("tf") or {}).get("received")}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, default=7447)
    p.add_argument("--namespace", default="footstep", help="the services' Zenoh namespace (for the terrain's map)")
    p.add_argument("--domain", type=int, default=0, help="ROS_DOMAIN_ID of the gateway")
    args = p.parse_args()
    import pyzeros
    conf = zenoh.Config.from_json5(json.dumps({"mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{args.port}"]},
                                               "scouting": {"multicast": {"enabled": False}}}))
    session = zenoh.open(conf)
    with pyzeros.auto_context(node="pyzeros_robot", zenoh_session=session, domain_id=args.domain):
        out = asyncio.run(run(args, session))
    session.close()
    print(json.dumps(out))
    ok = out["p95_mm"] is not None and out["p95_mm"] <= 5.0 and out["cells_both"] > 0.8 * out["cells_via_tf"] \
        and set(out["soles"]) == {"l_sole", "r_sole", "base_footprint"}
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
