"""Activating a parameter set through the params service reaches the service of that role, without a restart."""

from common.runtime.client import FootstepClient
from tests.polling import wait_until
from tests.procs import spawn, stop, wait_alive

NS = "roles"


def test_terrain_and_step_control_follow_their_roles(router, tmp_path):
    flags = ["--connect", router.endpoint, "--namespace", NS]
    procs = [spawn(["-m", "services.params", *flags, "--state-dir", str(tmp_path / "params")]),
             spawn(["-m", "services.terrain", *flags]),
             spawn(["-m", "services.step_control", *flags, "--journal", str(tmp_path / "sc.journal")])]
    session = router.session()
    try:
        for name in ("params", "terrain", "step_control"):
            wait_alive(session, f"{NS}/alive/{name}")
        client = FootstepClient(session, NS)
        assert wait_until(lambda: client.request("terrain/status")["parameter_set"] == "terrain")
        client.request("params/activate", {"role": "terrain", "name": "terrain_coarse"})
        st = wait_until(lambda: (s := client.request("terrain/status"))["resolution"] == 0.04 and s)
        assert st and st["parameter_set"] == "terrain_coarse" and st["plugin_set"] == "terrain_default"
        client.request("params/activate", {"role": "terrain", "name": "terrain_no_outlier"})
        st = wait_until(lambda: "outlier_filter" not in (s := client.request("terrain/status"))["plugins"]
                    and s["resolution"] == 0.02 and s)
        assert st and st["parameter_set"] == "terrain_no_outlier"

        client.request("params/activate", {"role": "step_control", "name": "step_control_bridge"})
        fb = wait_until(lambda: (f := client.request("step_control/command", {"command": "status"})["feedback"])
                    .get("controller") == "zenoh_bridge_controller" and f)
        assert fb, client.request("step_control/command", {"command": "status"})
    finally:
        session.close()
        for p in procs:
            stop(p)
