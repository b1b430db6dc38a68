"""``long_trail``: a 50 m course between walls that winds both ways and carries every other course's feature.

The corridor is 2 m wide between walls 2 m high (above the head sensor, so nothing beyond a wall is ever seen),
laid on a floor over a drop of 0.5 m (the stepping stones' pit is a gap in that floor). From the start at the
origin facing +x:

- leg A, +x 10 m: the pitch ramp (15 deg up, flat top, 15 deg down, full width); turn left
- leg B, +y  8 m: a chevron hurdle (two chevrons); turn right
- leg C, +x 10 m: a stair, four risers of 0.15 m up, a landing, four down; turn right
- leg D, -y  8 m: stepping stones over the pit; turn left
- leg E, +x 10 m: one more chevron; turn left
- leg F, +y  4 m: the goal (30, 4), facing +y, 1 m before the end wall.

The dead end: where leg C turns right, the corridor also goes straight on towards the goal, 6 m, then turns
right towards it too and is closed 3.5 m further. From leg C it looks like the shortcut; its closing wall is
around that turn, so it is seen only from inside the branch, 4.5 m past the junction at (20, 8).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.sim.solids import Polytope, box, ground, placed, ramp, step
from common.sim.worlds import PITCH_RAMP_ANGLE, World, chevron

HALF = 1.0        # m from the centre line to a wall's inner face
WALL_T = 0.10     # m, wall thickness
WALL_H = 2.0      # m above the floor
DEPTH = 0.5       # m from the floor down to the ground outside the walls and in the pit
RISE = float(np.tan(PITCH_RAMP_ANGLE))
RISER, TREAD, LANDING = 0.15, 0.30, 0.6
STONE = (0.32, 0.22)
PIT = (0.8, 2.75)  # the stepping stones' pit along their leg, from the feature's start

#: the centre line, start to goal (corners in order)
CENTRE: tuple[tuple[float, float], ...] = ((0.0, 0.0), (10.0, 0.0), (10.0, 8.0), (20.0, 8.0), (20.0, 0.0),
                                           (30.0, 0.0), (30.0, 4.0))
GOAL = (30.0, 4.0, float(np.pi / 2))
#: the dead end's centre line, from the junction on leg C to its closed end
DEAD_END: tuple[tuple[float, float], ...] = ((20.0, 8.0), (26.0, 8.0), (26.0, 5.5))

#: inner faces of the walls, (x0, y0, x1, y1, outward x, outward y)
FACES: tuple[tuple[float, ...], ...] = (
    (-1, -1, -1, 1, -1, 0),     # behind the start
    (-1, 1, 9, 1, 0, 1), (-1, -1, 11, -1, 0, -1),            # leg A
    (9, 1, 9, 9, -1, 0), (11, -1, 11, 7, 1, 0),              # leg B
    (9, 9, 27, 9, 0, 1), (11, 7, 19, 7, 0, -1),              # leg C, its left wall running on along the dead end
    (21, 7, 21, 1, 1, 0), (19, 7, 19, -1, -1, 0),            # leg D
    (21, 1, 29, 1, 0, 1), (19, -1, 31, -1, 0, -1),           # leg E
    (29, 1, 29, 5, -1, 0), (31, -1, 31, 5, 1, 0), (29, 5, 31, 5, 0, 1),   # leg F and the wall past the goal
    (21, 7, 25, 7, 0, -1), (25, 7, 25, 4.5, -1, 0), (27, 9, 27, 4.5, 1, 0),  # the dead end's walls
)
DEAD_END_CAP = (25.0, 4.5, 27.0, 4.5, 0.0, -1.0)  # the wall that closes it


@dataclass
class Trail:
    """The course's layout as plain data, for tests and tools: where each feature is (world x, y and the height of
    its top there) and the two centre lines."""

    centre: tuple[tuple[float, float], ...] = CENTRE
    dead_end: tuple[tuple[float, float], ...] = DEAD_END
    features: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)

    def length(self) -> float:
        """Metres along the centre line, start to goal."""
        pts = np.asarray(self.centre, float)
        return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _leg(k: int) -> tuple[float, float, float]:
    """(x, y, yaw) of the start of the centre line's leg ``k`` (0: leg A)."""
    (x0, y0), (x1, y1) = CENTRE[k], CENTRE[k + 1]
    return x0, y0, float(np.arctan2(y1 - y0, x1 - x0))


def _to_world(k: int, s: float, lateral: float = 0.0) -> tuple[float, float]:
    x, y, yaw = _leg(k)
    return (x + s * np.cos(yaw) - lateral * np.sin(yaw), y + s * np.sin(yaw) + lateral * np.cos(yaw))


