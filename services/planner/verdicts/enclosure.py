"""Whether a goal the planner finds cut off is cut off for good: the ground round it, mapped and unmapped.

The planner's connectivity check (the guide's grid) says that no route over mapped foothold cells joins start and
goal now. This module looks again, optimistically, on a grid of 6 cm cells:
- a foot stands on a mapped cell with no drop or riser higher than ``max_step_height`` within a sole's width, and
  steps to another within one step's reach whose height differs by at most that much, when its swing clears
  what lies between (widened by half a sole, so a gap in a wall narrower than a foot lets no foot through);
- a stretch of unmapped ground at least a stance wide (both soles side by side) may hold anything walkable: it
  joins the mapped cells round it whose heights differ by no more than a staircase of soles at
  ``max_step_height`` risers climbs between them. (A narrower stretch, such as the shadow at the foot of a cliff
  or a gap in a wall, lets no robot through, whatever it holds.)
If even so the goal's ground does not join the start's, no scan of the unmapped ground can change that: the goal
is ENCLOSED when its ground is closed in on every side inside the search region, and cut off for good (NO_PATH,
final) when it reaches only the region's edge. Otherwise unmapped ground may still join them (NO_PATH, not final).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from common.model.messages import Feet
from common.pluginlib.params import ParameterSet
from services.planner.heuristic.cell_grid import neighbour_offsets, offset_pairs

CELL = 0.06  # m: the grid the ground is looked at on (whole map cells, so a 10 cm wall fills its cells)
MAX_BORDER = 400  # border cells of one unmapped stretch compared pairwise (evenly thinned beyond that)


@dataclass
class CutOff:
    """Why a goal is not connected to the start: ENCLOSED or NO_PATH, whether scans can change it, and a sentence."""

    code: str
    final: bool
    message: str


@dataclass
class _Grid:
    x0: float
    y0: float
    res: float
    top: np.ndarray      # highest mapped height per cell (NaN: unmapped)
    stand: np.ndarray    # a foot can stand there: mapped, no drop or riser over max_step_height within a sole
    unknown: np.ndarray  # nothing mapped in the cell

    def cell(self, x: float, y: float) -> tuple[int, int]:
        return int((y - self.y0) // self.res), int((x - self.x0) // self.res)

    def xy(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return np.column_stack([self.x0 + (cols + 0.5) * self.res, self.y0 + (rows + 0.5) * self.res])


def _grid(terrain: Any, bounds: tuple[float, float, float, float], max_dz: float) -> _Grid:
    """Blocks of whole map cells over ``bounds`` (x0, x1, y0, y1), clipped to the map."""
    res = float(terrain.resolution)
    k = max(1, int(round(CELL / res)))
    H, W = terrain.height.shape
    c0 = max(0, int(math.floor((bounds[0] - terrain.origin[0]) / res)))
    c1 = min(W, int(math.ceil((bounds[1] - terrain.origin[0]) / res)))
    r0 = max(0, int(math.floor((bounds[2] - terrain.origin[1]) / res)))
    r1 = min(H, int(math.ceil((bounds[3] - terrain.origin[1]) / res)))
    h, w = max(1, -(-(r1 - r0) // k)), max(1, -(-(c1 - c0) // k))
    block = np.full((h * k, w * k), np.nan)
    block[:r1 - r0, :c1 - c0] = terrain.height[r0:r1, c0:c1]
    cells = block.reshape(h, k, w, k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # unmapped blocks give NaN, as they should
        lo = np.nanmin(cells, axis=(1, 3))
        hi = np.nanmax(cells, axis=(1, 3))
    known = np.isfinite(hi)
    low = -ndimage.maximum_filter(np.where(known, -lo, -np.inf), size=3, mode="nearest")  # lowest within a sole
    high = ndimage.maximum_filter(np.where(known, hi, -np.inf), size=3, mode="nearest")
    with np.errstate(invalid="ignore"):
        stand = known & (hi - low <= max_dz) & (high - hi <= max_dz)
    return _Grid(terrain.origin[0] + c0 * res, terrain.origin[1] + r0 * res, k * res, hi, stand, ~known)


def _steps(g: _Grid, reach: float, max_dz: float, clear: float) -> np.ndarray:
    """A label per cell: the mapped cells a foot can step between (one component per patch of ground)."""
    shape = g.top.shape
    idx = np.arange(g.top.size).reshape(shape)
    top = np.where(g.stand, g.top, np.nan)
    over = ndimage.maximum_filter(np.where(g.unknown, -np.inf, g.top), size=3, mode="nearest")  # a sole's width
    rows, cols = [], []
    for di, dj in neighbour_offsets(reach / g.res):
        a, b = offset_pairs(shape, di, dj)
        with np.errstate(invalid="ignore"):
            link = g.stand[a] & g.stand[b] & (np.abs(top[a] - top[b]) <= max_dz)
        n = max(abs(di), abs(dj))
        roof = np.fmax(top[a], top[b]) + clear
        for s in range(1, n):
            si, sj = int(round(s * di / n)), int(round(s * dj / n))
            mid = (slice(si, shape[0] - di + si), slice(max(0, -dj) + sj, shape[1] - max(0, dj) + sj))
            link &= over[mid] <= roof
        rows.append(idx[a][link])
        cols.append(idx[b][link])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(g.top.size, g.top.size)).tocsr()
    return connected_components(graph, directed=False)[1].reshape(shape)


class _Union:
    def __init__(self) -> None:
        self.up: dict[Any, Any] = {}

    def find(self, a: Any) -> Any:
        while self.up.get(a, a) != a:
            a = self.up[a]
        return a

    def join(self, a: Any, b: Any) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.up[ra] = rb


def _stretches(g: _Grid, width: float) -> np.ndarray:
    """A label per cell of unmapped ground at least ``width`` wide (0 elsewhere): what may hold a way through."""
    k = max(1, int(math.ceil(width / g.res - 1e-9)))
    wide = ndimage.binary_opening(g.unknown, structure=np.ones((k, k), bool))
    return ndimage.label(wide, structure=np.ones((3, 3), bool))[0]


def _bridge(g: _Grid, labels: np.ndarray, stretches: np.ndarray, union: _Union, slope: float, max_dz: float,
            extra: dict[int, list[tuple[Any, float, float, float]]]) -> None:
    """Join the patches that a stretch of unmapped ground may connect: those round it whose heights differ by at
    most ``max_dz`` plus ``slope`` times their distance. ``extra``: more points (label, x, y, z) per stretch, such
    as start feet standing on unmapped cells."""
    around = ndimage.grey_dilation(stretches, size=(3, 3))  # a cell next to a stretch gets its label (the largest)
    rows, cols = np.nonzero(g.stand & (around > 0))
    by_stretch = {k: list(v) for k, v in extra.items()}
    for (x, y), r, c in zip(g.xy(rows, cols), rows, cols):
        by_stretch.setdefault(int(around[r, c]), []).append((int(labels[r, c]), float(x), float(y), float(g.top[r, c])))
    for pts in by_stretch.values():
        if len(pts) > MAX_BORDER:
            pts = [pts[i] for i in np.linspace(0, len(pts) - 1, MAX_BORDER).astype(int)]
        labs = [p[0] for p in pts]
        arr = np.array([p[1:] for p in pts])
        dist = np.hypot(arr[:, None, 0] - arr[None, :, 0], arr[:, None, 1] - arr[None, :, 1])
        ok = np.abs(arr[:, None, 2] - arr[None, :, 2]) <= max_dz + slope * dist
        for i, j in zip(*np.nonzero(np.triu(ok, 1))):
            if labs[i] != labs[j]:
                union.join(labs[i], labs[j])


def _nearest(g: _Grid, mask: np.ndarray, x: float, y: float, radius: float) -> list[tuple[int, int]]:
    """The cells of ``mask`` within ``radius`` metres of (x, y), nearest first."""
    r, c = g.cell(x, y)
    k = int(math.ceil(radius / g.res))
    h, w = mask.shape
    rr, cc = np.mgrid[max(0, r - k):min(h, r + k + 1), max(0, c - k):min(w, c + k + 1)]
    ok = mask[rr, cc] & ((rr - r) ** 2 + (cc - c) ** 2 <= k * k)
    order = np.argsort(((rr - r) ** 2 + (cc - c) ** 2)[ok], kind="stable")
    return list(zip(rr[ok][order].tolist(), cc[ok][order].tolist()))


def reach_of(params: ParameterSet) -> float:
    """The farthest a foot lands from the stance foot (the step polygon's farthest corner)."""
    xs, ys = params.get_floats("step_range/x"), params.get_floats("step_range/y")
    return max(math.hypot(x, y) for x, y in zip(xs, ys))


def cut_off(terrain: Any, params: ParameterSet, bounds: tuple[float, float, float, float], start: Feet,
            goal: Feet) -> CutOff:
    """Why ``goal`` (placed feet) is not connected to ``start`` over the map within ``bounds`` (x0, x1, y0, y1)."""
    max_dz = params.get_float("max_step_height", 0.20)
    g = _grid(terrain, bounds, max_dz)
    labels = _steps(g, reach_of(params) + g.res, max_dz, params.get_float("step/max_swing_height", 0.35) - 0.05)
    stance = params.get_float("foot/separation", 0.22) + params.get_float("foot/size/y", 0.14)
    stretches = _stretches(g, stance)
    union = _Union()
    extra: dict[int, list[tuple[Any, float, float, float]]] = {}
    for f in (start.left, start.right):  # the robot stands there: on mapped ground, or on a stretch it hides
        for r, c in _nearest(g, g.stand | (stretches > 0), f.pose.x, f.pose.y, 0.3):
            if stretches[r, c]:
                points = extra.setdefault(int(stretches[r, c]), [])
                if ("start", f.pose.x, f.pose.y, f.pose.z) not in points:
                    points.append(("start", f.pose.x, f.pose.y, f.pose.z))
            elif abs(g.top[r, c] - f.pose.z) <= max_dz:
                union.join("start", int(labels[r, c]))
    _bridge(g, labels, stretches, union, max_dz / params.get_float("foot/size/x", 0.26), max_dz, extra)
    goals = [cells[0] for f in (goal.left, goal.right) if (cells := _nearest(g, g.stand, f.pose.x, f.pose.y, 0.15))]
    name = params.name
    if not goals or any(union.find(int(labels[c])) == union.find("start") for c in goals):
        return CutOff("NO_PATH", False, "no route over the mapped ground joins the start and the goal, but ground "
                                        "not mapped yet may still join them")
    root = union.find(int(labels[goals[0]]))
    ground = g.stand & (np.vectorize(union.find, otypes=[object])(labels) == root)
    joined = np.unique(ndimage.grey_dilation(stretches, size=(3, 3))[ground])
    ground |= np.isin(stretches, joined[joined > 0])  # the unmapped ground next to it may be more of it
    if ground[0].any() or ground[-1].any() or ground[:, 0].any() or ground[:, -1].any():
        margin = params.get_float("search/region_margin", 1.5)
        return CutOff("NO_PATH", True, f"the goal's ground is cut off from the start's within the search region "
                                       f"(search/region_margin {margin:.2f} m round start and goal): every way "
                                       f"between needs a step higher than {name}'s max_step_height {max_dz:.2f} m "
                                       f"or crosses an obstacle, whatever the unmapped ground holds")
    rows, cols = np.nonzero(ground)
    xy = g.xy(rows, cols)
    return CutOff("ENCLOSED", True, f"the goal is enclosed: its ground, {ground.sum() * g.res ** 2:.1f} m² from "
                                    f"({xy[:, 0].min():.2f}, {xy[:, 1].min():.2f}) to ({xy[:, 0].max():.2f}, "
                                    f"{xy[:, 1].max():.2f}), is closed in on every side by obstacles or steps "
                                    f"higher than {name}'s max_step_height {max_dz:.2f} m")
