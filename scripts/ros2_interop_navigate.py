"""Drive the gateway's nav2_msgs/action/NavigateToPose with pyzeros, an rmw_zenoh implementation nobody here wrote:
its own CDR (cyclonedds-idl) and its own type hashes (ros2_pyterfaces), the action's types written out below from
Nav2's definition (pyzeros has service clients and subscriptions but no action client, so it is composed from them
the way rcl_action is: send_goal, get_result and cancel_goal services, feedback and status topics).

Run it against `footstep up --ros2`, with pyzeros installed in an environment of its own (not a dev dependency):

    python -m venv /tmp/pyzeros && /tmp/pyzeros/bin/pip install pyzeros
    footstep up --ros2 --listen tcp/127.0.0.1:7461 &
    /tmp/pyzeros/bin/python scripts/ros2_interop_navigate.py --port 7461

It maps flat ground (a PointCloud2 on /points), sends a goal 1 m ahead of --start (where the robot stands; the
origin after `footstep up`) and waits for SUCCEEDED with feedback on the way; then a goal 2.5 m further, cancels it once the robot walks, and checks CANCELING, CANCELED and that the walk state
(/footstep_walk_state) ends stopped with the feet still. Prints one JSON line; exit 0 when every check held.
Imports nothing of this project.
"""
# no `from __future__ import annotations`: ros2_pyterfaces reads the field annotations of the types below

import argparse
import asyncio
import json
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

ACTION = "nav2_msgs/action/NavigateToPose"
SUCCEEDED, CANCELING, CANCELED = 4, 2, 5


def action_types() -> dict[str, Any]:
    """NavigateToPose's goal, result, feedback and derived service and message types, and action_msgs' own."""
    from ros2_pyterfaces.cyclone import idl
    from ros2_pyterfaces.cyclone.builtin_interfaces.msg import Duration, Time
    from ros2_pyterfaces.cyclone.geometry_msgs.msg import PoseStamped
    from ros2_pyterfaces.cyclone.unique_identifier_msgs.msg import UUID
    t = idl.types

    @dataclass
    class Goal(idl.IdlStruct, typename=f"{ACTION}_Goal"):
        pose: PoseStamped = field(default_factory=PoseStamped)
        behavior_tree: str = ""

    @dataclass
    class Result(idl.IdlStruct, typename=f"{ACTION}_Result"):
        error_code: t.uint16 = 0
        error_msg: str = ""

    @dataclass
    class Feedback(idl.IdlStruct, typename=f"{ACTION}_Feedback"):
        current_pose: PoseStamped = field(default_factory=PoseStamped)
        navigation_time: Duration = field(default_factory=Duration)
        estimated_time_remaining: Duration = field(default_factory=Duration)
        number_of_recoveries: t.int16 = 0
        distance_remaining: t.float32 = 0.0

    @dataclass
    class SendGoalRequest(idl.IdlStruct, typename=f"{ACTION}_SendGoal_Request"):
        goal_id: UUID = field(default_factory=UUID)
        goal: Goal = field(default_factory=Goal)

    @dataclass
    class SendGoalResponse(idl.IdlStruct, typename=f"{ACTION}_SendGoal_Response"):
        accepted: bool = False
        stamp: Time = field(default_factory=Time)

    @dataclass
    class GetResultRequest(idl.IdlStruct, typename=f"{ACTION}_GetResult_Request"):
        goal_id: UUID = field(default_factory=UUID)

    @dataclass
    class GetResultResponse(idl.IdlStruct, typename=f"{ACTION}_GetResult_Response"):
        status: t.int8 = 0
        result: Result = field(default_factory=Result)

    @dataclass
    class FeedbackMessage(idl.IdlStruct, typename=f"{ACTION}_FeedbackMessage"):
        goal_id: UUID = field(default_factory=UUID)
        feedback: Feedback = field(default_factory=Feedback)

    @dataclass
    class GoalInfo(idl.IdlStruct, typename="action_msgs/msg/GoalInfo"):
        goal_id: UUID = field(default_factory=UUID)
        stamp: Time = field(default_factory=Time)

    @dataclass
    class GoalStatus(idl.IdlStruct, typename="action_msgs/msg/GoalStatus"):
        goal_info: GoalInfo = field(default_factory=GoalInfo)
        status: t.int8 = 0

    @dataclass
    class GoalStatusArray(idl.IdlStruct, typename="action_msgs/msg/GoalStatusArray"):
        status_list: t.sequence[GoalStatus] = field(default_factory=list)

    @dataclass
    class CancelRequest(idl.IdlStruct, typename="action_msgs/srv/CancelGoal_Request"):
        goal_info: GoalInfo = field(default_factory=GoalInfo)

    @dataclass
    class CancelResponse(idl.IdlStruct, typename="action_msgs/srv/CancelGoal_Response"):
        return_code: t.int8 = 0
        goals_canceling: t.sequence[GoalInfo] = field(default_factory=list)

    return {
        "Goal": Goal, "UUID": UUID, "Time": Time, "GoalInfo": GoalInfo, "Feedback": FeedbackMessage,
        "Status": GoalStatusArray,
        "SendGoal": idl.make_idl_service(SendGoalRequest, SendGoalResponse, typename=f"{ACTION}_SendGoal"),
        "GetResult": idl.make_idl_service(GetResultRequest, GetResultResponse, typename=f"{ACTION}_GetResult"),
        "CancelGoal": idl.make_idl_service(CancelRequest, CancelResponse, typename="action_msgs/srv/CancelGoal"),
    }


