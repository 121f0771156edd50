"""Comparing a function's output with an expected array (internal).

Shared by the visible checks (:func:`labkit.checks.check`) and the hidden
autograder, so a student sees the same verdict in both places. Each
comparison returns a :class:`Verdict` whose ``detail`` never prints the
expected values (:func:`describe_values` does, for the *public* cases only).

What a failed comparison says depends on whether its case is public:

* ``public=True`` (the visible checks, whose expected values are shown
  anyway): the size of the largest difference and its index, or the index
  of the first differing value;
* ``public=False`` (the default: the hidden checks): which property failed
  (shape, dtype kind, NaN or inf where a number was expected, how many
  values are off) and how badly, in orders of magnitude of the tolerance
  (:func:`tolerance_units`), never a difference and never an index: with
  the student's own value at a named index, a difference gives the hidden
  answer away one resubmission at a time.

Comparisons are strict: the shape must be the expected shape exactly (no
broadcasting, no ``(1,)`` for a scalar) and the dtype of the same kind
(floats for floats, integers, signed or not, for integers, booleans for
booleans); a NaN or an infinity passes only where the expected value holds
the same one. Every test is written so that NaN fails it (``not ok <=
tol``, never ``err > tol``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Verdict", "compare_close", "compare_equal", "describe_values", "finite_verdict",
           "tolerance_units"]


@dataclass(frozen=True)
class Verdict:
    """Outcome of one comparison: ``ok`` and a one-line ``detail`` (empty when ok)."""

    ok: bool
    detail: str = ""


_KINDS = {"f": "floats", "i": "integers", "u": "integers", "b": "booleans"}


def _shape_verdict(got: NDArray[Any], expected: NDArray[Any]) -> Verdict | None:
    if got.shape != expected.shape:
        return Verdict(False, f"returned shape {got.shape}, expected shape {expected.shape}")
    kind_g, kind_e = _KINDS.get(got.dtype.kind, str(got.dtype)), \
        _KINDS.get(expected.dtype.kind, str(expected.dtype))
    if kind_g != kind_e:
        return Verdict(False, f"returned {kind_g} (dtype {got.dtype}), expected {kind_e}")
    return None


def finite_verdict(got: NDArray[Any]) -> Verdict:
    """Every value of ``got`` is finite (outputs judged without known outputs must be)."""
    arr = np.asarray(got)
    if arr.dtype.kind not in "fc":
        return Verdict(True)
    bad = ~np.isfinite(arr)
    if not np.any(bad):
        return Verdict(True)
    n_nan = int(np.sum(np.isnan(arr)))
    what = "NaN" if n_nan == int(bad.sum()) else ("inf" if n_nan == 0 else "NaN or inf")
    return Verdict(False, f"{what} at {int(bad.sum())} of {arr.size} element(s) "
                          "(every value should be finite)")


def _where(index: tuple[int, ...]) -> str:
    return f" at index {list(index)}" if index else ""


def tolerance_units(ratio: float) -> str:
    """How far off, in orders of magnitude of the tolerance (``ratio`` = error / tolerance > 1).

    Examples
    --------
    >>> tolerance_units(3.0)
    'less than 10 times the tolerance'
    >>> tolerance_units(2.5e3)
    'about 10^3 times the tolerance'
    """
    if not ratio < 10.0:
        if not np.isfinite(ratio) or ratio >= 1e300:
            return "more than 10^300 times the tolerance"
        return f"about 10^{int(np.floor(np.log10(ratio)))} times the tolerance"
    return "less than 10 times the tolerance"


def compare_close(
    got: NDArray[Any],
    expected: NDArray[Any],
    *,
    atol: float,
    rtol: float,
    angles: tuple[int, ...] = (),
    whole_angles: bool = False,
    public: bool = False,
) -> Verdict:
    """Compare floats with ``|got - expected| <= atol + rtol |expected|``.

    Parameters
    ----------
    got, expected : ndarray
        Same shape, both floats.
    atol, rtol : float
        Absolute and relative tolerance.
    angles : tuple of int
        Indices along the last axis holding angles [rad]; their difference is
        wrapped to ``[-pi, pi)`` before it is compared.
    whole_angles : bool
        Every element is an angle.
    public : bool
        The case is public: name the largest difference and its index.
        Otherwise (hidden cases) only how many values are off and the worst
        in orders of magnitude of the tolerance.

    Returns
    -------
    Verdict
        NaN must appear exactly where ``expected`` has NaN; infinities must
        match in sign.

    Examples
    --------
    >>> compare_close(np.array([0.0, np.pi]), np.array([0.0, -np.pi]), atol=1e-9, rtol=0,
    ...               whole_angles=True).ok
    True
    """
    bad = _shape_verdict(got, expected)
    if bad is not None:
        return bad
    g = np.asarray(got, dtype=np.float64)
    e = np.asarray(expected, dtype=np.float64)
    nan_g, nan_e = np.isnan(g), np.isnan(e)
    if np.any(nan_g & ~nan_e):
        n = int(np.sum(nan_g & ~nan_e))
        return Verdict(False, f"NaN where a number was expected at {n} element(s)")
    if np.any(nan_e & ~nan_g):
        n = int(np.sum(nan_e & ~nan_g))
        return Verdict(False, f"a number where NaN was expected at {n} element(s)")
    inf_e = np.isinf(e)
    if np.any(inf_e != np.isinf(g)) or np.any(g[inf_e] != e[inf_e]):
        n = int(np.sum((inf_e != np.isinf(g)) | (inf_e & (g != e))))
        return Verdict(False, f"infinite values differ from the expected ones at {n} element(s)")
    finite = ~(nan_e | inf_e)
    with np.errstate(invalid="ignore", over="ignore"):
        diff = np.where(finite, g - e, 0.0)
        if whole_angles:
            diff = np.mod(diff + np.pi, 2 * np.pi) - np.pi
        elif angles and diff.ndim >= 1:
            for k in angles:
                diff[..., k] = np.mod(diff[..., k] + np.pi, 2 * np.pi) - np.pi
        excess = np.abs(diff) - (atol + rtol * np.abs(np.where(finite, e, 0.0)))
    if np.all(excess <= 0):
        return Verdict(True)
    n_bad = int(np.sum(excess > 0))
    tolerance = f"(tolerance {atol:.0e} + {rtol:.0e}*|expected|)"
    if not public:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ratio = np.abs(diff) / (atol + rtol * np.abs(np.where(finite, e, 0.0)))
        worst_ratio = float(np.max(np.where(excess > 0, ratio, 0.0)))
        return Verdict(False, f"{n_bad} of {diff.size} value(s) off; largest difference "
                              f"{tolerance_units(worst_ratio)} {tolerance}")
    worst = tuple(int(i) for i in np.unravel_index(int(np.argmax(excess)), diff.shape))
    size = float(np.abs(diff[worst]))
    return Verdict(
        False,
        f"{n_bad} of {diff.size} value(s) off; largest difference {size:.3g}{_where(worst)} "
        f"{tolerance}",
    )


def compare_equal(got: NDArray[Any], expected: NDArray[Any], *, integer: bool = True,
                  public: bool = False) -> Verdict:
    """Compare exactly, e.g. cell indices or particle indices.

    Parameters
    ----------
    got, expected : ndarray
        Same shape and dtype kind.
    integer : bool
        Also require an integer (or boolean) dtype in ``got``.
    public : bool
        The case is public: name the first differing index (hidden cases:
        only how many values differ).

    Returns
    -------
    Verdict
    """
    bad = _shape_verdict(got, expected)
    if bad is not None:
        return bad
    if integer and got.dtype.kind not in "biu":
        return Verdict(False, f"returned dtype {got.dtype}, expected integers")
    wrong = got != expected
    if not np.any(wrong):
        return Verdict(True)
    if not public:
        return Verdict(False, f"{int(np.sum(wrong))} of {wrong.size} value(s) differ")
    first = tuple(int(i) for i in np.argwhere(wrong)[0]) if wrong.ndim else ()
    return Verdict(
        False, f"{int(np.sum(wrong))} of {wrong.size} value(s) differ, first{_where(first)}"
    )


def describe_values(a: NDArray[Any], limit: int = 6) -> str:
    """Short text of an array's values, for the public checks (never for hidden ones)."""
    flat = np.asarray(a).ravel()
    with np.printoptions(precision=6, suppress=True, threshold=limit, edgeitems=limit // 2):
        body = np.array2string(flat[: 4 * limit] if flat.size > 4 * limit else flat, separator=", ")
    return f"{body} (shape {np.asarray(a).shape})"
