"""Hidden cases of notebook 01_motion."""

from __future__ import annotations

import functools

import numpy as np

from autograder.cases import Call, Context, case, gen
from autograder.cases._util import (
    ALPHA,
    compose,
    gaussian_noise_verdict,
    inverse,
    log,
    pose_error,
    rng_calls,
    uses_its_rng,
    wrap,
)
from labkit.checks._compare import Verdict
from labkit.checks.spec import rng

# --------------------------------------------------------------------------- helpers


def _poses(seed: int, n: int, spread: float = 3.0) -> np.ndarray:
    g = gen(seed)
    p = g.uniform(-spread, spread, (n, 3))
    p[:, 2] = g.uniform(-np.pi, np.pi, n)
    return p


def _identity_verdict(ctx: Context, what: str) -> Verdict:
    err = pose_error(compose(ctx.outputs[0], ctx.outputs[1]), np.zeros(3))
    atol = float(ctx.tolerance.get("atol", 1e-9))
    if err <= atol:
        return Verdict(True)
    return Verdict(False, f"{what} is off the identity by {err:.3g} (tolerance {atol:.0e})")


def _wrapped_verdict(ctx: Context) -> Verdict:
    """Headings in [-pi, pi), and (when known outputs exist) right modulo 2 pi."""
    for out, exp in zip(ctx.outputs, ctx.expected, strict=False):
        if out.shape != exp.shape:
            return Verdict(False, f"returned shape {out.shape}, expected shape {exp.shape}")
        err = pose_error(out, exp)
        if not err <= 1e-6:
            return Verdict(False, f"poses are off by {err:.3g} (headings compared modulo 2 pi)")
    theta = np.concatenate([o[..., 2].ravel() for o in ctx.outputs])
    bad = ~((theta >= -np.pi - 1e-12) & (theta <= np.pi + 1e-12))
    if not np.any(bad):
        return Verdict(True)
    worst = float(np.max(np.abs(theta)))
    return Verdict(False, f"{int(bad.sum())} heading(s) not wrapped to [-pi, pi); |theta| up "
                          f"to {worst:.3g}")


# --------------------------------------------------------------------------- se2_exp


@case("se2_exp", "random_twists")
def _exp_random() -> list[Call]:
    g = gen(101)
    xi = g.normal(0.0, 1.0, (20, 3))
    xi[:, 2] = g.uniform(-3.0, 3.0, 20)
    return [Call((xi,))]


@case("se2_exp", "straight_line")
def _exp_straight() -> list[Call]:
    xi = np.array([[0.7, 0.0, 0.0], [0.5, -0.2, 0.0], [1.3, 0.1, 1e-9], [-0.4, 0.3, -1e-7],
                   [2.0, 0.0, 1e-5]])
    return [Call((xi,))]


@case("se2_exp", "large_rotation")
def _exp_large() -> list[Call]:
    many = np.array([[0.5, 0.2, 40.0], [0.1, -0.3, -123.4], [0.0, 1.0, 1000.0]])  # many turns
    return [Call((np.array([[1.0, 0.5, 4.0], [0.3, 0.0, -5.5], [0.2, 0.1, 2 * np.pi + 0.3]]),)),
            Call((many,))]


@case("se2_exp", "heading_wrapped", score=_wrapped_verdict)
def _exp_wrapped() -> list[Call]:
    return [Call((np.array([[1.0, 0.0, 3.5], [0.0, 1.0, -4.0], [0.5, 0.5, 7.0], [0.2, 0.1, 40.0],
                            [0.3, 0.0, -100.5]]),))]


@case("se2_exp", "batch_shape")
def _exp_batch() -> list[Call]:
    g = gen(102)
    return [Call((g.normal(0.0, 0.8, (2, 4, 3)),))]


def _exp_inverse_score(ctx: Context) -> Verdict:
    """Exp(xi) Exp(-xi) = identity, and |translation of Exp(xi)| = |v| |sinc(omega / 2)|."""
    xi = ctx.calls[0].args[0]
    out = ctx.outputs[0]
    for o in ctx.outputs:
        if o.shape != xi.shape:
            return Verdict(False, f"returned shape {o.shape} for twists of shape {xi.shape}")
    half = xi[:, 2] / 2
    length = np.hypot(xi[:, 0], xi[:, 1]) * np.abs(np.sinc(half / np.pi))
    err = float(np.max(np.abs(np.hypot(out[:, 0], out[:, 1]) - length)))
    if not err <= 1e-9:
        return Verdict(False, f"the distance travelled, |v| |sin(omega/2) / (omega/2)|, is off "
                              f"by up to {err:.3g}")
    return _identity_verdict(ctx, "Exp(xi) . Exp(-xi)")


@case("se2_exp", "inverse", store=False, score=_exp_inverse_score)
def _exp_inverse() -> list[Call]:
    xi = gen(103).normal(0.0, 1.0, (15, 3))
    return [Call((xi,)), Call((-xi,))]


