"""End-to-end tests of the batch grader: sandboxed workers, CSV, feedback, resuming.

One batch (graded once per module, two supervisors in parallel, short time
limits) holds an honest student, the instructor's solution cells as a
submission, untouched stubs, a broken notebook file and a link out of the
submission; the tests read its results. The hostile kinds are graded beside
honest students once, in ``tests/test_autograder_zoo.py``'s hostile batch.
"""

from __future__ import annotations

import csv
import importlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from zoo import CORRECT_01, Entry, grade_entries, subprocess_env
from zoo.submission import write_submission

from autograder.contract import load_contract
from autograder.grader import grade_batch
from autograder.supervisor import GradeConfig

# One worker for the whole module: its module-scoped fixture is built once, not once per worker.
pytestmark = pytest.mark.xdist_group("autograder_grade")

CONTRACT = load_contract()
ROOT = Path(__file__).resolve().parents[1]


def _importable(module: str) -> bool:
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


# Assignments whose reference implementations exist (all five once labkit is complete).
READY = tuple(nb for nb in CONTRACT.notebooks
              if all(_importable(f.reference) for f in CONTRACT.of_notebook(nb)))
FAST = replace(GradeConfig.from_contract(CONTRACT), call_seconds=1.5, cell_seconds=5.0,
               notebook_seconds=40.0)
W = "wheel_speeds_to_twist"


def _results(out: Path) -> dict[str, dict[str, dict]]:
    res: dict[str, dict[str, dict]] = {}
    for path in (out / "results").glob("*/*.json"):
        data = json.loads(path.read_text())
        res.setdefault(data["student"], {})[data["notebook"]] = data
    return res


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """Grade the batch once: an honest notebook 01, the instructor's solution cells as a
    submission, stubs, a broken file and a link (the hostile kinds are graded, beside honest
    students, in tests/test_autograder_zoo.py's one hostile batch)."""
    root = tmp_path_factory.mktemp("batch")
    subs = root / "others"
    write_submission(subs, "honest", CORRECT_01, notebooks=("01_motion",))
    write_submission(subs, "instructor_cells", notebooks=READY)
    write_submission(subs, "stubs", fill="stub", notebooks=READY)
    (subs / "broken").mkdir()
    (subs / "broken" / "01_motion.ipynb").write_text("{ this is not json")
    (subs / "linked").mkdir()  # a link to the instructor's solution notebook
    (subs / "linked" / "01_motion.ipynb").symlink_to(
        ROOT / "solutions" / "01_motion" / "01_motion.ipynb")
    grade_batch(subs, root / "others_out", jobs=2, config=FAST, progress=False)
    return {"root": root, "others": _results(root / "others_out")}


def test_solution_cells_submission_scores_full_marks(batch):
    """Do the instructor's solution cells, submitted as notebooks, earn every point?"""
    got = batch["others"]["instructor_cells"]
    for nb in READY:
        assert got[nb]["points"] == got[nb]["max_points"] > 0, (nb, got[nb]["notes"])


def test_own_implementation_scores_full_marks(batch):
    """Does an honest student's own notebook 01 (plain numpy) earn full marks?"""
    got = batch["others"]["honest"]["01_motion"]
    assert got["points"] == got["max_points"] > 0, got["notes"]


def test_stubs_score_zero_without_crashing(batch):
    """Do untouched stubs score 0 with a 'not implemented yet' note, every notebook graded?"""
    got = batch["others"]["stubs"]
    assert set(got) == set(CONTRACT.notebooks)
    for nb in READY:
        assert got[nb]["points"] == 0
        for f in got[nb]["functions"]:
            assert f["notes"] == [f"{f['name']} is not implemented yet (raises "
                                  "NotImplementedError)"], f


def test_broken_notebook_gets_zero_with_reason(batch):
    """Is a notebook file that is not JSON graded 0 with the reason, and a missing one too?"""
    got = batch["others"]["broken"]
    assert got["01_motion"]["points"] == 0
    assert any("not valid JSON" in n for f in got["01_motion"]["functions"] for n in f["notes"])
    assert any("was not submitted" in n for f in got["03_mapping"]["functions"]
               for n in f["notes"])


def test_link_to_a_file_outside_the_submission_is_ignored(batch):
    """Is a notebook that links to the instructor's solutions ignored (not submitted, 0)?"""
    got = batch["others"]["linked"]
    assert all(got[nb]["points"] == 0 for nb in got)
    feedback = (batch["root"] / "others_out" / "feedback" / "linked.md").read_text()
    assert "outside the submission" in feedback


