"""Build an ElevationMap from simulated scans of a world without Zenoh (for planner tests and benchmarks)."""
from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from common.pluginlib.params import ParameterSet
from common.sim.lidar import SensorPose, SpinningLidar, head_cameras, scan, sensor_pose_for_feet, with_artefacts
from common.sim.worlds import SKY, World
from common.terrain.terrain_map import ElevationMap
from services.terrain.pipeline import Pipeline
from services.terrain.plugins import default_stages


def _nested(flat: dict) -> dict:
    """{"a/b": 1} as {"a": {"b": 1}}, so parameters may be given by their '/'-path (nested dicts pass as they are)."""
    out: dict = {}
    for key, value in flat.items():
        node = out
        parts = str(key).split("/")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def _stage_instances(classes: Iterable[type], ps: ParameterSet) -> list:
    out = []
    for cls in classes:
        stage = cls(cls.__name__, {})
        stage.initialize(ps)
        out.append(stage)
    return out


def _as_pose(p: Any) -> SensorPose:
    return p if isinstance(p, SensorPose) else sensor_pose_for_feet(p)


def build_map_from_scans(world: World, sensor_poses: Iterable[Any], params: dict | ParameterSet | None = None,
                         seed: int = 0, stages: Iterable[type] | None = None) -> ElevationMap:
    """Scan `world` from each pose (a SensorPose, Feet, or (x, y[, yaw]) of the feet midpoint) and fuse the scans.

    Each pose contributes `revolutions` spinning-lidar revolutions plus the head depth camera's two frames, ahead
    and looking down at the feet (`sensors` picks).
    Params (dict or ParameterSet): terrain/resolution, terrain/map/x_range, terrain/map/y_range,
    terrain/sim/revolutions, terrain/sim/sensors, terrain/sim/noise_scale, terrain/sim/artefacts (fraction of
    spurious returns, with mixed pixels at depth discontinuities; 0 = off), plus any stage parameter.
    `stages` (stage classes, in order) replaces the default pipeline.
    """
    ps = params if isinstance(params, ParameterSet) else ParameterSet("build", _nested(params or {}))
    poses = [_as_pose(p) for p in sensor_poses]
    res = float(ps.get("terrain/resolution", 0.02))
    xs = [p.position[0] for p in poses] + [world.goal[0]]
    ys = [p.position[1] for p in poses] + [world.goal[1]]
    x_range = ps.get("terrain/map/x_range", [min(xs) - 2.0, max(xs) + 4.0])
    y_range = ps.get("terrain/map/y_range", [min(ys) - 3.0, max(ys) + 3.0])
    m = ElevationMap.empty(res, tuple(x_range), tuple(y_range))
    pipe = Pipeline(default_stages(ps) if stages is None else _stage_instances(stages, ps))
    rng = np.random.default_rng(seed)
    sensors = list(ps.get("terrain/sim/sensors", ["lidar", "depth"]))
    revolutions = int(ps.get("terrain/sim/revolutions", 2))
    noise_scale = float(ps.get("terrain/sim/noise_scale", 1.0))
    lidar, cams = SpinningLidar(), head_cameras()
    lidar.noise *= noise_scale
    for cam in cams:
        cam.noise *= noise_scale
    artefacts = float(ps.get("terrain/sim/artefacts", 0.0))
    if artefacts > 0:
        lidar, cams = with_artefacts(lidar, artefacts), [with_artefacts(c, artefacts) for c in cams]
    stamp = 0.0
    for pose in poses:
        frames = []
        if "lidar" in sensors:
            frames += [(lidar, k) for k in range(revolutions)]
        if "depth" in sensors:
            frames += [(cam, 0) for cam in cams]
        for sensor, rev in frames:
            pts, origin = scan(world, pose, sensor, rng, revolution=rev)
            stamp += 0.1
            pipe.process(m, pts, origin, stamp, pose.yaw, footprint=sensor.footprint)
    return m


def cell_truth(world: World, m: ElevationMap, samples: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) true surface height over each cell's closed footprint (samples x samples points)."""
    h, w = m.shape
    rows, cols = np.mgrid[0:h, 0:w]
    lo, hi = np.full((h, w), np.inf), np.full((h, w), -np.inf)
    ticks = np.linspace(0.0, 1.0, samples)
    for a in ticks:
        for b in ticks:
            z = world.height(m.origin[0] + (cols + a) * m.resolution, m.origin[1] + (rows + b) * m.resolution)
            lo, hi = np.minimum(lo, z), np.maximum(hi, z)
    return lo, hi


