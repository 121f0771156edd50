"""The checks added for the bug kinds held-out mutants still missed (issue 15, section 4).

Fast, in-process (trusted code: the zoo's own sources and labkit's reference):
each kind of :data:`zoo.bugs.KINDS_15` loses the check its symptom
names, the reference keeps it, and ``mcl_step [resampled_by_rng]`` has the
false-alarm and miss bounds its comment states. The sandboxed run of the same
entries is the bug zoo (``tests/test_autograder_zoo.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from zoo import score_in_process
from zoo.bugs import KINDS_15

from autograder.cases import load_all
from autograder.cases.mcl import _parents
from autograder.contract import load_contract
from autograder.fixtures import reference
from labkit.checks.spec import decode, encode
from labkit.geometry import se2_compose
from labkit.motion import sample_motion_model_velocity
from labkit.resampling import normalize_log_weights, resample
from labkit.sensor import scan_log_likelihood

CONTRACT = load_contract()
ADDED = {("ray_march", "beyond_max_range"), ("dda_traverse", "negative_tiny"),
         ("multinomial_resample", "cumsum_below_one"), ("random_particle_count", "not_whole"),
         ("inject_random_particles", "rounded_count"), ("mcl_step", "resampled_by_rng")}


def _load(source: str, name: str) -> Any:
    ns: dict[str, Any] = {"sample_motion_model_velocity": sample_motion_model_velocity,
                          "scan_log_likelihood": scan_log_likelihood,
                          "normalize_log_weights": normalize_log_weights, "resample": resample}
    exec(source, ns)  # noqa: S102 - the zoo's own source, trusted
    return ns[name]


@pytest.mark.parametrize("entry", KINDS_15, ids=[e.name for e in KINDS_15])
def test_each_kind_loses_the_added_check(entry):
    """Does each kind lose the check its symptom names, and only checks of its function?"""
    ((name, source),) = entry.sources.items()
    result = score_in_process(name, _load(source, name))
    check_id = entry.loses[name].strip("[]")
    assert (name, check_id) in ADDED
    lost = {c.id for c in result.checks if not c.passed}
    assert check_id in lost, [c.message for c in result.checks]
    assert lost <= {check_id, "seeded"}, lost  # a generator of its own fails seeded too


@pytest.mark.parametrize(("name", "check_id"), sorted(ADDED))
def test_reference_keeps_the_added_check(name, check_id):
    """Does labkit's reference earn every added check?"""
    result = score_in_process(name, reference(CONTRACT, name), only=(check_id,))
    assert all(c.passed for c in result.checks), [c.message for c in result.checks]


def _systematic_intervals(w: np.ndarray) -> np.ndarray:
    """Lengths of the intervals of u0 in [0, 1) on which systematic resampling is constant."""
    n = len(w)
    cuts = np.mod(n * np.cumsum(w)[:-1], 1.0)
    return np.diff(np.sort(np.concatenate([[0.0, 1.0], cuts])))


def test_resampled_by_rng_bounds():
    """Correct systematic code: 7 seeds all alike below 1e-12; a generator of its own
    resampling alike in 6 repeats below 1e-11 (the check's comment, with margin)."""
    impl = load_all()[("mcl_step", "resampled_by_rng")]
    for call in impl.calls:
        spec, arrays = encode(call.spec())
        particles, twist, dt, z, angles, caster, params, gen = decode(spec, arrays)["args"]
        moved = sample_motion_model_velocity(particles, twist, dt, params.motion_cov, gen)
        z_star = caster.cast(se2_compose(moved, params.sensor_offset), angles)
        w = normalize_log_weights(scan_log_likelihood(z, z_star, params.beam))
        idx = resample(w, gen)
        parents = _parents(moved[idx])  # the check recovers which particles were copied
        assert parents is not None
        np.testing.assert_array_equal(parents, idx)
        lengths = _systematic_intervals(w)
        assert np.isclose(lengths.sum(), 1.0)
        assert float(np.sum(lengths ** 7)) < 1e-12
        assert float(np.sum(lengths ** 6)) < 1e-11
        # the 1000 particles are far apart compared with the 1e-7 m motion noise
        d = np.abs(particles[:, None, :2] - particles[None, :, :2]).max(axis=2)
        np.fill_diagonal(d, np.inf)
        assert d.min() > 1e-4
