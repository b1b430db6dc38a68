"""Every compiled kernel names its reference in one form, and the reference is tested equal to it (issue 26).

A kernel is a function under ``services/`` and ``common/`` compiled by numba's ``njit``, as a decorator or as
``name = njit(...)(function)``, found by reading the code. Its docstring (for the second form, its ``#:``
comment) holds one line ``Reference: package.module:QualName`` naming the Python or numpy function that computes
the same thing: every public kernel has exactly one, a private helper may have one. The reference must import,
be callable, be neither the kernel nor a Python function that calls it, and be proven equal to it, one of:

- **compiled from it**: the kernel is ``njit(reference)``, so its ``py_func`` is the reference itself;
- **a test**: a test function under ``tests/`` names the kernel (resolved through its file's imports) or a Python
  function that calls it (the kernel's entry point, by name), and names the reference (its last name);
- **run inside proven kernels**: no Python function calls the kernel, and every kernel that calls it is proven,
  so the tests of those run it (the compiled search's expansion, under ``fused_kernel.improve``'s test).
"""
from __future__ import annotations

import ast
import importlib
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("services", "common")
REFERENCE_LINE = re.compile(r"^\s*Reference:(.*)$", re.M)
FORM = re.compile(r"^\s([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*):([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)$")
#: numba's other ways to compile a function, which this test would not see as kernels.
OTHER_COMPILERS = {"jit", "generated_jit", "vectorize", "guvectorize", "cfunc", "stencil"}

@dataclass
class Source:
    """One parsed file: its module name, tree and the module each imported name stands for."""

    module: str
    path: Path
    tree: ast.Module
    aliases: dict[str, str] = field(default_factory=dict)

    def dotted(self, expr: ast.AST) -> str | None:
        """The dotted name a Name or Attribute chain stands for (a bare name not imported: this module's)."""
        if isinstance(expr, ast.Name):
            return self.aliases.get(expr.id, f"{self.module}.{expr.id}")
        if isinstance(expr, ast.Attribute):
            base = self.dotted(expr.value)
            return f"{base}.{expr.attr}" if base else None
        return None

    def named(self, node: ast.AST) -> tuple[set[str], set[str]]:
        """(dotted names, last names) of every Name and Attribute under ``node``."""
        dotted, last = set(), set()
        for n in ast.walk(node):
            if isinstance(n, (ast.Name, ast.Attribute)):
                d = self.dotted(n)
                if d:
                    dotted.add(d)
                last.add(n.id if isinstance(n, ast.Name) else n.attr)
        return dotted, last


