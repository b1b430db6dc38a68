"""The README's main command: the demo walks the course, and its recording is complete and sane."""
import subprocess
import sys

import numpy as np
import pytest

from common.apps.launcher import rerun_binary
from tests.procs import ROOT, free_port


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("demo")
    rrd = tmp / "demo.rrd"
    r = subprocess.run([sys.executable, "-m", "common.apps.cli", "demo", "--scenario", "mixed", "--speed", "0.3",
                        "--rerun", "save", str(rrd), "--listen", f"tcp/127.0.0.1:{free_port()}",
                        "--namespace", "demotest", "--state-dir", str(tmp / "state")],
                       cwd=ROOT, capture_output=True, text=True, timeout=400)
    return r, rrd


def test_demo_reaches_the_goal(demo_run):
    r, _ = demo_run
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    print(r.stdout)
    assert "reached the goal" in r.stdout
    assert "stitched a new plan" in r.stdout
    assert "feedback went backwards 0 times" in r.stdout


def test_recording_verifies_and_holds_the_world(demo_run):
    _, rrd = demo_run
    assert rrd.exists()
    v = subprocess.run([rerun_binary(), "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert v.returncode == 0, v.stderr
    from rerun.chunk import RrdReader
    reader = RrdReader(str(rrd))
    assert {r.application_id for r in reader.recordings()} == {"footstep_planning"}
    chunks = reader.stream().to_chunks()
    entities = {c.entity_path for c in chunks}
    for needed in ("/world/terrain", "/world/plan/steps", "/metrics/planner/planning_time"):
        assert any(e.startswith(needed) for e in entities), sorted(entities)
    assert any(e.startswith("/world/robot") for e in entities), sorted(entities)
    assert any(e.startswith("/metrics/step_control") for e in entities), sorted(entities)
    assert any(e.startswith("/metrics/terrain") for e in entities), sorted(entities)
    centers = []
    for c in chunks:
        if c.entity_path == "/world/plan/steps":
            rb = c.to_record_batch()
            if "Boxes3D:centers" in rb.schema.names:
                col = rb.column("Boxes3D:centers")
                for i in range(len(col)):
                    if col[i].is_valid:
                        centers.append(np.asarray(col[i].values.flatten().to_numpy()).reshape(-1, 3))
    assert centers, "no plan boxes in the recording"
    steps = np.concatenate(centers)
    assert np.all(np.isfinite(steps))
    assert steps[:, 0].max() > 4.8, "the plans cross the course to the goal at x = 5"
    assert steps[:, 2].max() > 0.2, "some step stands on the ramp's top (0.27 m)"
    on_blocks = (steps[:, 0] > 3.6) & (np.abs(steps[:, 2] - 0.15) < 0.02)
    assert on_blocks.any() or steps[(steps[:, 0] > 3.6), 2].max() < 0.02, "block steps are on the blocks' tops"
