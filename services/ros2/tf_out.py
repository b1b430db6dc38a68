"""TF out: the robot's feet as REP-120 frames, ``l_sole``, ``r_sole`` and ``base_footprint``, on ``/tf``.

The feet are step control's ``{ns}/robot/feet``: as they actually landed when the walking controller reports
landings, else as planned. A sole frame sits at the foot pose the project plans (the sole's centre on the ground,
x forward, z up); ``base_footprint`` is the stance centre between them, on the ground, with the feet's mean yaw.
They go out under the world frame, or under another frame (``ros2/tf/publish/parent``, e.g. ``odom``) through the
latest world -> parent transform TF has. Sent at ``rate`` and at once when a foot moved, stamped when sent.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from common.model.messages import Feet, Pose
from services.ros2 import types
from services.ros2.gateway import Translator
from services.ros2.node import RosNode
from services.ros2.tf_buffer import TfError, Transform, TransformBuffer, frame_name
from services.ros2.tf_config import TfConfig
from services.ros2.tf_listener import QOS_TF

#: m, rad: a foot that moved less than this is not news (the next periodic send carries it)
MOVED = 1e-4


class SoleFrames:
    """Publishes the soles and the stance of the latest feet (``update``) from its own loop (``run``)."""

    def __init__(self, node: RosNode, tr: Translator, cfg: TfConfig, world_frame: str, buffer: TransformBuffer):
        self.node, self.tr, self.cfg, self.buffer = node, tr, cfg, buffer
        self.world = frame_name(world_frame)
        self.parent = frame_name(cfg.parent) or self.world
        self.pub = node.publisher(cfg.topic, types.TF, QOS_TF)
        self._feet: Feet | None = None
        self._sent: Feet | None = None
        self._centre: tuple[Feet, Pose] | None = None
        self._moved = threading.Event()
        self._lock = threading.Lock()
        self.sent = 0

    def update(self, feet: Feet) -> None:
        """The robot's newest feet; a foot that moved is sent at once."""
        with self._lock:
            self._feet = feet
            moved = self._sent is None or _moved(self._sent, feet)
        if moved:
            self._moved.set()

    def run(self, stopping: Callable[[], bool]) -> None:
        """Send until ``stopping()``: every 1/rate s, sooner when a foot moved."""
        period = 1.0 / self.cfg.rate
        while not stopping():
            self._moved.wait(period)
            self._moved.clear()
            with self._lock:
                feet = self._feet
            if feet is not None:
                self.send(feet, time.time_ns())

    def send(self, feet: Feet, stamp_ns: int) -> bool:
        """Publish one TFMessage of the three frames; False (counted) when the parent frame is not known to TF."""
        msg = self.message(feet, stamp_ns)
        if msg is None:
            return False
        self.pub.put(self.tr.encode(msg, types.TF))
        with self._lock:
            self._sent = feet
        self.sent += 1
        return True

    def message(self, feet: Feet, stamp_ns: int) -> Any:
        """The TFMessage of ``feet`` (world frame) under the parent frame, or None without a world -> parent transform."""
        parent_from_world = None
        if self.parent != self.world:
            try:
                parent_from_world = self.buffer.lookup(self.parent, self.world, 0)
            except TfError as e:
                self.node.count("tf out: sole frames not sent", f"no transform {self.world!r} -> {self.parent!r}: {e}")
                return None
        T = self.tr.T
        hdr = self.tr.header(stamp_ns, self.parent)
        out = []
        if self._centre is None or self._centre[0] is not feet:  # the same feet are sent until they change
            self._centre = (feet, feet.center())
        for child, pose in ((self.cfg.left, feet.left.pose), (self.cfg.right, feet.right.pose),
                            (self.cfg.stance, self._centre[1])):
            p, q = pose.position, pose.orientation
            if parent_from_world is not None:
                t = parent_from_world * _transform(pose)
                p, q = t.translation, t.rotation
            x, y, z = (float(v) for v in p)
            qx, qy, qz, qw = (float(v) for v in q)
            out.append(T["geometry_msgs/msg/TransformStamped"](
                header=hdr, child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                                                           rotation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz,
                                                                                                      w=qw))))
        return T[types.TF](transforms=out)


def _transform(pose: Pose) -> Transform:
    return Transform(np.asarray(pose.position, dtype=float), np.asarray(pose.orientation, dtype=float))


def _moved(a: Feet, b: Feet) -> bool:
    for fa, fb in ((a.left, b.left), (a.right, b.right)):
        if np.max(np.abs(fa.pose.position - fb.pose.position)) > MOVED or \
                np.max(np.abs(fa.pose.orientation - fb.pose.orientation)) > MOVED:
            return True
    return False
