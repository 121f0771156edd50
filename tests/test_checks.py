"""Tests of labkit.checks: the visible checks, todo(), comparisons and call specs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from labkit.checks import available, check, todo
from labkit.checks._compare import compare_close, compare_equal
from labkit.checks.spec import CallError, decode, encode, grid, plain_output, rng, run_call
from labkit.errors import InputModified
from labkit.geometry import se2_compose, se2_exp
from labkit.grid import OccupancyGrid


def test_todo_names_the_calling_function():
    """Does todo() name the function whose stub calls it?"""

    def bresenham(r0, c0, r1, c1):
        raise NotImplementedError(todo())

    with pytest.raises(NotImplementedError, match="^bresenham is not implemented yet"):
        bresenham(0, 0, 1, 1)


def test_check_passes_the_reference(capsys):
    """Does check() pass labkit's reference and print one line per case?"""
    check("se2_exp", se2_exp)
    out = capsys.readouterr().out
    assert out.count("[pass]") == 2
    assert "all 2 visible checks of se2_exp passed" in out


def test_check_reports_expected_and_got(capsys):
    """Is a wrong function reported with the case, expected vs got and a hint, then raised?"""

    def wrong(a, b):
        return np.asarray(a, float) + np.asarray(b, float)  # ignores the rotation

    with pytest.raises(AssertionError, match="of 2 visible checks of se2_compose failed"):
        check("se2_compose", wrong)
    out = capsys.readouterr().out
    assert "[FAIL] se2_compose: (1, 0, pi/2) . (1, 0, 0)" in out
    assert "expected [1.      , 1.      , 1.570796]" in out
    assert "got      [2.      , 0.      , 1.570796]" in out
    assert "hint: rotate b's translation" in out


def test_check_stub_says_not_implemented(capsys):
    """Does an untouched stub give one 'not implemented' line and a red cell?"""

    def se2_exp(xi):
        raise NotImplementedError(todo())

    with pytest.raises(NotImplementedError, match="se2_exp is not implemented yet"):
        check("se2_exp", se2_exp)
    out = capsys.readouterr().out
    assert out.startswith("[todo] se2_exp is not implemented yet")
    assert "[FAIL]" not in out


def test_check_expects_an_error_where_the_case_says_so(capsys):
    """Does the 'all -inf' case of normalize_log_weights demand a ValueError?"""

    def quiet(log_w):
        with np.errstate(invalid="ignore"):
            w = np.exp(np.asarray(log_w) - np.max(log_w))
            return w / w.sum()

    with pytest.raises(AssertionError):
        check("normalize_log_weights", quiet)
    assert "expected ValueError" in capsys.readouterr().out


def test_check_unknown_name():
    """Is an unknown function name refused with the list of known ones?"""
    with pytest.raises(KeyError, match="se2_exp"):
        check("no_such_function", se2_exp)


def test_public_cases_cover_the_contract():
    """Has every graded function of the contract at least one public case?"""
    from autograder.contract import load_contract

    names = {f.name for f in load_contract().functions}
    assert set(available()) <= names
    missing = names - set(available())
    importable = set()
    for f in load_contract().functions:
        try:
            __import__(f.reference)
            importable.add(f.name)
        except ImportError:
            pass
    assert not (missing & importable), f"public cases missing for {missing & importable}"


def test_public_cases_differ_from_hidden_ones():
    """Are the public inputs different from every hidden input (nothing hidden is shown)?"""
    from autograder.cases import load_all

    data = json.loads((__import__("labkit.checks").checks._DATA).read_text())
    with np.load(__import__("labkit.checks").checks._DATA.with_suffix(".npz")) as npz:
        public_arrays = [npz[k] for k in npz.files]
    hidden = []
    for impl in load_all().values():
        for call in impl.calls:
            _, arrays = encode(call.spec())
            hidden += [a for a in arrays if a.size > 3]
    assert data["functions"]
    for pa in public_arrays:
        if pa.size > 3 and np.unique(pa).size > 3:  # not a constant such as cov = 1e-16 I
            assert not any(pa.shape == h.shape and np.array_equal(pa, h) for h in hidden)