async def run(args: argparse.Namespace) -> dict[str, Any]:
    import pyzeros
    from ros2_pyterfaces.cyclone.builtin_interfaces.msg import Time
    from ros2_pyterfaces.cyclone.geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
    from ros2_pyterfaces.cyclone.sensor_msgs.msg import PointCloud2, PointField
    from ros2_pyterfaces.cyclone.std_msgs.msg import Header, String
    t_start = time.monotonic()
    A = action_types()
    name = args.action
    out: dict[str, Any] = {"hashes": {k: A[k].hash_rihs01() for k in ("SendGoal", "GetResult", "CancelGoal")}}

    def header() -> Header:
        now = time.time()
        return Header(stamp=Time(sec=int(now), nanosec=int((now % 1) * 1e9)), frame_id="world")

    feedback: list[tuple[float, bytes, Any]] = []
    statuses: list[tuple[float, dict[bytes, int]]] = []
    walk: list[tuple[float, dict]] = []

    async def follow(sub: Any, on: Any) -> None:
        async for msg in sub.listen_reliable():
            on(msg)

    tasks = [
        asyncio.create_task(follow(pyzeros.Sub(A["Feedback"], f"{name}/_action/feedback"),
                                   lambda m: feedback.append((time.monotonic(), bytes(m.goal_id.uuid), m.feedback)))),
        asyncio.create_task(follow(pyzeros.Sub(A["Status"], f"{name}/_action/status"), lambda m: statuses.append(
            (time.monotonic(), {bytes(s.goal_info.goal_id.uuid): int(s.status) for s in m.status_list})))),
        asyncio.create_task(follow(pyzeros.Sub(String, "/footstep_walk_state"),
                                   lambda m: walk.append((time.monotonic(), json.loads(m.data))))),
    ]
    send = pyzeros.Client(A["SendGoal"], f"{name}/_action/send_goal")
    result = pyzeros.Client(A["GetResult"], f"{name}/_action/get_result")
    cancel = pyzeros.Client(A["CancelGoal"], f"{name}/_action/cancel_goal")
    clouds = pyzeros.Pub(PointCloud2, "/points")
    for c in (send, result, cancel):
        await asyncio.wait_for(c.wait_for_service(), 30)
    x0, y0 = args.start
    xs, ys = np.meshgrid(np.arange(x0 - 1.0, x0 + 5.5, 0.01), np.arange(y0 - 1.2, y0 + 1.2, 0.01))
    pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1).astype("<f4")
    fields = [PointField(name=c, offset=4 * i, datatype=7, count=1) for i, c in enumerate("xyz")]
    for _ in range(5):
        clouds.publish(PointCloud2(header=header(), height=1, width=len(pts), fields=fields, is_bigendian=False,
                                   point_step=12, row_step=12 * len(pts), data=pts.tobytes(), is_dense=True))
        await asyncio.sleep(0.3)
    await asyncio.sleep(1.0)

    def status_time(gid: bytes, status: int) -> float | None:
        return next((t for t, st in statuses if st.get(gid) == status), None)

    async def goal(x: float) -> bytes:
        gid = os.urandom(16)
        pose = PoseStamped(header=header(), pose=Pose(position=Point(x=x, y=y0, z=0.0),
                                                      orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))
        req = A["SendGoal"].Request(goal_id=A["UUID"](uuid=gid), goal=A["Goal"](pose=pose, behavior_tree=""))
        resp = await asyncio.wait_for(send.call_async(req), 10)
        if not resp.accepted:
            raise RuntimeError(f"goal to x={x} rejected")
        return gid

    async def wait_status(gid: bytes, status: int, timeout: float) -> float:
        end = time.monotonic() + timeout
        while (t := status_time(gid, status)) is None:
            if time.monotonic() > end:
                raise TimeoutError(f"no status {status} for goal {gid.hex()}")
            await asyncio.sleep(0.01)
        return t

    out["setup_s"] = round(time.monotonic() - t_start, 1)
    # 1: a goal 1 m ahead is SUCCEEDED, with feedback on the way
    t_first = time.monotonic()
    first = await goal(x0 + 1.0)
    await wait_status(first, SUCCEEDED, args.timeout)
    res = await asyncio.wait_for(result.call_async(A["GetResult"].Request(goal_id=A["UUID"](uuid=first))), 10)
    mine = [f for _, g, f in feedback if g == first]
    out["reached"] = {"s": round(time.monotonic() - t_first, 1), "status": int(res.status), "error_code": int(res.result.error_code), "feedback": len(mine),
                      "distance_first_last": [round(float(mine[0].distance_remaining), 3),
                                              round(float(mine[-1].distance_remaining), 3)] if mine else None}
    # 2: a goal 3 m ahead, cancelled once the robot walks
    second = await goal(x0 + 3.5)
    end = time.monotonic() + 30
    while True:  # walking: the feedback's distance shrank by 0.3 m
        mine = [f for _, g, f in feedback if g == second]
        if mine and mine[0].distance_remaining - mine[-1].distance_remaining > 0.3:
            break
        if time.monotonic() > end:
            raise TimeoutError("the robot did not start walking to the second goal")
        await asyncio.sleep(0.02)
    t_cancel = time.monotonic()
    cresp = await asyncio.wait_for(cancel.call_async(A["CancelGoal"].Request(
        goal_info=A["GoalInfo"](goal_id=A["UUID"](uuid=second)))), 10)
    t_canceled = await wait_status(second, CANCELED, 15)
    res = await asyncio.wait_for(result.call_async(A["GetResult"].Request(goal_id=A["UUID"](uuid=second))), 10)
    await asyncio.sleep(1.5)
    after = [w for t, w in walk if t > t_cancel]
    stopped = [w for w in after if w.get("state") == "FINISHED" and w.get("stopped")]
    out["cancelled"] = {"return_code": int(cresp.return_code), "canceling_seen": status_time(second, CANCELING)
                        is not None, "status": int(res.status), "latency_s": round(t_canceled - t_cancel, 3),
                        "walk_ended_stopped": bool(stopped),
                        "active_after_canceled": any(w.get("state") == "ACTIVE" for t, w in walk if t > t_canceled),
                        "steps_after_cancel": (stopped[0]["last_performed"] - after[0]["last_performed"])
                        if stopped and after else None}
    for task in tasks:
        task.cancel()
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, default=7447)
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--action", default="/navigate_to_pose")
    p.add_argument("--start", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="where the robot's feet centre stands (world frame)")
    p.add_argument("--timeout", type=float, default=60.0)
    args = p.parse_args()
    import pyzeros
    conf = zenoh.Config.from_json5(json.dumps({
        "mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{args.port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "queries_default_timeout": 60000}))
    session = zenoh.open(conf)
    try:
        with pyzeros.auto_context(node="pyzeros_nav_client", zenoh_session=session, domain_id=args.domain):
            out = asyncio.run(run(args))
    finally:
        session.close()
    reached, cancelled = out["reached"], out["cancelled"]
    out["ok"] = bool(reached["status"] == SUCCEEDED and reached["error_code"] == 0 and reached["feedback"] >= 2
                     and cancelled["return_code"] == 0 and cancelled["canceling_seen"]
                     and cancelled["status"] == CANCELED and cancelled["walk_ended_stopped"]
                     and not cancelled["active_after_canceled"])
    print(json.dumps(out))
    return 0 if out["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
