"""Tests of labkit.demos on the shipped TurtleBot3 recordings and on real ones."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from labkit.demos import (
    MapMismatchError,
    build_map,
    load_grid,
    load_recording,
    localization_metrics,
    localize,
    run_localize_demo,
    write_localization_outputs,
)
from labkit.mcl import FilterConfig, MCLFunctions
from labkit.sim.worlds import map_agreement


@pytest.fixture(scope="module")
def arena():
    return load_recording("arena_relocalization"), load_grid("arena_map")


def test_relocalizes_on_the_shipped_arena_bag(arena):
    """Does global relocalization on the arena drive converge within 0.2 m and 10 degrees?"""
    recording, grid = arena
    config = FilterConfig(n_global=10000, n_particles=1000)
    run = localize(recording, grid, config, np.random.default_rng(3), max_scans=80)
    m = localization_metrics(run, grid.resolution)
    assert m["converged"], m
    assert m["position_error_after_convergence_m"] < 0.1
    assert m["convergence_time_s"] < 10.0
    assert m["scan_fit_final"] > 0.8


def _kidnap_recovery(augmented: bool) -> float | None:
    recording, grid = load_recording("house_kidnapped"), load_grid("house_map")
    config = FilterConfig() if augmented else FilterConfig(alpha_slow=0.0, alpha_fast=0.0)
    run = localize(recording, grid, config, np.random.default_rng(0))
    m = localization_metrics(run, grid.resolution)
    assert m["kidnapped_at_s"] is not None
    return m["recovery_time_s"]


def test_injection_recovers_from_the_shipped_kidnapping():
    """Does augmented MCL find the house robot again soon after it is carried away,
    clearly sooner than plain MCL (which only stumbles back, if at all)?"""
    with_injection = _kidnap_recovery(augmented=True)
    without = _kidnap_recovery(augmented=False)
    assert with_injection is not None
    assert with_injection < 20.0
    assert without is None or without > 2 * with_injection


def test_wrong_map_is_reported(tmp_path: Path):
    """Does relocalizing the arena bag in the house map end in a MapMismatchError?"""
    with pytest.raises(MapMismatchError, match="do not fit the map"):
        run_localize_demo(
            "arena_relocalization", "house_map", tmp_path, n_particles=500, progress=False
        )
    assert (tmp_path / "metrics.json").exists()  # outputs are kept for inspection


def test_demo_outputs(arena, tmp_path: Path):
    """Are snapshots, the GIF, the error plot and metrics.json written and readable?"""
    recording, grid = arena
    config = FilterConfig(n_global=3000, n_particles=500)
    run = localize(recording, grid, config, np.random.default_rng(0), max_scans=20, n_frames=5)
    m = localization_metrics(run, grid.resolution)
    paths = write_localization_outputs(run, grid, m, tmp_path)
    names = {p.name for p in paths}
    assert names == {"metrics.json", "snapshots.png", "localization.gif", "errors.png"}
    assert (tmp_path / "localization.gif").read_bytes()[:6] == b"GIF89a"
    assert json.loads((tmp_path / "metrics.json").read_text())["scans"] == 20


def test_student_functions_drive_the_demo(arena):
    """Does the filter run on a student's own functions when they are given?"""
    recording, grid = arena
    calls = {"n": 0}

    def normalize_log_weights(log_w):  # a student's plain version
        calls["n"] += 1
        w = np.exp(log_w - np.max(log_w))
        return w / w.sum()

    fns = MCLFunctions.from_namespace({"normalize_log_weights": normalize_log_weights})
    config = FilterConfig(n_global=3000, n_particles=500)
    localize(recording, grid, config, np.random.default_rng(0), functions=fns, max_scans=10)
    assert calls["n"] >= 1  # once per scan used (scans while standing still are skipped)


def test_map_demo_agrees_with_the_simulator():
    """Does the map built from the arena mapping drive agree with the true world (>= 97 %)?"""
    mapper, metrics = build_map(load_recording("arena_mapping"))
    assert metrics["pose_source"] == "ground_truth"
    assert map_agreement(mapper.trinary_grid(), "arena").fraction >= 0.97


@pytest.mark.real_data
def test_relocalizes_the_real_neato(shared_datasets: Path):
    """On the real Neato bag and its map, do the scans end up fitting the map (no truth)?"""
    recording = load_recording(shared_datasets / "neato-ros1" / "left_side.bag")
    grid = load_grid(shared_datasets / "neato-ros1" / "maps" / "mymap.yaml")
    run = localize(recording, grid, FilterConfig(), np.random.default_rng(0), max_scans=80)
    m = localization_metrics(run, grid.resolution)
    assert m["converged_by_fit"], m
    assert m["scan_fit_final"] > 0.9


@pytest.mark.real_data
def test_maps_the_real_intel_lab(shared_datasets: Path):
    """Does mapping the first CARMEN Intel scans with corrected poses give a map with walls?"""
    path = shared_datasets / "carmen-corrected" / "intel-corrected.log.gz"
    mapper, metrics = build_map(load_recording(path), resolution=0.1)
    grid = mapper.trinary_grid()
    assert metrics["pose_source"] == "ground_truth"
    assert grid.occupied.sum() > 1000
    assert grid.occupied.sum() < 0.15 * (grid.data >= 0).sum()  # thin walls, wide free space
