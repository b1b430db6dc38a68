"""Contact areas: every step carries the supported part of its sole (foot frame, counter-clockwise), from the
contact samples the terrain model judges support with, and a support fraction to match."""
from __future__ import annotations

import numpy as np
import pytest

from common.model.messages import Pose, StepPlanRequest
from common.sim.worlds import World, box, ground, rasterize
from common.terrain.support_polygon import contact_polygon, polygon_area, whole_sole
from services.planner import plan_checks

SOLE = (0.26, 0.14)
EDGE_X = 1.0  # a platform (top z 0) ends here; the ground beyond lies 0.5 m lower


@pytest.fixture(scope="module")
def ledge():
    world = World([ground(-0.5), box((EDGE_X - 2.5, 0.0, -0.25), (5.0, 4.0, 0.5))])
    return rasterize(world, 0.02, (-1.5, 2.5), (-1.5, 1.5))


def test_a_fully_supported_step_gets_the_whole_sole(planner, flat_map, start_feet):
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(2.0, 0.0, 0.0), start=start_feet), flat_map)
    assert res.ok
    for s in res.plan.steps:
        assert s.support == pytest.approx(1.0)
        assert sorted(map(tuple, s.support_polygon)) == sorted(map(tuple, whole_sole(*SOLE)))
        assert polygon_area(s.support_polygon) == pytest.approx(SOLE[0] * SOLE[1])  # counter-clockwise: > 0
        assert len(s.data["contact_hull"]) == 4
    assert res.plan.to_dict()["steps"][0]["support_polygon"] == res.plan.steps[0].support_polygon


def _moved(planner, params, terrain, plan, x: float, y: float, yaw: float):
    s = plan.steps[2]
    out = plan_checks.edit_step(plan, s.index, Pose.from_xyz_rpy(x, y, 0.0, yaw=yaw), terrain, params["default"],
                                planner=planner)
    return out["step"]


@pytest.fixture
def ledge_plan(planner, ledge, start_feet):
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(0.6, 0.0, 0.0), start=start_feet), ledge)
    assert res.ok and len(res.plan.steps) >= 3
    return res.plan


def test_a_foothold_half_over_an_edge_gets_half_the_sole(planner, params, ledge, ledge_plan):
    s = ledge_plan.steps[2]
    step = _moved(planner, params, ledge, ledge_plan, EDGE_X - 0.01, s.foot.pose.y, 0.0)  # the toe half overhangs
    poly = np.array(step.support_polygon)
    area = polygon_area(step.support_polygon) / (SOLE[0] * SOLE[1])
    assert step.support == pytest.approx(0.5, abs=0.1)
    assert area == pytest.approx(step.support, abs=0.1)
    assert poly[:, 0].max() == pytest.approx(0.0, abs=0.03)  # the rear half, up to the edge 1 cm ahead of centre
    assert poly[:, 0].min() == pytest.approx(-0.13) and np.ptp(poly[:, 1]) == pytest.approx(0.14)
    assert not step.valid  # below minimal support: the edit is reported invalid


def test_the_polygon_is_in_the_foot_frame(planner, params, ledge, ledge_plan):
    s = ledge_plan.steps[2]
    # facing +y across the edge: the platform (x < 1) is on the foot's left, y > 0 in its frame
    step = _moved(planner, params, ledge, ledge_plan, EDGE_X - 0.01, s.foot.pose.y, np.pi / 2)
    poly = np.array(step.support_polygon)
    assert poly[:, 1].min() == pytest.approx(0.0, abs=0.03) and poly[:, 1].max() == pytest.approx(0.07)
    assert np.ptp(poly[:, 0]) == pytest.approx(0.26)
    assert polygon_area(step.support_polygon) / (SOLE[0] * SOLE[1]) == pytest.approx(step.support, abs=0.1)


def test_contact_polygon_is_the_hull_of_the_supported_cells():
    c = np.zeros((6, 4), bool)
    assert contact_polygon(c, *SOLE) == []
    c[:, :2] = True  # the right half (v < 0)
    poly = np.array(contact_polygon(c, *SOLE))
    assert polygon_area(poly.tolist()) == pytest.approx(0.5 * SOLE[0] * SOLE[1])
    assert poly[:, 1].max() == pytest.approx(0.0) and poly[:, 1].min() == pytest.approx(-0.07)
    c[:] = False
    c[0, 0] = c[5, 3] = True  # two opposite corner cells: their hull spans the sole's diagonal band
    poly = contact_polygon(c, *SOLE)
    assert len(poly) == 6 and polygon_area(poly) > 0
    assert contact_polygon(np.ones((6, 4), bool), *SOLE) == whole_sole(*SOLE)


def test_the_planner_keeps_each_contact_patterns_hull_and_hands_out_fresh_lists():
    """``terrain_model.support_polygon`` (each pattern's hull worked out once) gives ``contact_polygon``'s answer
    for random contact grids of both sample sizes, and a caller editing its polygon leaves the next one intact."""
    from services.planner.plugins.terrain_model import support_polygon
    rng = np.random.default_rng(28)
    for shape in ((6, 4), (12, 8)):
        for share in (0.2, 0.6, 0.95, 1.0, 0.0):
            for _ in range(20):
                c = rng.random(shape) < share
                want = contact_polygon(c, *SOLE)
                assert support_polygon(c, *SOLE) == want
                got = support_polygon(c, *SOLE)
                if got:
                    got[0][0] = 99.0
                    got.append([0.0, 0.0])
                assert support_polygon(c, *SOLE) == want
