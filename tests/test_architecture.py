"""The shape of the package (docs/ARCHITECTURE.md): no import cycles, no private names
taken across modules. The layering itself is the import-linter contract in
pyproject.toml, checked by ``lint-imports`` in .ci/run."""

from __future__ import annotations

import ast
from pathlib import Path

import grimp
import networkx as nx

import windward

SRC = Path(windward.__file__).parent


def _import_graph() -> nx.DiGraph:
    g = grimp.build_graph("windward", exclude_type_checking_imports=True)
    graph = nx.DiGraph()
    for module in g.modules:
        graph.add_node(module)
        for imported in g.find_modules_directly_imported_by(module):
            graph.add_edge(module, imported)
    return graph


def test_no_import_cycles():
    cycles = list(nx.simple_cycles(_import_graph()))
    assert cycles == [], f"import cycles: {cycles}"


def _private_imports(path: Path, root: Path = SRC) -> list[str]:
    """``from windward.x import _name`` lines of one file (``root``-relative names)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("windward"):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    where = f"{path.relative_to(root)}:{node.lineno}"
                    found.append(f"{where} {node.module}.{alias.name}")
    return found


def test_no_private_names_across_modules():
    found = [hit for path in sorted(SRC.rglob("*.py")) for hit in _private_imports(path)]
    assert found == []


def test_the_checks_see_what_they_check(tmp_path):
    """The two checks above fail on a planted cycle and a planted private import."""
    graph = _import_graph()
    assert graph.number_of_edges() > 50  # the graph really is windward's
    graph.add_edge("windward.geometry", "windward.scenario")
    assert list(nx.simple_cycles(graph))
    planted = tmp_path / "planted.py"
    planted.write_text("from windward.routing.costs import _private\n", encoding="utf-8")
    assert _private_imports(planted, tmp_path) == ["planted.py:1 windward.routing.costs._private"]
