"""Planner and step_control views in a real recording: foot size of the robot, per-step values, 3D expansions."""
from __future__ import annotations

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from common.model.messages import Feet, Foot, Pose, Step, StepPlan
from common.pluginlib.config import parameter_sets
from common.terrain.terrain_map import ElevationMap
from services.planner.rerun_view import PlannerView
from services.step_control.rerun_view import BLOCK, StepControlView


def recording(path):
    rec = rr.RecordingStream("footstep_test", recording_id=path.stem)
    rec.save(str(path))
    rec.set_log_time_enabled(False)
    return rec


def columns(path, entity: str) -> list[dict]:
    """Every row logged to ``entity``: {column: value} with list values, in time order."""
    out = []
    for c in RrdReader(str(path)).stream().to_chunks():
        if c.entity_path == entity:
            rb = c.to_record_batch()
            names = [n for n in rb.schema.names if n not in ("rerun.controls.RowId", "time")]
            for i in range(rb.num_rows):
                row = {n: rb.column(n)[i].as_py() for n in names}
                row["time"] = rb.column("time").cast("int64")[i].as_py() if "time" in rb.schema.names else None
                row["row_id"] = rb.column("rerun.controls.RowId")[i].as_py()  # increases with every log call
                out.append(row)
    return sorted(out, key=lambda r: (r["time"] or 0, r["row_id"]))


def step(i: int, cost: float = 0.5, risk: float = 0.1, support: float = 0.9) -> Step:
    leg = "left" if i % 2 == 0 else "right"
    y = 0.11 if leg == "left" else -0.11
    return Step(i, Foot(leg, Pose.from_xyz_rpy(0.25 * i, y, 0.0)), cost=cost, risk=risk, support=support)


def test_plan_boxes_take_the_robots_foot_size_and_carry_step_values(tmp_path):
    rrd = tmp_path / "planner.rrd"
    rec = recording(rrd)
    view = PlannerView(rec)
    thormang = parameter_sets()["thormang3"]
    plan = StepPlan(id="p1", steps=[step(0, 0.4, 0.0, 1.0), step(1, 0.7, 0.5, 0.8), step(2, 1.1, 1.0, 0.6)],
                    start=Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22))
    terrain = ElevationMap.empty(0.02, (-1.0, 1.0), (-1.0, 1.0), 64)
    terrain.height[:] = 0.3
    view.progress({"recent": np.array([[0.5, 0.0, 0.0], [5.0, 0.0, 0.0]]), "expansions": 10}, "p1", terrain)
    view.plan(plan, {"planning_time": 0.1}, thormang)
    view.plan(StepPlan(id="p2", steps=[step(0)]), {}, parameter_sets()["small_humanoid"])
    rec.disconnect()
    rows = columns(rrd, "/world/plan/steps")
    assert len(rows) == 2
    first, second = rows
    assert first["Boxes3D:half_sizes"] == [pytest.approx([0.11, 0.075, 0.01])] * 3
    assert second["Boxes3D:half_sizes"] == [pytest.approx([0.06, 0.035, 0.01])]
    assert first["cost"] == pytest.approx([0.4, 0.7, 1.1]) and first["risk"] == pytest.approx([0.0, 0.5, 1.0])
    assert first["support"] == pytest.approx([1.0, 0.8, 0.6]) and first["index"] == [0, 1, 2]
    assert first["valid"] == [True] * 3
    assert first["plan"] == 1 and second["plan"] == 2
    expanded = columns(rrd, "/world/planner/expanded")
    pts = np.array(expanded[0]["Points3D:positions"])
    assert pts[0] == pytest.approx([0.5, 0.0, 0.31], abs=1e-5)  # on the terrain
    assert pts[1] == pytest.approx([5.0, 0.0, 0.01], abs=1e-5)  # off the map: on the ground plane
    assert expanded[0]["plan"] == 1  # the same request as the plan it led to


def test_each_swing_path_is_drawn_as_the_foots_line(tmp_path):
    rrd = tmp_path / "swings.rrd"
    rec = recording(rrd)
    view = PlannerView(rec)
    steps = [step(0), step(1)]
    steps[0].swing_path = [[0.0, 0.11, 0.0], [0.0, 0.11, 0.05], [0.0, 0.11, 0.05], [0.0, 0.11, 0.0]]
    steps[0].swing_height = 0.05
    view.plan(StepPlan(id="p1", steps=steps), {})
    view.plan(StepPlan(id="p2", steps=[step(0)]), {})
    rec.disconnect()
    rows = columns(rrd, "/world/plan/swings")
    drawn = [r for r in rows if r.get("LineStrips3D:strips")]
    assert len(drawn) == 1 and drawn[0]["LineStrips3D:strips"][0] == [pytest.approx(p) for p in steps[0].swing_path]
    assert drawn[0]["index"] == [0] and drawn[0]["LineStrips3D:labels"] == ["0: 5 cm"]
    assert drawn[0]["row_id"] < rows[-1]["row_id"] and not rows[-1].get("LineStrips3D:strips")  # cleared after


