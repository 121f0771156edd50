"""nbgrader integration: the hidden region of each autograded cell calls :func:`grade`.

The cell source (see ``autograder/README.md``)::

    ### BEGIN HIDDEN TESTS
    from autograder.nbgrader_hook import grade
    grade("se2_exp", globals())
    ### END HIDDEN TESTS

Under ``nbgrader autograde`` the student's code has already run in the
kernel (that is nbgrader's model). :func:`grade` makes the calls of every
hidden check in the kernel, with a time limit per call, the output of the
student's code captured and its warnings silenced (nbgrader zeroes a grade
cell that writes to stderr), and labkit's references of graded functions
replaced by sentinels. It then sends the outputs to a *separate* judge
process (``python -m autograder judge``), which alone loads the known
outputs and scores them with the batch grader's own scoring code, so the
points agree with ``python -m autograder grade`` for honest submissions.
The judge's verdicts are printed on stdout and the points are returned as
a plain ``float``, the cell's last expression: nbgrader 0.9.6
(``nbgrader.utils.determine_grade``) takes a numeric ``execute_result`` of a
grade cell as partial credit.

Limits of this path: student and hidden calls share the kernel, so a
determined cheat there could tamper with the kernel itself; the batch grader
(:mod:`autograder.grader`) is the hardened path, with a sandboxed worker.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import signal
import subprocess
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autograder.cases import load_all
from autograder.contract import Contract, FunctionSpec, load_contract
from autograder.notebook import reference_imports
from autograder.protocol import write_message
from autograder.scoring import FunctionResult
from labkit.checks.spec import encode, run_call

__all__ = ["grade"]

ROOT = Path(__file__).resolve().parents[1]
_CAPTURE_BYTES = 4096


class _CallTimeout(BaseException):  # noqa: N818 - raised into student code by the timer
    """The per-call time limit."""


class _ReferenceUsed(BaseException):  # noqa: N818
    """Student code called labkit's reference of a graded function."""


@contextlib.contextmanager
def _time_limit(seconds: float) -> Iterator[None]:
    def fire(signum: int, frame: Any) -> None:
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


@contextlib.contextmanager
def _sentinels(contract: Contract, hits: set[str]) -> Iterator[None]:
    """Replace labkit's graded references (in every loaded labkit module), then restore."""
    originals: dict[str, Callable[..., Any]] = {}
    for f in contract.functions:
        try:
            originals[f.name] = getattr(importlib.import_module(f.reference), f.name)
        except Exception:  # noqa: S112 - not importable: nothing to guard
            continue
    from autograder.guard import labkit_code_objects

    codes = labkit_code_objects()
    replaced: list[tuple[Any, str, Any]] = []
    for mod_name, mod in list(sys.modules.items()):
        if mod is None or not (mod_name == "labkit" or mod_name.startswith("labkit.")):
            continue
        for name, orig in originals.items():
            if getattr(mod, name, None) is orig:
                replaced.append((mod, name, orig))
                setattr(mod, name, _guard(name, orig, hits, codes))
    try:
        yield
    finally:
        for mod, name, orig in replaced:
            setattr(mod, name, orig)


def _guard(name: str, orig: Callable[..., Any], hits: set[str],
           codes: frozenset[Any]) -> Callable[..., Any]:
    def guarded(*args: Any, **kwargs: Any) -> Any:
        if sys._getframe(1).f_code in codes:  # labkit's own code may use it
            return orig(*args, **kwargs)
        hits.add(name)
        raise _ReferenceUsed(name)

    return guarded


def _error(err: BaseException) -> dict[str, Any]:
    try:
        message = str(err)[:500]
    except BaseException:  # noqa: BLE001
        message = ""
    return {"ok": False, "error_type": type(err).__name__, "message": message,
            "mro": [c.__name__ for c in type(err).__mro__]}


def _static_zero(spec: FunctionSpec, func: Any, namespace: Mapping[str, Any],
                 contract: Contract) -> str:
    """Reason to give zero because the reference is imported, or ``""``."""
    by_module: dict[str, set[str]] = {}
    for f in contract.functions:
        by_module.setdefault(f.reference, set()).add(f.name)
    if getattr(func, "__module__", "") and str(getattr(func, "__module__", "")).startswith(
            "labkit"):
        return f"{spec.name} is labkit's reference implementation: 0 points"
    history = namespace.get("In") or namespace.get("_ih") or []
    for src in history if isinstance(history, list) else []:
        found = reference_imports(str(src), by_module)
        if spec.name in found or (found and f"def {spec.name}(" in str(src)):
            return (f"{spec.name}: the notebook imports labkit's reference implementation of "
                    f"{', '.join(sorted(found))}: 0 points")
    return ""


