"""A planner keeps its placements from request to request, and a changed map never gives a stale answer."""
from __future__ import annotations

import numpy as np

from common.model.messages import Feet, Pose, StepPlanRequest
from common.sim.worlds import World, box, ground, rasterize
from services.planner.planner import Planner


def steps_of(res):
    return [(s.foot.leg, round(float(s.foot.pose.x), 3), round(float(s.foot.pose.y), 3),
             round(float(s.foot.pose.z), 3)) for s in res.plan.steps]


def flat_case(params, tmp_path, goal_x: float, budget: float):
    """A default-set planner, a first-solution request from the origin to ``goal_x`` and a flat map."""
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(goal_x, 0.0, 0.0), start=start, max_planning_time=budget,
                          first_solution_only=True)
    terrain = rasterize(World([ground()]), 0.02, (-1.5, 4.0), (-2.0, 2.0))
    planner = Planner(cache_dir=tmp_path)
    planner.load(params["default"])
    return planner, req, terrain


def test_placements_are_reused_and_changed_tiles_placed_again(params, tmp_path):
    planner, req, terrain = flat_case(params, tmp_path, 3.5, 1.0)
    first = planner.plan(req, terrain)
    again = planner.plan(req, terrain)
    assert first.ok and again.ok
    assert first.stats["placements_computed"] > 0
    assert again.stats["placements_reused"] > first.stats["placements_reused"]
    assert again.stats["placements_computed"] < first.stats["placements_computed"]
    assert steps_of(again) == steps_of(first)

    # a block appears near the goal (a newer version of the same map): only the cells near its tiles are placed
    # again, and the plan is the one a planner that never saw the old map makes
    changed = terrain.copy()
    block = rasterize(World([ground(), box((3.0, 0.0, 0.075), (0.4, 1.2, 0.15))]), 0.02, (-1.5, 4.0), (-2.0, 2.0))
    rows, cols = np.nonzero(np.abs(block.height - changed.height) > 1e-6)
    changed.height[rows, cols] = block.height[rows, cols]
    changed.normal[rows, cols] = block.normal[rows, cols]
    changed.mark_cells_changed(rows, cols)
    after = planner.plan(req, changed)
    fresh = Planner(cache_dir=tmp_path)
    fresh.load(params["default"])
    reference = fresh.plan(req, changed)
    assert after.ok and reference.ok
    assert 0 < after.stats["placements_computed"] < reference.stats["placements_computed"]
    assert steps_of(after) == steps_of(reference)
    assert steps_of(after) != steps_of(first)


def test_a_moved_window_replaces_the_placements_and_an_older_plan_checks_in_world_coordinates(params, tmp_path):
    """A rolling map moves (same map id, a newer version, its origin whole tiles away): the planner's placement
    store, indexed by world lattice cells with room round the map, goes on, placing again only near the tiles the
    window newly covers and the cells it left, and plans as a planner that never saw the old window; a plan made
    before the move is checked after it at the same world positions."""
    from services.planner import plan_checks

    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(3.0, 0.0, 0.0), start=start, max_planning_time=1.0,
                          first_solution_only=True)
    world = World([ground(), box((1.6, 0.0, 0.05), (0.4, 1.6, 0.1))])
    terrain = rasterize(world, 0.02, (-2.56, 5.12), (-2.56, 2.56))  # 64-cell tiles of 1.28 m
    planner = Planner(cache_dir=tmp_path)
    planner.load(params["default"])
    before = planner.plan(req, terrain)
    assert before.ok and any(s.foot.pose.z > 0.09 for s in before.plan.steps)  # over the block

    moved = terrain.copy()
    assert moved.move((-1.28, -1.28))  # one tile ahead and to the left: cells behind and to the right dropped
    assert moved.map_id == terrain.map_id and moved.version == terrain.version + 1
    after = planner.plan(req, moved)
    fresh = Planner(cache_dir=tmp_path)
    fresh.load(params["default"])
    reference = fresh.plan(req, moved)
    assert after.ok and reference.ok and steps_of(after) == steps_of(reference)
    assert 0 < after.stats["placements_computed"] < reference.stats["placements_computed"]
    assert after.stats["placements_reused"] > 0

    # the cells the window left are unknown now: what a placement saw there before is not kept
    gone = moved.copy()
    gone.move((0.0, -1.28))  # one tile on: the start's cells (x < 0) leave the window
    later = planner.plan(req, gone)
    fresh = Planner(cache_dir=tmp_path)
    fresh.load(params["default"])
    assert later.ok and steps_of(later) == steps_of(fresh.plan(req, gone))
    assert later.stats["placements_reused"] > 0

    check = plan_checks.update_plan(before.plan, moved, params["default"], ["3d", "validity"], planner=planner)
    assert check["valid"], check["messages"]
    assert [s.foot.pose.position.round(3).tolist() for s in check["plan"].steps] == \
        [s.foot.pose.position.round(3).tolist() for s in before.plan.steps]


