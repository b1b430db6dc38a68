"""Simulated range sensors: ray casting of a World from a head-mounted sensor pose, with noise and, on request,
the artefacts of real sensors.

Rays are cast with open3d's RaycastingScene over a triangle mesh of the world (about 4x faster than the numpy
polytope routine of common.sim.worlds, and within 2e-6 m of it); the numpy routine is the fallback.

Artefacts (off by default; ``with_artefacts`` turns them on):
- mixed pixels ("veil"): a ray whose footprint straddles a depth discontinuity (an edge in front of a farther
  surface) returns, with probability ``mixed_pixels``, a blend ``a * near + (1 - a) * far`` (``a`` uniform), so
  points are strung between the edge and the surface behind it;
- spurious returns: a fraction ``spurious`` of the returns is replaced, half by dust in front of the surface
  (20-85 % of the true range, well above it), half by reflections behind it (115-160 %, well below it).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from common.sim.worlds import World

log = logging.getLogger("footstep.sim")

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
    mixed_pixels: float = 0.0
    spurious: float = 0.0
    footprint: float = 0.003  # rad, the beam's divergence: the cone one return averages over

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
    mixed_pixels: float = 0.0
    spurious: float = 0.0

    @property
    def footprint(self) -> float:
        """rad a pixel sees: its pitch."""
        return float(np.deg2rad(self.hfov_deg) / max(self.width - 1, 1))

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


def with_artefacts(sensor: SensorModel, spurious: float = 0.02, mixed_pixels: float = 0.5) -> SensorModel:
    """A copy of the sensor that returns mixed pixels at depth discontinuities and spurious points."""
    if not 0.0 <= spurious <= 0.5 or not 0.0 <= mixed_pixels <= 1.0:
        raise ValueError("spurious must be in [0, 0.5] and mixed_pixels in [0, 1]")
    return replace(sensor, spurious=float(spurious), mixed_pixels=float(mixed_pixels))


_FAR = 1000.0  # the half-size of the box that closes unbounded parts (the ground) for the mesh


def _polytope_mesh(normals: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, triangles) of a convex polytope {p : normals @ p <= offsets}, closed by a large box."""
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, HalfspaceIntersection
    a = np.vstack([normals, np.eye(3), -np.eye(3)])
    b = np.r_[offsets, np.full(6, _FAR)]
    norm = np.linalg.norm(a, axis=1)
    centre = linprog(np.r_[np.zeros(3), -1.0], A_ub=np.column_stack([a, norm]), b_ub=b,
                     bounds=[(None, None)] * 3 + [(0, None)]).x[:3]  # the deepest interior point
    vertices = HalfspaceIntersection(np.column_stack([a, -b]), centre).intersections
    return vertices, ConvexHull(vertices).simplices


def _scene(world: World) -> Any:
    """The world's open3d RaycastingScene (built once per set of parts), or None without open3d."""
    key = tuple(id(p) for p in world.parts)
    cached = getattr(world, "_o3d_scene", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    try:
        import open3d as o3d
    except ImportError:  # pragma: no cover - open3d is a dependency; the numpy routine still works
        return None
    verts, tris, n = [], [], 0
    for part in world.parts:
        v, f = _polytope_mesh(part.normals, part.offsets)
        verts.append(v)
        tris.append(f + n)
        n += len(v)
    scene = o3d.t.geometry.RaycastingScene()
    if verts:
        scene.add_triangles(o3d.core.Tensor(np.vstack(verts).astype(np.float32)),
                            o3d.core.Tensor(np.vstack(tris).astype(np.uint32)))
    world._o3d_scene = (key, scene)  # type: ignore[attr-defined]
    return scene


def cast_rays(world: World, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Distance along each unit ray from one origin to the first hit (inf on a miss)."""
    scene = _scene(world)
    if scene is None:
        return world.raycast(origin[None, :], dirs)[0]
    import open3d as o3d
    rays = np.empty((len(dirs), 6), np.float32)
    rays[:, :3] = origin
    rays[:, 3:] = dirs
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    t[t > 0.5 * _FAR] = np.inf  # the box that closes the ground is not part of the world
    return t


def _mixed_pixels(world: World, origin: np.ndarray, dirs: np.ndarray, t: np.ndarray, footprint: float, p: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Ranges with mixed pixels: a ray whose footprint straddles a depth discontinuity (a second ray half a
    footprint away, in a random direction, sees a range that jumps) returns, with probability p, a blend of the
    two ranges along its own direction."""
    n = len(dirs)
    side = np.cross(dirs, [0.0, 0.0, 1.0])
    norm = np.linalg.norm(side, axis=1, keepdims=True)
    side = np.where(norm > 1e-9, side / np.maximum(norm, 1e-12), [1.0, 0.0, 0.0])
    up = np.cross(side, dirs)
    ang = rng.uniform(0.0, 2 * np.pi, n)[:, None]
    d2 = dirs + 0.5 * footprint * (np.cos(ang) * side + np.sin(ang) * up)
    d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
    t2 = cast_rays(world, origin, d2)
    with np.errstate(invalid="ignore"):
        jump = np.isfinite(t) & np.isfinite(t2) & (np.abs(t2 - t) > np.maximum(0.1, 0.05 * np.minimum(t, t2)))
    pick = np.flatnonzero(jump & (rng.random(n) < p))
    alpha = rng.random(pick.size)
    out = t.copy()
    out[pick] = alpha * np.minimum(t[pick], t2[pick]) + (1.0 - alpha) * np.maximum(t[pick], t2[pick])
    return out


def _spurious(t: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """Ranges with a fraction of the returns replaced by dust (in front of the surface) or reflections."""
    hits = np.flatnonzero(np.isfinite(t))
    k = rng.random(hits.size) < fraction
    idx = hits[k]
    dust = rng.random(idx.size) < 0.5
    out = t.copy()
    out[idx] = t[idx] * np.where(dust, rng.uniform(0.2, 0.85, idx.size), rng.uniform(1.15, 1.6, idx.size))
    return out


def scan(world: World, pose: SensorPose, sensor: SensorModel | None = None, rng: np.random.Generator | None = None,
         revolution: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Cast the sensor's rays into the world: (N, 3) float32 world points within range, and the sensor origin."""
    sensor = sensor or SpinningLidar()
    rng = rng or np.random.default_rng()
    origin = np.asarray(pose.position, np.float64)
    dirs = sensor.directions(revolution) @ _rot_z(pose.yaw).T
    t = cast_rays(world, origin, dirs)
    if sensor.mixed_pixels > 0:
        t = _mixed_pixels(world, origin, dirs, t, sensor.footprint, sensor.mixed_pixels, rng)
    if sensor.spurious > 0:
        t = _spurious(t, sensor.spurious, rng)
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
