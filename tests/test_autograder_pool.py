"""Tests of the batch pool (:mod:`autograder.pool`): shared claims, lost units, errors.

The graded function here is a stand-in (it sleeps and reports its process),
so these tests check the pool itself: every unit is graded exactly once by
someone, a pool process that dies mid-unit costs nothing, and an exception
inside a pool process reaches the grader with the unit's name.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from autograder.pool import PoolError, run_pool


def _grade(tag: str, marker: str, grader_pid: int) -> dict:
    """Stand-in for ``grade_unit``; "die" kills a pool process once, "raise" raises there.

    The grader's process waits (up to 60 s) until a pool process has started
    grading, so that the pool does get the units at the front.
    """
    started = Path(marker + ".pool")
    in_pool = os.getpid() != grader_pid
    if in_pool:
        started.touch()
    deadline = time.monotonic() + 60
    while not in_pool and not started.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    if in_pool and tag == "die" and not os.path.exists(marker):
        Path(marker).write_text("died")
        os._exit(3)
    if in_pool and tag == "raise":
        msg = "the grader's own bug"
        raise ValueError(msg)
    time.sleep(0.02)
    return {"tag": tag, "pid": os.getpid()}


def _run(tags: list[str], tmp_path: Path) -> list[dict]:
    marker = str(tmp_path / "died")
    done: list[dict] = []
    run_pool([(t, marker, os.getpid()) for t in tags], _grade, 2, done.append,
             inputs=dict, wait_inputs=5.0)
    return done


def test_every_unit_is_graded_once_by_both_supervisors(tmp_path):
    """Do the pool and the grader share the units, each graded exactly once?"""
    tags = [f"u{k}" for k in range(40)]
    done = _run(tags, tmp_path)
    assert sorted(d["tag"] for d in done) == sorted(tags)
    pids = {d["pid"] for d in done}
    assert os.getpid() in pids
    assert len(pids) == 2


def test_a_pool_process_that_dies_loses_nothing(tmp_path):
    """Is the unit a pool process died on graded again, and every other unit once?"""
    tags = ["die", *(f"u{k}" for k in range(15))]
    done = _run(tags, tmp_path)
    assert (tmp_path / "died").exists()  # the pool process did die on it
    assert sorted(d["tag"] for d in done) == sorted(tags)


def test_an_error_in_a_pool_process_names_the_unit(tmp_path):
    """Does the grader's own exception in a pool process surface here, naming the unit?"""
    with pytest.raises(PoolError, match=r"(?s)grading raise failed in a pool process.*own bug"):
        _run(["raise", *(f"u{k}" for k in range(8))], tmp_path)
