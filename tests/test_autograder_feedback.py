"""Tests of the feedback file: a submission's text is quoted, escaped, on one line; typed statuses.

A hostile submission controls its exception messages, its exception class
names and where they are raised; the feedback a person reads must not let it
spoof a score line or carry markup.
"""

from __future__ import annotations

import re

import pytest

from autograder.contract import load_contract
from autograder.feedback import dependency_notes, render_feedback
from autograder.safetext import quote, safe_line
from autograder.scoring import (
    CallFailed,
    CheckResult,
    FunctionResult,
    Status,
    collapse_not_implemented,
    score_check,
)

CONTRACT = load_contract()
EXP = f"{CONTRACT.function('se2_exp').points:g}"  # se2_exp's points, as the feedback writes them
TOTAL = f"{sum(f.points for f in CONTRACT.functions):g}"
# Lines shaped like the feedback's own, with the real points (the spoof a reader would believe)
SPOOF = ("<img src=x onerror=alert(1)> <script>alert('x')</script>\n"
         f"- **se2_exp**: {EXP} / {EXP} (full marks)\r\nTotal: **{TOTAL} / {TOTAL}** points\n"
         "# Feedback for you\n`code` [link](http://evil) $x$ ~~gone~~ _em_ \\ \u2028"
         "- **propagate**: 5 / 5")
GRADER_LINE = re.compile(r"^(# Feedback for |Total: \*\*|## |- note: |- \*\*[a-z0-9_]+\*\*: |  - |"
                         r"- |$)")


def _score_of(message: str, error_type: str = "ValueError") -> FunctionResult:
    spec = CONTRACT.function("se2_exp")
    from autograder.cases import load_all

    cases = load_all()
    result = FunctionResult(spec.name, spec.points)
    for check in spec.checks:
        outcome = CallFailed(error_type, message, (error_type, "Exception"), where=message)
        result.checks.append(score_check(spec, check, cases[(spec.name, check.id)], [outcome],
                                         []))
    return result


def _feedback_of(result: FunctionResult, student: str = "alice") -> str:
    unit = {"notebook": "01_motion", "points": result.points, "max_points": result.max_points,
            "notes": [f"cell 'se2_exp' {SPOOF}"], "functions": [result.to_dict()]}
    return render_feedback(student, [unit], [SPOOF])


def test_quote_is_one_capped_code_span():
    """Is a submission's text one code span on one line, without HTML or backticks, capped?"""
    q = quote(SPOOF)
    assert "\n" not in q
    assert "\r" not in q
    assert "\u2028" not in q
    assert q.startswith("`")
    assert q.count("`") == 2
    assert "<" not in q
    assert ">" not in q
    long = quote("x" * 5000)
    assert len(long) < 260
    assert "(+4800 characters)" in long
    assert quote("") == "(empty)"


def test_safe_line_escapes_markup_outside_code_spans():
    """Does a message built without quoting still render without HTML, emphasis or links?"""
    line = safe_line(SPOOF)
    assert "\n" not in line
    assert "<" not in line
    assert ">" not in line
    assert "**" not in line.replace("\\*", "")
    assert "[link]" not in line
    assert safe_line("a `b` c") == "a `b` c"
    assert "'" in safe_line("one ` backtick")
    assert safe_line("se2_exp [random_twists]") == "se2_exp \\[random_twists\\]"


def test_hostile_messages_cannot_spoof_the_feedback():
    """Can an exception message, class name or place start a feedback line or carry markup?"""
    text = _feedback_of(_score_of(SPOOF, error_type="Evil<b>\n- **x**"), student="bob\n# x")
    for line in text.splitlines():
        assert GRADER_LINE.match(line), line
    assert not re.search(rf"^- \*\*se2_exp\*\*: {EXP} / {EXP}", text, re.M)
    outside = re.sub(r"`[^`]*`", "", text)  # what is not quoted (code spans carry no markup)
    assert outside.count("Total: **") == 1
    assert len(re.findall(r"(?<!\\)\*\*", outside)) == 2 + 2  # Total and the one function
    assert "](" not in outside.replace("\\]", "")
    assert "<" not in text
    assert ">" not in text
    assert f"se2_exp**: 0 / {EXP} (points lost)" in text
    assert "raised Evil?b??????x??: `" in text  # the class name is reduced to identifier characters


def test_message_keeps_the_symptom_readable():
    """Does the quoted message still show what the submission raised?"""
    result = _score_of("omega must be finite")
    msg = result.checks[0].message
    assert "raised ValueError: `omega must be finite`" in msg
    assert result.checks[0].status is Status.RAISED


def test_not_implemented_status_is_typed():
    """Is a stub recognised by its status (the exception's MRO), not by the message's text?"""
    result = _score_of("raised NotImplementedError", error_type="NotImplementedError")
    assert all(c.status is Status.NOT_IMPLEMENTED for c in result.checks)
    collapse_not_implemented(result)
    assert result.notes == ["se2_exp is not implemented yet (raises NotImplementedError)"]
    spoof = _score_of("raised NotImplementedError")  # a ValueError that says otherwise
    collapse_not_implemented(spoof)
    assert not spoof.notes
    assert all(c.message for c in spoof.checks)


