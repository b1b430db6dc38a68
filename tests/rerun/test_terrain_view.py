"""The terrain as Rerun meshes: holes where unknown, tiles that meet, only changed tiles logged, read back from .rrd."""
from __future__ import annotations

import threading

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from common.runtime.rerun_log import TIME
from common.terrain.terrain_map import ElevationMap
from services.terrain.rerun_view import TerrainView, colormap, mesh_changed, tile_mesh


def flat_map(z: float = 0.1) -> ElevationMap:
    """Two by two tiles of 64 cells at 2 cm, all known at height z."""
    m = ElevationMap.empty(0.02, (0.0, 2.56), (0.0, 2.56), 64)
    m.height[:] = z
    return m


def tri_cells(m: ElevationMap, mesh) -> np.ndarray:
    """The cells (row, col) under every vertex of every triangle (vertices are cell centres)."""
    v = mesh.positions[mesh.triangles.reshape(-1)]
    r, c, _ = m.cell_index(v[:, 0], v[:, 1])
    return np.column_stack([r, c])


@pytest.mark.parametrize("stride", [1, 2, 3])
def test_unknown_cells_are_holes_not_surface(stride):
    m = flat_map()
    m.height[20:30, 40:44] = np.nan
    mesh = tile_mesh(m, 0, 0, stride)
    assert len(mesh.triangles) and mesh.triangles.max() < len(mesh.positions)
    assert np.isfinite(mesh.positions).all()
    # no triangle spans the unknown block: its bounding box in cells never overlaps rows 20-29 x cols 40-43
    v = mesh.positions[mesh.triangles]
    rmin, cmin, _ = m.cell_index(v[..., 0].min(1), v[..., 1].min(1))
    rmax, cmax, _ = m.cell_index(v[..., 0].max(1), v[..., 1].max(1))
    overlaps = (rmin <= 29) & (rmax >= 20) & (cmin <= 43) & (cmax >= 40)
    assert not overlaps.any()
    # and it is a hole, not a gap in the whole tile: the surface is drawn right around it
    cells = tri_cells(m, mesh)
    assert ((cells[:, 0] == 19) & (cells[:, 1] >= 40) & (cells[:, 1] <= 43)).any() or stride > 1
    full = tile_mesh(flat_map(), 0, 0, stride)
    assert 0 < len(mesh.triangles) < len(full.triangles)


def test_an_unknown_tile_has_no_mesh_and_tiles_meet_without_a_gap():
    m = flat_map()
    m.height[64:, :] = np.nan
    assert len(tile_mesh(m, 1, 0, 2).triangles) == 0
    left, right = tile_mesh(m, 0, 0, 2), tile_mesh(m, 0, 1, 2)
    # the left tile reaches into the right one's first column: the seam vertices coincide
    seam_x = m.cell_centers(np.array([0]), np.array([64]))[0][0]
    lx = np.unique(left.positions[np.isclose(left.positions[:, 0], seam_x), 1])
    rx = np.unique(right.positions[np.isclose(right.positions[:, 0], seam_x), 1])
    assert len(lx) > 10 and np.isin(lx, rx).all()


def test_colours_follow_height_or_slope():
    m = flat_map()
    m.height[:, 32:] = 1.0
    mesh = tile_mesh(m, 0, 0, 2, color="height", z_range=(0.0, 1.0))
    low, high = mesh.colors[mesh.positions[:, 2] < 0.5], mesh.colors[mesh.positions[:, 2] > 0.5]
    assert (low == colormap(np.array([0.1]))).all() and (high == colormap(np.array([1.0]))).all()
    tilted = flat_map()
    tilted.normal[:, :32] = [np.sin(0.5), 0.0, np.cos(0.5)]
    slope = tile_mesh(tilted, 0, 0, 2, color="slope")
    assert len(np.unique(slope.colors, axis=0)) == 2
    shaded = tile_mesh(tilted, 0, 0, 2, normals=True)
    assert shaded.normals.shape == shaded.positions.shape and shaded.nbytes > slope.nbytes
    assert np.allclose(shaded.normals[shaded.positions[:, 0] < 0.5], [np.sin(0.5), 0.0, np.cos(0.5)])