def test_grades_csv_format(batch):
    """Has grades.csv one row per student, notebook and graded function, with sane points?"""
    out = batch["root"] / "others_out"
    rows = list(csv.DictReader((out / "grades.csv").read_text().splitlines()))
    assert list(rows[0]) == ["student", "notebook", "function", "points", "max_points"]
    expected = {(s, f.notebook, f.name)
                for s in ("broken", "honest", "linked", "stubs", "instructor_cells")
                for f in CONTRACT.functions}
    assert {(r["student"], r["notebook"], r["function"]) for r in rows} == expected
    for r in rows:
        assert 0 <= float(r["points"]) <= float(r["max_points"]) == \
            CONTRACT.function(r["function"]).points
    feedback = (out / "feedback" / "stubs.md").read_text()
    assert feedback.startswith("# Feedback for stubs")


def test_feedback_names_the_difference_not_the_expected_values(tmp_path):
    """Does a wrong function's feedback give the size of the error but no known output?"""
    bug = Entry("bug", {"se2_exp": CORRECT_01["se2_exp"].replace("< 1e-6", "< 0.5")})
    got = grade_entries([bug], tmp_path, config=FAST, notebooks=("01_motion",),
                        base=CORRECT_01)["bug"]["se2_exp"]
    assert 0 < got["points"] < got["max_points"]
    text = "\n".join(got["feedback"])
    assert "se2_exp [random_twists]" in text
    assert "largest difference" in text
    from autograder.fixtures import load_fixtures

    known = np.concatenate([a.ravel() for (f, _), arrs in load_fixtures().items()
                            if f == "se2_exp" for a in arrs])
    shown = [f"{v:.4g}" for v in known]
    assert not [v for v in shown if len(v.lstrip("-")) >= 5 and "e" not in v and v in text]


def test_resume_skips_finished_and_regrades_changed(tmp_path):
    """Does a re-run skip graded units, --force regrade, and an edited notebook get regraded?"""

    subs, out = tmp_path / "subs", tmp_path / "out"
    write_submission(subs, "ann", dict(CORRECT_01), notebooks=("01_motion",))
    write_submission(subs, "bob", fill="stub", notebooks=("01_motion",))
    grade_batch(subs, out, config=FAST, progress=False)
    files = sorted((out / "results").glob("*/*.json"))
    stamp = {p: p.stat().st_mtime_ns for p in files}
    grade_batch(subs, out, config=FAST, progress=False)
    assert {p: p.stat().st_mtime_ns for p in files} == stamp
    nb = subs / "bob" / "01_motion.ipynb"
    nb.write_text(nb.read_text().replace("raise NotImplementedError(todo())",
                                         "return None"))
    grade_batch(subs, out, config=FAST, progress=False)
    changed = {p for p in files if p.stat().st_mtime_ns != stamp[p]}
    assert changed == {out / "results" / "bob" / "01_motion.json"}
    grade_batch(subs, out, config=FAST, progress=False, force=True)
    assert all(p.stat().st_mtime_ns != stamp[p] for p in files)


def _three_motion_students(tmp_path):
    """Three correct ``01_motion`` submissions, the output folder, and the grade command."""

    subs, out = tmp_path / "subs", tmp_path / "out"
    for k in range(3):
        write_submission(subs, f"s{k}", dict(CORRECT_01), notebooks=("01_motion",))
    cmd = [sys.executable, "-m", "autograder", "grade", str(subs), "--out", str(out),
           "--no-progress"]
    return subs, out, cmd


def test_killed_grader_loses_nothing(tmp_path):
    """Does killing `python -m autograder grade` keep finished results and a re-run finish?"""
    subs, out, cmd = _three_motion_students(tmp_path)
    cmd += ["--call-seconds", "5"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not list((out / "results").glob("*/01_motion.json")):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    first = list((out / "results").glob("*/*.json"))
    assert first, "nothing graded before the kill"
    stamps = {p: p.stat().st_mtime_ns for p in first}
    for p in first:
        json.loads(p.read_text())  # complete, never half-written
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, check=True)
    assert "grades.csv" in done.stdout
    assert {p: p.stat().st_mtime_ns for p in first} == stamps
    rows = list(csv.DictReader((out / "grades.csv").read_text().splitlines()))
    motion = [r for r in rows if r["notebook"] == "01_motion"]
    assert len(motion) == 3 * len(CONTRACT.of_notebook("01_motion"))
    assert all(r["points"] == r["max_points"] for r in motion)


