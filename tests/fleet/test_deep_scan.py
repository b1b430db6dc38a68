"""A JSON scan nested 50,000 deep is a rejected scan like every other bad sample: INVALID_REQUEST, counted in
``rejected_scans``, one warning line, no internal fault and no traceback in the log."""
import subprocess
import time

import pytest
import zenoh

from common.runtime.client import request_once
from tests.procs import spawn, stop, wait_alive

pytestmark = pytest.mark.timeout(120)


def test_a_deep_json_scan_is_rejected_without_a_traceback(router, tmp_path):
    ns = "deep"
    log = tmp_path / "terrain.log"
    with open(log, "wb") as out:
        proc = spawn(["-m", "services.terrain", "--connect", router.endpoint, "--namespace", ns], stdout=out,
                     stderr=subprocess.STDOUT)
    s = router.session(namespace=ns)
    try:
        wait_alive(s, f"{ns}/alive/terrain", 60)
        pub = s.declare_publisher(f"{ns}/terrain/points", congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.02)
        pub.put(b"[" * 50_000 + b"]" * 50_000, encoding=zenoh.Encoding("application/json"))
        pub.put(b'{"points":' * 50_000, encoding=zenoh.Encoding("application/json"))
        deadline = time.monotonic() + 20
        st = request_once(s, f"{ns}/terrain/status", timeout=5.0)
        while st["rejected_scans"] < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
            st = request_once(s, f"{ns}/terrain/status", timeout=5.0)
        assert st["rejected_scans"] == 2 and st["scans_fused"] == 0, st
        assert st["health"]["faults"]["total"] == 0, st["health"]
        assert "nests deeper" in st["last_error"]
    finally:
        s.close()
        stop(proc)
    text = log.read_text()
    assert "Traceback" not in text and "INTERNAL" not in text, text[-3000:]
    assert text.count("scan rejected") == 2
