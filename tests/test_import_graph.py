"""The module import graph of the project's packages: no cycles, no private names across modules.

Every import counts, also those inside functions and under ``if TYPE_CHECKING:``: a cycle
that only shows at run time, or only to a type checker, is still two modules that each need
the other. Parsed with ``ast`` (nothing is imported), so the test sees what the source says.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("growsnn_torch", "sim", "reproduce")


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of :data:`PACKAGES`."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _package_of(module: str) -> str:
    """The package a module's relative imports start from."""
    is_init = MODULES[module].name == "__init__.py"
    return module if is_init else module.rpartition(".")[0]


def _imports(module: str) -> list[tuple[str, str | None, int]]:
    """(imported module, imported name or None, line) for every import statement in
    ``module``, relative ones resolved; only targets inside :data:`PACKAGES`."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    out: list[tuple[str, str | None, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                package = _package_of(module).split(".")
                package = package[: len(package) - (node.level - 1)]
                base = ".".join([*package, *([base] if base else [])])
            for alias in node.names:
                out.append((base, alias.name, node.lineno))
    return [t for t in out if t[0].split(".")[0] in PACKAGES]


def _edges(module: str) -> set[str]:
    """The project modules ``module`` imports (a name that is a submodule counts as it)."""
    out = set()
    for target, name, _ in _imports(module):
        sub = f"{target}.{name}" if name else None
        if sub in MODULES:
            out.add(sub)
        elif target in MODULES:
            out.add(target)
    out.discard(module)
    return out


def _cycles() -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    graph = {m: _edges(m) for m in MODULES}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for m in MODULES:
        if m not in index:
            visit(m)
    return found


def _private_imports(package: str) -> list[str]:
    """``from x import _name`` in ``package`` where ``_name`` belongs to another module. A
    private submodule imported from inside its own package (``from . import _pybullet``) is
    that package's own business and allowed."""
    bad = []
    for module in [m for m in MODULES if m.split(".")[0] == package]:
        for target, name, line in _imports(module):
            if not name or not name.startswith("_") or name.startswith("__"):
                continue
            sub = f"{target}.{name}"
            if sub in MODULES and module.startswith(f"{target}."):
                continue
            bad.append(f"{MODULES[module].relative_to(ROOT)}:{line}: from {target} import {name}")
    return bad


def test_the_graph_sees_function_level_and_type_checking_imports() -> None:
    """The parser must find an import inside a function and one under TYPE_CHECKING: a
    module of this repository has each (so the check below is not blind to them)."""
    kinds = {"function": False, "type_checking": False}
    for path in MODULES.values():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            inner = [n for n in ast.walk(node) if isinstance(n, ast.Import | ast.ImportFrom)]
            if isinstance(node, ast.FunctionDef) and inner:
                kinds["function"] = True
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test) and inner:
                kinds["type_checking"] = True
        if all(kinds.values()):
            break
    assert all(kinds.values()), kinds
    assert "reproduce.runner" in _edges("reproduce.tracking")


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_cycles(package: str) -> None:
    cycles = [c for c in _cycles() if any(m.split(".")[0] == package for m in c)]
    assert not cycles, f"{package}: modules importing each other: {cycles}"


@pytest.mark.parametrize("package", PACKAGES)
def test_no_private_names_across_modules(package: str) -> None:
    bad = _private_imports(package)
    assert not bad, f"{package}: private names imported from another module: {bad}"
