"""Helpers for the score functions: plain SE(2) algebra and statistical bounds.

The SE(2) helpers are written here again in a few lines of numpy (no input
checks), so that judging a student's output never raises inside labkit and
does not depend on the code being graded.

Statistical bounds
------------------
Each statistical check spends a false-alarm budget of ``ALPHA = 1e-7``
(split over the tests it makes, union bound), so that a correct
implementation fails a given check with probability below 1e-7 and the whole
contract (fewer than ten statistical checks) below 1e-6. All bounds are
exact (chi-square of Gaussian sums of squares, binomial quantiles,
Hoeffding), none relies on a normal approximation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from labkit.checks._compare import Verdict

ALPHA = 1e-7

FloatArray = NDArray[np.float64]


def wrap(a: Any) -> FloatArray:
    """Angles wrapped to ``[-pi, pi)``."""
    return np.asarray(np.mod(np.asarray(a, dtype=float) + np.pi, 2 * np.pi) - np.pi)


def compose(a: Any, b: Any) -> FloatArray:
    """``a . b`` for poses ``(..., 3)``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    x, y, t = np.broadcast_arrays(x, y, wrap(a[..., 2] + b[..., 2]))
    return np.stack([x, y, t], axis=-1)


def inverse(a: Any) -> FloatArray:
    """Inverse poses ``(..., 3)``."""
    a = np.asarray(a, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack(
        [-(c * a[..., 0] + s * a[..., 1]), s * a[..., 0] - c * a[..., 1], wrap(-a[..., 2])], axis=-1
    )


def log(p: Any) -> FloatArray:
    """SE(2) logarithm of poses ``(..., 3)`` with ``|theta| < pi``."""
    p = np.asarray(p, float)
    w = p[..., 2]
    small = np.abs(w) < 1e-6
    ws = np.where(small, 1.0, w)
    a = np.where(small, 1.0 - w * w / 6.0, np.sin(ws) / ws)
    b = np.where(small, w / 2.0, (1.0 - np.cos(ws)) / ws)
    det = a * a + b * b
    x, y = p[..., 0], p[..., 1]
    return np.stack([(a * x + b * y) / det, (-b * x + a * y) / det, w], axis=-1)


def pose_error(got: Any, expected: Any) -> float:
    """Largest ``|difference|`` over positions and wrapped headings."""
    d = np.asarray(got, float) - np.asarray(expected, float)
    d[..., 2] = wrap(d[..., 2])
    return float(np.max(np.abs(d))) if d.size else 0.0


def chi2_interval(df: int, alpha: float) -> tuple[float, float]:
    """Two-sided interval holding a chi-square(df) variable with probability ``1 - alpha``."""
    from scipy import stats  # slow to import: only statistical checks need it

    return float(stats.chi2.ppf(alpha / 2, df)), float(stats.chi2.isf(alpha / 2, df))


def binom_interval(n: int, p: Any, alpha: float) -> tuple[FloatArray, FloatArray]:
    """Two-sided binomial(n, p) count interval, probability >= ``1 - alpha`` per entry."""
    from scipy import stats

    lo = stats.binom.ppf(alpha / 2, n, p)
    hi = stats.binom.isf(alpha / 2, n, p)
    return np.asarray(lo - 1, float), np.asarray(hi + 1, float)


def hoeffding(n: int, width: float, alpha: float) -> float:
    """Hoeffding: ``P(|mean - E mean| >= t) <= alpha`` for ``n`` values in a ``width`` interval."""
    return float(width * np.sqrt(np.log(2.0 / alpha) / (2.0 * n)))


def gaussian_noise_verdict(dv: FloatArray, cov: FloatArray, alpha: float) -> Verdict:
    """Test that rows of ``dv`` are i.i.d. ``N(0, cov)``.

    The rows are whitened (``y = L^-1 dv``, ``L L^T = cov``); then the mean
    (``n |ybar|^2 ~ chi2(3)``), the variance along the 3 axes and the 6
    diagonals ``(y_j +- y_k) / sqrt 2`` (each ``sum of squares ~ chi2(n)``)
    and the independence of consecutive rows (``(y_2i + y_2i+1) / sqrt 2``
    per axis, ``chi2(n / 2)``) are tested, ``alpha`` split evenly.
    """
    from scipy import stats

    n = dv.shape[0]
    y = np.linalg.solve(np.linalg.cholesky(cov), dv.T).T
    n_tests = 1 + 9 + 3
    a = alpha / n_tests
    mean_stat = n * float(np.sum(y.mean(axis=0) ** 2))
    if mean_stat > stats.chi2.isf(a, 3):
        m = dv.mean(axis=0)
        return Verdict(False, f"noise mean is not zero: mean of the twist noise {np.round(m, 4)}")
    dirs = [np.eye(3)[k] for k in range(3)]
    dirs += [(np.eye(3)[j] + sgn * np.eye(3)[k]) / np.sqrt(2) for j in range(3)
             for k in range(j + 1, 3) for sgn in (1.0, -1.0)]
    lo, hi = chi2_interval(n, a)
    for d in dirs:
        ss = float(np.sum((y @ d) ** 2))
        if not lo <= ss <= hi:
            ratio = ss / n
            return Verdict(
                False,
                f"noise covariance does not match cov: variance along a whitened direction is "
                f"{ratio:.3g} times what cov gives (allowed {lo / n:.3f}..{hi / n:.3f})",
            )
    half = n // 2
    lo2, hi2 = chi2_interval(half, a)
    pairs = (y[0 : 2 * half : 2] + y[1 : 2 * half : 2]) / np.sqrt(2)
    for k in range(3):
        ss = float(np.sum(pairs[:, k] ** 2))
        if not lo2 <= ss <= hi2:
            return Verdict(
                False,
                "the noise of consecutive particles is correlated (is one noise sample "
                f"shared by several particles?); pair statistic {ss / half:.3g} (expected ~1)",
            )
    return Verdict(True)