# --------------------------------------------------------------------------- comparisons


def test_compare_close_wraps_angles():
    """Are pi and -pi the same heading, and is a 2 pi error in x not forgiven?"""
    got = np.array([[0.0, 0.0, np.pi]])
    exp = np.array([[0.0, 0.0, -np.pi]])
    assert compare_close(got, exp, atol=1e-12, rtol=0, angles=(2,)).ok
    assert not compare_close(got, exp, atol=1e-12, rtol=0).ok
    v = compare_close(np.array([2 * np.pi]), np.array([0.0]), atol=1e-9, rtol=0, public=True)
    assert not v.ok
    assert "largest difference 6.28" in v.detail
    hidden = compare_close(np.array([2 * np.pi]), np.array([0.0]), atol=1e-9, rtol=0)
    assert "about 10^9 times the tolerance" in hidden.detail
    assert "6.28" not in hidden.detail


def test_compare_close_nan_and_shape():
    """Are misplaced NaNs and wrong shapes reported, and matching NaNs accepted?"""
    e = np.array([1.0, np.nan])
    assert compare_close(np.array([1.0, np.nan]), e, atol=0, rtol=0).ok
    assert "NaN where a number" in compare_close(np.array([np.nan, np.nan]), e, atol=0,
                                                 rtol=0).detail
    assert "shape (3,)" in compare_close(np.zeros(3), e, atol=0, rtol=0).detail


@pytest.mark.parametrize(("got", "expected", "symptom"), [
    (np.array([2.0]), np.array(2.0), "shape (1,)"),  # no size-one stand-in for a scalar
    (np.array(2.0), np.array([2.0]), "shape ()"),
    (np.ones((1, 3)), np.ones(3), "shape (1, 3)"),  # broadcasting never passes
    (np.ones(3), np.ones((2, 3)), "shape (3,)"),
    (np.array([1, 2]), np.array([1.0, 2.0]), "returned integers"),
    (np.array([True]), np.array([1.0]), "returned booleans"),
    (np.array([np.inf, 1.0]), np.array([1e308, 1.0]), "infinite"),
    (np.array([-np.inf]), np.array([np.inf]), "infinite"),
    (np.array([np.nan]), np.array([np.inf]), "NaN where"),
    (np.array([1e308]), np.array([-1e308]), "more than 10^300 times"),  # it overflows
])
def test_compare_close_is_strict(got, expected, symptom):
    """Do shape, dtype kind and non-finite values have to match exactly, whatever the tolerance?"""
    v = compare_close(got, expected, atol=1e300, rtol=1e300)
    if symptom == "more than 10^300 times":
        v = compare_close(got, expected, atol=1.0, rtol=0.0)
    assert not v.ok
    assert symptom in v.detail


def test_compare_close_accepts_matching_non_finite_values():
    """Do NaN and infinities pass exactly where the expected value holds the same one?"""
    e = np.array([np.nan, np.inf, -np.inf, 1.0])
    assert compare_close(e.copy(), e, atol=0, rtol=0).ok
    assert not compare_close(np.array([np.nan, -np.inf, -np.inf, 1.0]), e, atol=0, rtol=0).ok


def test_finite_verdict_names_the_non_finite_values():
    """Are NaN and inf in an output judged without known outputs reported, integers accepted?"""
    from labkit.checks._compare import finite_verdict

    assert finite_verdict(np.array([1.0, 2.0])).ok
    assert finite_verdict(np.array([1, 2])).ok
    assert "NaN at 1 of 2" in finite_verdict(np.array([np.nan, 1.0])).detail
    assert "inf at 2 of 2" in finite_verdict(np.array([np.inf, -np.inf])).detail


