"""Tests of labkit.resampling.

Oracles: scipy.special.logsumexp, slow Python loops written from the
textbook descriptions (Probabilistic Robotics Table 4.4 and its multinomial,
stratified and residual relatives), exact binomial tail bounds, and the
known count variances of the resamplers.
"""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.special import logsumexp
from scipy.stats import binom

import labkit.resampling as rs
from labkit.errors import InputError

METHODS = ("systematic", "multinomial", "stratified", "residual")

# --------------------------------------------------------------------------- slow oracles


def _walk(w: np.ndarray, points: list[float]) -> list[int]:
    """For each point U (in the given order) the index i with C_{i-1} <= U < C_i, by a loop."""
    out = []
    for u in points:
        i, c = 0, w[0]
        while u >= c and i < len(w) - 1:
            i += 1
            c += w[i]
        out.append(i)
    return out


def naive_multinomial(w: np.ndarray, u: np.ndarray) -> list[int]:
    return _walk(w, list(u))


def naive_systematic(w: np.ndarray, u0: float) -> list[int]:
    """Table 4.4 as a loop: r = u0 / M, U = r + m / M, advance while U >= c."""
    m = len(w)
    r = u0 / m
    out, i, c = [], 0, w[0]
    for k in range(m):
        big_u = r + k / m
        while big_u >= c and i < m - 1:
            i += 1
            c += w[i]
        out.append(i)
    return out


def naive_stratified(w: np.ndarray, u: np.ndarray) -> list[int]:
    m = len(w)
    return _walk(w, [(k + u[k]) / m for k in range(m)])


def naive_residual(w: np.ndarray, u: np.ndarray) -> list[int]:
    m = len(w)
    out: list[int] = []
    resid = []
    for i in range(m):
        copies = math.floor(m * w[i])
        out.extend([i] * copies)
        resid.append(m * w[i] - copies)
    rest = m - len(out)
    if rest:
        total = sum(resid)
        out.extend(_walk(np.array(resid) / total, list(u[:rest])))
    return out


