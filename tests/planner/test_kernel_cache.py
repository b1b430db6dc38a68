"""A compiled kernel never runs stale code: an edit to any kernel source, however deep in the call chain, is
compiled in the next process, and an unedited tree loads everything from the cache.

The stale-code tests work on a copy of ``services/`` and ``common/`` whose kernels one subprocess compiled
(``warm``). Each edits one constant of that copy in place, in a callee two levels below the compiled function a
fresh subprocess calls, and checks that the result follows the edit:

- ``fused_expand``: a caller in another file (``search/cache_probe.py``, written into the copy, as
  ``fused_kernel.improve`` is) -> ``_grids_clear`` -> ``_rect_hits`` -> ``_occupied``, whose cell rounding is edited;
- ``fused_layout``: ``fused_expand._grids_clear`` -> ``_rect_hits`` -> ``_occupied`` on the grid ``P_FOOT_*``
  slots name; two slot numbers are swapped;
- a plugin kernel: ``fused_expand._clear`` -> ``collision_kernel.box_clear`` -> ``collision_kernel._height``, which
  is raised by 1 m.

The coverage tests check that the cache's key reads every module that uses numba, and the project modules those
import, and that every compiled kernel of the repository is cached under that key.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import pytest

from services.planner.search import fused_layout as layout

ROOT = Path(__file__).resolve().parents[2]
PROBE = '''"""A compiled caller of the fused search's grid check from another file, as ``fused_kernel.improve`` is."""
from numba import njit

from services.planner.search.fused_expand import _grids_clear


@njit(cache=True, nogil=True)
def grids(b, st, fp, ip, foot, body, fu, fv, ok):
    _grids_clear(b, st, fp, ip, (foot, body, fu, fv, fu, fv), ok)
    return ok[0]
'''

# Fills every slot by its number in the unedited layout, so a kernel that reads the edited layout reads another slot.
RUN = '''
import json, sys
import numpy as np
from services.planner.search import fused_expand, cache_probe

S = {slots!r}
fp, ip = np.zeros(S["FP_SIZE"]), np.zeros(S["IP_SIZE"], np.int64)
fp[S["P_FOOT_OX"]], fp[S["P_FOOT_OY"]], fp[S["P_FOOT_RES"]] = 0.0, 0.05, 0.1
fp[S["P_BODY_INV"]], fp[S["P_BODY_MIN"]] = 10.0, 0.5
ip[S["I_BODY_REACH"]] = 1
foot = np.zeros((10, 10), np.bool_)
foot[2, 3] = True  # the cell of (0.36, 0.26) with the unedited rounding and slots
b = np.zeros((S["ROWS"], 1))
b[S["X"]], b[S["Y"]] = 0.36, 0.26
st = np.zeros(8)
st[1], st[2] = 0.36, 0.26
one, z = np.zeros(1), np.zeros((1, 1), np.bool_)
hpad, high = np.zeros((12, 12)), np.full((12, 12), 10.0)  # flat ground, and bounds that make box_clear read it


def grids(entry):
    g = ip.copy()
    g[S["I_FOOT_GRID"]] = 1
    if entry == "probe":
        return bool(cache_probe.grids(b, st, fp, g, foot, z, one, one, np.ones(1, np.bool_)))
    ok = np.ones(1, np.bool_)
    fused_expand._grids_clear(b, st, fp, g, (foot, z, one, one, one, one), ok)
    return bool(ok[0])


def clear():
    g = ip.copy()
    g[S["I_BODY"]] = 1
    ok = fused_expand._clear(b, st, st, fp, g, hpad, high, high, one, one, np.array([0.0, 0.0, 0.0, -1.0, -1.0]),
                             np.zeros((2, 1, 1), np.float32),
                             (z, z, one, one, one, one))
    return bool(ok[0])


CALLS = {{"probe": lambda: grids("probe"), "grids": lambda: grids("grids"), "clear": clear}}
DISPATCHERS = {{"probe": cache_probe.grids, "grids": fused_expand._grids_clear, "clear": fused_expand._clear}}
out = {{}}
for name in {calls!r}:
    value = CALLS[name]()
    stats = DISPATCHERS[name].stats
    out[name] = {{"value": value, "hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values()),
                 "path": DISPATCHERS[name]._cache._cache_path}}
