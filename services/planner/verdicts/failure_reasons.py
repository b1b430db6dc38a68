"""Why a plan failed, in the robot's own limits: the first riser, slope or unscanned stretch on the direct route.

A search that finds no plan only knows that no sequence of valid steps exists. This module probes the terrain
along the straight route from the start feet to the goal feet, in lanes across the corridor the two feet
walk in, and names the first thing on it that breaks one of the parameter set's limits, with both numbers
("a riser of 0.15 m at (0.93, 0.05) exceeds small_humanoid's max_step_height 0.05 m").
"""
from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import PlanningContext
from services.planner.core.state import StepBatch

RISER_RUN = 0.06  # m along a lane within which a height change counts as one riser (a vertical face)
RISER_SIDE = 0.10  # m before and after a riser over which the heights of its foot and its top are taken
SLOPE_MARGIN = 0.005  # rad a slope must exceed a limit by (the map's normals are noisy by about this much)


def _midpoint(feet) -> np.ndarray:
    return 0.5 * (np.asarray(feet.left.pose.position[:2], float) + np.asarray(feet.right.pose.position[:2], float))


def _lanes(ctx: PlanningContext, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                      np.ndarray]:
    """Sample distances t along a->b, lane offsets, and (lanes, samples) world x, y of the walking corridor."""
    res = float(ctx.terrain.resolution)
    d = b - a
    length = float(np.hypot(*d))
    u = d / length
    n = np.array([-u[1], u[0]])
    half = 0.5 * ctx.robot.separation + 0.5 * ctx.robot.foot_size[1]
    t = np.arange(0.0, length + 1e-9, 0.5 * res)
    s = np.linspace(-half, half, max(3, int(2 * half / res) + 1))
    x = a[0] + u[0] * t[None, :] + n[0] * s[:, None]
    y = a[1] + u[1] * t[None, :] + n[1] * s[:, None]
    return t, s, x, y


def _first_riser(t: np.ndarray, h: np.ndarray, max_dz: float) -> tuple[float, int, float] | None:
    """(t, lane, dz) of the first height change above max_dz within RISER_RUN along any lane."""
    best = None
    for lane, row in enumerate(h):
        k = np.flatnonzero(np.isfinite(row))
        if len(k) < 2:
            continue
        tk, hk = t[k], row[k]
        for gap in range(1, 6):
            if len(k) <= gap:
                break
            dz = hk[gap:] - hk[:-gap]
            near = (tk[gap:] - tk[:-gap]) <= RISER_RUN
            hit = np.flatnonzero(near & (np.abs(dz) > max_dz))
            if len(hit) and (best is None or tk[hit[0] + gap] < best[0]):
                best = (float(tk[hit[0] + gap]), lane, float(dz[hit[0]]))  # the first sample past the face
    if best is None:
        return None
    tb, lane, dz = best
    row = h[lane]
    before = row[(t > tb - RISER_RUN - RISER_SIDE) & (t < tb - RISER_RUN)]
    after = row[(t >= tb) & (t <= tb + RISER_SIDE)]
    before, after = before[np.isfinite(before)], after[np.isfinite(after)]
    if len(before) and len(after):  # the whole face, not the part of it one sample pair spans
        full = (np.percentile(after, 90) if dz > 0 else np.percentile(after, 10)) - np.median(before)
        dz = float(full) if abs(full) > abs(dz) else dz
    return tb, lane, dz


