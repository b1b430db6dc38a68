#!/usr/bin/env bash
# The independent rmw_zenoh implementation the interop checks talk to (pyzeros: its own CDR and type hashes), in
# a virtual environment of its own (.venv-interop), so that it is never a dependency of the project. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv-interop/bin/python ] || ! .venv-interop/bin/python -c "import pyzeros" 2>/dev/null; then
  echo "setup-interop: creating .venv-interop with pyzeros (about a minute the first time)"
  $PY -m venv .venv-interop
  .venv-interop/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv-interop/bin/python -m pip install -q "pyzeros==0.1.0"
fi
.venv-interop/bin/python -c "import pyzeros" >/dev/null
echo "setup-interop: ready (.venv-interop/bin/python)"
