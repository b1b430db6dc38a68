"""The compose file's secure profile: zenohd with the generated router config, services under their identities."""
from __future__ import annotations

from pathlib import Path

import yaml

from common.security.certs import SERVICES
from tests.deploy.test_compose import command_module, parser_for

ROOT = Path(__file__).resolve().parents[2]


def doc() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_secure_profile_runs_every_service_under_its_own_config_from_the_certs_volume():
    services = doc()["services"]
    secure = {n: s for n, s in services.items() if "secure" in (s.get("profiles") or [])}
    assert set(secure) == {"secure-init", "router-secure", *(f"{s}-secure" for s in SERVICES)}
    assert "certs" in doc()["volumes"]
    for name in SERVICES:
        svc = secure[f"{name}-secure"]
        assert "certs:/certs:ro" in svc["volumes"]
        assert "router-secure" in svc["depends_on"]
        module, argv = command_module(svc["command"])
        args = parser_for(module).parse_args(argv)
        assert args.zenoh_config == f"/certs/{name}.json5" and args.connect == [] and args.listen == []


def test_the_secure_router_is_zenohd_on_the_generated_config_and_certs_are_made_once():
    services = doc()["services"]
    router = services["router-secure"]
    assert router["image"].startswith("eclipse/zenoh:")
    assert router["command"][router["command"].index("-c") + 1] == "/certs/router.json5"
    assert router["depends_on"]["secure-init"]["condition"] == "service_completed_successfully"
    assert all(str(p).startswith("127.0.0.1:") for p in router["ports"])
    init = services["secure-init"]
    module, argv = command_module(init["command"])
    args = parser_for(module).parse_args(argv)
    assert args.dir == "/certs" and args.skip_existing and "router-secure" in args.hosts
    assert args.connect == ["tls/router-secure:7447"]


def test_skip_existing_keeps_the_certificates(tmp_path):
    from common.apps import secure_cli
    assert secure_cli.main(["init", str(tmp_path / "c")]) == 0
    key = (tmp_path / "c" / "robot-key.pem").read_bytes()
    assert secure_cli.main(["init", str(tmp_path / "c"), "--skip-existing"]) == 0
    assert (tmp_path / "c" / "robot-key.pem").read_bytes() == key