def test_small_changes_do_not_count_as_changed():
    old = np.zeros((5, 5), np.float32)
    assert not mesh_changed(old, old + 0.005, 0.02, 0.1)
    assert mesh_changed(old, old + 0.05, 0.02, 0.1)
    gone = old.copy()
    gone[0, 0] = np.nan
    assert mesh_changed(old, gone, 0.02, 0.1)
    grew = np.full((5, 5), np.nan, np.float32)
    grew[:3] = 0
    assert not mesh_changed(grew, np.where(np.arange(25).reshape(5, 5) < 16, 0, np.nan).astype(np.float32), 0.02, 0.1)
    assert mesh_changed(grew, old, 0.02, 0.1)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def rows_per_tile(path) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in RrdReader(str(path)).stream().to_chunks():
        if c.entity_path.startswith("/world/terrain/tiles/"):
            rb = c.to_record_batch()
            if "Mesh3D:vertex_positions" in rb.schema.names:
                out[c.entity_path] = out.get(c.entity_path, 0) + rb.num_rows
    return out


def test_the_recording_holds_one_mesh_per_changed_tile(tmp_path):
    rrd = tmp_path / "terrain.rrd"
    rec = rr.RecordingStream("footstep_test", recording_id="terrain-view")
    rec.save(str(rrd))
    rec.set_log_time_enabled(False)
    clock, lock = Clock(), threading.Lock()
    view = TerrainView(rec, period=1.0, clock=clock)
    m = ElevationMap.empty(0.02, (0.0, 2.56), (0.0, 2.56), 64)
    m.height[:64, :65] = 0.2  # tile (0, 0) and the first column of (0, 1), which its mesh reaches into
    m.mark_changed((0, 64), (0, 64))
    assert view.update(m, lock) == 1
    m.height[:64, 65:] = 0.3
    m.mark_changed((0, 64), (64, 128))
    clock.t += 0.5
    assert view.update(m, lock) == 0  # within the period: it waits
    clock.t += 0.6
    assert view.update(m, lock) == 1  # only the tile that changed; its left neighbour is checked, not redrawn
    assert view.stats["tiles_skipped_unchanged"] == 1
    m.height[:64, :64] += 0.005
    m.mark_changed((0, 64), (0, 64))
    clock.t += 1.1
    assert view.update(m, lock) == 0 and view.stats["tiles_skipped_unchanged"] == 2
    m.height[:10, :10] = 0.6
    m.mark_changed((0, 10), (0, 10))
    clock.t += 1.1
    assert view.update(m, lock) == 1
    rec.flush()
    rec.disconnect()
    assert rows_per_tile(rrd) == {"/world/terrain/tiles/r0_c0": 2, "/world/terrain/tiles/r0_c1": 1}
    chunks = [c for c in RrdReader(str(rrd)).stream().to_chunks() if c.entity_path == "/world/terrain/tiles/r0_c1"]
    rb = next(c.to_record_batch() for c in chunks if "Mesh3D:vertex_positions" in c.to_record_batch().schema.names)
    pos = rb.column("Mesh3D:vertex_positions")[0].values.flatten().to_numpy().reshape(-1, 3)
    assert set(np.round(pos[:, 2].astype(float), 3)) == {0.2, 0.3} and pos[:, 0].min() == pytest.approx(1.29)
    assert "Mesh3D:triangle_indices" in rb.schema.names and "Mesh3D:vertex_colors" in rb.schema.names
    timelines = {t for c in RrdReader(str(rrd)).stream().to_chunks() for t in c.timeline_names}
    assert timelines == {TIME}


