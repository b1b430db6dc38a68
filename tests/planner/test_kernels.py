"""The compiled kernels give what their numpy references give, and their shortcuts never change an answer: the
upper-body check (its window and block bounds, holes and map edges included), snapping, sole placement, the
placement store and the search's heap."""
import heapq

import numpy as np

from services.planner.plugins import collision_kernel


def test_upper_body_block_bound_gives_the_same_answer_as_interpolating_every_sample():
    rng = np.random.default_rng(7)
    height = rng.normal(0.0, 0.02, (60, 80))
    height[20:30, 30:34] = 1.2  # a wall
    height[rng.random(height.shape) < 0.15] = np.nan  # scan holes
    height[:, :5] = np.nan  # an unseen strip at the map edge
    hpad = np.pad(height, 1, constant_values=np.nan)
    bmax = collision_kernel.cell_block_max(hpad)
    n = 3000
    cx, cy = rng.uniform(-0.3, 1.9, n), rng.uniform(-0.3, 1.5, n)  # some boxes reach past the map
    yaw = rng.uniform(-np.pi, np.pi, n)
    u, v = (a.ravel() for a in np.meshgrid(np.linspace(-0.35, 0.35, 8), np.linspace(-0.55, 0.55, 12)))
    limit = rng.uniform(0.0, 1.5, n)
    u, v = np.ascontiguousarray(u), np.ascontiguousarray(v)
    args = (50.0, -0.01, -0.01, cx, cy, yaw, u, v, limit, collision_kernel.NO_EXCLUSION)
    wmax, r = collision_kernel.box_window_max(bmax, u, v, 50.0)
    bounded = collision_kernel.box_clear(hpad, bmax, wmax, r, *args)
    no_window = np.full_like(bmax, np.inf)
    every_sample = collision_kernel.box_clear(hpad, np.full_like(bmax, np.inf), no_window, r, *args)
    assert np.array_equal(bounded, every_sample)
    assert np.array_equal(collision_kernel.box_clear(hpad, bmax, no_window, r, *args), every_sample)
    assert 0.2 < bounded.mean() < 0.95  # both answers occur


def test_snap_unique_matches_snap_cell_key_unique_and_positions():
    from services.planner.core.state import Lattice
    lat = Lattice.covering(0.02, 32, (-2.0, 6.0), (-3.0, 3.0))
    rng = np.random.default_rng(0)
    for _ in range(50):
        x, y, yaw = rng.uniform(-2.5, 6.5, 150), rng.uniform(-3.5, 3.5, 150), rng.uniform(-7.0, 7.0, 150)
        x[:30] = np.round(x[:30] / 0.01) * 0.01  # half-cell ties round to even, as np.rint does
        for got, ref in zip(lat.snap_unique(x, y, yaw), lat.snap_unique_reference(x, y, yaw), strict=True):
            np.testing.assert_array_equal(got, ref)


def test_compiled_sole_placement_matches_the_numpy_one_on_a_scanned_map(params, scanned_maps):
    """Soles anywhere on a scanned staircase (unknown centres, edges to settle and refine, off the map): the
    compiled ``place`` gives every field bit for bit as ``place_reference``."""
    from types import SimpleNamespace

    from services.planner.plugins.terrain_model import ElevationTerrainModel
    _, terrain = scanned_maps("stairs")
    model = ElevationTerrainModel("elevation_terrain_model")
    model.configure(params["default"])
    ctx = SimpleNamespace(terrain=terrain, mode="3d", floor_z=0.0)
    rng = np.random.default_rng(7)
    (x0, x1), (y0, y1) = terrain.x_range, terrain.y_range
    n = 6000
    x, y, yaw = rng.uniform(x0 - 0.2, x1 + 0.2, n), rng.uniform(y0 - 0.2, y1 + 0.2, n), rng.uniform(-3.2, 3.2, n)
    fast, ref = model.place(ctx, x, y, yaw), model.place_reference(ctx, x, y, yaw)
    assert 0.3 < fast.valid.mean() < 0.98 and (fast.support < 0.95).any() and (fast.intrusion > 0).any()
    for f in ("z", "roll", "pitch", "support", "unknown", "intrusion", "valid"):
        assert np.array_equal(getattr(fast, f), getattr(ref, f), equal_nan=True), f


