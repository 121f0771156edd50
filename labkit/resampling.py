r"""Importance weights and resampling for particle filters.

Weights and log-weights
-----------------------
Particle filters multiply many likelihoods, so weights are kept as
log-weights ``log_w`` (N,). :func:`normalize_log_weights` turns them into
weights summing to one with equation 7 of the lab,

.. math::
    w_i = \exp\bigl(l_i - l_{\max} - \operatorname{LSE}(l - l_{\max})\bigr),
    \qquad \operatorname{LSE}(l) = \log \sum_j e^{l_j},

which never underflows to all zeros (the largest term is ``exp(0) = 1``)
even when every log-weight is around ``-1e4``.

Resamplers
----------
Every resampler maps weights and *given* uniforms to indices, so it is
deterministic and testable; :func:`resample` draws the uniforms from an
``rng``. Each draws index ``i`` for a point ``U`` with ``C_{i-1} <= U < C_i``
on the cumulative sum ``C`` of the weights (``C_{-1} = 0``, and ``C`` is
forced to end exactly at 1 from the last non-zero weight on, so rounding
never yields an index past the end and a zero-weight particle is never
drawn). They differ in where the points ``U`` lie:

=============  =================================================  ===============
method         points                                             count variance
=============  =================================================  ===============
multinomial    ``M`` independent uniforms ``u``                   ``N w (1 - w)``
stratified     ``(k + u_k) / N``, one uniform per stratum         lower
systematic     ``(k + u0) / N``, one uniform shared (Table 4.4)   lowest, ``<= 1/4``
residual       ``floor(N w)`` copies, then multinomial on the     lower
               residual weights
=============  =================================================  ===============

All four are unbiased: the expected number of copies of particle ``i`` is
``N w_i``.

References
----------
S. Thrun, W. Burgard, D. Fox, *Probabilistic Robotics*, MIT Press 2005,
Table 4.4 (low variance sampler) and section 4.3.4; R. Douc, O. Cappe,
E. Moulines, "Comparison of resampling schemes for particle filtering",
ISPA 2005.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numba import njit

from labkit._checks import FloatArray, IntArray, as_float_array
from labkit.errors import InputError

__all__ = [
    "RESAMPLING_METHODS",
    "effective_sample_size",
    "log_sum_exp",
    "low_variance_sampler",
    "multinomial_resample",
    "normalize_log_weights",
    "resample",
    "residual_resample",
    "stratified_resample",
    "systematic_resample",
]

Method = Literal["systematic", "multinomial", "stratified", "residual"]
RESAMPLING_METHODS: tuple[str, ...] = ("systematic", "multinomial", "stratified", "residual")

#: tolerance on ``|sum(w) - 1|`` accepted as normalised weights
_SUM_TOL = 1e-8


# --------------------------------------------------------------------------- checks


def _log_weights(log_w: Any) -> FloatArray:
    lw = as_float_array(log_w, "log_w", finite=False)
    if lw.ndim != 1 or lw.shape[0] == 0:
        msg = f"log_w must have shape (N,) with N >= 1, got {lw.shape}"
        raise InputError(msg)
    if np.any(np.isnan(lw)) or np.any(lw == np.inf):
        msg = "log_w must not contain NaN or +inf (-inf, weight zero, is allowed)"
        raise InputError(msg)
    return lw


def _weights(w: Any, name: str = "w") -> FloatArray:
    arr = as_float_array(w, name)
    if arr.ndim != 1 or arr.shape[0] == 0:
        msg = f"{name} must have shape (N,) with N >= 1, got {arr.shape}"
        raise InputError(msg)
    if np.any(arr < 0):
        msg = f"{name} must be non-negative, got min {float(arr.min())!r}"
        raise InputError(msg)
    total = float(np.sum(arr))
    if abs(total - 1.0) > _SUM_TOL:
        msg = f"{name} must sum to 1 (normalise first), got sum {total!r}"
        raise InputError(msg)
    return arr


def _uniforms(u: Any, name: str, size: int | None = None) -> FloatArray:
    arr = as_float_array(u, name)
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        want = "(M,)" if size is None else f"({size},)"
        msg = f"{name} must have shape {want}, got {arr.shape}"
        raise InputError(msg)
    if np.any((arr < 0) | (arr >= 1)):
        msg = f"{name} must lie in [0, 1), got range [{arr.min()!r}, {arr.max()!r}]"
        raise InputError(msg)
    return arr


@njit(cache=True)
def _cumulative_kernel(w: FloatArray) -> tuple[FloatArray, int]:  # pragma: no cover - numba
    n = w.shape[0]
    c = np.empty(n)
    total, last = 0.0, -1
    for i in range(n):  # c = np.cumsum(w), last = index of the last w > 0
        total += w[i]
        c[i] = total
        if w[i] > 0.0:
            last = i
    top = c[last]
    for i in range(last):  # monotone, so c[:last] stays <= 1
        c[i] /= top
    for i in range(last, n):
        c[i] = 1.0
    return c, last


def _cumulative(w: FloatArray) -> tuple[FloatArray, int]:
    """Cumulative sum of ``w`` ending at exactly 1 from the last non-zero weight on.

    Returns the cumulative sum ``c`` (N,) and the index ``last`` of the last
    non-zero weight (``w`` is checked, so there is one).
    """
    c, last = _cumulative_kernel(np.ascontiguousarray(w))
    return np.asarray(c, dtype=np.float64), int(last)


@njit(cache=True)
def _merge_kernel(c: FloatArray, last: int, points: FloatArray) -> IntArray:  # pragma: no cover
    out = np.empty(points.shape[0], dtype=np.intp)
    i = 0
    for k in range(points.shape[0]):  # points non-decreasing: one pass, O(N + M)
        u = points[k]
        while i < last and u >= c[i]:
            i += 1
        out[k] = i
    return out


@njit(cache=True)
def _systematic_kernel(c: FloatArray, last: int, r: float) -> IntArray:  # pragma: no cover
    n = c.shape[0]
    out = np.empty(n, dtype=np.intp)
    i = 0
    for k in range(n):  # _merge_kernel on the points r + k / n, without building them
        u = r + k / n
        while i < last and u >= c[i]:
            i += 1
        out[k] = i
    return out


@njit(cache=True)
def _bisect_kernel(c: FloatArray, last: int, points: FloatArray) -> IntArray:  # pragma: no cover
    out = np.empty(points.shape[0], dtype=np.intp)
    for k in range(points.shape[0]):  # first i in [0, last] with c[i] > u (c[last] = 1 > u)
        u = points[k]
        lo, hi = 0, last
        while lo < hi:
            mid = (lo + hi) // 2
            if c[mid] > u:
                hi = mid
            else:
                lo = mid + 1
        out[k] = lo
    return out


def _search(c: FloatArray, last: int, points: FloatArray, *, is_sorted: bool) -> IntArray:
    """Return the indices ``i`` with ``c[i-1] <= U < c[i]`` for every point ``U``.

    Ties go right, so a zero-weight particle is never drawn; a point that
    rounded up to 1.0 goes to the last non-zero weight. Loop form (sorted
    points; unsorted points are bisected one by one instead)::

        i = 0
        for k, U in enumerate(points):
            while U >= c[i] and i < last:
                i += 1
            idx[k] = i

    which is ``np.minimum(np.searchsorted(c, points, side="right"), last)``.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    kernel = _merge_kernel if is_sorted else _bisect_kernel
    return np.asarray(kernel(c, last, pts), dtype=np.intp)


