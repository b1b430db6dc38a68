"""Simulation helpers: synthetic worlds with exact ground truth and simulated range sensors."""
from common.sim.worlds import World, make_world, rasterize  # noqa: F401
