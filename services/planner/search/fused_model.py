"""What the compiled search kernel needs of a prepared environment: the stock plugins' settings as arrays.

``fused_model`` answers None (with the reason) for any plugin set it cannot express exactly: a plugin class it
does not know (a subclass counts as unknown: it may override anything), or two of a kind where the kernel has
one slot. The planner then runs the Python search, which every plugin
set can use; the two give the same plans (tests/planner/test_fused.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from services.planner.plugins import collision_kernel
from services.planner.plugins.collision import (
    FootCollisionCheck,
    OccupancyGridCollisionCheck,
    UpperBodyCollisionCheck,
    box_offsets,
    rectangle_samples,
)
from services.planner.plugins.informed_heuristic import InformedHeuristic
from services.planner.plugins.post_process import StepDynamicsPostProcess
from services.planner.plugins.reachability import ReachabilityPolygon, RotateTranslateRotate
from services.planner.plugins.state_generators import ReachabilityStateGenerator
from services.planner.plugins.step_costs import (
    BoundaryStepCost,
    ConstStepCost,
    EuclideanStepCost,
    GroundContactStepCost,
)
from services.planner.plugins.terrain_model import ElevationTerrainModel
from services.planner.search import fused_layout as fk

COST_KINDS = {ConstStepCost: fk.K_CONST, EuclideanStepCost: fk.K_EUCLID, GroundContactStepCost: fk.K_CONTACT,
              BoundaryStepCost: fk.K_BOUNDARY}

# Every plugin class the compiled search knows, and the kernel function that restates its rule (module.function,
# under services/planner). Each class's docstring names its function, so an edit of one rule finds the other copy;
# tests/planner/test_fused.py compares the two searches.
COMPILED_RULES: dict[type, str] = {
    ReachabilityStateGenerator: "search/fused_expand.candidate_cells",
    ReachabilityPolygon: "search/fused_expand._reach_and_cost",
    RotateTranslateRotate: "search/fused_expand._rtr",
    ConstStepCost: "search/fused_expand._reach_and_cost",
    EuclideanStepCost: "search/fused_expand._reach_and_cost",
    GroundContactStepCost: "search/fused_expand._reach_and_cost",
    BoundaryStepCost: "search/fused_expand._reach_and_cost",
    FootCollisionCheck: "search/fused_expand._grids_clear",
    OccupancyGridCollisionCheck: "search/fused_expand._grids_clear",
    UpperBodyCollisionCheck: "plugins/collision_kernel.box_clear",
    StepDynamicsPostProcess: "plugins/swing_kernel.swept_within",
    InformedHeuristic: "plugins/informed_heuristic_kernel.admissible",
    ElevationTerrainModel: "plugins/elevation_place_kernel.place_soles",
}


@dataclass
class FusedModel:
    """The kernel's read-only inputs (``fused_kernel.improve`` from ``fp`` on)."""

    fp: np.ndarray
    ip: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    prims: np.ndarray
    costs: np.ndarray
    raster: np.ndarray
    hpad: np.ndarray
    bmax: np.ndarray
    wmax: np.ndarray
    bu: np.ndarray
    bv: np.ndarray
    bu0: np.ndarray  # the bare upper-body box's samples, for the start stance's steps
    bv0: np.ndarray
    exs: np.ndarray  # (2, 5) what the box check leaves out: nothing (row 0), the body's box at the start (row 1)
    dyn: np.ndarray
    adm: tuple
    gdist: np.ndarray
    ghead: np.ndarray
    gk: np.ndarray
    grids: tuple
    place: tuple

    def args(self, placed: np.ndarray, dirty: np.ndarray, values: np.ndarray) -> tuple:
        return (self.fp, self.ip, self.start, self.goal, self.prims, placed, dirty, values, self.costs, self.raster,
                self.hpad, self.bmax, self.wmax, self.bu, self.bv, self.bu0, self.bv0, self.exs, self.dyn, self.grids, self.adm, self.gdist,
                self.ghead, self.gk, *self.place)


def _pose_row(f: Any) -> list[float]:
    return [float(f.leg), f.x, f.y, f.z, f.roll, f.pitch, f.yaw, f.support]


def _one(plugins: list, cls: type, what: str) -> tuple[Any | None, str | None]:
    mine = [p for p in plugins if type(p) is cls]
    if len(mine) > 1:
        return None, f"two {what} plugins"
    return (mine[0] if mine else None), None


