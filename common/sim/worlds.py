"""Synthetic worlds with exact ground truth: solids (``common.sim.solids``) composed into the shipped courses,
their top surface, normals and ray hits, and the late obstacles and unreachable goals that perturb them."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from common.sim.solids import SKY, Polytope, box, cinder_block, ground, ramp, ray_candidates, rectangle, step

if TYPE_CHECKING:
    from common.terrain.terrain_map import ElevationMap


@dataclass
class LateObstacle:
    """A box that appears during a walk, once ``after_steps`` steps have landed or ``after_s`` seconds have
    passed (whichever comes first; None: never by that rule). ``xy`` is its centre, ``base`` the height of its
    bottom; ``jitter`` shifts it sideways (along its own y) by up to that much, the same for the same seed."""

    xy: tuple[float, float]
    size: tuple[float, float, float]
    base: float = 0.0
    yaw: float = 0.0
    after_steps: int | None = None
    after_s: float | None = None
    jitter: float = 0.0
    name: str = "late_box"

    def triggered(self, steps: int, elapsed: float) -> bool:
        """Whether the box is there after ``steps`` landed steps and ``elapsed`` seconds."""
        return ((self.after_steps is not None and steps >= self.after_steps)
                or (self.after_s is not None and elapsed >= self.after_s))

    def center(self, seed: int = 0, index: int = 0) -> tuple[float, float, float]:
        """The box centre for a seed (``index``: the obstacle's place in its world, so two boxes differ)."""
        shift = float(np.random.default_rng([int(seed), int(index)]).uniform(-1.0, 1.0)) * self.jitter
        return (self.xy[0] - np.sin(self.yaw) * shift, self.xy[1] + np.cos(self.yaw) * shift,
                self.base + self.size[2] / 2)

    def part(self, seed: int = 0, index: int = 0) -> Polytope:
        return box(self.center(seed, index), self.size, (0.0, 0.0, self.yaw), name=self.name)

    def footprint(self, seed: int = 0, index: int = 0) -> np.ndarray:
        """(4, 2) corners of the box seen from above, counter-clockwise."""
        cx, cy, _ = self.center(seed, index)
        return rectangle(cx, cy, self.size[0], self.size[1], self.yaw)

    def describe(self, seed: int = 0, index: int = 0) -> dict[str, Any]:
        """What the box is and when it appears, as plain data (for logs and reports)."""
        return {"name": self.name, "center": [round(float(v), 4) for v in self.center(seed, index)],
                "size": list(self.size), "yaw": self.yaw, "after_steps": self.after_steps, "after_s": self.after_s}


@dataclass
class World:
    """A set of convex solids; the terrain is their union's top surface (``late``: boxes that appear later,
    not in ``parts`` until ``at`` adds them)."""

    parts: list[Polytope] = field(default_factory=list)
    name: str = "world"
    goal: tuple[float, float, float] = (3.0, 0.0, 0.0)  # x, y, yaw of the goal feet midpoint
    route: list[tuple[float, float]] | None = None  # waypoints a walker follows (None: straight to the goal)
    late: list[LateObstacle] = field(default_factory=list)

    def appeared(self, steps: int, elapsed: float) -> list[int]:
        """Indices into ``late`` of the boxes there after ``steps`` landed steps and ``elapsed`` seconds."""
        return [i for i, ob in enumerate(self.late) if ob.triggered(steps, elapsed)]

    def at(self, steps: int = 0, elapsed: float = 0.0, seed: int = 0) -> World:
        """The ground truth after ``steps`` landed steps and ``elapsed`` seconds: this world with the late boxes
        that have appeared by then (placed for ``seed``)."""
        return self.with_late(self.appeared(steps, elapsed), seed)

    def with_late(self, indices: list[int], seed: int = 0) -> World:
        """This world with the late boxes ``indices`` added to its parts."""
        extra = [self.late[i].part(seed, i) for i in indices]
        return World(self.parts + extra, self.name, self.goal, self.route, self.late)

    def scan_stops(self, spacing: float = 1.5) -> list[tuple[float, float, float, float]]:
        """(x, y, yaw, ground z) every ``spacing`` metres along the route from the origin, goal included: where a
        robot that walked the course would have scanned from."""
        pts = [np.zeros(2)] + [np.asarray(p, float) for p in (self.route or [])] + [np.asarray(self.goal[:2], float)]
        out, carry = [(0.0, 0.0, 0.0)], spacing
        for a, b in zip(pts[:-1], pts[1:]):
            seg = float(np.linalg.norm(b - a))
            if seg < 1e-9:
                continue
            yaw = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
            for d in np.arange(carry, seg + 1e-9, spacing):
                out.append((*(a + (b - a) * (d / seg)), yaw))
            carry = carry - seg + spacing * np.ceil((seg - carry + 1e-9) / spacing) if seg >= carry else carry - seg
        if np.hypot(out[-1][0] - pts[-1][0], out[-1][1] - pts[-1][1]) > 0.3 or len(out) == 1:
            out.append((*pts[-1], self.goal[2]))
        xs, ys = np.array([o[0] for o in out]), np.array([o[1] for o in out])
        z = self.height(xs, ys)
        return [(float(x), float(y), float(yaw), float(h)) for (x, y, yaw), h in zip(out, z)]

    def add(self, *parts: Polytope) -> World:
        self.parts.extend(parts)
        return self

    def raycast(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance to the first hit (inf on a miss) and the unit surface normal there, per ray."""
        origins = np.atleast_2d(np.asarray(origins, np.float64))
        dirs = np.atleast_2d(np.asarray(dirs, np.float64))
        shared = len(origins) == 1  # one sensor origin for every ray: computed once per part
        if not shared:
            origins = np.broadcast_to(origins, dirs.shape)
        best = np.full(len(dirs), np.inf)
        normal = np.full((len(dirs), 3), np.nan)
        for part in self.parts:
            idx = ray_candidates(part, origins, dirs)
            if idx is None:
                t, face = part.intersect(origins, dirs)
                closer = np.flatnonzero(t < best)
                best[closer] = t[closer]
                normal[closer] = part.normals[face[closer]]
            elif idx.size:
                t, face = part.intersect(origins if shared else origins[idx], dirs[idx])
                closer = t < best[idx]
                best[idx[closer]] = t[closer]
                normal[idx[closer]] = part.normals[face[closer]]
        return best, normal

    def _vertical(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        shape = np.broadcast(x, y).shape
        xs, ys = np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel()
        origins = np.column_stack([xs, ys, np.full(xs.size, SKY)])
        dirs = np.tile([0.0, 0.0, -1.0], (xs.size, 1))
        t, n = self.raycast(origins, dirs)
        return (SKY - t).reshape(shape), n.reshape(shape + (3,))

    def surface(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Exact top-surface height (-inf where nothing is below) and unit normal at (x, y), from one ray cast."""
        return self._vertical(x, y)

    def height(self, x, y) -> np.ndarray:
        """Exact top-surface height at (x, y) (-inf where nothing is below)."""
        return self._vertical(x, y)[0]

    def normal(self, x, y) -> np.ndarray:
        """Exact unit normal of the top surface at (x, y)."""
        return self._vertical(x, y)[1]

    def near_edge(self, x, y, probe: float = 0.05) -> np.ndarray:
        """True where the surface height jumps or the normal changes within `probe` metres (edges, kinks)."""
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        h0, n0 = self._vertical(x, y)
        near = np.zeros(np.broadcast(x, y).shape, bool)
        for ang in np.linspace(0, 2 * np.pi, 12, endpoint=False):
            h, n = self._vertical(x + probe * np.cos(ang), y + probe * np.sin(ang))
            near |= np.abs(np.einsum("...i,...i->...", n, n0) - 1.0) > 1e-9
            near |= np.abs(h - h0) > 0.3 * probe
        return near


# ---------------------------------------------------------------------- scenarios (DESIGN section 11)
BLOCK = (0.40, 0.20, 0.15)
PITCH_RAMP_ANGLE = np.deg2rad(15.0)


def pitch_ramp_parts(x0: float = 0.6) -> list[Polytope]:
    """15 deg up over 1.0 m, flat top for 0.6 m, 15 deg down over 1.0 m, 1.6 m wide."""
    rise = np.tan(PITCH_RAMP_ANGLE) * 1.0
    return [ramp(x0, x0 + 1.0, rise, 1.6, x_top_end=x0 + 1.6, x_down_end=x0 + 2.6)]


def chevron(apex_x: float, lane_width: float = 2.0, block: tuple[float, float, float] = BLOCK) -> list[Polytope]:
    """A V row of cinder blocks at 45 deg to the path, opening back toward the robot, with a 0.4 x 0.4 landing at the apex.

    The landing (two blocks side by side along the path) makes the hurdle walkable on the lane centre for a
    0.26 x 0.14 foot: the robot steps up 0.15 m onto it and down off it; the arms reach the lane edges.
    """
    length, width, _ = block
    parts = [cinder_block(apex_x, -width / 2, 0.0, size=block), cinder_block(apex_x, width / 2, 0.0, size=block)]
    half_lane = lane_width / 2
    for side in (1.0, -1.0):
        ux, uy = -np.cos(np.pi / 4), side * np.sin(np.pi / 4)  # arm direction: back and outward
        yaw = float(np.arctan2(uy, ux))
        # the arm's inner edge starts at the landing's rear outer corner, so the lane centre stays clear
        corner = np.array([apex_x - length / 2, side * width]) + 0.5 * width * side * np.array([uy, -ux])
        n_blocks = int(np.ceil((half_lane - width) / (uy * side) / length))
        for k in range(n_blocks):
            c = corner + (k + 0.5) * length * np.array([ux, uy])
            parts.append(cinder_block(float(c[0]), float(c[1]), yaw, size=block))
    return parts


def _flat() -> World:
    return World([ground()], "flat", goal=(3.0, 0.0, 0.0))


def _pitch_ramp() -> World:
    return World([ground(), *pitch_ramp_parts(0.6)], "pitch_ramp", goal=(3.6, 0.0, 0.0))


def _chevron_hurdle() -> World:
    return World([ground(), *chevron(1.0), *chevron(2.0)], "chevron_hurdle", goal=(3.0, 0.0, 0.0))


def _mixed() -> World:
    return World([ground(), *pitch_ramp_parts(0.6), *chevron(4.2)], "mixed", goal=(5.0, 0.0, 0.0))


def _free(name: str, goal: tuple[float, float, float]) -> Callable[[], World]:
    return lambda: World([ground()], name, goal=goal)


def _wall(x0: float, y0: float, x1: float, y1: float, height: float = 1.0, thickness: float = 0.1) -> Polytope:
    """A vertical wall along the segment (x0, y0)-(x1, y1)."""
    length = float(np.hypot(x1 - x0, y1 - y0))
    yaw = float(np.arctan2(y1 - y0, x1 - x0))
    return box(((x0 + x1) / 2, (y0 + y1) / 2, height / 2), (length, thickness, height), (0.0, 0.0, yaw), "wall")


def _l_corridor() -> World:
    """Walls 1.6 m apart (inner faces), closed behind the start; a right turn whose inner corner is 2.3 m ahead;
    the goal 3 m along the second leg, facing along it."""
    half, t = 0.8, 0.1
    inner, outer = 2.3, 2.3 + 2 * half
    walls = [_wall(-0.6 - t / 2, -half - t, -0.6 - t / 2, half + t),           # behind the start
             _wall(-0.6, half + t / 2, outer + t, half + t / 2),               # left of leg 1
             _wall(outer + t / 2, half + t, outer + t / 2, -5.0),              # outer wall of leg 2
             _wall(-0.6, -half - t / 2, inner - t / 2, -half - t / 2),         # right of leg 1
             _wall(inner - t / 2, -half - t, inner - t / 2, -5.0)]             # inner wall of leg 2
    mid = inner + half
    return World([ground(), *walls], "l_corridor", goal=(mid, -3.0, -np.pi / 2), route=[(mid, 0.0)])


def _stairs(tread: float = 0.30, riser: float = 0.15, landing: float = 0.6, x0: float = 0.6,
            width: float = 3.0) -> World:
    """Four risers of 0.15 m up, a landing, three down onto a floor 0.15 m up, the goal on it."""
    parts, x = [ground()], x0
    levels = [riser * k for k in (1, 2, 3)] + [4 * riser] + [riser * k for k in (3, 2, 1)]
    lengths = [tread] * 3 + [landing] + [tread] * 2 + [4.0]
    for h, length in zip(levels, lengths):
        parts.append(step(x, x + length, h, (-width / 2, width / 2)))
        x += length
    return World(parts, "stairs", goal=(x0 + 3 * tread + landing + 2 * tread + 0.7, 0.0, 0.0))


def _stepping_stones(size: tuple[float, float] = (0.32, 0.22), depth: float = 0.5) -> World:
    """Two staggered rows of stones, tops level with the floor, over a pit 0.5 m deep from x 0.8 to 2.75."""
    top, pit0, pit1, width = 0.0, 0.8, 2.75, 3.0
    parts = [ground(-depth), box(((pit0 - 4.0) / 2, 0.0, (top - depth) / 2), (pit0 + 4.0, 2 * width, depth), name="floor"),
             box(((pit1 + 8.0) / 2, 0.0, (top - depth) / 2), (8.0 - pit1, 2 * width, depth), name="floor")]
    for k, x in enumerate((1.0, 1.3, 1.6, 1.9, 2.2, 2.5)):
        y = 0.14 if k % 2 == 0 else -0.14
        parts.append(box((x, y, (top - depth) / 2), (size[0], size[1], depth), name="stone"))
    return World(parts, "stepping_stones", goal=(3.3, 0.0, 0.0))


def _long_trail() -> World:
    from common.sim.long_trail import long_trail  # it builds on this module's features
    return long_trail()


SCENARIOS: dict[str, Callable[[], World]] = {
    "flat": _flat, "pitch_ramp": _pitch_ramp, "chevron_hurdle": _chevron_hurdle, "mixed": _mixed,
    "turn_180": _free("turn_180", (0.0, 0.0, np.pi)), "turn_90": _free("turn_90", (2.0, 0.0, -np.pi / 2)),
    "sidestep_1m": _free("sidestep_1m", (0.0, 1.0, 0.0)), "diagonal_4m": _free("diagonal_4m", (4.0, 4.0, 0.0)),
    "l_corridor": _l_corridor, "stairs": _stairs, "stepping_stones": _stepping_stones,
    "long_30m": _free("long_30m", (30.0, 0.0, 0.0)), "long_trail": _long_trail,
}
LATE_BOX = (0.30, 0.50, 0.35)  # a box 0.35 m high, wide enough to cover both feet's lanes


def _flat_late_box() -> World:
    """Flat ground; after the second step a box appears on the path 2.2 m out, four steps ahead: the first step it
    blocks starts three steps later, a step plus the map's latency budget (README, "Real robots") after it appears."""
    w = _flat()
    w.name = "flat_late_box"
    w.late = [LateObstacle((2.2, 0.0), LATE_BOX, after_steps=2, jitter=0.04)]
    return w


def _mixed_late_box() -> World:
    """``mixed``; after the first step a box appears on the ramp's flat top, four steps ahead: the first step it
    blocks starts three steps later, a step plus the map's latency budget (README, "Real robots") after it appears."""
    w = _mixed()
    w.name = "mixed_late_box"
    w.late = [LateObstacle((1.9, 0.0), (0.30, 0.45, 0.35), base=float(np.tan(PITCH_RAMP_ANGLE)), after_steps=1,
                           jitter=0.04)]
    return w


def _pen(center: tuple[float, float], inner: float = 1.4, height: float = 0.5, thickness: float = 0.1) -> list[Polytope]:
    """Four walls closing a square of ``inner`` metres (inner faces) round ``center``: no way in."""
    cx, cy = center
    h = inner / 2 + thickness / 2
    return [_wall(cx - h - thickness / 2, cy - h, cx + h + thickness / 2, cy - h, height, thickness),
            _wall(cx - h - thickness / 2, cy + h, cx + h + thickness / 2, cy + h, height, thickness),
            _wall(cx - h, cy - h, cx - h, cy + h, height, thickness),
            _wall(cx + h, cy - h, cx + h, cy + h, height, thickness)]


def _pen_goal() -> World:
    """An unreachable goal: inside a closed pen, walls 0.5 m high (too high to step over), 1.4 m across."""
    return World([ground(), *_pen((3.0, 0.0))], "pen_goal", goal=(3.0, 0.0, 0.0))


def _cliff_goal() -> World:
    """An unreachable goal: the start's ground ends in a 1 m drop at x 1.8; the goal is on the ground below."""
    return World([ground(-1.0), box((-1.1, 0.0, -0.5), (5.8, 8.0, 1.0), name="plateau")], "cliff_goal",
                 goal=(3.0, 0.0, 0.0))


#: Worlds that go wrong on purpose (a box that appears on the path, a goal no robot can reach), apart from the
#: courses so that what walks or checks every course does not take them for one.
PERTURBED: dict[str, Callable[[], World]] = {
    "flat_late_box": _flat_late_box, "mixed_late_box": _mixed_late_box, "pen_goal": _pen_goal,
    "cliff_goal": _cliff_goal,
}
TABLE_I = ("flat", "pitch_ramp", "chevron_hurdle", "mixed")
HARD = ("turn_180", "turn_90", "sidestep_1m", "diagonal_4m", "l_corridor", "stairs", "stepping_stones", "long_30m")


def scenario_names() -> list[str]:
    """Every scenario by name, courses and perturbed worlds, sorted (the choices of ``--scenario``)."""
    return sorted({**SCENARIOS, **PERTURBED})


def make_world(name: str) -> World:
    """One of the named scenarios: DESIGN section 11's Table I courses, the hard suite (``HARD``) and the
    perturbed worlds (``PERTURBED``)."""
    make = SCENARIOS.get(name) or PERTURBED.get(name)
    if make is None:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(scenario_names())}")
    return make()


def goal_pose(name: str) -> tuple[float, float, float]:
    """(x, y, yaw) of a scenario's goal feet midpoint on the ground."""
    return make_world(name).goal


def rasterize(world: World, resolution: float, x_range: tuple[float, float],
              y_range: tuple[float, float]) -> ElevationMap:
    """A ground-truth ElevationMap of a world: exact heights and normals at cell centres."""
    from common.terrain.terrain_map import ElevationMap
    m = ElevationMap.empty(resolution, x_range, y_range)
    h, w = m.shape
    rows, cols = np.mgrid[0:h, 0:w]
    x, y = m.cell_centers(rows, cols)
    z, n = world._vertical(x, y)
    known = np.isfinite(z)
    m.height[...] = np.where(known, z, np.nan)
    m.normal[...] = np.where(known[..., None], n, np.nan)
    m.variance[...] = np.where(known, 0.0, np.nan)
    m.mark_changed((0, h), (0, w))
    return m
