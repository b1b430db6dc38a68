"""Shared fixtures: the atlas parameter sets, a loaded planner, and maps of the scenarios built from simulated scans."""
from __future__ import annotations

import numpy as np
import pytest

from common.model.messages import Feet, Pose
from common.pluginlib.config import parameter_sets
from common.sim.worlds import TABLE_I, make_world, rasterize

SCENARIOS = ("flat", "pitch_ramp", "chevron_hurdle", "mixed")


def scan_poses(world) -> list[tuple[float, float, float, float]]:
    """Sensor stops every 1.5 m along the course (x, y, yaw, ground z), as a robot that walked it would have (as
    ``benchmarks/planning.py`` scans: Table I courses straight ahead, the others along their route)."""
    if world.name not in TABLE_I:
        return world.scan_stops(1.5)
    gx = world.goal[0]
    xs = np.arange(0.0, gx + 0.01, 1.5)
    return [(float(x), 0.0, 0.0, float(world.height(np.array([x]), np.array([0.0]))[0])) for x in xs]


@pytest.fixture(scope="session")
def params():
    return parameter_sets()


@pytest.fixture
def planner(params):
    from services.planner.planner import Planner
    p = Planner()
    p.load(params["default"])
    return p


@pytest.fixture
def start_feet() -> Feet:
    return Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)


@pytest.fixture(scope="session")
def scanned_maps():
    """ElevationMaps of every scenario fused from simulated lidar and depth scans (built once per session)."""
    from services.terrain.build import build_map_from_scans
    cache = {}

    def get(name: str):
        if name not in cache:
            w = make_world(name)
            cache[name] = (w, build_map_from_scans(w, scan_poses(w)))
        return cache[name]
    return get


@pytest.fixture(scope="session")
def flat_map():
    return rasterize(make_world("flat"), 0.02, (-1.5, 4.5), (-2.0, 2.0))
