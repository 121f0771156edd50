"""nbgrader's own flow on the kit: generate_assignment, autograde, generate_feedback, export.

Runs in a temporary course directory (the repository's ``nbgrader_config.py``
with its own gradebook) on notebook 01: the instructor's solutions submitted
by one student and untouched stubs by another. nbgrader's points must equal
the kit's grader's for the same notebooks, and the released notebook must not
contain the hidden test region or the solutions.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autograder.contract import load_contract
from autograder.grader import grade_batch
from autograder.supervisor import GradeConfig

ROOT = Path(__file__).resolve().parents[1]
NB = "01_motion"
SOURCE = ROOT / "solutions" / NB / f"{NB}.ipynb"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not SOURCE.exists(), reason=f"{SOURCE} not written yet"),
    pytest.mark.skipif(not (ROOT / "nbgrader_config.py").exists(), reason="no nbgrader_config.py"),
]


TIMES: dict[str, float] = {}


def _nbgrader(course: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "LABKIT_NBGRADER_DB": f"sqlite:///{course / 'gradebook.db'}",
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    start = time.monotonic()
    run = subprocess.run([sys.executable, "-m", "nbgrader", *args], cwd=course, env=env,
                         capture_output=True, text=True, timeout=600, check=False)
    TIMES[" ".join(args[:2])] = TIMES.get(" ".join(args[:2]), 0.0) + time.monotonic() - start
    assert run.returncode == 0, run.stdout + run.stderr
    return run


def _cells(path: Path) -> dict[str, dict]:
    nb = json.loads(path.read_text())
    return {c["metadata"]["nbgrader"]["grade_id"]: c for c in nb["cells"]
            if c.get("metadata", {}).get("nbgrader", {}).get("grade_id")}


def _submit(release: Path, sources: dict[str, dict] | None, dest: Path) -> None:
    """The released notebook, with the solution cells of ``sources`` filled in."""
    nb = json.loads(release.read_text())
    for cell in nb["cells"]:
        meta = cell.get("metadata", {}).get("nbgrader", {})
        if sources and meta.get("solution") and meta.get("grade_id") in sources:
            cell["source"] = sources[meta["grade_id"]]["source"]
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(nb))


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    """A course directory after generate_assignment, autograde, generate_feedback and export."""
    course = tmp_path_factory.mktemp("course")
    shutil.copy(ROOT / "nbgrader_config.py", course / "nbgrader_config.py")
    shutil.copytree(ROOT / "solutions" / NB, course / "solutions" / NB)
    _nbgrader(course, "generate_assignment", NB, "--force")
    release = course / "notebooks" / NB / f"{NB}.ipynb"
    solution = _cells(SOURCE)
    for student, sources in (("alice", solution), ("bob", None)):
        _submit(release, sources, course / "submitted" / student / NB / f"{NB}.ipynb")
    start = time.monotonic()
    _nbgrader(course, "autograde", NB, "--force")
    seconds = time.monotonic() - start
    _nbgrader(course, "generate_feedback", NB, "--force")
    return {"course": course, "release": release, "autograde_seconds": seconds, "times": TIMES}


def test_released_notebook_has_no_hidden_tests_or_solutions(course):
    """Does the student version carry neither the hidden region nor the solution code?"""
    text = course["release"].read_text()
    assert "BEGIN HIDDEN TESTS" not in text
    assert "nbgrader_hook" not in text
    assert "BEGIN SOLUTION" not in text
    assert "raise NotImplementedError(todo())" in text


def test_nbgrader_scores_agree_with_the_kit_grader(course):
    """Are nbgrader's points per student those of `python -m autograder grade`?"""
    from nbgrader.api import Gradebook

    with Gradebook(f"sqlite:///{course['course'] / 'gradebook.db'}") as gb:
        nbgrader = {s: float(gb.find_submission(NB, s).score) for s in ("alice", "bob")}
    out = course["course"] / "kit_out"
    grade_batch(course["course"] / "submitted", out, progress=False,
                config=GradeConfig.from_contract(load_contract()))
    kit: dict[str, float] = {}
    for r in csv.DictReader((out / "grades.csv").read_text().splitlines()):
        if r["notebook"] == NB:
            kit[r["student"]] = kit.get(r["student"], 0.0) + float(r["points"])
    total = sum(f.points for f in load_contract().of_notebook(NB))
    assert nbgrader == kit == {"alice": total, "bob": 0.0}


def test_feedback_reveals_no_known_outputs(course):
    """Does the returned feedback carry points and messages but no known output values?"""
    feedback = next((course["course"] / "feedback" / "bob" / NB).glob("*.html")).read_text()
    assert "not implemented yet" in feedback
    assert "fixtures" not in feedback
    assert "nbgrader_hook" not in feedback  # hidden regions are cleared in feedback too