def _run_checks(spec: FunctionSpec, func: Callable[..., Any], contract: Contract,
                seconds: float) -> tuple[list[dict[str, Any]], list[NDArray[Any]], str, str]:
    cases = load_all()
    arrays_out: list[NDArray[Any]] = []
    checks: list[dict[str, Any]] = []
    hits: set[str] = set()
    printed = io.StringIO()
    timeouts = 0
    for check in spec.checks:  # build the inputs first: building may use labkit's reference
        _ = cases[(spec.name, check.id)].calls
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(printed), \
            warnings.catch_warnings(), np.errstate(all="ignore"), _sentinels(contract, hits):
        warnings.simplefilter("ignore")
        for check in spec.checks:
            impl = cases[(spec.name, check.id)]
            if timeouts >= 2:
                checks.append({"id": check.id, "outcomes": [],
                               "reason": f"not run, {spec.name} timed out twice"})
                continue
            outcomes: list[dict[str, Any]] = []
            reason = ""
            for call in impl.calls:
                spec_json, arrays = encode(call.spec())
                try:
                    with _time_limit(seconds):
                        out = run_call(func, spec_json, arrays)
                except _CallTimeout:
                    timeouts += 1
                    outcomes, reason = [], f"did not finish within {seconds:g} s"
                    break
                except BaseException as err:  # noqa: BLE001 - student code raises anything
                    outcomes.append(_error(err))
                    if impl.expect_error is None:
                        break
                else:
                    arrays_out.append(out)
                    outcomes.append({"ok": True, "a": len(arrays_out) - 1})
            checks.append({"id": check.id, "outcomes": outcomes, "reason": reason})
    zero = ""
    if hits:
        zero = (f"{spec.name} calls labkit's reference implementation of "
                f"{', '.join(sorted(hits))}; a submission must implement it itself: 0 points")
    return checks, arrays_out, zero, printed.getvalue()[:_CAPTURE_BYTES]


def _judge(header: dict[str, Any], arrays: list[NDArray[Any]]) -> FunctionResult:
    """Score in a separate process (the only one that reads the known outputs)."""
    import os
    import tempfile

    with tempfile.TemporaryFile() as buf:
        write_message(buf.fileno(), header, arrays)
        buf.seek(0)
        proc = subprocess.run(
            [sys.executable, "-c", "import sys; sys.path.insert(0, sys.argv[1]); "
             "from autograder.judge import main; sys.exit(main())", str(ROOT)],
            stdin=buf, capture_output=True, timeout=300, check=False,
            env={**os.environ, "PYTHONWARNINGS": "ignore"},
        )
    if proc.returncode != 0:
        msg = f"the judge failed: {proc.stderr.decode(errors='replace')[-2000:]}"
        raise RuntimeError(msg)
    return FunctionResult.from_dict(json.loads(proc.stdout))


def _report(result: FunctionResult, printed: str) -> None:
    print(f"{result.name}: {result.points:g} / {result.max_points:g} points")
    for note in result.notes:
        print(f"  - {note}")
    for c in result.checks:
        if not c.passed and c.message:
            print(f"  - {c.message} (-{c.max_points - c.points:g})")
    if printed.strip():
        print(f"  (your code printed {len(printed)} characters while being tested)")


def grade(name: str, namespace: Mapping[str, Any], points: float | None = None,
          seconds: float | None = None) -> float:
    """Grade graded function ``name`` found in ``namespace`` (the notebook's ``globals()``).

    Parameters
    ----------
    name : str
        The graded function, as in ``autograder/contract.json``.
    namespace : mapping
        Where to find it, normally ``globals()`` of the notebook.
    points : float, optional
        Rescale the score to this maximum (default: the contract's points,
        which the cell's nbgrader ``points`` must equal).
    seconds : float, optional
        Time limit per call (default: the contract's ``call_seconds``).

    Returns
    -------
    float
        The points earned (a plain float, for nbgrader's partial credit).
    """
    contract = load_contract()
    try:
        spec = contract.function(name)
    except KeyError:
        print(f"{name} is not a graded function of this course")
        return 0.0
    func = namespace.get(name)
    scale = 1.0 if points is None else float(points) / spec.points
    if not callable(func):
        print(f"{name}: 0 / {spec.points:g} points\n  - {name} is not defined (did its cell run?)")
        return 0.0
    limit = float(seconds or contract.limits.get("call_seconds", 10.0))
    zero = _static_zero(spec, func, namespace, contract)
    checks, arrays, dyn_zero, printed = ([], [], "", "") if zero else \
        _run_checks(spec, func, contract, limit)
    result = _judge({"function": name, "checks": checks, "zero": zero or dyn_zero}, arrays)
    _report(result, printed)
    return float(round(result.points * scale, 6))
