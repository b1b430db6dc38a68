"""NavigateToPose against an independent rmw_zenoh implementation: scripts/ros2_interop_navigate.py (pyzeros, its
own CDR and type hashes) reaches a goal, then cancels one and sees the robot stop, under ``footstep up --ros2``. Optional: pyzeros is no dependency, so this runs only when FOOTSTEP_PYZEROS_PYTHON names a
Python that has it: ``make interop`` (CI runs it) makes one in ``.venv-interop`` and runs this."""
import json
import os
import subprocess
import tempfile
from pathlib import Path

import pytest

from tests.ros2.test_navigate_e2e import DOMAIN, stack  # noqa: F401  (the fixture: a stack of this module's own)

PYTHON = os.environ.get("FOOTSTEP_PYZEROS_PYTHON", "")
SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "ros2_interop_navigate.py"
pytestmark = pytest.mark.skipif(not PYTHON or not Path(PYTHON).exists(),
                                reason="FOOTSTEP_PYZEROS_PYTHON does not name a Python with pyzeros")


@pytest.mark.serial
def test_a_pyzeros_navigate_to_pose_client_reaches_cancels_and_sees_the_robot_stop(stack):  # noqa: F811
    ep, robot = stack[0], stack[5]
    c = robot.centre()
    out = subprocess.run([PYTHON, str(SCRIPT), "--port", ep.rsplit(":", 1)[1], "--domain", str(DOMAIN),
                          "--start", str(c.x), str(c.y)],
                         capture_output=True, text=True, timeout=240,
                         cwd=tempfile.mkdtemp(prefix="pyzeros-"))  # pyzeros compiles its CDR into a cache in cwd
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["ok"], got
    assert got["cancelled"]["steps_after_cancel"] <= 1, got
    print(json.dumps(got))
