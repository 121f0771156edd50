"""The nbgrader hook's judge: the hidden checks' inputs and the scoring, outside the kernel.

The kernel that runs a submission never holds a known output. Around it,
in the trusted nbgrader process (:class:`autograder.kernel.SandboxedExecute`):

* :func:`hidden_inputs` builds the inputs of a function's hidden checks
  (:mod:`autograder.cases`, fixed seeds), which go into the sandbox as plain
  arrays (:func:`autograder.nbgrader_record.write_inputs`);
* :func:`judge` scores the outputs the kernel sent back (a header
  ``{"function": name, "checks": [{"id", "outcomes": [{"ok": true, "a": k} |
  {"ok": false, "error_type", ...}], "reason"}], "zero": ""}`` and the output
  arrays) against the known outputs with
  :func:`autograder.scoring.score_check`, the batch grader's own code, so the
  points agree with ``python -m autograder grade``;
* :func:`judge_cell` does both for one executed autograded cell: decodes its
  outputs record, judges it and gives the feedback text and the points.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from numpy.typing import NDArray

from autograder.cases import load_all
from autograder.contract import load_contract
from autograder.fixtures import load_fixtures
from autograder.nbgrader_record import MIME, CheckInputs, decode_record
from autograder.safetext import LINE_LIMIT, one_line
from autograder.scoring import (
    CallFailed,
    FunctionResult,
    Outcome,
    collapse_not_implemented,
    failed,
    score_check,
)
from labkit.checks.spec import encode

__all__ = ["grade_here", "hidden_inputs", "judge", "judge_cell", "report"]


def hidden_inputs(name: str) -> list[CheckInputs]:
    """The calls of every hidden check of graded function ``name``, as plain call specs."""
    spec = load_contract().function(name)
    cases = load_all()
    checks = []
    for check in spec.checks:
        impl = cases[(name, check.id)]
        checks.append(CheckInputs(check.id, [encode(call.spec()) for call in impl.calls],
                                  impl.expect_error is not None))
    return checks


def _outcome(o: Any, arrays: list[NDArray[Any]]) -> Outcome:
    if isinstance(o, dict) and o.get("ok") is True and isinstance(o.get("a"), int) \
            and 0 <= o["a"] < len(arrays):
        return arrays[o["a"]]
    return CallFailed.from_header(o if isinstance(o, dict) else {})


def judge(header: Mapping[str, Any], arrays: list[NDArray[Any]]) -> FunctionResult:
    """Score the outcomes described by ``header`` against the known outputs."""
    contract = load_contract()
    spec = contract.function(str(header["function"]))
    cases = load_all()
    fixtures = load_fixtures()
    zero = header.get("zero")
    if isinstance(zero, str) and zero:
        zeroed = FunctionResult(spec.name, spec.points, [failed(c, "") for c in spec.checks])
        zeroed.zero(zero[:500])
        return zeroed
    checks = header.get("checks", [])
    by_id = {c.get("id"): c for c in checks if isinstance(c, dict)} \
        if isinstance(checks, list) else {}
    result = FunctionResult(spec.name, spec.points)
    for check in spec.checks:
        got = by_id.get(check.id)
        if got is None or not isinstance(got.get("outcomes"), list) or not got["outcomes"]:
            reason = str(got.get("reason") or "not run")[:200] if got else "not run"
            result.checks.append(failed(check, f"{spec.name} [{check.id}] "
                                               f"{check.description}: {reason}"))
            continue
        outcomes = [_outcome(o, arrays) for o in got["outcomes"]]
        result.checks.append(score_check(spec, check, cases[(spec.name, check.id)], outcomes,
                                         fixtures.get((spec.name, check.id), [])))
    collapse_not_implemented(result)
    return result


def report(result: FunctionResult, printed: int = 0, scale: float = 1.0) -> str:
    """The feedback lines of one function: points, notes, the failed checks' messages.

    Each note and message is one line (a submission's text in them is quoted
    by :mod:`autograder.scoring`; line breaks become spaces here), after a
    prefix of its own, so nothing a submission writes starts a line.
    """
    lines = [f"{result.name}: {result.points * scale:g} / {result.max_points * scale:g} points"]
    lines += [f"  - {one_line(note)[:LINE_LIMIT]}" for note in result.notes]
    lines += [f"  - {one_line(c.message)[:LINE_LIMIT]} (-{(c.max_points - c.points) * scale:g})"
              for c in result.checks if not c.passed and c.message]
    if printed:
        lines.append(f"  (your code printed {printed} characters while being tested)")
    return "\n".join(lines)


def judge_cell(name: str, outputs: list[Mapping[str, Any]], points: float) -> tuple[str, float]:
    """Judge one executed autograded cell of graded function ``name``, worth ``points``.

    The outputs record is the cell's ``execute_result`` with :data:`MIME`
    (the last one, should student code have displayed others). A cell
    without one (the kernel died, the cell timed out, the function raised
    before the hook ran) earns nothing.

    Returns
    -------
    (text, points)
        The feedback and the points earned, scaled to ``points``.
    """
    spec = load_contract().function(name)
    scale = float(points) / spec.points if spec.points else 0.0
    records = [o["data"][MIME] for o in outputs if o.get("output_type") == "execute_result"
               and isinstance(o.get("data"), Mapping) and MIME in o["data"]]
    printed = 0
    if not records:
        header: dict[str, Any] = {"function": name,
                                  "zero": f"the hidden tests of {name} did not finish"}
        arrays: list[NDArray[Any]] = []
    else:
        try:
            header, arrays, printed = decode_record(records[-1])
        except ValueError as err:
            header, arrays = {"function": name, "zero": str(err)}, []
        if header["function"] != name:
            header, arrays = {"function": name, "zero": f"the hidden tests' outputs are not "
                              f"{name}'s"}, []
    result = judge(header, arrays)
    return report(result, printed, scale), float(round(result.points * scale, 6))


#: What runs a function's hidden checks: :func:`autograder.nbgrader_hook.run_checks`.
RunChecks = Callable[[str, Callable[..., object], Sequence[CheckInputs], float],
                     tuple[dict[str, Any], list[NDArray[Any]], int]]


def grade_here(name: str, func: object, run: RunChecks, *, points: float | None = None,
               seconds: float | None = None) -> float:
    """The hook outside a sandbox (an instructor's own kernel): judge here, return the points.

    Builds the inputs, makes the calls with ``run``, judges, prints the
    verdicts on stdout (trusted code only).

    ``run`` is handed in (the hook's :func:`~autograder.nbgrader_hook.run_checks`), so
    that this module does not import the hook, which imports it.
    """
    contract = load_contract()
    try:
        spec = contract.function(name)
    except KeyError:
        print(f"{name} is not a graded function of this course")
        return 0.0
    if not callable(func):
        print(f"{name}: 0 / {spec.points:g} points\n  - {name} is not defined (did its cell run?)")
        return 0.0
    limit = float(seconds or contract.limits.get("call_seconds", 10.0))
    header, arrays, printed = run(name, func, hidden_inputs(name), limit)
    result = judge(header, arrays)
    print(report(result, printed))
    scale = 1.0 if points is None else float(points) / spec.points
    return float(round(result.points * scale, 6))