def _random_weights(rng: np.random.Generator, n: int, zeros: bool = True) -> np.ndarray:
    w = rng.gamma(0.5, size=n)
    if zeros and n > 2:
        w[rng.random(n) < 0.2] = 0.0
        w[0] = 0.0
        w[-1] = 0.0
        w[n // 2] += 0.1
    return w / w.sum()


# --------------------------------------------------------------------------- log-sum-exp


def test_log_sum_exp_matches_scipy(rng: np.random.Generator) -> None:
    """Does log_sum_exp agree with scipy.special.logsumexp on random log-weights?"""
    for n in (1, 2, 10, 1000):
        lw = rng.normal(scale=30.0, size=n)
        assert_allclose(rs.log_sum_exp(lw), logsumexp(lw), rtol=1e-14, atol=1e-12)


def test_log_sum_exp_stable_at_large_magnitudes(rng: np.random.Generator) -> None:
    """Is log_sum_exp finite and exact around -1e4 and +1e4, where exp under/overflows?"""
    small = rng.normal(size=50)
    for offset in (-1e4, 1e4, -1e300):
        got = rs.log_sum_exp(offset + small)
        assert np.isfinite(got)
        want = np.log(np.sum(np.exp(small)))
        assert_allclose(got - offset, want, atol=1e-9 + abs(offset) * 1e-15)
    assert rs.log_sum_exp([1e308, 1e308]) == pytest.approx(1e308)


def test_log_sum_exp_infinities() -> None:
    """Is LSE(all -inf) = -inf, and are -inf entries ignored otherwise?"""
    assert rs.log_sum_exp([-np.inf, -np.inf]) == -np.inf
    assert rs.log_sum_exp([-np.inf, 0.0, -np.inf]) == 0.0
    assert_allclose(rs.log_sum_exp([-np.inf, 0.0, 0.0]), np.log(2.0), rtol=1e-15)
    assert isinstance(rs.log_sum_exp([0.0]), float)


@pytest.mark.parametrize(
    "bad", [[np.nan, 0.0], [np.inf, 0.0], [], np.zeros((2, 2)), 0.0, "x"]
)
def test_log_sum_exp_bad_input(bad: object) -> None:
    """Is an InputError raised for NaN, +inf, empty, 2-D, scalar or non-numeric input?"""
    with pytest.raises(InputError):
        rs.log_sum_exp(bad)


# --------------------------------------------------------------------------- normalisation


def test_normalize_matches_softmax(rng: np.random.Generator) -> None:
    """Is the result exp(l) / sum(exp(l)) where that is computable, summing to 1?"""
    lw = rng.normal(scale=3.0, size=200)
    w = rs.normalize_log_weights(lw)
    assert_allclose(w, np.exp(lw) / np.sum(np.exp(lw)), rtol=1e-13)
    assert_allclose(w.sum(), 1.0, atol=1e-14)
    assert w.dtype == np.float64


def test_normalize_around_minus_1e4_does_not_underflow(rng: np.random.Generator) -> None:
    """Do log-weights around -1e4 (exp underflows to 0) normalise to the right weights?"""
    small = rng.normal(size=100)
    lw = -1e4 + small
    assert np.all(np.exp(lw) == 0.0)  # the naive way gives 0 / 0
    w = rs.normalize_log_weights(lw)
    assert_allclose(w, np.exp(small) / np.exp(small).sum(), rtol=1e-10)
    assert_allclose(w.sum(), 1.0, atol=1e-14)


def test_normalize_is_shift_invariant(rng: np.random.Generator) -> None:
    """Is normalize(l + c) = normalize(l) for large positive and negative c?"""
    lw = rng.normal(size=30)
    for c in (-1e4, 1e4, 123.0):
        assert_allclose(rs.normalize_log_weights(lw + c), rs.normalize_log_weights(lw), rtol=1e-9)


def test_normalize_all_but_one_minus_inf() -> None:
    """When all log-weights but one are -inf, is the result exactly one-hot?"""
    lw = np.full(7, -np.inf)
    lw[4] = -1e4
    assert_array_equal(rs.normalize_log_weights(lw), np.eye(7)[4])
    w = rs.normalize_log_weights([-np.inf, 0.0, -np.inf, 0.0])
    assert_array_equal(w, [0.0, 0.5, 0.0, 0.5])


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.full(5, -np.inf), "-inf everywhere"),
        ([0.0, np.nan], "NaN"),
        ([0.0, np.inf], r"\+inf"),
        ([], r"N >= 1"),
        (np.zeros((3, 1)), r"\(N,\)"),
    ],
)
def test_normalize_bad_input(bad: object, match: str) -> None:
    """Is an InputError raised for all -inf, NaN, +inf, empty or 2-D log-weights?"""
    with pytest.raises(InputError, match=match):
        rs.normalize_log_weights(bad)


# --------------------------------------------------------------------------- ESS


def test_effective_sample_size_extremes_and_formula(rng: np.random.Generator) -> None:
    """Is ESS N for uniform weights, 1 for one-hot, and 1 / sum w^2 otherwise?"""
    assert rs.effective_sample_size(np.full(8, 0.125)) == pytest.approx(8.0, rel=1e-14)
    assert rs.effective_sample_size(np.eye(5)[2]) == 1.0
    w = _random_weights(rng, 100)
    assert_allclose(rs.effective_sample_size(w), 1.0 / sum(x * x for x in w), rtol=1e-12)
    assert isinstance(rs.effective_sample_size(w), float)


# --------------------------------------------------------------------------- oracles agree


@pytest.mark.parametrize("n", [1, 2, 3, 10, 257])
def test_resamplers_equal_slow_loops(n: int, rng: np.random.Generator) -> None:
    """Does each resampler give the same indices as its slow loop, for the same uniforms?"""
    for _ in range(20 if n <= 10 else 3):
        w = _random_weights(rng, n)
        u = rng.random(n)
        u_multi = rng.random(n + 3)
        assert rs.multinomial_resample(w, u_multi).tolist() == naive_multinomial(w, u_multi)
        assert rs.systematic_resample(w, u[0]).tolist() == naive_systematic(w, u[0])
        assert rs.stratified_resample(w, u).tolist() == naive_stratified(w, u)
        assert rs.residual_resample(w, u).tolist() == naive_residual(w, u)


def test_systematic_is_the_low_variance_sampler() -> None:
    """Is low_variance_sampler the book's name for systematic_resample?"""
    assert rs.low_variance_sampler is rs.systematic_resample


