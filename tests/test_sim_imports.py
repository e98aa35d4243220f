"""The import structure of sim/: no two modules import each other, no private names shared."""

from __future__ import annotations

import ast
from pathlib import Path

SIM = Path(__file__).resolve().parents[1] / "sim"


def sim_imports(path: Path) -> list[tuple[str, str]]:
    """(sim module, imported name) for every import of a sim module anywhere in ``path``
    (module level, functions, ``if TYPE_CHECKING:`` blocks); name "" for a whole module."""
    out: list[tuple[str, str]] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1 and node.module:
                mod = node.module.split(".")[0]
            elif node.level == 0 and node.module and node.module.split(".")[0] == "sim":
                mod = node.module.split(".")[1] if "." in node.module else ""
            elif node.level == 1:  # from . import robot
                out += [(a.name, "") for a in node.names]
                continue
            else:
                continue
            out += [(mod, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            out += [
                (a.name.split(".")[1], "")
                for a in node.names
                if a.name.startswith("sim.") and a.name.count(".") >= 1
            ]
    return out


def graph() -> dict[str, set[str]]:
    modules = {p.stem for p in SIM.glob("*.py")}
    edges: dict[str, set[str]] = {m: set() for m in modules}
    for m in modules:
        for target, _ in sim_imports(SIM / f"{m}.py"):
            if target in modules and target != m:
                edges[m].add(target)
    return edges


def test_sim_import_graph_has_no_cycle() -> None:
    edges = graph()
    # the parser sees imports
    assert edges["render"] and edges["resolve"] == {"mapfile", "officegen", "worlds"}
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(edges[m]):
            assert state.get(n) != 1, f"import cycle: {' -> '.join([*path, m, n])}"
            if n not in state:
                visit(n, [*path, m])
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [])


def test_no_sim_module_imports_another_ones_private_name() -> None:
    bad = [
        (p.stem, mod, name)
        for p in SIM.glob("*.py")
        for mod, name in sim_imports(p)
        if name.startswith("_")
    ]
    assert bad == []
