"""Which code of a student's notebook is graded, and the one function that runs it.

The grader (batch and nbgrader), :mod:`labkit.student` (notebook 5's loader
and the demos), ``labkit check`` and the notebooks' own ``check`` cells all
select a notebook's code here and run it with :func:`run_units`, so that what
a check says is what the grader does.

The rule (also in each notebook's header and in ``docs/design.md``)
-------------------------------------------------------------------
The graded code of a notebook is, in notebook order:

1. the **setup cell** (nbgrader ``grade_id == "setup"``) and every **solution
   cell** (``solution: true``), each run whole, as the kernel runs it: a cell
   that raises keeps what it defined before the error (a try-out line after
   a ``def`` costs nothing but a note);
2. from **every other code cell** (cells the student added with "+", the
   notebook's own demo cells) its top-level *definitions*, each run on its
   own: ``def`` and ``class`` (whose decorators, defaults and annotations use
   only names the graded code above binds), ``import``, ``from ... import``,
   and constants,
   i.e. an assignment to plain names of a value written out with literals,
   operators and names the graded code above binds, where the only calls are
   numpy's and math's functions on literals (``EPS = 1e-9``,
   ``K = np.array([1.0, 2.0])``, ``TWO_PI = 2 * np.pi``,
   ``rng = np.random.default_rng(0)``); a ``try`` or ``if`` made only of such
   statements counts as one. Everything else (plots, prints, loops, calls of
   your functions, ``x = read_bag(path)``) is demo code and is not run.

Cells nbgrader locks besides the setup cell (the check and hidden-test
cells) are never run. IPython line magics and shell escapes (``%timeit``,
``!ls``) become ``pass``; a cell magic runs its body when it is Python
(``%%time``, ``%%timeit``, ``%%capture``) and skips the cell otherwise
(``%%bash``). A notebook without nbgrader metadata (another editor, cells
copied into a new notebook) has no setup or solution cells: its first code
cell is run whole as its setup, and the others are read by rule 2.

Why definitions and not whole cells: a helper, an import or a constant in a
new cell is part of the student's solution (refusing it cost 17 points for
one helper), while demo code may take minutes, read files or draw; running
only definitions keeps both the grader's time and its meaning fixed. Why not
only definitions from solution cells too: the kernel runs a solution cell
whole, and a function defined by a loop or a decorator must mean the same.

Which assignment a file is (:func:`identify`): its name, its folder's name,
the nbgrader grade ids it holds, then a name containing the assignment's
(``alice_01_motion.ipynb``, ``01_motion (1).ipynb``, as LMS downloads name
them). :func:`find_notebooks` looks for notebooks up to :data:`MAX_DEPTH`
folders down (a bundle's ``notebooks/NN/NN.ipynb`` handed in whole).

This module uses only the standard library: it runs inside the grader's
sandbox and in the student's kernel alike.
"""

from __future__ import annotations

import ast
import builtins
import dis
import json
import linecache
import re
import sys
import types
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from labkit.errors import StudentCodeError

__all__ = [
    "MAX_DEPTH",
    "MAX_NOTEBOOK_BYTES",
    "CodeUnit",
    "assignments",
    "GradedCode",
    "NotebookFormatError",
    "UnitError",
    "find_notebooks",
    "graded_code",
    "identify",
    "missing_names",
    "new_module",
    "read_notebook_json",
    "run_units",
    "top_level_names",
]

#: A notebook larger than this is refused unread.
MAX_NOTEBOOK_BYTES = 50 * 2**20
#: How many folders below a submission's root notebooks are looked for.
MAX_DEPTH = 4
#: Cell magics whose body is Python and runs (once) like a plain cell.
PYTHON_CELL_MAGICS = frozenset({"time", "timeit", "capture", "prun"})
#: A constant's value may call these modules' functions (by their usual names) on literals.
CONSTANT_MODULES = frozenset({"np", "numpy", "math"})
CONSTANT_BUILTINS = frozenset({"float", "int", "complex", "tuple", "frozenset", "range", "dict"})
_SKIP_DIRS = frozenset({".ipynb_checkpoints", "__pycache__", ".git", "__MACOSX", "figures"})


class NotebookFormatError(StudentCodeError):
    """A file is not a readable notebook (not JSON, too large, no cell list)."""


