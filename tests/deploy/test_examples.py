"""The integrator guide's robot works as written: its YAML loads and its plugins run on the real base classes."""
from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest
import yaml

from common.model.messages import Feet, Foot, Pose, Step, StepPlan
from common.pluginlib import config
from common.pluginlib.params import ParameterSet, resolve_inheritance
from common.pluginlib.plugins import PluginDatabase, PluginManager, load_plugin_sets

ROOT = Path(__file__).resolve().parents[2]
GUIDE = ROOT / "docs" / "integrator_guide.md"
EXAMPLE = ROOT / "docs" / "examples" / "my_robot_plugins.py"

plugin_types = pytest.importorskip("services.planner.core.plugin_types", reason="planner plugin types not there yet")
controllers = pytest.importorskip("services.step_control.controller_plugins", reason="step controllers not there yet")
state = pytest.importorskip("services.planner.core.state", reason="planner state not there yet")
examples = importlib.import_module("docs.examples.my_robot_plugins")


def guide_yaml(top_key: str) -> dict:
    """The guide's YAML block that starts with ``top_key``."""
    for block in re.findall(r"```yaml\n(.*?)```", GUIDE.read_text(), re.S):
        doc = yaml.safe_load(block)
        if top_key in doc:
            return doc
    raise AssertionError(f"no yaml block with {top_key} in {GUIDE.name}")


def pose(x: float, y: float, z: float = 0.0) -> Pose:
    return Pose.from_dict({"position": [x, y, z], "orientation": [0.0, 0.0, 0.0, 1.0]})


def test_example_fits_the_promised_size():
    assert len(EXAMPLE.read_text().splitlines()) <= 50


def test_parameter_set_inherits_a_shipped_robot():
    sets = dict(config.parameter_sets())
    sets.update({n: ParameterSet(n, d) for n, d in guide_yaml("parameter_sets")["parameter_sets"].items()})
    mine = resolve_inheritance(sets)["my_robot"]
    assert mine.get("foot/size/x") == 0.24
    assert mine.get("plugin_set") == "my_robot"
    assert mine.get("max_step_height") == 0.15
    assert mine.get("search/initial_epsilon") == sets["default"].get("search/initial_epsilon"), "inherit lost atlas"
    assert resolve_inheritance(sets)["my_robot_step_control"].get("step_control/lookahead") is not None


@pytest.fixture
def loaded():
    from services.planner.plugins import register_defaults
    db = register_defaults(PluginDatabase())
    return db, load_plugin_sets(guide_yaml("plugin_sets"), db)


def test_planner_set_uses_the_robots_message_plugin(loaded):
    db, sets = loaded
    manager = PluginManager(db)
    manager.load_set(sets["my_robot"], "my_robot")
    msg = manager.get_plugins(plugin_types.StepPlanMsgPlugin)
    assert [type(p) for p in msg] == [examples.MyRobotStepPlanMsg]
    assert manager.get_plugin(plugin_types.TerrainModelPlugin) is not None


def test_step_message_fills_ankle_and_swing_path(loaded):
    db, sets = loaded
    manager = PluginManager(db)
    manager.load_set(sets["my_robot"], "my_robot")
    plugin = manager.get_plugin(plugin_types.StepPlanMsgPlugin)
    plugin.configure(ParameterSet("my_robot", {"my_robot_step_plan_msg": {"ankle_height": 0.07}}))
    step = Step(index=0, foot=Foot("left", pose(0.3, 0.1, 0.15)), swing_height=0.08)
    before = state.FootPose(leg=0, x=0.0, y=0.1, z=0.0)
    plugin.fill_step(None, step, before, state.FootPose(leg=1, x=0.0, y=-0.1))
    assert step.data["ankle"] == pytest.approx([0.3, 0.1, 0.22])
    assert step.data["swing_path"][0] == pytest.approx([0.0, 0.1, 0.0])
    assert step.data["swing_path"][1] == pytest.approx([0.15, 0.1, 0.23])
    plan = StepPlan(steps=[step])
    plugin.fill_plan(None, plan)
    assert plan.data["robot"] == "my_robot"
    assert yaml.safe_load(yaml.safe_dump(plan.to_dict()))["steps"][0]["data"]["ankle"][2] == pytest.approx(0.22)


def test_controller_hands_steps_to_the_driver_and_reports_them_done(loaded):
    db, sets = loaded
    manager = PluginManager(db)
    manager.load_set(sets["my_robot_step_control"], "my_robot_step_control")
    ctrl = manager.get_plugin(controllers.StepControllerPlugin)
    assert isinstance(ctrl, examples.MyRobotController)
    reports: list[tuple[int, bool, str]] = []
    ctrl.attach(lambda i, ok, msg: reports.append((i, ok, msg)))
    ctrl.start_walk(Feet(Foot("left", pose(0.0, 0.1)), Foot("right", pose(0.0, -0.1))))
    step = Step(index=0, foot=Foot("left", pose(0.3, 0.1)), data={"ankle": [0.3, 0.1, 0.07]})
    ctrl.execute_step(step)
    sent = ctrl.outbox.get_nowait()
    assert sent["index"] == 0 and sent["ankle"] == [0.3, 0.1, 0.07]
    assert reports == []
    ctrl.done(0)
    ctrl.done(0)  # a repeated callback from the driver is ignored
    assert reports == [(0, True, "")]
    assert ctrl.feet().left.pose.position[0] == pytest.approx(0.3)


def test_my_robot_plans_in_3d_on_scanned_terrain(tmp_path, monkeypatch):
    """The guide's sets, dropped into a config tree as its section 1 and 2 say, plan on a map fused from scans."""
    import shutil

    import numpy as np

    from common.model.messages import StepPlanRequest
    from common.sim.worlds import make_world
    from services.planner.planner import Planner
    from services.terrain.build import build_map_from_scans

    root = tmp_path / "config"
    shutil.copytree(ROOT / "config", root)
    for top, folder in (("parameter_sets", "params"), ("plugin_sets", "plugin_sets")):
        (root / folder / "my_robot.yaml").write_text(yaml.safe_dump(guide_yaml(top)))
    monkeypatch.setenv("FOOTSTEP_CONFIG", str(root))
    mine = config.parameter_sets()["my_robot"]
    world = make_world("chevron_hurdle")
    terrain = build_map_from_scans(world, [(0.0, 0.0), (1.5, 0.0), (3.0, 0.0)])
    planner = Planner()
    planner.load(mine)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), mine.get_float("foot/separation"))
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(3.0, 0.0, 0.0), start=start, max_planning_time=5.0,
                                       first_solution_only=True), terrain)
    assert res.ok, res.message
    assert res.plan.data["mode"] == "3d" and res.plan.data["robot"] == "my_robot"
    zs = [s.foot.pose.z for s in res.plan.steps]
    assert max(zs) > 0.1 or max(s.swing_height for s in res.plan.steps) > 0.15  # over or onto the blocks
    assert max(abs(b - a) for a, b in zip([0.0] + zs, zs)) <= 0.15 + 1e-6  # my_robot's max_step_height
    for s in res.plan.steps:
        assert s.data["ankle"][2] == pytest.approx(s.foot.pose.z + 0.07)
        assert np.isfinite(s.foot.pose.z)
