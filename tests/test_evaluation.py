"""Tests of labkit.evaluation: the true world on a map's grid, cell agreement, confusion."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import labkit.evaluation
from labkit.errors import InputError
from labkit.evaluation import CLASSES, MapScore, cell_classes, score_map, true_map
from labkit.grid import OccupancyGrid
from labkit.sim import arena, house, map_agreement

ORIGIN = np.zeros(3)  # a grid origin at the world's origin, no yaw


def test_doctests_pass() -> None:
    """Do the examples in the docstrings of labkit.evaluation run as written?"""
    result = doctest.testmod(labkit.evaluation, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 4
    assert result.failed == 0


def test_true_map_follows_the_grid_it_is_given() -> None:
    """Is the truth rasterised on the map's own origin, resolution and shape?"""
    like = OccupancyGrid(np.full((50, 60), -1, dtype=np.int8), 0.1, np.array([-3.0, -2.5, 0.0]))
    truth = true_map("arena", like)
    assert truth.shape == (50, 60)
    assert truth.resolution == 0.1
    np.testing.assert_array_equal(truth.origin, like.origin)
    # the hexagon's flats are at x = +-2.25 m (wall 0.1 m thick): the cell at x in [2.2, 2.3)
    row, col = int((0.0 + 2.5) / 0.1), int((2.25 + 3.0) / 0.1)
    assert truth.occupied[row, col]
    assert truth.free[row, col - 5]  # 0.5 m inside the wall
    assert truth.unknown[row, col + 5]  # outside the arena


def test_a_perfect_map_agrees_everywhere() -> None:
    """Does the truth scored against itself give agreement 1 and a diagonal confusion?"""
    truth = house().true_grid()
    s = score_map(truth, truth)
    assert s.agreement == 1.0
    assert s.coverage == 1.0
    assert np.count_nonzero(s.confusion - np.diag(np.diag(s.confusion))) == 0
    assert s.confusion.sum() == truth.data.size


def test_confusion_counts_each_pair_of_classes() -> None:
    """Does every (truth, map) pair of classes land in its cell of the table?"""
    classes = np.array([0, 100, -1])  # free, occupied, unknown
    t_idx, m_idx = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    counts = np.arange(1, 10).reshape(3, 3)  # a distinct count for each pair
    t_data = np.repeat(classes[t_idx].ravel(), counts.ravel())
    m_data = np.repeat(classes[m_idx].ravel(), counts.ravel())
    t = OccupancyGrid(t_data.reshape(1, -1).astype(np.int8), 0.05, ORIGIN)
    m = OccupancyGrid(m_data.reshape(1, -1).astype(np.int8), 0.05, ORIGIN)
    s = score_map(m, t)
    np.testing.assert_array_equal(s.confusion, counts)
    assert s.n_compared == 1 + 2 + 4 + 5
    assert s.agreement == pytest.approx((1 + 5) / 12)
    assert s.coverage == pytest.approx(12 / (1 + 2 + 3 + 4 + 5 + 6))
    assert [line.split()[0] for line in s.table().splitlines()[1:]] == list(CLASSES)


def test_map_server_values_in_between_are_unknown() -> None:
    """Are probabilities between free_thresh and occupied_thresh read as unknown?"""
    g = OccupancyGrid(np.array([[0, 19, 20, 64, 65, 100, -1]], dtype=np.int8), 0.05, ORIGIN)
    assert cell_classes(g).tolist() == [[0, 0, 2, 2, 1, 1, 2]]


def test_agreement_matches_the_simulators_own_figure() -> None:
    """Does the agreement equal labkit.sim.map_agreement on a damaged map?"""
    w = arena()
    truth = w.true_grid()
    rng = np.random.default_rng(4)
    data = truth.data.copy()
    flip = rng.random(data.shape) < 0.05
    data[flip & (data == 0)] = 100
    data[rng.random(data.shape) < 0.1] = -1
    data[(rng.random(data.shape) < 0.05) & (truth.data == -1)] = 0
    damaged = OccupancyGrid(data, truth.resolution, truth.origin)
    s = score_map(damaged, true_map(w, damaged))
    a = map_agreement(damaged, w)
    assert s.agreement == pytest.approx(a.fraction)
    assert s.n_compared == a.n_compared
    assert s.confusion[0, 1] == a.false_occupied
    assert s.confusion[1, 0] == a.false_free


def test_empty_comparison_is_nan() -> None:
    """With nothing classified by both, is the agreement NaN rather than a division error?"""
    s = MapScore(np.zeros((3, 3), dtype=np.int64))
    assert np.isnan(s.agreement)
    assert np.isnan(s.coverage)