@dataclass(frozen=True)
class CodeUnit:
    """A piece of a notebook's graded code.

    Attributes
    ----------
    index : int
        The cell's index in the notebook (0-based, markdown cells counted).
    label : str
        The cell's nbgrader ``grade_id``, else ``"cell <index>"``.
    source : str
        Python source, magics removed; for a definitions unit the lines of
        the cell's other statements are blank, so line numbers stay the cell's.
    whole : bool
        True: run as one block (setup and solution cells). False: a cell's
        definitions, each statement run on its own.
    solution : bool
        Whether the cell is a solution cell (its callables are the student's
        functions of that notebook).
    """

    index: int
    label: str
    source: str
    whole: bool
    solution: bool = False

    def filename(self, origin: str = "") -> str:
        """The file name tracebacks show: ``<notebook path>#<label>``, or ``<cell <label>>``."""
        return f"{origin}#{self.label}" if origin else f"<cell {self.label}>"


@dataclass(frozen=True)
class UnitError:
    """A statement of the graded code that raised while it ran."""

    label: str
    error_type: str
    message: str
    line: int
    mro: tuple[str, ...] = ()

    def text(self) -> str:
        """One line: ``cell 'se2_exp', line 12: ZeroDivisionError: division by zero``."""
        where = f", line {self.line}" if self.line else ""
        return f"cell '{self.label}'{where}: {self.error_type}: {self.message}".rstrip(": ")


@dataclass(frozen=True)
class GradedCode:
    """The graded code of one notebook (see the module docstring for the rule).

    Attributes
    ----------
    units : tuple of CodeUnit
        In notebook order.
    grade_ids : tuple of str
        The nbgrader grade ids of its code cells (empty strings for cells without).
    notes : tuple of str
        What the student should know: cells that do not parse, skipped cell magics.
    cells : tuple of (int, str)
        Every code cell's index and source (for explaining a missing name).
    bound : frozenset of str
        The names the graded code binds at top level, as far as the source tells.
    """

    units: tuple[CodeUnit, ...]
    grade_ids: tuple[str, ...]
    notes: tuple[str, ...]
    cells: tuple[tuple[int, str], ...] = ()
    bound: frozenset[str] = frozenset()

    def where_defined(self, name: str) -> str:
        """Why ``name`` is not in the graded code although the notebook mentions it.

        Returns a sentence for feedback: the cell that binds ``name`` with
        demo code, or that no cell of the saved notebook binds it.
        """
        for index, source in self.cells:
            tree = _parse(_python_lines(source)[0])
            if tree is None:
                continue
            for node in tree.body:
                if name in _bound_names(node) and not _is_definition(node, set(self.bound)):
                    line = ast.get_source_segment(_python_lines(source)[0], node) or ""
                    line = line.splitlines()[0][:80] if line else ""
                    return (f"`{name}` is set in cell {index} by `{line}`, which does more than "
                            "define it, so the grader does not run it")  # fmt: skip
        return f"no cell of the saved notebook defines `{name}` at top level"


