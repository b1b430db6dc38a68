"""A ``footstep up --rerun save`` recording of a walk with the sensor scanning: bounded growth, terrain as tile meshes.

One run of 25 s of scanning (services, proxy, simulated sensor following the walking robot, plans and replans);
the rate counts the first burst of terrain tiles in a short run, so it overstates a longer run's steady growth.
"""
from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest
from rerun.chunk import RrdReader

from tests.rerun.walk_recording import measure

MAX_MB_PER_MIN = 5.0


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return measure(seconds=25.0, scenario="flat", speed=1.0, workdir=str(tmp_path_factory.mktemp("growth")))


def test_the_recording_grows_by_at_most_5_mb_per_minute(run):
    assert run["end_x"] > 1.5, "the robot (and the sensor on it) should have walked"
    assert run["mb_per_min"] <= MAX_MB_PER_MIN, run["chunks"]
    assert run["raw_mb_per_min"] <= MAX_MB_PER_MIN, run["raw_samples"]


def test_the_terrain_is_tile_meshes_updated_tile_by_tile(run):
    rows: dict[str, list[int]] = defaultdict(list)
    for c in RrdReader(run["recording"]).stream().to_chunks():
        if not c.entity_path.startswith("/world/terrain"):
            continue
        rb = c.to_record_batch()
        assert not any(n.startswith("Points3D:") for n in rb.schema.names), "terrain logged as points"
        if "Mesh3D:vertex_positions" in rb.schema.names:
            rows[c.entity_path] += rb.column("time").cast("int64").to_pylist()
            pos = rb.column("Mesh3D:vertex_positions")[0].values.flatten().to_numpy().reshape(-1, 3)
            assert np.isfinite(pos).all() and np.abs(pos[:, 2]).max() < 0.2  # the flat world's ground
    assert len(rows) >= 6, sorted(rows)
    assert all(p.startswith("/world/terrain/tiles/r") for p in rows)
    assert any(len(t) >= 2 for t in rows.values()), "no tile was ever updated"
    # logged tile by tile: no flush carries every tile, and tiles come at different times as the robot walks
    per_second: dict[int, set[str]] = defaultdict(set)
    for path, times in rows.items():
        for t in times:
            per_second[t // 1_000_000_000].add(path)
    assert max(len(s) for s in per_second.values()) < len(rows)
    assert len(per_second) >= 5


def test_one_wall_clock_timeline_and_plan_and_step_sequences(run):
    timelines = set()
    for c in RrdReader(run["recording"]).stream().to_chunks():
        timelines |= set(c.timeline_names)
        assert c.is_static or "time" in c.timeline_names, f"{c.entity_path} is logged without the wall clock"
    assert timelines == {"time", "plan", "step"}