def test_compiled_upper_body_check_matches_its_numpy_reference():
    """Boxes over a wall, scan holes and past the map's edges, with the bounds the plugin builds: the same
    answer as looking every sample up with ``heights_at``."""
    from common.terrain.terrain_map import ElevationMap
    from services.planner.plugins.collision import boxes_clear_reference, rectangle_samples
    rng = np.random.default_rng(11)
    m = ElevationMap.empty(0.02, (-0.4, 1.2), (-0.2, 1.0))
    height = rng.normal(0.0, 0.02, m.shape)
    height[25:35, 30:36] = 1.1  # a wall
    height[rng.random(m.shape) < 0.15] = np.nan  # scan holes
    height[:, :4] = np.nan  # an unseen strip at the map edge
    m.height[...] = height
    hpad = np.pad(np.asarray(m.height, np.float64), 1, constant_values=np.nan)
    bmax = collision_kernel.cell_block_max(hpad)
    u, v = rectangle_samples(np.zeros(1), np.zeros(1), np.zeros(1), (0.5, 0.7), 0.1)
    u, v = np.ascontiguousarray(u[0]), np.ascontiguousarray(v[0])
    wmax, r = collision_kernel.box_window_max(bmax, u, v, 1.0 / m.resolution)
    n = 3000
    cx, cy = rng.uniform(-0.7, 1.5, n), rng.uniform(-0.5, 1.3, n)
    yaw, limit = rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.05, 1.3, n)
    common = (hpad, bmax, wmax, r, 1.0 / m.resolution, m.origin[0], m.origin[1], cx, cy, yaw, u, v, limit)
    got = collision_kernel.box_clear(*common, collision_kernel.NO_EXCLUSION)
    want = boxes_clear_reference(m, cx, cy, yaw, u, v, limit)
    np.testing.assert_array_equal(got, want)
    assert 0.2 < want.mean() < 0.9
    # leaving out a box over part of the wall (where the body stands now) clears some boxes, the same in both
    ex = np.array([0.26, 0.4, 0.3, 0.15, 0.2])
    got_ex = collision_kernel.box_clear(*common, ex)
    np.testing.assert_array_equal(got_ex, boxes_clear_reference(m, cx, cy, yaw, u, v, limit, ex))
    assert (got_ex & ~got).any() and not (got & ~got_ex).any()


def _store(rng, w=23, h=17, bins=8):
    """A placement store's arrays, some cells placed at stamps 2 to 5 and some (x, y) cells dirtied after."""
    n = w * h * bins
    placed = np.where(rng.random(n) < 0.6, rng.integers(2, 6, n), 0).astype(np.int32)
    dirty = rng.integers(1, 6, w * h).astype(np.int32)
    values = rng.normal(0.0, 1.0, (n, 6)).astype(np.float32)
    values[rng.random(n) < 0.2, 0] = np.nan
    return values, placed, dirty


def test_compiled_placement_store_lookup_put_and_gather_match_their_numpy_references():
    from services.planner.placement import store_kernels
    from services.planner.placement.store import gather_reference, lookup_reference, put_reference
    rng = np.random.default_rng(12)
    w, h, bins, req_w, req_h, dx, dy = 23, 17, 8, 9, 6, 5, 4
    values, placed, dirty = _store(rng, w, h, bins)
    ck = rng.integers(0, req_w * req_h * bins, 500)
    got, want = store_kernels.lookup(ck, bins, req_w, dx, dy, w, placed, dirty), \
        lookup_reference(ck, bins, req_w, dx, dy, w, placed, dirty)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    assert 0.2 < want[1].mean() < 0.9
    for run in (store_kernels.lookup, lookup_reference):  # a region past the store is refused, not read
        with np.testing.assert_raises(IndexError):
            run(np.array([req_w * req_h * bins - 1]), bins, req_w, w, h, w, placed, dirty)

    keys = rng.choice(values.shape[0], 300, replace=False)
    z, roll, pitch, support, unknown, intrusion = rng.normal(0.0, 1.0, (6, 300))
    valid = rng.random(300) < 0.8
    stores = [(values.copy(), placed.copy()) for _ in range(2)]
    store_kernels.put(*stores[0], keys, np.int32(7), z, valid, roll, pitch, support, unknown, intrusion)
    put_reference(*stores[1], keys, np.int32(7), z, valid, roll, pitch, support, unknown, intrusion)
    np.testing.assert_array_equal(stores[0][0], stores[1][0])
    np.testing.assert_array_equal(stores[0][1], stores[1][1])

    keys = rng.integers(0, values.shape[0], 400)
    got, want = store_kernels.gather(stores[0][0], keys), gather_reference(stores[0][0], keys)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    assert 0.5 < want[-1].mean() < 1.0


