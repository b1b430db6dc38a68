"""Where a foot could stand at all, by how much of a sole the map knows round a point.

The terrain model places a sole only where at most ``max_unknown`` of its sample grid falls on unknown cells.
Scans at range leave stripes of known cells a few centimetres wide with gaps between: the heights there are
known, yet no sole fits at any heading. The guide links only cells where one fits, so a goal beyond a gap the
sensor has not filled yet is refused at once as not connected, instead of costing a search its whole budget.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from common.terrain.terrain_map import _sole_offsets
from services.planner.heuristic import footholds_kernel


def _sole_headings(foot_size: tuple[float, float], max_unknown: float, samples: tuple[int, int],
                   headings: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(du, dv, need): (headings, samples) world offsets of the sole samples per heading, and how many of them
    must fall on known cells."""
    uv = _sole_offsets(foot_size[0], foot_size[1], *samples)
    yaw = np.arange(headings) * (math.pi / headings)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    du = np.ascontiguousarray(c * uv[None, :, 0] - s * uv[None, :, 1])
    dv = np.ascontiguousarray(s * uv[None, :, 0] + c * uv[None, :, 1])
    return du, dv, int(math.ceil((1.0 - max_unknown) * len(uv) - 1e-9))


def could_stand(terrain: Any, x: np.ndarray, y: np.ndarray, foot_size: tuple[float, float], max_unknown: float,
                samples: tuple[int, int] = (6, 4), headings: int = 16) -> np.ndarray:
    """(N,) whether a sole centred at each point has at most ``max_unknown`` of its ``samples`` grid on unknown
    cells at one of ``headings`` yaws (spanning half a turn: the sole is symmetric), each sample counting the
    cell it falls in, as ``ElevationMap.known_at`` does. 16 headings move a sole's tip by under a map cell."""
    du, dv, need = _sole_headings(foot_size, max_unknown, samples, headings)
    return footholds_kernel.samples_fit(terrain.sole_buffers(), np.ascontiguousarray(x, np.float64),
                                        np.ascontiguousarray(y, np.float64), du, dv, need)


def could_stand_reference(terrain: Any, x: np.ndarray, y: np.ndarray, foot_size: tuple[float, float],
                          max_unknown: float, samples: tuple[int, int] = (6, 4), headings: int = 16) -> np.ndarray:
    """``could_stand`` in numpy over ``ElevationMap.known_at``, every sample of every heading at once: the
    specification its compiled kernel is tested against."""
    du, dv, need = _sole_headings(foot_size, max_unknown, samples, headings)
    px = np.asarray(x, np.float64)[:, None, None] + du
    py = np.asarray(y, np.float64)[:, None, None] + dv
    known = terrain.known_at(np.column_stack([px.ravel(), py.ravel()])).reshape(px.shape)
    return (known.sum(axis=2) >= need).any(axis=1)
