"""``long_trail`` is what it claims, on its exact ground truth (no services): 50 m long, walkable to the goal
with a robot's step limits, carrying the other courses' features, and its dead end closed and seen late."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from common.sim.lidar import SensorPose, SpinningLidar, scan
from common.sim.long_trail import CENTRE, DEAD_END, DEAD_END_CAP, DEPTH, GOAL, HALF, WALL_H, layout
from common.sim.worlds import make_world, rasterize, scenario_names

RES = 0.05          # m per cell of the reachability grid
FLAT = 0.04         # m: a cell is a place to stand when its 3 x 3 neighbourhood varies by no more than this
MAX_STEP_UP = 0.20  # m: the default robot's max_step_height
GAP = 0.30          # m a step may carry a foot over ground it cannot stand on
SWING = 0.25        # m a swinging foot clears above the higher of its two footholds
X_RANGE, Y_RANGE = (-2.0, 32.0), (-2.0, 10.0)


@pytest.fixture(scope="module")
def world():
    return make_world("long_trail")


@pytest.fixture(scope="module")
def truth(world):
    """The true height map at 5 cm over the whole course."""
    return rasterize(world, RES, X_RANGE, Y_RANGE).height.copy()


def cell(x: float, y: float) -> tuple[int, int]:
    return int((y - Y_RANGE[0]) / RES), int((x - X_RANGE[0]) / RES)


def _shift(a: np.ndarray, dr: int, dc: int, fill: float) -> np.ndarray:
    out = np.full_like(a, fill)
    h, w = a.shape
    out[max(dr, 0):h + min(dr, 0), max(dc, 0):w + min(dc, 0)] = a[max(-dr, 0):h - max(dr, 0), max(-dc, 0):w - max(dc, 0)]
    return out


def reachable(height: np.ndarray, start: tuple[float, float]) -> np.ndarray:
    """The cells a robot standing at ``start`` can reach: it stands on flat patches, steps up or down by at most
    MAX_STEP_UP, and steps across up to GAP of ground it cannot stand on (a pit, an edge) as long as nothing there
    rises more than SWING above where it steps from. A coarse flood fill, patch by patch."""
    stand = (ndimage.maximum_filter(height, 3) - ndimage.minimum_filter(height, 3)) <= FLAT
    labels, _ = ndimage.label(stand)
    first = labels[cell(*start)]
    assert first > 0, "the start is no place to stand"
    reached = labels == first
    while True:
        hi = np.where(reached, height, -np.inf)
        lo = np.where(reached, height, np.inf)
        for k in range(int(round(GAP / RES))):
            moves = [(0, 1), (0, -1), (1, 0), (-1, 0)] + ([(1, 1), (1, -1), (-1, 1), (-1, -1)] if k % 2 else [])
            nhi, nlo = hi.copy(), lo.copy()
            for dr, dc in moves:
                nhi = np.maximum(nhi, _shift(hi, dr, dc, -np.inf))
                nlo = np.minimum(nlo, _shift(lo, dr, dc, np.inf))
            over = height <= nhi + SWING  # the swing passes over it (walls stop it)
            hi, lo = np.where(over, nhi, -np.inf), np.where(over, nlo, np.inf)
        landing = stand & ~reached & (height <= hi + MAX_STEP_UP) & (height >= lo - MAX_STEP_UP)
        new = np.setdiff1d(np.unique(labels[landing]), [0])
        if new.size == 0:
            return reached
        reached |= np.isin(labels, new)


def blocked(height: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """The height map with a tall wall over the rectangle (x0, y0)-(x1, y1)."""
    out = height.copy()
    (r0, c0), (r1, c1) = cell(x0, y0), cell(x1, y1)
    out[min(r0, r1):max(r0, r1) + 1, min(c0, c1):max(c0, c1) + 1] = WALL_H
    return out


def test_long_trail_is_a_shipped_scenario_50_m_long_ending_at_its_goal(world):
    assert "long_trail" in scenario_names()
    _, trail = layout()
    assert trail.length() >= 45.0
    assert world.goal == GOAL and tuple(world.goal[:2]) == CENTRE[-1]
    assert [tuple(p) for p in world.route] == list(CENTRE[1:-1])
    turns = [np.sign((b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]))
             for a, b, c in zip(CENTRE, CENTRE[1:], CENTRE[2:])]
    assert 1 in turns and -1 in turns, "the trail turns both ways"


def test_the_trail_carries_the_other_courses_features(world):
    _, trail = layout()
    assert set(trail.features) >= {"pitch_ramp", "chevron_hurdle", "stairs", "stepping_stones"}
    for name, spots in trail.features.items():
        for x, y, z in spots:
            assert world.height(x, y) == pytest.approx(z, abs=1e-6), (name, x, y)
    ramp_n = world.normal(*trail.features["pitch_ramp"][0][:2])
    assert np.degrees(np.arccos(ramp_n[2])) == pytest.approx(15.0, abs=1e-6)
    assert sum(p.name == "stone" for p in world.parts) == 6 and sum(p.name == "cinder_block" for p in world.parts) >= 20


def test_the_centre_line_runs_between_walls(world):
    """Every 10 cm of the centre line is floor (or a feature), with a wall just past a half-width on both sides (away
    from the corners, where the next leg opens)."""
    for (x0, y0), (x1, y1) in zip(CENTRE[:-1], CENTRE[1:]):
        length = np.hypot(x1 - x0, y1 - y0)
        s = np.arange(HALF + 0.15, length - HALF - 0.15, 0.1)
        x, y = x0 + s / length * (x1 - x0), y0 + s / length * (y1 - y0)
        z = world.height(x, y)
        assert np.all((z >= -DEPTH) & (z <= 0.6 + 1e-9)), (x0, y0)
        side = np.array([-(y1 - y0), x1 - x0]) / length
        for sign in (1, -1):
            wall = np.maximum(*(world.height(x + sign * d * side[0], y + sign * d * side[1])
                                for d in (HALF + 0.02, HALF + 0.08)))
            assert np.all(wall >= WALL_H - 1e-9), ("no wall beside leg", (x0, y0), sign)


def test_the_goal_is_reachable_on_the_ground_truth_and_only_across_the_stones(truth):
    reached = reachable(truth, (0.0, 0.0))
    assert reached[cell(*GOAL[:2])], "the goal cannot be reached from the start"
    assert not reached[cell(15.0, 3.0)] and not reached[cell(-1.5, 0.0)], "the walls leak"
    pit = truth.copy()  # the stones sunk to the pit's floor: the trail ends at the pit
    rows, cols = np.nonzero(np.abs(truth) < 1e-9)
    in_pit = [(r, c) for r, c in zip(rows, cols) if 3.5 < Y_RANGE[0] + (r + 0.5) * RES < 5.5
              and 19.0 < X_RANGE[0] + (c + 0.5) * RES < 21.0]
    pit[tuple(np.array(in_pit).T)] = -DEPTH
    assert not reachable(pit, (0.0, 0.0))[cell(*GOAL[:2])]


def test_the_dead_end_is_a_real_branch_and_closed(truth):
    end = DEAD_END[-1]
    assert reachable(truth, (0.0, 0.0))[cell(*end)], "the dead end is not open from the trail"
    mouth = blocked(truth, 21.2, 7.0, 21.3, 9.0)  # a wall across the branch just past the junction
    inside = reachable(mouth, end)
    assert not inside[cell(*GOAL[:2])] and not inside[cell(0.0, 0.0)] and not inside[cell(20.0, 2.0)]
    assert inside[cell(24.0, 8.0)], "the branch itself should still be open up to the mouth"
    assert reachable(mouth, (0.0, 0.0))[cell(*GOAL[:2])], "the goal must not need the dead end"


def _cap_points(world, x: float, y: float, yaw: float) -> int:
    """Lidar returns from the face of the wall that closes the dead end, seen from a head above (x, y)."""
    x0, y0, x1, y1, _, _ = DEAD_END_CAP
    pts, _ = scan(world, SensorPose(np.array([x, y, 1.6]), yaw), SpinningLidar(noise=0.0))
    on = ((pts[:, 0] > x0 + 0.01) & (pts[:, 0] < x1 - 0.01) & (np.abs(pts[:, 1] - y0) < 0.02)
          & (pts[:, 2] > 0.05))
    return int(on.sum())


def test_the_dead_end_is_closed_out_of_sight_until_the_robot_is_inside_it(world):
    # from leg C, looking down the branch that heads for the goal, and from the junction itself: nothing of its end
    for x in (12.0, 16.0, 20.0, 22.0, 24.0):
        assert _cap_points(world, x, 8.0, 0.0) == 0, x
    assert _cap_points(world, 25.0, 8.0, 0.0) > 100  # 4.5 m past the junction, at the branch's corner
    assert _cap_points(world, 26.0, 7.5, -np.pi / 2) > 100


def test_scan_stops_follow_the_trail_and_see_its_whole_centre_line(world):
    stops = world.scan_stops(1.5)
    assert np.hypot(stops[-1][0] - GOAL[0], stops[-1][1] - GOAL[1]) < 1e-9
    xy = np.array([s[:2] for s in stops])
    assert np.all(np.linalg.norm(np.diff(xy, axis=0), axis=1) <= 1.5 + 1e-9)
    seen = np.zeros((int(np.ptp(Y_RANGE) / 0.1), int(np.ptp(X_RANGE) / 0.1)), bool)
    for x, y, yaw, z in stops:
        assert -DEPTH <= z <= 0.6 + 1e-9, (x, y, z)
        pts, _ = scan(world, SensorPose(np.array([x, y, z + 1.6]), yaw), SpinningLidar(noise=0.0))
        low = pts[pts[:, 2] < 0.7]
        r = ((low[:, 1] - Y_RANGE[0]) / 0.1).astype(int)
        c = ((low[:, 0] - X_RANGE[0]) / 0.1).astype(int)
        ok = (r >= 0) & (r < seen.shape[0]) & (c >= 0) & (c < seen.shape[1])
        seen[r[ok], c[ok]] = True
    line = [(x0 + t * (x1 - x0), y0 + t * (y1 - y0)) for (x0, y0), (x1, y1) in zip(CENTRE[:-1], CENTRE[1:])
            for t in np.linspace(0.0, 1.0, 50)]
    hits = [seen[int((y - Y_RANGE[0]) / 0.1), int((x - X_RANGE[0]) / 0.1)] for x, y in line]
    assert np.mean(hits) >= 0.95
