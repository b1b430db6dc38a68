"""Terrain pipeline stages as plugins (as in l3_terrain_modeling), so the `terrain` param set can swap them.

Types: ``PointFilterPlugin`` (point batch in, point batch out; run in set order), ``MapFusionPlugin``
(singleton: points into the map) and ``MapUpdatePlugin`` (post-fusion work on the changed region, e.g. normals).
Each stage reads its local params first, then the global ``terrain/...`` parameters, then a default.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from common.pluginlib.params import ParameterSet
from common.pluginlib.plugins import Plugin, PluginDatabase
from common.terrain.terrain_map import ElevationMap
from services.terrain import normals as N
from services.terrain import pipeline as P


class TerrainPlugin(Plugin):
    """Base of every terrain stage; `setting()` resolves local param > global terrain param > default."""

    section = ""

    def initialize(self, global_params: ParameterSet) -> None:
        self._global = global_params

    def setting(self, key: str, default: Any) -> Any:
        local = self.param(key, None)
        if local is not None:
            return local
        gp = getattr(self, "_global", None)
        if gp is not None and self.section:
            return gp.get(f"terrain/{self.section}/{key}", default)
        return default


class PointFilterPlugin(TerrainPlugin):
    """A stage that transforms a point batch (crop, downsample, clean)."""

    def filter(self, batch: P.PointBatch, m: ElevationMap) -> P.PointBatch:
        raise NotImplementedError


class MapFusionPlugin(TerrainPlugin):
    """The stage that writes points into the map (exactly one is active)."""

    singleton = True

    def fuse(self, m: ElevationMap, batch: P.PointBatch) -> P.FusionResult:
        raise NotImplementedError


class MapUpdatePlugin(TerrainPlugin):
    """A stage that refines the map in the region the fusion changed (normals, ...)."""

    def update(self, m: ElevationMap, result: P.FusionResult) -> None:
        raise NotImplementedError


class RoiCrop(PointFilterPlugin):
    """Keep points in an ellipse ahead of the sensor (a circle when its heading is unknown) and a z band
    relative to the sensor, as the original's ROI ellipse around the feet."""

    section = "roi"

    def filter(self, batch: P.PointBatch, m: ElevationMap) -> P.PointBatch:
        return P.crop_roi(batch, None, float(self.setting("radius", 4.5)), float(self.setting("z_min", -3.0)),
                          float(self.setting("z_max", -0.2)), self.setting("max_range", 8.0),
                          float(self.setting("lateral", 3.0)), float(self.setting("forward_offset", 1.5)),
                          float(self.setting("min_range", 0.6)))


class VoxelGridFilter(PointFilterPlugin):
    """Average points per map cell and z slice (weights keep the raw counts, so fusion stays unbiased)."""

    section = "voxel"

    def filter(self, batch: P.PointBatch, m: ElevationMap) -> P.PointBatch:
        return P.voxel_filter(batch, m, float(self.setting("leaf_z", 0.02)))


class GridOutlierFilter(PointFilterPlugin):
    """Remove isolated points using neighbour counts on a coarse 3D occupancy grid (cheaper than k-NN)."""

    section = "outlier"

    def filter(self, batch: P.PointBatch, m: ElevationMap) -> P.PointBatch:
        return P.remove_outliers(batch, float(self.setting("cell_size", 0.06)),
                                 float(self.setting("min_neighbors", 3.0)))


class SurfaceSupportFilter(PointFilterPlugin):
    """Drop points that no neighbouring cell confirms at their height (dust, spikes, spurious returns above the
    surface), keeping the highest supported point of each cell, and dropping the cells that hold a wall face
    unless the face rises to the crop's upper cut (``wall_cut``, default the ROI's ``z_max``): a wall taller than
    the sensor keeps."""

    section = "support"

    def filter(self, batch: P.PointBatch, m: ElevationMap) -> P.PointBatch:
        cut = self.setting("wall_cut", None)
        if cut is None:
            gp = getattr(self, "_global", None)
            cut = gp.get("terrain/roi/z_max", -0.2) if gp is not None else -0.2
        return P.remove_unsupported(batch, m, float(self.setting("radius", 0.04)), float(self.setting("dz", 0.04)),
                                    int(self.setting("min_support", 2)), float(self.setting("wall_band", 0.05)),
                                    float(self.setting("wall_fraction", 0.35)), float(cut))


class VeilFilter(PointFilterPlugin):
    """Drop mixed pixels strung behind depth discontinuities (the veil) and returns from behind a surface,
    so the map leaves an edge's shadow unknown instead of inventing a slope there."""

    section = "veil"

    def filter(self, batch: P.PointBatch, m: ElevationMap) -> P.PointBatch:
        return P.remove_veil(batch, m, float(self.setting("jump", 0.02)), float(self.setting("eps", 0.02)),
                             float(self.setting("footprint", 0.005)), float(self.setting("max_walk", 1.5)))