def test_resamplers_return_intp_of_fixed_shape(rng: np.random.Generator) -> None:
    """Do the resamplers return intp arrays of shape (N,) (multinomial: (M,))?"""
    w = _random_weights(rng, 12)
    outs = [
        rs.systematic_resample(w, 0.3),
        rs.stratified_resample(w, rng.random(12)),
        rs.residual_resample(w, rng.random(12)),
        rs.resample(w, rng),
    ]
    for out in outs:
        assert out.shape == (12,)
        assert out.dtype == np.intp
    assert rs.multinomial_resample(w, rng.random(5)).shape == (5,)
    assert rs.multinomial_resample(w, np.zeros(0)).shape == (0,)


# --------------------------------------------------------------------------- unbiased, variance


def _counts(method: str, w: np.ndarray, repeats: int, rng: np.random.Generator) -> np.ndarray:
    n = w.shape[0]
    return np.array([np.bincount(rs.resample(w, rng, method), minlength=n) for _ in range(repeats)])


W_TEST = np.array([0.0, 0.013, 0.25, 0.037, 0.0, 0.4, 0.1, 0.05, 0.15, 0.0])


@pytest.mark.parametrize("method", METHODS)
def test_resamplers_are_unbiased(method: str, rng: np.random.Generator) -> None:
    """Over many repeats, is the total count of each index within binomial bounds of R N w?"""
    repeats, n = 3000, W_TEST.shape[0]
    total = _counts(method, W_TEST, repeats, rng).sum(axis=0)
    # the count of index i over R repeats has at most the variance of Binomial(R N, w_i)
    # (multinomial: exactly that law); 2-sided bound, failure < 1e-6 over all 40 checks
    lo, hi = binom.interval(1 - 2.5e-8, repeats * n, W_TEST)
    assert np.all((total >= lo) & (total <= hi)), (total, repeats * n * W_TEST)
    assert np.all(total[W_TEST == 0] == 0)


def test_systematic_and_stratified_have_lower_variance(rng: np.random.Generator) -> None:
    """Is the count variance of systematic / stratified / residual below multinomial's?"""
    repeats, n = 1500, W_TEST.shape[0]
    var = {m: _counts(m, W_TEST, repeats, rng).var(axis=0, ddof=1).sum() for m in METHODS}
    # multinomial: sum_i N w_i (1 - w_i); check it first so the comparison means something
    want = float(np.sum(n * W_TEST * (1 - W_TEST)))
    assert_allclose(var["multinomial"], want, rtol=6 * np.sqrt(2 / repeats))
    for m in ("systematic", "stratified", "residual"):
        assert var[m] < 0.6 * var["multinomial"], (m, var)


def test_systematic_counts_are_floor_or_ceil(rng: np.random.Generator) -> None:
    """Does systematic resampling copy particle i floor(N w_i) or ceil(N w_i) times?"""
    for _ in range(200):
        w = _random_weights(rng, 37)
        c = np.bincount(rs.systematic_resample(w, rng.random()), minlength=37)
        assert np.all(c >= np.floor(37 * w - 1e-9))
        assert np.all(c <= np.ceil(37 * w + 1e-9))


def test_residual_keeps_the_deterministic_copies(rng: np.random.Generator) -> None:
    """Does residual resampling keep at least floor(N w_i) copies of every particle?"""
    for _ in range(100):
        w = _random_weights(rng, 23)
        c = np.bincount(rs.residual_resample(w, rng.random(23)), minlength=23)
        assert np.all(c >= np.floor(23 * w))


# --------------------------------------------------------------------------- edge cases


@pytest.mark.parametrize("method", METHODS)
def test_one_nonzero_weight(method: str, rng: np.random.Generator) -> None:
    """With one non-zero weight, is every index that particle, whatever the uniforms?"""
    w = np.zeros(9)
    w[6] = 1.0
    assert_array_equal(rs.resample(w, rng, method), np.full(9, 6))
    extremes = np.array([0.0, np.nextafter(1.0, 0.0)] * 4 + [0.5])
    assert_array_equal(rs.multinomial_resample(w, extremes), np.full(9, 6))
    assert_array_equal(rs.stratified_resample(w, extremes), np.full(9, 6))
    assert_array_equal(rs.systematic_resample(w, np.nextafter(1.0, 0.0)), np.full(9, 6))


def test_n_equals_one(rng: np.random.Generator) -> None:
    """Does a single particle resample to itself with every method?"""
    for m in METHODS:
        assert rs.resample([1.0], rng, m).tolist() == [0]
    assert rs.systematic_resample([1.0], 0.0).tolist() == [0]


