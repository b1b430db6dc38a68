"""TF in: the gateway's subscriptions to ``/tf`` and ``/tf_static`` (tf2_msgs/msg/TFMessage, with tf2_ros' QoS as
rmw_zenoh maps it) feeding a ``TransformBuffer``. A ``/tf_static`` publisher that came before the gateway is
read from its cache (transient local), as a tf2 listener does."""
from __future__ import annotations

from collections import Counter
from typing import Any

from services.ros2 import types, wire
from services.ros2.gateway import Refused, Translator
from services.ros2.node import RosNode
from services.ros2.tf_buffer import Transform, TransformBuffer
from services.ros2.tf_config import TfConfig

#: tf2_ros' DynamicListenerQoS / DynamicBroadcasterQoS: reliable, volatile, depth 100
QOS_TF = wire.QoS(depth=100)
#: tf2_ros' StaticListenerQoS / StaticBroadcasterQoS: reliable, transient local, depth 1
QOS_TF_STATIC = wire.QoS(durability=wire.TRANSIENT_LOCAL, depth=1)
#: one TFMessage at most (a robot's whole static tree is a few kB)
TF_LIMIT = 4 * 1024 * 1024


class TfListener:
    """Decodes every TFMessage on the two topics into ``buffer``; bad messages and transforms are counted."""

    def __init__(self, node: RosNode, tr: Translator, buffer: TransformBuffer, cfg: TfConfig):
        self.node, self.tr, self.buffer = node, tr, buffer
        self.received: Counter[str] = Counter()
        node.subscription(cfg.topic, types.TF, lambda d, a: self._on(d, False, cfg.topic), max_bytes=TF_LIMIT,
                          qos=QOS_TF)
        node.subscription(cfg.static_topic, types.TF, lambda d, a: self._on(d, True, cfg.static_topic),
                          max_bytes=TF_LIMIT, qos=QOS_TF_STATIC)

    def _on(self, data: bytes, static: bool, topic: str) -> None:
        try:
            msg = self.tr.decode(data, types.TF)
        except Refused as e:
            self.node.count(f"{topic}: refused", str(e))
            return
        for ts in msg.transforms:
            self.add(ts, static, topic)

    def add(self, ts: Any, static: bool, topic: str) -> None:
        """One geometry_msgs/TransformStamped into the buffer (or counted, with why, when tf2 would refuse it)."""
        tr, rot = ts.transform.translation, ts.transform.rotation
        try:
            t = Transform.of([tr.x, tr.y, tr.z], [rot.x, rot.y, rot.z, rot.w])
            stamp = int(ts.header.stamp.sec) * 1_000_000_000 + int(ts.header.stamp.nanosec)
            self.buffer.set(ts.header.frame_id, ts.child_frame_id, stamp, t, static=static)
        except ValueError as e:
            self.node.count(f"{topic}: transforms refused",
                            f"{ts.header.frame_id!r} -> {ts.child_frame_id!r}: {e}")
            return
        self.received["static" if static else "dynamic"] += 1
