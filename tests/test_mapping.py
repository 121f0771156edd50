"""Tests of labkit.mapping: log-odds, cells, Bresenham, inverse sensor model, mapper."""

from __future__ import annotations

import doctest
from fractions import Fraction

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy import special

import labkit.mapping
from labkit.bench import benchmark_map_update
from labkit.errors import InputError, ScanFormatError
from labkit.grid import OccupancyGrid
from labkit.mapping import (
    InverseSensorModel,
    OccupancyMapper,
    bresenham,
    cell_to_world,
    inverse_logit,
    inverse_sensor_model,
    logit,
    to_trinary,
    update_log_odds,
    world_to_cell,
)


def test_doctests_pass() -> None:
    """Do the examples in the docstrings of labkit.mapping run as written?"""
    result = doctest.testmod(labkit.mapping, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 10
    assert result.failed == 0


# ----------------------------------------------------------------------------- log-odds


def test_logit_matches_scipy(rng: np.random.Generator) -> None:
    """Does logit agree with scipy.special.logit, and inverse_logit with expit?"""
    p = rng.uniform(0.0, 1.0, 1000)
    assert_allclose(logit(p), special.logit(p), rtol=1e-12, atol=1e-12)
    lo = rng.uniform(-40.0, 40.0, 1000)
    assert_allclose(inverse_logit(lo), special.expit(lo), rtol=1e-14, atol=0)


def test_logit_and_inverse_are_inverses(rng: np.random.Generator) -> None:
    """Are logit and inverse_logit inverse functions of each other?"""
    p = rng.uniform(1e-6, 1.0 - 1e-6, 1000)
    assert_allclose(inverse_logit(logit(p)), p, rtol=1e-12, atol=1e-15)
    lo = rng.uniform(-5.0, 5.0, 1000)
    assert_allclose(logit(inverse_logit(lo)), lo, rtol=0, atol=1e-12)
    lo = rng.uniform(-20.0, 20.0, 1000)  # 1 - p loses digits as p -> 1
    assert_allclose(logit(inverse_logit(lo)), lo, rtol=0, atol=1e-6)


def test_logit_limits_without_warnings() -> None:
    """Are 0 and 1 mapped to -inf and +inf (and back) without any warning?"""
    assert_array_equal(logit([0.0, 0.5, 1.0]), [-np.inf, 0.0, np.inf])
    assert_array_equal(inverse_logit([-np.inf, 0.0, np.inf]), [0.0, 0.5, 1.0])
    assert_array_equal(inverse_logit([-1000.0, 1000.0]), [0.0, 1.0])  # no overflow


def test_logit_returns_arrays_for_scalars() -> None:
    """Is the return type an ndarray (0-d) even for a scalar input?"""
    assert isinstance(logit(0.3), np.ndarray)
    assert logit(0.3).shape == ()
    assert inverse_logit(np.zeros((2, 3))).shape == (2, 3)


@pytest.mark.parametrize("bad", [-0.1, 1.0001, np.nan])
def test_logit_rejects_non_probabilities(bad: float) -> None:
    """Is an error raised when p is outside [0, 1] or NaN?"""
    with pytest.raises(InputError, match="p must be"):
        logit([0.5, bad])


def test_inverse_logit_rejects_nan() -> None:
    """Is an error raised when the log-odds contain NaN?"""
    with pytest.raises(InputError, match="log_odds"):
        inverse_logit([0.0, np.nan])


# ----------------------------------------------------------------------------- cells


def test_world_to_cell_is_bit_identical_to_grid(rng: np.random.Generator) -> None:
    """Do world_to_cell and cell_to_world follow labkit.grid to the last bit?"""
    for _ in range(20):
        origin = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-np.pi, np.pi)])
        res = float(rng.uniform(0.01, 0.5))
        grid = OccupancyGrid(np.zeros((3, 4), np.int8), res, origin)
        pts = rng.uniform(-20.0, 20.0, (50, 2))
        assert_array_equal(world_to_cell(pts, origin, res), grid.to_cell(pts))
        cells = rng.integers(-100, 100, (50, 2))
        assert_array_equal(cell_to_world(cells, origin, res), grid.to_world(cells))


