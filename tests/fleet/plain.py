"""Services started the way a new user starts them: from one working directory, with no state flags."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from tests.procs import ROOT


def start_plain(cwd: Path, router_endpoint: str, service: str, ns: str, *extra: str,
                state_env: str | None = None) -> subprocess.Popen:
    """``footstep service SERVICE --namespace NS`` run in ``cwd`` with no --state-dir (and no FOOTSTEP_STATE_DIR
    unless ``state_env``), so its state goes wherever the defaults put it; output to ``cwd/NS-SERVICE.log``."""
    env = dict(os.environ)
    env.pop("FOOTSTEP_STATE_DIR", None)
    if state_env is not None:
        env["FOOTSTEP_STATE_DIR"] = state_env
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    log = open(cwd / f"{ns}-{service}.log", "ab")
    try:
        return subprocess.Popen([sys.executable, "-m", "common.apps.cli", "service", service, "--connect",
                                 router_endpoint, "--namespace", ns, *extra], cwd=cwd, env=env, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
    finally:
        log.close()
