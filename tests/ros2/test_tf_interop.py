"""TF against an independent rmw_zenoh implementation: pyzeros (its own CDR and type hashes) publishes /tf and
/tf_static and a lidar_link cloud, and reads the sole frames back (scripts/ros2_interop_tf_pyzeros.py), through the
launched services and gateway. pyzeros is not a dependency: the test runs when FOOTSTEP_PYZEROS_PYTHON names a
Python that has it (``make interop``, which CI runs, makes one in ``.venv-interop`` and runs this), and is skipped
otherwise."""
import json
import os
import subprocess
import tempfile
from pathlib import Path

import pytest
import yaml

from common.apps.launcher import Launcher
from tests.procs import ROOT, STATE_ROOT

PYTHON = os.environ.get("FOOTSTEP_PYZEROS_PYTHON")
NS, DOMAIN = "r2pz", 13

pytestmark = pytest.mark.skipif(not PYTHON, reason="FOOTSTEP_PYZEROS_PYTHON is not set (pyzeros is not a dependency)")


def test_pyzeros_tf_publishers_and_lidar_cloud_map_like_the_world_cloud_and_read_the_soles_back():
    state = tempfile.mkdtemp(prefix=f"{NS}-", dir=STATE_ROOT)
    cfg = Path(state) / "ros2.yaml"
    cfg.write_text(yaml.safe_dump({"ros2": {"tf": {"sensor_frame": "lidar_link"}}}))
    launcher = Launcher(NS, None, "off", state, f"{state}/logs")
    launcher.start(ros2=["--ros2-domain", str(DOMAIN), "--ros2-config", str(cfg)])
    try:
        assert not launcher.wait_ready(120.0), f"services not up (logs in {state}/logs)"
        port = launcher.endpoint.rsplit(":", 1)[1]
        run = subprocess.run([PYTHON, str(ROOT / "scripts" / "ros2_interop_tf_pyzeros.py"), "--port", port,
                              "--namespace", NS, "--domain", str(DOMAIN)], capture_output=True, text=True,
                             timeout=180, cwd=state,  # pyzeros' CDR leaves a cache in its working directory
                             env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    finally:
        launcher.stop()
    assert run.returncode == 0, run.stdout + run.stderr
    out = json.loads(run.stdout.strip().splitlines()[-1])
    print(f"pyzeros: map difference p95 {out['p95_mm']} mm over {out['cells_both']} cells; soles {out['soles']}")
    assert out["clouds_via_tf"] >= 3 and out["tf_received"]["static"] >= 1
    assert all(parent == "world" for parent, _ in out["soles"].values())