def test_cell_centres_map_back_to_their_cells(rng: np.random.Generator) -> None:
    """Does the centre of a cell lie in that cell, for rotated origins too?"""
    cells = rng.integers(-500, 500, (200, 2))
    for yaw in (0.0, 0.7, -2.5):
        origin = (1.5, -3.0, yaw)
        assert_array_equal(world_to_cell(cell_to_world(cells, origin, 0.05), origin, 0.05), cells)


def test_world_to_cell_convention() -> None:
    """Is row along y and col along x, with row 0 at the origin?"""
    cells = world_to_cell([[0.12, 0.31], [-0.01, 0.0]], (0.0, 0.0, 0.0), 0.1)
    assert_array_equal(cells, [[3, 1], [0, -1]])
    assert cells.dtype == np.intp


def test_world_to_cell_rejects_bad_input() -> None:
    """Is an error raised for a bad shape, a bad origin or a non-positive resolution?"""
    with pytest.raises(InputError, match="points"):
        world_to_cell([1.0, 2.0, 3.0], (0, 0, 0), 0.1)
    with pytest.raises(InputError, match="origin"):
        world_to_cell([1.0, 2.0], (0, 0), 0.1)
    with pytest.raises(InputError, match="resolution"):
        cell_to_world([1, 2], (0, 0, 0), 0.0)


# ----------------------------------------------------------------------------- Bresenham

# Lines worked out by hand, one per octant (no ties): start (0, 0).
OCTANT_LINES = {
    (2, 5): [(0, 0), (0, 1), (1, 2), (1, 3), (2, 4), (2, 5)],
    (5, 2): [(0, 0), (1, 0), (2, 1), (3, 1), (4, 2), (5, 2)],
    (5, -2): [(0, 0), (1, 0), (2, -1), (3, -1), (4, -2), (5, -2)],
    (2, -5): [(0, 0), (0, -1), (1, -2), (1, -3), (2, -4), (2, -5)],
    (-2, -5): [(0, 0), (0, -1), (-1, -2), (-1, -3), (-2, -4), (-2, -5)],
    (-5, -2): [(0, 0), (-1, 0), (-2, -1), (-3, -1), (-4, -2), (-5, -2)],
    (-5, 2): [(0, 0), (-1, 0), (-2, 1), (-3, 1), (-4, 2), (-5, 2)],
    (-2, 5): [(0, 0), (0, 1), (-1, 2), (-1, 3), (-2, 4), (-2, 5)],
}


@pytest.mark.parametrize(("end", "expected"), list(OCTANT_LINES.items()))
def test_bresenham_known_lines_in_all_octants(
    end: tuple[int, int], expected: list[tuple[int, int]]
) -> None:
    """Does bresenham give the hand-computed line in each of the eight octants?"""
    cells = bresenham(0, 0, *end)
    assert cells.dtype == np.intp
    assert_array_equal(cells, expected)
    # translated by an offset, the same line moves with it
    assert_array_equal(bresenham(7, -3, end[0] + 7, end[1] - 3), np.array(expected) + [7, -3])


def test_bresenham_axes_diagonals_and_single_cell() -> None:
    """Are axis lines, diagonals and a zero-length line exact, endpoints included?"""
    assert_array_equal(bresenham(4, 4, 4, 4), [[4, 4]])
    assert_array_equal(bresenham(0, 0, 0, 3), [[0, 0], [0, 1], [0, 2], [0, 3]])
    assert_array_equal(bresenham(0, 0, -3, 0), [[0, 0], [-1, 0], [-2, 0], [-3, 0]])
    assert_array_equal(bresenham(0, 0, 3, -3), [[0, 0], [1, -1], [2, -2], [3, -3]])


def test_bresenham_ties_go_to_the_larger_index_both_ways() -> None:
    """Is an exact tie broken the same way whichever end the line starts from?"""
    assert_array_equal(bresenham(0, 0, 1, 2), [[0, 0], [1, 1], [1, 2]])
    assert_array_equal(bresenham(1, 2, 0, 0), [[1, 2], [1, 1], [0, 0]])
    assert_array_equal(bresenham(0, 0, -1, 2), [[0, 0], [0, 1], [-1, 2]])