def read_notebook_json(path: Path) -> dict[str, object]:
    """Read a notebook file as JSON, bounded.

    Raises
    ------
    NotebookFormatError
        If it cannot be read, is larger than :data:`MAX_NOTEBOOK_BYTES`, is
        not JSON, or has no list of cells (the message names the file).
    """
    try:
        size = path.stat().st_size
        if size > MAX_NOTEBOOK_BYTES:
            msg = f"{path.name} is {size} bytes, more than the {MAX_NOTEBOOK_BYTES} allowed"
            raise NotebookFormatError(msg)
        with path.open("rb") as fh:
            raw = fh.read(MAX_NOTEBOOK_BYTES + 1)
        data = json.loads(raw.decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as err:
        msg = f"{path.name} is not a readable notebook (not valid JSON: {type(err).__name__})"
        raise NotebookFormatError(msg) from err
    if not isinstance(data, dict) or not isinstance(data.get("cells"), list):
        msg = f"{path.name} is not a notebook (no list of cells)"
        raise NotebookFormatError(msg)
    return data


# --------------------------------------------------------------------------- selection


def _nbgrader(cell: Mapping[str, object]) -> Mapping[str, object]:
    meta = cell.get("metadata")
    nb = meta.get("nbgrader") if isinstance(meta, dict) else None
    return nb if isinstance(nb, dict) else {}


def _text(cell: Mapping[str, object]) -> str:
    src = cell.get("source", "")
    return "".join(str(s) for s in src) if isinstance(src, list) else str(src)


def _python_lines(source: str) -> tuple[str, str]:
    """``(python source, note)``: magics removed; a non-Python cell magic empties the source."""
    lines = source.splitlines()
    first = lines[0].strip() if lines else ""
    if first.startswith("%%"):
        magic = first[2:].split()[0] if len(first) > 2 else ""
        if magic not in PYTHON_CELL_MAGICS:
            return "", f"a %%{magic} cell is not Python"
        lines = [""] + lines[1:]
    out = []
    for line in lines:
        body = line.lstrip()
        if body.startswith(("%", "!")):
            out.append(line[: len(line) - len(body)] + "pass  # IPython magic removed")
        else:
            out.append(line)
    return "\n".join(out) + "\n", ""


def _parse(source: str) -> ast.Module | None:
    try:
        return ast.parse(source)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return None


def _is_literal(node: ast.expr) -> bool:
    if isinstance(node, ast.Constant):
        return True
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return all(_is_literal(e) for e in node.elts)
    if isinstance(node, ast.Dict):
        return all(k is not None and _is_literal(k) for k in node.keys) and \
            all(_is_literal(v) for v in node.values)
    if isinstance(node, ast.UnaryOp):
        return _is_literal(node.operand)
    if isinstance(node, ast.BinOp):
        return _is_literal(node.left) and _is_literal(node.right)
    if isinstance(node, ast.Attribute):  # np.pi, np.float64
        return isinstance(node.value, ast.Name | ast.Attribute) and _is_literal_name(node.value)
    return False


def _is_literal_name(node: ast.expr) -> bool:
    while isinstance(node, ast.Attribute):
        node = node.value
    return isinstance(node, ast.Name)


def _root(node: ast.expr) -> str:
    while isinstance(node, ast.Attribute):
        node = node.value
    return node.id if isinstance(node, ast.Name) else ""


def _is_constant_value(node: ast.expr, bound: set[str]) -> bool:
    """A value written out: literals, names ``bound`` before, operators, numpy/math on literals."""
    for sub in ast.walk(node):
        if isinstance(sub, ast.Name) and sub.id not in bound and not hasattr(builtins, sub.id):
            return False
        if isinstance(sub, ast.Await | ast.Yield | ast.YieldFrom | ast.NamedExpr
                      | ast.ListComp | ast.SetComp | ast.DictComp | ast.GeneratorExp):
            return False
        if isinstance(sub, ast.Call):
            args = [*sub.args, *(k.value for k in sub.keywords)]
            callee = sub.func
            known = (isinstance(callee, ast.Attribute) and _root(callee) in CONSTANT_MODULES) \
                or (isinstance(callee, ast.Name) and callee.id in CONSTANT_BUILTINS)
            if not known or not all(_is_literal(a) for a in args):
                return False
    return True


def _uses_only(node: ast.expr, bound: set[str]) -> bool:
    """Whether every name ``node`` reads is ``bound`` (or a builtin)."""
    return all(sub.id in bound or hasattr(builtins, sub.id) for sub in ast.walk(node)
               if isinstance(sub, ast.Name))  # fmt: skip


def _evaluated_at_definition(node: ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef,
                             ) -> list[ast.expr]:  # fmt: skip
    """What a ``def`` or ``class`` statement evaluates when it runs: decorators, defaults, ..."""
    out = list(node.decorator_list)
    if isinstance(node, ast.ClassDef):
        return out + list(node.bases) + [k.value for k in node.keywords]
    args = node.args
    out += [*args.defaults, *(d for d in args.kw_defaults if d is not None)]
    every = [*args.posonlyargs, *args.args, *args.kwonlyargs, args.vararg, args.kwarg]
    out += [a.annotation for a in every if a is not None and a.annotation is not None]
    return out + ([node.returns] if node.returns is not None else [])


def _is_definition(node: ast.stmt, bound: set[str]) -> bool:
    """Whether a top-level statement is a definition (given the names ``bound`` before it)."""
    if isinstance(node, ast.Import | ast.ImportFrom):
        return True
    if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
        return all(_uses_only(e, bound) for e in _evaluated_at_definition(node))
    if isinstance(node, ast.Assign):
        return all(isinstance(t, ast.Name | ast.Tuple) and all(
            isinstance(e, ast.Name) for e in (t.elts if isinstance(t, ast.Tuple) else [t]))
            for t in node.targets) and _is_constant_value(node.value, bound)
    if isinstance(node, ast.AnnAssign):
        return isinstance(node.target, ast.Name) and (
            node.value is None or _is_constant_value(node.value, bound))
    if isinstance(node, ast.Try):
        body = [*node.body, *node.orelse, *node.finalbody,
                *(s for h in node.handlers for s in h.body)]
        return all(_is_definition(s, bound) or isinstance(s, ast.Pass) for s in body)
    if isinstance(node, ast.If):
        return _is_constant_value(node.test, bound) and all(
            _is_definition(s, bound) or isinstance(s, ast.Pass) for s in [*node.body, *node.orelse])
    return False


def _bound_names(node: ast.stmt) -> set[str]:
    """Top-level names a statement binds (``*`` for a star import)."""
    names: set[str] = set()
    if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
        return {node.name}
    if isinstance(node, ast.Import | ast.ImportFrom):
        for alias in node.names:
            names.add(alias.asname or alias.name.split(".")[0])
        return names
    for sub in ast.walk(node):
        if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Store):
            names.add(sub.id)
        elif isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(sub.name)
    return names