def why_not(env: Any) -> str | None:
    """Why the kernel cannot run this environment's plugin set, or None when it can."""
    p = env.p
    for plug in [*p.generators, *p.reachability, *p.collisions, *p.post, *p.costs, *p.heuristics]:
        if type(plug) not in COMPILED_RULES:
            return f"plugin {plug.name!r} ({type(plug).__name__}) has no compiled form"
    if len(p.generators) != 1:
        return "not exactly one state generator"
    if len(p.heuristics) != 1 or getattr(p.heuristics[0], "_kernel_args", None) is None:
        return "not exactly one prepared informed heuristic"
    for group, cls, what in ((p.reachability, ReachabilityPolygon, "polygon"),
                             (p.reachability, RotateTranslateRotate, "rotate-translate-rotate"),
                             (p.collisions, UpperBodyCollisionCheck, "upper body"),
                             (p.collisions, FootCollisionCheck, "sole grid"),
                             (p.collisions, OccupancyGridCollisionCheck, "centre cell grid"),
                             (p.post, StepDynamicsPostProcess, "step dynamics")):
        why = _one(group, cls, what)[1]
        if why:
            return why
    kinds = [COST_KINDS[type(c)] for c in p.costs]
    if len(set(kinds)) != len(kinds):
        return "two step cost plugins of one kind"
    return None