def _ideal_minor_ok(cells: np.ndarray, r0: int, c0: int, r1: int, c1: int) -> bool:
    """Exact check (fractions): each cell is nearest to the ideal line, ties up."""
    dr, dc = r1 - r0, c1 - c0
    n = max(abs(dr), abs(dc))
    x_major = abs(dc) >= abs(dr)
    a0, da, b0, db = (c0, dc, r0, dr) if x_major else (r0, dr, c0, dc)
    half = Fraction(1, 2)
    for i, (r, c) in enumerate(cells.tolist()):
        a, b = (c, r) if x_major else (r, c)
        exact = Fraction(b0) + Fraction(i * db, n)
        if a != a0 + i * np.sign(da) or not exact - half < b <= exact + half:
            return False
    return True


def test_bresenham_properties_on_random_lines(rng: np.random.Generator) -> None:
    """On random lines: endpoints, length, 8-connectivity, nearest cells, reversal?"""
    for _ in range(300):
        r0, c0, r1, c1 = (int(v) for v in rng.integers(-40, 40, 4))
        cells = bresenham(r0, c0, r1, c1)
        assert len(cells) == max(abs(r1 - r0), abs(c1 - c0)) + 1
        assert_array_equal(cells[0], [r0, c0])
        assert_array_equal(cells[-1], [r1, c1])
        assert np.all(np.abs(np.diff(cells, axis=0)) <= 1)
        assert _ideal_minor_ok(cells, r0, c0, r1, c1)
        assert_array_equal(bresenham(r1, c1, r0, c0), cells[::-1])


def _dense_sample_cells(r0: int, c0: int, r1: int, c1: int, eps: float) -> set[tuple[int, int]]:
    """Cells touched by the segment between cell centres (closed cells grown by eps)."""
    t = np.linspace(0.0, 1.0, 20000)  # avoids t = 1/2 exactly (a cell corner for odd n)
    rows = r0 + t * (r1 - r0)
    cols = c0 + t * (c1 - c0)
    found: set[tuple[int, int]] = set()
    for dr in (-eps, eps):
        for dc in (-eps, eps):
            rr = np.floor(rows + 0.5 + dr).astype(int)
            cc = np.floor(cols + 0.5 + dc).astype(int)
            found.update(zip(rr.tolist(), cc.tolist(), strict=True))
    return found


def test_bresenham_cells_lie_on_the_sampled_segment(rng: np.random.Generator) -> None:
    """Is every Bresenham cell crossed by the segment joining the two cell centres?"""
    for _ in range(60):
        r0, c0, r1, c1 = (int(v) for v in rng.integers(-15, 15, 4))
        touched = _dense_sample_cells(r0, c0, r1, c1, eps=1e-6)
        cells = {tuple(rc) for rc in bresenham(r0, c0, r1, c1).tolist()}
        assert cells <= touched


@pytest.mark.parametrize(("r1", "c1"), [(0, 9), (1, 9), (-1, 11), (9, 1), (13, -1), (0, -7)])
def test_bresenham_equals_dense_sampling_near_axes(r1: int, c1: int) -> None:
    """For near-axis lines without ties, is the line exactly the densely sampled cells?"""
    sampled = _dense_sample_cells(0, 0, r1, c1, eps=0.0)
    cells = {tuple(rc) for rc in bresenham(0, 0, r1, c1).tolist()}
    assert cells == sampled


@pytest.mark.parametrize("bad", [1.5, "3", True, None])
def test_bresenham_rejects_non_integers(bad: object) -> None:
    """Is an error raised when a cell index is not an integer?"""
    with pytest.raises(InputError, match="r1"):
        bresenham(0, 0, bad, 3)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- sensor model

ISM = InverseSensorModel(p_occ=0.8, p_free=0.3, p_prior=0.5, alpha=0.5)


def test_inverse_sensor_model_regions_and_boundaries() -> None:
    """Are the free / occupied / no-information regions and their edges as documented?"""
    r = np.array([0.0, 0.5, 0.7499, 0.75, 1.0, 1.25, 1.2501, 3.0])
    l_f, l_o, l_0 = ISM.l_free, ISM.l_occ, ISM.l0
    expected = [l_f, l_f, l_f, l_o, l_o, l_o, l_0, l_0]
    assert_array_equal(inverse_sensor_model(r, 1.0, 3.5, ISM), expected)
    assert_allclose([l_f, l_o, l_0], [np.log(0.3 / 0.7), np.log(0.8 / 0.2), 0.0], rtol=1e-15)


