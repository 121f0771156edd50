"""The nbgrader hook's judge: scores outputs in a process that never runs student code.

``python -m autograder judge`` reads one message on stdin (see
:mod:`autograder.protocol`): a header ``{"function": name, "checks": [{"id",
"outcomes": [{"ok": true, "a": k} | {"ok": false, "error_type", ...}]}],
"notes": [...]}`` and the output arrays; it loads the known outputs, scores
every check with :func:`autograder.scoring.score_check` (the same code as the
batch grader) and writes the function's result as JSON on stdout.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from numpy.typing import NDArray

from autograder.cases import load_all
from autograder.contract import load_contract
from autograder.fixtures import load_fixtures
from autograder.protocol import read_message
from autograder.scoring import (
    CallFailed,
    FunctionResult,
    Outcome,
    collapse_not_implemented,
    failed,
    score_check,
)

__all__ = ["judge", "main"]


def _outcome(o: Any, arrays: list[NDArray[Any]]) -> Outcome:
    if isinstance(o, dict) and o.get("ok") is True and isinstance(o.get("a"), int) \
            and 0 <= o["a"] < len(arrays):
        return arrays[o["a"]]
    return CallFailed.from_header(o if isinstance(o, dict) else {})


def judge(header: dict[str, Any], arrays: list[NDArray[Any]]) -> FunctionResult:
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
    by_id = {c["id"]: c for c in header.get("checks", []) if isinstance(c, dict)}
    result = FunctionResult(spec.name, spec.points)
    for check in spec.checks:
        got = by_id.get(check.id)
        if got is None or not got.get("outcomes"):
            reason = str(got.get("reason") or "not run") if got else "not run"
            result.checks.append(failed(check, f"{spec.name} [{check.id}] "
                                               f"{check.description}: {reason}"))
            continue
        outcomes = [_outcome(o, arrays) for o in got["outcomes"]]
        result.checks.append(score_check(spec, check, cases[(spec.name, check.id)], outcomes,
                                         fixtures.get((spec.name, check.id), [])))
    collapse_not_implemented(result)
    return result


def main() -> int:
    """Read from stdin, write the result on stdout."""
    header, arrays = read_message(sys.stdin.fileno())
    result = judge(header, arrays)
    sys.stdout.write(json.dumps(result.to_dict()))
    sys.stdout.flush()
    return 0