def _first_slope(t: np.ndarray, tilt: np.ndarray, limit: float, window: int) -> tuple[float, float] | None:
    """(t, angle) where the median tilt over ``window`` samples of the middle lanes first exceeds ``limit``."""
    if tilt.shape[1] < window:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-unknown columns and windows give NaN, as they should
        mid = np.nanmedian(tilt, axis=0)
        runs = np.lib.stride_tricks.sliding_window_view(mid, window)
        med = np.where(np.isfinite(runs).sum(axis=1) >= window // 2, np.nanmedian(runs, axis=1), np.nan)
    hit = np.flatnonzero(np.abs(np.nan_to_num(med)) > limit + SLOPE_MARGIN)
    return (float(t[hit[0]]), float(med[hit[0]])) if len(hit) else None


def _first_unknown(t: np.ndarray, known: np.ndarray, max_unknown: float, longest: float) -> tuple[float, float] | None:
    """(start t, length) of the first stretch where too little of the corridor is known, longer than a step."""
    bad = known.mean(axis=0) < 1.0 - max_unknown
    start = None
    for i, b in enumerate(np.append(bad, False)):
        if b and start is None:
            start = i
        elif not b and start is not None:
            length = float(t[min(i, len(t) - 1)] - t[start])
            if length > longest:
                return float(t[start]), length
            start = None
    return None


def route_obstacle(ctx: PlanningContext, params: ParameterSet) -> str | None:
    """The limits the direct route to the goal breaks (the first of each kind, in route order), each with the
    value and the limit; or None."""
    if ctx.terrain is None or ctx.mode == "2d":
        return None
    a, b = _midpoint(ctx.start), _midpoint(ctx.goal)
    if float(np.hypot(*(b - a))) < 1e-6:
        return None
    t, _, x, y = _lanes(ctx, a, b)
    xy = np.column_stack([x.ravel(), y.ravel()])
    h = ctx.terrain.heights_at(xy).reshape(x.shape)
    known = np.isfinite(h)
    name = params.name
    found: list[tuple[float, str]] = []

    def at(tt: float) -> str:
        p = a + (b - a) * (tt / max(float(t[-1]), 1e-9))
        return f"({p[0]:.2f}, {p[1]:.2f})"

    xs = params.get_floats("step_range/x")
    longest = max(xs)
    gap = _first_unknown(t, known, params.get_float("foot_contact_support/max_unknown", 0.25), longest)
    if gap:
        found.append((gap[0], f"{gap[1]:.2f} m of the ground from {at(gap[0])} has not been scanned (unknown "
                               f"terrain), more than {name}'s longest step, {longest:.2f} m"))
    max_dz = params.get_float("max_step_height", 0.20)
    riser = _first_riser(t, h, max_dz)
    if riser:
        word = "riser" if riser[2] > 0 else "drop"
        found.append((riser[0], f"a {word} of {abs(riser[2]):.2f} m at {at(riser[0])} exceeds {name}'s "
                                f"max_step_height {max_dz:.2f} m"))
    tol = params.get_float("foot_contact_support/max_ground_clearance", 0.02) + params.get_float(
        "foot_contact_support/max_intrusion_z", 0.01)
    edge = _first_riser(t, h, tol)
    if edge and (riser is None or edge[0] < riser[0] - RISER_RUN):
        sole = ctx.robot.foot_size[0]
        need = params.get_float("foot_contact_support/minimal_support", 0.85) * sole
        if need > longest:
            word = "climbing the" if edge[2] > 0 else "stepping down the"
            found.append((edge[0], f"{word} {abs(edge[2]):.2f} m {'riser' if edge[2] > 0 else 'drop'} at "
                                   f"{at(edge[0])} needs a step of at least {need:.2f} m straight across it (the "
                                   f"{sole:.2f} m sole past the edge), more than {name}'s longest step, {longest:.2f} m"))
    normals = ctx.terrain.normals_at(xy).reshape(x.shape + (3,))
    u = (b - a) / float(np.hypot(*(b - a)))
    along = normals[..., 0] * u[0] + normals[..., 1] * u[1]
    across = -normals[..., 0] * u[1] + normals[..., 1] * u[0]
    window = max(3, int(ctx.robot.foot_size[0] / (t[1] - t[0] if len(t) > 1 else 1.0)))
    end = riser[0] if riser else math.inf  # the faces of a riser are no slope
    for comp, key in ((along, "max_pitch"), (across, "max_roll")):
        limit = params.get_float(key, 0.35)
        with np.errstate(invalid="ignore"):
            tilt = np.arctan2(comp, normals[..., 2])
        slope = _first_slope(t, tilt, limit, window)
        if slope and slope[0] < end:
            found.append((slope[0], f"a slope of {math.degrees(abs(slope[1])):.1f}° at {at(slope[0])} exceeds "
                                    f"{name}'s {key} {limit:.2f} rad ({math.degrees(limit):.1f}°)"))
    if not found:
        return None
    return "; then ".join(why for _, why in sorted(found))


def first_step_rejections(env: Any, params: ParameterSet) -> str | None:
    """Why no first step from the start is valid, counted per limit over every step the robot could take."""
    st, sw = env.start_stance, env.start_swing
    leg = 1 - st.leg
    xyz = [g.generate(env.ctx, st, sw, leg) for g in env.p.generators]
    x, y, yaw = (np.concatenate([v[i] for v in xyz]) for i in range(3))
    ix, iy, ib, inside = env.lat.snap(x, y, yaw)
    x, y, yaw = env.lat.positions(ix[inside], iy[inside], ib[inside])
    n = len(x)
    if not n:
        return None
    pl = env.p.terrain.place(env.ctx, x, y, yaw)
    lim = env.limits
    counts: list[tuple[int, str]] = []
    unknown = ~pl.valid | (pl.unknown > lim.max_unknown)
    counts.append((int(unknown.sum()), f"have more than {lim.max_unknown:.0%} of the sole over unscanned ground "
                                       "(foot_contact_support/max_unknown)"))
    rest = ~unknown
    low = rest & (pl.support < lim.min_support)
    counts.append((int(low.sum()), f"have less than {lim.min_support:.0%} of the sole in contact "
                                   "(foot_contact_support/minimal_support)"))
    rest &= ~low
    cut = rest & (pl.intrusion > lim.max_intrusion)
    counts.append((int(cut.sum()), f"have terrain more than {lim.max_intrusion:.3f} m into the sole "
                                   "(foot_contact_support/max_intrusion_z)"))
    rest &= ~cut
    if rest.any():
        batch = StepBatch.build(leg, st, sw, x[rest], y[rest], yaw[rest], pl.z[rest], pl.roll[rest], pl.pitch[rest],
                                support=pl.support[rest], unknown=pl.unknown[rest], intrusion=pl.intrusion[rest])
        for plug in list(env.p.reachability) + list(env.p.collisions):
            if not len(batch):
                break
            ok = plug.reachable(env.ctx, batch) if hasattr(plug, "reachable") else plug.free(env.ctx, batch)
            counts.append((int((~ok).sum()), f"are refused by {plug.name}"))
            batch = batch.subset(ok)
        for plug in env.p.post:  # the swing limit: no swing within step/max_swing_height clears the terrain
            if not len(batch):
                break
            ok = plug.process_batch(env.ctx, batch)
            if ok is not None:
                counts.append((int((~ok).sum()), f"are refused by {plug.name} (no swing within "
                                                 "step/max_swing_height clears the terrain)"))
                batch = batch.subset(ok)
        if len(batch):
            counts.append((len(batch) - len(env.evaluate(batch)), "cost too much risk (search/max_risk)"))
    parts = [f"{c} {why}" for c, why in counts if c]
    return f"none of the {n} first steps from the start is valid: " + ", ".join(parts) if parts else None


def explain(ctx: PlanningContext, params: ParameterSet, message: str, exhausted: bool, start_env: Any = None) -> str:
    """``message`` with the limit that blocks the direct route, if one does.

    ``exhausted``: the search proved no plan exists in its region, so there is also no way around.
    ``start_env``: the search environment when the start itself had no valid successor."""
    first = first_step_rejections(start_env, params) if start_env is not None else None
    if first:
        message = f"{message}: {first}"
    why = route_obstacle(ctx, params)
    if why is None:
        return message
    if exhausted:
        margin = params.get_float("search/region_margin", 1.5)
        return (f"{message}{'; ' if first else ': '}on the direct route {why}, and no way around it lies within the "
                f"search region (search/region_margin {margin:.2f} m)")
    return f"{message}; on the direct route {why}"
