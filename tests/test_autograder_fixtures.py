"""Tests of the contract, the hidden cases and the known outputs (no sandbox: fast).

The checks are tested against labkit's reference (every check passes) and
against planted wrong implementations (the right check fails, with a message
that names the symptom), in this process with ``score_in_process``.
"""

from __future__ import annotations

import importlib
import json

import numpy as np
import pytest
from zoo import score_in_process

from autograder.cases import load_all
from autograder.contract import load_contract, parse_contract
from autograder.fixtures import FIXTURES_DIR, PUBLIC_PATH, build_fixtures, build_public
from autograder.fixtures import load_fixtures as load_known

CONTRACT = load_contract()


def _importable(module: str) -> bool:
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


AVAILABLE = [f.name for f in CONTRACT.functions if _importable(f.reference)]


def _ref(name: str):
    f = CONTRACT.function(name)
    return getattr(importlib.import_module(f.reference), name)


def test_contract_matches_the_case_implementations():
    """Has every check of the contract exactly one implementation, and vice versa?"""
    contract_keys = {(f.name, c.id) for f in CONTRACT.functions for c in f.checks}
    assert contract_keys == set(load_all())


def test_contract_lists_the_design_functions():
    """Does the contract grade the functions docs/design.md lists, notebook by notebook?"""
    per_nb = {nb: [f.name for f in CONTRACT.of_notebook(nb)] for nb in CONTRACT.notebooks}
    assert per_nb["01_motion"] == ["se2_exp", "se2_compose", "propagate",
                                   "sample_motion_model_velocity", "wheel_speeds_to_twist",
                                   "sample_motion_model_odometry", "motion_model_odometry"]
    assert len(per_nb["02_beam_model"]) == 9
    assert len(per_nb["03_mapping"]) == 9
    assert len(per_nb["04_resampling"]) == 6
    assert per_nb["05_mcl"] == ["initialize_particles_uniform", "estimate_pose", "mcl_step",
                                "mcl_step_weighted", "augmented_mcl_update",
                                "random_particle_count", "inject_random_particles"]
    kinds = {c.kind for f in CONTRACT.functions for c in f.checks}
    assert kinds == {"exact", "edge", "invariant", "statistical"}


def test_contract_refuses_inconsistent_points():
    """Is a function whose points differ from the sum of its checks refused?"""
    raw = json.loads(json.dumps(CONTRACT.raw))
    raw["functions"][0]["points"] += 1
    with pytest.raises(ValueError, match="differ from the sum"):
        parse_contract(raw)


def test_fixtures_match_the_reference(tmp_path):
    """Do the stored known outputs equal a fresh build from labkit's reference?"""
    missing: list[str] = []
    build_fixtures(tmp_path, missing=missing)
    assert set(missing) == {f.name for f in CONTRACT.functions} - set(AVAILABLE)
    fresh, stored = load_known(tmp_path), load_known(FIXTURES_DIR)
    assert set(fresh) == {k for k in stored if k[0] in AVAILABLE}
    for key, arrays in fresh.items():
        assert len(arrays) == len(stored[key]), key
        for a, b in zip(arrays, stored[key], strict=True):
            assert a.dtype == b.dtype, key
            assert a.shape == b.shape, key
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-14, err_msg=str(key))
    manifest = json.loads((FIXTURES_DIR / "manifest.json").read_text())
    assert set(manifest["files"]) == {p.name for p in FIXTURES_DIR.glob("*.npz")}


def test_public_cases_match_the_reference(tmp_path):
    """Do the public cases shipped in labkit/checks equal a fresh build?

    Floats to within a few ulp, as the known outputs: numpy's SIMD paths
    (``exp``, ``log``, ...) round in the last bit differently on other CPUs.
    """
    path = tmp_path / "public_cases.json"
    build_public(path, missing=[])
    assert json.loads(path.read_text()) == json.loads(PUBLIC_PATH.read_text())
    with np.load(path.with_suffix(".npz")) as a, np.load(PUBLIC_PATH.with_suffix(".npz")) as b:
        assert a.files == b.files
        for k in a.files:
            assert a[k].dtype == b[k].dtype, k
            if a[k].dtype.kind in "fc":
                np.testing.assert_allclose(a[k], b[k], rtol=1e-13, atol=1e-14, err_msg=k)
            else:
                np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("name", AVAILABLE)