def _flat_window_case(params, tmp_path):
    """Start and goal 2 m apart on flat ground in a map window, and a planner with the default set."""
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    goal = Feet.from_pose(Pose.from_xyz_rpy(2.0, 0.0, 0.0), 0.22)
    terrain = rasterize(World([ground()]), 0.02, (-2.56, 5.12), (-2.56, 2.56))
    planner = Planner(cache_dir=tmp_path)
    planner.load(params["default"])
    return start, goal, terrain, planner


def test_placements_of_cells_a_moved_window_left_are_placed_again(params, tmp_path):
    """Cells the window left are unknown to the map now: a placement kept from before the move would still call
    them known ground."""
    from services.planner.placement.store import PlacementCache, PlacementStore

    start, goal, terrain, planner = _flat_window_case(params, tmp_path)
    store = PlacementStore()
    x = np.array([-0.30, -0.25, 1.0, 1.5])
    y = np.array([0.0, 0.1, 0.0, 0.1])
    yaw = np.zeros(4)

    def place(t):
        env = planner.environment(start, goal, t, shared=True)  # the plugins plans use, as plan() does
        cache = PlacementCache(env.ctx, env.cache.model, store)
        ix, iy, ib, inside = env.ctx.lattice.snap(x, y, yaw)
        assert inside.all()
        cx, cy, _ = env.ctx.lattice.positions(ix, iy, ib)
        return cache.get(env.ctx.lattice.cell_key(ix, iy, ib), cx, cy, yaw), cache

    before, _ = place(terrain)
    assert before.valid.all()
    moved = terrain.copy()
    assert moved.move((0.0, -2.56))  # two tiles on: x < 0 leaves the window
    after, cache = place(moved)
    assert not after.valid[:2].any() and after.valid[2:].all()  # the cells that left: unknown, not kept as ground
    assert cache.reused == 2  # the cells well inside the window kept their placements


def _resident_mb(arrays) -> float:
    """MB of the pages of ``arrays``' mappings that are in memory (their Rss in /proc/self/smaps)."""
    from pathlib import Path
    spans = [(a.__array_interface__["data"][0], a.__array_interface__["data"][0] + a.nbytes) for a in arrays]
    total, current = 0, None
    for line in Path("/proc/self/smaps").read_text().splitlines():
        head = line.split()[0]
        if "-" in head and not head.endswith(":"):
            current = tuple(int(v, 16) for v in head.split("-"))
        elif head == "Rss:" and current is not None and any(lo < current[1] and current[0] < hi for lo, hi in spans):
            total += int(line.split()[1])
    return total / 1024.0


def test_a_rolling_window_gives_back_the_memory_of_the_placements_it_left(params, tmp_path):
    """The store keeps pages only for cells of the map's current window: what it placed behind the window before
    the window moved on costs no memory after (so a long walk's store stays the size of its window)."""
    from services.planner.placement.store import PlacementCache, PlacementStore

    start, goal, terrain, planner = _flat_window_case(params, tmp_path)
    store = PlacementStore()

    def place(t, x0, x1):
        """Every lattice state (all yaw bins) of x0 <= x < x1, |y| < 1 placed into the store."""
        env = planner.environment(start, goal, t, shared=True)
        cache = PlacementCache(env.ctx, env.cache.model, store)
        lat = env.ctx.lattice
        gx, gy, gb = np.meshgrid(np.arange(x0, x1, lat.cell), np.arange(-1.0, 1.0, lat.cell), np.arange(lat.bins),
                                 indexing="ij")
        ix, iy, ib, inside = lat.snap(gx.ravel(), gy.ravel(), gb.ravel() * lat.bin_size)
        assert inside.all()
        cx, cy, cyaw = lat.positions(ix, iy, ib)
        cache.get(lat.cell_key(ix, iy, ib), cx, cy, cyaw)
        return _resident_mb([store.placed, store.values])

    behind = place(terrain, -1.5, -0.3)
    assert behind > 4.0  # 60 x 100 cells x 32 bins of placements, 28 bytes each
    moved = terrain.copy()
    assert moved.move((0.0, -2.56))  # two tiles on: x < 0 leaves the window, the store goes on
    ahead = place(moved, 0.5, 1.7)
    assert store.placed.size and ahead < 1.3 * behind, (behind, ahead)  # not both blocks' pages


