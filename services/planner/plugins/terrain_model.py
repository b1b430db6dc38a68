"""Terrain models: feet on the elevation map (3D) or on a flat floor (2D)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from common.model import geometry as geo
from common.model.messages import Foot
from common.pluginlib.params import ParameterSet
from common.terrain.support_polygon import contact_polygon, sole_contacts
from common.terrain.terrain_map import _sole_offsets
from services.planner.core.plugin_types import Placement, PlanningContext, TerrainModelPlugin
from services.planner.core.state import clamp
from services.planner.placement.store import ContactLimits
from services.planner.plugins.elevation_place_kernel import place_soles


@lru_cache(maxsize=4096)
def _polygon_of(bits: bytes, nx: int, ny: int, length: float, width: float) -> tuple[tuple[float, float], ...]:
    """``contact_polygon`` of one contact pattern (its flags' bytes), kept: a plan's soles repeat a few patterns."""
    contact = np.frombuffer(bits, np.bool_).reshape(nx, ny)
    return tuple((x, y) for x, y in contact_polygon(contact, length, width))


def support_polygon(contact: np.ndarray, length: float, width: float) -> list[list[float]]:
    """``contact_polygon`` of an (nx, ny) contact grid, each pattern's hull worked out once per process."""
    c = np.ascontiguousarray(contact, np.bool_)
    return [[x, y] for x, y in _polygon_of(c.tobytes(), *c.shape, float(length), float(width))]


def flat_placement(n: int, z: float) -> Placement:
    """Feet flat on a floor at height z, fully supported."""
    return Placement(z=np.full(n, z), roll=np.zeros(n), pitch=np.zeros(n), support=np.ones(n),
                     unknown=np.zeros(n), intrusion=np.full(n, -1.0), valid=np.ones(n, bool))


def hole_offsets(res: float, radius: float) -> np.ndarray:
    """(K, 2) whole-cell offsets within ``radius`` (a square of cells), nearest first, the centre left out."""
    k = int(radius / res + 1e-9)
    if k < 1:
        return np.zeros((0, 2))
    g = np.arange(-k, k + 1) * res
    ox, oy = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    order = np.argsort(np.hypot(ox, oy), kind="stable")[1:]
    return np.ascontiguousarray(np.column_stack([ox[order], oy[order]]))


def rim_offsets(length: float, width: float, margin: float, spacing: float) -> np.ndarray:
    """(R, 2) sole-frame points round the outline of the sole grown by ``margin`` on every side, corners
    included, at most ``spacing`` apart: where terrain must not rise into a sole (the contact samples sit at the
    centres of their grid cells and miss a box that covers only a sole's edge)."""
    a, b = length / 2 + margin, width / 2 + margin
    nu = max(1, int(np.ceil(2 * a / spacing - 1e-9)))
    nv = max(1, int(np.ceil(2 * b / spacing - 1e-9)))
    u = np.linspace(-a, a, nu + 1)
    v = np.linspace(-b, b, nv + 1)[1:-1]
    pts = [np.column_stack([u, np.full_like(u, -b)]), np.column_stack([u, np.full_like(u, b)]),
           np.column_stack([np.full_like(v, -a), v]), np.column_stack([np.full_like(v, a), v])]
    return np.ascontiguousarray(np.concatenate(pts), np.float64)


class ElevationTerrainModel(TerrainModelPlugin):
    """z at the sole centre, roll/pitch from the normal, ground-contact support of the tilted sole.

    ``support`` is the fraction of the whole sole in contact: an unknown sample supports nothing (past a drop
    edge the sensor sees no ground, and a sole counted on its known part alone stood 30 % over the drop). The
    unknown fraction is reported apart as well, a risk of its own. Soles near an edge (support between minimal_support - 0.15 and
    0.95 on the coarse ``samples``) are re-sampled with ``refine_samples``, as the original did. A sole
    that terrain pokes into by less than ``max_settle`` beyond the allowed intrusion (map noise, grit) rests
    on the highest points instead: it is lifted by that much and its contact is counted again. A sole whose
    centre cell alone has no height (scans leave single-cell holes at range) takes z and tilt from the nearest
    known cell within ``hole_radius`` of the centre, so a few missing samples never make a foothold unknown.
    Terrain on the sole's outline counts in its intrusion too (``rim_offsets``, a map cell apart): grown by
    ``foot_contact_support/collision_margin`` for planning, the bare outline for a re-check (``margin=0``).

    Compiled search: calls ``plugins/elevation_place_kernel.place_soles`` too (one copy of the arithmetic).
    """

    lookup_name = "elevation_terrain_model"

    def configure(self, params: ParameterSet) -> None:
        self.size = (params.get_float("foot/size/x", 0.26), params.get_float("foot/size/y", 0.14))
        self.clearance = params.get_float("foot_contact_support/max_ground_clearance", 0.02)
        self.intrusion = params.get_float("foot_contact_support/max_intrusion_z", 0.01)
        s = params.get("foot_contact_support/samples", [6, 4])
        self.samples = (int(s[0]), int(s[1]))
        r = params.get("foot_contact_support/refine_samples", [16, 12])
        self.refine = (int(r[0]), int(r[1])) if r else None
        self.refine_band = (params.get_float("foot_contact_support/minimal_support", 0.85) - 0.15, 0.95)
        self.max_settle = params.get_float("foot_contact_support/max_settle", 0.02)
        self.settle_step = 0.005
        self.hole_radius = float(self.setting(params, "hole_radius", 0.03))
        self.margin = ContactLimits.from_params(params).collision_margin

    def place(self, ctx: PlanningContext, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
              margin: float | None = None) -> Placement:
        if ctx.terrain is None or ctx.mode == "2d":
            return flat_placement(len(x), ctx.floor_z)
        args = self.kernel_inputs(ctx, margin)
        if args is None:
            return self.place_reference(ctx, x, y, yaw, margin)
        f64 = lambda a: np.ascontiguousarray(a, np.float64)
        buf, uv, uv_refine, refine, k, holes, rim = args
        out, valid = place_soles(buf, f64(x), f64(y), f64(yaw), uv, uv_refine, refine, k[0], k[1], k[2], k[3], k[4],
                                 k[5], holes, rim)
        return Placement(z=out[0], roll=out[1], pitch=out[2], support=out[3], unknown=out[4], intrusion=out[5],
                         valid=valid)

    def support_polygons(self, ctx: PlanningContext, feet: list[Foot]) -> list[list[list[float]]]:
        """The convex hull of the sole cells whose sample is in contact, at each foot's pose (z, roll and pitch as
        placed), on the samples ``place`` judges support with: the coarse grid, refined near an edge."""
        if getattr(ctx.terrain, "cell_index", None) is None or ctx.mode == "2d" or not feet:
            return super().support_polygons(ctx, feet)
        pos = np.array([f.pose.position for f in feet], np.float64)
        rot = geo.rot_matrix_from_quat(np.array([f.pose.orientation for f in feet], np.float64))
        band = (self.clearance, self.intrusion)
        contact, _ = sole_contacts(ctx.terrain, pos, rot, self.size, *band, self.samples)
        out = [support_polygon(c, *self.size) for c in contact]
        if self.refine is not None:
            frac = contact.sum(axis=(1, 2)) / max(contact[0].size, 1)
            near = np.flatnonzero((frac > self.refine_band[0]) & (frac < self.refine_band[1]))
            if len(near):
                fine, _ = sole_contacts(ctx.terrain, pos[near], rot[near], self.size, *band, self.refine)
                for k, c in zip(near, fine):
                    out[k] = support_polygon(c, *self.size)
        return out

    def rim(self, ctx: PlanningContext, margin: float | None = None) -> np.ndarray:
        """The outline points of ``rim_offsets`` for this map (``margin`` None: the planning margin, with the bare
        outline as well; negative, as ``CONTACT_ONLY``: none)."""
        m = self.margin if margin is None else float(margin)
        if m < 0:
            return np.zeros((0, 2))
        res = float(ctx.terrain.resolution)
        key = (res, self.size, m)
        cache = self.__dict__.setdefault("_rims", {})
        if key not in cache:
            if len(cache) > 8:
                cache.clear()
            pts = rim_offsets(self.size[0], self.size[1], m, res)
            if m > 0:  # the bare outline too: a re-check (margin 0) then samples no cell that planning did not
                pts = np.concatenate([pts, rim_offsets(self.size[0], self.size[1], 0.0, res)])
            cache[key] = np.ascontiguousarray(pts, np.float64)
        return cache[key]

    def kernel_inputs(self, ctx: PlanningContext, margin: float | None = None) -> tuple | None:
        """What ``place_soles`` needs besides the soles: (map buffers, sample offsets, refined offsets, refine?,
        (clearance, max intrusion, max settle, settle step, refine band low, high), hole offsets, rim points);
        None for a terrain without ``sole_buffers``."""
        buffers = getattr(ctx.terrain, "sole_buffers", None)
        if buffers is None:
            return None
        res = ctx.terrain.resolution
        key = (res, self.size, self.samples, self.refine, self.hole_radius)
        if getattr(self, "_kernel_key", None) != key:
            self._kernel_key = key
            self._uv = _sole_offsets(self.size[0], self.size[1], *self.samples)
            self._uv_refine = _sole_offsets(self.size[0], self.size[1], *(self.refine or self.samples))
            self._holes = hole_offsets(res, self.hole_radius)
        k = np.array([self.clearance, self.intrusion, self.max_settle, self.settle_step, *self.refine_band], np.float64)
        return buffers(), self._uv, self._uv_refine, self.refine is not None, k, self._holes, self.rim(ctx, margin)

    def place_reference(self, ctx: PlanningContext, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
                        margin: float | None = None) -> Placement:
        """``place`` in numpy, for any terrain with ``align_feet`` (the compiled form is checked against it)."""
        pl = self._align(ctx, x, y, yaw, self.samples, 0.0)
        if not pl.valid.all():
            x, y = self._fill_centre_holes(ctx, pl, x, y, yaw)
        edge = self._rim_intrusion(ctx, pl, x, y, yaw, margin)
        pl.intrusion = np.maximum(pl.intrusion, edge)
        lift = np.zeros(len(x))
        over = pl.valid & (pl.intrusion > self.intrusion) & (pl.intrusion <= self.max_settle + self.intrusion)
        if over.any():
            lift[over] = np.ceil((pl.intrusion[over] - self.intrusion) / self.settle_step - 1e-9) * self.settle_step
            self._recount(ctx, pl, x, y, yaw, over, lift, self.samples, edge)
        if self.refine is not None:
            near = pl.valid & (pl.support > self.refine_band[0]) & (pl.support < self.refine_band[1])
            if near.any():
                self._recount(ctx, pl, x, y, yaw, near, lift, self.refine, edge)
        pl.z = pl.z + lift
        return pl

    def _rim_intrusion(self, ctx: PlanningContext, pl: Placement, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
                       margin: float | None) -> np.ndarray:
        """Per sole, how far terrain on its outline rises above it (-inf where the sole is not valid)."""
        out = np.full(len(x), -np.inf)
        if not pl.valid.any() or getattr(ctx.terrain, "resolution", None) is None:
            return out
        rim = self.rim(ctx, margin)
        if not len(rim):
            return out
        fp = ctx.terrain.align_feet(x, y, yaw, foot_size=self.size, clearance=self.clearance,
                                    max_intrusion=self.intrusion, offsets=rim)
        out[pl.valid] = np.where(np.isfinite(fp.max_intrusion), fp.max_intrusion, 0.0)[pl.valid]
        return out

    def _fill_centre_holes(self, ctx: PlanningContext, pl: Placement, x: np.ndarray, y: np.ndarray,
                           yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Soles with an unknown centre cell, aligned at the nearest known cell within ``hole_radius`` instead;
        returns the x, y each sole was aligned at."""
        idx = np.flatnonzero(~pl.valid)
        holes = hole_offsets(ctx.terrain.resolution, self.hole_radius)
        if not len(holes) or not len(idx):
            return x, y
        ox, oy = holes[:, 0], holes[:, 1]
        known = ctx.terrain.known_at(np.column_stack([(x[idx, None] + ox).ravel(), (y[idx, None] + oy).ravel()]))
        known = known.reshape(len(idx), len(ox))
        has = known.any(axis=1)
        if not has.any():
            return x, y
        sel, first = idx[has], known[has].argmax(axis=1)
        x, y = x.copy(), y.copy()
        x[sel] += ox[first]
        y[sel] += oy[first]
        again = self._align(ctx, x[sel], y[sel], yaw[sel], self.samples, 0.0)
        for f in ("z", "roll", "pitch", "support", "unknown", "intrusion", "valid"):
            getattr(pl, f)[sel] = getattr(again, f)
        return x, y

    def _recount(self, ctx: PlanningContext, pl: Placement, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
                 mask: np.ndarray, lift: np.ndarray, samples: tuple[int, int], edge: np.ndarray) -> None:
        """Contact of the masked soles again, each ``lift`` above the terrain's centre height (grouped by lift);
        ``edge``: the outline's intrusion at no lift."""
        idx = np.flatnonzero(mask)
        for d in np.unique(lift[idx]):
            sel = idx[lift[idx] == d]
            again = self._align(ctx, x[sel], y[sel], yaw[sel], samples, float(d))
            pl.support[sel] = again.support
            pl.unknown[sel] = again.unknown
            pl.intrusion[sel] = np.maximum(again.intrusion, edge[sel]) - d

    def _align(self, ctx: PlanningContext, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
               samples: tuple[int, int], lift: float) -> Placement:
        """align_feet with the sole ``lift`` above the terrain's centre height (contact band shifted with it)."""
        fp = ctx.terrain.align_feet(x, y, yaw, foot_size=self.size, clearance=self.clearance - lift,
                                    max_intrusion=self.intrusion + lift, samples=samples)
        support = np.where(fp.valid_center, clamp(fp.support, 0.0, 1.0), 0.0)
        intrusion = np.where(np.isfinite(fp.max_intrusion), fp.max_intrusion, 0.0)
        return Placement(z=fp.z, roll=fp.roll, pitch=fp.pitch, support=support,
                         unknown=np.asarray(fp.unknown_fraction, float).copy(), intrusion=intrusion,
                         valid=fp.valid_center)


PLUGINS = [ElevationTerrainModel]