@pytest.mark.parametrize("z", [3.5, 4.0, np.inf])
def test_inverse_sensor_model_max_range_only_clears(z: float) -> None:
    """Does a max-range (or no-return inf) beam clear up to z_max and mark nothing occupied?"""
    r = np.array([0.0, 1.0, 3.4, 3.5, 3.5001, 10.0])
    out = inverse_sensor_model(r, z, 3.5, ISM)
    assert_array_equal(out, [ISM.l_free] * 4 + [ISM.l0] * 2)


def test_inverse_sensor_model_prior_is_returned_as_no_information() -> None:
    """Is the prior l0 (not zero) returned beyond the hit when p_prior != 0.5?"""
    ism = InverseSensorModel(p_occ=0.9, p_free=0.2, p_prior=0.3, alpha=0.1)
    out = inverse_sensor_model([5.0], 1.0, 3.5, ism)
    assert_allclose(out, [np.log(0.3 / 0.7)], rtol=1e-15)


def test_inverse_sensor_model_rejects_bad_input() -> None:
    """Is an error raised for NaN or negative z, negative ranges or a bad z_max?"""
    with pytest.raises(InputError, match="z must"):
        inverse_sensor_model([1.0], np.nan, 3.5)
    with pytest.raises(InputError, match="z must"):
        inverse_sensor_model([1.0], -1.0, 3.5)
    with pytest.raises(InputError, match="cell_ranges"):
        inverse_sensor_model([-1.0], 1.0, 3.5)
    with pytest.raises(InputError, match="cell_ranges"):
        inverse_sensor_model([[1.0]], 1.0, 3.5)
    with pytest.raises(InputError, match="z_max"):
        inverse_sensor_model([1.0], 1.0, 0.0)


@pytest.mark.parametrize(
    "kwargs",
    [{"p_occ": 0.4}, {"p_free": 0.6}, {"p_prior": 0.0}, {"p_occ": 1.0}, {"alpha": 0.0}],
)
def test_inverse_sensor_model_params_are_checked(kwargs: dict[str, float]) -> None:
    """Is an error raised unless 0 < p_free < p_prior < p_occ < 1 and alpha > 0?"""
    with pytest.raises(InputError):
        InverseSensorModel(**kwargs)


# ----------------------------------------------------------------------------- update, trinary


def test_update_log_odds_formula_and_clamp(rng: np.random.Generator) -> None:
    """Is the update l_prev + l_ism - l0, clipped to [l_min, l_max]?"""
    lp = rng.uniform(-12, 12, 100)
    li = rng.uniform(-3, 3, 100)
    expected = [min(max(a + b - 0.2, -10.0), 10.0) for a, b in zip(lp, li, strict=True)]
    assert_allclose(update_log_odds(lp, li, 0.2), expected, rtol=0, atol=0)
    assert_array_equal(update_log_odds([0.0], [5.0], 0.0, l_min=-1.0, l_max=2.0), [2.0])


def test_repeated_hits_increase_monotonically_and_saturate() -> None:
    """Do repeated hits raise the log-odds strictly until they saturate at l_max?"""
    ism = InverseSensorModel()
    lo, history = np.zeros(1), []
    for _ in range(30):
        lo = update_log_odds(lo, ism.l_occ, ism.l0, -4.0, 4.0)
        history.append(float(lo[0]))
    h = np.array(history)
    first_max = int(np.argmax(h == 4.0))
    assert first_max == 4  # 5 * logit(0.7) = 4.24 > 4
    assert np.all(np.diff(h[: first_max + 1]) > 0)
    assert np.all(h[first_max:] == 4.0)
    lo = np.zeros(1)
    for _ in range(30):
        lo = update_log_odds(lo, ism.l_free, ism.l0, -4.0, 4.0)
    assert lo[0] == -4.0


def test_update_log_odds_rejects_bad_input() -> None:
    """Is an error raised for NaN input, non-broadcasting shapes or l_min >= l_max?"""
    with pytest.raises(InputError, match="l_prev"):
        update_log_odds([np.nan], [0.0], 0.0)
    with pytest.raises(InputError, match="broadcast"):
        update_log_odds(np.zeros(3), np.zeros(2), 0.0)
    with pytest.raises(InputError, match="l_min"):
        update_log_odds([0.0], [0.0], 0.0, l_min=1.0, l_max=1.0)


