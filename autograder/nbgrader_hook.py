"""nbgrader integration, the kernel's side: autograded cells call :func:`grade`.

The cell source (see ``autograder/README.md``)::

    ### BEGIN HIDDEN TESTS
    from autograder.nbgrader_hook import grade
    grade("se2_exp", globals())
    ### END HIDDEN TESTS

Under ``nbgrader autograde`` the kernel runs in a bubblewrap sandbox
(:mod:`autograder.kernel`) that holds the stripped labkit, the one
submission, this module and the *inputs* of the hidden checks (plain
arrays in ``$LABKIT_HIDDEN_TESTS``, written outside by
:func:`autograder.judge.hidden_inputs`), never a known output. There
:func:`grade` makes every call of every hidden check on the student's
function (a time limit per call, the student's prints captured, warnings
silenced) and returns a :class:`HiddenTestOutputs`, the cell's last
expression: its ``execute_result`` carries the outputs under the MIME type
:data:`MIME`. After the notebook has run, the judge outside the kernel
(:class:`autograder.kernel.SandboxedExecute`) scores them and replaces the
cell's outputs with the verdicts and the points.

Outside a sandbox (no ``$LABKIT_HIDDEN_TESTS``: the instructor runs a
solution notebook in their own kernel, where ``autograder`` is importable)
:func:`grade` builds the inputs and judges the outputs itself, prints the
verdicts on stdout only and returns the points as a plain ``float``.

This module is copied into the sandbox, so it imports only the standard
library, numpy and the student edition's labkit (:mod:`labkit.checks.spec`,
:mod:`labkit.student`) at module level.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autograder.nbgrader_record import (
    INPUTS_ENV,
    MESSAGE_CHARS,
    CheckInputs,
    HiddenTestOutputs,
    read_inputs,
)

try:  # the instructor's checkout judges here; the sandbox's copy of the hook has no judge
    from autograder.judge import grade_here as judge_here
except ImportError:
    judge_here = None
from labkit.cells import graded_code, read_notebook_json
from labkit.checks.spec import CallTimedOut, describe_error, run_call, time_limit
from labkit.errors import StudentCodeError
from labkit.student import find_notebook, graded_notebooks, load_notebook

__all__ = ["grade", "graded_function", "run_checks"]

# --------------------------------------------------------------------------- running the calls


def run_checks(name: str, func: Callable[..., object], checks: Sequence[CheckInputs],
               seconds: float) -> tuple[dict[str, Any], list[NDArray[Any]], int]:
    """Make the calls of ``checks`` on ``func``.

    Returns
    -------
    (header, arrays, printed)
        The judge's message (:func:`autograder.judge.judge`): ``{"function",
        "checks": [{"id", "outcomes", "reason"}]}``, an outcome being ``{"ok":
        true, "a": k}`` (the ``k``-th array) or an error description; the
        output arrays; how many characters the student's code printed.
    """
    arrays_out: list[NDArray[Any]] = []
    described: list[dict[str, Any]] = []
    printed = io.StringIO()
    timeouts = 0
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(printed), \
            warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        for check in checks:
            if timeouts >= 2:
                described.append({"id": check.id, "outcomes": [],
                                  "reason": f"not run, {name} timed out twice"})
                continue
            outcomes: list[dict[str, Any]] = []
            reason = ""
            for spec_json, arrays in check.calls:
                try:
                    with time_limit(seconds):
                        out = run_call(func, spec_json, arrays)
                except CallTimedOut:
                    timeouts += 1
                    outcomes, reason = [], f"did not finish within {seconds:g} s"
                    break
                except BaseException as err:  # noqa: BLE001 - student code raises anything
                    outcomes.append(describe_error(err))
                    if not check.expect_error:
                        break
                else:
                    arrays_out.append(out)
                    outcomes.append({"ok": True, "a": len(arrays_out) - 1})
            described.append({"id": check.id, "outcomes": outcomes, "reason": reason})
    return {"function": name, "checks": described}, arrays_out, len(printed.getvalue())


# --------------------------------------------------------------------------- the hook


def grade(name: str, namespace: Mapping[str, Any], points: float | None = None,
          seconds: float | None = None) -> HiddenTestOutputs | float:
    """Run the hidden checks of graded function ``name`` found in ``namespace`` (``globals()``).

    Parameters
    ----------
    name : str
        The graded function, as in ``autograder/contract.json``.
    namespace : mapping
        Where to find it, normally ``globals()`` of the notebook.
    points : float, optional
        Outside a sandbox: rescale the score to this maximum (default: the
        contract's points). In the sandbox the judge scales to the cell's
        nbgrader ``points``.
    seconds : float, optional
        Time limit per call (default: the contract's ``call_seconds``).

    Returns
    -------
    HiddenTestOutputs or float
        In the sandbox, the outputs for the judge; outside, the points earned
        (a plain float, for nbgrader's partial credit).
    """
    folder = os.environ.get(INPUTS_ENV)
    if not folder:
        return _grade_here(name, namespace, points, seconds)
    func = graded_function(name, namespace)
    try:
        checks, limit = read_inputs(Path(folder), name)
    except (OSError, ValueError, KeyError):
        checks, limit = [], 0.0
    if not callable(func):
        zero = f"{name} is not defined (did its cell run?)"
        return HiddenTestOutputs({"function": name, "checks": [], "zero": zero}, [], 0)
    if not checks:
        zero = f"the inputs of {name}'s hidden tests are missing in {folder}"
        return HiddenTestOutputs({"function": name, "checks": [], "zero": zero}, [], 0)
    header, arrays, printed = run_checks(name, func, checks, float(seconds or limit))
    _explain_undefined(name, header)
    return HiddenTestOutputs(header, arrays, printed)


_UNDEFINED = re.compile(r"name '([A-Za-z_][A-Za-z0-9_]{0,99})' is not defined")


def _explain_undefined(name: str, header: Mapping[str, Any]) -> None:
    """Add cause and fix to a ``NameError`` outcome, as the batch grader's feedback does."""
    notebook = graded_notebooks().get(name)
    for check in header.get("checks", []):
        for outcome in check.get("outcomes", []):
            found = _UNDEFINED.fullmatch(str(outcome.get("message", "")))
            if outcome.get("error_type") != "NameError" or found is None or notebook is None:
                continue
            try:
                code = graded_code(read_notebook_json(find_notebook(notebook)))
            except StudentCodeError:
                return
            outcome["message"] = (f"{found.group(0)} in the code the grader runs: "
                                  f"{code.where_defined(found.group(1))}; define it with a def, "
                                  "class, import or constant line")[:MESSAGE_CHARS]


def graded_function(name: str, namespace: Mapping[str, Any]) -> Any:
    """``name`` as the batch grader sees it: from the saved notebook's graded code.

    The kernel ran every cell of the notebook; the grader runs only its graded
    code (:mod:`labkit.cells`), loaded here from the submitted notebook
    (``$LABKIT_STUDENT_DIR``) with :func:`labkit.student.load_notebook`, so
    that both paths grade the same function. The kernel's ``namespace`` is
    used only when that notebook cannot be found or loaded.
    """
    notebook = graded_notebooks().get(name)
    if notebook is not None:
        try:
            functions = load_notebook(find_notebook(notebook))
        except StudentCodeError:
            return namespace.get(name)
        if name in functions:
            return functions[name]
    return namespace.get(name)


def _grade_here(name: str, namespace: Mapping[str, Any], points: float | None,
                seconds: float | None) -> float:
    """Outside a sandbox (trusted code): the judge builds the inputs, runs, judges, prints."""
    if judge_here is None:  # the sandbox's copy of the hook: no judge, no known outputs
        msg = f"{INPUTS_ENV} is not set, and no judge is here to grade {name} outside a sandbox"
        raise RuntimeError(msg)
    return judge_here(name, namespace.get(name), run_checks, points=points, seconds=seconds)
