"""Hidden test cases: the inputs of every check and how its outputs are judged.

Every check listed in ``autograder/contract.json`` has one implementation
here, registered with :func:`case`::

    @case("se2_exp", "straight_line", store=True)
    def _() -> list[Call]:
        return [Call((np.array([[0.3, 0.0, 0.0]]),))]

A case returns the :class:`Call` objects to make (inputs only: arrays,
scalars, ``spec.rng(seed)``, ``spec.grid(...)``; see
:mod:`labkit.checks.spec`). When ``store`` is true the reference outputs of
those calls are the known outputs kept in ``autograder/fixtures`` and, unless
a ``score`` function is given, each output is compared with its known output
at the contract's tolerance. A ``score`` function judges outputs itself
(invariants, statistical tests) from a :class:`Context`; an ``expect``
function builds known outputs other than the reference function's own (for
example the resampling probabilities of particle clusters).

Inputs are built deterministically (fixed seeds) and are cheap, so the
grader rebuilds them instead of storing them; the fixtures hold only
expected outputs.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labkit.checks._compare import Verdict

__all__ = ["CASES", "Call", "CaseImpl", "Context", "case", "load_all"]


@dataclass(frozen=True)
class Call:
    """One call of the graded function: positional and keyword arguments (plain data)."""

    args: tuple[Any, ...]
    kwargs: dict[str, Any] = field(default_factory=dict)

    def spec(self) -> dict[str, Any]:
        """The ``{"args", "kwargs"}`` value that :func:`labkit.checks.spec.encode` takes."""
        return {"args": list(self.args), "kwargs": dict(self.kwargs)}


@dataclass(frozen=True)
class Context:
    """What a ``score`` function sees.

    Parameters
    ----------
    outputs : list of ndarray
        The graded function's outputs, one per call (all calls succeeded).
    expected : list of ndarray
        Known outputs (empty unless the case stores them).
    calls : list of Call
        The inputs.
    tolerance : dict
        The check's tolerance from the contract (may be empty).
    """

    outputs: list[NDArray[Any]]
    expected: list[NDArray[Any]]
    calls: list[Call]
    tolerance: dict[str, Any]


Score = Callable[[Context], Verdict]


@dataclass(frozen=True)
class CaseImpl:
    """Implementation of one contract check."""

    function: str
    check_id: str
    build: Callable[[], list[Call]]
    store: bool
    score: Score | None
    expect_error: str | None
    expect: Callable[[list[Call]], list[NDArray[Any]]] | None = None

    @functools.cached_property
    def calls(self) -> list[Call]:
        """The calls (built once per process)."""
        return self.build()


CASES: dict[tuple[str, str], CaseImpl] = {}


def case(
    function: str,
    check_id: str,
    *,
    store: bool = True,
    score: Score | None = None,
    expect_error: str | None = None,
    expect: Callable[[list[Call]], list[NDArray[Any]]] | None = None,
) -> Callable[[Callable[[], list[Call]]], Callable[[], list[Call]]]:
    """Register the calls of check ``check_id`` of ``function``.

    Parameters
    ----------
    function, check_id : str
        As in the contract.
    store : bool
        Keep the reference outputs as known outputs (fixtures).
    score : callable, optional
        Judge the outputs from a :class:`Context` instead of comparing them
        with the known outputs.
    expect_error : str, optional
        The check passes when the call raises this exception class (or a
        subclass, by name in the exception's MRO), e.g. ``"ValueError"``.
    expect : callable, optional
        Builds the known outputs from the calls with labkit's reference
        modules (trusted code), when they are not simply the reference
        function's outputs; implies ``store``.
    """

    def register(build: Callable[[], list[Call]]) -> Callable[[], list[Call]]:
        key = (function, check_id)
        if key in CASES:
            msg = f"case {key} registered twice"
            raise ValueError(msg)
        CASES[key] = CaseImpl(
            function, check_id, build, store or expect is not None, score, expect_error, expect
        )
        return build

    return register


def load_all() -> dict[tuple[str, str], CaseImpl]:
    """Import every case module and return the registry."""
    from autograder.cases import beam, mapping, mcl, motion, resampling  # noqa: F401

    return CASES


def gen(seed: int) -> np.random.Generator:
    """Generator for building inputs (never passed to graded code)."""
    return np.random.default_rng(seed)
