"""Hidden-check feedback says which property failed and how badly, never the hidden answer.

A hidden check's known outputs are the answer. A difference with its index,
read beside the student's own value at that index, gives it away one
resubmission at a time; so the feedback on hidden checks names the property
(shape, dtype, NaN, how many values are off) and how badly in orders of
magnitude of the tolerance, never a signed difference, never an index.

Each test is built from the reference: a "submission" that returns the
reference's output plus a known offset (trusted code, scored in-process with
:func:`zoo.score_in_process`), whose rendered feedback is then
searched for the offset, the expected values and the submission's values.
The visible checks (public cases, expected values shown anyway) keep their
detailed messages.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from zoo import score_in_process

from autograder.cases import load_all
from autograder.contract import load_contract
from autograder.feedback import render_feedback
from autograder.fixtures import load_fixtures, reference
from autograder.safetext import safe_line
from autograder.scoring import FunctionResult
from labkit.checks import run_cases

CONTRACT = load_contract()
CASES = load_all()
FIXTURES = load_fixtures()
OFFSET = 0.0123456789  # digits that no message writes by itself


def _stored(name: str) -> list[str]:
    """The checks of ``name`` judged against known outputs (no score function, no error)."""
    return [c.id for c in CONTRACT.function(name).checks
            if CASES[(name, c.id)].score is None and CASES[(name, c.id)].expect_error is None
            and (name, c.id) in FIXTURES]


FLOAT_FUNCTIONS = [f.name for f in CONTRACT.functions
                   if any(FIXTURES[(f.name, i)][0].dtype.kind == "f" for i in _stored(f.name))]
INT_FUNCTIONS = [f.name for f in CONTRACT.functions
                 if any(FIXTURES[(f.name, i)][0].dtype.kind in "iu" for i in _stored(f.name))]


def _description(name: str, check_id: str) -> str:
    return next(c.description for c in CONTRACT.function(name).checks if c.id == check_id)


def _shifted(func: Callable[..., Any], shift: float | int) -> Callable[..., Any]:
    def shifted(*args: Any, **kwargs: Any) -> NDArray[Any]:
        return np.asarray(func(*args, **kwargs)) + shift

    return shifted


def _feedback(result: FunctionResult) -> str:
    unit = {"notebook": CONTRACT.function(result.name).notebook, "points": result.points,
            "max_points": result.max_points, "notes": [], "functions": [result.to_dict()]}
    return render_feedback("student", [unit], [], CONTRACT)


def _numbers(values: NDArray[Any]) -> set[str]:
    """How a message could write these values: 3, 4 and 6 significant digits, 3+ digits long."""
    out = set()
    for v in np.unique(np.asarray(values, dtype=float).ravel())[:2000]:
        if not np.isfinite(v) or float(v).is_integer():
            continue
        for fmt in (".3g", ".4g", ".6g"):
            text = format(abs(float(v)), fmt)
            if len(re.sub(r"[^0-9]", "", text.split("e")[0]).lstrip("0")) >= 3:
                out.add(text)
    return out


@pytest.mark.parametrize("name", FLOAT_FUNCTIONS)
def test_hidden_feedback_hides_the_difference_and_the_values(name):
    """Reference + 0.0123...: no offset, no expected value, no returned value, no index?"""
    result = score_in_process(name, _shifted(reference(CONTRACT, name), OFFSET))
    text = _feedback(result)
    lost = [c for c in result.checks if c.id in _stored(name) and not c.passed]
    assert lost, f"{name}: an offset of {OFFSET} should fail a stored check"
    for c in lost:
        assert "times the tolerance" in c.message or "shape" in c.message \
            or "returned" in c.message, c.message
    for c in lost:  # what follows the (public) description, as the feedback file renders it
        detail = c.message.split(f"{_description(name, c.id)}: ", 1)[-1]
        assert safe_line(detail) in text
        assert "index" not in detail
        for shown in (f"{OFFSET:.3g}", f"{OFFSET:.2g}", "0.0123", "123456"):
            assert shown not in detail, (name, c.id, shown, detail)
        assert not re.search(r"(?<![0-9e^])-[0-9]", detail), detail  # no signed number
        for exp in FIXTURES[(name, c.id)]:
            for shown in _numbers(exp) | _numbers(np.asarray(exp, dtype=float) + OFFSET):
                assert shown not in detail, (name, c.id, shown, detail)


@pytest.mark.parametrize("name", INT_FUNCTIONS)
def test_hidden_feedback_of_exact_checks_names_no_index(name):
    """Reference + 1 on integer outputs: how many differ, never where?"""
    result = score_in_process(name, _shifted(reference(CONTRACT, name), 1))
    lost = [c for c in result.checks if c.id in _stored(name) and not c.passed]
    assert lost
    text = _feedback(result)
    for c in lost:  # what follows the (public) description
        detail = c.message.split(f"{_description(name, c.id)}: ", 1)[-1]
        assert safe_line(detail) in text
        assert "index" not in detail
        assert "first" not in detail
    assert any(re.search(r"[0-9]+ of [0-9]+ value\(s\) differ", c.message) for c in lost)


def test_visible_checks_keep_their_detail():
    """The public cases (expected values shown anyway) still name the difference and its place."""
    results = run_cases("se2_exp", _shifted(reference(CONTRACT, "se2_exp"), OFFSET))
    failed = [r for r in results if not r.passed]
    assert failed
    assert any("largest difference 0.0123" in r.detail and "at index" in r.detail
               for r in failed)
    assert all("expected" in r.detail for r in failed)


def test_tolerance_units_are_orders_of_magnitude():
    """Is the size said as a power of ten of the tolerance, with no digits of the difference?"""
    result = score_in_process("se2_exp", _shifted(reference(CONTRACT, "se2_exp"), OFFSET),
                              only=("random_twists",))
    (check,) = result.checks
    # 0.0123 against a tolerance of 1e-9 + 1e-9 |expected|: between 10^6 and 10^8 tolerances
    assert re.search(r"largest difference about 10\^[67] times the tolerance", check.message), \
        check.message
