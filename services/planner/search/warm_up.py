"""Compile (or load from numba's cache) every kernel the searches call, once per process."""
from __future__ import annotations

import numpy as np

from services.planner.heuristic import body_path_kernel
from services.planner.heuristic.footholds_kernel import samples_fit
from services.planner.heuristic.guide_kernel import guide
from services.planner.plugins.collision_kernel import NO_EXCLUSION, box_clear
from services.planner.plugins.informed_heuristic_kernel import admissible
from services.planner.plugins.swing_kernel import sole_tops, swept_bound, swept_within

_WARM = False


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel once, so no plan pays for it."""
    global _WARM
    if _WARM:
        return
    one, z2 = np.zeros(1), np.zeros((1, 1))
    admissible(one, one, one, 0, 0.0, 0.0, 0.0, True, np.zeros((2, 3)), 0.05, 0.1, np.ones(4), np.full(3, 0.8), True,
               np.zeros(8, np.uint8), np.concatenate([[2.0, 0.0, 0.04, 1.0, 0.05, 0.1, 0.4, 0.4, 1.0, 1.0],
                                                      np.zeros(26)]), True, z2, z2, np.array([0.0, 0.0, 0.1]), 1000.0)
    guide(one, one, one, 0.0, 0.0, 0.0, z2, z2, True, 0.0, 0.0, 0.1, 0.0, 0.0, True, np.ones(10))
    g1 = np.zeros((1, 1), np.float32)
    swept_within(g1, g1, 0.0, 0.0, 0.02, 0.03, 0.1, 0.26, 0.14, 0.0, 0.0, 0.0, one, one, one, one)
    swept_bound(g1, 0.0, 0.0, 0.02, 0.03, 0.1, 0.26, 0.14, 0.0, 0.0, 0.0, one, one, one)
    sole_tops(g1, 0.0, 0.0, 0.02, 0.03, 0.26, 0.14, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0)
    box_clear(np.zeros((3, 3)), np.zeros((2, 2)), np.zeros((2, 2)), 1, 50.0, 0.0, 0.0, one, one, one, one, one, one,
              NO_EXCLUSION)
    from common.terrain.terrain_map import ElevationMap
    small = ElevationMap.empty(0.02, (0.0, 0.2), (0.0, 0.2))
    small.align_feet([0.1], [0.1], [0.0])  # the sole placement kernel
    samples_fit(small.sole_buffers(), one, one, z2, z2, 1)
    from services.planner.core.state import Lattice
    Lattice.covering(0.02, 32, (0.0, 0.2), (0.0, 0.2)).snap_unique(one, one, one)
    from services.planner.placement import store_kernels as pk
    keys, values, placed = np.zeros(1, np.int64), np.zeros((1, 6), np.float32), np.zeros(1, np.int32)
    pk.lookup(keys, 1, 1, 0, 0, 1, placed, np.ones(1, np.int32))
    pk.put(values, placed, keys, np.int32(1), one, np.ones(1, np.bool_), one, one, one, one, one)
    pk.gather(values, keys)
    pk.invalidate(np.ones((2, 2), np.int32), np.zeros((1, 2), np.int64), np.zeros((2, 2), np.int32), 2, 2, 0, 64, 0.0,
                  0.0, 0.02, 0.1, 0.02, 0, 0, np.int32(2))
    from services.planner.heuristic import grid_distance_kernel as gd
    gd.band_distances(np.ones((2, 2), np.bool_), np.zeros((2, 2)), np.zeros((2, 2)), np.ones((1, 2), np.int64),
                      one, 0.4, np.zeros(1, np.int64))
    gd.guide_distances(np.zeros((2, 2)), np.zeros((2, 2)), np.ones((2, 2), np.bool_), np.ones((2, 2)),
                       np.ones((1, 2), np.int64), one, np.zeros((1, 1, 2), np.int64), np.zeros(1, np.int64), 0.2, 0.3,
                       np.zeros(2, np.int64))
    from services.planner.heuristic import block_kernel
    block_kernel.block_reach_max(g1, 2)
    block_kernel.block_reach_max(np.zeros((1, 1)), 2)
    block_kernel.height_bands(small.height, 0, 0, 2, 2, 3, 0.02)
    gd.carrot_ahead(np.zeros(1), np.full(1, -9999, np.int64), 0.5, np.zeros(1, np.int64))
    cost = np.ones((2, 2))
    _, g, _, _, _ = body_path_kernel.astar(cost, np.zeros((2, 2)), 0.2, 0, 3, 0.1, 1.0, 10)
    body_path_kernel.shortcut(cost, np.zeros((2, 2)), 0.2, np.array([0, 1], np.int64), np.array([0, 1], np.int64),
                              g[[0, 3]], 0.1, 8)
    body_path_kernel.block_stats(small.height, small.normal[:, :, 2], 0, 0, 5, 2, 2, 0.2)
    _WARM = True
