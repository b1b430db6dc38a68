"""A non-editable install works from any directory: ``footstep demo --scenario flat`` from an empty folder.

Lean on purpose: the package is built into a wheel and installed without dependencies into a fresh venv; the
heavy dependencies (numpy, open3d, rerun, zenoh) come from the running interpreter's site-packages through a
``.pth`` line, so nothing is downloaded twice. What the test checks is the package itself: its code, the
schemas and the default configuration that ship inside the wheel, and the console script. The installed copy
caches its compiled kernels under the same content key as the work tree (``common/runtime/kernel_cache.py``), so
the demo loads what the tree's runs compiled (``scripts/setup.sh``'s precompile, the other tests) instead of
compiling every kernel again.
"""
from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

from common.runtime.kernel_cache import kernel_dir
from tests.procs import ROOT, free_port

SHIP = ("pyproject.toml", "setup.py", "README.md", "LICENSE", "common", "services", "schemas", "config")


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    src.mkdir()
    for name in SHIP:  # build from a copy, so the build leaves nothing in the work tree
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(ROOT / name, src / name)
    wheels = tmp / "wheels"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(src)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    env_dir = tmp / "venv"
    venv.create(env_dir, with_pip=False)
    purelib = Path(sysconfig.get_path("purelib", vars={"base": str(env_dir), "platbase": str(env_dir)}))
    # the dependencies of the running interpreter, after the new environment's own site-packages
    (purelib / "zz_deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    py = env_dir / "bin" / "python"
    wheel = next(wheels.glob("footstep_planning-*.whl"))
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
                        "--no-index", str(wheel)], capture_output=True, text=True, timeout=300)
    if "no such option: --python" in r.stderr:  # pip < 22.3
        r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                            "--prefix", str(env_dir), str(wheel)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    empty = tmp / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "FOOTSTEP_CONFIG", "VIRTUAL_ENV")}
    return env_dir, empty, env


def test_the_wheel_is_used_not_the_work_tree(installed):
    env_dir, empty, env = installed
    r = subprocess.run([str(env_dir / "bin" / "python"), "-c",
                        "import common, common.model.schemas as s, common.pluginlib.config as c; "
                        "print(common.__file__); print(s.SCHEMA_DIR); print(c.default_config_dir())"],
                       cwd=empty, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    where, schemas, config = r.stdout.split()
    assert str(env_dir) in where and str(ROOT) not in where
    assert schemas.endswith("common/_data/schemas") and config.endswith("common/_data/config")
    r = subprocess.run([str(env_dir / "bin" / "footstep"), "--version"], cwd=empty, env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("footstep 0."), r


def test_the_wheel_shares_the_work_tree_s_compiled_kernels(installed):
    env_dir, empty, env = installed
    r = subprocess.run([str(env_dir / "bin" / "python"), "-c",
                        "from common.runtime import kernel_cache as k; print(k.ROOT); print(k.kernel_dir())"],
                       cwd=empty, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    root, where = r.stdout.split()
    assert str(env_dir) in root
    assert where == str(kernel_dir())


def test_demo_runs_from_an_empty_directory(installed):
    env_dir, empty, env = installed
    r = subprocess.run([str(env_dir / "bin" / "footstep"), "demo", "--scenario", "flat", "--speed", "0.2",
                        "--listen", f"tcp/127.0.0.1:{free_port()}", "--namespace", "installtest",
                        "--state-dir", str(empty.parent / "state")],
                       cwd=empty, env=env, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "reached the goal" in r.stdout
    assert [p.name for p in empty.iterdir()] == ["demo.rrd"]  # its recording, nothing else
