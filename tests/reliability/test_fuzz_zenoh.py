"""End-to-end fuzz over Zenoh: bad payloads on every key of the key space, against the four services running
as processes; every query is answered (no stall), no client mistake is INTERNAL, and everything still works."""
import json
import subprocess
import time

import msgpack
import pytest
import zenoh

from common.model import codec
from common.runtime import keyspace
from common.runtime.client import request_once
from tests.procs import Router, spawn, stop, wait_alive
from tests.reliability.payloads import JSON, MSGPACK, generic_bad, key_specific_bad, plan_request

pytestmark = pytest.mark.timeout(240)
NS = "zfuzz"
SERVICES = ("params", "planner", "step_control", "terrain")
CONCRETE = {"{name}": "default", "{role}": "planner", "{service}": "planner"}
# these take client-named file paths: only payloads that carry no usable path are sent (see test_fuzz_handlers)
PATHLESS = {"terrain/save", "terrain/load"}


def code_of(reply) -> str:
    body = reply.err.payload.to_bytes()
    for dec in (msgpack.unpackb, json.loads):
        try:
            return dec(body)["error"]["code"]
        except Exception:
            continue
    return f"undecodable: {body[:40]!r}"


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    router = Router()
    state = tmp_path_factory.mktemp("zfuzz")
    common = ["--connect", router.endpoint, "--namespace", NS]
    procs = {"params": spawn(["-m", "services.params", *common, "--state-dir", str(state / "params")]),
             "planner": spawn(["-m", "services.planner", *common]),
             "step_control": spawn(["-m", "services.step_control", *common, "--journal", str(state / "j"),
                                    "--param", "simulation/speed_factor=0.01"]),
             "terrain": spawn(["-m", "services.terrain", *common], stdout=subprocess.DEVNULL)}
    session = router.session(namespace=NS)
    for s in SERVICES:
        wait_alive(session, f"{NS}/alive/{s}", timeout=40)
    yield session, procs
    session.close()
    for p in procs.values():
        stop(p)
    router.stop()


def payloads_for(suffix):
    out = [] if suffix in PATHLESS else list(generic_bad())
    for req in key_specific_bad().get(suffix, []):
        out.append((msgpack.packb(req), MSGPACK))
        out.append((json.dumps(req, default=lambda b: b.hex()).encode(), JSON))
    if suffix in PATHLESS:
        out = [(p, e) for p, e in out if b"/nonexistent" in p or b"path" not in p]
    return out


def test_every_key_survives_bad_payloads(stack):
    session, procs = stack
    table = {}
    for spec in keyspace.KEYS:
        if spec.kind == "liveliness token" or spec.owner == "ros2":  # no gateway in this stack (tests/ros2 fuzz it)
            continue
        suffix = spec.suffix
        for chunk, value in CONCRETE.items():
            suffix = suffix.replace(chunk, value)
        assert "{" not in suffix, f"no concrete value for {spec.suffix}"
        key = f"{NS}/{suffix}"
        counts = {"sent": 0, "answered": 0, "internal": 0, "stalls": 0, "max_s": 0.0}
        for payload, enc in payloads_for(spec.suffix):
            counts["sent"] += 1
            if "queryable" in spec.kind:
                t0 = time.monotonic()
                replies = list(session.get(key, payload=payload, encoding=zenoh.Encoding(enc), timeout=15))
                counts["max_s"] = max(counts["max_s"], time.monotonic() - t0)
                if not replies or (replies[0].err is not None and replies[0].err.payload.to_bytes() == b"Timeout"):
                    counts["stalls"] += 1
                    continue
                counts["answered"] += 1
                if replies[0].err is not None and code_of(replies[0]) == "INTERNAL":
                    counts["internal"] += 1
            if "queryable" not in spec.kind or "publisher" in spec.kind:
                session.put(key, payload, encoding=zenoh.Encoding(enc))
        table[spec.suffix] = counts
    print("\nZenoh fuzz per key (sent / answered / INTERNAL / stalls / slowest reply s):")
    for k, c in table.items():
        print(f"  {k:<28} {c['sent']:>4} {c['answered']:>4} {c['internal']:>3} {c['stalls']:>3} {c['max_s']:>6.2f}")
    assert sum(c["internal"] for c in table.values()) == 0, table
    assert sum(c["stalls"] for c in table.values()) == 0, table
    assert all(c["sent"] > 0 for c in table.values()), table

    # everything still works: all alive, terrain fuses a scan, the planner plans, step_control answers
    from services.terrain.sim_sensor import SimSensor
    for name, p in procs.items():
        assert p.poll() is None, f"{name} exited with {p.returncode}"
        wait_alive(session, f"{NS}/alive/{name}", timeout=5)
    before = request_once(session, f"{NS}/terrain/status")["scans_fused"]
    sensor = SimSensor("flat")
    sensor.set_feet((0.0, 0.0, 0.0))
    session.put(f"{NS}/terrain/points", codec.encode(sensor.step()), congestion_control=zenoh.CongestionControl.BLOCK)
    deadline = time.monotonic() + 30
    while request_once(session, f"{NS}/terrain/status")["scans_fused"] <= before:
        assert time.monotonic() < deadline, "terrain stopped fusing after the fuzz"
        time.sleep(0.2)
    res = request_once(session, f"{NS}/planner/plan", plan_request(), timeout=15)
    assert res["plan"]["steps"]
    assert request_once(session, f"{NS}/step_control/command", {"command": "status"})["accepted"]
    st = request_once(session, f"{NS}/planner/status")
    assert st["health"]["failure"] is None and st["health"]["workers"]["planner-worker"]["state"] == "running"
