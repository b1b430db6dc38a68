"""A stand-in for a ROS 2 node on rmw_zenoh, for the tests: it publishes, subscribes and calls services the way
rmw_zenoh does (keys with type hashes, 33-byte attachments, tokens), built from the gateway's wire and types
modules. What it checks on the way in (attachments, CDR through rosbags) is what a ROS subscriber checks."""
from __future__ import annotations

import queue
import time
from typing import Any

import numpy as np
import zenoh
import zenoh.ext as zext

from common.runtime.teardown import release_all
from services.ros2 import types, wire

WORLD = "world"


class RosMessages:
    """The ROS messages a driver or RViz sends, built with rosbags."""

    def __init__(self) -> None:
        self.ts = types.typestore()
        self.T = self.ts.types

    def header(self, frame: str = WORLD) -> Any:
        sec, nsec = divmod(time.time_ns(), 1_000_000_000)
        return self.T["std_msgs/msg/Header"](stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                             frame_id=frame)

    def pose_stamped(self, x: float, y: float, yaw: float = 0.0, frame: str = WORLD) -> Any:
        T = self.T
        pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                           orientation=T["geometry_msgs/msg/Quaternion"](
                                               x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))))
        return T[types.POSE](header=self.header(frame), pose=pose)

    def tf_message(self, transforms: list[tuple[str, str, Any, Any, int]]) -> Any:
        """A tf2_msgs/TFMessage of (parent, child, [x, y, z], [qx, qy, qz, qw], stamp_ns) transforms."""
        T = self.T
        out = []
        for parent, child, t, q, stamp_ns in transforms:
            sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
            hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                           frame_id=parent)
            tr = T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=float(t[0]), y=float(t[1]), z=float(t[2])),
                rotation=T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
            out.append(T["geometry_msgs/msg/TransformStamped"](header=hdr, child_frame_id=child, transform=tr))
        return T[types.TF](transforms=out)

    def cloud(self, points: np.ndarray, frame: str = WORLD, pad: int = 4, stamp_ns: int | None = None) -> Any:
        """A PointCloud2 of float32 x, y, z with ``pad`` bytes after each point (as drivers add intensity)."""
        T = self.T
        n = len(points)
        step = 12 + pad
        buf = np.zeros((n, step), dtype=np.uint8)
        buf[:, :12] = np.ascontiguousarray(points, dtype="<f4").view(np.uint8).reshape(n, 12)
        F = T["sensor_msgs/msg/PointField"]
        fields = [F(name=c, offset=4 * i, datatype=F.FLOAT32, count=1) for i, c in enumerate("xyz")]
        header = self.header(frame)
        if stamp_ns is not None:
            header.stamp.sec, header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return T[types.POINTS](header=header, height=1, width=n, fields=fields, is_bigendian=False,
                               point_step=step, row_step=step * n, data=buf.reshape(-1), is_dense=True)


class RosPeer(RosMessages):
    """One ROS node ("rviz2") on its own Zenoh session."""

    def __init__(self, session: zenoh.Session, domain: int, name: str = "rviz2"):
        super().__init__()
        self.session = session
        self.domain = domain
        self.info = wire.NodeInfo(domain, str(session.info.zid()), 0, "/", name)
        self._eid = 0
        self._keep: list[Any] = [session.liveliness().declare_token(wire.node_token(self.info))]

    def _endpoint(self, kind: str, name: str, type_name: str, qos: wire.QoS) -> tuple[str, wire.Sequencer]:
        self._eid += 1
        h = types.type_hash(type_name)
        token = wire.endpoint_token(self.info, self._eid, kind, name, type_name, h, qos)
        self._keep.append(self.session.liveliness().declare_token(token))
        return wire.data_key(self.domain, name, type_name, h), wire.Sequencer(wire.gid(token))

    def publisher(self, name: str, type_name: str, qos: wire.QoS = wire.QOS_DEFAULT):
        key, seq = self._endpoint("MP", name, type_name, qos)
        if qos.transient_local:  # as rmw_zenoh: late subscribers get the cache (the session needs timestamping)
            pub = zext.declare_advanced_publisher(self.session, key, cache=zext.CacheConfig(max(1, qos.depth)),
                                                  publisher_detection=True)
        else:
            pub = self.session.declare_publisher(key)
        self._keep.append(pub)

        def put(msg: Any, attach: bool = True) -> None:
            raw = bytes(self.ts.serialize_cdr(msg, type_name))
            if attach:
                pub.put(raw, attachment=seq.next())
            else:
                pub.put(raw)
        return put

    def subscription(self, name: str, type_name: str, qos: wire.QoS = wire.QOS_DEFAULT) -> queue.Queue:
        """Decoded messages that arrive with a valid attachment (a transient-local one also gets the history)."""
        key, _ = self._endpoint("MS", name, type_name, qos)
        q: queue.Queue = queue.Queue()

        def on_sample(s: zenoh.Sample) -> None:
            att = wire.Attachment.parse(s.attachment.to_bytes() if s.attachment is not None else None)
            q.put((att, self.ts.deserialize_cdr(s.payload.to_bytes(), type_name)))

        if qos.transient_local:
            sub = zext.declare_advanced_subscriber(self.session, key, on_sample,
                                                   history=zext.HistoryConfig(detect_late_publishers=True),
                                                   subscriber_detection=True)
        else:
            sub = self.session.declare_subscriber(key, on_sample)
        self._keep.append(sub)
        return q

    def client(self, name: str, srv_type: str):
        """A service client: call(request) -> (reply attachment, response), as rmw_zenoh queries (ALL_COMPLETE)."""
        key, seq = self._endpoint("SC", name, srv_type, wire.QoS(depth=10))

        def call(request: Any, timeout: float = 20.0) -> tuple[wire.Attachment, Any, wire.Attachment]:
            att = seq.next()
            replies = list(self.session.get(key, payload=bytes(self.ts.serialize_cdr(request, f"{srv_type}_Request")),
                                            attachment=att, target=zenoh.QueryTarget.ALL_COMPLETE, timeout=timeout))
            assert replies and replies[0].ok is not None, f"no reply on {key}"
            r = replies[0].ok
            return (wire.Attachment.parse(att), self.ts.deserialize_cdr(r.payload.to_bytes(), f"{srv_type}_Response"),
                    wire.Attachment.parse(r.attachment.to_bytes()))
        return call

    def close(self) -> None:
        release_all(reversed(self._keep))


