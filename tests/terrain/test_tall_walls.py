"""A wall taller than the sensor keeps is in the map (long_trail's corridor), while the edge rule that the wall
filter exists for still holds: a step's upper rim does not spill over its lower side."""
from __future__ import annotations

import numpy as np
import pytest

from common.sim.worlds import World, box, ground
from services.terrain.build import build_map_from_scans

POSES = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)]
PARAMS = {"terrain/resolution": 0.04, "terrain/map/x_range": [-1.0, 5.0], "terrain/map/y_range": [-2.0, 2.0]}


def corridor() -> World:
    """A 2 m wide corridor between walls 2 m high (above a 1.6 m head sensor), with a 0.3 m pit at its end."""
    return World([ground(), box((2.0, 1.05, 1.0), (6.0, 0.1, 2.0), name="left_wall"),
                  box((2.0, -1.05, 1.0), (6.0, 0.1, 2.0), name="right_wall"),
                  box((1.5, 0.0, 0.15), (3.0, 2.0, 0.3), name="floor_block")], "corridor", goal=(3.5, 0.0, 0.0))


@pytest.fixture(scope="module")
def fused():
    return build_map_from_scans(corridor(), POSES, PARAMS)


def _row(m, y: float, xs: np.ndarray) -> np.ndarray:
    return m.heights_at(np.stack([xs, np.full_like(xs, y)], 1))


def test_a_wall_rising_out_of_view_is_mapped_as_an_obstacle_along_its_face(fused):
    xs = np.arange(0.5, 3.0, 0.04)
    for face in (1.02, -1.02):
        h = _row(fused, face, xs)
        tall = np.isfinite(h) & (h > 1.0)
        assert tall.mean() > 0.9, f"wall face at y={face}: {tall.mean():.0%} of its cells mapped above 1 m"


def test_the_corridor_floor_beside_the_wall_stays_floor(fused):
    xs = np.arange(0.5, 2.5, 0.04)
    h = _row(fused, 0.85, xs)
    assert np.isfinite(h).mean() > 0.9 and np.nanmax(np.abs(h - 0.3)) < 0.03


def test_a_step_rim_does_not_spill_over_its_lower_side(fused):
    """Beyond the floor block's end (x = 3.0, 0.3 m down), no cell takes the block's height: the rule that keeps
    tall walls leaves low edges to the wall filter."""
    xs = np.arange(3.06, 3.6, 0.04)
    for y in (-0.4, 0.0, 0.4):
        h = _row(fused, y, xs)
        known = h[np.isfinite(h)]
        assert known.size == 0 or np.all(known < 0.1), f"y={y}: {np.round(h, 2)}"