# --------------------------------------------------------------------------- se2_compose


@case("se2_compose", "random_pairs")
def _compose_random() -> list[Call]:
    return [Call((_poses(201, 20), _poses(202, 20)))]


@case("se2_compose", "broadcast")
def _compose_broadcast() -> list[Call]:
    return [Call((_poses(203, 7), np.array([0.3, -0.2, 0.9]))),
            Call((np.array([1.0, 2.0, -2.5]), _poses(204, 5)))]


@case("se2_compose", "heading_wrapped", score=_wrapped_verdict)
def _compose_wrapped() -> list[Call]:
    a = np.array([[0.0, 0.0, 3.0], [1.0, 1.0, -3.0], [0.0, 0.0, 2.0], [0.5, -1.0, 20.0]])
    b = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, -0.5], [0.0, 0.0, 2.0], [0.3, 0.4, -31.0]])
    return [Call((a, b))]


def _compose_inverse_score(ctx: Context) -> Verdict:
    """``a . a^-1`` is the identity and the identity is neutral: ``0 . a = a``."""
    a = ctx.calls[0].args[0]
    atol = float(ctx.tolerance.get("atol", 1e-9))
    for o in ctx.outputs:
        if o.shape != a.shape:
            return Verdict(False, f"returned shape {o.shape} for poses of shape {a.shape}")
    err = pose_error(ctx.outputs[0], np.zeros_like(a))
    if not err <= atol:
        return Verdict(False, f"a . a^-1 is off the identity by {err:.3g} (tolerance {atol:.0e})")
    err = pose_error(ctx.outputs[1], a)
    if not err <= atol:
        return Verdict(False, f"identity . a differs from a by {err:.3g} (tolerance {atol:.0e})")
    return Verdict(True)


@case("se2_compose", "inverse", store=False, score=_compose_inverse_score)
def _compose_inverse() -> list[Call]:
    a = _poses(205, 12)
    return [Call((a, inverse(a))), Call((np.zeros_like(a), a))]


@case("se2_compose", "order")
def _compose_order() -> list[Call]:
    a, b = np.array([1.0, 0.0, np.pi / 2]), np.array([2.0, 1.0, 0.3])
    return [Call((a, b)), Call((b, a))]


# --------------------------------------------------------------------------- propagate


@case("propagate", "random")
def _prop_random() -> list[Call]:
    g = gen(301)
    tw = np.column_stack([g.uniform(-0.5, 0.5, 10), g.normal(0, 0.05, 10), g.uniform(-2, 2, 10)])
    return [Call((_poses(302, 10), tw, 0.7)), Call((_poses(307, 10), tw, 40.0))]  # many turns


@case("propagate", "t_zero")
def _prop_t_zero() -> list[Call]:
    x0, tw = _poses(303, 5), np.array([0.4, 0.0, 1.2])
    return [Call((x0, tw, 0.0)), Call((x0, tw, 0.01))]


@case("propagate", "straight")
def _prop_straight() -> list[Call]:
    return [Call((_poses(304, 6), np.array([0.3, 0.0, 0.0]), 2.0))]


@case("propagate", "broadcast")
def _prop_broadcast() -> list[Call]:
    return [Call((_poses(305, 8), np.array([0.25, 0.0, -0.6]), 1.5))]


def _chord(twist: np.ndarray, t: float) -> float:
    """Distance travelled in a straight line by ``Exp(t twist)``: ``t |v| |sinc(omega t / 2)|``."""
    return float(t * np.hypot(twist[0], twist[1]) * abs(np.sinc(twist[2] * t / 2 / np.pi)))


def _semigroup_score(ctx: Context) -> Verdict:
    x0, tw, t = ctx.calls[1].args
    for out in ctx.outputs:
        if out.shape != x0.shape:
            return Verdict(False, f"returned shape {out.shape} for start poses of shape "
                                  f"{x0.shape}")
    err = pose_error(ctx.outputs[0], ctx.outputs[1])
    atol = float(ctx.tolerance.get("atol", 1e-9))
    if not err <= atol:
        return Verdict(False, f"propagate(propagate(x0, u, t1), u, t2) differs from propagate(x0, "
                              f"u, t1 + t2) by {err:.3g}")
    moved = np.hypot(*(ctx.outputs[1][:, :2] - x0[:, :2]).T)
    off = float(np.max(np.abs(moved - _chord(tw, t))))
    if not off <= atol:
        return Verdict(False, f"the distance from x0 differs from t |v| |sin(omega t/2) / "
                              f"(omega t/2)| by up to {off:.3g}")
    return Verdict(True)


@case("propagate", "semigroup", store=False, score=_semigroup_score)
def _prop_semigroup() -> list[Call]:
    x0, tw = _poses(306, 6), np.array([0.4, 0.05, 0.9])
    from labkit.motion import propagate  # trusted: only the intermediate input is built here

    mid = propagate(x0, tw, 0.8)
    return [Call((mid, tw, 1.1)), Call((x0, tw, 1.9))]


