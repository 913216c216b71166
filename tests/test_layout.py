"""The package's layout: no import cycles between its parts and no private names imported from
another part (a part is a subpackage such as ``navhrl.trainers`` or a top-level module such as
``navhrl.io``)."""

from __future__ import annotations

import ast
from pathlib import Path

import navhrl

ROOT = Path(navhrl.__file__).parent


def _part(module: str) -> str:
    """``navhrl.trainers.learner`` -> ``navhrl.trainers``; ``navhrl.io`` -> ``navhrl.io``."""
    parts = module.split(".")
    if len(parts) > 2 or (ROOT / parts[-1]).is_dir():
        return ".".join(parts[:2])
    return module


def _imports() -> list[tuple[str, str, list[str]]]:
    """``(importing module, imported navhrl module, imported names)`` of every module."""
    found = []
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        module = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module.startswith("navhrl"):
                    found.append((module, node.module, [a.name for a in node.names]))
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.startswith("navhrl."):
                        found.append((module, alias.name, []))
    return found


def test_no_import_cycle_between_the_parts() -> None:
    graph: dict[str, set[str]] = {}
    for source, target, _ in _imports():
        a, b = _part(source), _part(target)
        if a != b and a != "navhrl" and b != "navhrl":
            graph.setdefault(a, set()).add(b)
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            assert state.get(nxt) != 1, "import cycle: " + " -> ".join([*path, node, nxt])
            if nxt not in state:
                visit(nxt, [*path, node])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    assert "navhrl.trainers" in graph and "navhrl.stages" in graph  # the walk saw the parts


def test_no_private_name_is_imported_from_another_part() -> None:
    private = [
        f"{source} imports {name} from {target}"
        for source, target, names in _imports()
        for name in names
        if name.startswith("_") and _part(source) != _part(target)
    ]
    assert private == []
