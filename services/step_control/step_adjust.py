"""The smallest move of a queued step that makes it reachable again from where the step before it actually landed.

Plans put steps at the edge of the step polygon (the robot's shortest lateral step, its longest stride), so a
landing a centimetre or two toward the other foot leaves the next step just out of reach. Holding the queue for
a replan then takes the planner's time (0.3 s on a quiet machine, seconds on a loaded one). A move of that one
step by at most ``step_control/max_adjustment`` (and a turn by at most ``max_adjustment_yaw``, for a foot that
landed turned) that the actual stance can reach, and from which the step after it can still be reached, keeps
the robot walking: the moved step is sent only once the planner's own map check
accepts it, like any other. A landing farther off (a slip) still holds the queue for a replan.
"""
from __future__ import annotations

import numpy as np

from common.model import geometry as geo
from common.model.messages import Foot, Pose, Step
from common.walking.reachability import NUMERIC_SLACK, RASTER_RES, ReachabilityModel, Relative, relative

#: Yaw step of the candidate turns (rad).
YAW_SPACING = 0.01
#: Metres of move that one radian of turn counts as, when the least change is chosen.
YAW_WEIGHT = 0.1


def _offsets(limit: float, yaw_limit: float, spacing: float = RASTER_RES) -> np.ndarray:
    """(N, 3) moves (dx, dy, dyaw) within ``limit`` m and ``yaw_limit`` rad, least change first (no change left
    out)."""
    k = int(np.floor(limit / spacing + 1e-9))
    g = np.arange(-k, k + 1) * spacing
    ky = int(np.floor(yaw_limit / YAW_SPACING + 1e-9))
    yaws = np.arange(-ky, ky + 1) * YAW_SPACING
    xy = np.array(np.meshgrid(g, g, yaws)).reshape(3, -1).T
    d = np.hypot(xy[:, 0], xy[:, 1])
    keep = (d <= limit + 1e-12) & ((d > 0) | (xy[:, 2] != 0))
    xy, d = xy[keep], d[keep]
    return xy[np.argsort(d + YAW_WEIGHT * np.abs(xy[:, 2]), kind="stable")]


def _foot(foot: Foot, dx: float, dy: float, dyaw: float) -> Foot:
    p = foot.pose
    q = geo.quat_multiply(geo.quat_from_yaw(dyaw), p.orientation) if dyaw else p.orientation.copy()
    return Foot(foot.leg, Pose(p.position + np.array([dx, dy, 0.0]), q))


def moved(step: Step, dx: float, dy: float, dyaw: float = 0.0) -> Step:
    """A copy of ``step`` with its foot moved by (dx, dy) and turned by ``dyaw`` about its centre; its swing path
    bends onto the new touchdown (its lift-off stays where the foot stands)."""
    out = step.copy()
    out.foot = _foot(step.foot, dx, dy, dyaw)
    n = len(step.swing_path)
    if n:
        out.swing_path = [[float(q[0]) + dx * j / max(n - 1, 1), float(q[1]) + dy * j / max(n - 1, 1), float(q[2])]
                          for j, q in enumerate(step.swing_path)]
    return out


def _relative(base: Relative, yaw: float, sign: float, offsets: np.ndarray) -> Relative:
    """``base`` (one swing foot from its stance, the stance at world ``yaw``) with the swing foot moved and turned by
    each of ``offsets`` (world dx, dy, dyaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy, dw = offsets[:, 0], offsets[:, 1], offsets[:, 2]
    n = len(offsets)
    return Relative(dx=base.dx[0] + c * dx + s * dy, dy=base.dy[0] + sign * (-s * dx + c * dy),
                    dyaw=geo.wrap_angle(base.dyaw[0] + sign * dw), dz=np.full(n, base.dz[0]),
                    roll=np.full(n, base.roll[0]), pitch=np.full(n, base.pitch[0]))


def _after(step: Step, after: Step, offsets: np.ndarray) -> Relative:
    """``after`` from ``step`` moved and turned by each of ``offsets``."""
    sp, ap = step.foot.pose.position, after.foot.pose.position
    yaw = step.foot.pose.yaw + offsets[:, 2]
    ox, oy = ap[0] - (sp[0] + offsets[:, 0]), ap[1] - (sp[1] + offsets[:, 1])
    sign = 1.0 if after.foot.leg == "left" else -1.0
    c, s = np.cos(yaw), np.sin(yaw)
    base = relative([step.foot], [after.foot])
    n = len(offsets)
    return Relative(dx=c * ox + s * oy, dy=sign * (-s * ox + c * oy),
                    dyaw=sign * geo.wrap_angle(after.foot.pose.yaw - yaw), dz=np.full(n, base.dz[0]),
                    roll=np.full(n, base.roll[0]), pitch=np.full(n, base.pitch[0]))


def _passes(reach: ReachabilityModel, r: Relative) -> np.ndarray:
    return reach.reachable(r.dx, r.dy, r.dyaw, r.dz, r.roll, r.pitch, NUMERIC_SLACK)


def adjusted_step(step: Step, stance: Foot, after: Step | None, reach: ReachabilityModel, limit: float,
                  yaw_limit: float = 0.0) -> tuple[Step, float, float] | None:
    """(``step`` moved and turned as little as possible, the move's length, the turn) so that ``reach`` lets it
    follow ``stance`` and ``after`` (the next queued step, if any) follow it; None when no change within ``limit``
    m and ``yaw_limit`` rad does. The candidates are screened on their relative poses in one batch; the one taken
    is checked again as a step (``check_pairs``), the rule step control's gate applies."""
    if limit <= 0:
        return None
    offsets = _offsets(limit, max(yaw_limit, 0.0))
    if not len(offsets):
        return None
    sign = 1.0 if step.foot.leg == "left" else -1.0
    ok = _passes(reach, _relative(relative([stance], [step.foot]), stance.pose.yaw, sign, offsets))
    if after is not None:
        ok &= _passes(reach, _after(step, after, offsets))
    for i in np.flatnonzero(ok)[:8]:
        dx, dy, dw = (float(v) for v in offsets[int(i)])
        new = moved(step, dx, dy, dw)
        if reach.check_pairs([stance], [new.foot])[0] and (after is None or reach.check_pairs([new.foot],
                                                                                         [after.foot])[0]):
            return new, float(np.hypot(dx, dy)), dw
    return None