def test_bad_inputs_name_the_problem() -> None:
    """Do mismatched grids and non-grids raise InputError with a one-line message?"""
    a = OccupancyGrid(np.zeros((4, 4), dtype=np.int8), 0.05, ORIGIN)
    b = OccupancyGrid(np.zeros((4, 5), dtype=np.int8), 0.05, ORIGIN)
    with pytest.raises(InputError, match="share one grid"):
        score_map(a, b)
    with pytest.raises(InputError, match="must be an OccupancyGrid"):
        score_map(a.data, a)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="world must be one of"):
        true_map("moon", a)


def test_maps_vs_truth_figure_has_a_panel_per_map() -> None:
    """Does fig_maps_vs_truth draw the truth and each map titled with its agreement?"""
    from labkit import plotting

    truth = arena().true_grid()
    fig = plotting.fig_maps_vs_truth(
        truth, {"a": (truth, 1.0), "b": (truth, 0.5)}, paths={"b": [[0.0, 0.0, 0.0]] * 2}
    )
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["true world", "a: 100.0 % agree", "b: 50.0 % agree"]
    assert fig.get_figwidth() <= 10.5
    small = OccupancyGrid(np.zeros((3, 3), dtype=np.int8), 0.05, ORIGIN)
    with pytest.raises(InputError, match="has shape"):
        plotting.fig_maps_vs_truth(truth, {"small": (small, 1.0)})


def _arena_maps() -> dict[str, MapScore]:
    """Notebook 3's section 7 with labkit's mapper (bit-identical to the notebook's functions)."""
    from labkit.datasets import MAPPER, dataset_path
    from labkit.io.bags import read_bag
    from labkit.io.maps import load_map
    from labkit.io.recording import interpolate_poses
    from labkit.mapping import InverseSensorModel, OccupancyMapper

    rec, ref = read_bag(dataset_path("arena_mapping")), load_map(dataset_path("arena_map"))
    scans = rec.scans
    assert rec.ground_truth is not None
    assert rec.odom is not None
    gt = interpolate_poses(rec.ground_truth, scans.stamps)
    od = interpolate_poses(rec.odom, scans.stamps)
    yaw = gt[0, 2] - od[0, 2]  # x_t = x_0 (+) (o_0^-1 (+) o_t)
    c, s = np.cos(yaw), np.sin(yaw)
    d = od[:, :2] - od[0, :2]
    od = np.column_stack(
        [gt[0, 0] + c * d[:, 0] - s * d[:, 1], gt[0, 1] + s * d[:, 0] + c * d[:, 1], od[:, 2] + yaw]
    )
    ism = InverseSensorModel(p_occ=MAPPER.p_occ, p_free=MAPPER.p_free, alpha=MAPPER.alpha)
    truth = true_map("arena", ref)
    out = {}
    for name, poses, every, beams in (
        ("true poses, every 4th scan, all beams", gt, 4, slice(None)),
        ("odometry, every 4th scan, all beams", od, 4, slice(None)),
        ("true poses, every 16th scan, every 2nd beam", gt, 16, slice(None, None, 2)),
        ("odometry, every 16th scan, every 2nd beam", od, 16, slice(None, None, 2)),
    ):
        m = OccupancyMapper(ref.shape, ref.resolution, ref.origin, scans.range_max, ism)
        for k in range(0, len(scans), every):
            z = scans.ranges[k][beams].copy()
            z[z > MAPPER.use_range] = np.nan  # dropped, as in the notebook
            m.integrate(poses[k], z, scans.angles[beams], rec.laser_pose, scans.range_min)
        out[name] = score_map(m.to_grid(), truth)
    return out


def test_odometry_poses_degrade_the_arena_map() -> None:
    """Does the arena map agree with the world far better at true poses than at /odom poses?

    ``pytest -q -s tests/test_evaluation.py -k odometry`` prints the figures of notebook 3.
    """
    scores = _arena_maps()
    for name, score in scores.items():
        print(f"\n{name}: {score}\n{score.table()}")
    for every in ("every 4th scan, all beams", "every 16th scan, every 2nd beam"):
        true, odom = scores[f"true poses, {every}"], scores[f"odometry, {every}"]
        assert true.agreement > 0.975
        assert odom.agreement < true.agreement - 0.05
        assert odom.confusion[1, 1] < 0.6 * true.confusion[1, 1]  # walls lost
        assert odom.confusion[1, 0] > 3 * true.confusion[1, 0]  # walls called free
