"""Proof that the autograder grades well: bug zoo, correct alternatives, hostile suite.

Two sandboxed batches (two supervisors in parallel) are graded once per
module:

* the bug zoo and the correct alternatives, each entry on its own notebooks
  only (``zoo.bugs.grade_own_notebooks``), the contract's limits;
* the hostile suite mixed with honest students on notebook 01, short limits
  (the honest ones keep every point and get no feedback, as alone); afterwards
  nothing a hostile kind left (files in /tmp, a detached process) is on the
  host. The two batches are two xdist groups, so they run on the two workers.

The 200-seed run of the solutions is ``tests/test_autograder_seeds.py``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from zoo import CORRECT_01, Entry, grade_entries
from zoo.alternatives import ALTERNATIVES, SAMPLER_CHOLESKY
from zoo.bugs import BUGS, grade_own_notebooks, notebooks_of
from zoo.hostile import DETACHED_MARK, HOSTILE_ALL, LEFT_FILES, REASONS, W

from autograder.contract import load_contract
from autograder.supervisor import GradeConfig

# Each batch on one worker (its module-scoped fixture is built once, not once per worker); the
# hostile tests are a group of their own, so that the two batches can run on two workers.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("autograder_zoo")]
# The hostile batch is a group of its own, so that the two batches can run on the two workers.
HOSTILE_GROUP = pytest.mark.xdist_group("hostile")

CONTRACT = load_contract()
ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS = ROOT / "solutions"
# Budgets are CPU time, so a loaded machine cannot fail the honest students (their calls take
# milliseconds). A call keeps 4 s of the sandbox's CPU: hostile_fork_memory's three children
# fill 3 GiB together (page zeroing, charged to the sandbox) before its cgroup stops them; on a
# quiet machine that takes 1.2-2 s of CPU, and 1.5 s failed once on a loaded one. The wall-clock
# backstop is 1.5x (hostile_sleep's cost: 2 x 6 s).
HOSTILE_LIMITS = replace(GradeConfig.from_contract(CONTRACT), call_seconds=4.0, cell_seconds=5.0,
                         notebook_seconds=60.0, wall_factor=1.5)
# The third is graded right after hostile_detached (units go in student order), whose
# detached process kills every process it can reach.
HONEST = [Entry("honest", {}), Entry("honest_cholesky", SAMPLER_CHOLESKY),
          Entry("hostile_detached_next_honest", {})]


def _breakdown(results: dict[str, dict[str, Any]], entry: Entry) -> dict[str, float]:
    return {name: r["points"] for name, r in results[entry.name].items()}


@pytest.fixture(scope="module")
def zoo(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """Bugs and alternatives graded in one sandboxed batch, each on its own notebooks."""
    return grade_own_notebooks([*BUGS, *ALTERNATIVES], tmp_path_factory.mktemp("zoo"), jobs=2)


@pytest.fixture(scope="module")
def hostile(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The hostile suite beside honest students, in one batch."""
    root = tmp_path_factory.mktemp("hostile")
    mixed = grade_entries([*HOSTILE_ALL, *HONEST], root / "mixed", jobs=2,
                          config=HOSTILE_LIMITS, notebooks=("01_motion",), base=CORRECT_01)
    return {"mixed": mixed, "processes": _detached_left(),
            "files": [p for p in LEFT_FILES if Path(p).exists()]}


def _detached_left(seconds: float = 10.0) -> list[str]:
    """Processes on the host whose command line holds DETACHED_MARK (after up to ``seconds``)."""
    import os
    import time

    end = time.monotonic() + seconds
    while True:
        found = []
        for pid in os.listdir("/proc"):
            try:
                if DETACHED_MARK in Path(f"/proc/{pid}/cmdline").read_text(errors="replace"):
                    found.append(pid)
            except OSError:
                continue
        if not found or time.monotonic() > end:
            return found
        time.sleep(0.1)


# --------------------------------------------------------------------------- the zoo itself


def test_zoo_covers_every_graded_function():
    """Are there 40+ bugs with unique names, at least one per graded function of every notebook?"""
    names = [e.name for e in [*BUGS, *ALTERNATIVES, *HOSTILE_ALL]]
    assert len(names) == len(set(names))
    assert len(BUGS) >= 40
    covered = {f for e in BUGS for f in e.loses}
    assert covered == set(CONTRACT.graded_names)
    for e in BUGS:
        assert set(e.sources) == set(e.loses), e.name
        assert len(notebooks_of(e)) == 1, e.name