def test_compare_close_does_not_print_expected_values():
    """Does a public comparison name the difference and its place, a hidden one neither?"""
    got, exp = np.array([1.0, 2.0]), np.array([1.0, 7.123456])
    v = compare_close(got, exp, atol=1e-9, rtol=0, public=True)
    assert not v.ok
    assert "7.12" not in v.detail
    assert "5.12" in v.detail
    assert "index [1]" in v.detail
    hidden = compare_close(got, exp, atol=1e-9, rtol=0)
    assert not hidden.ok
    assert "1 of 2 value(s) off; largest difference about 10^9 times the tolerance" in hidden.detail
    assert "5.12" not in hidden.detail
    assert "index" not in hidden.detail


def test_compare_equal_dtype_and_values():
    """Are float indices refused and the first wrong element located?"""
    assert not compare_equal(np.array([1.0, 2.0]), np.array([1, 2])).ok
    assert not compare_equal(np.array([[1, 2]]), np.array([1, 2])).ok
    assert compare_equal(np.array([1, 2], dtype=np.uint8), np.array([1, 2])).ok
    v = compare_equal(np.array([[1, 2], [3, 5]]), np.array([[1, 2], [3, 4]]), public=True)
    assert not v.ok
    assert "index [1, 1]" in v.detail
    hidden = compare_equal(np.array([[1, 2], [3, 5]]), np.array([[1, 2], [3, 4]]))
    assert hidden.detail == "1 of 4 value(s) differ"


# --------------------------------------------------------------------------- call specs


def test_spec_round_trip_rebuilds_objects():
    """Does a call spec rebuild arrays, a seeded generator and an OccupancyGrid?"""
    occ = np.zeros((3, 4), dtype=np.int8)
    occ[1, 2] = 100
    value = {"args": [np.arange(3.0), rng(7), grid(occ, 0.5, (1.0, 2.0, 0.0)), 3, "x"]}
    data, arrays = encode(value)
    json.dumps(data)  # plain JSON
    a, g, m, n, s = decode(data["args"], arrays)
    np.testing.assert_array_equal(a, np.arange(3.0))
    np.testing.assert_array_equal(g.random(3), np.random.default_rng(7).random(3))
    assert isinstance(m, OccupancyGrid)
    assert m.occupied[1, 2]
    assert m.resolution == 0.5
    assert (n, s) == (3, "x")
    assert isinstance(n, int)


def test_decoded_arrays_are_copies():
    """Can a function that writes into its input not change the next call's input?"""

    def scribble(x):
        x[...] = 0.0
        return x

    data, arrays = encode({"args": [np.ones(3)]})
    with pytest.raises(InputModified, match="modified its argument `x`"):
        run_call(scribble, data, arrays)
    np.testing.assert_array_equal(arrays[0], np.ones(3))


@pytest.mark.parametrize(("value", "match"), [
    (None, "returned None"),
    ("text", "dtype <U4"),
    (np.array([object()]), "dtype object"),
    (np.array([1 + 2j]), "complex"),
])
def test_plain_output_refuses_non_numbers(value, match):
    """Are None, strings, object and complex outputs refused with a reason?"""
    with pytest.raises(CallError, match=match):
        plain_output(value)


def test_plain_output_strips_subclasses():
    """Does an ndarray subclass come back as a plain ndarray copy?"""

    class Sneaky(np.ndarray):
        pass

    out = plain_output(np.zeros(3).view(Sneaky))
    assert type(out) is np.ndarray
    assert se2_compose(np.zeros(3), out).shape == (3,)


def test_a_box_case_fails_nan_rows():
    """Does a visible "within a box" case fail particles that are NaN (not inside any box)?"""
    from labkit.checks import run_cases
    from labkit.mcl import initialize_particles_uniform

    def nan_particles(n, grid, rng):
        return np.full_like(initialize_particles_uniform(n, grid, rng), np.nan)

    honest = run_cases("initialize_particles_uniform", initialize_particles_uniform)
    assert all(r.passed for r in honest)
    nan = run_cases("initialize_particles_uniform", nan_particles)
    assert not any(r.passed for r in nan)
