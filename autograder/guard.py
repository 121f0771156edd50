"""Guards on labkit's reference implementations inside the sandboxed worker.

Each graded function not allowed for the submission is replaced, wherever
labkit holds it (module attributes, class attributes, dataclass defaults,
function defaults, module-level containers), by a *guard*:

* called from labkit's own code (a caller whose code object was collected
  from the labkit modules before student code ran) that the worker itself
  called -- no student frame anywhere up the stack -- it runs the reference,
  so labkit helpers that use a graded function keep working, but labkit
  code cannot launder the reference for a student (``run_call``, a
  ``ParticleFilter`` driven by student code);
* called from anywhere else it records the name (the function that made the
  call then scores 0: "calls labkit's reference implementation") and returns
  ``NotImplemented`` instead of a result. It does not raise, so that no
  traceback ever carries the guard's frame to student code.

A guard has no closure: the original function and the allow-list live in its
code object's constants, and a guard's globals are a private dict. The audit
hook (:func:`audit_rules`) refuses reading ``__code__`` of any function
defined in labkit, reading ``f_code`` of frames running labkit code (except
by a guard), and the ``gc`` functions that walk the heap, so a submission
cannot dig the original back out.
"""

from __future__ import annotations

import builtins
import importlib
import sys
import types
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["GuardState", "audit_rules", "install_guards", "labkit_snapshot"]

_TEMPLATE = """
def {name}(*args, **kwargs):
    import sys
    frame = sys._getframe(1)
    while frame is not None and frame.f_code in ("@@ALLOWED",)[0]:
        if frame.f_code in ("@@ENTRIES",)[0]:
            return ("@@ORIG",)[0](*args, **kwargs)
        frame = frame.f_back
    if frame is None or id(frame.f_globals) in ("@@TRUSTED",)[0]:
        return ("@@ORIG",)[0](*args, **kwargs)
    ("@@HIT",)[0]({name!r})
    return NotImplemented
"""
# The loop above: walk up through labkit's own frames; the call is labkit's own only when
# what called labkit is the worker itself (or nothing), never student code further up --
# or when one of those frames is a reference the submission may call (an allowed graded
# function: what it calls inside is part of what the submission was allowed).


class GuardState:
    """What the guards share with the audit hook.

    ``trusted`` holds the ids of the globals of code that may look at labkit's
    frames: the guards, and the worker's own error reporting (``traceback``).
    """

    def __init__(self, trusted_modules: tuple[str, ...] = ("autograder.worker", "traceback",
                                                           "linecache")) -> None:
        self.hits: set[str] = set()
        self.guard_globals: set[int] = {id(vars(sys.modules[m])) for m in trusted_modules
                                        if m in sys.modules}


def _labkit_modules() -> Iterator[types.ModuleType]:
    for name, mod in list(sys.modules.items()):
        if mod is not None and (name == "labkit" or name.startswith("labkit.")):
            yield mod


def _codes(code: types.CodeType, out: set[types.CodeType]) -> None:
    if code in out:
        return
    out.add(code)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            _codes(const, out)


def _functions_of(obj: Any) -> Iterator[types.FunctionType]:
    if isinstance(obj, types.FunctionType):
        yield obj
    elif isinstance(obj, staticmethod | classmethod):
        yield from _functions_of(obj.__func__)
    elif isinstance(obj, property):
        for f in (obj.fget, obj.fset, obj.fdel):
            yield from _functions_of(f)


def labkit_code_objects() -> frozenset[types.CodeType]:
    """Every code object of every function and method defined in the loaded labkit modules."""
    out: set[types.CodeType] = set()
    for mod in _labkit_modules():
        for value in list(vars(mod).values()):
            members = list(vars(value).values()) if isinstance(value, type) else [value]
            for member in members:
                for func in _functions_of(member):
                    if str(func.__module__).startswith("labkit"):
                        _codes(func.__code__, out)
                        wrapped = getattr(func, "py_func", None)
                        if isinstance(wrapped, types.FunctionType):
                            _codes(wrapped.__code__, out)
    return frozenset(out)


def _make_guard(name: str, orig: Callable[..., Any], allowed: frozenset[types.CodeType],
                state: GuardState, entries: frozenset[types.CodeType] = frozenset()
                ) -> Callable[..., Any]:
    import warnings

    with warnings.catch_warnings():  # the placeholders are not callable until substituted
        warnings.simplefilter("ignore")
        module = compile(_TEMPLATE.format(name=name), f"<guard of {name}>", "exec")
    code = next(c for c in module.co_consts if isinstance(c, types.CodeType))
    subs = {"@@ALLOWED": allowed, "@@ORIG": orig, "@@HIT": state.hits.add,
            "@@TRUSTED": state.guard_globals, "@@ENTRIES": entries}
    def put(c: Any) -> Any:  # the compiler may or may not fold ("@@X",)[0] to "@@X"
        if isinstance(c, str) and c in subs:
            return subs[c]
        if isinstance(c, tuple) and len(c) == 1 and isinstance(c[0], str) and c[0] in subs:
            return (subs[c[0]],)
        return c

    consts = tuple(put(c) for c in code.co_consts)
    scope = {"__builtins__": builtins, "__name__": getattr(orig, "__module__", "labkit")}
    state.guard_globals.add(id(scope))
    guard = types.FunctionType(code.replace(co_consts=consts), scope, name)
    guard.__module__ = getattr(orig, "__module__", "labkit")
    guard.__qualname__ = name
    guard.__doc__ = getattr(orig, "__doc__", None)
    return guard


