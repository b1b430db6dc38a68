"""Where a sole could stand, by the share of its samples the map knows: the guide's foothold cells."""
from __future__ import annotations

import numpy as np

from common.terrain.terrain_map import ElevationMap
from services.planner.heuristic.footholds import could_stand

FOOT = (0.26, 0.14)


def _map(known: np.ndarray) -> ElevationMap:
    m = ElevationMap.empty(0.02, (0.0, known.shape[1] * 0.02), (0.0, known.shape[0] * 0.02))
    m.height[:] = np.where(known, 0.0, np.nan)
    return m


def test_stripes_are_no_foothold_but_a_stone_or_a_holed_floor_is():
    h, w = 100, 100
    cols = np.arange(w)[None, :].repeat(h, 0)
    rows = np.arange(h)[:, None].repeat(w, 1)
    x = np.array([1.01])
    y = np.array([1.01])
    stripes = _map(cols % 12 < 3)  # 6 cm seen of every 24 cm, as scans at range leave
    assert not could_stand(stripes, x, y, FOOT, 0.25)[0]
    stone = _map((np.abs(cols - 50) < 8) & (np.abs(rows - 50) < 6))  # 0.32 x 0.22 m, nothing round it
    assert could_stand(stone, x, y, FOOT, 0.25)[0]
    holed = _map((rows * 7 + cols * 3) % 10 != 0)  # one cell in ten missing
    assert could_stand(holed, x, y, FOOT, 0.25)[0]
    assert not could_stand(holed, np.array([5.0]), y, FOOT, 0.25)[0]  # off the map


def test_a_narrow_strip_fits_a_sole_only_along_it():
    h, w = 100, 100
    rows = np.arange(h)[:, None].repeat(w, 1)
    strip = _map(np.abs(rows - 50) < 5)  # 0.18 m wide along x: a sole fits along it, not across
    assert could_stand(strip, np.array([1.01]), np.array([1.01]), FOOT, 0.25)[0]
    assert could_stand(strip, np.array([1.01]), np.array([1.01]), FOOT, 0.0)[0]
    narrow = _map(np.abs(rows - 50) < 2)  # 0.06 m: not even along it, at most 1/4 of the sole unknown
    assert not could_stand(narrow, np.array([1.01]), np.array([1.01]), FOOT, 0.25)[0]
    assert could_stand(narrow, np.array([1.01]), np.array([1.01]), FOOT, 0.5)[0]


def test_compiled_could_stand_matches_its_numpy_reference():
    """Random known patches, stripes and holes, points round and past the map, several unknown shares: the
    compiled early-exit search over headings gives exactly what counting every sample does."""
    from services.planner.heuristic.footholds import could_stand_reference
    rng = np.random.default_rng(5)
    h, w = 120, 140
    rows, cols = np.mgrid[0:h, 0:w]
    blobs = np.zeros((h, w))
    for _ in range(12):
        r, c, s = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(3, 15)
        blobs += np.exp(-((rows - r) ** 2 + (cols - c) ** 2) / (2 * s * s))
    known = (blobs > 0.3) & (rng.random((h, w)) > 0.08) & (cols % 17 > 2)
    m = _map(known)
    n = 4000
    x, y = rng.uniform(-0.2, w * 0.02 + 0.2, n), rng.uniform(-0.2, h * 0.02 + 0.2, n)
    for max_unknown, samples, headings in ((0.25, (6, 4), 16), (0.0, (6, 4), 16), (0.5, (4, 3), 8),
                                           (1.0, (3, 2), 4)):
        got = could_stand(m, x, y, FOOT, max_unknown, samples, headings)
        want = could_stand_reference(m, x, y, FOOT, max_unknown, samples, headings)
        np.testing.assert_array_equal(got, want)
        assert max_unknown == 1.0 or (want.any() and not want.all())  # both answers occur
