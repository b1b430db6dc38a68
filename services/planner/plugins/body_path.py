"""The stock body path planner: A* over the map's traversability cells, from the start through the waypoints to
the goal, with IHMC's rule for giving up (NO_PATH as soon as the open list empties, with the path to the reached
cell nearest the goal) and a word for why."""
from __future__ import annotations

import copy
import math
import time
from typing import Any

import numpy as np

from common.model.messages import Pose
from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import BodyPath, BodyPathPlanner
from services.planner.heuristic.body_search import closed_in, search
from services.planner.heuristic.traversability import BodyLimits, Traversability, traversability

#: how far (m) a start, waypoint or goal on a riser cell may move to the nearest cell off it
NUDGE = 0.3


class GridBodyPath(BodyPathPlanner):
    """A body path over ``heuristic/traversability`` cells (``body_path/cell_size``), found by A*
    (``heuristic/body_path_kernel.astar``, 8-connected) and straightened where a straight line costs no more.

    The search area is the box round start, waypoints and goal widened by ``body_path/margin``, joined with the map
    window when both together hold at most ``body_path/max_cells`` cells (a box alone of more is refused,
    OFF_MAP_LIMIT). What lies beyond the window depends on the map (``search_area``): a rolling map's window follows
    the robot, so the ground past its edges is unknown but may well be walked (the robot sees it when it gets
    there): the area reaches ``margin`` past the window and crosses it at ``1 + unknown_cost`` per metre. Nothing
    beyond a fixed map is ever mapped or walked: a point off it is refused and the area ends at its edge.
    When the open list empties, the reason says whose ground is closed in: the goal's (ENCLOSED; on a fixed map
    also by the map's edge), the start's (START_BLOCKED), or neither inside the area (OFF_MAP_LIMIT: a way round
    may lie farther out). ``max_time`` is checked between stretches (TIMEOUT), never before the first: the layer is
    built by then, and one search over it is bounded by its cells. ``body_path/min_distance`` is the goal distance
    beyond which navigation walks along a body path (read by the navigation library, not here).
    """

    lookup_name = "grid_body_path"

    def configure(self, params: ParameterSet) -> None:
        self.limits = BodyLimits.from_params(params)
        self.margin = float(self.setting(params, "margin", 2.0))
        self.max_cells = int(self.setting(params, "max_cells", 400_000))
        self.robot = params.name

    def find(self, terrain: Any, start: Pose, goal: Pose, waypoints: list[Pose], max_time: float) -> BodyPath:
        """The body path; a rolling map's ground memory (common.terrain.ground_memory) only steers it: what the
        memory shows is old, so a NO_PATH it makes is asked again without it, and only the map's own ground
        (seen now) or a search without the memory answers that no way exists."""
        path = self._find(terrain, start, goal, waypoints, max_time)
        if path.status != "NO_PATH" or getattr(terrain, "memory", None) is None:
            return path
        forgetful = copy.copy(terrain)
        forgetful.memory = None
        again = self._find(forgetful, start, goal, waypoints, max_time)
        return again if again.status != "NO_PATH" else path

    def _find(self, terrain: Any, start: Pose, goal: Pose, waypoints: list[Pose], max_time: float) -> BodyPath:
        t0 = time.monotonic()
        points = [start, *waypoints, goal]
        xs, ys = [p.x for p in points], [p.y for p in points]
        box = (min(xs) - self.margin, max(xs) + self.margin, min(ys) - self.margin, max(ys) + self.margin)
        fixed = terrain is not None and not bool(getattr(terrain, "rolling", False))
        if fixed:
            off = next((i for i, p in enumerate(points) if not _on_map(terrain, p)), None)
            if off is not None:
                return self._off_fixed_map(terrain, points, off, start)
        area = search_area(terrain, box, self.margin, self.limits.cell_size, self.max_cells)
        if area is None:
            cells = _cells(box, self.limits.cell_size)
            return BodyPath("NO_PATH", [start], "OFF_MAP_LIMIT",
                            f"the search area round start and goal ({box[1] - box[0]:.1f} x "
                            f"{box[3] - box[2]:.1f} m) holds {cells} cells of {self.limits.cell_size:.2f} m, more "
                            f"than body_path/max_cells = {self.max_cells}")
        bounds, open_edge = area
        layer = traversability(terrain, bounds, self.limits)
        if fixed:
            _block_off_map(layer, terrain)
        where = []
        for i, p in enumerate(points):
            rc = self._free_cell(layer, p)
            if rc is None:
                code = "START_BLOCKED" if i == 0 else "GOAL_BLOCKED"
                what = "the start" if i == 0 else "the goal" if i == len(points) - 1 else f"waypoint {i - 1}"
                return BodyPath("NO_PATH", [start], code,
                                f"{what} ({p.x:.2f}, {p.y:.2f}) is on {self._blocked_words()}, with no free cell "
                                f"within {NUDGE:.2f} m")
            layer.clear_round(*rc, self.limits.clearance)
            where.append(rc)
        rows, cols, expansions = [where[0][0]], [where[0][1]], 0
        at = {0: points[0]}  # path vertex -> the exact point it stands for
        for i in range(1, len(points)):
            if i > 1 and time.monotonic() - t0 > max_time:
                return self._answer(layer, at, rows, cols, expansions, "TIMEOUT",
                                    f"the body path took longer than its {max_time:.2f} s (before stretch {i})")
            seg = search(layer, where[i - 1], where[i], layer.cost.size)
            rows.extend(seg.rows[1:].tolist())
            cols.extend(seg.cols[1:].tolist())
            expansions += seg.expansions
            if seg.status != 1:
                code, why = self._why_not(layer, where[i - 1], where[i], i == len(points) - 1, open_edge)
                return self._answer(layer, at, rows, cols, expansions, code, why)
            if len(seg.rows) == 1:  # this point shares the last one's cell: a vertex of its own
                rows.append(rows[-1])
                cols.append(cols[-1])
            at[len(rows) - 1] = points[i]
        return self._answer(layer, at, rows, cols, expansions, "", "", points[-1].yaw)

    def _free_cell(self, layer: Traversability, p: Pose) -> tuple[int, int] | None:
        """The cell of ``p``, or the nearest cell within NUDGE that is no riser or slope itself."""
        r, c = layer.grid.cell(p.x, p.y)
        if not layer.core[r, c]:
            return r, c
        k = int(math.ceil(NUDGE / layer.grid.res))
        h, w = layer.core.shape
        rr, cc = np.mgrid[max(0, r - k):min(h, r + k + 1), max(0, c - k):min(w, c + k + 1)]
        d = (rr - r) ** 2 + (cc - c) ** 2
        ok = ~layer.core[rr, cc] & (d <= k * k)
        if not ok.any():
            return None
        i = int(np.argmin(np.where(ok, d, np.iinfo(np.int64).max)))
        return int(rr.ravel()[i]), int(cc.ravel()[i])

    def _blocked_words(self) -> str:
        lim = self.limits
        return (f"ground the body cannot cross (risers over {self.robot}'s body_path max_step_height "
                f"{lim.max_step_height:.2f} m or slopes over max_slope {lim.max_slope:.2f} rad)")

    def _why_not(self, layer: Traversability, a: tuple[int, int], b: tuple[int, int], last: bool,
                 open_edge: bool) -> tuple[str, str]:
        """The reason word and sentence of a search whose open list emptied between cells ``a`` and ``b``
        (``open_edge``: ground beyond the layer's edge may join it)."""
        what = "the goal" if last else "the waypoint"
        if closed_in(layer, b):
            return "ENCLOSED", (f"{what} is enclosed: its ground is closed in on every side by "
                                f"{self._blocked_words()}, with {self.limits.clearance:.2f} m of clearance")
        if closed_in(layer, a):
            return "START_BLOCKED", f"the start is closed in on every side by {self._blocked_words()}"
        (x0, y0), (h, w), res = layer.grid.origin, layer.grid.shape, layer.grid.res
        where = f"x {x0:.1f} to {x0 + w * res:.1f} m, y {y0:.1f} to {y0 + h * res:.1f} m"
        if not open_edge:
            return "ENCLOSED", (f"{what} is cut off from the start within the fixed map ({where}; nothing beyond a "
                                f"fixed map is walked) by {self._blocked_words()}, with "
                                f"{self.limits.clearance:.2f} m of clearance")
        return "OFF_MAP_LIMIT", (f"no way for the body within the search area, {where} (body_path/margin "
                                 f"{self.margin:.1f} m round start and goal and past a rolling map's window); one "
                                 f"may lie farther out")

    def _off_fixed_map(self, terrain: Any, points: list[Pose], i: int, start: Pose) -> BodyPath:
        """NO_PATH for point ``i`` off a fixed map: nothing beyond a fixed map is ever mapped, so never walked."""
        (x0, x1), (y0, y1) = terrain.x_range, terrain.y_range
        p = points[i]
        code = "START_BLOCKED" if i == 0 else "GOAL_BLOCKED"
        what = "the start" if i == 0 else "the goal" if i == len(points) - 1 else f"waypoint {i - 1}"
        return BodyPath("NO_PATH", [start], code,
                        f"{what} ({p.x:.2f}, {p.y:.2f}) lies off the fixed map (x {x0:.1f} to {x1:.1f} m, y "
                        f"{y0:.1f} to {y1:.1f} m; terrain/map/mode fixed): nothing beyond it is walked")

    def _answer(self, layer: Traversability, at: dict[int, Pose], rows: list[int], cols: list[int],
                expansions: int, code: str, reason: str, goal_yaw: float | None = None) -> BodyPath:
        """The path through the cells (``rows``, ``cols``) as poses: the exact start, waypoints and goal where it
        reaches them (``at``: vertex -> point), the cells' mean heights elsewhere (the last known one over unknown ground), each
        heading along its next stretch, the last the goal's heading (when reached)."""
        grid = layer.grid
        x = grid.origin[0] + (np.asarray(cols, float) + 0.5) * grid.res
        y = grid.origin[1] + (np.asarray(rows, float) + 0.5) * grid.res
        z = layer.height[np.asarray(rows), np.asarray(cols)].astype(float)
        for i, p in at.items():
            x[i], y[i] = p.x, p.y
        z[0] = at[0].position[2]
        for i in range(1, len(z)):
            if not np.isfinite(z[i]):
                z[i] = z[i - 1]
        yaw = np.arctan2(np.diff(y), np.diff(x)) if len(x) > 1 else np.zeros(0)
        last = goal_yaw if goal_yaw is not None else (float(yaw[-1]) if len(yaw) else at[0].yaw)
        yaw = np.append(yaw, last)
        poses = [Pose.from_xyz_rpy(float(a), float(b), float(c), yaw=float(t)) for a, b, c, t in zip(x, y, z, yaw)]
        length = float(np.hypot(np.diff(x), np.diff(y)).sum())
        return BodyPath("FOUND" if code == "" else "NO_PATH", poses, code, reason, length,
                        _known_share(layer, x, y), expansions)


