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

import base64
import contextlib
import io
import json
import os
import re
import signal
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labkit.cells import graded_code, read_notebook_json
from labkit.checks.spec import InputModified, run_call
from labkit.errors import StudentCodeError
from labkit.student import find_notebook, graded_notebooks, load_notebook

__all__ = [
    "INPUTS_ENV",
    "MIME",
    "CheckInputs",
    "HiddenTestOutputs",
    "decode_record",
    "grade",
    "read_inputs",
    "run_checks",
    "write_inputs",
]

#: Environment variable naming the folder of hidden-test inputs inside the sandbox.
INPUTS_ENV = "LABKIT_HIDDEN_TESTS"
#: MIME type of the outputs record in the autograded cell's ``execute_result``.
MIME = "application/vnd.labkit.hidden-test-outputs+json"
#: Bounds the judge puts on a record (it comes from the untrusted kernel).
MAX_RECORD_ARRAYS = 10_000
MAX_RECORD_BYTES = 256 * 2**20
_MESSAGE_CHARS = 500


@dataclass(frozen=True)
class CheckInputs:
    """The calls of one hidden check (:mod:`labkit.checks.spec` call specs).

    Attributes
    ----------
    id : str
        The check's id in ``autograder/contract.json``.
    calls : list of (json_value, list of ndarray)
        One :func:`labkit.checks.spec.encode` result per call.
    expect_error : bool
        The check expects the calls to raise (so every call is made even after one raised).
    """

    id: str
    calls: list[tuple[Any, list[NDArray[Any]]]]
    expect_error: bool = False


# --------------------------------------------------------------------------- inputs file


def write_inputs(folder: Path, function: str, checks: Sequence[CheckInputs],
                 seconds: float) -> None:
    """Write ``folder/<function>.inputs.json`` and ``.inputs.npz`` (plain arrays, no pickle)."""
    arrays: dict[str, NDArray[Any]] = {}
    described = []
    for check in checks:
        calls = []
        for spec_json, call_arrays in check.calls:
            keys = []
            for arr in call_arrays:
                keys.append(f"a{len(arrays)}")
                arrays[keys[-1]] = np.ascontiguousarray(arr)
            calls.append({"spec": spec_json, "arrays": keys})
        described.append({"id": check.id, "expect_error": check.expect_error, "calls": calls})
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / f"{function}.inputs.npz", **arrays)  # type: ignore[arg-type]
    header = {"function": function, "seconds": float(seconds), "checks": described}
    (folder / f"{function}.inputs.json").write_text(json.dumps(header), encoding="utf-8")