def test_to_trinary_exact_boundaries() -> None:
    """Are cells exactly at logit(threshold) unknown, and one ulp beyond them decided?"""
    lo_occ, lo_free = float(logit(0.65)), float(logit(0.196))
    row = [
        lo_occ, np.nextafter(lo_occ, np.inf), lo_free, np.nextafter(lo_free, -np.inf),
        np.inf, -np.inf, 0.0,
    ]  # fmt: skip
    out = to_trinary(np.array([row]))
    assert out.dtype == np.int8
    assert_array_equal(out, [[-1, 100, -1, 0, 100, 0, -1]])


def test_to_trinary_matches_probability_rule(rng: np.random.Generator) -> None:
    """Away from the boundaries, is the result map_server's rule on p = inverse_logit(l)?"""
    lo = rng.uniform(-6.0, 6.0, (50, 40))
    p = special.expit(lo)
    expected = np.where(p > 0.7, 100, np.where(p < 0.3, 0, -1))
    assert_array_equal(to_trinary(lo, occupied_thresh=0.7, free_thresh=0.3), expected)


def test_to_trinary_rejects_bad_input() -> None:
    """Is an error raised for a non-2-D input, NaN, or inconsistent thresholds?"""
    with pytest.raises(InputError, match="log_odds"):
        to_trinary(np.zeros(5))
    with pytest.raises(InputError, match="log_odds"):
        to_trinary(np.full((2, 2), np.nan))
    with pytest.raises(InputError, match="free_thresh"):
        to_trinary(np.zeros((2, 2)), occupied_thresh=0.3, free_thresh=0.5)


# ----------------------------------------------------------------------------- mapper


def _random_scan(rng: np.random.Generator, k: int, z_max: float) -> np.ndarray:
    """Ranges with every kind of beam: hits, beyond max range, NaN, +-inf, 0, negative."""
    z = rng.uniform(0.0, 1.3 * z_max, k)
    kinds = rng.integers(0, 10, k)
    z[kinds == 0] = np.nan
    z[kinds == 1] = np.inf
    z[kinds == 2] = 0.0
    z[kinds == 3] = -np.inf
    z[kinds == 4] = -0.5
    z[kinds == 5] = 0.05  # below range_min
    return z


def test_fast_integrate_is_bit_identical_to_naive(rng: np.random.Generator) -> None:
    """Over many random scans and poses, is integrate bit-identical to integrate_naive?"""
    ism = InverseSensorModel(p_occ=0.75, p_free=0.35, p_prior=0.45, alpha=0.17)
    args = ((45, 60), 0.1, (-2.0, -1.5, 0.3), 2.5)
    fast = OccupancyMapper(*args, ism=ism, l_min=-3.0, l_max=2.5)
    naive = OccupancyMapper(*args, ism=ism, l_min=-3.0, l_max=2.5)
    angles = np.linspace(-np.pi, np.pi, 90, endpoint=False)
    offset = (0.08, -0.03, 0.4)
    for t in range(60):
        # poses inside, near the edges, outside the map, and once very far away
        pose = np.array([rng.uniform(-4.0, 6.0), rng.uniform(-4.0, 6.0), rng.uniform(-4, 4)])
        if t == 7:
            pose[:2] = (1e9, -1e9)
        z = _random_scan(rng, angles.size, 2.5)
        if t >= 45:  # the same scan again and again: the clamps must be reached
            pose, z = np.array([0.4, 0.6, 0.2]), np.full(angles.size, 1.3)
        fast.integrate(pose, z, angles, sensor_offset=offset, range_min=0.1)
        naive.integrate_naive(pose, z, angles, sensor_offset=offset, range_min=0.1)
        assert np.array_equal(fast.log_odds, naive.log_odds), f"scan {t} differs"
    lo = fast.log_odds
    assert np.any(lo == 2.5)
    assert np.any(lo == -3.0)  # the clamps were exercised
    assert np.any((lo > -3.0) & (lo < 2.5) & (lo != ism.l0))
    assert fast.n_scans == naive.n_scans == 60


