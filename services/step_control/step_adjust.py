"""The smallest move of a queued step that makes it reachable again from where the step before it actually landed.

Plans put steps at the edge of the step polygon (the robot's shortest lateral step, its longest stride), so a
landing a centimetre or two toward the other foot leaves the next step just out of reach. Holding the queue for
a replan then takes the planner's time (0.3 s on a quiet machine, seconds on a loaded one). A move of that one
step by at most ``step_control/max_adjustment`` that the actual stance can reach, and from which the step after
it can still be reached, keeps the robot walking: the moved step is sent only once the planner's own map check
accepts it, like any other. A landing farther off (a slip) still holds the queue for a replan.
"""
from __future__ import annotations

import numpy as np

from common.model.messages import Foot, Pose, Step
from common.walking.reachability import RASTER_RES, ReachabilityModel


def _offsets(limit: float, spacing: float = RASTER_RES) -> np.ndarray:
    """(N, 2) horizontal moves within ``limit``, nearest first (the zero move left out)."""
    k = int(np.floor(limit / spacing))
    g = np.arange(-k, k + 1) * spacing
    xy = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    d = np.hypot(xy[:, 0], xy[:, 1])
    keep = (d > 0) & (d <= limit + 1e-12)
    xy, d = xy[keep], d[keep]
    return xy[np.argsort(d, kind="stable")]


def moved(step: Step, dx: float, dy: float) -> Step:
    """A copy of ``step`` with its foot moved by (dx, dy); its swing path bends onto the new touchdown (its
    lift-off stays where the foot stands)."""
    out = step.copy()
    p = step.foot.pose
    out.foot = Foot(step.foot.leg, Pose(p.position + np.array([dx, dy, 0.0]), p.orientation.copy()))
    n = len(step.swing_path)
    if n:
        out.swing_path = [[float(q[0]) + dx * j / max(n - 1, 1), float(q[1]) + dy * j / max(n - 1, 1), float(q[2])]
                          for j, q in enumerate(step.swing_path)]
    return out


def adjusted_step(step: Step, stance: Foot, after: Step | None, reach: ReachabilityModel,
                  limit: float) -> tuple[Step, float] | None:
    """(``step`` moved as little as possible, the move's length) so that ``reach`` lets it follow ``stance`` and
    ``after`` (the next queued step, if any) follow it; None when no move within ``limit`` m does."""
    if limit <= 0:
        return None
    offsets = _offsets(limit)
    if not len(offsets):
        return None
    candidates = [moved(step, float(dx), float(dy)) for dx, dy in offsets]
    ok = reach.check_pairs([stance] * len(candidates), [c.foot for c in candidates])
    if after is not None and ok.any():
        idx = np.flatnonzero(ok)
        ok[idx] = reach.check_pairs([candidates[i].foot for i in idx], [after.foot] * len(idx))
    hit = np.flatnonzero(ok)
    if not len(hit):
        return None
    i = int(hit[0])
    return candidates[i], float(np.hypot(*offsets[i]))
