"""``labkit check``: the visible checks of every graded function, headless, as a table.

For each notebook named (default: every one in the student's notebooks
folder, see :func:`labkit.student.default_student_dir`) it loads the
student's functions with :mod:`labkit.student` and runs the public cases of
each graded function of that notebook (:func:`labkit.checks.run_cases`, the
cases the check cells under the functions run), then prints one row per
function: how many cases passed and the first failed case, with expected
versus got. A function still at its stub counts as failed ("not written
yet"), as does one whose cell does not run, and one whose cases take longer
than :data:`FUNCTION_SECONDS` (an endless loop: stopped by ``SIGALRM``, so
in the main thread only). The exit status is 0 when every function passes,
1 otherwise (2 for a notebook that cannot be found or read).
"""

from __future__ import annotations

import contextlib
import io
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from labkit.cells import graded_code, identify, read_notebook_json
from labkit.checks import available, run_cases
from labkit.checks.spec import CallTimedOut, time_limit
from labkit.errors import StudentCodeError
from labkit.student import (
    StudentFunctions,
    default_student_dir,
    find_notebook,
    graded_notebooks,
    load_notebook,
)

__all__ = ["FUNCTION_SECONDS", "FunctionReport", "check_notebooks", "format_reports"]

_UNDEFINED = re.compile(r"raised NameError: name '([A-Za-z_][A-Za-z0-9_]*)' is not defined")

#: Wall-clock seconds the public cases of one function may take.
FUNCTION_SECONDS = 30.0


@dataclass(frozen=True)
class FunctionReport:
    """The visible checks of one graded function.

    Attributes
    ----------
    notebook : Path
    function : str
    passed, total : int
        Public cases passed, and run (0 when the function could not run).
    failure : str
        Why it fails: "not written yet", the first failed case with expected
        and got, or the error of its cell; empty when it passes.
    """

    notebook: Path
    function: str
    passed: int
    total: int
    failure: str

    @property
    def ok(self) -> bool:
        """Whether every case passed."""
        return not self.failure


def _notebook_path(arg: str, folder: Path) -> Path:
    if arg.endswith(".ipynb") or Path(arg).is_file():
        path = Path(arg)
        if not path.is_file():
            msg = f"no such notebook: {arg}"
            raise StudentCodeError(msg)
        return path
    return find_notebook(arg, folder)


def _check_function(path: Path, name: str, fns: StudentFunctions) -> FunctionReport:
    try:
        fns.require(name)
    except StudentCodeError as err:
        failure = "not written yet" if fns.is_stub(name) and name not in fns.broken else str(err)
        return FunctionReport(path, name, 0, 0, failure)
    if name not in available():
        return FunctionReport(path, name, 0, 0, "")
    sink = io.StringIO()
    try:
        with contextlib.redirect_stdout(sink), time_limit(FUNCTION_SECONDS):
            results = run_cases(name, fns[name])
    except CallTimedOut:
        return FunctionReport(path, name, 0, 0, f"its cases did not finish within "
                                                f"{FUNCTION_SECONDS:g} s (an endless loop?)")
    except NotImplementedError as err:
        why = str(err).splitlines()[0] if str(err) else "NotImplementedError"
        return FunctionReport(path, name, 0, 0, f"not written yet ({why})")
    failed = [r for r in results if not r.passed]
    failure = ""
    if failed:
        first = failed[0]
        failure = f"{first.description}: {first.detail}"
        undefined = _UNDEFINED.search(first.detail)
        if undefined is not None:
            where = graded_code(read_notebook_json(path)).where_defined(undefined.group(1))
            failure += (f"\n      ({where}; the grader runs the setup cell, the solution cells "
                        "and the def, class, import and constant lines of your other cells)")
        if first.hint:
            failure += f"\n      hint: {first.hint}"
    return FunctionReport(path, name, len(results) - len(failed), len(results), failure)


def check_notebooks(notebooks: Sequence[str] = (), folder: Path | str | None = None, *,
                    only_under: Sequence[Path] | None = None) -> list[FunctionReport]:  # fmt: skip
    """Run the visible checks of the graded functions of ``notebooks``.

    Parameters
    ----------
    notebooks : sequence of str
        Notebook names (``"01_motion"``) or ``.ipynb`` paths; default: every
        notebook with graded functions.
    folder : path, optional
        Where to look the names up (default :func:`default_student_dir`).
    only_under : sequence of Path, optional
        Refuse a notebook outside these folders (the instructor's checkout
        runs only its own notebooks in-process; a submission's code runs in
        the autograder's sandbox).

    Returns
    -------
    list of FunctionReport
        In notebook order, then in the order of the contract.

    Raises
    ------
    StudentCodeError
        If a notebook cannot be found or read, or its setup cell fails, or
        lies outside ``only_under``.
    """
    base = Path(folder) if folder is not None else default_student_dir()
    home = graded_notebooks()
    names = list(notebooks) or sorted(set(home.values()))
    reports = []
    for arg in names:
        path = _notebook_path(arg, base)
        if only_under is not None and not any(path.resolve().is_relative_to(root.resolve())
                                              for root in only_under):  # fmt: skip
            msg = (f"{path}: the instructor's checkout checks only its own notebooks/ and "
                   "solutions/; a student's code runs only inside the autograder's sandbox "
                   "(python -m autograder grade)")  # fmt: skip
            raise StudentCodeError(msg)
        fns = load_notebook(path)
        assignment = arg if arg in home.values() else identify(
            path, graded_code(read_notebook_json(path)).grade_ids, home, set(home.values()))
        graded = [f for f, nb in home.items() if nb == assignment]
        if not graded:
            known = ", ".join(sorted(set(home.values())))
            msg = f"{path}: not a notebook with graded functions (those are {known})"
            raise StudentCodeError(msg)
        reports += [_check_function(path, f, fns) for f in graded]
    return reports


def format_reports(reports: Sequence[FunctionReport]) -> str:
    """The table ``labkit check`` prints, with a summary line."""
    width = max((len(r.function) for r in reports), default=8)
    lines: list[str] = []
    notebook: Path | None = None
    for r in reports:
        if r.notebook != notebook:
            notebook = r.notebook
            lines += [""] if lines else []
            lines += [f"{notebook.stem}  ({notebook})",
                      f"  {'function':<{width}}  passed  first failed case"]  # fmt: skip
        passed = f"{r.passed}/{r.total}" if r.total else "-"
        status = "ok" if r.ok else r.failure.replace("\n", "\n" + " " * (width + 12))
        lines.append(f"  {r.function:<{width}}  {passed:>6}  {status}")
    bad = [r for r in reports if not r.ok]
    todo = sum(r.failure.startswith("not written yet") for r in bad)
    lines.append("")
    if bad:
        lines.append(f"{len(bad)} of {len(reports)} functions fail their visible checks "
                     f"({todo} not written yet)")  # fmt: skip
    else:
        lines.append(f"all {len(reports)} functions pass their visible checks "
                     "(the hidden tests of grading check more)")  # fmt: skip
    return "\n".join(lines)
