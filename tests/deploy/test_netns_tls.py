"""Separate hosts over TLS: the netns star of test_netns.py, with the secured router and per-identity certificates.

Each service runs in its own network namespace under its own certificate; an operator on another host plans
and walks; a host with no certificate, or with plain TCP, does not get in. Skips only when network namespaces
cannot be made here.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import textwrap

import pytest

from common.security import certs, zenoh_configs
from tests.deploy.test_netns import ROUTER_IP, WALK, Star, importable, ip, pytestmark  # noqa: F401

TLS_EP = f"tls/{ROUTER_IP}:7447"
CLIENT = """
    import json
    from common.runtime.zenoh_session import SessionOptions, open_session
    session = open_session(SessionOptions(mode="client", namespace="nsx", zenoh_config=CONFIG))
"""


def netns_possible() -> bool:
    probe = "fsprobe"
    ok = ip("netns", "add", probe, check=False).returncode == 0
    ip("netns", "del", probe, check=False)
    return ok


def client(star: Star, host: str, config: str, code: str, timeout: float = 180.0, extra: str = "") -> dict:
    """Run ``code`` in ``host`` with ``session`` open under the identity of ``config``; the JSON it prints."""
    prelude = f"CONFIG = {config!r}\n{extra}" + textwrap.dedent(CLIENT)
    proc = star.run(host, ["-c", prelude + textwrap.dedent(code)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                    text=True)
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, f"client in {host} failed:\n{err[-3000:]}"
    return json.loads(out.strip().splitlines()[-1])


def test_plan_and_walk_over_tls_with_every_service_on_its_own_host(tmp_path):
    if not netns_possible():
        pytest.skip("network namespaces cannot be created here")
    services = ["params", "step_control", "planner"]
    if not all(importable(f"services.{s}.service") for s in services):
        pytest.skip("a service cannot be imported")
    d = tmp_path / "certs"
    certs.init(d, [ROUTER_IP])
    zenoh_configs.write_all(d, d.resolve(), listen=[TLS_EP], connect=[TLS_EP], namespaces=["nsx"])
    s = Star()
    try:
        s.create(len(services) + 1)
        state = tmp_path / "state"
        extra = {"params": ["--state-dir", f"{state}/params"],
                 "step_control": ["--journal", f"{state}/walk.journal", "--param", "simulation/speed_factor=0.02"],
                 "planner": []}
        s.run(s.router, ["-m", "common.runtime.router", "--zenoh-config", str(d / "router.json5")],
              stdout=subprocess.DEVNULL)
        for host, name in zip(s.hosts, services, strict=False):
            s.run(host, ["-m", f"services.{name}", "--zenoh-config", str(d / f"{name}.json5"), "--namespace", "nsx",
                         *extra[name]], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        walk = client(s, s.hosts[-1], str(d / "operator.json5"), f"SERVICES = {services!r}\n" + textwrap.dedent(WALK))
        assert walk["steps"] >= 3 and walk["state"] == "FINISHED" and walk["last"] == walk["steps"] - 1

        refused = client(s, s.hosts[-1], str(d / "viewer.json5"), """
            import zenoh
            from common.runtime.client import request_once
            out = {"status": request_once(session, "nsx/step_control/status", timeout=10)["state"]}
            try:
                request_once(session, "nsx/params/activate", {"role": "planner", "name": "default"}, timeout=3)
                out["activate"] = "allowed"
            except Exception as e:
                out["activate"] = str(e)
            for ep, tls in ((TLS, {"root_ca_certificate": CA}), (TLS.replace("tls/", "tcp/"), None)):
                cfg = {"mode": "client", "connect": {"endpoints": [ep], "timeout_ms": 0},
                       "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
                if tls:
                    cfg["transport"] = {"link": {"tls": tls}}
                try:
                    zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))
                    out[ep[:3]] = "connected"
                except zenoh.ZError:
                    out[ep[:3]] = "refused"
            print(json.dumps(out))
        """, timeout=60, extra=f"TLS, CA = {TLS_EP!r}, {str(d / 'ca.pem')!r}\n")
        assert refused == {"status": "FINISHED", "activate": refused["activate"], "tls": "refused", "tcp": "refused"}
        assert "nobody answers" in refused["activate"]
    finally:
        s.destroy()
        shutil.rmtree(tmp_path / "state", ignore_errors=True)