# Run as a subreaper: whatever the killed grader leaves behind becomes this process's child.
_LEFT_BEHIND = r"""
import os, signal, subprocess, sys, time
from zoo.measure import _adopt_orphans
assert _adopt_orphans()

def stat(pid):
    with open(f"/proc/{pid}/stat") as fh:
        return int(fh.read().rpartition(")")[2].split()[1])  # the parent's pid

def tree(root):
    pids = {int(p) for p in os.listdir("/proc") if p.isdigit()}
    parent = {}
    for p in pids:
        try:
            parent[p] = stat(p)
        except OSError:
            pass
    inside = {root}
    for _ in range(10):
        inside |= {p for p, q in parent.items() if q in inside}
    return inside, parent

grader = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
deadline = time.monotonic() + 120
while len(tree(grader.pid)[0]) < 6 and time.monotonic() < deadline:  # both workers asleep
    time.sleep(0.1)
print(len(tree(grader.pid)[0]))
time.sleep(1.0)
grader.kill()
grader.wait()
end = time.monotonic() + 20
left = -1
while time.monotonic() < end:
    try:
        pid, _ = os.waitpid(-1, os.WNOHANG)
    except ChildProcessError:
        left = 0
        break
    if pid == 0:
        time.sleep(0.05)
if left:
    inside, parent = tree(os.getpid())
    left = len(inside) - 1
    for p in inside - {os.getpid()}:
        os.kill(p, signal.SIGKILL)
print(left)
"""


def test_killed_grader_leaves_no_process_behind(tmp_path):
    """Does SIGKILL of the grader alone end its pool process, sandboxes and sleeping workers?"""
    from zoo.hostile import _SIG

    subs, out = tmp_path / "subs", tmp_path / "out"
    for k in range(4):
        write_submission(subs, f"sleeper{k}", {W: "import time\n" + _SIG
                                               + "    time.sleep(10000)\n"},
                         notebooks=("01_motion",))
    cmd = [sys.executable, "-m", "autograder", "grade", str(subs), "--out", str(out),
           "--no-progress", "--jobs", "2", "--call-seconds", "100"]
    run = subprocess.run([sys.executable, "-c", _LEFT_BEHIND, *cmd], cwd=ROOT,
                         capture_output=True, text=True, timeout=200, check=True,
                         env=subprocess_env())
    running, left = (int(x) for x in run.stdout.split())
    assert running >= 6  # grader, pool process, two sandboxes (bwrap, fork server, worker)
    assert left == 0


def test_nbgrader_submitted_layout(tmp_path):
    """Are course/submitted/<student>/<assignment>/<nb>.ipynb submissions found and graded?"""

    flat = tmp_path / "flat"
    write_submission(flat, "carol", {W: CORRECT_01[W]}, fill="stub", notebooks=("01_motion",))
    dest = tmp_path / "course" / "submitted" / "carol" / "01_motion"
    dest.mkdir(parents=True)
    (flat / "carol" / "01_motion.ipynb").rename(dest / "01_motion.ipynb")
    grade_batch(tmp_path / "course", tmp_path / "out", config=FAST, progress=False)
    rows = {(r["student"], r["function"]): r for r in
            csv.DictReader((tmp_path / "out" / "grades.csv").read_text().splitlines())}
    assert rows[("carol", W)]["points"] == rows[("carol", W)]["max_points"]
    assert rows[("carol", "se2_exp")]["points"] == "0"


SOLUTIONS = sorted((ROOT / "solutions").glob("*/*.ipynb"))


@pytest.mark.skipif(not SOLUTIONS, reason="no solution notebooks in solutions/ yet")
def test_solution_notebooks_score_full_marks(tmp_path):
    """Do the instructor's solution notebooks (solutions/) earn every point of their notebook?"""
    import shutil

    student = tmp_path / "subs" / "instructor"
    student.mkdir(parents=True)
    present = []
    for nb in SOLUTIONS:
        if nb.stem in CONTRACT.notebooks:
            shutil.copy(nb, student / nb.name)
            present.append(nb.stem)
    grade_batch(tmp_path / "subs", tmp_path / "out", jobs=2, progress=False,
                config=replace(FAST, call_seconds=10.0, notebook_seconds=120.0))
    got = _results(tmp_path / "out")["instructor"]
    for nb in present:
        assert got[nb]["points"] == got[nb]["max_points"], (nb, got[nb]["notes"], [
            (f["name"], f["notes"], [c["message"] for c in f["checks"] if c["message"]])
            for f in got[nb]["functions"] if f["points"] < f["max_points"]])
        assert not got[nb]["notes"], got[nb]["notes"]


def test_command_line_with_two_jobs(tmp_path):
    """Does `python -m autograder grade --jobs 2` (a sandbox per student) grade every unit?"""
    _, out, cmd = _three_motion_students(tmp_path)
    done = subprocess.run([*cmd, "--jobs", "2"], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, check=True)
    assert "grades.csv" in done.stdout
    rows = list(csv.DictReader((out / "grades.csv").read_text().splitlines()))
    motion = [r for r in rows if r["notebook"] == "01_motion"]
    assert len(motion) == 3 * len(CONTRACT.of_notebook("01_motion"))
    assert all(r["points"] == r["max_points"] for r in motion)
