"""3D placement glue: lattice placements cached per (cell, yaw bin), terrain validity, start and goal feet.

A lattice state's z, roll, pitch and ground contact depend only on its cell and yaw bin, so each is
computed once per request (through the TerrainModel plugin, in batches) and then read by fancy indexing.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from common.model import geometry as geo
from common.model.messages import Feet, Foot, Pose
from common.pluginlib.params import FromParams, setting
from services.planner.core.lazy_array import lazy_zeros, release
from services.planner.core.plugin_types import CONTACT_ONLY, Placement, PlanningContext, TerrainModelPlugin
from services.planner.core.state import LEG_NAMES, FootPose
from services.planner.placement import store_kernels as placement_kernels

_FIELDS = ("z", "roll", "pitch", "support", "unknown", "intrusion")


@dataclass
class ContactLimits(FromParams):
    """When a placement can carry the robot. The search plans ``support_margin`` over ``min_support`` (and the
    terrain model keeps terrain ``collision_margin`` clear of the sole's outline) so that a plan still passes the
    bare checks (``plan_checks``) after the next scan moved an edge by a few millimetres."""

    min_support: float = setting("foot_contact_support/minimal_support", 0.85)
    max_intrusion: float = setting("foot_contact_support/max_intrusion_z", 0.01)
    max_unknown: float = setting("foot_contact_support/max_unknown", 0.25)
    support_margin: float = setting("foot_contact_support/support_margin", 0.03)
    collision_margin: float = setting("foot_contact_support/collision_margin", 0.02)

    def planning(self) -> ContactLimits:
        """The limits the search plans with: ``min_support`` raised by the margin (at most to 1)."""
        return replace(self, min_support=min(self.min_support + self.support_margin, 1.0))

    def ok(self, pl: Placement) -> np.ndarray:
        return (pl.valid & (pl.support >= self.min_support) & (pl.intrusion <= self.max_intrusion)
                & (pl.unknown <= self.max_unknown))


class PlacementStore:
    """Placements of lattice cells over a whole terrain map, kept from one request to the next.

    A placement depends on the map near the foot, the terrain model and its parameters only, so a replan on
    the same map reuses every placement already computed; when the map changed (a later version of the same
    map id), only the cells near its changed tiles are placed again. Indexed by world lattice cell (x cell,
    y cell, yaw bin) over the map's extent and ``SLACK_TILES`` of its tiles round it; the arrays are
    zero-allocated, so untouched cells cost no memory. A rolling map's window moves in whole tiles (same map id,
    a newer version): while it stays within the store's extent the store goes on, placing again the cells near
    the tiles it newly covers (they changed) and near the cells it left (now unknown to the map), whose memory it
    gives back.
    """

    MAX_CELLS = 64_000_000
    SLACK_TILES = 2

    def __init__(self) -> None:
        self.key: tuple | None = None
        self.version = -1
        self.origin: tuple[float, float] | None = None

    def attach(self, ctx: PlanningContext, model: TerrainModelPlugin, margin: float) -> tuple[int, int, int]:
        """Make the store fit this request (reset, invalidate changed tiles or keep); returns (ix0, iy0, width)
        of its world lattice in cells."""
        t, lat = ctx.terrain, ctx.lattice
        own = ("request", lat.ix0, lat.iy0, lat.width, lat.height)
        if t is None or ctx.mode == "2d":
            geo_key = ("flat", lat.cell, lat.bins, round(ctx.floor_z, 6)) + own
            ix0, iy0, w, h = lat.ix0, lat.iy0, lat.width, lat.height
        else:
            geo_key, (ix0, iy0, w, h) = self._extent(t, lat)
        key = (geo_key, id(model), ctx.params.name, ctx.params.revision, ctx.params.plugin_set)
        version = int(getattr(t, "version", -1)) if t is not None else -1
        if key != self.key or (t is not None and version < self.version):
            self.key, self.version = key, version
            self.origin = getattr(t, "origin", None)
            self.ix0, self.iy0, self.width, self.height, self.bins = ix0, iy0, w, h, lat.bins
            n = w * h * lat.bins
            # placed: the stamp (map version + 2) a cell's placement was computed at, 0 for none; dirty: per (x, y)
            # lattice cell, the stamp of the map version that last changed the terrain under it. A placement is
            # current while placed >= dirty, so invalidating costs a 2D write, not one per yaw bin.
            self.placed = lazy_zeros(n, np.int32)
            self.dirty = np.ones(w * h, np.int32)
            self.values = lazy_zeros((n, len(_FIELDS)), np.float32)
            self._kept = (0, h, 0, w)  # the (rows, columns) box whose pages may be held
        elif t is not None and version != self.version:
            since, self.version = self.version, version
            self._invalidate(t, lat.cell, margin, since)
            if t.origin != self.origin:
                self._forget_outside(t, lat.cell, margin)
                self.origin = t.origin
        return self.ix0, self.iy0, self.width

    def _extent(self, t, lat) -> tuple[tuple, tuple[int, int, int, int]]:
        """(geometry key, (ix0, iy0, width, height)) of the store a request on map ``t`` needs: the current one when
        it holds the map's extent (and the request's region: it reaches past the map round start feet standing off
        it), else one that holds it with ``SLACK_TILES`` to spare, else the map's, else the request's region only."""
        (x0, x1), (y0, y1) = t.x_range, t.y_range
        nx0 = min(int(np.floor(x0 / lat.cell)) - 2, lat.ix0)
        ny0 = min(int(np.floor(y0 / lat.cell)) - 2, lat.iy0)
        nx1 = max(int(np.ceil(x1 / lat.cell)) + 3, lat.ix0 + lat.width)
        ny1 = max(int(np.ceil(y1 / lat.cell)) + 3, lat.iy0 + lat.height)
        base = (t.map_id, t.resolution, t.shape, t.tile_size, lat.cell, lat.bins)
        held = self.key[0] if self.key is not None else ()
        if held[:len(base)] == base and len(held) == len(base) + 4:
            sx0, sy0, sw, sh = held[len(base):]
            if sx0 <= nx0 and sy0 <= ny0 and nx1 <= sx0 + sw and ny1 <= sy0 + sh:
                return held, (sx0, sy0, sw, sh)
        slack = int(np.ceil(self.SLACK_TILES * t.tile_size * t.resolution / lat.cell))
        for pad in (slack, 0):
            ext = (nx0 - pad, ny0 - pad, nx1 - nx0 + 2 * pad, ny1 - ny0 + 2 * pad)
            if ext[2] * ext[3] * lat.bins <= self.MAX_CELLS:
                return base + ext, ext
        own = ("request", lat.ix0, lat.iy0, lat.width, lat.height)  # a map too large to keep whole
        return base + (lat.ix0, lat.iy0, lat.width, lat.height) + own, (lat.ix0, lat.iy0, lat.width, lat.height)

    def _forget_outside(self, t, cell: float, margin: float) -> None:
        """Forget placements whose sole may touch a cell outside the map's moved window (those cells are unknown
        to the map now, whatever the placement saw there before)."""
        dirty = self.dirty.reshape(self.height, self.width)
        (x0, x1), (y0, y1) = t.x_range, t.y_range
        c0 = min(max(int(np.ceil((x0 + margin) / cell)) - self.ix0, 0), self.width)
        c1 = max(min(int(np.floor((x1 - margin) / cell)) - self.ix0 + 1, self.width), c0)
        r0 = min(max(int(np.ceil((y0 + margin) / cell)) - self.iy0, 0), self.height)
        r1 = max(min(int(np.floor((y1 - margin) / cell)) - self.iy0 + 1, self.height), r0)
        stamp = self.stamp
        dirty[:r0] = stamp
        dirty[r1:] = stamp
        dirty[:, :c0] = stamp
        dirty[:, c1:] = stamp
        self._release_outside(r0, r1, c0, c1)

    def _release_outside(self, r0: int, r1: int, c0: int, c1: int) -> None:
        """Give back the memory of the placements that left rows [r0, r1) x columns [c0, c1) since the last move
        (forgotten: their pages read 'not placed' again), so the store keeps pages only for cells of the map's
        current window however far it rolls."""
        o0, o1, p0, p1 = self._kept
        w, b = self.width, self.bins
        spans = [(o0 * w, min(r0, o1) * w), (max(r1, o0) * w, o1 * w)]
        for r in range(max(o0, r0), min(o1, r1)):
            spans += [(r * w + p0, r * w + min(c0, p1)), (r * w + max(c1, p0), r * w + p1)]
        spans = [(lo * b, hi * b) for lo, hi in spans if hi > lo]
        release(self.placed, spans)
        release(self.values, spans)
        self._kept = (r0, r1, c0, c1)

    @property
    def stamp(self) -> int:
        """The stamp placements computed now get (never 0, which means 'not placed')."""
        return self.version + 2

    def _invalidate(self, t, cell: float, margin: float, since: int) -> None:
        """Forget placements whose sole may touch a cell changed since the stored version: per changed tile, the
        box around the cells in it that changed (often a small part of the tile: the edge of a scan's view)."""
        rows, cols = np.nonzero(t.tile_versions > since)
        if not len(rows):
            return
        cv = getattr(t, "cell_version", None)
        placement_kernels.invalidate(self.dirty.reshape(self.height, self.width),
                                     np.column_stack([rows, cols]).astype(np.int64),
                                     np.zeros((0, 0), np.int32) if cv is None else cv, *t.shape, int(since),
                                     int(t.tile_size),
                                     float(t.origin[0]), float(t.origin[1]), float(t.resolution), float(margin),
                                     float(cell), int(self.ix0), int(self.iy0), np.int32(self.stamp))


class PlacementCache:
    """Placements of the request's lattice cells, computed on first use (in a ``PlacementStore`` that may
    outlive the request)."""

    def __init__(self, ctx: PlanningContext, model: TerrainModelPlugin, store: PlacementStore | None = None):
        self.ctx = ctx
        self.model = model
        self.store = store if store is not None else PlacementStore()
        fx, fy = ctx.robot.foot_size
        grown = 2 * ContactLimits.from_params(ctx.params).collision_margin  # the outline the terrain model checks
        margin = 0.5 * float(np.hypot(fx + grown, fy + grown)) + 2 * ctx.lattice.cell
        ix0, iy0, width = self.store.attach(ctx, model, margin)
        lat = ctx.lattice
        # request cell key (iy * W + ix) * B + b  ->  store key ((iy + dy) * W' + ix + dx) * B + b
        self._dx, self._dy, self._w = lat.ix0 - ix0, lat.iy0 - iy0, width
        self._req_w = lat.width
        self.placed, self.dirty, self.values = self.store.placed, self.store.dirty, self.store.values
        self.stamp = np.int32(self.store.stamp)
        self.computed = 0
        self.reused = 0  # lookups answered from the store (placed earlier in this request or by an earlier one)

    def get(self, cell_key: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> Placement:
        wk, todo = placement_kernels.lookup(np.asarray(cell_key, np.int64), self.ctx.lattice.bins, self._req_w,
                                            self._dx, self._dy, self._w, self.placed, self.dirty)
        fresh = int(np.count_nonzero(todo))
        self.reused += len(wk) - fresh
        if fresh:
            self.place(wk[todo], x[todo], y[todo], yaw[todo])
            self.computed += fresh
        z, roll, pitch, support, unknown, intrusion, valid = placement_kernels.gather(self.values, wk)
        return Placement(z=z, roll=roll, pitch=pitch, support=support, unknown=unknown, intrusion=intrusion,
                         valid=valid)

    def place(self, store_keys: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> None:
        """Place cells through the terrain model and store them under their store keys."""
        pl = self.model.place(self.ctx, x, y, yaw)
        f64 = lambda a: np.ascontiguousarray(a, np.float64)
        placement_kernels.put(self.values, self.placed, np.asarray(store_keys, np.int64), self.stamp, f64(pl.z),
                              np.ascontiguousarray(pl.valid, np.bool_), f64(pl.roll), f64(pl.pitch), f64(pl.support),
                              f64(pl.unknown), f64(pl.intrusion))

    def row(self, cell_key: int) -> np.ndarray:
        """The stored placement (z, roll, pitch, support, unknown, intrusion) of one request cell."""
        b = self.ctx.lattice.bins
        rest, ib = divmod(int(cell_key), b)
        iy, ix = divmod(rest, self._req_w)
        return self.values[((iy + self._dy) * self._w + ix + self._dx) * b + ib]


def invalidate_reference(dirty: np.ndarray, t, cell: float, margin: float, since: int, ix0: int, iy0: int,
                         stamp: int) -> None:
    """``store_kernels.invalidate`` in numpy: stamp the store's ``dirty`` (rows, columns) round the cells of map
    ``t`` changed after ``since`` (per changed tile, the box of its changed cells grown by ``margin``)."""
    height, width = dirty.shape
    cv = getattr(t, "cell_version", None)
    for row, col in t.changed_tiles(since):
        rs, cs = t.tile_slices(row, col)
        ra, rb, ca, cb = rs.start, rs.stop, cs.start, cs.stop
        if cv is not None:
            newer = cv[rs, cs] > since
            rr, cc = np.flatnonzero(newer.any(axis=1)), np.flatnonzero(newer.any(axis=0))
            if not len(rr):
                continue
            ra, rb, ca, cb = rs.start + rr[0], rs.start + rr[-1] + 1, cs.start + cc[0], cs.start + cc[-1] + 1
        x0 = t.origin[0] + ca * t.resolution - margin
        x1 = t.origin[0] + cb * t.resolution + margin
        y0 = t.origin[1] + ra * t.resolution - margin
        y1 = t.origin[1] + rb * t.resolution + margin
        c0 = max(int(np.floor(x0 / cell)) - ix0, 0)
        c1 = min(int(np.ceil(x1 / cell)) - ix0 + 1, width)
        r0 = max(int(np.floor(y0 / cell)) - iy0, 0)
        r1 = min(int(np.ceil(y1 / cell)) - iy0 + 1, height)
        if c1 > c0 and r1 > r0:
            dirty[r0:r1, c0:c1] = stamp


def lookup_reference(ck: np.ndarray, bins: int, req_w: int, dx: int, dy: int, w: int, placed: np.ndarray,
                     dirty: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``store_kernels.lookup`` in numpy: (store keys, needs placing) of request cell keys, the request's cell
    (ix, iy) shifted by (dx, dy) into the store's ``w`` cells wide (as ``PlacementCache.row`` reads it)."""
    rest, ib = np.divmod(np.asarray(ck, np.int64), bins)
    iy, ix = np.divmod(rest, req_w)
    wk = ((iy + dy) * w + ix + dx) * bins + ib
    if wk.size and (wk.min() < 0 or wk.max() >= placed.size):
        raise IndexError("a lattice cell lies outside the placement store")
    return wk, placed[wk] < dirty[wk // bins]


def put_reference(values: np.ndarray, placed: np.ndarray, keys: np.ndarray, stamp: int, z: np.ndarray,
                  valid: np.ndarray, roll: np.ndarray, pitch: np.ndarray, support: np.ndarray, unknown: np.ndarray,
                  intrusion: np.ndarray) -> None:
    """``store_kernels.put`` in numpy: the ``_FIELDS`` of new placements (z NaN where invalid) under ``keys``."""
    values[keys] = np.column_stack([np.where(valid, z, np.nan), roll, pitch, support, unknown, intrusion])
    placed[keys] = stamp


def gather_reference(values: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, ...]:
    """``store_kernels.gather`` in numpy: the ``_FIELDS`` stored under ``keys``, and valid (z known)."""
    rows = values[keys].astype(np.float64)
    return (*rows.T, np.isfinite(rows[:, 0]))


def foot_pose(foot: Foot, support: float = 1.0) -> FootPose:
    r, p, y = foot.pose.rpy
    return FootPose(LEG_NAMES.index(foot.leg), foot.pose.x, foot.pose.y, foot.pose.z, float(r), float(p), float(y),
                    support)


def to_foot(fp: FootPose) -> Foot:
    return Foot(LEG_NAMES[fp.leg], Pose(np.array([fp.x, fp.y, fp.z]), geo.quat_from_rpy(fp.roll, fp.pitch, fp.yaw)))


def place_feet(ctx: PlanningContext, model: TerrainModelPlugin, feet: Feet,
               margin: float | None = None) -> tuple[list[FootPose], Placement]:
    """Both feet aligned to the terrain (x, y, yaw kept), with their placements (``margin``: as
    ``TerrainModelPlugin.place``'s)."""
    fs = [feet.left, feet.right]
    x = np.array([f.pose.x for f in fs])
    y = np.array([f.pose.y for f in fs])
    yaw = np.array([f.pose.yaw for f in fs])
    pl = model.place(ctx, x, y, yaw) if margin is None else model.place(ctx, x, y, yaw, margin=margin)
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
    _, pl = place_feet(ctx, model, start, CONTACT_ONLY)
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
