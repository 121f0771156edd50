"""Run notebooks with nbclient for the notebook and bundle tests (also a small command line).

Used in-process by ``tests/test_notebooks.py`` and, inside the fresh virtual
environment of the bundle test, as a script::

    python nbutils.py NOTEBOOK WORKDIR RESULT.json [--strip-hidden]

which executes NOTEBOOK with WORKDIR as its folder and writes a JSON summary
(seconds, first error, labkit's file as the kernel sees it).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

HIDDEN_BEGIN = "### BEGIN HIDDEN TESTS"
HIDDEN_END = "### END HIDDEN TESTS"


def copy_notebook(notebook: Path, workdir: Path) -> Path:
    """Copy a notebook into ``workdir`` (so that what it writes, e.g. ``out/``, stays there)."""
    workdir.mkdir(parents=True, exist_ok=True)
    target = workdir / notebook.name
    shutil.copy2(notebook, target)
    return target


def strip_hidden(nb: Any) -> Any:
    """Remove the hidden-test regions, as nbgrader does for students (not the solutions)."""
    for cell in nb.cells:
        if cell.cell_type != "code" or HIDDEN_BEGIN not in cell.source:
            continue
        lines, keep = [], True
        for line in cell.source.splitlines():
            if HIDDEN_BEGIN in line:
                keep = False
            elif HIDDEN_END in line:
                keep = True
            elif keep:
                lines.append(line)
        cell.source = "\n".join(lines)
    return nb


def execute(notebook: Path, *, timeout: int = 120, hidden: bool = True) -> dict[str, Any]:
    """Execute a notebook in its own folder; return a summary.

    Returns
    -------
    dict
        ``seconds``; ``error`` (None, or ``{"cell", "ename", "evalue", "grade_id", "stdout"}``
        of the first failing cell); ``nb`` (the executed notebook object).
    """
    nb = nbformat.read(notebook, as_version=4)
    if not hidden:
        strip_hidden(nb)
    env_backend = os.environ.get("MPLBACKEND")
    os.environ["MPLBACKEND"] = "Agg"
    client = NotebookClient(
        nb, timeout=timeout, kernel_name="python3", allow_errors=False,
        resources={"metadata": {"path": str(notebook.parent)}},
    )  # fmt: skip
    start = time.perf_counter()
    error = None
    try:
        client.execute()
    except CellExecutionError:
        error = first_error(nb)
    finally:
        if env_backend is None:
            os.environ.pop("MPLBACKEND", None)
        else:
            os.environ["MPLBACKEND"] = env_backend
    return {"seconds": time.perf_counter() - start, "error": error, "nb": nb}


def assert_full_marks(nb: Any, graded: list[dict[str, Any]]) -> None:
    """Did every graded function of an executed solution notebook pass its visible checks and
    score its contract points (``graded``: the contract's entries of that notebook)?"""
    cells = {c.metadata["nbgrader"]["grade_id"]: c for c in nb.cells
             if c.get("metadata", {}).get("nbgrader", {}).get("grade_id")}  # fmt: skip
    for f in graded:
        fn = f["name"]
        check_out = "".join(o.get("text", "") for o in cells[f"check_{fn}"].outputs)
        assert f"visible checks of {fn} passed" in check_out, check_out
        results = [o for o in cells[f"test_{fn}"].outputs if o.output_type == "execute_result"]
        assert len(results) == 1, f"{fn}: the hidden-test cell returned no score"
        score = float(results[0]["data"]["text/plain"])
        assert abs(score - float(f["points"])) < 1e-9, f"{fn}: {score} of {f['points']} points"


def first_error(nb: Any) -> dict[str, Any] | None:
    """The first cell with an error output: index, exception name and value, grade_id, stdout."""
    for i, cell in enumerate(nb.cells):
        for out in cell.get("outputs", []):
            if out.get("output_type") == "error":
                stdout = "".join(
                    o.get("text", "") for o in cell.outputs if o.get("output_type") == "stream"
                )
                grade_id = cell.get("metadata", {}).get("nbgrader", {}).get("grade_id")
                return {"cell": i, "ename": out["ename"], "evalue": out["evalue"],
                        "grade_id": grade_id, "stdout": stdout}  # fmt: skip
    return None


def _main(argv: list[str]) -> int:
    notebook, workdir, result = Path(argv[0]), Path(argv[1]), Path(argv[2])
    target = copy_notebook(notebook, workdir)
    summary = execute(target, timeout=300, hidden="--strip-hidden" not in argv)
    nb = summary.pop("nb")
    import labkit  # the kernel runs this interpreter with the same sys.path

    summary["labkit_file"] = labkit.__file__
    summary["n_cells"] = len(nb.cells)
    summary["executed"] = sum(
        1 for c in nb.cells if c.cell_type == "code" and c.get("execution_count") is not None
    )
    result.write_text(json.dumps(summary), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