def fused_model(env: Any, max_depth: int) -> FusedModel | None:
    """The kernel inputs of a prepared ``FootstepEnvironment`` (None when ``why_not`` has a reason)."""
    if why_not(env) is not None:
        return None
    p, ctx, lat = env.p, env.ctx, env.lat
    fp = np.zeros(fk.FP_SIZE)
    ip = np.zeros(fk.IP_SIZE, np.int64)
    fp[fk.P_CELL], fp[fk.P_BIN], fp[fk.P_FLOOR_Z] = lat.cell, lat.bin_size, ctx.floor_z
    ip[[fk.I_BINS, fk.I_IX0, fk.I_IY0, fk.I_W, fk.I_H]] = lat.bins, lat.ix0, lat.iy0, lat.width, lat.height
    ip[[fk.I_STORE_DX, fk.I_STORE_DY, fk.I_STORE_W]] = env.cache._dx, env.cache._dy, env.cache._w
    lim = env.limits
    fp[[fk.P_MIN_SUP, fk.P_MAX_INTR, fk.P_MAX_UNK, fk.P_MAX_RISK]] = (lim.min_support, lim.max_intrusion,
                                                                       lim.max_unknown, env.max_risk)
    raster = np.zeros((1, 1), np.bool_)
    poly, _ = _one(p.reachability, ReachabilityPolygon, "")
    if poly is not None:
        ip[fk.I_HAS_POLY] = 1
        fp[[fk.P_YAW_LO, fk.P_YAW_HI, fk.P_YAW_TOL, fk.P_MAX_DZ, fk.P_MAX_ROLL, fk.P_MAX_PITCH]] = (
            poly.yaw_lo, poly.yaw_hi, poly.yaw_tol, poly.max_dz, poly.max_roll, poly.max_pitch)
        fp[[fk.P_RAST_X, fk.P_RAST_Y, fk.P_RAST_RES]] = poly.raster.origin[0], poly.raster.origin[1], poly.raster.res
        raster = np.ascontiguousarray(poly.raster.grid, np.bool_)
    rtr, _ = _one(p.reachability, RotateTranslateRotate, "")
    if rtr is not None:
        ip[fk.I_HAS_RTR] = 1
        fp[[fk.P_RTR_SEP, fk.P_RTR_TOL, fk.P_RTR_SHIFT, fk.P_RTR_EPS]] = (rtr.sep, rtr.tol, rtr.max_rot_shift,
                                                                         rtr.yaw_eps)
    hpad, bmax, wmax, bu, bv = np.zeros((3, 3)), np.zeros((2, 2)), np.zeros((2, 2)), np.zeros(1), np.zeros(1)
    bu0, bv0 = bu, bv
    exs = np.stack([collision_kernel.NO_EXCLUSION, collision_kernel.NO_EXCLUSION])
    body, _ = _one(p.collisions, UpperBodyCollisionCheck, "")
    grids = _grid_inputs(env, fp, ip, body)
    if body is not None and ctx.occupancy.get("body") is None and not body._flat:
        t = ctx.terrain
        ip[fk.I_BODY] = 1
        fp[[fk.P_BODY_X, fk.P_BODY_Y, fk.P_BODY_MIN]] = body.shift[0], body.shift[1], body.min_height
        fp[[fk.P_BODY_INV, fk.P_BODY_OX, fk.P_BODY_OY]] = 1.0 / t.resolution, body._origin[0], body._origin[1]
        hpad, bmax, wmax, bu, bv = body._hpad, body._bmax, body._wmax, body._u, body._v
        bu0, bv0 = body._bu, body._bv
        exs = np.stack([collision_kernel.NO_EXCLUSION, body._ex])
        ip[fk.I_BODY_REACH] = body._reach
    dyn = np.zeros((2, 1, 1), np.float32)
    post, _ = _one(p.post, StepDynamicsPostProcess, "")
    if post is not None:
        ip[fk.I_HAS_DYN] = 1
        fp[[fk.P_SWING, fk.P_MARGIN, fk.P_MAX_SWING]] = post.swing, post.margin, post.max_swing
        g = post._grid
        if g is not None:
            ip[fk.I_DYN_GRID] = 1
            fp[[fk.P_DYN_OX, fk.P_DYN_OY, fk.P_DYN_RES, fk.P_DYN_STEP, fk.P_DYN_HALF, fk.P_DYN_LEN, fk.P_DYN_WID]] = (
                g.origin[0], g.origin[1], g.res, g.ds, g.half, g.foot[0], g.foot[1])
            dyn = np.ascontiguousarray(np.stack([g.near, g.bound]), np.float32)
    for c in p.costs:
        if isinstance(c, ConstStepCost):
            fp[fk.P_STEP_COST] = c.step_cost
        elif isinstance(c, EuclideanStepCost):
            fp[[fk.P_EUC_W, fk.P_EUC_ROT]] = c.weight, c.rotation
        elif isinstance(c, GroundContactStepCost):
            fp[[fk.P_CONTACT_MIN, fk.P_UNKNOWN_RISK]] = c.min_support, c.unknown_risk
        else:
            fp[[fk.P_B_DZ, fk.P_B_LONG, fk.P_B_YAW_SEP, fk.P_B_MIN_SEP, fk.P_B_ROLL, fk.P_B_PITCH, fk.P_B_YAW_REL,
                fk.P_B_HEIGHT]] = (c.max_diff_z, c.long_step, c.min_yaw_sep, c.yaw_min_sep, c.roll, c.pitch,
                                   c.yaw_rel, c.height)
    costs = np.array([COST_KINDS[type(c)] for c in p.costs], np.int64)
    fp[[fk.P_TOL_XY, fk.P_TOL_YAW, fk.P_REACH]] = env.tol_xy, env.tol_yaw, env.reach
    ip[fk.I_MAX_STEPS], ip[fk.I_MAX_DEPTH] = env.max_steps, max_depth
    ip[fk.I_START_KEY] = env.start_key
    ip[fk.I_COARSE] = env.defer_factor()
    heur = p.heuristics[0]
    gdist, ghead, gk = np.zeros((2, 1, 1)), np.zeros((2, 1, 1)), np.zeros(10)
    if env.shapes:
        g = heur.guide
        ip[fk.I_USE_GUIDE] = 1
        ip[fk.I_USE_HEADING] = int(bool(g.heading_cost))
        fp[[fk.P_GUIDE_OX, fk.P_GUIDE_OY, fk.P_GUIDE_RES]] = g.origin[0], g.origin[1], g.res
        gdist = np.ascontiguousarray(np.stack(g.dist), np.float64)
        if g.heading_cost:
            ghead = np.ascontiguousarray(np.stack(g.heading), np.float64)
        gk = np.array([g.scale, g.dist_w, g.step_cost, g.max_step, g.max_turn, g.angle_cost, g.tol_xy, g.heading_cost,
                       g.heading_near, g.unreachable_cost], np.float64)
    place = _placement_inputs(env, ip)
    start = np.array([_pose_row(env.start_stance), _pose_row(env.start_swing)], np.float64)
    goal = np.array([_pose_row(f) for f in ctx.goal_poses], np.float64)
    prims = np.ascontiguousarray(p.generators[0]._prims, np.float64)
    return FusedModel(fp, ip, start, goal, prims, costs, raster, np.ascontiguousarray(hpad, np.float64),
                      np.ascontiguousarray(bmax, np.float64), np.ascontiguousarray(wmax, np.float64),
                      np.ascontiguousarray(bu, np.float64),
                      np.ascontiguousarray(bv, np.float64), np.ascontiguousarray(bu0, np.float64),
                      np.ascontiguousarray(bv0, np.float64), np.ascontiguousarray(exs, np.float64), dyn, tuple(heur._kernel_args), gdist, ghead, gk, grids,
                      place)