def test_the_byte_budget_defers_tiles_and_catches_up(tmp_path):
    rec = rr.RecordingStream("footstep_test", recording_id="terrain-budget")
    rec.save(str(tmp_path / "budget.rrd"))
    clock, lock = Clock(), threading.Lock()
    one_tile = tile_mesh(flat_map(), 0, 0, 2).nbytes
    view = TerrainView(rec, period=1.0, bytes_per_s=one_tile, burst_bytes=one_tile, clock=clock)
    m = flat_map()
    m.mark_changed((0, 128), (0, 128))
    assert view.update(m, lock) == 1
    logged = 1
    for _ in range(3):
        clock.t += 1.0
        logged += view.update(m, lock)
    assert logged == 4 and view.stats["bytes_logged"] <= 4 * one_tile
    # a replaced map (new id) starts over: its tiles are all drawn again
    m2 = flat_map(0.5)
    m2.mark_changed((0, 128), (0, 128))
    clock.t += 1.0
    assert view.update(m2, lock) == 1
    rec.disconnect()


def test_the_view_is_configured_by_terrain_parameters():
    from common.pluginlib.params import ParameterSet

    view = TerrainView.from_params(None, ParameterSet("t", {"terrain": {"rerun": {"color": "slope",
                                                                                 "z_range": [0, 2]}}}))
    assert view.color == "slope" and view.z_range == (0.0, 2.0) and view.mesh_spacing == 0.04
    with pytest.raises(ValueError, match="color"):
        TerrainView.from_params(None, ParameterSet("t", {"terrain": {"rerun": {"color": "rainbow"}}}))
    with pytest.raises(ValueError, match="z_range"):
        TerrainView.from_params(None, ParameterSet("t", {"terrain": {"rerun": {"z_range": [1, 0]}}}))


def test_a_moving_window_keeps_the_entities_of_the_tiles_that_stay_and_clears_the_rest(tmp_path):
    """A rolling map moves in whole tiles: a tile that stays keeps its entity (world tile paths), the tiles that
    leave are cleared and forgotten, so the view's state stays the window's size however far the map goes."""
    rrd = tmp_path / "moving.rrd"
    rec = rr.RecordingStream("footstep_test", recording_id="terrain-moving")
    rec.save(str(rrd))
    clock, lock = Clock(), threading.Lock()
    view = TerrainView(rec, period=0.0, burst_bytes=1e9, bytes_per_s=1e9, clock=clock)
    m = ElevationMap.empty(0.02, (0.0, 3.84), (0.0, 2.56), 64)  # 2 x 3 tiles
    m.height[:] = 0.1
    m.mark_changed((0, 128), (0, 192))
    assert view.update(m, lock) == 6
    drawn = set(view._drawn)
    m.move((1.28, 0.0))  # one tile to +x: world tile column 0 leaves, column 3 comes in unknown
    m.height[:, 128:] = 0.2  # the new column gets scanned
    m.mark_changed((0, 128), (128, 192))
    clock.t += 1.0
    view.update(m, lock)
    assert set(view._drawn) == {(r, c) for r in (0, 1) for c in (1, 2, 3)}
    assert drawn - set(view._drawn) == {(0, 0), (1, 0)}
    for k in range(2, 30):  # a long walk: the view holds at most the window's tiles
        m.move((1.28 * k, 0.0))
        m.height[:, 128:] = 0.1 * (k % 3)
        m.mark_changed((0, 128), (128, 192))
        clock.t += 1.0
        view.update(m, lock)
        assert len(view._drawn) <= 6 and len(view._dirty) <= 6
    rec.flush()
    rec.disconnect()
    rows = rows_per_tile(rrd)
    assert rows["/world/terrain/tiles/r0_c1"] == 1  # it stayed: never redrawn, whatever its window index became
    assert "/world/terrain/tiles/r0_c31" in rows
    cleared = {c.entity_path for c in RrdReader(str(rrd)).stream().to_chunks()
               if any("Clear" in n for n in c.to_record_batch().schema.names)}
    assert "/world/terrain/tiles/r0_c0" in cleared and "/world/terrain/tiles/r1_c20" in cleared
