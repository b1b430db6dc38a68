"""Each client mistake of the issue's finding 2 gets INVALID_REQUEST with the field's path, not INTERNAL."""
import copy

import pytest

from common.model.errors import ErrorCode, ServiceError
from tests.reliability.payloads import plan_request, small_plan, with_position
from tests.reliability.services_inproc import build_services, close_services

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def services(tmp_path_factory):
    s = build_services(tmp_path_factory.mktemp("findings"))
    yield s
    close_services(s)


def refused(svc, suffix, req=None, payload=None, encoding=None) -> ServiceError:
    with pytest.raises(ServiceError) as e:
        svc.call(suffix, req, payload=payload, encoding=encoding)
    return e.value


def test_deep_json_on_every_queryable(services):
    for _name, s in services.items():
        for suffix in s.svc._handlers:
            if suffix in ("terrain/save", "terrain/load"):
                continue
            err = refused(s.svc, suffix, payload=b"[" * 50000, encoding="application/json")
            assert err.code == ErrorCode.INVALID_REQUEST and "nests deeper" in err.message, (suffix, err)


def test_start_far_away_is_invalid_request(services):
    req = plan_request()
    req["start"]["left"]["pose"]["position"] = [0, -1e307, 0]
    err = refused(services["planner"].svc, "planner/plan", req)
    assert err.code == ErrorCode.INVALID_REQUEST and err.path == "/start/left/pose/position/1"


def test_update_plan_with_a_huge_coordinate_is_invalid_request(services):
    err = refused(services["planner"].svc, "planner/update_plan", {"plan": with_position(small_plan(), [0, 1e308, 0])})
    assert err.code == ErrorCode.INVALID_REQUEST and err.path == "/plan/steps/0/foot/pose/position/1"


def test_edit_step_of_a_plan_without_start_is_invalid_request(services):
    plan = small_plan()
    del plan["start"]
    err = refused(services["planner"].svc, "planner/edit_step",
                  {"plan": plan, "index": 0, "pose": plan["steps"][0]["foot"]["pose"]})
    assert err.code == ErrorCode.INVALID_REQUEST and err.path == "/plan/start"


@pytest.mark.parametrize("suffix,req,path", [
    ("planner/edit_step", {"plan": small_plan(), "index": 2 ** 62, "pose": {"position": [0, 0, 0]}}, "/index"),
    ("planner/stitch", {"plan": small_plan(), "new_plan": small_plan(), "pivot": 2 ** 40}, "/pivot"),
    ("planner/replan", {"plan": small_plan(), "to_index": 2 ** 40}, "/to_index"),
    ("planner/plan", {**plan_request(), "max_steps": 2 ** 40}, "/max_steps"),
    ("terrain/query", {"positions": [[2e6, 0.0]]}, "/positions/0/0"),
])
def test_indices_and_coordinates_are_range_checked(services, suffix, req, path):
    name = suffix.split("/")[0]
    err = refused(services[name].svc, suffix, copy.deepcopy(req))
    assert err.code == ErrorCode.INVALID_REQUEST and err.path == path, err


def test_index_outside_the_plan_names_it(services):
    err = refused(services["planner"].svc, "planner/edit_step",
                  {"plan": small_plan(), "index": 99, "pose": {"position": [0, 0, 0]}})
    assert err.code == ErrorCode.INVALID_REQUEST and "99" in err.message


def test_packed_positions_far_away_are_refused(services):
    import numpy as np

    from common.model import codec
    packed = codec.pack_array(np.array([[1e300, 0.0]]))
    packed["data"] = bytes(packed["data"])
    err = refused(services["terrain"].svc, "terrain/query", {"positions": packed})
    assert err.code == ErrorCode.INVALID_REQUEST and err.path == "/positions"


@pytest.mark.parametrize("suffix", ["planner/update_plan", "planner/edit_step"])
def test_plan_spanning_kilometres_is_refused_not_allocated(services, suffix):
    """A start 4 km from the goal (a fuzzed plan in CI) once asked for a 25 GB placement store: ENOMEM, INTERNAL."""
    plan = small_plan()
    plan["start"]["left"]["pose"]["position"] = [4036.0, 0.11, 0.0]
    req = {"plan": plan}
    if suffix == "planner/edit_step":
        req.update(index=plan["steps"][0]["index"], pose=plan["steps"][0]["foot"]["pose"])
    err = refused(services["planner"].svc, suffix, req)
    assert err.code == ErrorCode.INVALID_REQUEST and "search/max_states" in err.message, err


def test_a_plan_of_fifty_thousand_steps_is_refused_quickly(services):
    """jsonschema's best_match walked every error of such a plan: 12 s of CPU per request."""
    import time
    plan = small_plan()
    plan["steps"] = [dict(plan["steps"][0], index=i) for i in range(50_000)]
    t0 = time.process_time()
    err = refused(services["planner"].svc, "planner/update_plan", {"plan": plan})
    assert err.code == ErrorCode.INVALID_REQUEST and err.path == "/plan/steps" and "10000" in err.message
    assert time.process_time() - t0 < 5.0, "refusing a too-long plan must not cost seconds of CPU"
