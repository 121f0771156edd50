"""Shared pytest fixtures of the labkit test suite.

``rng``
    A fresh ``numpy.random.Generator`` seeded with 12345 for every test, so
    that stochastic tests are reproducible and independent of test order.
``shared_datasets``
    The folder of real recordings ``../shared/datasets`` (next to the repo);
    the test is skipped with a reason when the folder is absent, as in a
    user's fresh clone. The recordings are read in place, never copied.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

SHARED_DATASETS = Path(__file__).resolve().parents[2] / "shared" / "datasets"


@pytest.fixture
def rng() -> np.random.Generator:
    """Return a freshly seeded generator (seed 12345)."""
    return np.random.default_rng(12345)


@pytest.fixture
def shared_datasets() -> Path:
    """Return the path of ``../shared/datasets``, or skip when it is absent."""
    if not SHARED_DATASETS.is_dir():
        pytest.skip(f"real recordings not found at {SHARED_DATASETS} (see its README.md)")
    return SHARED_DATASETS


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Run the slow tests first (a stable sort: otherwise in collection order).

    pytest-xdist hands work to its two workers in collection order; the
    longest first (the browser, the graded batches) spreads them over both
    workers instead of leaving one of them to finish a batch alone at the end.
    """
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