def _scanned(world, feet_x: list[float], seed: int = 3):
    """A map of ``world`` fused scan after scan from the feet at each x (one map id, a version per frame), and
    a function that fuses one more head scan into it (the live loop's small delta)."""
    from common.pluginlib.params import ParameterSet
    from common.sim import lidar
    from common.terrain.terrain_map import ElevationMap
    from services.terrain.pipeline import Pipeline
    from services.terrain.plugins import default_stages

    m = ElevationMap.empty(0.02, (-2.0, 6.0), (-2.5, 2.5))
    pipe = Pipeline(default_stages(ParameterSet("replan", {})))
    rng = np.random.default_rng(seed)
    frames = [(lidar.SpinningLidar(), 0), (lidar.SpinningLidar(), 1)] + [(c, 0) for c in lidar.head_cameras()]
    stamp = [0.0]

    def scan(x: float) -> None:
        pose = lidar.sensor_pose_for_feet(Feet.from_pose(Pose.from_xyz_rpy(x, 0.0, 0.0), 0.22))
        for sensor, rev in frames:
            pts, origin = lidar.scan(world, pose, sensor, rng, revolution=rev)
            stamp[0] += 0.1
            pipe.process(m, pts, origin, stamp[0], pose.yaw, footprint=sensor.footprint)
    for x in feet_x:
        scan(x)
    return m, scan


def test_a_replan_after_a_fused_scan_plans_as_a_planner_prepared_from_scratch(params, tmp_path):
    """The live case: the robot's planner planned on one version of a scanned map, one more head scan is fused
    (a new version: it rewrites the part of the map in view), and the next request is planned with what the
    planner kept (its placement store, invalidated where the scan changed cells, not rebuilt; step tables). Its
    plan is the one a planner that never saw the older version makes on the same map: same footholds, same cost."""
    from common.sim.worlds import make_world

    terrain, scan = _scanned(make_world("mixed"), [0.0, 0.6])
    planner = Planner(cache_dir=tmp_path)
    planner.load(params["default"])
    start = Feet.from_pose(Pose.from_xyz_rpy(0.6, 0.0, 0.0), 0.22)
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(2.0, 0.0, 0.0), start=start, start_foot="left",
                          max_planning_time=5.0, first_solution_only=True)
    assert planner.plan(req, terrain.copy()).ok
    store = planner.placements.placed
    for x in (0.8, 1.0):
        before = terrain.version
        scan(x)
        assert terrain.version > before and 0.0 < (terrain.cell_version > before).mean() < 1.0
        after = planner.plan(req, terrain.copy())
        fresh = Planner(cache_dir=tmp_path)
        fresh.load(params["default"])
        reference = fresh.plan(req, terrain.copy())
        assert after.ok and reference.ok
        assert steps_of(after) == steps_of(reference)
        assert [s.foot.pose.position.tolist() for s in after.plan.steps] == \
            [s.foot.pose.position.tolist() for s in reference.plan.steps]
        assert after.plan.cost == reference.plan.cost
    assert planner.placements.placed is store  # invalidated in place, not reset


def test_a_small_change_under_placed_cells_is_placed_again(params, tmp_path):
    """A 12 cm bump of a few cells appears (a newer map version, a fraction of one tile) exactly where the first
    plan put a foot. The cells the planner placed there before are placed again: its next plan keeps off the
    bump as a fresh planner's does, while the old plan's foothold now cuts into the terrain (the kept answer
    would be wrong)."""
    planner, req, terrain = flat_case(params, tmp_path, 2.0, 2.0)
    first = planner.plan(req, terrain)
    assert first.ok
    foot = first.plan.steps[len(first.plan.steps) // 2].foot
    changed = terrain.copy()
    r, c, _ = changed.cell_index(np.array([foot.pose.x]), np.array([foot.pose.y]))
    rows, cols = np.mgrid[int(r[0]) - 2:int(r[0]) + 3, int(c[0]) - 2:int(c[0]) + 3]
    changed.height[rows, cols] += 0.12
    changed.mark_cells_changed(rows.ravel(), cols.ravel())
    assert len(changed.changed_tiles(terrain.version)) == 1
    # the old foothold is no longer one: the terrain is 12 cm above its sole, and a sole set on the bump lacks support
    assert changed.heights_at([[foot.pose.x, foot.pose.y]])[0] - foot.pose.z > 0.1
    assert changed.align_feet([foot.pose.x], [foot.pose.y], [foot.pose.yaw]).support[0] < 0.85
    after = planner.plan(req, changed)
    fresh = Planner(cache_dir=tmp_path)
    fresh.load(params["default"])
    reference = fresh.plan(req, changed)
    assert after.ok and reference.ok
    assert steps_of(after) == steps_of(reference) != steps_of(first)
    assert after.stats["placements_reused"] > 0
    x0, y0 = changed.cell_centers(rows.min(), cols.min())
    x1, y1 = changed.cell_centers(rows.max(), cols.max())
    pos = np.array([s.foot.pose.position[:2] for s in after.plan.steps])
    assert not np.any((pos[:, 0] > x0 - 0.05) & (pos[:, 0] < x1 + 0.05) & (pos[:, 1] > y0 - 0.05)
                      & (pos[:, 1] < y1 + 0.05))