def test_compiled_placement_store_invalidation_matches_its_numpy_reference():
    """Scattered cell changes over several versions, tiles cut by the map's edge, a store offset from the map:
    the compiled invalidation stamps exactly the cells the numpy one does."""
    from common.terrain.terrain_map import ElevationMap
    from services.planner.placement import store_kernels
    from services.planner.placement.store import invalidate_reference
    rng = np.random.default_rng(14)
    t = ElevationMap.empty(0.02, (-1.0, 2.3), (-0.7, 1.5), tile_size=16)
    for _ in range(6):
        rows, cols = rng.integers(0, t.shape[0], 40), rng.integers(0, t.shape[1], 40)
        t.mark_cells_changed(rows, cols)
    t.mark_changed((t.shape[0] - 3, t.shape[0]), (t.shape[1] - 5, t.shape[1]))
    for since, (ix0, iy0) in ((2, (-60, -45)), (0, (-55, -40)), (6, (-60, -45))):
        dirty = [np.ones((130, 190), np.int32) for _ in range(2)]
        rows, cols = np.nonzero(t.tile_versions > since)
        store_kernels.invalidate(dirty[0], np.column_stack([rows, cols]).astype(np.int64), t.cell_version, *t.shape,
                                 since, t.tile_size, t.origin[0], t.origin[1], t.resolution, 0.19, 0.02, ix0, iy0,
                                 np.int32(9))
        invalidate_reference(dirty[1], t, 0.02, 0.19, since, ix0, iy0, 9)
        np.testing.assert_array_equal(dirty[0], dirty[1])
        assert 0.0 < (dirty[1] == 9).mean() < 1.0


def test_compiled_grid_distances_match_the_scipy_graph_search_and_the_carrot_walk_its_numpy_reference(params):
    """The admissible heuristic's terrain distance over a coarse grid with unknown cells and height steps, from
    each goal foot's cells: the compiled search (``InformedHeuristic._dijkstra``) equals scipy's graph and Dijkstra
    (``_dijkstra_reference``) to the bit; the guide's carrot walk along scipy predecessors equals its numpy
    reference (``_carrot_ahead_reference``), from each node and from a shorter lookahead's answer."""
    from types import SimpleNamespace

    from scipy.sparse.csgraph import dijkstra

    from services.planner.core.state import FootPose
    from services.planner.heuristic import guide
    from services.planner.heuristic.cell_grid import CellGrid
    from services.planner.plugins.informed_heuristic import InformedHeuristic
    rng = np.random.default_rng(15)
    ih = InformedHeuristic("informed_heuristic", {})
    ih.configure(params["default"])
    ih.swing_reach, ih.tol_xy = 0.62, 0.05
    grid = CellGrid((-0.4, -0.9), (23, 37), 0.15)
    ok = rng.random(grid.shape) > 0.15
    lo = np.round(rng.choice([0.0, 0.15, 0.3, 0.75], grid.shape) + rng.normal(0.0, 0.01, grid.shape), 3)
    hi = lo + rng.uniform(0.0, 0.05, grid.shape)
    lo, hi = np.where(ok, lo, 0.0), np.where(ok, hi, 0.0)
    ctx = SimpleNamespace(goal_foot=lambda leg: (FootPose(0, 4.1, 1.2), FootPose(1, 4.1, 0.98))[leg])
    got, want = ih._dijkstra(ctx, grid, lo, hi, ok), ih._dijkstra_reference(ctx, grid, lo, hi, ok)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
        assert 0.3 < np.isfinite(b).mean() < 1.0 and np.isfinite(b).sum() > 200

    def link(a, b, di, dj):
        joined = ok[a] & ok[b] & (np.abs(lo[a] - lo[b]) <= 0.2)
        return joined, np.full(int(joined.sum()), np.hypot(di, dj) * 0.15)
    dist, pred = dijkstra(grid.graph([(0, 1), (1, -1), (1, 0), (1, 1)], link), directed=False,
                          indices=[17 * 37 + 30], return_predecessors=True)
    dist, pred = dist[0], pred[0]
    short = guide._carrot_ahead(dist, pred, 0.4)
    np.testing.assert_array_equal(short, guide._carrot_ahead_reference(dist, pred, 0.4))
    far = guide._carrot_ahead(dist, pred, 1.1, short)
    np.testing.assert_array_equal(far, guide._carrot_ahead_reference(dist, pred, 1.1, short.copy()))
    assert (far != short).mean() > 0.3