class ActionClient:
    """An rcl_action client of ``name`` (action type ``action``) on a RosPeer: the three service clients, the
    feedback subscription, and every status array with the time it arrived (monotonic) and the time it was
    published (its attachment's wall-clock stamp, s)."""

    def __init__(self, peer: RosPeer, name: str, action: str):
        self.peer, self.name, self.a = peer, name, action
        self.T = peer.T
        self._send = peer.client(f"{name}/_action/send_goal", f"{action}_SendGoal")
        self._result = peer.client(f"{name}/_action/get_result", f"{action}_GetResult")
        self._cancel = peer.client(f"{name}/_action/cancel_goal", types.CANCEL)
        self.feedback = peer.subscription(f"{name}/_action/feedback", f"{action}_FeedbackMessage")
        self.statuses: list[tuple[float, dict[bytes, int]]] = []
        self.published: list[tuple[float, dict[bytes, int]]] = []
        key, _ = peer._endpoint("MS", f"{name}/_action/status", types.STATUS, wire.QOS_LATCHED)

        def on_status(s: zenoh.Sample) -> None:
            now = time.monotonic()
            att = wire.Attachment.parse(s.attachment.to_bytes() if s.attachment is not None else None)
            msg = peer.ts.deserialize_cdr(s.payload.to_bytes(), types.STATUS)
            statuses = {bytes(st.goal_info.goal_id.uuid): int(st.status) for st in msg.status_list}
            self.statuses.append((now, statuses))
            self.published.append((att.timestamp_ns * 1e-9, statuses))

        peer._keep.append(zext.declare_advanced_subscriber(peer.session, key, on_status,
                                                           history=zext.HistoryConfig(detect_late_publishers=True),
                                                           subscriber_detection=True))

    def uuid(self, gid: bytes) -> Any:
        return self.T["unique_identifier_msgs/msg/UUID"](uuid=np.frombuffer(gid, dtype=np.uint8).copy())

    def send(self, goal: Any, gid: bytes | None = None) -> tuple[bytes, bool]:
        """(goal id, accepted) of a goal message."""
        gid = gid or np.random.default_rng().integers(0, 256, 16, dtype=np.uint8).tobytes()
        _, resp, _ = self._send(self.T[f"{self.a}_SendGoal_Request"](goal_id=self.uuid(gid), goal=goal))
        return gid, bool(resp.accepted)

    def result(self, gid: bytes, timeout: float = 60.0) -> tuple[int, Any]:
        """(status, result) once the goal ended."""
        _, resp, _ = self._result(self.T[f"{self.a}_GetResult_Request"](goal_id=self.uuid(gid)), timeout=timeout)
        return int(resp.status), resp.result

    def cancel(self, gid: bytes) -> Any:
        info = self.T["action_msgs/msg/GoalInfo"](goal_id=self.uuid(gid),
                                                  stamp=self.T["builtin_interfaces/msg/Time"](sec=0, nanosec=0))
        return self._cancel(self.T[f"{types.CANCEL}_Request"](goal_info=info))[1]

    def status_time(self, gid: bytes, status: int, timeout: float = 5.0) -> float:
        """When status ``status`` of goal ``gid`` was first seen, waiting for it up to ``timeout``."""
        deadline = time.monotonic() + timeout
        while status not in (seen := self.status_times(gid)):
            assert time.monotonic() < deadline, f"goal {gid.hex()} never had status {status}; it had {seen}"
            time.sleep(0.01)
        return seen[status]

    def published_at(self, gid: bytes, status: int) -> float | None:
        """When (wall clock, s) the first status array with goal ``gid`` in ``status`` was published."""
        return min((t for t, st in list(self.published) if st.get(gid) == status), default=None)

    def status_times(self, gid: bytes) -> dict[int, float]:
        """The first time each status of goal ``gid`` was seen."""
        out: dict[int, float] = {}
        for t, statuses in list(self.statuses):
            if gid in statuses:
                out.setdefault(statuses[gid], t)
        return out