def test_fast_integrate_is_bit_identical_on_a_turtlebot3_map(rng: np.random.Generator) -> None:
    """On the 384 x 384 TurtleBot3 layout with 360 beams, do both paths agree exactly?"""
    args = ((384, 384), 0.05, (-10.0, -10.0, 0.0), 3.5)
    fast, naive = OccupancyMapper(*args), OccupancyMapper(*args)
    angles = np.arange(360) * (2 * np.pi / 360)
    for _ in range(6):
        pose = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi)])
        z = _random_scan(rng, 360, 3.5)
        fast.integrate(pose, z, angles, range_min=0.12)
        naive.integrate_naive(pose, z, angles, range_min=0.12)
    assert np.array_equal(fast.log_odds, naive.log_odds)


def test_invalid_beams_change_nothing() -> None:
    """Do NaN, -inf, zero, negative and too-short ranges leave the map untouched?"""
    m = OccupancyMapper((20, 20), 0.1, (-1.0, -1.0, 0.0), 3.0)
    z = np.array([np.nan, -np.inf, 0.0, -1.0, 0.1])
    for integrate in (m.integrate, m.integrate_naive):
        integrate([0.0, 0.0, 0.0], z, np.linspace(0, 1, 5), range_min=0.12)
        assert np.all(m.log_odds == 0.0)


@pytest.mark.parametrize("z", [np.inf, 0.98, 7.0])
def test_max_range_beam_clears_up_to_max_range_only(z: float) -> None:
    """Does an inf or >= max-range beam clear cells up to max_range and mark none occupied?"""
    m = OccupancyMapper((5, 40), 0.1, (0.0, 0.0, 0.0), 0.98)
    m.integrate([0.05, 0.25, 0.0], [z], [0.0])
    row = m.log_odds[2]
    assert_array_equal(np.flatnonzero(row), np.arange(10))  # centres 0.0 .. 0.9 m away
    assert np.all(row[:10] == m.ism.l_free)
    assert np.all(m.log_odds[[0, 1, 3, 4]] == 0.0)


def test_each_cell_updated_once_per_scan_occupied_wins() -> None:
    """Is a cell updated once per scan, with a hit winning over a beam passing through?"""
    m = OccupancyMapper((5, 40), 0.1, (0.0, 0.0, 0.0), 3.5)
    # three identical beams along +x: hit at 1.0 m; a fourth passes through to 2.0 m
    m.integrate([0.05, 0.25, 0.0], [1.0, 1.0, 1.0, 2.0], [0.0, 0.0, 0.0, 0.0])
    row = m.log_odds[2]
    assert row[10] == m.ism.l_occ  # centre 1.0 m away: hit by three beams, passed by one
    assert np.all(row[:10] == m.ism.l_free)  # cleared once, not four times
    assert row[20] == m.ism.l_occ


def test_mapper_ignores_cells_outside_the_map() -> None:
    """Can beams leave the map and the sensor sit outside it without error?"""
    m = OccupancyMapper((10, 10), 0.1, (0.0, 0.0, 0.0), 3.0)
    m.integrate([-0.45, 0.55, 0.0], [1.0], [0.0])  # starts outside, ends inside
    assert m.log_odds[5, 5] == m.ism.l_occ  # centre x = 0.55 m, 1.0 m from the sensor
    assert np.all(m.log_odds[5, :5] == m.ism.l_free)
    assert np.count_nonzero(m.log_odds) == 6
    m.integrate([0.55, 0.55, 0.0], [2.9], [0.0])  # leaves through the right edge
    assert np.isfinite(m.log_odds).all()


