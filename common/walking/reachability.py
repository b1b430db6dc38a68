"""Reachability: which swing-foot placements may follow a stance foot. One rule, one home.

The step polygon (``step_range/x``, ``step_range/y``, stance-foot frame, swing foot on the +y side), grown by a
tolerance (the lattice rounds a step by up to half a cell), plus the yaw range (``step_range/yaw``), the step
height (``max_step_height``) and the swing foot's roll and pitch (``max_roll``, ``max_pitch``). The planner's
reachability plugin, its step tables, its compiled search (which reads the raster built here) and step
control's check of executed and stitched plans all use this module, so a plan the planner made for a parameter
set is never refused by step control for that set.
"""
from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.model import geometry as geo
from common.terrain.terrain_map import points_in_polygon

#: Slack of the yaw limits inside the search (bin yaws are multiples of 2 pi / bins, computed in floating point).
YAW_TOL = 1e-6
#: Floating-point slack of a check on poses that travelled in messages (quaternions, msgpack): far below any
#: physical tolerance, so a plan checked after the round trip gets the planner's own verdict.
NUMERIC_SLACK = 1e-6
#: The polygon raster's cell (m).
RASTER_RES = 0.0025


def step_polygon(params: Any) -> np.ndarray:
    """The reachability polygon (M, 2) relative to the stance foot, swing foot on the +y side."""
    xs = params.get_floats("step_range/x")
    ys = params.get_floats("step_range/y")
    if len(xs) != len(ys) or len(xs) < 3:
        raise ValueError("step_range/x and step_range/y must be equally long lists of at least 3 numbers")
    return np.column_stack([xs, ys])


def yaw_limits(params: Any) -> tuple[float, float]:
    """``step_range/yaw`` as (min, max) relative yaw of the swing foot, mirrored for the right foot."""
    lo, hi = params.get_floats("step_range/yaw", [-0.30, 0.40])
    if lo > hi:
        raise ValueError("step_range/yaw must be [min, max]")
    return lo, hi


def distance_to_polygon(x: np.ndarray, y: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) distance of points to the polygon's boundary."""
    a = poly[None, :, :]
    b = np.roll(poly, -1, axis=0)[None, :, :]
    p = np.stack([x, y], axis=1)[:, None, :]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    d = p - (a + t[..., None] * ab)
    return np.sqrt((d * d).sum(-1)).min(axis=1)


def in_step_polygon(dx: np.ndarray, dy: np.ndarray, poly: np.ndarray, tolerance: float) -> np.ndarray:
    """Inside the polygon or within ``tolerance`` of it (exact geometry; the raster below samples this)."""
    inside = points_in_polygon(dx, dy, poly)
    out = ~inside
    if out.any():
        near = np.zeros_like(inside)
        near[out] = distance_to_polygon(dx[out], dy[out], poly) <= tolerance
        inside = inside | near
    return inside


