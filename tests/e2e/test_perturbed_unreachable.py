"""A walk toward a goal inside a closed pen, in one process over the real planner and step executor: the robot
stops at the nearest stance before the pen and says why, at once rather than after a minute of waiting."""
from __future__ import annotations

import time

from common.model.messages import Pose
from common.sim.worlds import make_world, rasterize
from common.walking.navigation_link import NavigationSettings
from common.walking.walk_driver import Navigator
from services.planner.verdicts.goal_check import check_goals
from tests.step_control import test_navigation_loop
from tests.step_control.test_navigation_loop import InProcessLink


class DiagnosingLink(InProcessLink):
    """The in-process link over the pen world, answering the goal check as ``zenoh_link`` does (reason word,
    final, ``diagnose``)."""

    def __init__(self, speed: float):
        super().__init__(speed)
        self.world = rasterize(make_world("pen_goal"), 0.02, (-1.0, 6.0), (-1.5, 1.5))

    def check_goals(self, start, goals, mode, diagnose: bool = False):
        with self.lock:
            terrain = self._map()
        return [(v.ok, v.reason, v.reason_code, v.final)
                for v in check_goals(self.planner, terrain, start, goals, mode, connected=True, diagnose=diagnose)]


def test_a_goal_in_a_closed_pen_is_given_up_at_the_nearest_stance_saying_why(monkeypatch):
    monkeypatch.setattr(test_navigation_loop, "SIGHT", 2.6)  # from before the pen, its far wall is mapped too
    link = DiagnosingLink(speed=0.2)
    lines: list[str] = []
    try:
        t0 = time.monotonic()
        rep = Navigator(link, NavigationSettings(timeout=120), say=lines.append).walk_to(Pose.from_xyz_rpy(3.0, 0, 0))
        took = time.monotonic() - t0
    finally:
        link.close()
    text = "\n".join(lines)
    assert not rep.reached and rep.unreachable == "ENCLOSED", text
    assert "the goal cannot be reached (ENCLOSED): the goal is enclosed" in text, text
    feet = link.ex.feet().center()
    assert 1.6 < feet.x < 2.2 and abs(feet.y) < 0.2, (feet.x, feet.y, text)  # before the wall at 2.25
    assert took < 30.0 and rep.walks == 1, (took, text)  # was two more walks and a minute of waiting
