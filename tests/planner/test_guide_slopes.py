"""The guide's pull on slopes steeper than a robot may face straight up: it turns the feet to a heading they stand at."""
from __future__ import annotations

import math

import numpy as np

from services.planner.heuristic.guide import standable_bearing


def _slope_normal(slope: float, fall: float) -> np.ndarray:
    """The unit normal of ground rising at ``slope`` towards the heading ``fall + pi`` (the normal leans to ``fall``)."""
    return np.array([[math.sin(slope) * math.cos(fall), math.sin(slope) * math.sin(fall), math.cos(slope)]])


def _tilt(bearing: float, normal: np.ndarray) -> tuple[float, float]:
    """(|pitch|, |roll|) of a sole facing ``bearing`` on ground of ``normal``, as ``align_soles`` computes them."""
    n0, n1, n2 = normal[0]
    c, s = math.cos(bearing), math.sin(bearing)
    lx, ly = c * n0 + s * n1, c * n1 - s * n0
    return abs(math.atan2(lx, n2)), abs(math.atan2(-ly, math.hypot(lx, n2)))


def test_a_bearing_up_a_ramp_too_steep_to_face_turns_to_where_the_sole_stands():
    normal = _slope_normal(math.radians(15.0), math.pi)  # rising along +x
    for bearing in (0.0, 0.05, -0.05, math.pi, 0.3):
        turned = float(standable_bearing(np.array([bearing]), normal, 0.25, 0.25)[0])
        pitch, roll = _tilt(turned, normal)
        assert pitch <= 0.25 and roll <= 0.25, (bearing, turned, pitch, roll)
        assert abs(math.remainder(turned - bearing, 2 * math.pi)) < 0.6  # the least turn, not a sidestep
    # within 0.15 rad of the fall line both ways turn the same way (noisy normals pull one way)
    a, b = standable_bearing(np.array([0.1, -0.1]), np.vstack([normal, normal]), 0.25, 0.25)
    assert a > 0.1 and b > 0.0


def test_ground_a_sole_stands_on_facing_any_way_or_none_keeps_its_bearing():
    bearings = np.array([0.0, 1.0, -2.0, np.nan])
    flat = np.tile(_slope_normal(math.radians(10.0), 0.3), (4, 1))
    out = standable_bearing(bearings, flat, 0.25, 0.25)
    assert np.array_equal(out[:3], bearings[:3]) and np.isnan(out[3])
    wall = np.tile(_slope_normal(math.radians(40.0), 0.3), (4, 1))  # no heading keeps both tilts in limits
    assert np.array_equal(standable_bearing(bearings, wall, 0.25, 0.25)[:3], bearings[:3])
    unknown = np.full((4, 3), np.nan)
    assert np.array_equal(standable_bearing(bearings, unknown, 0.25, 0.25)[:3], bearings[:3])
    across = _slope_normal(math.radians(15.0), 0.5 * math.pi)  # walking along the slope: it rolls, not pitches
    turned = float(standable_bearing(np.array([0.0]), across, 0.25, 0.35)[0])
    assert turned == 0.0


def test_a_bearing_just_right_of_the_fall_line_turns_past_it_to_the_left_limit():
    normal = _slope_normal(math.radians(15.0), math.pi)
    lo = math.acos(math.tan(0.25) / math.tan(math.radians(15.0)))
    for bearing in (-0.1, -0.01, 0.0, 0.01):
        turned = float(standable_bearing(np.array([bearing]), normal, 0.25, 0.25)[0])
        assert turned >= lo - 1e-9, (bearing, turned)
    right = float(standable_bearing(np.array([-0.2]), normal, 0.25, 0.25)[0])  # beyond the dead band: its own side
    assert right <= -lo + 1e-9
