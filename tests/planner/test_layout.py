"""The planner's package layout holds: each layer imports only layers below it, no module imports itself back
through others, no module grows past its size, every rule the compiled search restates names its copy, and
docs/architecture.md's tree names exactly the modules there are."""
from __future__ import annotations

import ast
import importlib
import inspect
from pathlib import Path

import pytest

from services.planner.search.fused_model import COMPILED_RULES

ROOT = Path(__file__).resolve().parents[2]
PLANNER = ROOT / "services" / "planner"

# bottom to top; a module may import its own package and any package of a lower rank
RANKS = {"core": 0, "placement": 1, "heuristic": 1, "plugins": 2, "verdicts": 2, "search": 3, "": 4}
# imports that still run upward, each with the reason and what removes it
KNOWN_UPWARD: dict[tuple[str, str], str] = {}
#: the most lines a module of services/ or common/ may have
MAX_LINES = 450
#: the most top-level modules services/planner may have (``__init__.py`` counted)
MAX_TOP_LEVEL = 10


def _modules() -> dict[str, Path]:
    out = {}
    for path in PLANNER.rglob("*.py"):
        rel = path.relative_to(PLANNER).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        out[".".join(parts)] = path
    return out


def _imports(path: Path, module_level_only: bool) -> set[str]:
    """services.planner modules that ``path`` imports (relative to services.planner)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if module_level_only else list(ast.walk(tree))
    if module_level_only:  # `if TYPE_CHECKING:` blocks and the like still count as module level
        nodes = [n for top in tree.body for n in ast.walk(top) if not isinstance(top, (ast.FunctionDef, ast.ClassDef))]
    names = _modules()
    found = set()
    for node in nodes:
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        for t in targets:
            if t.startswith("services.planner."):
                rel = t[len("services.planner."):]
                if rel in names:
                    found.add(rel)
    return found


def _package(module: str) -> str:
    """The layer a module (or package) belongs to; "" for the top-level modules."""
    first = module.split(".")[0]
    return first if first in RANKS else ""


def test_every_import_runs_down_the_layers():
    upward = []
    for mod, path in _modules().items():
        for dep in _imports(path, module_level_only=False):
            a, b = _package(mod), _package(dep)
            if a == b or RANKS[b] < RANKS[a]:
                continue
            if (mod, dep) not in KNOWN_UPWARD:
                upward.append(f"{mod} -> {dep}")
    assert not upward, "imports that run up or across the layers " + str(RANKS) + ": " + ", ".join(sorted(upward))


def test_no_module_level_import_cycle():
    mods = _modules()
    graph = {m: _imports(p, module_level_only=True) - {m} for m, p in mods.items()}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(m: str, trail: list[str]) -> bool:
        state[m] = 1
        for d in graph[m]:
            if state.get(d) == 1:
                cycle.extend(trail[trail.index(d):] + [m, d] if d in trail else [m, d])
                return True
            if d not in state and visit(d, trail + [m]):
                return True
        state[m] = 2
        return False

    for m in graph:
        if m not in state and visit(m, []):
            break
    assert not cycle, " -> ".join(cycle)


def _line_counts() -> dict[str, int]:
    """Lines per module of services/ and common/, by path from the repository root."""
    return {str(p.relative_to(ROOT)): len(p.read_text().splitlines())
            for top in ("services", "common") for p in (ROOT / top).rglob("*.py")}


def test_modules_stay_small():
    big = {m: n for m, n in _line_counts().items() if n > MAX_LINES}
    assert not big, f"modules over {MAX_LINES} lines: {big}"



def test_the_planner_keeps_few_top_level_modules():
    top = sorted(p.name for p in PLANNER.glob("*.py"))
    assert len(top) <= MAX_TOP_LEVEL, top


@pytest.mark.parametrize("cls", list(COMPILED_RULES), ids=lambda c: c.__name__)
def test_every_rule_the_compiled_search_restates_names_its_copy(cls):
    where = COMPILED_RULES[cls]
    assert f"``{where}``" in inspect.getdoc(cls), f"{cls.__name__}'s docstring does not name {where}"
    module, func = where.rsplit(".", 1)
    mod = importlib.import_module("services.planner." + module.replace("/", "."))
    assert callable(getattr(mod, func, None)), f"{where} does not exist"


def _tree(text: str) -> set[str]:
    """The modules the page's tree of ``services/planner/`` names, as paths relative to it (``search/fused.py``)."""
    lines = text.split("```\nservices/planner/\n", 1)[1].split("```", 1)[0].splitlines()
    named, folder = set(), ""
    for line in lines:
        entry = line.split()[0]
        if not line.startswith("    "):
            folder = entry if entry.endswith("/") else ""
        if entry.endswith(".py"):
            named.add(folder + entry)
    return named


def test_the_architecture_page_names_only_modules_that_exist():
    import re
    text = (ROOT / "docs" / "architecture.md").read_text()
    named = set(re.findall(r"(?<![\w/])((?:[a-z_]+/)*[a-z_]+\.py)\b", text))
    missing = [n for n in named if not (PLANNER / n).exists() and not (ROOT / n).exists()
               and not any(PLANNER.rglob(n)) and not any(ROOT.glob(f"*/{n}"))]
    assert not missing, missing
    gone = sorted(n for n in _tree(text) if not (PLANNER / n).is_file())
    assert not gone, f"docs/architecture.md's tree names modules that do not exist: {gone}"


def test_the_architecture_page_names_every_module():
    named = _tree((ROOT / "docs" / "architecture.md").read_text())
    modules = {str(p.relative_to(PLANNER)) for p in PLANNER.rglob("*.py") if p.name != "__init__.py"}
    unnamed = sorted(modules - named)
    assert not unnamed, f"docs/architecture.md's tree of services/planner/ leaves out: {unnamed}"
