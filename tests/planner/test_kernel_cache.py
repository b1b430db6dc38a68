"""A cached compiled caller follows its callees' files: numba alone would keep running the old callee."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

CALLER = """
from numba import njit
import callee

@njit(cache=True)
def g():
    return callee.f()
"""

RUN = """
import sys
sys.path[:0] = [{tmp!r}, {root!r}]
import caller, callee
if {flush}:
    from services.planner.core.kernel_cache import flush_if_changed
    flush_if_changed(caller.g, (caller, callee))
print(caller.g())
"""


def call(tmp: Path, flush: bool) -> str:
    code = RUN.format(tmp=str(tmp), root=str(ROOT), flush=flush)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_a_cached_caller_is_recompiled_when_a_callee_in_another_file_changes(tmp_path):
    (tmp_path / "caller.py").write_text(CALLER)
    callee = tmp_path / "callee.py"
    callee.write_text(textwrap.dedent("from numba import njit\n\n@njit\ndef f():\n    return 1\n"))
    assert call(tmp_path, flush=True) == "1"
    callee.write_text(textwrap.dedent("from numba import njit\n\n@njit\ndef f():\n    return 2\n"))
    assert call(tmp_path, flush=False) == "1"  # numba's own cache: the stale callee
    assert call(tmp_path, flush=True) == "2"
    assert call(tmp_path, flush=True) == "2"  # and cached again from then on