def _parse(path: Path, root: Path) -> Source:
    rel = path.relative_to(root).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    src = Source(".".join(parts), path, ast.parse(path.read_text(), str(path)))
    package = parts if rel.name == "__init__" else parts[:-1]
    for node in ast.walk(src.tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                top = a.name.split(".")[0]
                src.aliases[a.asname or top] = a.name if a.asname else top
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[:len(package) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            for a in node.names:
                src.aliases[a.asname or a.name] = f"{base}.{a.name}"
    return src


@cache
def _sources(where: tuple[str, ...]) -> tuple[Source, ...]:
    paths = (p for d in where for p in sorted((ROOT / d).rglob("*.py")) if "__pycache__" not in p.parts)
    return tuple(_parse(p, ROOT) for p in paths)


@cache
def _njit_sources() -> tuple[Source, ...]:
    """The files of services/ and common/ whose text names ``njit``, the only ones that can hold a kernel: the
    kernels are listed at collection, in every pytest process, and parsing all 200 files there took 2.4 s."""
    return tuple(_parse(p, ROOT) for d in PACKAGES for p in sorted((ROOT / d).rglob("*.py"))
                 if "__pycache__" not in p.parts and "njit" in p.read_text())


def _is_njit(expr: ast.AST) -> bool:
    f = expr.func if isinstance(expr, ast.Call) else expr
    return (isinstance(f, ast.Name) and f.id == "njit") or (isinstance(f, ast.Attribute) and f.attr == "njit")


@dataclass
class Kernel:
    module: str
    name: str
    doc: str
    source: Source
    wraps: ast.expr | None = None  # the function ``name = njit(...)(function)`` compiles

    @property
    def key(self) -> str:
        return f"{self.module}:{self.name}"

    @property
    def target(self) -> str:
        return f"{self.module}.{self.name}"


def _doc_comment(src: Source, node: ast.AST) -> str:
    """The ``#:`` lines right above a statement (Sphinx's documentation comment of an assignment)."""
    lines = src.path.read_text().splitlines()[:node.lineno - 1]
    out: list[str] = []
    while lines and lines[-1].lstrip().startswith("#:"):
        out.insert(0, lines.pop().lstrip()[2:])
    return "\n".join(out)


@cache
def kernels() -> dict[str, Kernel]:
    """Every njit function of services/ and common/, by ``module:name``."""
    found: dict[str, Kernel] = {}
    for src in _njit_sources():
        for node in src.tree.body:
            if isinstance(node, ast.FunctionDef) and any(_is_njit(d) for d in node.decorator_list):
                k = Kernel(src.module, node.name, ast.get_docstring(node) or "", src)
            elif (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
                  and isinstance(node.value, ast.Call) and node.value.args
                  and (_is_njit(node.value.func) if isinstance(node.value.func, ast.Call)
                       else _is_njit(node.value))):
                k = Kernel(src.module, node.targets[0].id, _doc_comment(src, node), src, node.value.args[0])
            else:
                continue
            found[k.key] = k
    return found


def _functions(tree: ast.AST, prefix: str = "") -> Iterator[tuple[str, ast.FunctionDef]]:
    """(qualified name, node) of every function and method, nested ones included."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield prefix + node.name, node
            yield from _functions(node, f"{prefix}{node.name}.<locals>.")
        elif isinstance(node, ast.ClassDef):
            yield from _functions(node, f"{prefix}{node.name}.")


@cache
def callers() -> dict[str, tuple[set[str], set[str]]]:
    """Per kernel key: (the kernels that call it, the Python functions that do, as ``module:qualname``)."""
    by_target = {k.target: k.key for k in kernels().values()}
    out: dict[str, tuple[set[str], set[str]]] = {key: (set(), set()) for key in kernels()}
    for src in _sources(PACKAGES):
        for qual, fn in _functions(src.tree):
            dotted, _ = src.named(fn)
            me = f"{src.module}:{qual}"
            for target in dotted & by_target.keys():
                key = by_target[target]
                if key == me:
                    continue
                out[key][0 if me in kernels() else 1].add(me)
    return out


@cache
def suite_tests() -> tuple[tuple[str, set[str], set[str]], ...]:
    """(``path::name``, dotted names, last names) of every test function under tests/."""
    out = []
    for src in _sources(("tests",)):
        for qual, fn in _functions(src.tree):
            if fn.name.startswith("test"):
                out.append((f"{src.path.relative_to(ROOT)}::{qual}", *src.named(fn)))
    return tuple(out)


def reference_of(k: Kernel) -> tuple[str, str] | None:
    """(module, qualname) of the kernel's Reference line, None without one; fails on a malformed or extra line."""
    lines = REFERENCE_LINE.findall(k.doc)
    assert len(lines) <= 1, f"{k.key} has {len(lines)} Reference lines, one is the form"
    if not lines:
        return None
    m = FORM.match(lines[0])
    assert m, f"{k.key}: 'Reference:{lines[0]}' is not 'Reference: package.module:QualName'"
    return m.group(1), m.group(2)


def resolve(module: str, qualname: str) -> object:
    obj = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def proof(key: str, seen: frozenset[str] = frozenset()) -> str | None:
    """How the kernel is proven equal to its reference (see the module docstring), None when it is not."""
    k = kernels()[key]
    ref = reference_of(k)
    if ref is not None and k.wraps is not None and k.source.dotted(k.wraps) == ".".join(ref):
        return "compiled from it"
    by_kernels, by_python = callers()[key]
    if ref is not None:
        ref_last = ref[1].split(".")[-1]
        entries = {q.split(":")[1].split(".")[-1] for q in by_python} - {ref_last}
        for test, dotted, last in suite_tests():
            if ref_last in last and (k.target in dotted or entries & last):
                return f"tested by {test}"
    inside = by_kernels and not by_python and key not in seen
    if inside and all(proof(c, seen | {key}) for c in sorted(by_kernels)):
        return f"run inside {', '.join(sorted(by_kernels))}"
    return None


CHECKED = sorted(kernels())


@pytest.mark.parametrize("key", CHECKED)
def test_kernel_names_its_reference_and_is_tested_equal_to_it(key):
    k = kernels()[key]
    ref = reference_of(k)
    if ref is None:
        assert k.name.startswith("_"), f"{key} is public and has no 'Reference: package.module:QualName' line"
        return
    try:
        obj = resolve(*ref)
    except (ImportError, AttributeError) as e:
        pytest.fail(f"{key}: its reference {':'.join(ref)} does not exist ({e})")
    assert callable(obj), f"{key}: its reference {':'.join(ref)} is not callable"
    kernel = resolve(k.module, k.name)
    assert obj is not kernel, f"{key} names itself as its reference"
    assert ":".join(ref) not in callers()[key][1], \
        f"{key}: {':'.join(ref)} calls the kernel; name the Python or numpy function it restates"
    if k.wraps is not None:
        assert kernel.py_func is obj, f"{key} compiles {ast.unparse(k.wraps)}, not its reference {':'.join(ref)}"
    assert proof(key), (f"{key}: no test names both it (or a Python function calling it: "
                        f"{sorted(callers()[key][1]) or 'none'}) and {ref[1].split('.')[-1]}, and it is not run "
                        "only inside proven kernels")


def test_discovery_sees_every_compiled_function():
    """Discovery reads top-level ``@njit`` and ``njit(...)(f)``: each module names ``numba.njit`` once per kernel
    found in it, and none compiles any other way."""
    found: dict[str, int] = {}
    for k in kernels().values():
        found[k.module] = found.get(k.module, 0) + 1
    for src in _sources(PACKAGES):
        names = [d for n in ast.walk(src.tree) if isinstance(n, (ast.Name, ast.Attribute))
                 and (d := src.dotted(n)) and d.startswith("numba.")]
        other = sorted({d for d in names if d.split(".")[-1] in OTHER_COMPILERS})
        assert not other, f"{src.module} compiles with {other}, which this test does not read"
        assert names.count("numba.njit") == found.get(src.module, 0), \
            f"{src.module} uses njit {names.count('numba.njit')} times, {found.get(src.module, 0)} kernels found"
    assert len(CHECKED) > 30