Bounds = tuple[float, float, float, float]


def search_area(terrain: Any, box: Bounds, margin: float, cell: float, max_cells: int) -> tuple[Bounds, bool] | None:
    """The bounds (x0, x1, y0, y1) a body path searches, and whether their edge is *open* (ground beyond it may
    join the ground inside: a way may lie farther out); None when even ``box`` holds more than ``max_cells``.

    The widest that fits of: a rolling map's window grown by ``margin`` (ground past it may be walked) joined
    with ``box``, then the window and ``box``, then ``box``; a fixed map's window (closed: nothing lies beyond
    it), then ``box`` cut to it (open: the rest of the map lies beyond)."""
    if terrain is None:
        tries = [(box, True)]
    else:
        (mx0, mx1), (my0, my1) = terrain.x_range, terrain.y_range
        window = (mx0, mx1, my0, my1)
        if bool(getattr(terrain, "rolling", False)):
            grown = (mx0 - margin, mx1 + margin, my0 - margin, my1 + margin)
            tries = [(_union(grown, box), True), (_union(window, box), True), (box, True)]
        else:
            cut = (max(box[0], mx0), min(box[1], mx1), max(box[2], my0), min(box[3], my1))
            tries = [(window, False), (cut, True)]
    return next(((b, edge) for b, edge in tries if _cells(b, cell) <= max_cells), None)


