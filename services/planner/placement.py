"""3D placement glue: lattice placements cached per (cell, yaw bin), terrain validity, start and goal feet.

A lattice state's z, roll, pitch and ground contact depend only on its cell and yaw bin, so each is
computed once per request (through the TerrainModel plugin, in batches) and then read by fancy indexing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.model import geometry as geo
from common.model.messages import Feet, Foot, Pose
from common.pluginlib.params import ParameterSet
from services.planner.plugin_types import Placement, PlanningContext, TerrainModelPlugin
from services.planner.state import LEG_NAMES, FootPose

_FIELDS = ("z", "roll", "pitch", "support", "unknown", "intrusion")


@dataclass
class ContactLimits:
    """When a placement can carry the robot."""

    min_support: float = 0.85
    max_intrusion: float = 0.01
    max_unknown: float = 0.25

    @classmethod
    def from_params(cls, p: ParameterSet) -> "ContactLimits":
        return cls(p.get_float("foot_contact_support/minimal_support", 0.85),
                   p.get_float("foot_contact_support/max_intrusion_z", 0.01),
                   p.get_float("foot_contact_support/max_unknown", 0.25))

    def ok(self, pl: Placement) -> np.ndarray:
        return (pl.valid & (pl.support >= self.min_support) & (pl.intrusion <= self.max_intrusion)
                & (pl.unknown <= self.max_unknown))


class PlacementCache:
    """Placements of lattice cells, computed on first use."""

    def __init__(self, ctx: PlanningContext, model: TerrainModelPlugin):
        self.ctx = ctx
        self.model = model
        n = ctx.lattice.cells_per_leg
        self.done = np.zeros(n, bool)
        self.values = np.zeros((n, len(_FIELDS)), np.float32)
        self.computed = 0

    def get(self, cell_key: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> Placement:
        todo = ~self.done[cell_key]
        if todo.any():
            ck = cell_key[todo]
            pl = self.model.place(self.ctx, x[todo], y[todo], yaw[todo])
            z = np.where(pl.valid, pl.z, np.nan)
            self.values[ck] = np.column_stack([z, pl.roll, pl.pitch, pl.support, pl.unknown, pl.intrusion])
            self.done[ck] = True
            self.computed += int(todo.sum())
        v = self.values[cell_key].astype(np.float64)
        return Placement(z=v[:, 0], roll=v[:, 1], pitch=v[:, 2], support=v[:, 3], unknown=v[:, 4],
                         intrusion=v[:, 5], valid=np.isfinite(v[:, 0]))


def foot_pose(foot: Foot, support: float = 1.0) -> FootPose:
    r, p, y = foot.pose.rpy
    return FootPose(LEG_NAMES.index(foot.leg), foot.pose.x, foot.pose.y, foot.pose.z, float(r), float(p), float(y),
                    support)


def to_foot(fp: FootPose) -> Foot:
    return Foot(LEG_NAMES[fp.leg], Pose(np.array([fp.x, fp.y, fp.z]), geo.quat_from_rpy(fp.roll, fp.pitch, fp.yaw)))


def place_feet(ctx: PlanningContext, model: TerrainModelPlugin, feet: Feet) -> tuple[list[FootPose], Placement]:
    """Both feet aligned to the terrain (x, y, yaw kept), with their placements."""
    fs = [feet.left, feet.right]
    x = np.array([f.pose.x for f in fs])
    y = np.array([f.pose.y for f in fs])
    yaw = np.array([f.pose.yaw for f in fs])
    pl = model.place(ctx, x, y, yaw)
    out = [FootPose(i, float(x[i]), float(y[i]), float(pl.z[i]) if pl.valid[i] else float("nan"),
                    float(pl.roll[i]), float(pl.pitch[i]), float(yaw[i]), float(pl.support[i])) for i in range(2)]
    return out, pl


def check_start(ctx: PlanningContext, model: TerrainModelPlugin, start: Feet, limits: ContactLimits) -> str | None:
    """Why the start feet cannot be stood on, or None. Unknown terrain under them is trusted (sensors rarely see
    under the robot); known terrain must be at the feet's height without cutting into the soles."""
    if ctx.mode == "2d" or ctx.terrain is None:
        return None
    z_tol = ctx.params.get_float("start_tolerance/z", 0.05)
    intr_tol = ctx.params.get_float("start_tolerance/intrusion", 0.03)
    _, pl = place_feet(ctx, model, start)
    for i, f in enumerate((start.left, start.right)):
        if not pl.valid[i]:
            continue
        dz = f.pose.z - float(pl.z[i])
        if dz > z_tol:
            return f"the {f.leg} start foot is {dz:.3f} m above the terrain (in the air)"
        if dz < -z_tol or pl.intrusion[i] > intr_tol:
            return f"the {f.leg} start foot is inside an obstacle (terrain {max(-dz, float(pl.intrusion[i])):.3f} m above the sole)"
    return None


def place_goal(ctx: PlanningContext, model: TerrainModelPlugin, goal: Feet, limits: ContactLimits,
               given_z: bool) -> tuple[list[FootPose] | None, str | None]:
    """Goal feet on the terrain, or why they cannot be stood on."""
    feet, pl = place_feet(ctx, model, goal)
    if ctx.mode == "2d" or ctx.terrain is None:
        return feet, None
    ok = limits.ok(pl)
    z_tol = ctx.params.get_float("start_tolerance/z", 0.05)
    for i, f in enumerate((goal.left, goal.right)):
        if not pl.valid[i]:
            return None, f"the {f.leg} goal foot is over unknown terrain or outside the map"
        if given_z and abs(f.pose.z - float(pl.z[i])) > 2 * z_tol:
            where = "in the air" if f.pose.z > pl.z[i] else "inside an obstacle"
            return None, f"the {f.leg} goal foot is {where} (terrain at z {float(pl.z[i]):.3f}, foot at {f.pose.z:.3f})"
        if not ok[i]:
            return None, (f"the {f.leg} goal foot cannot stand there: support {float(pl.support[i]):.2f}, "
                          f"intrusion {float(pl.intrusion[i]):.3f} m, unknown {float(pl.unknown[i]):.2f}")
    return feet, None