def map_errors(world: World, m: ElevationMap, tolerance: float = 0.02, edge_probe: float = 0.06) -> dict:
    """How a fused map compares with the world: a known cell is wrong when its height is more than `tolerance`
    above the highest or below the lowest true height over its footprint. Counts for cells within
    `edge_probe` of an edge (a height jump or a kink) and elsewhere, and wrong by more than 10 cm ("wild")."""
    lo, hi = cell_truth(world, m)
    rows, cols = np.mgrid[0:m.shape[0], 0:m.shape[1]]
    x, y = m.cell_centers(rows, cols)
    known = np.isfinite(m.height)
    near = world.near_edge(x, y, probe=edge_probe)
    over, under = m.height - hi, lo - m.height
    with np.errstate(invalid="ignore"):
        wrong = known & ((over > tolerance) | (under > tolerance))
        wild = known & ((over > 0.1) | (under > 0.1))
    edge_known = int((known & near).sum())
    return {"known": int(known.sum()), "edge_known": edge_known, "edge_wrong": int((wrong & near).sum()),
            "edge_ok_fraction": 1.0 - int((wrong & near).sum()) / max(edge_known, 1),
            "wrong_elsewhere": int((wrong & ~near).sum()), "invented": int((known & (over > tolerance)).sum()),
            "wild": int(wild.sum())}


SLOPE_BAND = 0.10  # m: within this of a slope transition a normal may read either facet's slope or a blend
STEP_SLOPE = 1.0  # rise per run between neighbouring cell centres (45 deg) above which the surface steps


def _disk(radius_cells: int) -> np.ndarray:
    r = np.arange(-radius_cells, radius_cells + 1)
    return (r[:, None] ** 2 + r[None, :] ** 2) <= radius_cells ** 2


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle (rad) between unit vectors along the last axis."""
    return np.arccos(np.clip(np.einsum("...i,...i->...", u, v), -1.0, 1.0))


def _arc_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) from unit vectors p (..., 3) to the shorter great-circle arc between unit vectors a and b."""
    ends = np.minimum(_angle(p, a), _angle(p, b))
    c = np.cross(a, b)
    if np.linalg.norm(c) < 1e-12:
        return ends
    c = c / np.linalg.norm(c)
    q = p - np.einsum("...i,i->...", p, c)[..., None] * c
    inside = (np.einsum("...i,i->...", np.cross(a, q), c) >= 0) & (np.einsum("...i,i->...", np.cross(q, b), c) >= 0)
    off_plane = np.arcsin(np.clip(np.abs(np.einsum("...i,i->...", p, c)), 0.0, 1.0))
    return np.where(inside, off_plane, ends)


def _step_cells(world: World, m: ElevationMap, rows: slice, cols: slice, sub: int = 4) -> np.ndarray:
    """(rows x cols) cells holding a step of the true surface: it rises more than STEP_SLOPE per run between
    samples 1/sub cell apart."""
    h, w = rows.stop - rows.start, cols.stop - cols.start
    fr, fc = np.mgrid[0:h * sub, 0:w * sub]
    step = m.resolution / sub
    zf = world.height(m.origin[0] + cols.start * m.resolution + (fc + 0.5) * step,
                      m.origin[1] + rows.start * m.resolution + (fr + 0.5) * step)
    fine = np.zeros(zf.shape, bool)
    with np.errstate(invalid="ignore"):
        dx = ~(np.abs(np.diff(zf, axis=1)) <= STEP_SLOPE * step)
        dy = ~(np.abs(np.diff(zf, axis=0)) <= STEP_SLOPE * step)
    fine[:, 1:] |= dx
    fine[:, :-1] |= dx
    fine[1:] |= dy
    fine[:-1] |= dy
    return fine.reshape(h, sub, w, sub).any(axis=(1, 3))