def test_zero_weight_never_drawn_at_boundaries() -> None:
    """Is a zero-weight particle skipped when a point falls exactly on its boundary (u0 = 0)?"""
    w = np.array([0.0, 0.5, 0.0, 0.5, 0.0])
    assert rs.systematic_resample(w, 0.0).tolist() == [1, 1, 1, 3, 3]
    assert rs.multinomial_resample(w, [0.0, 0.5, np.nextafter(1.0, 0.0)]).tolist() == [1, 3, 3]


def test_rounding_never_gives_index_n() -> None:
    """With weights whose cumulative sum falls short of 1, is the index always < N?"""
    w = np.full(10, 0.1)  # cumsum ends at 0.9999999999999999
    assert np.cumsum(w)[-1] < 1.0
    u = np.array([np.nextafter(1.0, 0.0), 0.9999999999999998])
    assert rs.multinomial_resample(w, u).tolist() == [9, 9]
    assert rs.systematic_resample(w, np.nextafter(1.0, 0.0))[-1] == 9
    assert rs.stratified_resample(w, np.full(10, np.nextafter(1.0, 0.0)))[-1] == 9


def test_resample_from_minus_1e4_log_weights(rng: np.random.Generator) -> None:
    """Can log-weights around -1e4 be normalised and resampled to the heavy particle?"""
    lw = np.full(50, -1e4 - 60.0)
    lw[17] = -1e4
    idx = rs.resample(rs.normalize_log_weights(lw), rng)
    assert np.all(idx == 17)


def test_resample_is_deterministic_for_a_seed() -> None:
    """Do equal seeds give equal indices for every method?"""
    w = _random_weights(np.random.default_rng(5), 40)
    for m in METHODS:
        a = rs.resample(w, np.random.default_rng(9), m)
        b = rs.resample(w, np.random.default_rng(9), m)
        assert_array_equal(a, b)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("w", "match"),
    [
        ([0.5, 0.6], "sum to 1"),
        ([0.2, 0.2], "sum to 1"),
        ([1.5, -0.5], "non-negative"),
        ([np.nan, 1.0], "finite"),
        (np.full((2, 2), 0.25), r"\(N,\)"),
        ([], r"N >= 1"),
    ],
)
def test_bad_weights_raise(w: object, match: str, rng: np.random.Generator) -> None:
    """Is an InputError raised by every consumer of weights that are not normalised?"""
    calls = [
        lambda: rs.effective_sample_size(w),
        lambda: rs.multinomial_resample(w, [0.5]),
        lambda: rs.systematic_resample(w, 0.5),
        lambda: rs.stratified_resample(w, [0.5, 0.5]),
        lambda: rs.residual_resample(w, [0.5, 0.5]),
        lambda: rs.resample(w, rng),
    ]
    for call in calls:
        with pytest.raises(InputError, match=match):
            call()


@pytest.mark.parametrize(
    "call",
    [
        lambda: rs.multinomial_resample([0.5, 0.5], [1.0]),
        lambda: rs.multinomial_resample([0.5, 0.5], [-0.1]),
        lambda: rs.multinomial_resample([0.5, 0.5], [[0.1]]),
        lambda: rs.systematic_resample([0.5, 0.5], 1.0),
        lambda: rs.systematic_resample([0.5, 0.5], np.nan),
        lambda: rs.stratified_resample([0.5, 0.5], [0.1, 0.2, 0.3]),
        lambda: rs.residual_resample([0.5, 0.5], [0.1]),
        lambda: rs.resample([0.5, 0.5], np.random.default_rng(0), "bootstrap"),  # type: ignore[arg-type]
        lambda: rs.resample([0.5, 0.5], np.random.RandomState(0)),  # type: ignore[arg-type]  # noqa: NPY002
    ],
)
def test_bad_uniforms_method_or_rng_raise(call: object) -> None:
    """Is an InputError raised for uniforms outside [0, 1), wrong lengths, a bad method or rng?"""
    with pytest.raises(InputError):
        call()  # type: ignore[operator]


def test_docstring_examples() -> None:
    """Do the doctests in labkit.resampling pass?"""
    result = doctest.testmod(rs, globs={"np": np, **vars(rs)})
    assert result.attempted > 0
    assert result.failed == 0
