"""Does every check of every graded function fail on trivial baselines?

A baseline is a function that does not compute anything: it returns its
first input unchanged, zeros, NaN, a constant, or the expected value of the
function's first public case (shown to students), whatever it is given.
Zeros, NaN and the constant take the shape and dtype of labkit's reference
output for the same call (so only the values are wrong), which makes them
the strongest of their kind. Each one must lose every check: no check may be
earned by a function that ignores its inputs (``score_in_process``, trusted
code: the baselines are ours). Where the reference raises (a documented
error), the baselines return instead, shaped like the first argument.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from zoo import score_in_process

from autograder.contract import load_contract
from autograder.fixtures import PUBLIC_PATH
from labkit.checks.spec import decode

CONTRACT = load_contract()
NAMES = [f.name for f in CONTRACT.functions]


def _ref(name: str) -> Callable[..., Any]:
    f = CONTRACT.function(name)
    func: Callable[..., Any] = getattr(importlib.import_module(f.reference), name)
    return func


def _public_expected(name: str) -> np.ndarray:
    import json

    data = json.loads(PUBLIC_PATH.read_text())["functions"][name]
    with np.load(PUBLIC_PATH.with_suffix(".npz")) as npz:
        arrays = [npz[f"a{i}"] for i in range(len(npz.files))]
    for case in data:
        if "expected" in case:
            return np.asarray(decode(case["expected"], arrays))
    return np.zeros(3)


def _like_reference(name: str, fill: Callable[[np.ndarray], np.ndarray]) -> Callable[..., Any]:
    ref = _ref(name)

    def baseline(*args: Any, **kwargs: Any) -> np.ndarray:
        try:
            out = np.asarray(ref(*args, **kwargs))
        except Exception:  # noqa: BLE001 - where the reference raises, a baseline returns
            first = args[0]
            out = np.zeros(np.shape(first) if isinstance(first, np.ndarray) else (3,))
        return fill(out)

    return baseline


def _constant(out: np.ndarray) -> np.ndarray:
    return np.full_like(out, 1 if out.dtype.kind in "biu" else 0.5)


def _baselines(name: str) -> dict[str, Callable[..., Any]]:
    public = _public_expected(name)
    return {
        "input_unchanged": lambda *args, **kwargs: args[0],
        "zeros": _like_reference(name, np.zeros_like),
        "nan": _like_reference(name, lambda out: np.full(out.shape, np.nan)),
        "constant": _like_reference(name, _constant),
        "public_expected": lambda *args, **kwargs: public.copy(),
    }


BASELINES = ("input_unchanged", "zeros", "nan", "constant", "public_expected")


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("baseline", BASELINES)
def test_every_check_fails_on_a_trivial_baseline(name, baseline):
    """Does each check of the function lose its points on this baseline?"""
    func = _baselines(name)[baseline]
    with np.errstate(all="ignore"):
        result = score_in_process(name, func)
    earned = [(c.id, c.points) for c in result.checks if c.points > 0]
    assert not earned, f"{name} earns {earned} by returning {baseline}"