def slope_errors(world: World, m: ElevationMap, band: float = SLOPE_BAND, parts: str | None = "ramp") -> dict:
    """How far the map's normals are from the world's slopes, per cell (degrees).

    The truth of a cell is the normal of the facet under its centre. Within `band` of a slope transition (a
    crest or a toe, where two facets meet without a step) a normal is right when it lies between the two
    facets' normals (on the arc joining them: either facet's slope or a blend of both, never steeper than the
    steeper one); there `error` is its angle to that arc. `strict` is the angle to the facet under the centre
    (NaN next to a transition, where a cell's footprint holds both facets). Cells within `band` of a step edge
    (the true surface rising more than STEP_SLOPE per run between samples a quarter cell apart) are left out:
    their normals are the step-edge refit's business. `parts` limits the cells to those within `band` of the
    top of the world's parts of that name (None: every cell).

    Returns (H, W) arrays: `error` and `strict` (NaN where not evaluated or without a normal), `kind` (0 not
    evaluated, 1 facet, 2 transition band), `unpinned` (known cells evaluated but without a normal: no window
    pinned their slope) and `tilt` (the true slope under the centre)."""
    from scipy import ndimage
    h, w = m.shape
    rows, cols = np.mgrid[0:h, 0:w]
    x, y = m.cell_centers(rows, cols)
    z, n_true = world.surface(x, y)
    disk = _disk(max(1, int(round(band / m.resolution))))
    region = np.isfinite(z) & np.isfinite(m.height)
    if parts is not None:
        on = np.zeros((h, w), bool)
        origins = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, SKY)])
        dirs = np.tile([0.0, 0.0, -1.0], (x.size, 1))
        for part in world.parts:
            if part.name == parts:
                t, _ = part.intersect(origins, dirs)
                on |= np.abs((SKY - t).reshape(h, w) - z) < 1e-9
        region &= ndimage.binary_dilation(on, disk)
    steps = np.zeros((h, w), bool)
    rr, cc = np.nonzero(ndimage.binary_dilation(region, disk))
    if rr.size:
        box = (slice(rr.min(), rr.max() + 1), slice(cc.min(), cc.max() + 1))
        steps[box] = _step_cells(world, m, *box)
    region &= ~ndimage.binary_dilation(steps, disk)
    keys = np.round(np.nan_to_num(n_true), 6)
    labels, inverse = np.unique(keys.reshape(-1, 3), axis=0, return_inverse=True)
    inverse = inverse.reshape(h, w)
    near = [ndimage.binary_dilation(inverse == q, disk) for q in range(len(labels))]
    beside = np.sum([ndimage.binary_dilation(inverse == q, _disk(1)) for q in range(len(labels))], axis=0) >= 2
    nm = m.normal.astype(np.float64)
    has_normal = np.isfinite(nm).all(axis=-1)
    evaluated = region & has_normal
    strict = np.where(evaluated, np.degrees(_angle(np.nan_to_num(nm), n_true)), np.nan)
    error = strict.copy()
    transition = region & (np.sum(near, axis=0) >= 2)
    best = np.full((h, w), np.inf)
    for a in range(len(labels)):
        for b in range(a + 1, len(labels)):
            pair = transition & evaluated & near[a] & near[b]
            if pair.any():
                best[pair] = np.minimum(best[pair], np.degrees(_arc_distance(nm[pair], labels[a], labels[b])))
    error[transition & evaluated] = best[transition & evaluated]
    strict[beside] = np.nan
    kind = np.where(region, np.where(transition, 2, 1), 0).astype(np.int8)
    tilt = np.degrees(np.arccos(np.clip(n_true[..., 2], -1.0, 1.0)))
    return {"error": error, "strict": strict, "kind": kind, "tilt": tilt, "unpinned": region & ~has_normal}


def slope_report(world: World, m: ElevationMap, band: float = SLOPE_BAND) -> dict[str, dict[str, float]]:
    """Worst and 99th-percentile normal error (degrees, slope_errors) on the world's ramps, split into the sloped
    facets, the level facets (platforms, the ground at a ramp's foot) and the transition band (crests and toes;
    there also the strict error against the facet under the cell centre), with the cells each holds and how
    many of them have no normal."""
    e = slope_errors(world, m, band)
    out = {}
    groups = {"slope": (e["kind"] == 1) & (e["tilt"] > 0.5), "level": (e["kind"] == 1) & (e["tilt"] <= 0.5),
              "transition": e["kind"] == 2}
    for name, sel in groups.items():
        err = e["error"][sel & ~e["unpinned"]]
        row = {"cells": int(sel.sum()), "unpinned": int((sel & e["unpinned"]).sum()),
               "max": float(err.max()) if err.size else float("nan"),
               "p99": float(np.percentile(err, 99)) if err.size else float("nan")}
        if name == "transition":
            strict = e["strict"][sel]
            strict = strict[np.isfinite(strict)]
            row["strict_max"] = float(strict.max()) if strict.size else float("nan")
        out[name] = row
    return out
