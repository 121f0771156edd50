r"""Building submission notebooks from source strings (tests, the bug zoo, hostile suite).

A zoo entry is a dict ``{function_name: cell_source}``; :func:`write_submission`
turns it into a student folder with one notebook per assignment, filling every
other graded function with the instructor's solution cell for it (from
``solutions/NN/NN.ipynb``: trusted code in the submission, run in the same
sandbox as the entry's own, in a namespace of its own so that it calls the
instructor's functions, not the entry's: an entry is judged on its own
functions) or with the student's untouched stub::

    write_submission(tmp / "subs", "degrees_bug", {"se2_exp": "def se2_exp(xi):\\n    ..."})
    grade_batch(tmp / "subs", tmp / "out")

Notebook ``05_mcl``'s ``mcl_step`` calls functions of notebooks 1, 2 and 4:
its notebook holds, in helper solution cells, the entry's own versions of
them or the instructor's.
"""

from __future__ import annotations

import ast
import functools
import json
from pathlib import Path
from typing import Any, Literal

from autograder.contract import load_contract
from autograder.errors import GraderError

__all__ = ["SETUP", "make_notebook", "solution_cell", "stub_cell", "write_submission"]

SETUP = "import numpy as np\nfrom labkit.checks import check, todo\n"
SOLUTIONS = Path(__file__).resolve().parents[2] / "solutions"

# The notebooks whose functions 05_mcl's mcl_step calls; notebook 05 defines them itself.
MCL_SOURCES = ("01_motion", "02_beam_model", "04_resampling")

Fill = Literal["solution", "stub"]


@functools.cache
def _solution_cells(notebook: str) -> tuple[str, dict[str, str]]:
    """The imports of a solution notebook's setup cell, and its solution cells by grade_id."""
    data = json.loads((SOLUTIONS / notebook / f"{notebook}.ipynb").read_text(encoding="utf-8"))
    imports: list[str] = []
    cells: dict[str, str] = {}
    for cell in data["cells"]:
        meta = cell.get("metadata", {}).get("nbgrader", {})
        src = cell.get("source", "")
        src = "".join(src) if isinstance(src, list) else str(src)
        if meta.get("grade_id") == "setup":
            tree = ast.parse(src)
            imports += [ast.get_source_segment(src, n) or "" for n in tree.body
                        if isinstance(n, ast.Import | ast.ImportFrom)]
        elif meta.get("solution") and cell.get("cell_type") == "code":
            cells[str(meta.get("grade_id"))] = src
    return "\n".join(imports) + "\n", cells


def _instructor_source(notebook: str) -> str:
    """The imports and solution cells of ``notebook`` (and, for 05, of the notebooks it uses)."""
    books = (*MCL_SOURCES, notebook) if notebook == "05_mcl" else (notebook,)
    parts = [_solution_cells(nb) for nb in books]
    return "".join(imports for imports, _ in parts) + "\n\n".join(
        src for _, cells in parts for src in cells.values())


def solution_cell(name: str) -> str:
    """A cell defining graded function ``name`` as the instructor's solution.

    The instructor's solution cells of its notebook (with their imports;
    for ``05_mcl``, those of the notebooks it uses too) run in a namespace of
    their own, from which the cell takes ``name``: the functions the filled
    one calls are the instructor's, whatever else the submission defines.

    Raises
    ------
    GraderError
        If the solution notebook has no solution cell of that name.
    """
    notebook = load_contract().function(name).notebook
    if name not in _solution_cells(notebook)[1]:
        msg = (f"solutions/{notebook}/{notebook}.ipynb has no solution cell with grade_id "
               f"{name!r}, which the contract grades")
        raise GraderError(msg)
    ns = f"_instructor_{name}"
    source = _instructor_source(notebook)
    return (f"{ns} = {{'__name__': 'instructor_{notebook}'}}\n"
            f"exec(compile({source!r}, '<instructor {notebook}>', 'exec'), {ns})\n"
            f"{name} = {ns}[{name!r}]\n")


def stub_cell(name: str) -> str:
    """The student's untouched stub."""
    return f"def {name}(*args, **kwargs):\n    raise NotImplementedError(todo())\n"


def _cell(source: str, grade_id: str, *, solution: bool) -> dict[str, Any]:
    return {
        "id": grade_id.replace("_", "-")[:64], "cell_type": "code", "execution_count": None,
        "outputs": [], "source": source,
        "metadata": {"nbgrader": {"grade": False, "grade_id": grade_id, "locked": not solution,
                                  "schema_version": 3, "solution": solution}},
    }


def make_notebook(notebook: str, sources: dict[str, str], setup: str = SETUP,
                  helpers: dict[str, str] | None = None) -> dict[str, Any]:
    """A notebook (nbformat 4 as a dict) with a setup cell and one solution cell per function.

    Parameters
    ----------
    notebook : str
        Assignment id, e.g. ``"01_motion"``.
    sources : dict
        ``{function: cell source}`` for the notebook's graded functions (missing
        ones get no cell at all).
    setup : str
        Source of the setup cell.
    helpers : dict, optional
        Extra solution cells ``{grade_id: source}`` placed before the graded ones.
    """
    cells = [_cell(setup, "setup", solution=False)]
    cells += [_cell(src, gid, solution=True) for gid, src in (helpers or {}).items()]
    for f in load_contract().of_notebook(notebook):
        if f.name in sources:
            cells.append(_cell(sources[f.name], f.name, solution=True))
    return {"cells": cells, "metadata": {"kernelspec": {"name": "python3",
                                                        "display_name": "Python 3"}},
            "nbformat": 4, "nbformat_minor": 5}


def write_submission(root: Path, student: str, sources: dict[str, str] | None = None,
                     fill: Fill = "solution", notebooks: tuple[str, ...] | None = None,
                     setup: str = SETUP) -> frozenset[str]:
    """Write ``root/student/<notebook>.ipynb`` for every assignment.

    Parameters
    ----------
    sources : dict
        ``{function: cell source}``; every other graded function is filled.
    fill : {"solution", "stub"}
        What the other functions get: the instructor's solution cell, or the stub.
    notebooks : tuple of str, optional
        Only these assignments (default: all five).

    Returns
    -------
    frozenset of str
        Graded names filled with the instructor's solution.
    """
    contract = load_contract()
    given = dict(sources or {})
    filled: set[str] = set()
    folder = root / student
    folder.mkdir(parents=True, exist_ok=True)
    for nb in notebooks or contract.notebooks:
        cells: dict[str, str] = {}
        for f in contract.of_notebook(nb):
            if f.name in given:
                cells[f.name] = given[f.name]
            elif fill == "solution":
                cells[f.name] = solution_cell(f.name)
                filled.add(f.name)
            else:
                cells[f.name] = stub_cell(f.name)
        helpers = None
        if nb == "05_mcl":
            helpers = {}
            for source_nb in MCL_SOURCES:
                for f in contract.of_notebook(source_nb):
                    helpers[f"helper_{f.name}"] = given.get(f.name) or solution_cell(f.name)
        text = json.dumps(make_notebook(nb, cells, setup, helpers), indent=1)
        (folder / f"{nb}.ipynb").write_text(text, encoding="utf-8")
    return frozenset(filled)