def test_reference_passes_every_check(name):
    """Does labkit's reference earn every point of its own checks?"""
    result = score_in_process(name, _ref(name))
    lost = [c.message for c in result.checks if not c.passed]
    assert not lost
    assert result.points == CONTRACT.function(name).points


# --------------------------------------------------------------------------- planted bugs


def _lost(name: str, func) -> dict[str, str]:
    return {c.id: c.message for c in score_in_process(name, func).checks if not c.passed}


def test_se2_exp_bugs_lose_the_right_checks():
    """Do a naive division by omega and an unwrapped heading lose their own checks?"""
    def naive(xi):
        xi = np.asarray(xi, float)
        w = xi[..., 2]
        with np.errstate(all="ignore"):
            a, b = np.sin(w) / w, (1 - np.cos(w)) / w
        return np.stack([a * xi[..., 0] - b * xi[..., 1], b * xi[..., 0] + a * xi[..., 1], w], -1)

    lost = _lost("se2_exp", naive)
    assert "straight_line" in lost
    assert "NaN where a number was expected" in lost["straight_line"]
    assert "heading_wrapped" in lost
    assert "not wrapped" in lost["heading_wrapped"]
    assert "random_twists" not in lost
    assert "large_rotation" not in lost


def test_compose_bug_loses_points():
    """Does composing in the wrong frame (b's rotation) lose the exact checks?"""
    def wrong_frame(a, b):
        return _ref("se2_compose")(b, a)

    lost = _lost("se2_compose", wrong_frame)
    assert {"random_pairs", "order"} <= set(lost)
    assert "se2_compose [order]" in lost["order"]
    assert "largest difference" in lost["order"]


def test_sampler_bugs_fail_the_moment_test():
    """Do shared noise, noise on the pose, and cov taken as std fail the statistical check?"""
    from labkit.geometry import se2_compose, se2_exp

    def shared(poses, twist, dt, cov, rng):
        dv = rng.multivariate_normal(np.zeros(3), cov)  # one sample for everyone
        return se2_compose(poses, se2_exp(dt * (np.asarray(twist) + dv)))

    def on_pose(poses, twist, dt, cov, rng):
        moved = se2_compose(poses, se2_exp(dt * np.asarray(twist)))
        return moved + rng.multivariate_normal(np.zeros(3), cov, size=len(poses)) * dt

    def std_for_cov(poses, twist, dt, cov, rng):
        dv = rng.standard_normal((len(poses), 3)) * np.diag(cov)
        return se2_compose(poses, se2_exp(dt * (np.asarray(twist) + dv)))

    for bug, symptom in ((shared, "mean"), (on_pose, "covariance"), (std_for_cov, "covariance")):
        msg = _lost("sample_motion_model_velocity", bug)["moments"]
        assert symptom in msg, msg


def test_statistical_checks_pass_with_other_seeds():
    """Does the reference pass the statistical checks for 10 other seeds each?"""
    stat = {f.name: tuple(c.id for c in f.checks if c.kind == "statistical")
            for f in CONTRACT.functions if f.name in AVAILABLE}
    for name, ids in stat.items():
        for k in range(1, 11):
            result = score_in_process(name, _ref(name), seed_offset=1000 * k,
                                      only=tuple(i for i in ids
                                                 if not load_all()[(name, i)].store))
            assert all(c.passed for c in result.checks), (name, k, result.checks)


def test_bresenham_bugs():
    """Do an off-by-one (end excluded) and swapped axes lose points on bresenham?"""
    ref = _ref("bresenham")

    def exclusive(r0, c0, r1, c1):
        return ref(r0, c0, r1, c1)[:-1]

    def swapped(r0, c0, r1, c1):
        return ref(c0, r0, c1, r1)

    assert {"octants", "digital_line"} <= set(_lost("bresenham", exclusive))
    assert "octants" in _lost("bresenham", swapped)


def test_bresenham_exact_lines_have_no_ties():
    """Would a Bresenham breaking ties the other way draw the same 'octants' lines?"""
    from autograder.cases.mapping import _NO_TIE

    for r0, c0, r1, c1 in _NO_TIE:
        n = max(abs(r1 - r0), abs(c1 - c0))
        t = np.arange(n + 1) / n
        frac = np.abs(np.concatenate([(r1 - r0) * t, (c1 - c0) * t]) % 1.0 - 0.5)
        assert np.all(frac > 1e-9), (r0, c0, r1, c1)


