"""Tests of the grading contract's balance: each notebook's points follow its workload.

``contract.json`` states the expected hours of student work per notebook
(``hours``); a notebook's share of the grade should be its share of the work,
so points per hour may differ between notebooks by a few percent only. The
header of each notebook tells the student the same hours and points.
"""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import pytest

from autograder.contract import CONTRACT_PATH, load_contract, parse_contract
from autograder.errors import ContractError

REPO = Path(__file__).resolve().parents[1]
CONTRACT = load_contract()


def test_points_per_hour_agree_between_notebooks() -> None:
    """Is every notebook's points per hour within 5 % of the course's?"""
    course = sum(CONTRACT.notebook_points(n) for n in CONTRACT.notebooks) / sum(
        CONTRACT.hours.values())
    for name in CONTRACT.notebooks:
        rate = CONTRACT.notebook_points(name) / CONTRACT.hours[name]
        assert abs(rate / course - 1) < 0.05, f"{name}: {rate:.1f} points/h, course {course:.1f}"


def test_each_notebook_is_at_most_three_hours() -> None:
    """Does the contract keep each notebook within the issue's 'about 3 h of student work'?"""
    assert max(CONTRACT.hours.values()) <= 3.0


@pytest.mark.parametrize("folder", ["solutions", "notebooks"])
@pytest.mark.parametrize("name", CONTRACT.notebooks)
def test_notebook_header_states_the_contracts_hours_and_points(folder: str, name: str) -> None:
    """Does each notebook's first cell say its hours, points and number of functions?"""
    nb = json.loads((REPO / folder / name / f"{name}.ipynb").read_text(encoding="utf-8"))
    head = "".join(nb["cells"][0]["source"])
    found = re.search(r"About ([0-9.]+) h of work for ([0-9.]+) points, (\d+) functions", head)
    assert found, head
    assert float(found[1]) == CONTRACT.hours[name]
    assert float(found[2]) == CONTRACT.notebook_points(name)
    assert int(found[3]) == len(CONTRACT.of_notebook(name))


def test_a_notebook_without_hours_is_refused() -> None:
    """Does parse_contract refuse hours that miss a notebook or are not positive?"""
    raw = json.loads(CONTRACT_PATH.read_text(encoding="utf-8"))
    missing = copy.deepcopy(raw)
    del missing["hours"]["05_mcl"]
    with pytest.raises(ContractError, match="hours must give every notebook"):
        parse_contract(missing)
    zero = copy.deepcopy(raw)
    zero["hours"]["04_resampling"] = 0
    with pytest.raises(ContractError, match="hours must give every notebook"):
        parse_contract(zero)


def test_design_md_states_the_contracts_hours_and_points() -> None:
    """Does docs/design.md's list of graded functions give each notebook's hours and points?"""
    text = (REPO / "docs" / "design.md").read_text(encoding="utf-8")
    for name in CONTRACT.notebooks:
        found = re.search(rf"`{name}` \((?:about )?([0-9.]+) h, ([0-9.]+) points\)", text)
        assert found, name
        assert float(found[1]) == CONTRACT.hours[name]
        assert float(found[2]) == CONTRACT.notebook_points(name)