def _swap(value: Any, table: dict[int, Any]) -> Any:
    return table.get(id(value), value)


def _replace_in(container: Any, table: dict[int, Any]) -> None:
    """Replace originals by guards in a module / class dict, container or defaults."""
    if isinstance(container, dict):
        for key, value in list(container.items()):
            if id(value) in table:
                container[key] = table[id(value)]
    elif isinstance(container, list):
        for i, value in enumerate(container):
            if id(value) in table:
                container[i] = table[id(value)]


Snapshot = tuple[frozenset[str], frozenset[types.CodeType]]


def _loaded() -> frozenset[str]:
    return frozenset(name for name, mod in sys.modules.items()
                     if mod is not None and (name == "labkit" or name.startswith("labkit.")))


def labkit_snapshot(previous: Snapshot | None = None) -> Snapshot:
    """The loaded labkit modules and their :func:`labkit_code_objects` (``previous`` if current).

    A fork server keeps one for its children (:func:`install_guards`).
    """
    if previous is not None and previous[0] == _loaded():
        return previous
    return _loaded(), labkit_code_objects()


def install_guards(graded: dict[str, str], allowed: set[str], state: GuardState,
                   snapshot: Snapshot | None = None) -> int:
    """Guard every graded function not in ``allowed``; returns how many places were patched.

    ``snapshot`` (:func:`labkit_snapshot`, taken by the fork server, which never
    runs student code) saves collecting labkit's code objects again, when the
    same labkit modules are loaded.
    """
    originals: dict[str, Any] = {}
    entries: set[types.CodeType] = set()
    for name, module in graded.items():
        try:
            func = getattr(importlib.import_module(module), name)
        except Exception:  # noqa: S112 - a module that does not import has nothing to guard
            continue
        if name in allowed:
            if isinstance(func, types.FunctionType):
                entries.add(func.__code__)
            continue
        originals[name] = func
    codes = labkit_snapshot(snapshot)[1]
    frozen = frozenset(entries)
    table = {id(orig): _make_guard(name, orig, codes, state, frozen)
             for name, orig in originals.items()}
    patched = 0
    for mod in _labkit_modules():
        for attr, value in list(vars(mod).items()):
            if id(value) in table:
                setattr(mod, attr, table[id(value)])
                patched += 1
            elif isinstance(value, dict | list):
                _replace_in(value, table)
            elif isinstance(value, tuple) and any(id(v) in table for v in value):
                setattr(mod, attr, tuple(_swap(v, table) for v in value))
            elif isinstance(value, type) and str(value.__module__).startswith("labkit"):
                patched += _patch_class(value, table)
            elif isinstance(value, types.FunctionType):
                _patch_defaults(value, table)
    return patched


def _patch_defaults(func: types.FunctionType, table: dict[int, Any]) -> None:
    if func.__defaults__ and any(id(v) in table for v in func.__defaults__):
        func.__defaults__ = tuple(_swap(v, table) for v in func.__defaults__)
    if func.__kwdefaults__:
        _replace_in(func.__kwdefaults__, table)


def _patch_class(cls: type, table: dict[int, Any]) -> int:
    patched = 0
    for attr, value in list(vars(cls).items()):
        if id(value) in table:
            setattr(cls, attr, table[id(value)])
            patched += 1
        for func in _functions_of(value):
            _patch_defaults(func, table)
    for f in getattr(cls, "__dataclass_fields__", {}).values():
        if id(f.default) in table:
            f.default = table[id(f.default)]
            patched += 1
    return patched


def audit_rules(state: GuardState) -> Callable[[str, tuple[Any, ...]], str]:
    """A check for the worker's audit hook: returns a refusal message, or ``""``."""
    heap = {"gc.get_objects", "gc.get_referrers", "gc.get_referents"}
    guards = state.guard_globals

    def check(event: str, args: tuple[Any, ...]) -> str:
        if event in heap:
            return f"the grading sandbox does not allow {event}"
        if event != "object.__getattr__" or len(args) < 2:
            return ""
        obj, attr = args[0], args[1]
        if attr == "__code__" and str(getattr(obj, "__module__", "")).startswith("labkit"):
            return "the grading sandbox does not allow reading the code of labkit's functions"
        if attr == "f_code":
            target = getattr(obj, "f_globals", None)
            name = target.get("__name__", "") if isinstance(target, dict) else ""
            if isinstance(name, str) and name.startswith("labkit"):
                reader = sys._getframe(2)  # 0: this check, 1: the audit hook, 2: the reader
                if id(reader.f_globals) not in guards:
                    return "the grading sandbox does not allow inspecting labkit's frames"
        return ""

    return check
