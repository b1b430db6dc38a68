"""Confirmed parameter changes (issue finding 5): bad values are refused before storing, and ``params set`` /
``params activate`` report what the services actually did; ``params list`` shows what each one runs."""
import pytest

from common.apps import params_cli
from common.model.errors import ErrorCode, ServiceError
from common.pluginlib.config import config_dir, parameter_sets
from common.pluginlib.param_schema import validate_params
from common.runtime.client import FootstepClient
from tests.procs import Router, spawn, stop, wait_alive

pytestmark = pytest.mark.timeout(120)
NS = "pconf"


def test_every_shipped_set_satisfies_the_schema():
    from services.terrain.service import load_config
    for ps in parameter_sets().values():
        validate_params(ps.data, config_dir())
    validate_params(load_config()[1].data, config_dir())


@pytest.mark.parametrize("change,needle", [
    ({"step": {"swing_height": "abc"}}, "must be a number"),
    ({"step": {"swing_heigth": 0.1}}, "did you mean 'step/swing_height'"),
    ({"max_planning_time": -5}, "did you mean 'search/max_planning_time'"),
    ({"search": {"max_planning_time": -5}}, "greater than 0"),
    ({"collision_check": {"num_angle_bins": 3.5}}, "integer"),
    ({"step_range": {"yaw": [0.1]}}, "2 items"),
    ({"step": 3}, "is a section"),
    ({"terrain": {"map": {"mode": "wandering"}}}, "must be one of rolling, fixed"),
    ({"terrain": {"map": {"size": [12.0, 0.0]}}}, "greater than 0"),
    ({"terrain": {"map": {"recenter": -1.0}}}, "at least 0"),
])
def test_schema_refuses_with_the_key_and_a_reason(change, needle):
    with pytest.raises(ServiceError) as e:
        validate_params(change, config_dir())
    assert e.value.code == ErrorCode.INVALID_PARAMETERS and needle in e.value.message
    assert e.value.path.startswith("/params/")


def test_plugin_settings_are_free_keys():
    validate_params({"rotate_translate_rotate": {"anything": 1}, "custom": {"x": "y"}}, config_dir())


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    router = Router()
    state = tmp_path_factory.mktemp("state")
    common = ["--connect", router.endpoint, "--namespace", NS]
    procs = [spawn(["-m", "services.params", *common, "--state-dir", str(state / "params")]),
             spawn(["-m", "services.planner", *common]),
             spawn(["-m", "services.step_control", *common, "--journal", str(state / "sc.journal")])]
    session = router.session(namespace=NS)
    for s in ("params", "planner", "step_control"):
        wait_alive(session, f"{NS}/alive/{s}")
    yield router, FootstepClient(session, NS)
    session.close()
    for p in procs:
        stop(p)
    router.stop()


def cli(router, capsys, *argv):
    code = params_cli.main([argv[0], *argv[1:], "--connect", router.endpoint, "--namespace", NS])
    out = capsys.readouterr()
    return code, out.out + out.err


def test_params_set_tells_the_truth(stack, capsys):
    router, client = stack
    rev0 = client.request("params/sets/default")["revision"]
    for bad, needle in [("step/swing_height=abc", "must be a number"),
                        ("step/swing_heigth=0.1", "did you mean 'step/swing_height'"),
                        ("max_planning_time=-5", "did you mean 'search/max_planning_time'")]:
        code, out = cli(router, capsys, "set", "default", bad)
        assert code == 1 and "INVALID_PARAMETERS" in out and needle in out, out
        assert "active for" not in out
    assert client.request("params/sets/default")["revision"] == rev0, "a refused change stores nothing"
    code, out = cli(router, capsys, "set", "default", "step/swing_height=0.12")
    assert code == 0, out
    assert f"planner: applied default revision {rev0 + 1}" in out
    st = client.request("planner/status")
    assert st["parameter_revision"] == rev0 + 1