def wall(face: tuple[float, ...]) -> Polytope:
    """The wall behind an inner face: outside it, as long as the face plus a thickness at each end (so corners close),
    from the ground outside up to WALL_H above the floor."""
    x0, y0, x1, y1, ox, oy = (float(v) for v in face)
    length = float(np.hypot(x1 - x0, y1 - y0)) + 2 * WALL_T
    centre = ((x0 + x1) / 2 + ox * WALL_T / 2, (y0 + y1) / 2 + oy * WALL_T / 2, (WALL_H - DEPTH) / 2)
    return box(centre, (length, WALL_T, WALL_H + DEPTH), (0.0, 0.0, float(np.arctan2(y1 - y0, x1 - x0))), "wall")


def floor(a: tuple[float, float], b: tuple[float, float], gaps: tuple[tuple[float, float], ...] = ()) -> list[Polytope]:
    """The floor of the corridor from ``a`` to ``b``, under its walls and one half-width past each end (so corners are
    covered), with ``gaps`` (distances along the leg from ``a``) left open down to the ground."""
    (x0, y0), (x1, y1) = a, b
    length, yaw = float(np.hypot(x1 - x0, y1 - y0)), float(np.arctan2(y1 - y0, x1 - x0))
    edges = [-HALF - WALL_T] + [v for g in gaps for v in g] + [length + HALF + WALL_T]
    out = []
    for lo, hi in zip(edges[::2], edges[1::2]):
        part = box(((lo + hi) / 2, 0.0, -DEPTH / 2), (hi - lo, 2 * (HALF + WALL_T), DEPTH), name="floor")
        out.append(placed(part, x0, y0, yaw))
    return out


def stair(s0: float) -> list[Polytope]:
    """Four risers up (three treads, a landing), four down to the floor, from ``s0`` along +x, across the corridor."""
    parts, s = [], s0
    for h, run in zip([RISER * k for k in (1, 2, 3, 4, 3, 2, 1)], [TREAD] * 3 + [LANDING] + [TREAD] * 3):
        parts.append(step(s, s + run, h, (-HALF, HALF)))
        s += run
    return parts


def stones(s0: float) -> list[Polytope]:
    """The stepping stones course's six staggered stones, tops level with the floor, over the pit from ``s0`` (the
    pit itself is the gap that ``floor`` leaves)."""
    return [box((s0 + x, 0.14 if k % 2 == 0 else -0.14, -DEPTH / 2), (*STONE, DEPTH), name="stone")
            for k, x in enumerate((1.0, 1.3, 1.6, 1.9, 2.2, 2.5))]


def layout() -> tuple[list[Polytope], Trail]:
    """The parts of the course and where its features are."""
    ramp_s, chevrons_b, stair_s, stones_s, chevron_e = 2.0, (3.5, 4.5), 3.0, 1.7, 5.0
    on_leg: dict[int, list[Polytope]] = {
        0: [ramp(ramp_s, ramp_s + 1.0, RISE, 2 * HALF, x_top_end=ramp_s + 1.6, x_down_end=ramp_s + 2.6)],
        1: [p for apex in chevrons_b for p in chevron(apex, 2 * HALF)],
        2: stair(stair_s),
        3: stones(stones_s),
        4: chevron(chevron_e, 2 * HALF),
    }
    parts = [ground(-DEPTH)]
    for k in range(len(CENTRE) - 1):
        gaps = ((stones_s + PIT[0], stones_s + PIT[1]),) if k == 3 else ()
        parts += floor(CENTRE[k], CENTRE[k + 1], gaps)
        x, y, yaw = _leg(k)
        parts += [placed(p, x, y, yaw) for p in on_leg.get(k, [])]
    parts += [p for a, b in zip(DEAD_END[:-1], DEAD_END[1:]) for p in floor(a, b)]
    parts += [wall(f) for f in FACES] + [wall(DEAD_END_CAP)]
    landing = stair_s + 3 * TREAD + LANDING / 2
    trail = Trail(features={
        "pitch_ramp": [(*_to_world(0, ramp_s + 0.5), 0.5 * RISE), (*_to_world(0, ramp_s + 1.3), RISE)],
        "chevron_hurdle": [(*_to_world(1, a), 0.15) for a in chevrons_b] + [(*_to_world(4, chevron_e), 0.15)],
        "stairs": [(*_to_world(2, stair_s + TREAD / 2), RISER), (*_to_world(2, landing), 4 * RISER)],
        "stepping_stones": [(*_to_world(3, stones_s + 1.0, 0.14), 0.0),
                            (*_to_world(3, stones_s + 1.15, 0.0), -DEPTH)],  # a stone, and the pit between two
    })
    return parts, trail


def long_trail() -> World:
    """The course as a World: the goal at the trail's end, the route through its corners."""
    parts, _ = layout()
    return World(parts, "long_trail", goal=GOAL, route=[tuple(p) for p in CENTRE[1:-1]])
