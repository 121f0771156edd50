"""Hidden cases of notebook 03_mapping."""

from __future__ import annotations

import numpy as np

from autograder.cases import Call, Context, case, gen
from labkit.checks._compare import Verdict
from labkit.checks.spec import ism

# --------------------------------------------------------------------------- logit, inverse_logit


@case("logit", "values")
def _logit_values() -> list[Call]:
    return [Call((np.array([0.01, 0.2, 0.5, 0.65, 0.9, 0.999]),)),
            Call((gen(701).uniform(0.001, 0.999, (3, 4)),))]


@case("logit", "certain")
def _logit_certain() -> list[Call]:
    return [Call((np.array([0.0, 1.0, 0.5]),))]


def _logit_roundtrip(ctx: Context) -> Verdict:
    p = np.asarray(ctx.calls[0].args[0])
    lo = ctx.outputs[0]
    if lo.shape != p.shape:
        return Verdict(False, f"returned shape {lo.shape} for input shape {p.shape}")
    back = 1.0 / (1.0 + np.exp(-lo))
    err = float(np.max(np.abs(back - p)))
    if err <= 1e-12:
        return Verdict(True)
    return Verdict(False, f"1 / (1 + exp(-logit(p))) differs from p by up to {err:.3g}")


@case("logit", "roundtrip", store=False, score=_logit_roundtrip)
def _logit_rt() -> list[Call]:
    return [Call((np.linspace(0.02, 0.98, 49),))]


@case("inverse_logit", "values")
def _ilogit_values() -> list[Call]:
    return [Call((np.array([-5.0, -0.847, 0.0, 0.405, 2.0, 9.0]),)),
            Call((gen(702).normal(0, 3, (2, 5)),))]


@case("inverse_logit", "extreme")
def _ilogit_extreme() -> list[Call]:
    return [Call((np.array([-800.0, -40.0, 40.0, 800.0, -np.inf, np.inf]),))]


def _ilogit_monotone(ctx: Context) -> Verdict:
    p = ctx.outputs[0]
    if p.shape != (401,):
        return Verdict(False, f"returned shape {p.shape} for 401 log-odds")
    if not np.all(np.isfinite(p)) or np.any(p < 0) or np.any(p > 1):
        return Verdict(False, "probabilities outside [0, 1] (or NaN)")
    if not np.all(np.diff(p) > 0):
        return Verdict(False, "not increasing in the log-odds (strictly, for |l| <= 20)")
    sym = float(np.max(np.abs(p + p[::-1] - 1.0)))
    if sym > 1e-12:
        return Verdict(False, f"p(l) + p(-l) differs from 1 by {sym:.3g}")
    return Verdict(True)


@case("inverse_logit", "monotone", store=False, score=_ilogit_monotone)
def _ilogit_mono() -> list[Call]:
    return [Call((np.linspace(-20.0, 20.0, 401),))]


# --------------------------------------------------------------------------- world_to_cell


@case("world_to_cell", "values")
def _w2c_values() -> list[Call]:
    g = gen(711)
    return [Call((g.uniform(0.0, 5.0, (10, 2)), np.zeros(3), 0.1))]


@case("world_to_cell", "negative")
def _w2c_negative() -> list[Call]:
    pts = np.array([[-0.01, 0.33], [0.26, -0.04], [-1.23, -0.77], [-0.1 + 1e-9, 0.0]])
    # exactly on cell edges (binary fractions): a point on an edge is in the cell it starts
    edges = np.array([[0.75, -0.5], [-0.25, 1.0], [0.0, -0.75], [-1.0, 0.25]])
    return [Call((pts, np.zeros(3), 0.1)), Call((edges, np.zeros(3), 0.25))]


@case("world_to_cell", "origin")
def _w2c_origin() -> list[Call]:
    g = gen(712)
    return [Call((g.uniform(-10, 0, (8, 2)), np.array([-10.0, -10.0, 0.0]), 0.05)),
            Call((g.uniform(0, 3, (8, 2)), np.array([0.5, -1.5, 0.0]), 0.25))]


@case("world_to_cell", "batch_shape")
def _w2c_batch() -> list[Call]:
    return [Call((gen(713).uniform(-2, 2, (3, 4, 2)), np.array([-2.0, -2.0, 0.0]), 0.1))]


@case("world_to_cell", "rotated_origin")
def _w2c_rotated() -> list[Call]:
    return [Call((gen(714).uniform(-2, 2, (8, 2)), np.array([0.3, -0.2, 0.5]), 0.1))]


# --------------------------------------------------------------------------- bresenham

