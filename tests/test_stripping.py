"""Tests of labkit.stripping on a tiny package (the plan, the stubs, the proof)."""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

from labkit.stripping import is_stub, plan_stripping, strip_package, strip_source, verify_stripped

CORE = '''
from numba import njit


def graded(x):
    """The answer students write."""
    return _core(x) * 2


def _core(x):
    y = x + 1
    return y * y


@njit(cache=True)
def _kernel(x):
    return _core(x)


_aliased = njit(_core)


def unrelated(x):
    return x - 1


def via_arg(x, f):
    return f(x)


def handed_on():
    return via_arg(1, graded)


class Model:
    fn = graded

    def __init__(self):
        self.v = 1

    @property
    def value(self):
        return _core(self.v)

    def run(self):
        return self.value + unrelated(1)
'''

GRADED = {"pkg.core": {"graded": "01_x"}}


def _package(root: Path, core: str = CORE) -> Path:
    (root / "pkg").mkdir(parents=True)
    (root / "pkg" / "__init__.py").write_text("")
    (root / "pkg" / "core.py").write_text(core)
    return root


def _plan(root: Path) -> dict[str, tuple[str, str]]:
    from labkit.callgraph import build_call_graph

    return plan_stripping(root, GRADED, build_call_graph(root, "pkg"))


def test_plan_stubs_cores_and_callers_and_keeps_the_rest(tmp_path: Path) -> None:
    """Are the graded function, its core, the kernels and every caller (a property read
    included) planned as stubs, and do helpers taking a function, and records naming one,
    stay?"""
    plan = _plan(_package(tmp_path))
    assert set(plan) == {
        "pkg.core:graded", "pkg.core:_core", "pkg.core:_kernel", "pkg.core:_aliased",
        "pkg.core:Model.value", "pkg.core:Model.run", "pkg.core:handed_on",
    }  # fmt: skip
    assert set(plan.values()) == {("graded", "01_x")}


def test_stripped_package_passes_the_proof_and_a_leak_fails_it(tmp_path: Path) -> None:
    """After strip_package, is every planned definition a stub (the kernel without its
    decorator, the alias a function), does verify_stripped find nothing, and does it name
    a core copied under a new name, a core put back, and a new caller of a stub?"""
    ref = _package(tmp_path / "ref")
    out = tmp_path / "out"
    shutil.copytree(ref, out)
    strip_package(out / "pkg", _plan(ref))
    text = (out / "pkg" / "core.py").read_text()
    tree = ast.parse(text)
    funcs = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    for name in ("graded", "_core", "_kernel", "_aliased", "value", "run", "handed_on"):
        assert is_stub(funcs[name]), name
    assert not is_stub(funcs["unrelated"])
    assert "@njit(cache=True)\ndef _kernel" not in text
    assert "_core is built on the graded function graded" in text
    assert '"""The answer students write."""' in text

    def verify(root: Path) -> list[str]:
        return verify_stripped(ref, root, GRADED, shared=(), package="pkg")

    assert verify(out) == []
    leak = out / "pkg" / "core.py"
    leak.write_text(text + "\n\ndef _helper_again(x):\n    y = x + 1\n    return y * y\n")
    assert verify(out) == ["pkg.core:_helper_again has the body of the stubbed pkg.core:_core"]
    leak.write_text(text.replace("def _core(x):", "def _core(x):\n    return x\n\n\ndef _was(x):"))
    assert verify(out) == ["pkg.core:_core computes part of graded and is not stubbed "
                           "(pkg.core:graded -> pkg.core:_core)"]  # fmt: skip
    leak.write_text(text + "\n\ndef sneaky(x):\n    return _kernel(x)\n")
    assert verify(out) == ["pkg.core:sneaky is not stubbed but calls the stub(s) pkg.core:_kernel"]


def test_strip_source_keeps_every_other_line() -> None:
    """Does strip_source change only the named bodies (a method, an assignment)?"""
    src = "x = 1\n\n\nclass A:\n    def m(self):\n        return 2\n\n\nb = A.m\n"
    out = strip_source(src, {"A.m": "no", "b": "no"})
    head = "x = 1\n\n\nclass A:\n    def m(self):\n        raise NotImplementedError('no')\n"
    assert out.startswith(head)
    assert "def b(*args, **kwargs):" in out


def test_every_listed_definition_exists_in_labkit() -> None:
    """Does every entry of DUPLICATES and DISPATCH, and every SHARED pattern, name (or match)
    a definition of labkit, so that a rename cannot leave a duplicate unlisted?"""
    import fnmatch

    from labkit.bundle import REPO
    from labkit.callgraph import build_call_graph
    from labkit.stripping import DISPATCH, DUPLICATES, SHARED

    graph = build_call_graph(REPO)
    assert [n for n in [*DUPLICATES, *DISPATCH] if n not in graph.defs] == []
    assert [p for p in SHARED if not fnmatch.filter(graph.defs, p)] == []
