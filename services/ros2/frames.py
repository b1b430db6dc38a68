"""Clouds and goals from their own frames into the gateway's world (map) frame, with the TF buffer.

A cloud is transformed at its stamp, and its sensor origin is the cloud frame's origin at that stamp: the true
position of the sensor, from TF. A cloud already in the world frame says nothing of where its sensor was; its
origin is then ``ros2/tf/sensor_frame``'s from TF when that is set, else the guess the gateway made before it read
TF (the feet centre raised by ``ros2/sensor_height``). A cloud whose transform is unknown, or older than the
buffer holds, is refused with the reason (``Unresolved``, a ``Refused``). A goal is transformed at its stamp, or
with the latest transform when its stamp is outside what the buffer holds (a goal names a place, and the newest
transform is the best word on where that place is now).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from common.model.messages import Pose
from services.ros2.gateway import Refused
from services.ros2.tf_buffer import NotYet, TfError, TooOld, Transform, TransformBuffer, frame_name
from services.ros2.tf_config import TfConfig

log = logging.getLogger("footstep.ros2")
#: |coordinate| (m) up to which transformed points stay float32 (below 1e-4 m of rounding), as the driver sent them
FLOAT32_RANGE = 1000.0


class Unresolved(Refused):
    """A message whose frame TF cannot bring into the world frame; ``kind`` is the counter's word for why."""

    def __init__(self, message: str, kind: str):
        super().__init__(message)
        self.kind = kind


@dataclass
class CloudPlacement:
    """Where a cloud goes: ``world <- cloud frame`` (None: already in the world frame) and its sensor origin."""

    transform: Transform | None
    origin: np.ndarray
    origin_from: str  # "tf" or "guess"


class FrameMapper:
    """Resolves frames against one buffer for one world frame."""

    def __init__(self, buffer: TransformBuffer, world_frame: str, cfg: TfConfig, sensor_height: float):
        self.buffer, self.world, self.cfg, self.sensor_height = buffer, frame_name(world_frame), cfg, sensor_height

    def is_world(self, frame: str) -> bool:
        return frame_name(frame) == self.world

    def _transform(self, frame: str, stamp_ns: int, what: str) -> Transform:
        try:
            return self.buffer.wait(self.world, frame, stamp_ns, self.cfg.wait_s)
        except TooOld as e:
            raise Unresolved(f"{what} in frame {frame!r} at {stamp_ns * 1e-9:.3f} s is too old for TF (the buffer "
                             f"keeps {self.cfg.cache_s:g} s, ros2/tf/cache_s): {e}", "TF too old") from None
        except NotYet as e:
            raise Unresolved(f"{what} in frame {frame!r}: no transform to {self.world!r} at its stamp within "
                             f"{self.cfg.wait_s:g} s (ros2/tf/wait_s): {e}", "TF not yet") from None
        except TfError as e:
            raise Unresolved(f"{what} in frame {frame!r}: no transform to {self.world!r}: {e}", "no TF") from None

    def place_cloud(self, frame: str, stamp_ns: int, feet_centre: np.ndarray | None) -> CloudPlacement:
        """The transform and the sensor origin of a cloud in ``frame`` stamped ``stamp_ns`` (0: the latest)."""
        if not frame_name(frame):
            raise Unresolved("the point cloud has no frame_id", "no frame")
        if not self.is_world(frame):
            t = self._transform(frame, stamp_ns, "the point cloud")
            return CloudPlacement(t, t.translation.copy(), "tf")
        if self.cfg.sensor_frame:
            t = self._transform(self.cfg.sensor_frame, stamp_ns, "the sensor origin (ros2/tf/sensor_frame)")
            return CloudPlacement(None, t.translation.copy(), "tf")
        centre = feet_centre if feet_centre is not None else np.zeros(3)
        return CloudPlacement(None, centre + np.array([0.0, 0.0, self.sensor_height]), "guess")

    def goal_pose(self, frame: str, stamp_ns: int, pose: Pose, what: str = "the goal") -> Pose:
        """``pose`` given in ``frame`` as a world-frame pose."""
        if not frame_name(frame):
            raise Unresolved(f"{what} has no frame_id", "no frame")
        if self.is_world(frame):
            return pose
        try:
            t = self._transform(frame, stamp_ns, what)
        except Unresolved as e:
            if e.kind not in ("TF too old", "TF not yet"):
                raise
            try:
                t = self.buffer.lookup(self.world, frame, 0)
            except TfError:
                raise e from None
        out = t * Transform(np.asarray(pose.position, float), np.asarray(pose.orientation, float))
        return Pose(out.translation, out.rotation)


def transform_points(points: np.ndarray, t: Transform) -> np.ndarray:
    """``points`` (N, 3) through ``t``: float32 kept when the input was and the result stays within
    ``FLOAT32_RANGE`` (so the terrain gets what it got before, at most 1e-4 m rounded), float64 otherwise."""
    out = t.apply(points)
    if points.dtype == np.float32 and (out.size == 0 or np.nanmax(np.abs(out)) <= FLOAT32_RANGE):
        return out.astype(np.float32)
    return out