def test_resampling_bugs():
    """Do a resampler off by one and one that ignores the rng lose the right checks?"""
    ref_m = _ref("multinomial_resample")

    def off_by_one(w, u):
        return np.minimum(ref_m(w, u) + 1, len(w) - 1)

    assert {"sorted_u", "unsorted_u"} <= set(_lost("multinomial_resample", off_by_one))

    def global_rng(w, rng, method="systematic"):
        return _ref("resample")(w, np.random.default_rng(), method)

    lost = _lost("resample", global_rng)
    assert set(lost) == {"seeded"}, lost


def test_underflow_bug():
    """Does normalising without subtracting the maximum lose the underflow check?"""
    def naive(log_w):
        w = np.exp(np.asarray(log_w, float))
        with np.errstate(all="ignore"):
            return w / w.sum()

    lost = _lost("normalize_log_weights", naive)
    assert "underflow" in lost
    assert "all_minus_inf" in lost
    assert "values" not in lost


def test_secretly_systematic_multinomial_loses_the_spread_check():
    """Does method='multinomial' done with one systematic comb lose 'spread_multinomial' only?"""
    ref = _ref("resample")

    def comb(w, rng, method="systematic"):
        return ref(w, rng, "systematic")

    lost = _lost("resample", comb)
    assert set(lost) == {"spread_multinomial", "unknown_method"}, lost
    assert "vary far less than multinomial draws" in lost["spread_multinomial"]


def test_spread_floor_is_below_multinomial_and_above_systematic():
    """Is the spread floor well below multinomial spreads and its mean the sample mean?"""
    from autograder.cases._util import upper_spread, upper_spread_floor
    from autograder.cases.resampling import _spread_weights

    w = _spread_weights()
    n = len(w)
    floor, mean = upper_spread_floor(n, w, 1e-7)
    rng = np.random.default_rng(7)
    spreads = np.array([upper_spread(rng.multinomial(n, w), n, w) for _ in range(2000)])
    assert abs(spreads.mean() - mean) < 4 * spreads.std() / np.sqrt(len(spreads))
    assert floor < spreads.min()
    assert floor > 0.4 * mean  # a low-variance resampler (spread 0) is far below it
    assert upper_spread(np.round(n * w), n, w) < 1e-9


# --------------------------------------------------------------------------- held-out kinds


def test_a_small_resampling_bias_shows_over_many_draws_only():
    """Does a 5 % bias in multinomial uniforms pass one draw's binomial bounds, not 'unbiased'?"""
    ref = _ref("resample")

    def biased(w, rng, method="systematic"):
        if method != "multinomial":
            return ref(w, rng, method)
        w = np.asarray(w, dtype=float)
        c = np.cumsum(w) / np.sum(w)
        u = rng.random(len(w)) ** 1.05
        return np.minimum(np.searchsorted(c, u, side="right"), len(w) - 1)

    lost = _lost("resample", biased)
    assert set(lost) == {"unbiased"}, lost
    assert "method 'multinomial' is biased" in lost["unbiased"]


def test_a_biased_systematic_comb_loses_unbiased():
    """Does systematic resampling with u0 from [0, 0.1) lose 'unbiased' (floor/ceil holds)?"""
    ref_sys = _ref("systematic_resample")
    ref = _ref("resample")

    def half_comb(w, rng, method="systematic"):
        if method != "systematic":
            return ref(w, rng, method)
        return ref_sys(w, 0.1 * rng.random())

    lost = _lost("resample", half_comb)
    assert "unbiased" in lost
    assert "method 'systematic' is biased" in lost["unbiased"]
    assert "systematic_default" not in lost


@pytest.mark.parametrize("name", ["sample_motion_model_velocity", "resample",
                                  "initialize_particles_uniform", "mcl_step"])
def test_generator_checks_catch_global_state_and_fixed_seeds(name):
    """Do numpy's global state and a fixed seed each lose a stochastic function's 'seeded'?"""
    ref = _ref(name)

    def global_state(*args, **kwargs):
        args = [np.random.default_rng(np.random.randint(2**31))  # noqa: NPY002
                if isinstance(a, np.random.Generator) else a for a in args]
        return ref(*args, **kwargs)

    def fixed_seed(*args, **kwargs):
        args = [np.random.default_rng(3) if isinstance(a, np.random.Generator) else a
                for a in args]
        return ref(*args, **kwargs)

    assert "same seed gave different" in _lost(name, global_state)["seeded"]
    assert "different seeds gave the same" in _lost(name, fixed_seed)["seeded"]