# the resamplers on checked weights (N,) and uniforms (public functions check, then call these)


def _multinomial(w: FloatArray, u: FloatArray) -> IntArray:
    c, last = _cumulative(w)
    return _search(c, last, u, is_sorted=False)


def _systematic(w: FloatArray, u0: float) -> IntArray:
    n = w.shape[0]
    c, last = _cumulative(w)
    # = _search(c, last, u0 / n + np.arange(n) / n, is_sorted=True), without the points array
    return np.asarray(_systematic_kernel(c, last, u0 / n), dtype=np.intp)


def _stratified(w: FloatArray, u: FloatArray) -> IntArray:
    n = w.shape[0]
    c, last = _cumulative(w)
    return _search(c, last, (np.arange(n) + u) / n, is_sorted=True)


def _residual(w: FloatArray, u: FloatArray) -> IntArray:
    n = w.shape[0]
    scaled = n * w
    copies = np.floor(scaled).astype(np.intp)
    rest = n - int(copies.sum())
    det = np.repeat(np.arange(n, dtype=np.intp), copies)
    if rest == 0:
        return det
    resid = scaled - copies
    c, last = _cumulative(resid / resid.sum())
    return np.concatenate([det, _search(c, last, u[:rest], is_sorted=False)])


# --------------------------------------------------------------------------- weights


