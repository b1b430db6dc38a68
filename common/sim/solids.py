"""Convex solids with exact ground truth: the primitives every synthetic world is built of, and their ray hits.

Every primitive is a convex polytope (an intersection of half-spaces n . p <= d), so one vectorised
ray/polytope routine serves the lidar, the height field (a vertical ray from above) and the normals.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SKY = 50.0  # z from which vertical rays start when sampling the top surface


@dataclass
class Polytope:
    """A convex solid: the points p with normals @ p <= offsets (normals are unit vectors)."""

    normals: np.ndarray
    offsets: np.ndarray
    name: str = ""
    bound: tuple[tuple[float, float, float], float] | None = None  # bounding sphere (centre, radius) for culling

    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Entry distance t (inf on a miss) and the index of the entry face for each ray.

        `origins` is (N, 3), or (1, 3) when every ray starts at the same point (computed once)."""
        nd = dirs @ self.normals.T
        gap = self.offsets[None, :] - origins @ self.normals.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = gap / nd
        entering = nd < -1e-12
        leaving = nd > 1e-12
        t_in_all = np.where(entering, t, -np.inf)
        face = np.argmax(t_in_all, axis=1)
        t_in = np.take_along_axis(t_in_all, face[:, None], axis=1)[:, 0]
        t_out = np.where(leaving, t, np.inf).min(axis=1)
        hit = (t_in <= t_out) & (t_in >= 0)
        parallel = ~(entering | leaving)
        if parallel.any():
            hit &= ~(parallel & (gap < 0)).any(axis=1)
        return np.where(hit, t_in, np.inf), face


def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def box(center: tuple[float, float, float], size: tuple[float, float, float],
        rpy: tuple[float, float, float] = (0.0, 0.0, 0.0), name: str = "box") -> Polytope:
    """A box of the given size (x, y, z extents) centred at center, rotated by roll/pitch/yaw."""
    r = _rotation(*rpy)
    c = np.asarray(center, np.float64)
    half = np.asarray(size, np.float64) / 2
    normals, offsets = [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = sign * r[:, axis]
            normals.append(n)
            offsets.append(n @ c + half[axis])
    return Polytope(np.array(normals), np.array(offsets), name, (tuple(c), float(np.linalg.norm(half))))


def cinder_block(x: float, y: float, yaw: float = 0.0, z: float = 0.0,
                 size: tuple[float, float, float] = (0.40, 0.20, 0.15)) -> Polytope:
    """A cinder block lying flat with its bottom at z, long side along yaw."""
    return box((x, y, z + size[2] / 2), size, (0.0, 0.0, yaw), name="cinder_block")


def ground(z: float = 0.0) -> Polytope:
    """The ground: an unbounded 1 m thick slab whose top is at z (two faces, so cheap to ray-cast)."""
    return Polytope(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]), np.array([z, 1.0 - z]), "ground")


def ramp(x0: float, x1: float, rise: float, width: float, y: float = 0.0, yaw: float = 0.0,
         x_top_end: float | None = None, x_down_end: float | None = None, base: float = 0.0) -> Polytope:
    """A ramp up from x0 to x1 by rise, optionally a flat top to x_top_end and down to x_down_end (along yaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    fwd = np.array([c, s, 0.0])
    left = np.array([-s, c, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    normals = [-up, up, left, -left]
    offsets = [-base, base + rise, y + width / 2, width / 2 - y]
    run = x1 - x0
    n_up = -np.sin(np.arctan2(rise, run)) * fwd + np.cos(np.arctan2(rise, run)) * up
    normals.append(n_up)
    offsets.append(n_up @ (x0 * fwd + base * up))
    end = x_down_end if x_down_end is not None else (x_top_end if x_top_end is not None else x1)
    if x_down_end is not None:
        top_end = x_top_end if x_top_end is not None else x1
        a = np.arctan2(rise, x_down_end - top_end)
        n_down = np.sin(a) * fwd + np.cos(a) * up
        normals.append(n_down)
        offsets.append(n_down @ (x_down_end * fwd + base * up))
    normals.append(fwd)
    offsets.append(end)
    normals.append(-fwd)
    offsets.append(-x0)
    mid = 0.5 * (x0 + end) * fwd + y * left + (base + rise / 2) * up
    radius = 0.5 * float(np.sqrt((end - x0) ** 2 + width ** 2 + rise ** 2))
    return Polytope(np.array(normals), np.array(offsets, dtype=np.float64), "ramp", (tuple(mid), radius))


def step(x0: float, x1: float, height: float, y_range: tuple[float, float] = (-1.0, 1.0)) -> Polytope:
    """A flat step/plateau of the given height between x0 and x1 over y_range."""
    return box(((x0 + x1) / 2, (y_range[0] + y_range[1]) / 2, height / 2),
               (x1 - x0, y_range[1] - y_range[0], height), name="step")


def placed(part: Polytope, x: float, y: float, yaw: float) -> Polytope:
    """The part turned by ``yaw`` about the vertical axis through the origin, then moved by (x, y): how a feature
    built along +x from the origin is laid on a leg of a course that starts at (x, y) heading ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    shift = np.array([x, y, 0.0])
    normals = part.normals @ rot.T
    bound = None if part.bound is None else (tuple(rot @ np.asarray(part.bound[0]) + shift), part.bound[1])
    return Polytope(normals, part.offsets + normals @ shift, part.name, bound)


def ray_candidates(part: Polytope, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray | None:
    """Indices of rays that may hit the part's bounding sphere (None: test every ray)."""
    if part.bound is None or part.bound[1] > 20.0:
        return None
    oc = origins - np.asarray(part.bound[0])
    if len(oc) == 1:
        b = dirs @ oc[0]
        c = float(oc[0] @ oc[0]) - part.bound[1] ** 2
    else:
        b = np.einsum("ij,ij->i", oc, dirs)
        c = np.einsum("ij,ij->i", oc, oc) - part.bound[1] ** 2
    disc = b * b - c
    return np.flatnonzero((disc >= 0) & (b <= np.sqrt(np.maximum(disc, 0.0))))


def rectangle(cx: float, cy: float, length: float, width: float, yaw: float) -> np.ndarray:
    """(4, 2) corners, counter-clockwise, of a length x width rectangle centred at (cx, cy), long side along yaw."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]]) * [length / 2, width / 2]
    return local @ np.array([[c, s], [-s, c]]) + [cx, cy]