print(json.dumps(out))
'''

SLOTS = {k: getattr(layout, k) for k in ("FP_SIZE", "IP_SIZE", "ROWS", "X", "Y", "P_FOOT_OX", "P_FOOT_OY",
                                         "P_FOOT_RES", "P_BODY_INV", "P_BODY_MIN", "I_BODY_REACH", "I_FOOT_GRID",
                                         "I_BODY")}
ALL = ("probe", "grids", "clear")
# (file, text, replacement, the call that reaches it): each a constant two calls below the compiled function called
EDITS = {
    "fused_expand": ("services/planner/search/fused_expand.py", "c = np.int64(math.floor((x - ox) / res))",
                     "c = np.int64(math.floor((x - ox) / res + 0.5))", "probe"),
    "fused_layout": ("services/planner/search/fused_layout.py", "P_FOOT_OX, P_FOOT_OY, P_FOOT_RES",
                     "P_FOOT_OX, P_FOOT_RES, P_FOOT_OY", "grids"),
    "plugin_kernel": ("services/planner/plugins/collision_kernel.py", "    if math.isfinite(v):\n        return v\n",
                      "    if math.isfinite(v):\n        return v + 1.0\n", "clear"),
}


def run(tree: Path, cache: Path, calls: tuple[str, ...]) -> dict:
    """``calls`` in a fresh interpreter on ``tree``: {call: {value, hits, misses, path}} (hits and misses of
    numba's on-disk cache)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONPATH=str(tree), FOOTSTEP_CACHE_DIR=str(cache), PYTHONDONTWRITEBYTECODE="1")
    code = RUN.format(slots=SLOTS, calls=calls)
    r = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """(tree, cache, results): a copy of the package with the probe, its kernels compiled into ``cache``."""
    base = tmp_path_factory.mktemp("kernels")
    tree, cache = base / "tree", base / "cache"
    for name in ("services", "common"):
        shutil.copytree(ROOT / name, tree / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    (tree / "services/planner/search/cache_probe.py").write_text(PROBE)
    return tree, cache, run(tree, cache, ALL)


@contextmanager
def edited(tree: Path, path: str, old: str, new: str):
    """``tree/path`` with ``old`` replaced by ``new`` while inside; restored after."""
    f = tree / path
    text = f.read_text()
    assert text.count(old) == 1, f"{path} no longer holds {old!r} once"
    f.write_text(text.replace(old, new))
    try:
        yield
    finally:
        f.write_text(text)


def test_the_warm_copy_passes_the_checks_the_edits_flip(warm):
    _, _, first = warm
    assert first["probe"]["value"] is False and first["grids"]["value"] is False  # (0.36, 0.26) on the occupied cell
    assert first["clear"]["value"] is True  # flat ground below the body


def test_an_unedited_tree_loads_every_kernel_from_the_cache(warm):
    tree, cache, first = warm
    again = run(tree, cache, ALL)
    for name in ALL:
        assert again[name]["value"] == first[name]["value"]
        assert again[name]["misses"] == 0 and again[name]["hits"] > 0, (name, again[name])


@pytest.mark.parametrize("edit", list(EDITS))
def test_an_edit_two_calls_down_is_compiled_in_the_next_process(warm, edit):
    tree, cache, first = warm
    path, old, new, call = EDITS[edit]
    with edited(tree, path, old, new):
        after = run(tree, cache, (call,))[call]
    assert after["value"] != first[call]["value"], f"stale compiled code after editing {path}: {after}"
    assert after["misses"] > 0
    assert after["path"] != first[call]["path"]  # a directory of its own: the warm one stays for the unedited tree


def test_every_module_that_uses_numba_is_read_by_the_cache_key():
    from common.runtime.kernel_cache import kernel_modules
    uses = re.compile(r"^\s*(import numba|from numba\b)|\bnjit\b|numba\.(jit|vectorize|guvectorize|cfunc|stencil)",
                      re.M)
    found = {p.relative_to(ROOT).as_posix() for name in ("services", "common") for p in (ROOT / name).rglob("*.py")
             if uses.search(p.read_text())}
    found -= {"common/runtime/kernel_cache.py"}  # names numba, compiles nothing
    discovered = {p.relative_to(ROOT).as_posix() for p in kernel_modules(ROOT)}
    assert found - discovered == set()
    assert {"services/planner/search/fused_kernel.py", "services/planner/plugins/collision_kernel.py",
            "services/terrain/normal_kernels.py", "common/terrain/align_kernel.py"} <= discovered


def test_the_key_follows_a_new_kernel_module_and_what_it_imports(tmp_path):
    from common.runtime.kernel_cache import kernel_digest, kernel_sources
    for name in ("services", "common"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    before = kernel_digest(tmp_path)
    assert before == kernel_digest(ROOT)  # the key is the sources' content, wherever they are
    assert tmp_path / "services/planner/search/fused_layout.py" in kernel_sources(tmp_path)  # imported, no numba
    rules = tmp_path / "services/planner/plugins/new_rules.py"
    rules.write_text("LIMIT = 1.0\n")
    assert kernel_digest(tmp_path) == before  # a module no kernel imports
    kernel = tmp_path / "services/planner/plugins/new_kernel.py"
    kernel.write_text("import numba\n\nfrom services.planner.plugins.new_rules import LIMIT\n\n\n"
                      "@numba.njit(cache=True)\ndef f(x):\n    return x < LIMIT\n")
    with_kernel = kernel_digest(tmp_path)
    assert with_kernel != before and kernel in kernel_sources(tmp_path) and rules in kernel_sources(tmp_path)
    rules.write_text("LIMIT = 2.0\n")
    assert kernel_digest(tmp_path) not in (before, with_kernel)
    replan = tmp_path / "services/planner/replan.py"
    replan.write_text(replan.read_text() + "\n# no kernel imports the replanning\n")
    rules.write_text("LIMIT = 1.0\n")
    assert kernel_digest(tmp_path) == with_kernel


CHECK = '''
import importlib, importlib.util, json, sys
if {first!r} == "numba":
    import numba
