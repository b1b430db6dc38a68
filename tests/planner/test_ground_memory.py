"""The ground a rolling window drops stays in the planner's coarse memory: a body path planned after the robot has
walked out of a dead end does not lead back into it, what the memory says is what the map showed the last time,
and the memory stays the same size however far the window moves."""
from __future__ import annotations

import numpy as np
import pytest

from common.sim.worlds import World, box, ground, rasterize
from common.terrain.ground_memory import GroundMemory
from tests.planner.test_body_path import along, ask, xy

TILE = 64 * 0.02


def pocket() -> World:
    """A pocket of 1 m high walls open towards +x: its closed end at x = -2, its sides at y = +-1.2."""
    return World([ground(), box((-2.0, 0.0, 0.5), (0.1, 2.5, 1.0)), box((-1.0, 1.2, 0.5), (2.0, 0.1, 1.0)),
                  box((-1.0, -1.2, 0.5), (2.0, 0.1, 1.0))])


def walked_away(world: World, tiles: int, remember: bool):
    """A 6.4 m rolling window that saw the pocket, then moved ``tiles`` tiles along +x and saw its new ground."""
    m = rasterize(world, 0.02, (-3.2, 3.2), (-3.2, 3.2))
    m.rolling = True
    if remember:
        m.memory = GroundMemory.around(0.0, 0.0, m.resolution)
    assert m.move((m.origin[0] + tiles * TILE, m.origin[1]))
    seen = rasterize(world, 0.02, m.x_range, m.y_range)
    m.height[...], m.normal[...] = seen.height, seen.normal
    return m


def test_a_body_path_does_not_lead_back_into_a_dead_end_the_window_has_left(planner):
    world = pocket()
    remembered, forgotten = walked_away(world, 5, True), walked_away(world, 5, False)
    assert np.isnan(remembered.heights_at(np.array([[-1.0, 0.0]])))[0], "the pocket has left the window"
    goal, start = (-4.0, 0.0), (6.0, 0.0)
    out = ask(planner, remembered, goal, start=start)
    assert out["status"] == "FOUND", out
    pts = along(xy(out))
    assert np.allclose(pts[-1], goal)
    assert world.height(pts[:, 0], pts[:, 1]).max() < 0.05, "no point of the path is on a wall"
    past = pts[np.abs(pts[:, 0] + 1.0) < 0.05]
    assert len(past) and np.abs(past[:, 1]).min() > 1.2, "it goes round the pocket, outside its walls"
    # without the memory the pocket is unknown ground, and the straight way through it looks the cheapest
    blind = along(xy(ask(planner, forgotten, goal, start=start)))
    assert world.height(blind[:, 0], blind[:, 1]).max() > 0.5, "the forgetful path runs into the closed end"


def test_the_memory_says_what_the_map_showed_the_last_time_and_stays_bounded():
    with_box = World([ground(), box((0.0, 0.0, 0.25), (0.4, 0.4, 0.5))])
    m = rasterize(with_box, 0.02, (-3.2, 3.2), (-3.2, 3.2))
    m.rolling = True
    m.memory = mem = GroundMemory.around(0.0, 0.0, m.resolution)
    assert m.move((m.origin[0] + 5 * TILE, m.origin[1]))
    share, low, top, nz = mem.blocks_at(np.array([0.05, -2.0, 9.0]), np.array([0.05, 2.0, 0.0]), m.resolution)
    assert share[:2].tolist() == [1.0, 1.0] and share[2] == 0.0
    assert top[0] == pytest.approx(0.5, abs=1e-6) and top[1] == pytest.approx(0.0, abs=1e-6)
    assert nz[1] == pytest.approx(1.0) and np.isnan(top[2])
    # the window comes back, the box is gone, the window leaves again: the memory holds the bare ground
    assert m.move((-3.2, -3.2))
    m.height[...] = rasterize(World([ground()]), 0.02, m.x_range, m.y_range).height
    assert m.move((m.origin[0] + 5 * TILE, m.origin[1]))
    assert mem.blocks_at(np.array([0.05]), np.array([0.05]), m.resolution)[2][0] == pytest.approx(0.0, abs=1e-6)
    # 200 m further on, the memory is as large as it was and spans the window
    shape = mem.shape
    for _ in range(160):
        m.move((m.origin[0] + TILE, m.origin[1]))
    assert mem.shape == shape
    cx = mem.origin[0] + 0.5 * shape[1] * mem.cell
    assert abs(cx - (m.origin[0] + 3.2)) <= 0.25 * shape[1] * mem.cell + 1e-9
    assert np.isnan(mem.blocks_at(np.array([0.05]), np.array([0.05]), m.resolution)[2][0]), "the start is forgotten"


def test_remembered_ground_steers_a_body_path_but_never_alone_says_there_is_no_way(planner):
    """A goal in a pen the window saw and left: the memory closes it in, but what it shows is old (the pen may be
    open now), so the answer is the way over the ground the map no longer holds, not NO_PATH."""
    pen = World([ground(), box((-2.0, 0.0, 0.5), (0.1, 2.5, 1.0)), box((0.0, 0.0, 0.5), (0.1, 2.5, 1.0)),
                 box((-1.0, 1.2, 0.5), (2.0, 0.1, 1.0)), box((-1.0, -1.2, 0.5), (2.0, 0.1, 1.0))])
    remembered = walked_away(pen, 5, True)
    out = ask(planner, remembered, (-1.0, 0.0), start=(6.0, 0.0))
    assert out["status"] == "FOUND", out
    assert np.allclose(along(xy(out))[-1], (-1.0, 0.0))
    # the same pen in the window itself is seen now: no way, at once
    seen = rasterize(pen, 0.02, (-3.2, 3.2), (-3.2, 3.2))
    seen.rolling = True
    out = ask(planner, seen, (-1.0, 0.0), start=(2.0, 0.0))
    assert out["status"] == "NO_PATH" and out["reason_code"] == "ENCLOSED", out
