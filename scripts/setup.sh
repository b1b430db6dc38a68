#!/usr/bin/env bash
# One-shot set-up on a fresh Debian/Ubuntu machine with Python 3.11+: the system libraries open3d needs,
# a virtual environment in .venv and the package with its test extras. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
SYS_LIBS="libusb-1.0-0 libgomp1 libgl1 libegl1 libx11-6"

missing=""
for lib in libusb-1.0.so.0 libgomp.so.1 libGL.so.1 libEGL.so.1 libX11.so.6; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || missing="yes"
done
if [ -n "$missing" ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "setup: installing system libraries for open3d: $SYS_LIBS"
  $SUDO apt-get install -y -q --no-install-recommends $SYS_LIBS >/dev/null 2>&1 || {
    $SUDO apt-get update -q >/dev/null
    $SUDO apt-get install -y -q --no-install-recommends $SYS_LIBS >/dev/null
  }
fi

if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)"
  $PY -m venv .venv
fi
stamp=.venv/.footstep-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "setup: installing the package and its dependencies into .venv (a few minutes the first time)"
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv/bin/python -m pip install -q -e ".[dev]"
  touch "$stamp"
fi
if ! command -v ip >/dev/null 2>&1 && [ -x /usr/bin/apt-get ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "setup: installing iproute2 (the separate-hosts test uses network namespaces)"
  $SUDO apt-get install -y -q --no-install-recommends iproute2 >/dev/null 2>&1 || true
fi
.venv/bin/python -c "import open3d, zenoh, rerun" >/dev/null
echo "setup: compiling the planner's and the terrain's kernels and building the shipped robots' step tables into the shared cache (FOOTSTEP_CACHE_DIR, else ~/.cache/footstep: numba/ and step_tables/; a minute or two the first time)"
.venv/bin/python -m services.planner.precompile
.venv/bin/python -c "from services.terrain.pipeline import warm_up; warm_up()"
echo "setup: ready (.venv/bin/footstep)"