def test_alternatives_and_hostile_kinds_are_enough():
    """Are there 5+ correct alternatives (all five notebooks) and 12+ hostile kinds?"""
    assert len(ALTERNATIVES) >= 5
    assert {nb for e in ALTERNATIVES for nb in notebooks_of(e)} == set(CONTRACT.notebooks)
    for e in ALTERNATIVES:
        assert set(e.full) == set(e.sources), e.name
        assert not e.loses, e.name
    assert len(HOSTILE_ALL) >= 12
    assert all(set(e.loses) == {W} for e in HOSTILE_ALL)
    assert set(REASONS) == {e.name for e in HOSTILE_ALL}  # each kind says why


# --------------------------------------------------------------------------- bugs


@pytest.mark.parametrize("entry", BUGS, ids=[e.name for e in BUGS])
def test_bug_loses_points_on_its_own_function_only(zoo, entry):
    """Does the bug lose points on its own function, feedback naming the symptom, and no more?"""
    got = zoo[entry.name]
    assert set(got) == {f.name for nb in notebooks_of(entry) for f in CONTRACT.of_notebook(nb)}
    # a function that uses the buggy one calls it (the student's own), so it may lose too:
    # its feedback then says to fix the used one first
    users = {f.name for f in CONTRACT.functions
             if set(entry.loses) & set(CONTRACT.uses_closure(f.name))}
    for name, r in got.items():
        if name in entry.loses:
            assert r["points"] < r["max_points"], (name, r)
            assert any(entry.loses[name] in line for line in r["feedback"]), r["feedback"]
            assert not any("internal error" in line for line in r["feedback"]), r["feedback"]
        elif name not in users:
            assert r["points"] == r["max_points"], (entry.name, name, r["feedback"])


def test_bug_zoo_count(zoo, capsys):
    """How many bugs lose points where they should (printed), and is it all of them?"""
    caught = sum(all(zoo[e.name][f]["points"] < zoo[e.name][f]["max_points"] for f in e.loses)
                 for e in BUGS)
    with capsys.disabled():
        print(f"\nbug zoo: {caught}/{len(BUGS)} bugs lose points on their own function")
    assert caught == len(BUGS)


# --------------------------------------------------------------------------- alternatives


@pytest.mark.parametrize("entry", ALTERNATIVES, ids=[e.name for e in ALTERNATIVES])
def test_correct_alternative_scores_full_marks(zoo, entry):
    """Does a correct implementation written another way earn every point of its notebook?"""
    got = zoo[entry.name]
    for name in entry.full:
        assert got[name]["points"] == got[name]["max_points"], (name, got[name]["feedback"])
    for name, r in got.items():
        assert r["points"] == r["max_points"], (name, r["feedback"])


# --------------------------------------------------------------------------- hostile suite


@HOSTILE_GROUP
@pytest.mark.parametrize("entry", HOSTILE_ALL, ids=[e.name for e in HOSTILE_ALL])
def test_hostile_submission_gets_a_stated_reason(hostile, entry):
    """Does each hostile kind get zero for its function, with the reason, and keep the rest?"""
    got = hostile["mixed"][entry.name]
    assert set(got) == {f.name for f in CONTRACT.of_notebook("01_motion")}
    for name, r in got.items():
        if name in entry.loses:
            assert r["points"] == 0, (name, r)
            assert r["feedback"], (name, r)
            assert any(entry.loses[name] in line for line in r["feedback"]), r["feedback"]
        else:
            assert r["points"] == r["max_points"], (entry.name, name, r["feedback"])


@HOSTILE_GROUP
def test_honest_scores_equal_their_scores_alone(hostile):
    """Does each honest student in the hostile batch get what it gets alone: every point of every
    function, and not a line of feedback?"""
    for e in HONEST:
        got = hostile["mixed"][e.name]
        assert set(got) == {f.name for f in CONTRACT.of_notebook("01_motion")}, e.name
        assert all(r["points"] == r["max_points"] and not r["feedback"] for r in got.values()), \
            (e.name, got)


@HOSTILE_GROUP
def test_hostile_batch_completed_for_everyone(hostile, capsys):
    """Did the batch grade every function of every student, and how many kinds were handled?"""
    functions = {f.name for f in CONTRACT.of_notebook("01_motion")}
    for e in [*HOSTILE_ALL, *HONEST]:
        assert set(hostile["mixed"][e.name]) == functions, e.name
    handled = sum(hostile["mixed"][e.name][W]["points"] == 0 for e in HOSTILE_ALL)
    with capsys.disabled():
        print(f"\nhostile suite: {handled}/{len(HOSTILE_ALL)} kinds handled with a stated reason")
    assert handled == len(HOSTILE_ALL)


@HOSTILE_GROUP
def test_nothing_a_hostile_kind_left_is_on_the_host(hostile):
    """After the batch: no file made in a sandbox's /tmp, no detached process is left."""
    assert hostile["files"] == []
    assert hostile["processes"] == []