def top_level_names(source: str) -> list[str]:
    """Names a unit's source binds at top level, in order (none if it does not parse)."""
    tree = _parse(source)
    if tree is None:
        return []
    return list(dict.fromkeys(n for node in tree.body for n in sorted(_bound_names(node))
                              if n != "*"))  # fmt: skip


def _definitions_only(source: str, bound: set[str]) -> str:
    """The cell with every line outside its top-level definitions blanked; ``bound`` grows."""
    tree = _parse(source)
    if tree is None:
        return ""
    lines = source.splitlines()
    keep = [False] * len(lines)
    for node in tree.body:
        if not _is_definition(node, bound):
            continue
        bound |= _bound_names(node)
        start = min([node.lineno, *(d.lineno for d in getattr(node, "decorator_list", []))])
        for i in range(start - 1, (node.end_lineno or node.lineno)):
            keep[i] = True
    if not any(keep):
        return ""
    return "\n".join(line if k else "" for line, k in zip(lines, keep, strict=True)) + "\n"


def graded_code(notebook: Mapping[str, object]) -> GradedCode:
    """Select the graded code of a notebook (its parsed JSON) by the module docstring's rule."""
    raw = notebook.get("cells")
    cells = [c for c in raw if isinstance(c, dict)] if isinstance(raw, list) else []
    code = [(i, c) for i, c in enumerate(cells) if c.get("cell_type") == "code"]
    grade_ids = tuple(str(_nbgrader(c).get("grade_id") or "") for _, c in code)
    units: list[CodeUnit] = []
    notes: list[str] = []
    first = code[0][0] if code and not any(_nbgrader(c) for _, c in code) else -1
    bound: set[str] = set()  # names the graded code binds so far: a constant may use only those
    if first >= 0:
        notes.append("no nbgrader metadata (another editor?): ran the first code cell and the "
                     "definitions of the others")  # fmt: skip
    for i, cell in code:
        meta = _nbgrader(cell)
        grade_id = str(meta.get("grade_id") or "")
        label = grade_id or f"cell {i}"
        source, why = _python_lines(_text(cell))
        if why:
            notes.append(f"cell {i} was not run: {why}")
            continue
        if grade_id == "setup" or meta.get("solution") is True or i == first:
            units.append(CodeUnit(i, label, source, True,
                                  solution=grade_id != "setup" and i != first))
            bound |= set(top_level_names(source))
            continue
        if meta.get("locked") is True or meta.get("grade") is True:
            continue  # the notebook's own check and hidden-test cells
        if _parse(source) is None:
            if any(k in source for k in ("def ", "import ", "class ")):
                notes.append(f"cell {i} does not parse as Python, so nothing it defines is "
                             "graded")  # fmt: skip
            continue
        kept = _definitions_only(source, bound)
        if kept:
            units.append(CodeUnit(i, label, kept, False))
    if not code:
        notes.append("the notebook has no code")
    return GradedCode(tuple(units), grade_ids, tuple(notes),
                      tuple((i, _text(c)) for i, c in code), frozenset(bound))


