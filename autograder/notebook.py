"""Reading a submission notebook as data: which cells run, which notebook it is.

Nothing here executes the notebook: it is parsed as JSON and its code as an
AST only.

Cells that run (docs/design.md, "Notebook cell convention")
-----------------------------------------------------------
The setup cell (nbgrader ``grade_id == "setup"``) and every solution cell
(``solution: true``), in notebook order. A notebook without nbgrader
metadata (copied cells lose it) falls back to the first code cell plus every
code cell that defines a graded function at top level, and says so.
"""

from __future__ import annotations

import ast
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Cell", "NotebookCode", "NotebookFormatError", "detect_notebook", "read_notebook"]

MAX_NOTEBOOK_BYTES = 50 * 2**20


class NotebookFormatError(Exception):
    """The file is not a readable notebook."""


@dataclass(frozen=True)
class Cell:
    """A code cell that the worker will run."""

    index: int
    label: str
    source: str


@dataclass
class NotebookCode:
    """The runnable part of a notebook."""

    cells: list[Cell]
    grade_ids: list[str]
    notes: list[str] = field(default_factory=list)


def _source(cell: dict[str, Any]) -> str:
    src = cell.get("source", "")
    if isinstance(src, list):
        return "".join(str(s) for s in src)
    return str(src)


def _nbgrader(cell: dict[str, Any]) -> dict[str, Any]:
    meta = cell.get("metadata")
    nb = meta.get("nbgrader") if isinstance(meta, dict) else None
    return nb if isinstance(nb, dict) else {}


def _defined_functions(source: str) -> set[str]:
    try:
        tree = ast.parse(source)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return set()
    return {n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}


def read_notebook(path: Path, graded: frozenset[str]) -> NotebookCode:
    """Parse ``path`` and select its runnable cells.

    Raises
    ------
    NotebookFormatError
        If the file cannot be read, is too large, is not JSON or has no cell list.
    """
    try:
        size = path.stat().st_size
        if size > MAX_NOTEBOOK_BYTES:
            msg = f"{path.name} is {size} bytes, more than the {MAX_NOTEBOOK_BYTES} allowed"
            raise NotebookFormatError(msg)
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as err:
        msg = f"{path.name} is not a readable notebook (not valid JSON: {type(err).__name__})"
        raise NotebookFormatError(msg) from err
    cells = data.get("cells") if isinstance(data, dict) else None
    if not isinstance(cells, list):
        msg = f"{path.name} is not a notebook (no list of cells)"
        raise NotebookFormatError(msg)
    code = [(i, c) for i, c in enumerate(cells) if isinstance(c, dict)
            and c.get("cell_type") == "code"]
    grade_ids = [str(_nbgrader(c).get("grade_id", "")) for _, c in code]
    chosen = [Cell(i, str(_nbgrader(c).get("grade_id") or f"cell {i}"), _source(c))
              for i, c in code
              if _nbgrader(c).get("grade_id") == "setup" or _nbgrader(c).get("solution") is True]
    if chosen:
        return NotebookCode(chosen, grade_ids)
    fallback = [Cell(i, f"cell {i}", _source(c)) for n, (i, c) in enumerate(code)
                if n == 0 or _defined_functions(_source(c)) & graded]
    note = ("no nbgrader metadata found: ran the first code cell and the cells defining "
            "graded functions")
    return NotebookCode(fallback, grade_ids, [note] if code else ["the notebook has no code"])


def detect_notebook(path: Path, grade_ids: list[str], by_function: dict[str, str],
                    notebooks: tuple[str, ...]) -> str | None:
    """Assignment id of a submission file: its name, its folder's name, or its grade ids."""
    for candidate in (path.stem, path.parent.name):
        if candidate in notebooks:
            return candidate
    votes: dict[str, int] = {}
    for gid in grade_ids:
        name = gid.removeprefix("test_").removeprefix("check_")
        if name in by_function:
            votes[by_function[name]] = votes.get(by_function[name], 0) + 1
    return max(votes, key=lambda k: votes[k]) if votes else None