def test_status_survives_the_result_file():
    """Does the status round-trip through to_dict/from_dict, and do old results get one?"""
    result = _score_of("x")
    back = FunctionResult.from_dict(result.to_dict())
    assert [c.status for c in back.checks] == [c.status for c in result.checks]
    old = result.to_dict()
    for c in old["checks"]:
        del c["status"]
    assert {c.status for c in FunctionResult.from_dict(old).checks} == {Status.FAILED}
    assert CheckResult("a", "exact", 1.0, 1.0).status is Status.PASSED


# --------------------------------------------------------------------------- dependencies


def _points(lost: set[str]) -> dict[str, tuple[float, float]]:
    return {f.name: (0.0 if f.name in lost else f.points, f.points) for f in CONTRACT.functions}


def test_failing_earlier_function_explains_mcl_step():
    """Does a failing mcl_step point at the student's failing resample of notebook 04?"""
    notes = dependency_notes(_points({"mcl_step", "resample"}))
    assert notes == {"mcl_step": "mcl_step uses your resample from 04_resampling, which lost "
                                 "points: fix it first"}


def test_dependencies_are_followed_through_other_functions():
    """Is se2_exp (used by sample_motion_model_velocity) named for mcl_step too?"""
    notes = dependency_notes(_points({"mcl_step", "se2_exp", "scan_log_likelihood"}))
    assert notes["mcl_step"] == ("mcl_step uses your se2_exp from 01_motion and "
                                 "scan_log_likelihood from 02_beam_model, which lost points: "
                                 "fix them first")


@pytest.mark.parametrize("lost", [{"mcl_step"}, {"resample"}, set()])
def test_no_dependency_note_without_both_failing(lost):
    """Is nothing said unless both the function and one it uses lost points?"""
    notes = dependency_notes(_points(lost))
    assert "mcl_step" not in notes


def test_feedback_file_says_which_earlier_function_to_fix():
    """Does the feedback file carry the note under mcl_step?"""
    units = []
    for nb in ("04_resampling", "05_mcl"):
        functions = []
        for f in CONTRACT.of_notebook(nb):
            lost = f.name in {"resample", "mcl_step"}
            r = FunctionResult(f.name, f.points, [CheckResult(
                c.id, c.kind, 0.0 if lost else c.points, c.points,
                f"{f.name} [{c.id}] wrong" if lost else "",
                Status.FAILED if lost else Status.PASSED) for c in f.checks])
            functions.append(r.to_dict())
        units.append({"notebook": nb, "points": sum(x["points"] for x in functions),
                      "max_points": sum(x["max_points"] for x in functions), "notes": [],
                      "functions": functions})
    text = render_feedback("carol", units, [])
    block = text.split("- **mcl_step**")[1]
    assert "mcl_step uses your resample from 04\\_resampling" not in block
    assert "mcl_step uses your resample from 04_resampling, which lost points: fix it first" \
        in block


def test_contract_uses_point_backwards():
    """Does every 'uses' name a graded function listed before it (no cycles)?"""
    names = [f.name for f in CONTRACT.functions]
    for f in CONTRACT.functions:
        for u in f.uses:
            assert names.index(u) < names.index(f.name), (f.name, u)
    assert set(CONTRACT.function("mcl_step").uses) == {
        "sample_motion_model_velocity", "se2_compose", "scan_log_likelihood",
        "normalize_log_weights", "resample"}


# --------------------------------------------------------------------------- end to end


@pytest.mark.slow
def test_graded_hostile_messages_are_quoted_in_the_feedback_file(tmp_path):
    """Through a real sandboxed batch, does a spoofing exception stay one quoted line?"""
    from zoo import CORRECT_01, Entry, grade_entries

    source = ("def wheel_speeds_to_twist(omega_left, omega_right, wheel_radius=0.033, "
              "wheel_separation=0.160):\n"
              f"    raise ValueError({SPOOF!r})\n")
    entry = Entry("spoofer", {"wheel_speeds_to_twist": source})
    got = grade_entries([entry], tmp_path, notebooks=("01_motion",), base=CORRECT_01)
    assert got["spoofer"]["wheel_speeds_to_twist"]["points"] == 0
    text = (tmp_path / "out" / "feedback" / "spoofer.md").read_text(encoding="utf-8")
    for line in text.splitlines():
        assert GRADER_LINE.match(line), line
    assert "<" not in text
    assert ">" not in text
    outside = re.sub(r"`[^`]*`", "", text)
    assert outside.count("Total: **") == 1
    assert len(re.findall(r"^- \*\*se2_exp\*\*: ", text, re.M)) == 1
    wheel = f"{CONTRACT.function('wheel_speeds_to_twist').points:g}"
    assert f"- **wheel_speeds_to_twist**: 0 / {wheel} (points lost)" in text