def test_activate_refused_by_the_service_exits_1_with_its_reason(stack, capsys):
    router, client = stack
    code, out = cli(router, capsys, "activate", "default", "--role", "step_control")
    assert code == 1, out
    assert "step_control: REFUSED default" in out and "unknown plugin" in out
    assert "keeps running step_control" in out
    code, out = cli(router, capsys, "list")
    assert code == 0
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("step_control ") and "REFUSED" in ln)
    assert "step_control r" in line.split("REFUSED")[0], "list shows the set step_control really runs"
    code, out = cli(router, capsys, "activate", "step_control", "--role", "step_control")
    assert code == 0 and "step_control: applied step_control" in out, out
    code, out = cli(router, capsys, "activate", "rtr", "--role", "planner")
    assert code == 0 and "planner: applied rtr" in out, out
    code, out = cli(router, capsys, "activate", "default", "--role", "terrain", "--wait", "1")
    assert code == 3 and "no terrain service is running" in out, out


def test_the_integrator_guides_robot_passes_the_schema():
    import re
    from pathlib import Path

    import yaml

    from common.pluginlib.param_schema import load_schema
    guide = (Path(__file__).resolve().parents[2] / "docs" / "integrator_guide.md").read_text()
    docs = [yaml.safe_load(b) for b in re.findall(r"```yaml\n(.*?)```", guide, re.S)]
    sets = next(d for d in docs if "parameter_sets" in d)["parameter_sets"]
    plugin_sets = next(d for d in docs if "plugin_sets" in d)["plugin_sets"]
    instances = {name for entries in plugin_sets.values() for name in entries}
    schema = load_schema(config_dir())
    for data in sets.values():
        schema.check(data, instances)


def test_params_json_output_and_errors(stack, capsys):
    import json
    router, client = stack
    code, out = cli(router, capsys, "list", "--json")
    listing = json.loads(out)
    assert code == 0 and any(s["name"] == "default" for s in listing["sets"])
    assert listing["active"]["planner"] and {r["service"] for r in listing["services"]} >= {"planner"}
    code, out = cli(router, capsys, "set", "default", "step/swing_heigth=0.1", "--json")
    err = json.loads(out)["error"]
    assert code == 1 and err["code"] == "INVALID_PARAMETERS" and "swing_height" in err["message"]
    name = listing["active"]["planner"]
    rev = client.request(f"params/sets/{name}")["revision"]
    code, out = cli(router, capsys, "set", name, "step/swing_height=0.11", "--json")
    res = json.loads(out)
    assert res["revision"] == rev + 1 and "planner" in res["roles"], res
    assert res["services"]["planner"]["applied"] is True
    assert res["confirmed"] == (code == 0), "confirmed only when every role's service applied it"
    code, out = cli(router, capsys, "show", "nope", "--json")
    assert code == 1 and json.loads(out)["error"]["code"] == "NOT_FOUND"


def test_a_set_for_a_walking_step_control_is_pending_then_applied(stack, capsys):
    import time

    from tests.step_control.sc_helpers import straight_plan
    router, client = stack
    code, out = cli(router, capsys, "activate", "step_control", "--role", "step_control")
    assert code == 0, out
    plan = straight_plan(40, plan_id="pending-walk")  # about 25 s at 0.63 s a step: far longer than the test
    client.request("step_control/execute", {"plan": plan.to_dict()}, timeout=10)
    rev = client.request("params/sets/step_control")["revision"]
    try:
        code, out = cli(router, capsys, "set", "step_control", "simulation/speed_factor=0.9", "--wait", "5")
        assert code == 3, out
        assert f"step_control: PENDING step_control revision {rev + 1}" in out and "walk ends" in out, out
        assert "applied" not in out.split("PENDING")[1].split("walk ends")[0]
    finally:
        client.request("step_control/command", {"command": "stop"}, timeout=10)
    deadline = time.monotonic() + 15
    report = None
    while time.monotonic() < deadline:
        report = client.request("params/applied/step_control", timeout=2)
        if report.get("revision") == rev + 1 and report.get("applied"):
            break
        time.sleep(0.2)
    assert report and report["applied"] and report["revision"] == rev + 1 and not report.get("pending"), report