# Lines whose every step is far from a rounding tie, so that any correct
# Bresenham (whatever way it breaks ties) draws exactly these cells.
_NO_TIE = [(0, 0, 3, 7), (2, 9, -1, 2), (5, 5, 5, 12), (4, 0, -6, 0), (0, 0, 7, 3),
           (-3, 4, 6, -1), (1, 1, -4, 8), (10, -2, 3, -5), (0, 0, 9, 9), (0, 0, -7, 7)]


@case("bresenham", "octants")
def _bres_octants() -> list[Call]:
    return [Call(line) for line in _NO_TIE]


@case("bresenham", "single_cell")
def _bres_single() -> list[Call]:
    return [Call((3, -4, 3, -4))]


def _random_lines() -> list[tuple[int, int, int, int]]:
    g = gen(721)
    out = []
    for _ in range(40):
        r0, c0, r1, c1 = (int(v) for v in g.integers(-30, 31, 4))
        out.append((r0, c0, r1, c1))
    return out


def _line_verdict(cells: np.ndarray, line: tuple[int, int, int, int]) -> str:
    """Empty string if ``cells`` is a valid digital line for ``line``, else what is wrong."""
    r0, c0, r1, c1 = line
    n = max(abs(r1 - r0), abs(c1 - c0))
    if cells.shape != (n + 1, 2):
        return f"line {line}: {cells.shape[0] if cells.ndim == 2 else '?'} cells, expected {n + 1}"
    if cells.dtype.kind not in "iu":
        return f"line {line}: cells of dtype {cells.dtype}, expected integers"
    if tuple(cells[0]) != (r0, c0) or tuple(cells[-1]) != (r1, c1):
        return f"line {line}: does not start and end at the endpoints (inclusive)"
    if np.any(np.abs(np.diff(cells, axis=0)) > 1):
        return f"line {line}: consecutive cells are not 8-connected"
    if n:
        t = np.arange(n + 1) / n
        ideal = np.column_stack([r0 + t * (r1 - r0), c0 + t * (c1 - c0)])
        off = float(np.max(np.abs(cells - ideal)))
        if off > 0.5 + 1e-9:
            return f"line {line}: a cell is {off:.2f} cells from the straight line (max 0.5)"
    return ""


def _bres_random_score(ctx: Context) -> Verdict:
    for call, out in zip(ctx.calls, ctx.outputs, strict=True):
        problem = _line_verdict(out, call.args)
        if problem:
            return Verdict(False, problem)
    return Verdict(True)


@case("bresenham", "digital_line", store=False, score=_bres_random_score)
def _bres_random() -> list[Call]:
    return [Call(line) for line in _random_lines()]


def _bres_reverse_score(ctx: Context) -> Verdict:
    half = len(ctx.outputs) // 2
    for k in range(half):
        a, b = ctx.outputs[k], ctx.outputs[half + k]
        r0, c0, r1, c1 = ctx.calls[k].args
        if a.ndim != 2 or a.shape[1:] != (2,) or len(a) == 0 or tuple(a[0]) != (r0, c0) \
                or tuple(a[-1]) != (r1, c1):
            return Verdict(False, f"line {ctx.calls[k].args} does not run from its start to its "
                                  "end cell")
        if a.shape != b.shape or not np.array_equal(a[::-1], b):
            return Verdict(False, f"line {ctx.calls[k].args} drawn backwards gives other cells")
    return Verdict(True)


@case("bresenham", "reversible", store=False, score=_bres_reverse_score)
def _bres_reverse() -> list[Call]:
    fwd = [Call(line) for line in _NO_TIE]
    return fwd + [Call((r1, c1, r0, c0)) for r0, c0, r1, c1 in _NO_TIE]


# --------------------------------------------------------------------------- inverse_sensor_model


def _ranges(n: int = 41, r_max: float = 4.0) -> np.ndarray:
    return np.linspace(0.0, r_max, n) + 0.013


@case("inverse_sensor_model", "hit")
def _ism_hit() -> list[Call]:
    return [Call((_ranges(), 1.5, 3.5, ism())), Call((_ranges(), 0.52, 3.5, ism(alpha=0.1)))]


@case("inverse_sensor_model", "max_range")
def _ism_max() -> list[Call]:
    # binary fractions, so that every way of writing the comparisons agrees at the boundaries
    near = np.array([3.0, 3.3125, 3.4375, 3.5, 3.5625, 3.75])
    return [Call((_ranges(), 3.5, 3.5, ism())), Call((_ranges(), np.inf, 3.5, ism())),
            Call((_ranges(), 5.0, 3.5, ism())),
            Call((near, 3.5, 3.5, ism(alpha=0.25))),  # a cell exactly at z_max is cleared
            Call((near, 3.4375, 3.5, ism(alpha=0.25)))]  # a hit within alpha/2 of z_max