class StatisticalOutlierFilter(PointFilterPlugin):
    """Open3D's statistical outlier removal (the original's STATISTICAL_OUTLIER stage): drop points whose mean
    distance to their k nearest neighbours is more than ``std_ratio`` deviations above the average.

    Slower than ``GridOutlierFilter`` (a k-NN search per point) but it adapts to the point density, which suits
    sensors with sparse, isolated returns; use it on a voxel-filtered batch.
    """

    section = "statistical_outlier"

    def initialize(self, global_params: ParameterSet) -> None:
        super().initialize(global_params)
        import open3d  # imported here: it takes about a second and only this stage needs it

        self._o3d = open3d

    def filter(self, batch: P.PointBatch, m: ElevationMap) -> P.PointBatch:
        k = int(self.setting("neighbors", 20))
        if len(batch) <= k:
            return batch
        o3d = self._o3d
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(batch.points, np.float64)))
        _, kept = pcd.remove_statistical_outlier(nb_neighbors=k, std_ratio=float(self.setting("std_ratio", 2.0)))
        mask = np.zeros(len(batch), bool)
        mask[np.asarray(kept, np.int64)] = True
        out = batch.select(mask)
        out.stats["outliers"] = out.stats.get("outliers", 0) + int(len(batch) - len(out))
        return out


class TopSurfaceFusion(MapFusionPlugin):
    """Top supporting surface per cell with inverse-variance averaging and gated replacement."""

    section = "fusion"

    def initialize(self, global_params: ParameterSet) -> None:
        super().initialize(global_params)
        self.state = P.FusionState()

    def fuse(self, m: ElevationMap, batch: P.PointBatch) -> P.FusionResult:
        return P.fuse_top_surface(
            m, batch, self.state, band=float(self.setting("band", 0.05)),
            sensor_sigma=float(self.setting("sensor_sigma", 0.01)),
            gate_sigma=float(self.setting("gate_sigma", 3.0)), gate_abs=float(self.setting("gate_abs", 0.03)),
            min_variance=float(self.setting("min_variance", 4e-6)),
            clear_after=int(self.setting("clear_after", 3)), min_weight=float(self.setting("min_weight", 1.0)),
            normal_trigger=float(self.setting("normal_trigger", 0.002)),
            confirm_weight=float(self.setting("confirm_weight", 3.0)),
            confirm_new=float(self.setting("confirm_new", 1.0)))

    def moved(self, m: ElevationMap, dr: int, dc: int) -> None:
        self.state.follow(m, dr, dc)


class PlaneFitNormals(MapUpdatePlugin):
    """Per-cell normals from a least-squares plane over the facet the cell is on: the best-fitting window of
    `radius` (tied to the foot width) around the cell, wider where scan lines are sparse, refitted at step
    edges with only the cells at the cell's own level."""

    section = "normals"

    def initialize(self, global_params: ParameterSet) -> None:
        super().initialize(global_params)
        self.state = N.NormalsState()

    def update(self, m: ElevationMap, result: P.FusionResult) -> None:
        if result.changed and (result.moved is None or result.moved.size):
            N.estimate_normals(m, result.rows, result.cols, float(self.setting("radius", 0.07)),
                               int(self.setting("min_cells", 6)), float(self.setting("edge_band", 0.04)),
                               float(self.setting("edge_rms", 0.01)), result.moved,
                               float(self.setting("noise", 0.002)), float(self.setting("min_spread", 0.25)),
                               float(self.setting("kink", 1.5)), float(self.setting("agree", 2.0)),
                               level=self.state.for_map(m))

    def moved(self, m: ElevationMap, dr: int, dc: int) -> None:
        self.state.follow(m, dr, dc)


STAGES = (RoiCrop, VoxelGridFilter, GridOutlierFilter, SurfaceSupportFilter, VeilFilter, StatisticalOutlierFilter,
          TopSurfaceFusion, PlaneFitNormals)
# The stages of the `terrain_default` plugin set (config/plugin_sets/terrain.yaml), in its order; the open3d
# outlier stage is an alternative to the grid one, not an addition.
DEFAULT_STAGES = (RoiCrop, VoxelGridFilter, GridOutlierFilter, SurfaceSupportFilter, VeilFilter, TopSurfaceFusion,
                  PlaneFitNormals)


def register(db: PluginDatabase) -> PluginDatabase:
    """Make the terrain stage classes known to a plugin database by class name."""
    db.register_all(STAGES)
    return db


def default_stages(params: ParameterSet | None = None) -> list[TerrainPlugin]:
    """The `terrain_default` pipeline's stage instances, initialised with `params` (no plugin manager needed)."""
    gp = params or ParameterSet("terrain_default")
    stages: list[TerrainPlugin] = []
    for cls in DEFAULT_STAGES:
        s = cls(cls.__name__, {})
        s.initialize(gp)
        stages.append(s)
    return stages