def _union(a: Bounds, b: Bounds) -> Bounds:
    return min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3])


def _cells(bounds: Bounds, cell: float) -> int:
    return math.ceil((bounds[1] - bounds[0]) / cell) * math.ceil((bounds[3] - bounds[2]) / cell)


def _on_map(terrain: Any, p: Pose) -> bool:
    (x0, x1), (y0, y1) = terrain.x_range, terrain.y_range
    return x0 <= p.x < x1 and y0 <= p.y < y1


def _block_off_map(layer: Traversability, terrain: Any) -> None:
    """Close the cells whose centre lies off a fixed map (a layer aligned outward may overhang it by a cell), for
    good: as cells that cannot be entered, which no start's clearance reopens nor a nudge lands on."""
    (x0, x1), (y0, y1) = terrain.x_range, terrain.y_range
    cx, cy = layer.grid.centres()
    off = (cx < x0) | (cx >= x1) | (cy < y0) | (cy >= y1)
    layer.core[off] = True
    layer.blocked[off] = True
    layer.cost[off] = np.inf


def _known_share(layer: Traversability, x: np.ndarray, y: np.ndarray) -> float:
    """The share of the polyline (``x``, ``y``) over mapped cells, sampled every half cell."""
    if len(x) < 2:
        r, c = layer.grid.cells(x, y)
        return float(layer.known[r, c].mean()) if len(x) else 0.0
    seg = np.hypot(np.diff(x), np.diff(y))
    t = np.arange(0.0, seg.sum() + 1e-9, 0.5 * layer.grid.res)
    along = np.concatenate([[0.0], np.cumsum(seg)])
    r, c = layer.grid.cells(np.interp(t, along, x), np.interp(t, along, y))
    return float(layer.known[r, c].mean())


PLUGINS = [GridBodyPath]