# --------------------------------------------------------------------------- running


def new_module(name: str, path: str | None = None) -> types.ModuleType:
    """A fresh module for a notebook's code, registered in ``sys.modules``.

    Registered so that ``@dataclass``, ``typing.get_type_hints`` and pickling
    find the module of the classes the cells define, as in a kernel.
    """
    module = types.ModuleType(name)
    module.__dict__.update({"__builtins__": builtins, "display": _display,
                            "get_ipython": _no_ipython})
    if path is not None:
        module.__file__ = path
    sys.modules[name] = module
    return module


def _display(*args: object, **kwargs: object) -> None:
    """``display`` of a kernel, outside one: shows nothing."""


def _no_ipython() -> None:
    """``get_ipython()`` outside a kernel: there is none."""


def _error(unit: CodeUnit, filename: str, err: BaseException) -> UnitError:
    line = 0
    if isinstance(err, SyntaxError) and err.filename == filename:
        line = err.lineno or 0
    tb = err.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code.co_filename == filename:
            line = tb.tb_lineno
        tb = tb.tb_next
    try:
        message = str(err).strip().splitlines()[0][:300] if str(err).strip() else ""
    except BaseException:  # noqa: BLE001 - an exception whose __str__ fails
        message = "(message unavailable)"
    if isinstance(err, SyntaxError):
        message = f"{err.msg}"
    mro = tuple(c.__name__ for c in type(err).__mro__)
    return UnitError(unit.label, type(err).__name__, message, line, mro)


def _compile(tree: ast.Module, filename: str) -> types.CodeType:
    # dont_inherit: the student's code runs without this module's __future__ imports
    return compile(tree, filename, "exec", dont_inherit=True)


def run_units(namespace: dict[str, object], units: Iterable[CodeUnit], *,
              catch: type[BaseException] = Exception, origin: str = "") -> list[UnitError]:
    """Run graded code in ``namespace`` (a module's ``__dict__``); return what raised.

    A whole unit stops at its first error and keeps what it bound before
    it; a definitions unit runs each statement on its own. Errors of type
    ``catch`` are returned (the grader's worker passes ``BaseException``,
    so that ``SystemExit`` is one more error); others propagate. Code is
    compiled under :meth:`CodeUnit.filename` of ``origin`` (the notebook's
    path, so that a traceback names the notebook a function came from).
    """
    errors: list[UnitError] = []
    for unit in units:
        filename = unit.filename(origin)
        linecache.cache[filename] = (len(unit.source), None, unit.source.splitlines(True),
                                     filename)  # fmt: skip
        try:
            tree = ast.parse(unit.source, filename)
        except SyntaxError as err:
            errors.append(_error(unit, filename, err))
            continue
        blocks = [tree] if unit.whole else [ast.Module([s], []) for s in tree.body]
        for block in blocks:
            try:
                exec(_compile(block, filename), namespace)  # noqa: S102 - the student's code
            except catch as err:
                errors.append(_error(unit, filename, err))
                if unit.whole:
                    break
    return errors


# --------------------------------------------------------------------------- names a function needs


def _global_loads(code: types.CodeType) -> Iterator[str]:
    for ins in dis.get_instructions(code):
        if ins.opname in ("LOAD_GLOBAL", "LOAD_NAME") and isinstance(ins.argval, str):
            yield ins.argval
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from _global_loads(const)


def missing_names(func: Callable[..., object], graded: Mapping[str, object]) -> list[str]:
    """Globals ``func`` (and the helpers it calls) reads that ``graded`` does not define.

    Only names the function's own namespace has count (a name nobody
    defines is a ``NameError`` the visible cases show anyway). Helpers are
    followed through the function's globals, transitively.
    """
    code = getattr(func, "__code__", None)
    found = getattr(func, "__globals__", None)
    if not isinstance(code, types.CodeType) or not isinstance(found, dict):
        return []
    env: dict[str, object] = found
    missing: list[str] = []
    seen: set[int] = set()
    todo = [code]
    while todo:
        current = todo.pop()
        if id(current) in seen:
            continue
        seen.add(id(current))
        for name in _global_loads(current):
            if name not in env or hasattr(builtins, name):
                continue
            if name not in graded and name not in missing:
                missing.append(name)
            helper = env[name]
            helper_code = getattr(helper, "__code__", None)
            if isinstance(helper_code, types.CodeType) and getattr(helper, "__globals__", None) \
                    is env:  # fmt: skip
                todo.append(helper_code)
    return missing