def log_sum_exp(log_w: Any) -> float:
    """Stable ``log(sum(exp(log_w)))``.

    Parameters
    ----------
    log_w : (N,) array_like
        Log-weights; ``-inf`` entries (zero weight) are allowed, NaN and
        ``+inf`` are not.

    Returns
    -------
    float
        ``l_max + log(sum(exp(log_w - l_max)))``; ``-inf`` when every entry
        is ``-inf``.

    Raises
    ------
    InputError
        If ``log_w`` is not a non-empty 1-D array or holds NaN or ``+inf``.

    Examples
    --------
    >>> round(log_sum_exp([-1e4, -1e4]), 9)
    -9999.306852819
    >>> log_sum_exp([-np.inf, -np.inf])
    -inf
    """
    lw = _log_weights(log_w)
    top = float(np.max(lw))
    if top == -np.inf:
        return -np.inf
    return top + float(np.log(np.sum(np.exp(lw - top))))


def normalize_log_weights(log_w: Any) -> FloatArray:
    """Weights summing to one from log-weights, ``exp(l - l_max - LSE(l - l_max))`` (eq. 7).

    Parameters
    ----------
    log_w : (N,) array_like
        Unnormalised log-weights, any offset; ``-inf`` means weight zero.

    Returns
    -------
    (N,) ndarray
        Non-negative weights with ``sum == 1`` (to rounding).

    Raises
    ------
    InputError
        If ``log_w`` is empty, not 1-D, holds NaN or ``+inf``, or is all
        ``-inf`` (no particle has any weight).

    References
    ----------
    Probabilistic Robotics, Table 4.3 line 9 (the normaliser eta), computed
    in log space.

    Examples
    --------
    >>> normalize_log_weights([-1e4, -1e4 + np.log(3.0)]).round(12).tolist()
    [0.25, 0.75]
    """
    lw = _log_weights(log_w)
    top = float(np.max(lw))
    if top == -np.inf:
        msg = f"log_w is -inf everywhere ({lw.shape[0]} particles): no particle has weight"
        raise InputError(msg)
    shifted = lw - top
    return np.exp(shifted - log_sum_exp(shifted))


def effective_sample_size(w: Any) -> float:
    """Effective sample size ``1 / sum(w^2)`` of normalised weights.

    Parameters
    ----------
    w : (N,) array_like
        Non-negative weights summing to one.

    Returns
    -------
    float
        Between 1 (one particle has all the weight) and ``N`` (uniform).

    Raises
    ------
    InputError
        If ``w`` is not 1-D, is negative somewhere or does not sum to one.

    References
    ----------
    Probabilistic Robotics, section 4.3.4 (resampling frequency); Kong, Liu
    and Wong 1994.

    Examples
    --------
    >>> effective_sample_size([0.25, 0.25, 0.25, 0.25])
    4.0
    """
    arr = _weights(w)
    return 1.0 / float(np.sum(arr * arr))


# --------------------------------------------------------------------------- resamplers


def multinomial_resample(w: Any, u: Any) -> IntArray:
    """Multinomial resampling: one independent draw per uniform.

    Parameters
    ----------
    w : (N,) array_like
        Normalised weights.
    u : (M,) array_like
        Uniforms in ``[0, 1)``, sorted or not.

    Returns
    -------
    (M,) ndarray of intp
        ``idx[k] = i`` with ``C_{i-1} <= u_k < C_i`` (inverse CDF).

    Raises
    ------
    InputError
        On bad weights or uniforms outside ``[0, 1)``.

    References
    ----------
    Probabilistic Robotics, Table 4.3 line 9 ("draw i with probability
    proportional to w").

    Examples
    --------
    >>> multinomial_resample([0.5, 0.0, 0.5], [0.1, 0.5, 0.99]).tolist()
    [0, 2, 2]
    """
    return _multinomial(_weights(w), _uniforms(u, "u"))