def read_inputs(folder: Path, function: str) -> tuple[list[CheckInputs], float]:
    """Inverse of :func:`write_inputs`: the checks and the time limit per call [s]."""
    header = json.loads((folder / f"{function}.inputs.json").read_text(encoding="utf-8"))
    with np.load(folder / f"{function}.inputs.npz", allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    checks = [CheckInputs(str(c["id"]),
                          [(call["spec"], [arrays[k] for k in call["arrays"]])
                           for call in c["calls"]],
                          bool(c["expect_error"]))
              for c in header["checks"]]
    return checks, float(header["seconds"])


# --------------------------------------------------------------------------- running the calls


class _CallTimeout(BaseException):  # noqa: N818 - raised into student code by the timer
    """The per-call time limit."""


@contextlib.contextmanager
def _time_limit(seconds: float) -> Iterator[None]:
    def fire(signum: int, frame: FrameType | None) -> None:
        raise _CallTimeout

    if not hasattr(signal, "setitimer"):
        yield
        return
    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _error(err: BaseException) -> dict[str, Any]:
    try:
        message = str(err)[:_MESSAGE_CHARS]
    except BaseException:  # noqa: BLE001 - a student's __str__ may raise anything
        message = ""
    reply = {"ok": False, "error_type": type(err).__name__, "message": message,
             "mro": [c.__name__ for c in type(err).__mro__]}
    if isinstance(err, InputModified):  # as the worker's reply: the argument it changed
        reply["argument"] = str(err.argument)[:100]
    return reply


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
                    with _time_limit(seconds):
                        out = run_call(func, spec_json, arrays)
                except _CallTimeout:
                    timeouts += 1
                    outcomes, reason = [], f"did not finish within {seconds:g} s"
                    break
                except BaseException as err:  # noqa: BLE001 - student code raises anything
                    outcomes.append(_error(err))
                    if not check.expect_error:
                        break
                else:
                    arrays_out.append(out)
                    outcomes.append({"ok": True, "a": len(arrays_out) - 1})
            described.append({"id": check.id, "outcomes": outcomes, "reason": reason})
    return {"function": name, "checks": described}, arrays_out, len(printed.getvalue())


# --------------------------------------------------------------------------- the record


def _npy(arr: NDArray[Any]) -> str:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return base64.b64encode(buf.getvalue()).decode("ascii")


class HiddenTestOutputs:
    """What :func:`grade` returns in the sandbox: the outputs, for the judge outside.

    Its ``execute_result`` has ``text/plain`` (a line for whoever reads the
    raw notebook) and :data:`MIME`: ``{"function", "checks", "printed",
    "arrays": [base64 .npy]}``.
    """

    def __init__(self, header: Mapping[str, Any], arrays: Sequence[NDArray[Any]],
                 printed: int) -> None:
        self.record = {**header, "printed": int(printed), "arrays": [_npy(a) for a in arrays]}

    def _repr_mimebundle_(self, include: object = None,
                          exclude: object = None) -> dict[str, object]:
        text = f"outputs of {self.record['function']} for the judge outside the sandbox"
        return {"text/plain": text, MIME: self.record}

    def __repr__(self) -> str:
        return f"<HiddenTestOutputs of {self.record['function']}>"


def decode_record(data: object) -> tuple[dict[str, Any], list[NDArray[Any]], int]:
    """Check and decode a record from an untrusted kernel: ``(header, arrays, printed)``.

    Raises
    ------
    ValueError
        If it is not a record :class:`HiddenTestOutputs` writes, or exceeds the bounds.
    """
    if not isinstance(data, Mapping):
        msg = "the hidden tests' outputs are not a record"
        raise ValueError(msg)
    encoded = data.get("arrays")
    checks = data.get("checks")
    if not isinstance(encoded, list) or not isinstance(checks, list) \
            or len(encoded) > MAX_RECORD_ARRAYS \
            or sum(len(e) for e in encoded if isinstance(e, str)) > MAX_RECORD_BYTES:
        msg = "the hidden tests' outputs are malformed or too large"
        raise ValueError(msg)
    arrays = []
    for e in encoded:
        try:
            arr = np.load(io.BytesIO(base64.b64decode(str(e), validate=True)), allow_pickle=False)
        except Exception as err:
            msg = "the hidden tests' outputs hold an array that does not load"
            raise ValueError(msg) from err
        if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "biuf":
            msg = "the hidden tests' outputs hold a non-numeric array"
            raise ValueError(msg)
        arrays.append(arr)
    printed = data.get("printed")
    header = {"function": str(data.get("function", "")),
              "checks": [c for c in checks if isinstance(c, dict)],
              "zero": str(data.get("zero") or "")[:_MESSAGE_CHARS]}
    return header, arrays, printed if isinstance(printed, int) else 0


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
                                  "class, import or constant line")[:_MESSAGE_CHARS]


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
    """Outside a sandbox (trusted code): build the inputs, run, judge, print, return the points."""
    from autograder.contract import load_contract
    from autograder.judge import hidden_inputs, judge, report

    contract = load_contract()
    try:
        spec = contract.function(name)
    except KeyError:
        print(f"{name} is not a graded function of this course")
        return 0.0
    func = namespace.get(name)
    if not callable(func):
        print(f"{name}: 0 / {spec.points:g} points\n  - {name} is not defined (did its cell run?)")
        return 0.0
    limit = float(seconds or contract.limits.get("call_seconds", 10.0))
    header, arrays, printed = run_checks(name, func, hidden_inputs(name), limit)
    result = judge(header, arrays)
    print(report(result, printed))
    scale = 1.0 if points is None else float(points) / spec.points
    return float(round(result.points * scale, 6))
