"""A static call graph of a package, read from its source with the ``ast`` module.

Nodes are the package's definitions, named ``"module:qualname"``:

* module-level functions (``"labkit.geometry:se2_exp"``), numba kernels
  among them (``@njit`` leaves a ``FunctionDef``);
* methods (``"labkit.mcl:ParticleFilter.step"``);
* classes (``"labkit.grid:OccupancyGrid"``; a reference to a class reaches
  its ``__init__``, ``__post_init__``, ``__new__`` and ``__call__``);
* module-level names bound by an assignment that names a definition
  (``_kernel = njit(_core)``, a dispatch table ``{"systematic": _systematic}``):
  the value's references (a name bound to plain data is not a node).

An edge ``a -> b`` means that the source of ``a`` names ``b``: a call, or
any other use (a function passed as an argument, put in a table); the calls
(the callee of a ``Call``, a decorator, the read of a property) are also
kept apart. Names are
resolved through the module's own definitions, ``from labkit.x import y``,
``import labkit.x as m`` / ``from labkit import x`` followed by ``m.y``,
``self.y`` / ``cls.y`` / ``Class.y`` inside a class, and, for any other
``obj.y``, every method named ``y`` of the package's classes (the receiver's
type is not known, so all candidates count). Annotations are not uses, and a
name a function binds itself (a parameter, a local variable) shadows the
module's. Nested functions and lambdas belong to the definition that holds them.

The graph over-approximates what can run (every candidate method of an
attribute counts) and misses only dynamic look-ups (``getattr`` with a
computed name, ``importlib``), which labkit's numerical modules do not use.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["CallGraph", "Definition", "build_call_graph", "module_name"]

_CONSTRUCTORS = ("__init__", "__post_init__", "__new__", "__call__")
_PROPERTY = {"property", "functools.cached_property", "cached_property"}

Def = ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Assign | ast.AnnAssign


@dataclass(frozen=True)
class Definition:
    """One node of the graph: where it is defined and its AST node."""

    name: str  #: ``"module:qualname"``
    module: str
    qualname: str
    path: Path
    node: Def = field(compare=False, repr=False)


@dataclass
class CallGraph:
    """Definitions of a package and the names each one uses (see the module docstring)."""

    defs: dict[str, Definition]
    #: every use (calls and other references)
    edges: dict[str, set[str]]
    #: the uses that are calls (the callee of a ``Call``, or a decorator), a subset of ``edges``
    calls: dict[str, set[str]] = field(default_factory=dict)
    #: ``calls`` without the unlikely candidates of ``obj.name``: a method of a class
    #: whose module the caller's module neither is nor imports (``ax.step()`` in a
    #: plotting module is not the simulator's ``DiffDriveRobot.step``)
    likely_calls: dict[str, set[str]] = field(default_factory=dict)

    def reachable(self, start: Iterable[str], *, stop: Iterable[str] = ()) -> set[str]:
        """Nodes reachable from ``start`` (included), not expanding past those in ``stop``."""
        stops = set(stop)
        seen: set[str] = set()
        todo = [s for s in start if s in self.defs]
        while todo:
            node = todo.pop()
            if node in seen:
                continue
            seen.add(node)
            if node in stops:
                continue
            todo.extend(self.edges.get(node, ()))
        return seen

    def path(self, start: str, goal: str, *, stop: Iterable[str] = ()) -> list[str]:
        """A shortest chain of edges from ``start`` to ``goal`` (empty when there is none)."""
        stops = set(stop)
        parent: dict[str, str | None] = {start: None}
        frontier = [start]
        while frontier:
            nxt = []
            for node in frontier:
                if node == goal:
                    chain = [node]
                    while (prev := parent[chain[-1]]) is not None:
                        chain.append(prev)
                    return chain[::-1]
                if node in stops and node != start:
                    continue
                for succ in sorted(self.edges.get(node, ())):
                    if succ not in parent:
                        parent[succ] = node
                        nxt.append(succ)
            frontier = nxt
        return []

    def callers(
        self, targets: Iterable[str], *, calls_only: bool = False, likely: bool = False
    ) -> dict[str, set[str]]:
        """For each node naming (or, with ``calls_only``, calling) one of ``targets``: which.

        ``likely`` leaves out the unlikely calls (see :attr:`likely_calls`). A class
        does not count as naming its own methods.
        """
        wanted = set(targets)
        table = self.edges
        if calls_only:
            table = self.likely_calls if likely else self.calls
        elif likely:  # every use but the unlikely calls
            table = {n: e - (self.calls[n] - self.likely_calls[n]) for n, e in self.edges.items()}
        out: dict[str, set[str]] = {}
        for node, succ in table.items():
            hit = {t for t in succ & wanted if not t.startswith(node + ".")}
            if hit:
                out[node] = hit
        return out


def module_name(root: Path, path: Path) -> str:
    """Dotted module name of ``path`` inside the folder ``root`` that holds the package."""
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _top_level(body: list[ast.stmt]) -> Iterator[ast.stmt]:
    """Statements of a module or class body, looking into ``if`` / ``try`` blocks."""
    for stmt in body:
        if isinstance(stmt, ast.If):
            yield from _top_level(stmt.body)
            yield from _top_level(stmt.orelse)
        elif isinstance(stmt, ast.Try):
            yield from _top_level(stmt.body)
            for handler in stmt.handlers:
                yield from _top_level(handler.body)
            yield from _top_level(stmt.orelse)
            yield from _top_level(stmt.finalbody)
        else:
            yield stmt


def _assigned_names(stmt: ast.Assign | ast.AnnAssign) -> list[str]:
    targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
    return [t.id for t in targets if isinstance(t, ast.Name)]


@dataclass
class _Module:
    name: str
    path: Path
    tree: ast.Module
    #: local name -> node name (a definition of this or another module)
    names: dict[str, str] = field(default_factory=dict)
    #: local name -> module it stands for
    modules: dict[str, str] = field(default_factory=dict)

    #: this module and the package's modules it imports (or imports from), once scanned
    imported: set[str] = field(default_factory=set)

    def scanned(self) -> None:
        """Fill :attr:`imported` from the names and modules found."""
        from_names = (n.split(":")[0] for n in self.names.values())
        self.imported = {self.name, *self.modules.values(), *from_names}


def _scan_imports(mod: _Module, package: str, known_modules: set[str]) -> None:
    for stmt in ast.walk(mod.tree):
        if isinstance(stmt, ast.Import):
            for alias in stmt.names:
                if alias.name.split(".")[0] != package:
                    continue
                if alias.asname:
                    mod.modules[alias.asname] = alias.name
                else:  # "import labkit.geometry": "labkit" stands for the package
                    mod.modules[package] = package
        elif isinstance(stmt, ast.ImportFrom) and stmt.module and stmt.level == 0:
            if stmt.module.split(".")[0] != package:
                continue
            for alias in stmt.names:
                local = alias.asname or alias.name
                full = f"{stmt.module}.{alias.name}"
                if full in known_modules:
                    mod.modules[local] = full
                else:
                    mod.names[local] = f"{stmt.module}:{alias.name}"


def _walk_uses(node: ast.AST) -> Iterator[ast.AST]:
    """``ast.walk`` without the annotations (a type named in a hint is not a use)."""
    todo = [node]
    while todo:
        sub = todo.pop()
        yield sub
        for name, value in ast.iter_fields(sub):
            if name in ("annotation", "returns"):
                continue
            if isinstance(value, ast.AST):
                todo.append(value)
            elif isinstance(value, list):
                todo.extend(v for v in value if isinstance(v, ast.AST))


def build_call_graph(root: Path | str, package: str = "labkit") -> CallGraph:
    """Build the call graph of ``root/package`` (every ``.py`` file under it).

    Parameters
    ----------
    root : path
        The folder holding the package folder (the repository, or a bundle).
    package : str
        The package's name.

    Returns
    -------
    CallGraph
    """
    base = Path(root)
    files = sorted(p for p in (base / package).rglob("*.py") if "__pycache__" not in p.parts)
    modules = [
        _Module(module_name(base, p), p, ast.parse(p.read_text(encoding="utf-8"), str(p)))
        for p in files
    ]
    known = {m.name for m in modules}
    defs: dict[str, Definition] = {}
    bodies: dict[str, tuple[_Module, ast.AST, str | None]] = {}
    methods_by_name: dict[str, set[str]] = {}
    class_methods: dict[str, dict[str, str]] = {}
    properties: set[str] = set()
    for mod in modules:
        _scan_imports(mod, package, known)
        for stmt in _top_level(mod.tree.body):
            if isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                local_names = [stmt.name]
            elif isinstance(stmt, ast.Assign | ast.AnnAssign) and stmt.value is not None:
                local_names = _assigned_names(stmt)
            else:
                continue
            for local in local_names:
                name = f"{mod.name}:{local}"
                defs[name] = Definition(name, mod.name, local, mod.path, stmt)
                mod.names[local] = name
                bodies[name] = (mod, stmt, None)
            if isinstance(stmt, ast.ClassDef):
                table = class_methods.setdefault(f"{mod.name}:{stmt.name}", {})
                for sub in _top_level(stmt.body):
                    if isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef):
                        qual = f"{stmt.name}.{sub.name}"
                        name = f"{mod.name}:{qual}"
                        defs[name] = Definition(name, mod.name, qual, mod.path, sub)
                        bodies[name] = (mod, sub, f"{mod.name}:{stmt.name}")
                        table[sub.name] = name
                        if any(_dotted(d) in _PROPERTY for d in sub.decorator_list):
                            properties.add(name)
                        if not (sub.name.startswith("__") and sub.name.endswith("__")):
                            methods_by_name.setdefault(sub.name, set()).add(name)
    for mod in modules:
        mod.scanned()
    edges: dict[str, set[str]] = {}
    calls: dict[str, set[str]] = {}
    likely_calls: dict[str, set[str]] = {}
    for name, (mod, node, owner) in bodies.items():
        out: set[str] = set()
        called: set[str] = set()
        unlikely: set[str] = set()
        if isinstance(node, ast.ClassDef):
            table = class_methods.get(name, {})
            out |= {table[m] for m in _CONSTRUCTORS if m in table}
            # the class body outside its methods: bases, decorators, class attributes
            for sub in node.body:
                if not isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef):
                    _references(sub, mod, name, class_methods, methods_by_name, out, called,
                                unlikely)  # fmt: skip
            for expr in (*node.bases, *node.decorator_list):
                _references(expr, mod, None, class_methods, methods_by_name, out, called, unlikely)
        else:
            target = node.value if isinstance(node, ast.Assign | ast.AnnAssign) else node
            if target is not None:
                _references(target, mod, owner, class_methods, methods_by_name, out, called,
                            unlikely)  # fmt: skip
        out.discard(name)
        edges[name] = {o for o in out if o in defs}
        # reading a property runs it: a use of a property is a call
        calls[name] = {o for o in out if o in edges[name] and (o in called or o in properties)}
        likely_calls[name] = calls[name] - unlikely
    # a name bound to data (a constant, a tuple of strings) is not a definition
    data = {
        n for n, d in defs.items()
        if isinstance(d.node, ast.Assign | ast.AnnAssign) and not edges[n]
        and not any(isinstance(s, ast.Lambda) for s in ast.walk(d.node))
    }  # fmt: skip
    for n in data:
        del defs[n], edges[n], calls[n], likely_calls[n]
    return CallGraph(
        defs,
        {n: succ - data for n, succ in edges.items()},
        {n: succ - data for n, succ in calls.items()},
        {n: succ - data for n, succ in likely_calls.items()},
    )


def _references(
    node: ast.AST,
    mod: _Module,
    owner: str | None,
    class_methods: Mapping[str, Mapping[str, str]],
    methods_by_name: Mapping[str, set[str]],
    found: set[str],
    called: set[str],
    unlikely: set[str],
) -> None:
    """Add what ``node``'s source names to ``found``, what it calls to ``called``.

    ``unlikely`` gets the candidate methods of ``obj.name`` from modules that
    ``mod`` does not import.
    """
    nodes = list(_walk_uses(node))
    local = _local_names(node, nodes)
    callees: set[int] = set()
    for sub in nodes:
        if isinstance(sub, ast.Call):
            callees.add(id(sub.func))
        elif isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            callees.update(id(d.func if isinstance(d, ast.Call) else d) for d in sub.decorator_list)
    known = mod.imported
    for sub in nodes:
        hits: set[str] = set()
        if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Load):
            if sub.id in mod.names and sub.id not in local:
                hits = {mod.names[sub.id]}
        elif isinstance(sub, ast.Attribute):
            hits = _attribute(sub, mod, owner, class_methods, methods_by_name, local)
            if hits and hits <= methods_by_name.get(sub.attr, set()):
                unlikely |= {h for h in hits if h.split(":")[0] not in known}
        found |= hits
        if id(sub) in callees:
            called |= hits


def _attribute(
    node: ast.Attribute,
    mod: _Module,
    owner: str | None,
    class_methods: Mapping[str, Mapping[str, str]],
    methods_by_name: Mapping[str, set[str]],
    local: set[str],
) -> set[str]:
    value, attr = node.value, node.attr
    dotted = _dotted(value)
    if dotted is not None:
        head, *rest = dotted.split(".")
        if head in ("self", "cls") and not rest and owner is not None:
            table = class_methods.get(owner, {})
            if attr in table:
                return {table[attr]}
        elif head in local:
            pass  # a local object (it shadows any module or class): only the candidates below
        elif head in mod.modules:
            module = ".".join([mod.modules[head], *rest])
            return {f"{module}:{attr}"}
        elif not rest and head in mod.names and mod.names[head] in class_methods:
            table = class_methods[mod.names[head]]
            if attr in table:
                return {table[attr]}
    return set(methods_by_name.get(attr, ()))


def _local_names(node: ast.AST, nodes: list[ast.AST]) -> set[str]:
    """Return the names a function binds itself (parameters, assignments, loop targets).

    They shadow the module's. Empty for anything but a function or lambda; names
    bound by an import inside the function are not counted (they resolve as the
    import says).
    """
    if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
        return set()
    bound: set[str] = set()
    imported: set[str] = set()
    declared: set[str] = set()
    for sub in nodes:
        if isinstance(sub, ast.arg):
            bound.add(sub.arg)
        elif isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Store | ast.Del):
            bound.add(sub.id)
        elif isinstance(sub, ast.Import | ast.ImportFrom):
            imported |= {(a.asname or a.name).split(".")[0] for a in sub.names}
        elif isinstance(sub, ast.Global | ast.Nonlocal):
            declared |= set(sub.names)
        elif isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            if sub is not node:
                bound.add(sub.name)
    return bound - imported - declared


def _dotted(node: ast.expr) -> str | None:
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
        return ".".join(reversed(parts))
    return None
