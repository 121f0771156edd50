"""Judging one check from the outcomes of its calls (runs where the known outputs are).

Shared by the batch grader's supervisor and by the nbgrader hook's judge
process, so that both give the same points for the same outputs. Nothing here
runs student code: it sees plain arrays and error descriptions only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autograder.cases import CaseImpl, Context
from autograder.contract import CheckSpec, FunctionSpec
from labkit.checks._compare import Verdict, compare_close, compare_equal

__all__ = [
    "CallFailed",
    "CheckResult",
    "FunctionResult",
    "Outcome",
    "collapse_not_implemented",
    "failed",
    "score_check",
]


@dataclass(frozen=True)
class CallFailed:
    """A call that raised (or could not be made): the exception's name, MRO names and message."""

    error_type: str
    message: str
    mro: tuple[str, ...] = ()
    where: str = ""

    def text(self) -> str:
        """One line for feedback."""
        loc = f" ({self.where})" if self.where else ""
        return f"raised {self.error_type}: {self.message}{loc}" if self.message else \
            f"raised {self.error_type}{loc}"

    @classmethod
    def from_header(cls, h: dict[str, Any]) -> CallFailed:
        """From the worker's reply fields (types are checked: the worker is untrusted)."""
        mro = h.get("mro")
        return cls(
            error_type=str(h.get("error_type", "Error"))[:100],
            message=str(h.get("message", ""))[:500],
            mro=tuple(str(m)[:100] for m in mro[:50]) if isinstance(mro, list) else (),
            where=str(h.get("where", ""))[:200],
        )


Outcome = NDArray[Any] | CallFailed


@dataclass
class CheckResult:
    """Points of one check and the feedback when points were lost."""

    id: str
    kind: str
    points: float
    max_points: float
    message: str = ""

    @property
    def passed(self) -> bool:
        """All of the check's points were earned."""
        return self.points >= self.max_points


@dataclass
class FunctionResult:
    """Points of one graded function."""

    name: str
    max_points: float
    checks: list[CheckResult] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def points(self) -> float:
        """Sum over the checks."""
        return float(sum(c.points for c in self.checks))

    def zero(self, reason: str) -> None:
        """Take every point away, with one reason (a note, not repeated on every check)."""
        for c in self.checks:
            c.points = 0.0
            c.message = ""
        if reason not in self.notes:
            self.notes.append(reason)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        d = asdict(self)
        d["points"] = self.points
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FunctionResult:
        """Inverse of :meth:`to_dict`."""
        checks = [CheckResult(**c) for c in d["checks"]]
        return cls(d["name"], float(d["max_points"]), checks, list(d.get("notes", [])))


def failed(check: CheckSpec, message: str) -> CheckResult:
    """A check that earned nothing."""
    return CheckResult(check.id, check.kind, 0.0, check.points, message)


def _compare(check: CheckSpec, got: NDArray[Any], expected: NDArray[Any]) -> Verdict:
    tol = check.tolerance
    if tol.get("exact"):
        return compare_equal(got, expected, integer=expected.dtype.kind in "biu")
    return compare_close(
        got, expected, atol=float(tol.get("atol", 1e-9)), rtol=float(tol.get("rtol", 1e-9)),
        angles=tuple(int(a) for a in tol.get("angles", ())),
    )


def _verdict(impl: CaseImpl, check: CheckSpec, outputs: list[NDArray[Any]],
             expected: list[NDArray[Any]]) -> Verdict:
    if impl.score is not None:
        ctx = Context(outputs, expected, impl.calls, check.tolerance)
        return impl.score(ctx)
    if len(expected) != len(outputs):
        return Verdict(False, "internal: known outputs missing (rebuild the fixtures)")
    for k, (got, exp) in enumerate(zip(outputs, expected, strict=True)):
        v = _compare(check, got, exp)
        if not v.ok:
            where = f"call {k + 1} of {len(outputs)}: " if len(outputs) > 1 else ""
            return Verdict(False, where + v.detail)
    return Verdict(True)


def score_check(
    function: FunctionSpec,
    check: CheckSpec,
    impl: CaseImpl,
    outcomes: list[Outcome],
    expected: list[NDArray[Any]],
) -> CheckResult:
    """Points of one check from the outcomes of its calls.

    The message of a lost check names the function, the check and what was
    wrong (size and place of the largest difference, or the exception), and
    never the expected values.
    """
    prefix = f"{function.name} [{check.id}] {check.description}"
    errors = [o for o in outcomes if isinstance(o, CallFailed)]
    if impl.expect_error is not None:
        if errors and all(impl.expect_error in e.mro or e.error_type == impl.expect_error
                          for e in errors) and len(errors) == len(outcomes):
            return CheckResult(check.id, check.kind, check.points, check.points)
        what = errors[0].text() if errors else "returned normally"
        return failed(check, f"{prefix}: expected {impl.expect_error}, but it {what}")
    if errors:
        return failed(check, f"{prefix}: {errors[0].text()}")
    outputs = [np.asarray(o) for o in outcomes]
    try:
        v = _verdict(impl, check, outputs, expected)
    except Exception as err:  # an odd output must not break grading
        v = Verdict(False, f"output could not be checked ({type(err).__name__}: {err})")
    if v.ok:
        return CheckResult(check.id, check.kind, check.points, check.points)
    return failed(check, f"{prefix}: {v.detail}")


def collapse_not_implemented(result: FunctionResult) -> None:
    """One note instead of one message per check when a function is still a stub."""
    if result.checks and all("raised NotImplementedError" in c.message for c in result.checks):
        for c in result.checks:
            c.message = ""
        result.notes.append(f"{result.name} is not implemented yet (raises NotImplementedError)")
