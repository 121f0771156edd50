r"""Building submission notebooks from source strings (tests, the bug zoo, hostile suite).

A zoo entry is a dict ``{function_name: cell_source}``; :func:`write_submission`
turns it into a student folder with one notebook per assignment, filling every
other graded function with a stub or with labkit's reference, and returns the
names filled from the reference (pass them as ``GradeConfig.allow_reference``
so that only the entry's own functions are judged on their merits)::

    allowed = write_submission(tmp / "subs", "degrees_bug",
                               {"se2_exp": "def se2_exp(xi):\\n    ..."})
    grade_batch(tmp / "subs", tmp / "out",
                config=GradeConfig(allow_reference=allowed))
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from autograder.contract import load_contract

__all__ = ["SETUP", "make_notebook", "reference_cell", "stub_cell", "write_submission"]

SETUP = "import numpy as np\nfrom labkit.checks import check, todo\n"

# Graded functions that mcl_step calls; notebook 05 defines them in its own cells.
MCL_HELPERS = ("sample_motion_model_velocity", "scan_log_likelihood", "normalize_log_weights",
               "resample")

Fill = Literal["reference", "stub"]


def reference_cell(name: str) -> str:
    """A solution cell that takes labkit's reference (allowed only when configured)."""
    module = load_contract().function(name).reference
    return f"from {module} import {name}\n"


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
                     fill: Fill = "reference", notebooks: tuple[str, ...] | None = None,
                     setup: str = SETUP) -> frozenset[str]:
    """Write ``root/student/<notebook>.ipynb`` for every assignment.

    Parameters
    ----------
    sources : dict
        ``{function: cell source}``; every other graded function is filled.
    fill : {"reference", "stub"}
        What the other functions get.
    notebooks : tuple of str, optional
        Only these assignments (default: all five).

    Returns
    -------
    frozenset of str
        Graded names filled from labkit's reference (to allow while grading).
    """
    contract = load_contract()
    given = dict(sources or {})
    allowed: set[str] = set()
    folder = root / student
    folder.mkdir(parents=True, exist_ok=True)
    for nb in notebooks or contract.notebooks:
        cells: dict[str, str] = {}
        for f in contract.of_notebook(nb):
            if f.name in given:
                cells[f.name] = given[f.name]
            elif fill == "reference":
                cells[f.name] = reference_cell(f.name)
                allowed.add(f.name)
            else:
                cells[f.name] = stub_cell(f.name)
        helpers = None
        if nb == "05_mcl":
            helpers = {}
            for h in MCL_HELPERS:
                helpers[f"helper_{h}"] = given.get(h, reference_cell(h))
                if h not in given:
                    allowed.add(h)
        text = json.dumps(make_notebook(nb, cells, setup, helpers), indent=1)
        (folder / f"{nb}.ipynb").write_text(text, encoding="utf-8")
    return frozenset(allowed)
