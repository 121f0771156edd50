"""The import graph of labkit and autograder (module level, read with ``ast``) has no circle.

A circle hidden by an import inside a function is not caught here; a circle at module level
(``if``/``try`` blocks included) is, with the modules on it named.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in ("labkit", "autograder"):
        for path in (ROOT / pkg).rglob("*.py"):
            out[".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")] \
                = path
    return out


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps: set[str] = set()
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top = [n for stmt in tree.body for n in (
            ast.walk(stmt) if isinstance(stmt, ast.If | ast.Try) else [stmt])]
        for node in top:
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            deps |= {r for t in targets if (r := _resolve(t, modules)) is not None}
        graph[name] = deps - {name} - {p for p in deps if name.startswith(p + ".")}
    return graph


def _circle(graph: dict[str, set[str]]) -> list[str]:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(u: str) -> list[str]:
        state[u] = 1
        stack.append(u)
        for v in sorted(graph.get(u, ())):
            if state.get(v) == 1:
                return [*stack[stack.index(v):], v]
            if v not in state and (found := visit(v)):
                return found
        stack.pop()
        state[u] = 2
        return []

    for u in sorted(graph):
        if u not in state and (found := visit(u)):
            return found
    return []


def test_no_import_circle() -> None:
    """Does no module of labkit or autograder import itself through others at module level?"""
    graph = _graph()
    assert len(graph) > 50
    assert "autograder.scoring" in graph["autograder.feedback"]  # the edge that once closed one
    assert _circle(graph) == []


def test_a_circle_is_found() -> None:
    """Does the search find a circle when there is one (so the test above can fail)?"""
    assert _circle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
