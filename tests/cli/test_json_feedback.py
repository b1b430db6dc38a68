"""A JSON-only Zenoh client (no msgpack anywhere) plans, walks and follows both feedback streams."""
from __future__ import annotations

import json
import threading
import time

from common.model.messages import Feet, Pose
from common.model.schemas import validator
from tests.cli.conftest import NS


def test_a_query_without_payload_says_format_json_in_its_selector(stack):
    for key in ("planner/status", "params/sets/*", "info/planner"):
        replies = list(stack.session.get(f"{NS}/{key}?format=json", timeout=5))
        assert replies and all(r.ok is not None for r in replies), key
        for r in replies:
            assert "json" in str(r.ok.encoding)
            json.loads(r.ok.payload.to_string())


def test_json_client_follows_planner_and_step_control_feedback(stack):
    session = stack.session
    got: dict[str, list] = {"planner": [], "step_control": [], "feet": []}
    done = threading.Event()
    ours: dict = {}

    def collect(name):
        def on(sample):
            assert "json" in str(sample.encoding)
            msg = json.loads(sample.payload.to_string())  # plain JSON, nothing else needed
            got[name].append(msg)
            if name == "step_control" and msg.get("state") == "FINISHED" and msg.get("walk_id") == ours.get("walk"):
                done.set()
        return on

    subs = [session.declare_subscriber(f"{NS}/planner/feedback/json", collect("planner")),
            session.declare_subscriber(f"{NS}/step_control/feedback/json", collect("step_control")),
            session.declare_subscriber(f"{NS}/robot/feet/json", collect("feet"))]
    try:
        time.sleep(0.5)  # let the services see the new subscribers
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:  # the previous test's walk may still be ending
            state = json.loads(next(iter(session.get(f"{NS}/step_control/command",
                                                     payload=json.dumps({"command": "status"}),
                                                     timeout=5))).ok.payload.to_string())["state"]
            if state in ("READY", "FINISHED", "FAILED"):
                break
            time.sleep(0.1)
        feet = got["feet"][-1] if got["feet"] else None
        assert feet is not None, "robot/feet/json never came"
        start = Feet.from_dict(feet)
        goal = Pose.from_xyz_rpy(start.left.pose.x + 1.0, 0.0, 0.0)
        body = json.dumps({"id": "json-client", "goal": goal.to_dict(), "mode": "2d", "max_planning_time": 2.0})
        reply = next(iter(session.get(f"{NS}/planner/plan", payload=body, timeout=15)))
        assert reply.ok is not None, reply.err.payload.to_string()
        plan = json.loads(reply.ok.payload.to_string())["plan"]
        reply = next(iter(session.get(f"{NS}/step_control/execute", payload=json.dumps({"plan": plan}), timeout=10)))
        assert reply.ok is not None, reply.err.payload.to_string()
        walk_id = ours["walk"] = json.loads(reply.ok.payload.to_string())["walk_id"]
        assert done.wait(30), got["step_control"][-3:]
    finally:
        for s in subs:
            s.undeclare()
    mine = [m for m in got["planner"] if m["id"] == "json-client"]
    assert any(m.get("done") and m.get("ok") for m in mine), mine
    walk = [m for m in got["step_control"] if m["walk_id"] == walk_id]
    assert walk[-1]["state"] == "FINISHED" and walk[-1]["last_performed"] == plan["steps"][-1]["index"]
    for name, schema in (("planner", "planner_feedback"), ("step_control", "step_control_feedback"),
                         ("feet", "feet")):
        v = validator(schema)
        for msg in got[name]:
            v.validate(msg)
