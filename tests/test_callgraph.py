"""Tests of labkit.callgraph on a tiny package written into tmp_path (the rules, one by one)."""

from __future__ import annotations

from pathlib import Path

import pytest

from labkit.callgraph import CallGraph, build_call_graph

CORE = '''
from numba import njit
from pkg.util import helper


def graded(x: "Shadow") -> float:
    return _core(x) + helper(x)


def _core(x):
    return x


@njit(cache=True)
def _kernel(x):
    return _core(x)


_aliased = njit(_core)
_table = {"a": _core, "b": graded}
_CONSTANT = 1e-4


def shadowed(_core):
    return _core(1)


class Model:
    def __init__(self):
        self.v = graded(1)

    @property
    def value(self):
        return _core(self.v)

    def run(self):
        return self.step() + self.value

    def step(self):
        return 1


class Shadow:
    pass
'''

UTIL = '''
import pkg.core as core
from pkg import core as again


def helper(x):
    return 0


def user(m):
    return core.graded(1) + again._core(2) + m.run()


def reads(m: "core.Model"):
    return m.value


def annotated(x: core.Shadow) -> core.Model:
    return x
'''

OTHER = '''
def plot(ax):
    return ax.step([1], [2])
'''


@pytest.fixture
def graph(tmp_path: Path) -> CallGraph:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "core.py").write_text(CORE)
    (pkg / "util.py").write_text(UTIL)
    (pkg / "other.py").write_text(OTHER)
    return build_call_graph(tmp_path, "pkg")


def test_names_resolve_through_imports_aliases_and_kernels(graph: CallGraph) -> None:
    """Are calls found through from-imports, module aliases, decorated kernels, kernels
    bound by assignment and dispatch tables, and is plain data not a node?"""
    e = graph.edges
    assert e["pkg.core:graded"] == {"pkg.core:_core", "pkg.util:helper"}
    assert e["pkg.core:_kernel"] == {"pkg.core:_core"}
    assert e["pkg.core:_aliased"] == {"pkg.core:_core"}
    assert e["pkg.core:_table"] == {"pkg.core:_core", "pkg.core:graded"}
    assert "pkg.core:_CONSTANT" not in graph.defs
    assert {"pkg.core:graded", "pkg.core:_core", "pkg.core:Model.run"} <= e["pkg.util:user"]
    assert graph.reachable(["pkg.core:_kernel"]) == {"pkg.core:_kernel", "pkg.core:_core"}


def test_parameters_and_annotations_are_not_uses(graph: CallGraph) -> None:
    """Does a parameter shadow the module's function of the same name, and is a type named
    only in an annotation not a use?"""
    assert graph.edges["pkg.core:shadowed"] == set()
    assert graph.edges["pkg.util:annotated"] == set()
    assert "pkg.core:Shadow" not in graph.edges["pkg.core:graded"]


def test_methods_properties_and_candidates(graph: CallGraph) -> None:
    """Do self.m resolve to the class's method, a class reach its constructor, a property read
    count as a call, and obj.m count as a likely call only from a module importing its class?"""
    assert graph.edges["pkg.core:Model.run"] == {"pkg.core:Model.step", "pkg.core:Model.value"}
    assert graph.calls["pkg.core:Model.run"] == {"pkg.core:Model.step", "pkg.core:Model.value"}
    assert graph.edges["pkg.core:Model"] == {"pkg.core:Model.__init__"}
    assert graph.calls["pkg.util:reads"] == {"pkg.core:Model.value"}  # a property read
    assert graph.calls["pkg.other:plot"] == {"pkg.core:Model.step"}  # any .step() may be it
    assert graph.likely_calls["pkg.other:plot"] == set()  # but other.py never imports core
    assert graph.likely_calls["pkg.util:user"] >= {"pkg.core:Model.run"}


def test_callers_and_paths(graph: CallGraph) -> None:
    """Are callers of a definition listed (a class not counting as naming its own methods),
    and is a shortest chain of calls given?"""
    callers = graph.callers(["pkg.core:_core"])
    assert set(callers) == {"pkg.core:graded", "pkg.core:_kernel", "pkg.core:_aliased",
                            "pkg.core:_table", "pkg.core:Model.value", "pkg.util:user"}  # fmt: skip
    assert "pkg.core:Model" not in graph.callers(["pkg.core:Model.__init__"])
    assert graph.path("pkg.util:user", "pkg.core:_core") == ["pkg.util:user", "pkg.core:_core"]
    assert graph.path("pkg.core:Model.__init__", "pkg.util:helper") == [
        "pkg.core:Model.__init__", "pkg.core:graded", "pkg.util:helper"]  # fmt: skip
    assert graph.path("pkg.util:helper", "pkg.core:graded") == []