# ------------------------------------------------------------------ sample_motion_model_velocity

_COV = np.array([[0.010, 0.002, 0.001], [0.002, 0.004, 0.0005], [0.001, 0.0005, 0.020]])
_TWIST = np.array([0.4, 0.05, 0.8])
_DT = 0.5
_N_STAT = 20000


def _moments_score(ctx: Context) -> Verdict:
    x0 = ctx.calls[0].args[0]
    out = ctx.outputs[0]
    if out.shape != x0.shape:
        return Verdict(False, f"returned shape {out.shape}, expected {x0.shape}")
    dv = log(compose(inverse(x0), out)) / _DT - _TWIST
    if not np.all(np.isfinite(dv)):
        return Verdict(False, "samples contain NaN or inf")
    return gaussian_noise_verdict(dv, _COV, ALPHA)


@case("sample_motion_model_velocity", "moments", store=False, score=_moments_score)
def _smmv_moments() -> list[Call]:
    return [Call((_poses(401, _N_STAT), _TWIST, _DT, _COV, rng(4242)))]


@case("sample_motion_model_velocity", "seeded", store=False,
      score=functools.partial(uses_its_rng, what="samples"))
def _smmv_seeded() -> list[Call]:
    return rng_calls((_poses(402, 50), _TWIST, _DT, _COV), seed=7)


@case("sample_motion_model_velocity", "noise_free_limit")
def _smmv_limit() -> list[Call]:
    return [Call((_poses(403, 10), np.array([0.3, 0.0, -0.7]), 1.2, 1e-16 * np.eye(3), rng(1)))]


@case("sample_motion_model_velocity", "dt_zero")
def _smmv_dt_zero() -> list[Call]:
    p = _poses(404, 10)
    return [Call((p, _TWIST, 0.0, _COV, rng(2))),
            Call((p, _TWIST, 0.01, 1e-16 * np.eye(3), rng(5)))]


@case("sample_motion_model_velocity", "single_particle")
def _smmv_single() -> list[Call]:
    return [Call((np.array([[1.0, -1.0, 0.5]]), _TWIST, 0.2, 1e-16 * np.eye(3), rng(3)))]


_TURN = np.array([0.2, 0.0, 4.0])  # turns the heading by dt omega = 2 rad


def _sampled_headings(ctx: Context) -> Verdict:
    """Headings in [-pi, pi), each within 1 rad (14 sd of its noise) of the noise-free heading."""
    bad = _wrapped_verdict(ctx)
    if not bad.ok:
        return bad
    for call, out in zip(ctx.calls, ctx.outputs, strict=True):
        x0, tw, dt = call.args[0], call.args[1], call.args[2]
        if out.shape != x0.shape:
            return Verdict(False, f"returned shape {out.shape}, expected {x0.shape}")
        off = np.abs(wrap(out[:, 2] - (x0[:, 2] + dt * tw[2])))
        if not np.all(off < 1.0):
            return Verdict(False, f"headings are not turned by dt omega (off by up to "
                                  f"{float(np.max(off)):.3g} rad)")
    return Verdict(True)


@case("sample_motion_model_velocity", "heading_wrapped", store=False, score=_sampled_headings)
def _smmv_wrapped() -> list[Call]:
    p = np.tile([0.0, 0.0, 3.0], (200, 1))
    many = np.tile([0.0, 0.0, 3.0 + 20 * np.pi], (200, 1))  # a heading of many turns
    return [Call((p, _TURN, 0.5, _COV, rng(4))), Call((many, _TURN, 0.5, _COV, rng(6)))]


# --------------------------------------------------------------------------- wheel_speeds_to_twist


@case("wheel_speeds_to_twist", "random")
def _wheels_random() -> list[Call]:
    g = gen(501)
    return [Call((g.uniform(-6, 6, 12), g.uniform(-6, 6, 12)))]


@case("wheel_speeds_to_twist", "geometry")
def _wheels_geometry() -> list[Call]:
    g = gen(502)
    wl, wr = g.uniform(-4, 4, 6), g.uniform(-4, 4, 6)
    return [Call((wl, wr), {"wheel_radius": 0.05, "wheel_separation": 0.3}),
            Call((wl, wr, 0.1, 0.5))]


@case("wheel_speeds_to_twist", "straight")
def _wheels_straight() -> list[Call]:
    return [Call((np.array([3.0, -2.0]), np.array([3.0, -2.0])))]


@case("wheel_speeds_to_twist", "spin")
def _wheels_spin() -> list[Call]:
    return [Call((np.array([-2.5, 1.0]), np.array([2.5, -1.0])))]


@case("wheel_speeds_to_twist", "scalar")
def _wheels_scalar() -> list[Call]:
    return [Call((1.5, 4.0))]
