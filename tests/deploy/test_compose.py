"""docker-compose.yml checked without a Docker engine: the Compose spec, references, and every command's CLI."""
from __future__ import annotations

import argparse
import importlib
import json
import re
from importlib.metadata import version
from pathlib import Path
from typing import Any

import pytest
import yaml
import zenoh

from common.apps.cli import COMMANDS, SERVICES, VERBS, VerbParser

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker-compose.yml"
ROUTER = "router"


def load() -> dict[str, Any]:
    """The compose file as plain data, YAML merge keys resolved."""
    return yaml.safe_load(COMPOSE.read_text())


def footstep_services(doc: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Every service that runs the footstep image (all but the router)."""
    return {name: svc for name, svc in doc["services"].items() if not svc["image"].startswith("eclipse/zenoh")}


def command_module(command: list[str]) -> tuple[str, list[str]]:
    """(module, argv) that ``footstep COMMAND...`` dispatches to, as common.apps.cli does."""
    if command[0] == "service":
        assert command[1] in SERVICES, f"unknown service {command[1]!r}"
        return f"services.{command[1]}.__main__", command[2:]
    if command[0] in VERBS:
        return f"verb:{command[0]}", command[1:]
    assert command[0] in COMMANDS, f"unknown footstep command {command[0]!r}"
    return COMMANDS[command[0]][0], command[1:]


def parser_for(module: str) -> argparse.ArgumentParser | None:
    """The ``build_parser()`` beside the module's ``main``, or None while that module does not exist yet."""
    if module.startswith("verb:"):
        return VerbParser(module[5:])
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name and module.startswith(e.name):
            return None
        raise
    home = mod if hasattr(mod, "build_parser") else importlib.import_module(mod.main.__module__)
    return home.build_parser()


SERVICE_NAMES = {"terrain", "planner", "step_control", "params"}
STATE = "/var/lib/footstep"


@pytest.fixture(scope="module")
def doc():
    return load()


def _validate(text: str) -> None:
    cs = pytest.importorskip("compose_spec", reason="compose-spec is in the dev extra: pip install -e '.[dev]'")
    cs.PyOptions(apply_merge=True).from_yaml(text).validate()


def test_file_follows_the_compose_specification():
    _validate(COMPOSE.read_text())


@pytest.mark.parametrize("broken", [
    ("restart: unless-stopped", "restart: sometimes"),
    ("stop_grace_period: 10s", "stop_grace_perod: 10s"),
    ("condition: service_started", "condition: whenever"),
])
def test_validator_rejects_a_broken_copy(broken):
    old, new = broken
    text = COMPOSE.read_text()
    assert old in text
    with pytest.raises(ValueError):
        _validate(text.replace(old, new, 1))


def test_references_resolve(doc):
    services, volumes = doc["services"], doc.get("volumes") or {}
    for name, svc in services.items():
        for dep in svc.get("depends_on") or {}:
            assert dep in services, f"{name} depends on undefined service {dep}"
        for mount in svc.get("volumes") or []:
            source = mount.split(":")[0]
            if not source.startswith((".", "/")):
                assert source in volumes, f"{name} mounts undeclared volume {source}"
            elif source.startswith("."):
                assert (ROOT / source).exists(), f"{name} mounts missing file {source}"


def test_one_container_per_service_from_one_image(doc):
    mine = footstep_services(doc)
    assert set(mine) >= SERVICE_NAMES
    assert {svc["image"] for svc in mine.values()} == {"footstep:latest"}
    assert {svc["build"] for svc in mine.values()} == {"."}
    for name in SERVICE_NAMES:
        svc = mine[name]
        assert svc["restart"] == "unless-stopped"
        assert ROUTER in svc["depends_on"]
        assert "profiles" not in svc, f"{name} must start with a plain `docker compose up`"


def test_sim_sensor_only_in_the_demo_profile(doc):
    svc = doc["services"]["sim-sensor"]
    assert svc["profiles"] == ["demo"]
    assert svc["command"][0] == "sim-sensor"


def test_stateful_services_keep_state_on_a_named_volume(doc):
    for name in ("params", "terrain", "step_control"):
        svc = doc["services"][name]
        mounts = {m.split(":")[1]: m.split(":")[0] for m in svc["volumes"]}
        assert mounts.get(STATE) in doc["volumes"], f"{name} does not mount a named volume at {STATE}"


@pytest.mark.parametrize("name", sorted(SERVICE_NAMES | {"sim-sensor"}))
def test_command_parses_with_the_service_cli(doc, name):
    command = doc["services"][name]["command"]
    assert all(isinstance(a, str) for a in command)
    module, argv = command_module(command)
    parser = parser_for(module)
    if parser is None:
        pytest.skip(f"{module} does not exist yet")
    args = parser.parse_args(argv)
    assert args.mode == "client"
    assert args.connect == ["tcp/router:7447"]
    assert args.listen == []
    assert args.namespace == "footstep"
    for flag in ("--state-dir", "--journal", "--map-file"):
        if flag in argv:
            assert getattr(args, flag[2:].replace("-", "_")).startswith(STATE + "/"), f"{flag} is off the volume"


def test_router_is_zenohd_matching_the_python_zenoh(doc):
    router = doc["services"][ROUTER]
    image, tag = router["image"].split(":")
    assert image == "eclipse/zenoh"
    ours = version("eclipse-zenoh")
    assert tag.split(".")[:2] == ours.split(".")[:2], f"router {tag} vs eclipse-zenoh {ours}"
    assert "--no-multicast-scouting" in router["command"]


def test_router_config_has_no_scouting_and_no_rest(doc):
    router = doc["services"][ROUTER]
    source, target = router["volumes"][0].split(":")[:2]
    assert router["command"][router["command"].index("-c") + 1] == target
    cfg = zenoh.Config.from_file(str(ROOT / source))
    assert cfg.get_json("mode") == '"router"'
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert cfg.get_json("scouting/gossip/enabled") == "false"
    assert cfg.get_json("plugins") == "{}"
    assert '"enabled":false' in cfg.get_json("plugins_loading")
    (listen,) = json.loads(cfg.get_json("listen/endpoints"))
    assert listen.endswith(":7447")


def test_router_is_published_on_host_loopback_only(doc):
    for name, svc in doc["services"].items():
        for port in svc.get("ports") or []:
            assert str(port).startswith("127.0.0.1:"), f"{name} publishes {port} beyond loopback"


def test_dockerfile_builds_the_entrypoint_from_what_the_context_holds():
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11-slim-bookworm$", dockerfile, re.M)
    assert 'ENTRYPOINT ["footstep"]' in dockerfile
    setup_libs = re.search(r'SYS_LIBS="([^"]+)"', (ROOT / "scripts/setup.sh").read_text()).group(1).split()
    for lib in setup_libs:
        assert lib in dockerfile, f"{lib} (needed by open3d, see scripts/setup.sh) is not installed in the image"
    ignored = {line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()
               if line.strip() and not line.startswith("#")}
    for src in re.findall(r"^COPY (.+) \S+$", dockerfile, re.M):
        for path in src.split():
            assert (ROOT / path).exists(), f"the Dockerfile copies missing {path}"
            assert path not in ignored, f".dockerignore drops {path}, which the Dockerfile copies"
