"""Slopes of maps fused from simulated scans, on every ramp of the shipped worlds, against the exact world.

Truth per cell (services.terrain.build.slope_errors): the slope of the facet under the cell centre; within
10 cm of a crest or a toe, anything between the two facets' slopes (either one, or a blend; never steeper
than the steeper one), with the 2 deg tolerance on top. A map whose crest reads a slope the course does not
have makes the planner refuse steps there (issue 22: 20.6 deg read on the 15 deg ramp of `mixed`).
"""
import numpy as np
import pytest

from common.pluginlib.config import parameter_sets
from common.sim.worlds import SCENARIOS, make_world
from services.terrain.build import build_map_from_scans, slope_errors, slope_report

RAMP_WORLDS = [n for n in SCENARIOS if any(p.name == "ramp" for p in make_world(n).parts)]
TOLERANCE = 2.0  # deg


@pytest.fixture(scope="module")
def walked():
    """Maps of each ramp world scanned every 1.5 m along the course, as a robot that walked it (and the
    planner tests and benchmarks) would have."""
    cache = {}

    def get(name: str, variant: str = "terrain"):
        if (name, variant) not in cache:
            w = make_world(name)
            params = {"terrain/sim/artefacts": 0.02} if variant == "artefacts" else parameter_sets()[variant]
            cache[name, variant] = (w, build_map_from_scans(w, _near_ramps(w, w.scan_stops(1.5)), params))
        return cache[name, variant]
    return get


def _near_ramps(world, stops: list, radius: float = 4.0) -> list:
    """The scan stops within ``radius`` of a ramp: a long course (long_trail) needs only the stretch by its ramp."""
    centres = np.array([p.bound[0][:2] for p in world.parts if p.name == "ramp"])
    return [s for s in stops if np.hypot(*(centres - np.asarray(s[:2])).T).min() <= radius]


def _assert_within(report: dict, where: str) -> None:
    assert report["transition"]["cells"] > 300 and report["slope"]["cells"] > 1000, (where, report)
    for group, row in report.items():
        assert row["max"] <= TOLERANCE, (where, group, row)
        assert row["unpinned"] <= 0.01 * row["cells"], (where, group, row)


def test_every_shipped_world_with_a_ramp_is_checked():
    assert {"pitch_ramp", "mixed"} <= set(RAMP_WORLDS)


@pytest.mark.parametrize("name", RAMP_WORLDS)
def test_ramp_crests_read_within_two_degrees_of_the_truth(walked, name):
    w, m = walked(name)
    _assert_within(slope_report(w, m), name)


@pytest.mark.parametrize("variant", ["terrain_coarse", "artefacts"])
def test_crests_hold_with_the_coarse_set_and_with_sensor_artefacts(walked, variant):
    w, m = walked("mixed", variant)
    _assert_within(slope_report(w, m), f"mixed {variant}")


def test_the_first_view_of_mixed_reads_no_slope_the_course_does_not_have():
    """From the start pose only (what the demo's first plan sees): the far side of the ramp is scan lines at
    grazing incidence. Nothing reads steeper than the course; a cell whose slope no window pins has none."""
    w = make_world("mixed")
    m = build_map_from_scans(w, [(0.0, 0.0, 0.0)])
    e = slope_errors(w, m)
    evaluated = np.isfinite(e["error"])
    assert evaluated.sum() > 5000
    assert np.mean(e["error"][evaluated] <= TOLERANCE) >= 0.99
    tilt = np.degrees(np.arccos(np.clip(m.normal[..., 2], -1.0, 1.0)))[evaluated]
    assert tilt.max() <= 15.0 + TOLERANCE
    assert e["unpinned"].sum() <= 0.02 * (e["kind"] > 0).sum()