def test_compiled_guide_distances_match_the_scipy_graph_search_and_its_predecessors_are_shortest_ways_in(params):
    """The guide's path lengths over a coarse grid with unknown cells, height steps, walls to swing over and a
    slowness per cell, from both goal feet's cells: the compiled search (``guide_graph.distances``) equals scipy's
    graph and Dijkstra (``distances_reference``) to the bit, and each cell's predecessor is a way in exactly that
    short (nearly always scipy's own; only exact ties may pick the other)."""
    from services.planner.heuristic import guide_graph
    from services.planner.heuristic.cell_grid import CellGrid
    from services.planner.heuristic.guide import TerrainGuide
    rng = np.random.default_rng(27)
    g = TerrainGuide(lambda p, name, default: default)
    g.configure(params["default"])
    grid = CellGrid((-0.4, -0.9), (31, 44), g.res)
    ok = rng.random(grid.shape) > 0.1
    heights = np.round(rng.choice([0.0, 0.0, 0.15, 0.3, 0.6], grid.shape) + rng.normal(0.0, 0.01, grid.shape), 3)
    heights = np.where(ok, heights, 0.0)
    slow = np.where(rng.random(grid.shape) < 0.3, rng.uniform(1.0, 3.0, grid.shape), 1.0)
    sources = [int(np.flatnonzero(ok)[40]), int(np.flatnonzero(ok)[-60])]
    args = (grid, heights, ok, slow, sources, g.edge, g.max_dz, g.swing_clear)
    dist, pred = guide_graph.distances(*args)
    want, want_pred = guide_graph.distances_reference(*args)
    np.testing.assert_array_equal(dist, want)
    assert 0.3 < np.isfinite(want).mean() < 1.0 and guide_graph.links(g.res, g.edge)[3].max() >= 2
    _, w = grid.shape
    for d, p, src in zip(dist, pred, sources, strict=True):
        reached = np.flatnonzero(np.isfinite(d) & (np.arange(d.size) != src))
        assert (p[src] == -9999) and (p[~np.isfinite(d)] == -9999).all()
        u, v = p[reached], reached
        hop = np.hypot(u // w - v // w, u % w - v % w) * g.res * 0.5 * (slow.ravel()[u] + slow.ravel()[v])
        np.testing.assert_allclose(d[u] + hop, d[v], rtol=1e-12)
    assert (pred == want_pred).mean() > 0.95


def test_compiled_block_reductions_match_their_numpy_references(params):
    """The swing clearance's bound over blocks (``block_reach_max``: with -inf, inf and NaN cells, grids not a
    whole number of blocks) and the admissible heuristic's height bands per coarse cell (``_height_bands``: of a
    map with unknown patches and cells, coarse cells reaching off the map on every side) equal their numpy
    references to the bit."""
    from common.terrain.terrain_map import ElevationMap
    from services.planner.plugins.informed_heuristic import InformedHeuristic
    from services.planner.plugins.swing_clearance import block_reach_max, block_reach_max_reference
    rng = np.random.default_rng(31)
    for shape, k, dtype in (((251, 275), 7, np.float32), ((40, 33), 6, np.float64), ((5, 9), 1, np.float32),
                            ((13, 4), 20, np.float64)):
        a = rng.normal(0.0, 1.0, shape).astype(dtype)
        a[rng.random(shape) < 0.1] = -np.inf
        a[rng.random(shape) < 0.02] = np.inf
        for nan in (False, True):
            if nan:
                a[rng.random(shape) < 0.005] = np.nan
            got, want = block_reach_max(a, k), block_reach_max_reference(a, k)
            assert got.dtype == want.dtype
            np.testing.assert_array_equal(got, want)
    ih = InformedHeuristic("informed_heuristic", {})
    ih.configure(params["default"])
    t = ElevationMap.empty(0.02, (-1.0, 3.0), (-1.5, 1.5))
    H, W = t.height.shape
    known = (rng.random((H // 10 + 1, W // 10 + 1)) < 0.7).repeat(10, 0).repeat(10, 1)[:H, :W]
    known &= rng.random((H, W)) < 0.9
    t.height[known] = rng.normal(0.1, 0.2, int(known.sum())).astype(np.float32)
    assert 0.05 < np.isnan(t.height).mean() < 0.95
    for r0, c0, h, w, k in ((-3, -2, 40, 30, 7), (H // 7 - 5, W // 7 - 4, 12, 9, 7), (10, 20, 50, 60, 3)):
        got, want = ih._height_bands(t, r0, c0, h, w, k), ih._height_bands_reference(t, r0, c0, h, w, k)
        for g, x in zip(got, want, strict=True):
            assert g.dtype == x.dtype
            np.testing.assert_array_equal(g, x)
        assert 0.0 < want[2].mean() < 1.0


def test_compiled_heap_pops_in_the_order_heapq_does():
    """(key, h, state) entries with tied keys and tied h, pushed, heapified and popped: the order Python's heapq
    gives the tuples ``ARAStar`` pushes."""
    from services.planner.search import fused_kernel
    rng = np.random.default_rng(13)
    n = 2000
    entries = [(float(k), float(hv), int(s)) for k, hv, s in
               zip(rng.integers(0, 40, n) * 0.5, rng.integers(0, 5, n) * 0.25, rng.permutation(n))]
    hk, hv, hs = np.empty(n), np.empty(n), np.empty(n, np.int64)
    size, ref = 0, []
    for e in entries[:n // 2]:
        size = fused_kernel.heap_push(hk, hv, hs, size, *e)
        heapq.heappush(ref, e)
    popped, want = [], []
    for i in range(n // 2, n):  # pushes and pops interleaved
        size = fused_kernel.heap_push(hk, hv, hs, size, *entries[i])
        heapq.heappush(ref, entries[i])
        if i % 3 == 0:
            popped.append((hk[0], hv[0], int(hs[0])))
            size = fused_kernel.heap_pop(hk, hv, hs, size)
            want.append(heapq.heappop(ref))
    assert popped == want
    while size:
        popped.append((hk[0], hv[0], int(hs[0])))
        size = fused_kernel.heap_pop(hk, hv, hs, size)
    assert popped == want + sorted(ref)

    hk[:n], hv[:n], hs[:n] = zip(*entries)
    fused_kernel.heapify(hk, hv, hs, n)
    ref = list(entries)
    heapq.heapify(ref)
    assert list(zip(hk.tolist(), hv.tolist(), hs.tolist())) == ref  # the very same layout as heapq's


def test_a_box_grown_by_the_planning_margin_and_found_clear_is_clear_bare_too():
    """Plans check the box grown by ``upper_body/margin``, re-checks the bare box: every bare sample must be one of
    the grown box's, or a thin post between the grown grid's samples passes the plan and fails its re-check (a
    long_trail plan's own re-check refused 3 of its steps so, on the map it was planned on)."""
    from services.planner.plugins.collision import box_offsets, rectangle_samples
    rng = np.random.default_rng(5)
    height = np.zeros((200, 200))
    posts = rng.integers(0, 200, (300, 2))
    height[posts[:, 0], posts[:, 1]] = 1.0  # one-cell posts
    hpad = np.pad(height, 1, constant_values=np.nan)
    bmax = collision_kernel.cell_block_max(hpad)
    n = 4000
    cx, cy, yaw = rng.uniform(0.5, 3.5, n), rng.uniform(0.5, 3.5, n), rng.uniform(-np.pi, np.pi, n)
    limit = np.full(n, 0.6)
    size, spacing, margin = (0.7, 1.1), 0.1, 0.08
    gu, gv = box_offsets(size, spacing, margin)
    wmax, r = collision_kernel.box_window_max(bmax, gu, gv, 50.0)

    def clear(u, v):
        return collision_kernel.box_clear(hpad, bmax, wmax, r, 50.0, 0.0, 0.0, cx, cy, yaw, u, v, limit,
                                          collision_kernel.NO_EXCLUSION)

    grown, bare = clear(gu, gv), clear(*box_offsets(size, spacing))
    assert not (grown & ~bare).any() and (bare & ~grown).any() and grown.any()
    u, v = rectangle_samples(np.zeros(1), np.zeros(1), np.zeros(1), (size[0] + 2 * margin, size[1] + 2 * margin),
                             spacing)
    own_grid = clear(np.ascontiguousarray(u[0]), np.ascontiguousarray(v[0]))
    assert (own_grid & ~bare).any(), "a grid of the grown box's own misses posts the bare grid hits"
