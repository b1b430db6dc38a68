"""Which sub-goals a plan tries first: the straight line's for a near goal, the body path's for a far one.

On long_trail the straight line to the goal 15 m off pulled the robot against the corridor's wall before the
first corner, where no first step was free of it; following the body path from the start went round the corner."""
from common.model.messages import Feet, Pose
from common.walking.goal_choice import tries
from common.walking.navigation_link import NavigationSettings


class AcceptAll:
    """A goal check that accepts every stance."""

    def check_goals(self, start, goals, mode, diagnose=False):
        return [(True, "", "", True)] * len(goals)


def _order(goal_x: float) -> list[str]:
    cfg = NavigationSettings(body_path_first=8.0)
    stance = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.2)
    goal = Pose.from_xyz_rpy(goal_x, 4.0, 0.0)
    line = [(Pose.from_xyz_rpy(2.0, 0.2, 0.0), False)]
    route = [Pose.from_xyz_rpy(x, 0.0, 0.0) for x in (0.0, 1.0, 2.0, 3.0)] + [goal]
    return ["line" if t is line[0][0] else "path" for t, _ in tries(AcceptAll(), cfg, line, stance, goal, route, None)]


def test_a_far_goal_tries_the_body_path_before_the_straight_line():
    order = _order(15.0)
    assert order[0] == "path" and order[-1] == "line", order


def test_a_near_goal_tries_the_straight_line_first():
    order = _order(5.0)
    assert order[0] == "line" and "path" in order, order


def test_leaving_a_dead_end_the_straight_lines_stances_back_inside_it_are_not_tried():
    """The robot walks back out of a dead end along its body path; the straight line to the goal behind the dead
    end's wall runs back into it, nearer the goal as the crow flies but behind the robot along the path."""
    cfg = NavigationSettings(body_path_first=8.0)
    stance = Feet.from_pose(Pose.from_xyz_rpy(24.0, 8.0, 0.0, yaw=3.14), 0.2)
    goal = Pose.from_xyz_rpy(30.0, 4.0, 0.0)
    route = [Pose.from_xyz_rpy(x, y, 0.0) for x, y in ((24.0, 8.0), (20.0, 8.0), (20.0, 0.0), (30.0, 0.0))] + [goal]
    inside = (Pose.from_xyz_rpy(26.5, 6.3, 0.0), False)
    ahead = (Pose.from_xyz_rpy(21.0, 8.0, 0.0), False)
    got = [id(t) for t, _ in tries(AcceptAll(), cfg, [inside, ahead, (goal, True)], stance, goal, route, None)]
    assert id(inside[0]) not in got and id(ahead[0]) in got and id(goal) in got, got
    plan_goal = Pose.from_xyz_rpy(20.5, 8.0, 0.0)
    got = [id(t) for t, _ in tries(AcceptAll(), cfg, [ahead], stance, goal, route, plan_goal)]
    assert id(ahead[0]) not in got, "no farther along the path than the plan's own goal"


def test_a_straight_line_stance_far_off_the_body_path_is_not_tried():
    """Cutting the corner towards a goal round it, the straight line's stance stands 0.79 m off the corridor's
    centre, 0.21 m from a wall the map has not shown yet: its plan is refused as soon as the wall is seen."""
    cfg = NavigationSettings(body_path_first=8.0)
    stance = Feet.from_pose(Pose.from_xyz_rpy(24.8, 0.0, 0.0), 0.2)
    goal = Pose.from_xyz_rpy(30.0, 4.0, 0.0)
    route = [Pose.from_xyz_rpy(x, y, 0.0) for x, y in ((24.8, 0.0), (30.0, 0.0))] + [goal]
    cut = (Pose.from_xyz_rpy(25.78, 0.79, 0.0), False)
    near = (Pose.from_xyz_rpy(25.9, 0.2, 0.0), False)
    got = [id(t) for t, _ in tries(AcceptAll(), cfg, [cut, near, (goal, True)], stance, goal, route, None)]
    assert id(cut[0]) not in got and id(near[0]) in got and id(goal) in got, got
