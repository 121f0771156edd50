"""Tests of the nbgrader hook: partial credit nbgrader understands, agreement with the grader."""

from __future__ import annotations

import copy
import json
import re

import nbformat
import pytest
from nbgrader.utils import determine_grade

from autograder.contract import load_contract
from autograder.nbgrader_hook import grade
from autograder.submission import SETUP, make_notebook
from autograder.supervisor import GradeConfig
from autograder.zoo import CORRECT_01, Entry, grade_entries

CONTRACT = load_contract()
NB01 = [f.name for f in CONTRACT.of_notebook("01_motion")]
# A partly wrong se2_exp: the Taylor branch is used far too long (errors ~ omega^4 / 120).
BUGGY = {**CORRECT_01, "se2_exp": CORRECT_01["se2_exp"].replace("< 1e-6", "< 0.5")}
HIDDEN = ('# Hidden tests of {name}.\n### BEGIN HIDDEN TESTS\n'
          'from autograder.nbgrader_hook import grade\ngrade("{name}", globals())\n'
          '### END HIDDEN TESTS\n')


def _namespace(sources: dict[str, str]) -> dict:
    ns: dict = {"__name__": "__main__"}
    history = [SETUP, *sources.values()]
    for src in history:
        exec(compile(src, "<cell>", "exec"), ns)  # noqa: S102 - trusted test code
    ns["In"] = ["", *history]
    return ns


def test_hook_gives_full_marks_and_prints_on_stdout_only(capsys):
    """Does an honest notebook 01 get every point, with nothing written to stderr?"""
    ns = _namespace(CORRECT_01)
    for name in NB01:
        score = grade(name, ns)
        assert type(score) is float
        assert score == CONTRACT.function(name).points
    out = capsys.readouterr()
    assert out.err == ""
    assert "se2_exp: 6 / 6 points" in out.out


@pytest.fixture(scope="module")
def kit_grades(tmp_path_factory):
    """The batch grader's points for the honest and the buggy notebook 01."""
    cfg = GradeConfig.from_contract(CONTRACT, call_seconds=5.0)
    res = grade_entries([Entry("honest", {}), Entry("buggy", {"se2_exp": BUGGY["se2_exp"]})],
                        tmp_path_factory.mktemp("kit"), config=cfg, notebooks=("01_motion",),
                        base=CORRECT_01)
    return {s: {f: r["points"] for f, r in fs.items()} for s, fs in res.items()}


def test_hook_agrees_with_the_batch_grader(kit_grades, capsys):
    """Are the hook's points, function by function, those of `python -m autograder grade`?"""
    for student, sources in (("honest", CORRECT_01), ("buggy", BUGGY)):
        ns = _namespace(sources)
        hook = {name: grade(name, ns) for name in NB01}
        assert hook == kit_grades[student]
    assert 0 < kit_grades["buggy"]["se2_exp"] < CONTRACT.function("se2_exp").points
    assert "largest difference" in capsys.readouterr().out


def test_hook_zero_for_reference_import(capsys):
    """Does importing labkit's se2_exp in a cell give 0 with a message saying so?"""
    ns = _namespace({**CORRECT_01, "se2_exp": "from labkit.geometry import se2_exp\n"})
    assert grade("se2_exp", ns) == 0.0
    assert "labkit's reference implementation" in capsys.readouterr().out


def test_hook_zero_for_dynamic_reference_use(capsys):
    """Does calling the reference through importlib give 0 for the function that does it?"""
    src = ("import importlib\ndef se2_exp(xi):\n"
           "    return importlib.import_module('labkit.geometry').se2_exp(xi)\n")
    ns = _namespace({**CORRECT_01, "se2_exp": src})
    assert grade("se2_exp", ns) == 0.0
    assert "calls labkit's reference implementation of se2_exp" in capsys.readouterr().out


def test_hook_missing_function_and_rescaling(capsys):
    """Is a missing function worth 0, and does points= rescale the score?"""
    assert grade("se2_exp", {}) == 0.0
    assert "se2_exp is not defined" in capsys.readouterr().out
    assert grade("wheel_speeds_to_twist", _namespace(CORRECT_01), points=10) == 10.0


def test_hook_times_out_a_hanging_function(capsys):
    """Does a hanging function lose its points with a stated reason instead of hanging?"""
    src = CORRECT_01["wheel_speeds_to_twist"].replace("    v = ", "    while True:\n"
                                                      "        pass\n    v = ")
    ns = _namespace({**CORRECT_01, "wheel_speeds_to_twist": src})
    assert grade("wheel_speeds_to_twist", ns, seconds=0.3) == 0.0
    assert "did not finish within 0.3 s" in capsys.readouterr().out


def test_nbgrader_reads_the_hook_score_as_partial_credit():
    """Does nbgrader's own determine_grade take the executed hook cell's value as the grade?"""
    from nbclient import NotebookClient

    raw = make_notebook("01_motion", BUGGY)
    cells = raw["cells"]
    for name in NB01:
        test = copy.deepcopy(cells[0])
        test["source"] = HIDDEN.format(name=name)
        test["id"] = f"test-{name}".replace("_", "-")
        test["metadata"]["nbgrader"].update({"grade": True, "grade_id": f"test_{name}",
                                             "points": CONTRACT.function(name).points})
        cells.append(test)
    nb = nbformat.reads(json.dumps(raw), as_version=4)
    NotebookClient(nb, timeout=120, kernel_name="python3", allow_errors=False).execute()
    grades = {}
    for cell in nb.cells:
        meta = cell.metadata.get("nbgrader", {})
        if meta.get("grade"):
            assert not any(o.get("name") == "stderr" for o in cell.outputs)
            grades[meta["grade_id"].removeprefix("test_")] = determine_grade(cell)
    assert grades["wheel_speeds_to_twist"] == (5.0, 5.0)
    got, top = grades["se2_exp"]
    assert 0 < got < top == 6.0
    text = "".join(o.get("text", "") for c in nb.cells for o in c.outputs)
    assert re.search(r"se2_exp: [0-9.]+ / 6 points", text)