def _grid_inputs(env: Any, fp: np.ndarray, ip: np.ndarray, body: Any) -> tuple:
    """(foot grid, body grid, sole sample offsets u, v, body sample offsets u, v) of the occupancy-grid checks,
    placeholders where a check or its grid is absent."""
    p, occ = env.p, env.ctx.occupancy
    empty, none = np.zeros((1, 1), np.bool_), np.zeros(1)
    out = [empty, empty, none, none, none, none]
    foot = occ.get("foot")
    sole, _ = _one(p.collisions, FootCollisionCheck, "")
    centre, _ = _one(p.collisions, OccupancyGridCollisionCheck, "")
    if foot is not None and (sole is not None or centre is not None):
        out[0] = np.ascontiguousarray(foot.occupied, np.bool_)
        fp[[fk.P_FOOT_OX, fk.P_FOOT_OY, fk.P_FOOT_RES]] = foot.origin[0], foot.origin[1], foot.resolution
        ip[fk.I_CENTRE_GRID] = int(centre is not None)
        if sole is not None:
            ip[fk.I_FOOT_GRID], ip[fk.I_FOOT_OUTSIDE] = 1, int(sole.outside)
            u, v = rectangle_samples(np.zeros(1), np.zeros(1), np.zeros(1), sole.size, foot.resolution)
            out[2], out[3] = np.ascontiguousarray(u[0]), np.ascontiguousarray(v[0])
    grid = occ.get("body")
    if grid is not None and body is not None:
        out[1] = np.ascontiguousarray(grid.occupied, np.bool_)
        ip[fk.I_BODY_GRID] = 1
        fp[[fk.P_BODYG_OX, fk.P_BODYG_OY, fk.P_BODYG_RES]] = grid.origin[0], grid.origin[1], grid.resolution
        fp[[fk.P_BODY_X, fk.P_BODY_Y]] = body.shift[0], body.shift[1]
        out[4], out[5] = box_offsets(body.size, body.spacing, body.margin)
    return tuple(out)


def _placement_inputs(env: Any, ip: np.ndarray) -> tuple:
    """The elevation model's ``place_soles`` inputs, so the kernel places cells itself (``ip[I_PLACE]``); for
    any other terrain model placeholders of the same types (the kernel then asks the driver)."""
    model, ctx = env.p.terrain, env.ctx
    elevation = type(model) is ElevationTerrainModel
    flat = elevation and (ctx.terrain is None or ctx.mode == "2d")
    got = model.kernel_inputs(ctx) if elevation and not flat else None
    if got is None:
        if flat:  # ``flat_placement``
            ip[fk.I_FLAT], ip[fk.I_STAMP] = 1, int(env.cache.stamp)
        buf = (np.zeros(1, np.float32), np.zeros((1, 3), np.float32), 0.0, 0.0, 0.0, 0, 0, 0)
        return buf, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(6), np.zeros((0, 2)), np.zeros((0, 2))
    buf, uv, uv_refine, refine, k, holes, rim = got
    ip[fk.I_PLACE], ip[fk.I_REFINE], ip[fk.I_STAMP] = 1, int(refine), int(env.cache.stamp)
    hf, nf, inv, offx, offy, w, h, stride = buf
    buf = (hf, nf, float(inv), float(offx), float(offy), int(w), int(h), int(stride))
    return (buf, np.ascontiguousarray(uv, np.float64), np.ascontiguousarray(uv_refine, np.float64),
            np.ascontiguousarray(k, np.float64), np.ascontiguousarray(holes, np.float64),
            np.ascontiguousarray(rim, np.float64))