def test_mapper_rejects_bad_scans() -> None:
    """Is an error raised for mismatched lengths, NaN poses or angles, bad offsets?"""
    m = OccupancyMapper((10, 10), 0.1, (0.0, 0.0, 0.0), 3.0)
    with pytest.raises(ScanFormatError, match="same length"):
        m.integrate([0, 0, 0], [1.0, 2.0], [0.0])
    with pytest.raises(InputError, match="pose"):
        m.integrate([0, np.nan, 0], [1.0], [0.0])
    with pytest.raises(InputError, match="pose"):
        m.integrate([0, 0], [1.0], [0.0])
    with pytest.raises(InputError, match="angles"):
        m.integrate_naive([0, 0, 0], [1.0], [np.inf])
    with pytest.raises(InputError, match="sensor_offset"):
        m.integrate([0, 0, 0], [1.0], [0.0], sensor_offset=(0, 0))
    with pytest.raises(InputError, match="range_min"):
        m.integrate([0, 0, 0], [1.0], [0.0], range_min=-1.0)
    with pytest.raises(InputError, match="shape"):
        OccupancyMapper((10,), 0.1, (0, 0, 0), 3.0)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="l_min"):
        OccupancyMapper((10, 10), 0.1, (0, 0, 0), 3.0, l_min=0.0)


def test_log_odds_view_is_read_only() -> None:
    """Is the log_odds property a read-only view, so the map cannot be corrupted by accident?"""
    m = OccupancyMapper((4, 4), 0.1, (0.0, 0.0, 0.0), 3.0)
    with pytest.raises(ValueError, match="read-only"):
        m.log_odds[0, 0] = 1.0
    assert_allclose(m.probabilities(), 0.5, rtol=0, atol=0)


# ----------------------------------------------------------------------------- a synthetic room

ROOM = (-1.975, 2.025, -1.475, 1.525)  # walls at cell centres of a 0.05 m map at (-2.5, -2.0)


def _room_ranges(pose: np.ndarray, angles: np.ndarray, z_max: float) -> np.ndarray:
    """Exact ranges to the room walls by segment intersection (inf beyond z_max)."""
    x0, x1, y0, y1 = ROOM
    walls = [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))]
    dx, dy = np.cos(pose[2] + angles), np.sin(pose[2] + angles)
    out = np.full(angles.shape, np.inf)
    for p, q in walls:  # solve pose + t d = p + s (q - p) by Cramer's rule
        ex, ey = q[0] - p[0], q[1] - p[1]
        bx, by = p[0] - pose[0], p[1] - pose[1]
        det = -dx * ey + dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-bx * ey + by * ex) / det
            s = (dx * by - dy * bx) / det
        ok = (np.abs(det) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1)
        out[ok] = np.minimum(out[ok], t[ok])
    out[out > z_max] = np.inf
    return out


def test_mapping_a_room_recovers_its_walls(rng: np.random.Generator) -> None:
    """Do scans from known poses in a rectangular room give occupied walls and free floor?"""
    res, origin = 0.05, np.array([-2.5, -2.0, 0.0])
    m = OccupancyMapper((80, 100), res, origin, max_range=3.5)
    angles = np.arange(180) * (2 * np.pi / 180)
    for _ in range(25):
        pose = np.array(
            [rng.uniform(-1.6, 1.6), rng.uniform(-1.1, 1.1), rng.uniform(-np.pi, np.pi)]
        )
        z = _room_ranges(pose, angles, 3.5) + rng.normal(0.0, 0.005, angles.size)
        m.integrate(pose, z, angles, range_min=0.12)
    grid = m.to_grid()
    centres = cell_to_world(np.indices(grid.shape).reshape(2, -1).T, origin, res).reshape(
        *grid.shape, 2
    )
    x, y = centres[..., 0], centres[..., 1]
    x0, x1, y0, y1 = ROOM
    dist_in = np.minimum.reduce([x - x0, x1 - x, y - y0, y1 - y])  # > 0 inside
    on_wall = np.abs(dist_in) < res / 2
    interior = dist_in > 2.5 * res
    outside = dist_in < -2.5 * res
    assert np.mean(grid.occupied[on_wall]) > 0.95
    assert np.mean(grid.free[interior]) > 0.99
    assert np.all(grid.unknown[outside])
    assert not np.any(grid.occupied[interior])
    assert np.all(np.abs(dist_in[grid.occupied]) < 1.5 * res)  # walls stay thin


def test_benchmark_reports_time_and_agreement() -> None:
    """Does benchmark_map_update report a time per scan and agreement with the naive loop?"""
    out = benchmark_map_update(n_scans=3, repeats=1)
    assert set(out) == {"map_update_ms", "map_update_matches_naive"}
    assert isinstance(out["map_update_ms"], float)
    assert 0.0 < out["map_update_ms"] < 100.0
    assert out["map_update_matches_naive"] is True