def systematic_resample(w: Any, u0: float) -> IntArray:
    """Systematic (low-variance) resampling, PR Table 4.4.

    Parameters
    ----------
    w : (N,) array_like
        Normalised weights.
    u0 : float
        One uniform in ``[0, 1)``, scaled to the book's ``r = u0 / N`` in
        ``[0, 1/N)``; the points are ``U_k = r + k / N``.

    Returns
    -------
    (N,) ndarray of intp
        Sorted indices; particle ``i`` is copied ``floor(N w_i)`` or
        ``ceil(N w_i)`` times.

    Raises
    ------
    InputError
        On bad weights or ``u0`` outside ``[0, 1)``.

    Notes
    -----
    Table 4.4 advances with ``while U > c``; here a point on a boundary goes
    to the right (``U >= c``), so that a first particle of weight zero is
    not drawn when ``r = 0``. Elsewhere the two agree.

    References
    ----------
    Probabilistic Robotics, Table 4.4 (``low_variance_sampler``).

    Examples
    --------
    >>> systematic_resample([0.1, 0.4, 0.5], 0.45).tolist()
    [1, 1, 2]
    """
    return _systematic(_weights(w), float(_uniforms([u0], "u0")[0]))


low_variance_sampler = systematic_resample


def stratified_resample(w: Any, u: Any) -> IntArray:
    """Stratified resampling: one uniform point in each stratum ``[k/N, (k+1)/N)``.

    Parameters
    ----------
    w : (N,) array_like
        Normalised weights.
    u : (N,) array_like
        Uniforms in ``[0, 1)``, one per stratum; ``U_k = (k + u_k) / N``.

    Returns
    -------
    (N,) ndarray of intp
        Sorted indices.

    Raises
    ------
    InputError
        On bad weights, or ``u`` not ``(N,)`` in ``[0, 1)``.

    References
    ----------
    Douc, Cappe, Moulines 2005, section 3; Probabilistic Robotics
    section 4.3.4 (stratified sampling).
    """
    arr = _weights(w)
    return _stratified(arr, _uniforms(u, "u", arr.shape[0]))


def residual_resample(w: Any, u: Any) -> IntArray:
    """Residual resampling: ``floor(N w_i)`` copies, then multinomial on the rest.

    Parameters
    ----------
    w : (N,) array_like
        Normalised weights.
    u : (N,) array_like
        Uniforms in ``[0, 1)``; the first ``R = N - sum(floor(N w))`` are used
        for the multinomial draws on the residual weights
        ``(N w - floor(N w)) / R``.

    Returns
    -------
    (N,) ndarray of intp
        The deterministic copies in index order, followed by the ``R``
        multinomial draws.

    Raises
    ------
    InputError
        On bad weights, or ``u`` not ``(N,)`` in ``[0, 1)``.

    References
    ----------
    Liu and Chen 1998; Douc, Cappe, Moulines 2005, section 2.
    """
    arr = _weights(w)
    return _residual(arr, _uniforms(u, "u", arr.shape[0]))


def resample(w: Any, rng: np.random.Generator, method: Method = "systematic") -> IntArray:
    """Resample ``N`` indices with uniforms drawn from ``rng``.

    Parameters
    ----------
    w : (N,) array_like
        Normalised weights.
    rng : numpy.random.Generator
    method : {"systematic", "multinomial", "stratified", "residual"}
        Systematic draws one uniform, the others ``N``.

    Returns
    -------
    (N,) ndarray of intp
        Indices of the particles to keep.

    Raises
    ------
    InputError
        On bad weights, an unknown ``method`` or an ``rng`` that is not a
        Generator.

    References
    ----------
    Probabilistic Robotics, Tables 4.3 and 4.4.

    Examples
    --------
    >>> resample([0.0, 1.0, 0.0], np.random.default_rng(0)).tolist()
    [1, 1, 1]
    """
    arr = _weights(w)
    if not isinstance(rng, np.random.Generator):
        msg = f"rng must be a numpy.random.Generator, got {type(rng).__name__}"
        raise InputError(msg)
    n = arr.shape[0]
    if method == "systematic":
        return _systematic(arr, float(rng.random()))
    if method == "multinomial":
        return _multinomial(arr, rng.random((n,)))
    if method == "stratified":
        return _stratified(arr, rng.random((n,)))
    if method == "residual":
        return _residual(arr, rng.random((n,)))
    msg = f"method must be one of {RESAMPLING_METHODS}, got {method!r}"
    raise InputError(msg)