# --------------------------------------------------------------------------- which notebook


_TOKEN = re.compile(r"(?<![0-9A-Za-z])({})(?![0-9A-Za-z])")


def identify(path: Path, grade_ids: Iterable[str], by_function: Mapping[str, str],
             notebooks: Iterable[str]) -> str | None:
    """The assignment (``"01_motion"``) a notebook file is, or None.

    Its file name, its folder's name, the grade ids it holds (a vote: a
    ``test_``/``check_`` id counts for its function's notebook), then a
    file name that contains an assignment's name as a token.
    """
    known = tuple(notebooks)
    for candidate in (path.stem, path.parent.name):
        if candidate in known:
            return candidate
    votes: dict[str, int] = {}
    for gid in grade_ids:
        name = gid.removeprefix("test_").removeprefix("check_")
        if name in by_function:
            votes[by_function[name]] = votes.get(by_function[name], 0) + 1
    if votes:
        return max(sorted(votes), key=lambda k: votes[k])
    for name in known:
        if re.search(_TOKEN.pattern.format(re.escape(name)), path.stem):
            return name
    return None


def find_notebooks(root: Path, max_depth: int = MAX_DEPTH) -> list[Path]:
    """Every ``.ipynb`` under ``root`` (itself included), at most ``max_depth`` folders down.

    Checkpoints, hidden folders and symbolic links to folders are skipped;
    sorted by depth, then name.
    """
    found: list[Path] = []
    level = [root]
    for _depth in range(max_depth + 1):
        below: list[Path] = []
        for folder in level:
            try:
                entries = sorted(folder.iterdir())
            except OSError:
                continue
            for entry in entries:
                if entry.name.startswith(".") or entry.name in _SKIP_DIRS:
                    continue
                if entry.suffix == ".ipynb" and entry.is_file():
                    found.append(entry)
                elif entry.is_dir() and not entry.is_symlink():
                    below.append(entry)
        level = below
    return found


def _grade_ids(path: Path) -> tuple[str, ...]:
    try:
        return graded_code(read_notebook_json(path)).grade_ids
    except NotebookFormatError:
        return ()


def assignments(folder: Path, by_function: Mapping[str, str], notebooks: Iterable[str], *,
                max_depth: int = MAX_DEPTH) -> tuple[dict[str, Path], list[str]]:  # fmt: skip
    """Which notebook under a student's ``folder`` is which assignment.

    Parameters
    ----------
    folder : Path
        A student's submission (or the folder the student works in).
    by_function : mapping
        Graded function to its notebook (``{"se2_exp": "01_motion"}``).
    notebooks : iterable of str
        The assignments.
    max_depth : int
        How many folders down to look (:func:`find_notebooks`).

    Returns
    -------
    found : dict
        Assignment to its file. Of two files of one assignment, one named
        exactly like it wins, else the one found first (shallowest, then by name).
    notes : list of str
        One line per file ignored (a link out of ``folder``, not an
        assignment, another copy).
    """
    known = tuple(notebooks)
    found: dict[str, Path] = {}
    notes: list[str] = []
    root = folder.resolve()
    for path in find_notebooks(folder, max_depth):
        rel = path.relative_to(folder)
        if not path.resolve().is_relative_to(root):
            notes.append(f"{rel}: a link to a file outside the submission, ignored")
            continue
        nb = identify(path, _grade_ids(path), by_function, known)
        if nb is None:
            notes.append(f"{rel}: not one of the assignments, ignored")
        elif nb in found and (found[nb].stem == nb or path.stem != nb):
            notes.append(f"{rel}: another copy of {nb}, ignored (graded "
                         f"{found[nb].relative_to(folder)})")  # fmt: skip
        else:
            if nb in found:
                notes.append(f"{found[nb].relative_to(folder)}: another copy of {nb}, ignored "
                             f"(graded {rel})")  # fmt: skip
            found[nb] = path
    return found, notes