@case("inverse_sensor_model", "prior")
def _ism_prior() -> list[Call]:
    p = ism(p_occ=0.8, p_free=0.3, p_prior=0.4, alpha=0.08)
    return [Call((_ranges(), 2.0, 3.5, p)), Call((_ranges(), 3.5, 3.5, p))]


@case("inverse_sensor_model", "thickness")
def _ism_thickness() -> list[Call]:
    r = np.array([0.9, 0.96, 0.974, 0.99, 1.0, 1.02, 1.024, 1.04, 1.2])
    # cells exactly at z - alpha/2 and z + alpha/2 (binary fractions): occupied
    exact = np.array([0.5, 0.875 - 2**-30, 0.875, 1.0, 1.125, 1.125 + 2**-30, 1.25])
    return [Call((r, 1.0, 3.5, ism(alpha=0.05))), Call((exact, 1.0, 3.5, ism(alpha=0.25)))]


# --------------------------------------------------------------------------- update_log_odds


@case("update_log_odds", "values")
def _ulo_values() -> list[Call]:
    g = gen(731)
    return [Call((g.normal(0, 2, (5, 6)), g.choice([-0.405, 0.0, 0.847], (5, 6)), 0.0))]


@case("update_log_odds", "clamped")
def _ulo_clamp() -> list[Call]:
    lp = np.array([9.6, -9.8, 4.0, -3.0])
    return [Call((lp, np.array([0.847, -0.405, 0.847, -0.405]), 0.0)),
            Call((lp, np.array([5.0, -5.0, 5.0, -5.0]), 0.0), {"l_min": -4.0, "l_max": 6.0})]


@case("update_log_odds", "prior")
def _ulo_prior() -> list[Call]:
    g = gen(732)
    return [Call((g.normal(0, 1, 8), g.normal(0, 1, 8), -0.405))]


@case("update_log_odds", "broadcast")
def _ulo_broadcast() -> list[Call]:
    return [Call((gen(733).normal(0, 2, (3, 4)), 0.847, 0.0))]


def _ulo_monotone(ctx: Context) -> Verdict:
    seq = ctx.outputs[0]
    if seq.shape != (200,):
        return Verdict(False, f"returned shape {seq.shape} for 200 cells")
    if not np.all(np.diff(seq) >= -1e-12):
        return Verdict(False, "more prior log-odds gave less posterior log-odds (not monotone)")
    inside = (seq[:-1] > -10.0) & (seq[1:] < 10.0)
    if not (seq[0] == -10.0 and seq[-1] == 10.0 and np.all(np.diff(seq)[inside] > 0)):
        return Verdict(False, "the posterior log-odds do not rise with the prior between the "
                              "limits, or are not clamped at -10 and 10")
    return Verdict(True)


@case("update_log_odds", "monotone", store=False, score=_ulo_monotone)
def _ulo_mono() -> list[Call]:
    return [Call((np.linspace(-15, 15, 200), 0.847, 0.0))]


# --------------------------------------------------------------------------- to_trinary

_L_OCC = float(np.log(0.65 / 0.35))
_L_FREE = float(np.log(0.196 / 0.804))


@case("to_trinary", "values")
def _tri_values() -> list[Call]:
    return [Call((gen(741).normal(0, 3, (6, 7)),))]


@case("to_trinary", "thresholds")
def _tri_thresholds() -> list[Call]:
    lo = np.array([[_L_OCC + 1e-6, _L_OCC - 1e-6, _L_FREE + 1e-6, _L_FREE - 1e-6, 0.0]])
    # exactly at a threshold: logit(0.5) = 0 whichever way it is computed; p > 0.5 and
    # p < 0.5 are strict, so log-odds 0 stay unknown
    at = np.array([[0.0, 0.01, -0.01], [0.0, 1e-9, -1e-9]])
    return [Call((lo,)), Call((at, 0.5, 0.5)), Call((at,), {"occupied_thresh": 0.5,
                                                              "free_thresh": 0.2})]


@case("to_trinary", "custom_thresholds")
def _tri_custom() -> list[Call]:
    lo = np.linspace(-3, 3, 25).reshape(5, 5)
    return [Call((lo, 0.8, 0.3)), Call((lo,), {"occupied_thresh": 0.55, "free_thresh": 0.45})]
