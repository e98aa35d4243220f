"""growsnn_torch's modules form an acyclic import graph and use each other's public names only.

Every ``import`` statement counts, at module level, inside functions and under
``TYPE_CHECKING``: a cycle hidden behind a lazy import is still a cycle."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = "growsnn_torch"
ROOT = Path(__file__).resolve().parent.parent / PACKAGE


def _imports(path: Path) -> list[tuple[str, str | None]]:
    """(imported module, imported name or None) for every import of a package module."""
    found: list[tuple[str, str | None]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(a.name, None) for a in node.names if a.name.startswith(PACKAGE + ".")]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and not (node.module or "").startswith(PACKAGE):
                continue
            base = f"{PACKAGE}.{node.module}" if node.level else node.module
            if node.level and node.module is None:
                base = PACKAGE
            for alias in node.names:
                submodule = f"{base}.{alias.name}"
                if (ROOT / f"{alias.name}.py").is_file() and base == PACKAGE:
                    found.append((submodule, None))  # `from . import growth`
                else:
                    found.append((base, alias.name))
    return found


def _graph() -> dict[str, list[tuple[str, str | None]]]:
    return {f"{PACKAGE}.{p.stem}": _imports(p) for p in sorted(ROOT.glob("*.py"))}


def test_the_parser_sees_the_package_imports() -> None:
    graph = _graph()
    assert ("growsnn_torch.growth", None) in graph["growsnn_torch.network"]
    assert ("growsnn_torch.config", "NetworkConfig") in graph["growsnn_torch.network"]
    assert len(graph) >= 15


def test_no_module_imports_another_modules_private_name() -> None:
    private = [
        f"{module} imports {name} from {source}"
        for module, imports in _graph().items()
        for source, name in imports
        if name is not None and name.startswith("_") and source != module
    ]
    assert not private, private


def test_the_import_graph_has_no_cycle() -> None:
    edges = {
        module: sorted({source for source, _ in imports if source != PACKAGE and source != module})
        for module, imports in _graph().items()
        if module != f"{PACKAGE}.__init__"
    }
    done: set[str] = set()

    def visit(module: str, path: list[str]) -> None:
        if module in path:
            raise AssertionError("import cycle: " + " -> ".join([*path, module]))
        if module in done:
            return
        for nxt in edges.get(module, []):
            visit(nxt, [*path, module])
        done.add(module)

    for module in edges:
        visit(module, [])