elif {first!r} == "probe":  # a library asking whether numba is there, before anyone imports it
    import common
    assert importlib.util.find_spec("numba") is not None and "numba" not in sys.modules
from numba.core.registry import CPUDispatcher
from common.runtime.kernel_cache import ROOT, kernel_dir, kernel_modules
bad, seen, where = [], 0, str(kernel_dir())
for path in kernel_modules(ROOT):
    name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    mod = importlib.import_module(name)
    for obj in vars(mod).values():
        if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == name and obj._cache.__class__.__name__ != "NullCache":
            seen += 1
            if not obj._cache._cache_path.startswith(where):
                bad.append((name, obj.py_func.__name__, obj._cache._cache_path))
print(json.dumps({{"seen": seen, "bad": bad}}))
'''


@pytest.mark.parametrize("first", ["project", "numba", "probe"])
def test_every_cached_kernel_of_the_repository_is_kept_under_the_key(tmp_path, first):
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONPATH=str(ROOT), FOOTSTEP_CACHE_DIR=str(tmp_path))
    r = subprocess.run([sys.executable, "-c", CHECK.format(first=first)], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["seen"] > 40 and out["bad"] == []


def test_the_cache_lives_under_numba_cache_dir_when_the_user_set_one(monkeypatch, tmp_path):
    from common.runtime.kernel_cache import kernel_digest, kernel_dir
    monkeypatch.setenv("FOOTSTEP_CACHE_DIR", str(tmp_path / "footstep"))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert kernel_dir() == tmp_path / "footstep" / "numba" / kernel_digest()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert kernel_dir() == tmp_path / "numba" / "footstep" / kernel_digest()


def test_only_the_newest_key_directories_are_kept(tmp_path):
    from common.runtime.kernel_cache import KEEP, prune
    dirs = [tmp_path / (f"{i:x}" * 64)[:64] for i in range(KEEP + 3)]
    for age, d in enumerate(reversed(dirs)):
        (d / "services").mkdir(parents=True)
        os.utime(d, (1_000_000 + age, 1_000_000 + age))
    other = tmp_path / "not-a-key"
    other.mkdir()
    prune(tmp_path, dirs[-1])  # the one in use is kept even when it is the oldest
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*(d.name for d in dirs[:KEEP - 1]), dirs[-1].name,
                                                                  "not-a-key"])