def test_the_body_path_is_a_line_coloured_by_whether_it_was_found(tmp_path):
    rrd = tmp_path / "body.rrd"
    rec = recording(rrd)
    view = PlannerView(rec)
    path = [Pose.from_xyz_rpy(x, 0.0, 0.2).to_dict() for x in (0.0, 1.0, 2.5)]
    view.body_path({"status": "FOUND", "reason_code": "", "path": path, "length_m": 2.5, "known_fraction": 0.5,
                    "elapsed_ms": 7.0})
    view.body_path({"status": "NO_PATH", "reason_code": "ENCLOSED", "reason": "the goal is enclosed", "path": path[:2],
                    "length_m": 1.0, "known_fraction": 1.0, "elapsed_ms": 5.0})
    rec.disconnect()
    rows = [r for r in columns(rrd, "/world/plan/body_path") if r.get("LineStrips3D:strips")]
    assert len(rows) == 2
    assert rows[0]["LineStrips3D:strips"][0] == [pytest.approx([x, 0.0, 0.25]) for x in (0.0, 1.0, 2.5)]
    assert rows[1]["LineStrips3D:labels"] == ["NO_PATH ENCLOSED"] and rows[1]["reason"] == ["the goal is enclosed"]
    assert rows[0]["LineStrips3D:colors"] != rows[1]["LineStrips3D:colors"]


def test_executed_steps_in_blocks_with_values_on_the_step_timeline(tmp_path):
    rrd = tmp_path / "step_control.rrd"
    rec = recording(rrd)
    view = StepControlView(rec)
    view.set_robot(parameter_sets()["small_humanoid"])
    n = BLOCK + 5
    view.queued([step(i) for i in range(n)])
    for i in range(n):
        s = step(i, cost=0.1 * i)
        view.executing(s)
        view.performed(s, Feet.from_pose(Pose.from_xyz_rpy(0.25 * i, 0, 0), 0.22))
    view.performed(step(0), Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22))  # a new walk starts over
    rec.disconnect()
    b0, b1 = columns(rrd, "/world/robot/steps/executed/b0"), columns(rrd, "/world/robot/steps/executed/b1")
    # each performed step re-logs its own block only
    assert [len(r["Boxes3D:centers"] or []) for r in b1 if "Boxes3D:centers" in r] == [1, 2, 3, 4, 5]
    assert max(len(r.get("Boxes3D:centers") or []) for r in b0) == BLOCK
    assert b0[-1]["Boxes3D:centers"] == [pytest.approx([0.0, 0.11, 0.0])]  # the new walk's first step
    assert any(r.get("Clear:is_recursive") is not None for r in b1)  # the old walk's trail is cleared
    full = next(r for r in b0 if len(r.get("Boxes3D:centers") or []) == BLOCK)
    assert full["cost"] == pytest.approx([0.1 * i for i in range(BLOCK)]) and full["index"] == list(range(BLOCK))
    assert full["Boxes3D:half_sizes"] == [pytest.approx([0.06, 0.035, 0.01])] * BLOCK
    series = columns(rrd, "/metrics/step_control/step")
    values = [r for r in series if r.get("Scalars:scalars")]
    assert len(values) == n + 1 and [r["step"] for r in values[:n]] == list(range(n))
    assert values[3]["Scalars:scalars"] == pytest.approx([0.3, 0.1, 0.9])
    executing = columns(rrd, "/world/robot/steps/executing")
    assert any(r.get("risk") == pytest.approx([0.1]) for r in executing)


def test_each_steps_supported_sole_is_outlined_on_its_box(tmp_path):
    rrd = tmp_path / "support.rrd"
    rec = recording(rrd)
    view = PlannerView(rec)
    full, half = step(0, support=1.0), step(1, support=0.5)
    full.support_polygon = [[0.13, -0.07], [0.13, 0.07], [-0.13, 0.07], [-0.13, -0.07]]
    half.support_polygon = [[0.0, -0.07], [0.0, 0.07], [-0.13, 0.07], [-0.13, -0.07]]  # the rear half
    view.plan(StepPlan(id="p", steps=[full, half, step(2)]), {})  # step 2 has no polygon: not drawn
    rec.disconnect()
    rows = [r for r in columns(rrd, "/world/plan/support") if r.get("LineStrips3D:strips")]
    assert len(rows) == 1 and rows[0]["index"] == [0, 1] and rows[0]["support"] == pytest.approx([1.0, 0.5])
    strips = [np.array(s) for s in rows[0]["LineStrips3D:strips"]]
    assert [len(s) for s in strips] == [5, 5]  # closed outlines
    assert strips[1][:, 0].max() == pytest.approx(0.25) and strips[1][:, 0].min() == pytest.approx(0.12)
    assert strips[1][:, 2] == pytest.approx(0.012)  # on top of the box
    assert rows[0]["LineStrips3D:colors"][0] != rows[0]["LineStrips3D:colors"][1]


def test_the_time_to_go_is_a_metric_per_step(tmp_path):
    from types import SimpleNamespace
    rrd = tmp_path / "togo.rrd"
    rec = recording(rrd)
    view = StepControlView(rec)
    for queued, left in ((3, 2.5), (3, 2.4), (2, 1.6), (0, 0.0)):
        view.feedback(SimpleNamespace(queue_size=queued, timing={"remaining_s": left}))
    view.feedback(SimpleNamespace(queue_size=5, timing={}))  # before a walk: no figure
    rec.disconnect()
    values = [r["Scalars:scalars"] for r in columns(rrd, "/metrics/step_control/time_to_go_s") if r.get("Scalars:scalars")]
    assert values == [pytest.approx([2.5]), pytest.approx([1.6]), pytest.approx([0.0])]
