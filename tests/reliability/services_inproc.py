"""The four services built in this process, each on its own isolated peer session (loopback, a free port)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from common.model.schemas import schema_path
from common.runtime.service import Service
from common.runtime.zenoh_session import session_options
from tests.procs import free_port


def _args(ns: str, **extra: Any) -> argparse.Namespace:
    return argparse.Namespace(connect=[], listen=[f"tcp/127.0.0.1:{free_port()}"], namespace=ns, zenoh_config=None,
                              rerun=["off"], mode="peer", **extra)


def build_services(tmp: Path, ns: str = "fuzz") -> dict[str, Any]:
    """{name: service object}; each has ``.svc`` (the Service) and is closed by ``close_services``."""
    from common.pluginlib.config import parameter_sets
    from services.params.service import ParamsService
    from services.planner.service import PlannerService
    from services.step_control.service import StepControlService
    from services.terrain.service import TerrainService
    out: dict[str, Any] = {}
    out["planner"] = PlannerService(_args(ns, params="default", queue_size=4, feedback_rate=10.0))
    out["params"] = ParamsService(_args(ns, state_dir=str(tmp / "params")))
    sc_params = parameter_sets()["step_control"].merged({"simulation": {"speed_factor": 0.01}})
    out["step_control"] = StepControlService(Service("step_control", _args(ns)), sc_params, tmp / "sc.journal")
    out["terrain"] = TerrainService(session_options(listen=f"tcp/127.0.0.1:{free_port()}", mode="peer",
                                                    namespace=ns))
    return out


def close_services(services: dict[str, Any]) -> None:
    for name, s in services.items():
        if name == "step_control":
            s.svc.close()
            s.close()
        elif name == "terrain":
            s.shutdown()
        else:
            s.svc.close()


def examples(schema: str | None) -> list[Any]:
    """The examples of a schema (``[{}]`` when the key has none)."""
    if schema is None:
        return [{}]
    doc = json.loads(schema_path(schema).read_text())
    return list(doc.get("examples") or [{}])