class PolygonRaster:
    """A boolean raster of the polygon grown by ``tolerance``, for constant-time point tests.

    The raster is the rule: a step is in the polygon when its raster cell is (cell centre within the grown
    polygon), in the planner's search, in its compiled search and in step control alike."""

    def __init__(self, poly: np.ndarray, tolerance: float, resolution: float = RASTER_RES):
        self.res = resolution
        lo = poly.min(axis=0) - tolerance - 2 * resolution
        hi = poly.max(axis=0) + tolerance + 2 * resolution
        self.origin = lo
        nx, ny = (np.ceil((hi - lo) / resolution).astype(int) + 1)
        gx = lo[0] + (np.arange(nx) + 0.5) * resolution
        gy = lo[1] + (np.arange(ny) + 0.5) * resolution
        px, py = (a.ravel() for a in np.meshgrid(gx, gy, indexing="ij"))
        self.grid = in_step_polygon(px, py, poly, tolerance).reshape(nx, ny)

    def _cells(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        i = np.floor((x - self.origin[0]) / self.res).astype(np.int64)
        j = np.floor((y - self.origin[1]) / self.res).astype(np.int64)
        nx, ny = self.grid.shape
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        return inside & self.grid[np.minimum(np.maximum(i, 0), nx - 1), np.minimum(np.maximum(j, 0), ny - 1)]

    def contains(self, x: np.ndarray, y: np.ndarray, slack: float = 0.0) -> np.ndarray:
        """Whether each point's cell is in the grown polygon; with ``slack``, any cell within ``slack`` of it."""
        if slack <= 0.0:
            return self._cells(x, y)
        out = np.zeros(np.shape(x), bool)
        for sx in (-slack, slack):
            for sy in (-slack, slack):
                out |= self._cells(x + sx, y + sy)
        return out


@functools.lru_cache(maxsize=32)
def _raster(poly_key: bytes, shape: tuple[int, int], tolerance: float) -> PolygonRaster:
    return PolygonRaster(np.frombuffer(poly_key, np.float64).reshape(shape), tolerance)


@dataclass(frozen=True)
class Relative:
    """Swing-foot poses in their stance foot's frame, mirrored so the swing foot is on the +y side (arrays)."""

    dx: np.ndarray
    dy: np.ndarray
    dyaw: np.ndarray
    dz: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray


def relative(stances: Sequence[Any], swings: Sequence[Any]) -> Relative:
    """The relative poses of ``swings[i]`` from ``stances[i]`` (Foot or Step objects, legs given by the swing)."""
    st = [s.foot if hasattr(s, "foot") else s for s in stances]
    sw = [s.foot if hasattr(s, "foot") else s for s in swings]
    if not sw:
        z = np.zeros(0)
        return Relative(z, z, z, z, z, z)
    sp = np.array([f.pose.position for f in st], float)
    wp = np.array([f.pose.position for f in sw], float)
    s_rpy = geo.rpy_from_quat(np.array([f.pose.orientation for f in st], float))
    w_rpy = geo.rpy_from_quat(np.array([f.pose.orientation for f in sw], float))
    sign = np.array([1.0 if f.leg == "left" else -1.0 for f in sw])
    c, s = np.cos(s_rpy[:, 2]), np.sin(s_rpy[:, 2])
    ox, oy = wp[:, 0] - sp[:, 0], wp[:, 1] - sp[:, 1]
    return Relative(dx=c * ox + s * oy, dy=sign * (-s * ox + c * oy),
                    dyaw=sign * geo.wrap_angle(w_rpy[:, 2] - s_rpy[:, 2]), dz=wp[:, 2] - sp[:, 2],
                    roll=w_rpy[:, 0], pitch=w_rpy[:, 1])


@dataclass(frozen=True, eq=False)
class ReachabilityModel:
    """The reachability rule of one parameter set (``set_name`` and ``revision`` say which, for messages)."""

    polygon: np.ndarray
    yaw_lo: float
    yaw_hi: float
    tolerance: float
    max_dz: float
    max_roll: float
    max_pitch: float
    set_name: str = ""
    revision: int = 0
    raster: PolygonRaster = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        poly = np.ascontiguousarray(self.polygon, np.float64)
        object.__setattr__(self, "polygon", poly)
        object.__setattr__(self, "raster", _raster(poly.tobytes(), poly.shape, float(self.tolerance)))

    @classmethod
    def from_params(cls, params: Any, tolerance: float | None = None) -> ReachabilityModel:
        """The rule of a ParameterSet. The polygon tolerance is ``reachability_polygon/tolerance``, else 0.75 of
        the lattice cell (``collision_check/cell_size``): the largest rounding of a step onto the lattice."""
        if tolerance is None:
            cell = params.get_float("collision_check/cell_size", 0.02)
            tolerance = float(params.get("reachability_polygon/tolerance", 0.75 * cell))
        lo, hi = yaw_limits(params)
        return cls(step_polygon(params), lo, hi, float(tolerance), params.get_float("max_step_height", 0.20),
                   params.get_float("max_roll", 0.35), params.get_float("max_pitch", 0.35),
                   str(getattr(params, "name", "")), int(getattr(params, "revision", 0) or 0))

    def reachable(self, dx: np.ndarray, dy: np.ndarray, dyaw: np.ndarray, dz: np.ndarray, roll: np.ndarray,
                  pitch: np.ndarray, slack: float = 0.0) -> np.ndarray:
        """(N,) bool: each relative placement passes the rule (the planner's batch test; ``slack`` widens every
        limit by that much, for poses that went through a message)."""
        ok = ((dyaw >= self.yaw_lo - YAW_TOL - slack) & (dyaw <= self.yaw_hi + YAW_TOL + slack)
              & (np.abs(dz) <= self.max_dz + slack)
              & (np.abs(roll) <= self.max_roll + slack) & (np.abs(pitch) <= self.max_pitch + slack))
        return ok & self.raster.contains(dx, dy, slack)

    def check_pairs(self, stances: Sequence[Any], swings: Sequence[Any]) -> np.ndarray:
        """(N,) bool: ``swings[i]`` may follow ``stances[i]`` (Foot or Step objects), with NUMERIC_SLACK."""
        r = relative(stances, swings)
        return self.reachable(r.dx, r.dy, r.dyaw, r.dz, r.roll, r.pitch, NUMERIC_SLACK)

    def why_not(self, stance: Any, swing: Any) -> str | None:
        """Why ``swing`` cannot follow ``stance`` (None if it can), in the set's own terms."""
        st = stance.foot if hasattr(stance, "foot") else stance
        sw = swing.foot if hasattr(swing, "foot") else swing
        if st.leg == sw.leg:
            return f"both move the {st.leg} foot"
        if self.check_pairs([st], [sw])[0]:
            return None
        r = relative([st], [sw])
        dx, dy, dyaw, dz = float(r.dx[0]), float(r.dy[0]), float(r.dyaw[0]), float(r.dz[0])
        roll, pitch = float(r.roll[0]), float(r.pitch[0])
        of = f"of parameter set {self.set_name!r}" if self.set_name else "of the parameter set"
        if not self.raster.contains(r.dx, r.dy, NUMERIC_SLACK)[0]:
            return (f"the {sw.leg} foot at dx {dx:.3f} m, lateral {dy:.3f} m from the stance foot lies outside the "
                    f"step polygon {of} (grown by {self.tolerance:.4f} m)")
        if not self.yaw_lo - YAW_TOL - NUMERIC_SLACK <= dyaw <= self.yaw_hi + YAW_TOL + NUMERIC_SLACK:
            return f"relative yaw {dyaw:.3f} rad outside [{self.yaw_lo}, {self.yaw_hi}] {of}"
        if abs(dz) > self.max_dz + NUMERIC_SLACK:
            return f"step height |dz| {abs(dz):.3f} m above max_step_height {self.max_dz} {of}"
        return (f"foot tilt roll {roll:.3f} / pitch {pitch:.3f} rad beyond max_roll {self.max_roll} / max_pitch "
                f"{self.max_pitch} {of}")

    def first_unreachable(self, steps: Sequence[Any], stance: Any | None = None) -> tuple[int, str] | None:
        """(position in ``steps``, why) of the first step that cannot follow the one before it (the first one:
        ``stance``, the other foot before the first step, when given); None when every step can."""
        if not steps:
            return None
        stances = ([stance] if stance is not None else []) + list(steps[:-1])
        swings = list(steps) if stance is not None else list(steps[1:])
        offset = 0 if stance is not None else 1
        ok = self.check_pairs(stances, swings)
        bad = np.flatnonzero(~ok)
        if not len(bad):
            return None
        i = int(bad[0])
        return i + offset, self.why_not(stances[i], swings[i]) or "unreachable"
