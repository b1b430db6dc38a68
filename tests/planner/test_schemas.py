"""The request and result schemas accept what the planner produces and reject malformed requests."""
from __future__ import annotations

import copy
import json

import pytest
from jsonschema import Draft202012Validator

from common.model.errors import ServiceError
from common.model.messages import Feet, Pose, StepPlanRequest
from common.model.schemas import validate, validator


@pytest.mark.parametrize("name", ["step_plan_request", "step_plan_result", "body_path_request", "body_path_result"])
def test_schema_is_valid_and_its_examples_validate(name):
    schema = json.load(open(f"schemas/{name}.json"))
    Draft202012Validator.check_schema(schema)
    assert schema["examples"]
    for ex in schema["examples"]:
        validator(name).validate(ex)


def test_request_forms_accepted_and_bad_ones_rejected(start_feet):
    v = validator("step_plan_request")
    feet_goal = StepPlanRequest(goal=Feet.from_pose(Pose.from_xyz_rpy(2, 0, 0), 0.22), start=start_feet).to_dict()
    pose_goal = StepPlanRequest(goal=Pose.from_xyz_rpy(2, 0, 0), parameter_set="rtr",
                                goal_tolerance={"xy": 0.1}).to_dict()
    v.validate(feet_goal)
    v.validate(pose_goal)
    assert StepPlanRequest.from_dict(pose_goal).goal.x == 2
    for broken in ({"start": feet_goal["start"]}, {**pose_goal, "mode": "4d"}, {**pose_goal, "start_foot": "both"},
                   {**pose_goal, "max_planning_time": -1}, {**pose_goal, "max_stepz": 3},
                   {**pose_goal, "goal": {"position": [1, 2]}}):
        assert not v.is_valid(broken), broken
    for nan in ({**pose_goal, "max_planning_time": float("nan")}, {**pose_goal, "goal_tolerance": {"xy": float("inf")}}):
        with pytest.raises(ServiceError):
            validate("step_plan_request", nan)
    no_leg = copy.deepcopy(feet_goal)
    del no_leg["goal"]["left"]["pose"]["position"]
    assert not v.is_valid(no_leg)


def test_body_path_replies_validate(planner, flat_map):
    from services.planner import route
    v = validator("body_path_result")
    for goal in (Pose.from_xyz_rpy(3.0, 1.0, 0.0), Pose.from_xyz_rpy(9.0, 0.0, 0.0)):
        req = {"id": "b", "start": Pose().to_dict(), "goal": goal.to_dict(), "waypoints": [Pose.from_xyz_rpy(1, 1, 0).to_dict()]}
        validator("body_path_request").validate(req)
        v.validate(json.loads(json.dumps(route.body_path_reply(req, planner, flat_map, None))))


def test_planner_results_validate(planner, flat_map, start_feet):
    v = validator("step_plan_result")
    ok = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(1.5, 0, 0), start=start_feet), flat_map)
    bad = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(9, 0, 0), start=start_feet), flat_map)
    for r in (ok, bad):
        d = json.loads(json.dumps(r.to_dict(), default=lambda o: o.tolist()))
        v.validate(d)
