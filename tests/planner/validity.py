"""An independent checker of planned steps (written from the contract, not from the planner's code)."""
from __future__ import annotations

import math

import numpy as np

from common.model.messages import StepPlan
from common.terrain.terrain_map import points_in_polygon

POLY = np.array([[0.00, 0.20], [-0.20, 0.25], [-0.17, 0.30], [-0.13, 0.35], [0.13, 0.35], [0.20, 0.30],
                 [0.38, 0.20]])


def _dist_to_poly(x: float, y: float) -> float:
    best = float("inf")
    for a, b in zip(POLY, np.roll(POLY, -1, axis=0)):
        ab = b - a
        t = min(max(((x - a[0]) * ab[0] + (y - a[1]) * ab[1]) / float(ab @ ab), 0.0), 1.0)
        best = min(best, math.hypot(x - a[0] - t * ab[0], y - a[1] - t * ab[1]))
    return best


def feet_sequence(plan: StepPlan):
    first = plan.steps[0].foot.leg
    other = "right" if first == "left" else "left"
    return [plan.start[first], plan.start[other]] + [s.foot for s in plan.steps]


def check_plan(plan: StepPlan, terrain, goal_tol=(0.05, 0.1), max_dz=0.20, min_support=0.85,
               max_intrusion=0.01, yaw_range=(-0.30, 0.40), bins=32, max_settle=0.02) -> list[str]:
    """Every violation of the atlas contract in the plan (empty: valid)."""
    errors = []
    seq = feet_sequence(plan)
    half_bin = math.pi / bins
    for i, step in enumerate(plan.steps):
        before, stance, after = seq[i], seq[i + 1], seq[i + 2]
        if after.leg == stance.leg:
            errors.append(f"step {i} moves the same leg twice")
        sp, ap = stance.pose, after.pose
        c, s = math.cos(sp.yaw), math.sin(sp.yaw)
        dx = c * (ap.x - sp.x) + s * (ap.y - sp.y)
        dy = -s * (ap.x - sp.x) + c * (ap.y - sp.y)
        dyaw = math.remainder(ap.yaw - sp.yaw, 2 * math.pi)
        if after.leg == "right":
            dy, dyaw = -dy, -dyaw
        inside = bool(points_in_polygon(np.array([dx]), np.array([dy]), POLY)[0]) or _dist_to_poly(dx, dy) <= 0.016
        if not inside:
            errors.append(f"step {i} ({dx:.3f}, {dy:.3f}) is outside the step polygon")
        if not (yaw_range[0] - half_bin <= dyaw <= yaw_range[1] + half_bin):
            errors.append(f"step {i} turns {dyaw:.3f} rad")
        if abs(ap.z - sp.z) > max_dz + 1e-9:
            errors.append(f"step {i} changes height by {ap.z - sp.z:.3f}")
        if step.support < min_support:
            errors.append(f"step {i} support {step.support:.2f}")
        if terrain is not None:
            fp = terrain.align_feet(np.array([ap.x]), np.array([ap.y]), np.array([ap.yaw]))
            if not fp.valid_center[0]:
                errors.append(f"step {i} stands on unknown terrain")
            else:
                settle = ap.z - fp.z[0]
                if not (-1e-6 <= settle <= max_settle + 1e-6):
                    errors.append(f"step {i} z {ap.z:.3f} is not on the terrain ({fp.z[0]:.3f})")
                if fp.max_intrusion[0] - settle > max_intrusion + 1e-6:
                    errors.append(f"step {i} terrain intrudes {fp.max_intrusion[0] - settle:.3f} m into the sole")
            top = terrain.max_height_along_segment(before.pose.position[None], ap.position[None], 0.14)[0]
            if np.isfinite(top) and top > max(before.pose.z, ap.z) + step.swing_height + 1e-6:
                errors.append(f"step {i} swing {step.swing_height:.3f} does not clear {top:.3f}")
        if not step.valid:
            errors.append(f"step {i} is marked invalid")
    last, prev = plan.steps[-1].foot, plan.steps[-2].foot
    for f in (last, prev):
        g = plan.goal[f.leg].pose
        if math.hypot(f.pose.x - g.x, f.pose.y - g.y) > goal_tol[0] + 1e-9 or \
                abs(math.remainder(f.pose.yaw - g.yaw, 2 * math.pi)) > goal_tol[1] + 1e-9:
            errors.append(f"the final {f.leg} foot is not at its goal")
    return errors
