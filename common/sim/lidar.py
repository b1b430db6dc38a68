"""Simulated range sensors: vectorised ray casting of a World from a head-mounted sensor pose, with noise."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from common.sim.worlds import World

HEAD_HEIGHT = 1.6
GOLDEN = 0.6180339887498949


@dataclass
class SensorPose:
    """Sensor origin in the world and its heading (the body's yaw); patterns add their own mount tilt."""

    position: np.ndarray
    yaw: float = 0.0


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(pitch: float) -> np.ndarray:
    c, s = np.cos(pitch), np.sin(pitch)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass
class SpinningLidar:
    """A multi-beam lidar spinning about its vertical axis; successive revolutions shift the beams to fill gaps."""

    beams: int = 32
    elevation_deg: tuple[float, float] = (-70.0, 10.0)
    azimuth_steps: int = 1800
    min_range: float = 0.3
    max_range: float = 12.0
    noise: float = 0.01

    def directions(self, revolution: int = 0) -> np.ndarray:
        """Unit ray directions in the sensor frame for one revolution (beam elevations jittered by revolution)."""
        lo, hi = np.deg2rad(self.elevation_deg)
        spacing = (hi - lo) / max(self.beams - 1, 1)
        shift = ((revolution * GOLDEN) % 1.0) * spacing
        el = np.minimum(lo + np.arange(self.beams) * spacing + shift, hi)
        az = np.arange(self.azimuth_steps) * (2 * np.pi / self.azimuth_steps) + revolution * 0.37 * 2 * np.pi / self.azimuth_steps
        ee, aa = np.meshgrid(el, az, indexing="ij")
        return np.stack([np.cos(ee) * np.cos(aa), np.cos(ee) * np.sin(aa), np.sin(ee)], axis=-1).reshape(-1, 3)


@dataclass
class DepthCamera:
    """A pinhole depth camera looking forward and down by `tilt_deg` from the head."""

    width: int = 320
    height: int = 240
    hfov_deg: float = 87.0
    vfov_deg: float = 58.0
    tilt_deg: float = 50.0
    min_range: float = 0.2
    max_range: float = 6.0
    noise: float = 0.005

    def directions(self, revolution: int = 0) -> np.ndarray:
        """Unit ray directions in the sensor frame (x forward, z up), tilted down by tilt_deg."""
        tx = np.tan(np.deg2rad(self.hfov_deg) / 2)
        ty = np.tan(np.deg2rad(self.vfov_deg) / 2)
        u = np.linspace(-tx, tx, self.width)
        v = np.linspace(-ty, ty, self.height)
        uu, vv = np.meshgrid(u, v)
        d = np.stack([np.ones_like(uu), -uu, -vv], axis=-1).reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return d @ _rot_y(np.deg2rad(self.tilt_deg)).T


SensorModel = SpinningLidar | DepthCamera

FEET_TILT_DEG = 75.0  # the head pitched down: ground from 0.4 m behind the feet to 1.5 m ahead, 1.5 m to each side


def head_cameras() -> list[DepthCamera]:
    """The head's depth camera looking ahead, then pitched down at the feet.

    Looking ahead it sees the ground from 0.31 m in front of the feet (and the lidar from 0.58 m around), so
    without the look down the ground a short-stepping robot's first steps land on would never be seen."""
    return [DepthCamera(), DepthCamera(width=160, height=120, tilt_deg=FEET_TILT_DEG)]  # near: 1 cm per pixel


def make_sensor(kind: str, **kwargs: Any) -> SensorModel:
    """A sensor model by name: 'lidar' (spinning multi-beam) or 'depth' (depth camera)."""
    if kind in ("lidar", "spinning_lidar"):
        return SpinningLidar(**kwargs)
    if kind in ("depth", "depth_camera"):
        return DepthCamera(**kwargs)
    raise ValueError(f"unknown sensor kind {kind!r} (lidar, depth)")


def scan(world: World, pose: SensorPose, sensor: SensorModel | None = None, rng: np.random.Generator | None = None,
         revolution: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Cast the sensor's rays into the world: (N, 3) float32 world points within range, and the sensor origin."""
    sensor = sensor or SpinningLidar()
    rng = rng or np.random.default_rng()
    origin = np.asarray(pose.position, np.float64)
    dirs = sensor.directions(revolution) @ _rot_z(pose.yaw).T
    t, _ = world.raycast(origin[None, :], dirs)
    ok = np.isfinite(t) & (t >= sensor.min_range) & (t <= sensor.max_range)
    t = t[ok]
    if sensor.noise > 0:
        t = t + rng.normal(0.0, sensor.noise, t.shape)
    pts = origin + dirs[ok] * t[:, None]
    return pts.astype(np.float32), origin.copy()


def _feet_xy_yaw(feet: Any) -> tuple[float, float, float, float]:
    """(x, y, z, yaw) of the feet midpoint from a Feet object, its dict, or an (x, y[, yaw[, z]]) tuple."""
    if isinstance(feet, dict):
        left, right = feet["left"], feet["right"]
        lp, rp = (np.asarray(f["pose"]["position"], float) for f in (left, right))
        lq, rq = (np.asarray(f["pose"]["orientation"], float) for f in (left, right))
    elif hasattr(feet, "left") and hasattr(feet, "right"):
        lp, rp = np.asarray(feet.left.pose.position, float), np.asarray(feet.right.pose.position, float)
        lq, rq = np.asarray(feet.left.pose.orientation, float), np.asarray(feet.right.pose.orientation, float)
    else:
        v = [float(a) for a in feet]
        return v[0], v[1], (v[3] if len(v) > 3 else 0.0), (v[2] if len(v) > 2 else 0.0)
    yaws = [np.arctan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] ** 2 + q[2] ** 2)) for q in (lq, rq)]
    yaw = float(np.arctan2(np.sin(yaws).sum(), np.cos(yaws).sum()))
    mid = (lp + rp) / 2
    return float(mid[0]), float(mid[1]), float(mid[2]), yaw


def sensor_pose_for_feet(feet: Any, height: float = HEAD_HEIGHT) -> SensorPose:
    """The head sensor pose: `height` above the feet midpoint, facing the feet's mean yaw."""
    x, y, z, yaw = _feet_xy_yaw(feet)
    return SensorPose(np.array([x, y, z + height]), yaw)
