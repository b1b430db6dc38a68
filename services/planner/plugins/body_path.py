"""The stock body path planner: A* over the map's traversability cells, from the start through the waypoints to
the goal, with IHMC's rule for giving up (NO_PATH as soon as the open list empties, with the path to the reached
cell nearest the goal) and a word for why."""
from __future__ import annotations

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

    The search area is the box round start, waypoints and goal widened by ``body_path/margin``, and the map window
    too when both together hold at most ``body_path/max_cells`` cells; the map may cover only part of it (the rest
    is unknown, crossed at ``1 + unknown_cost`` per metre). A box alone of more than ``body_path/max_cells`` cells
    is refused (OFF_MAP_LIMIT). When the open list empties, the reason says
    whose ground is closed in: the goal's (ENCLOSED), the start's (START_BLOCKED), or neither inside the area
    (OFF_MAP_LIMIT: a way round may lie farther out). ``body_path/min_distance`` is the goal distance beyond which
    navigation walks along a body path (read by the navigation library, not here).
    """

    lookup_name = "grid_body_path"

    def configure(self, params: ParameterSet) -> None:
        self.limits = BodyLimits.from_params(params)
        self.margin = float(self.setting(params, "margin", 2.0))
        self.max_cells = int(self.setting(params, "max_cells", 400_000))
        self.robot = params.name

    def find(self, terrain: Any, start: Pose, goal: Pose, waypoints: list[Pose], max_time: float) -> BodyPath:
        t0 = time.monotonic()
        points = [start, *waypoints, goal]
        xs, ys = [p.x for p in points], [p.y for p in points]
        bounds = (min(xs) - self.margin, max(xs) + self.margin, min(ys) - self.margin, max(ys) + self.margin)
        cell = self.limits.cell_size
        cells = _cells(bounds, cell)
        if terrain is not None:  # the whole map window too, when both fit: a way round may use any mapped ground
            (mx0, mx1), (my0, my1) = terrain.x_range, terrain.y_range
            wider = (min(bounds[0], mx0), max(bounds[1], mx1), min(bounds[2], my0), max(bounds[3], my1))
            if _cells(wider, cell) <= self.max_cells:
                bounds, cells = wider, _cells(wider, cell)
        if cells > self.max_cells:
            return BodyPath("NO_PATH", [start], "OFF_MAP_LIMIT",
                            f"the search area round start and goal ({bounds[1] - bounds[0]:.1f} x "
                            f"{bounds[3] - bounds[2]:.1f} m) holds {cells} cells of {cell:.2f} m, more than "
                            f"body_path/max_cells = {self.max_cells}")
        layer = traversability(terrain, bounds, self.limits)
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
            if time.monotonic() - t0 > max_time:
                return self._answer(layer, at, rows, cols, expansions, "TIMEOUT",
                                    f"the body path took longer than its {max_time:.2f} s (before stretch {i})")
            seg = search(layer, where[i - 1], where[i], layer.cost.size)
            rows.extend(seg.rows[1:].tolist())
            cols.extend(seg.cols[1:].tolist())
            expansions += seg.expansions
            if seg.status != 1:
                code, why = self._why_not(layer, where[i - 1], where[i], i == len(points) - 1)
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

    def _why_not(self, layer: Traversability, a: tuple[int, int], b: tuple[int, int], last: bool) -> tuple[str, str]:
        """The reason word and sentence of a search whose open list emptied between cells ``a`` and ``b``."""
        what = "the goal" if last else "the waypoint"
        if closed_in(layer, b):
            return "ENCLOSED", (f"{what} is enclosed: its ground is closed in on every side by "
                                f"{self._blocked_words()}, with {self.limits.clearance:.2f} m of clearance")
        if closed_in(layer, a):
            return "START_BLOCKED", f"the start is closed in on every side by {self._blocked_words()}"
        (x0, y0), (h, w), res = layer.grid.origin, layer.grid.shape, layer.grid.res
        return "OFF_MAP_LIMIT", (f"no way for the body within the search area, x {x0:.1f} to {x0 + w * res:.1f} m, "
                                 f"y {y0:.1f} to {y0 + h * res:.1f} m (the map window and body_path/margin "
                                 f"{self.margin:.1f} m round start and goal); one may lie farther out")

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


def _cells(bounds: tuple[float, float, float, float], cell: float) -> int:
    return math.ceil((bounds[1] - bounds[0]) / cell) * math.ceil((bounds[3] - bounds[2]) / cell)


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
