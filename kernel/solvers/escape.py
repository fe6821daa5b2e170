"""Leaving a saddle that the Newton model sees as a minimum: the step extrapolated along itself.

The model of ``newton_step`` makes the negative curvature of near dipole pairs positive pair by
pair (``near_pair_corrections``). Where the structure's own unstable mode is collective and
weak (a pair at 2.2 sigma, 37 degrees off the field, coupled through its springs to the rest:
random N = 1024, Y = 300 Pa, 100 MV/m, seed 4), the corrected model's curvature along that
mode is about 90 times the true one (-0.08 chi against +8 chi), so each Newton step moves the
structure away from the saddle by about 1 % of its distance: measured, the largest force grew
by a factor 1.0115 per step, from 2e-15 N to 4e-12 N in 680 steps, before the pair snapped and
the relaxation converged (and, in fig6-strong, before the line search lost the energy decrease
in the jumps of the real-space cut-off and the relaxation ended "line search failed").

The accepted step d (from x to x_n) measures the true curvature along itself from the forces:
the growth of the force along it, rate = (F_n - F).d / F.d, is -kappa / k_model (kappa the
true curvature, k_model = F.d / |d|^2 the model's). With 0 < rate < ESCAPE_RATE the step is a
slow escape; the one-dimensional saddle-free Newton step along d (force over |kappa|) is d / rate,
so x_n is moved on by (1 / rate - 1) d, clipped like every step (``steps.step_factors``: at most
max_step, no gap closed below half or below the core's hold) with the active pairs kept at their
distances, and halved until the energy decreases (``newton._decreases``, the second pass with
the forces' trapezoid). A step with rate <= 0 (the force along it falls: a minimum's basin) is
never touched, so a relaxation that does not meet a slow escape runs as before.
"""
from __future__ import annotations

import numpy as np

from kernel.space import minimum_image, wrap
from kernel.spring_laws import BondOverstretched

from .active import project
from .hessian import near_pairs
from .steps import resolution, step_factors

__all__ = ["ESCAPE_RATE", "ESCAPE_STEPS", "escape_rate", "slow_escape", "extrapolate"]

ESCAPE_RATE = 0.25
"""Largest growth per step of the force along the step that counts as a slow escape: a saddle-
free Newton step along an exact model doubles the distance from the saddle (rate 1); below a
quarter of that the model overestimates the curvature at least fourfold."""


ESCAPE_STEPS = 20
"""Consecutive slow-escape steps after which the steps are extrapolated: an escape that the
Newton model finishes within this many steps runs as it did without ``extrapolate`` (which
contact minimum a collapse reaches depends on its path; measured on fig6-strong BCC 250 MV/m,
Y = 300 Pa: extrapolating every slow step from the first ended at -10.76 % with 714 pairs
instead of -9.81 % with 743, random seed 3 at +0.14 % instead of -0.06 %); the stall of seed
4 at 100 MV/m was a slow escape of about 700 steps."""


def slow_escape(x, box, f, found) -> bool:
    """Whether the accepted step ``found`` (x_n, e_n, F_n, aux, s) from x (wrapped) [m] with
    forces f [N] left a saddle slowly: 0 < escape_rate < ESCAPE_RATE."""
    rate = escape_rate(f, found[2], minimum_image(found[0] - x, box))
    return 0.0 < rate < ESCAPE_RATE


def escape_rate(f, fn, moved) -> float:
    """(F_n - F).d / F.d for the step d = ``moved`` (N, 3) [m] (module docstring); NaN if F.d
    <= 0."""
    slope = float(np.sum(f * moved))
    return float(np.sum((fn - f) * moved)) / slope if slope > 0.0 else float("nan")


def extrapolate(force_fn, shift_fn, model, box, act, x, found, f, max_step, r_near, accept):
    """(found, force calls): ``found`` = (x_n, e_n, F_n, aux_n, s) of an accepted step from x
    moved on along the step when that was a slow escape (module docstring); ``accept(e_n, e_t,
    F_n, F_t, moved, s)`` is the line search's test."""
    xn, en, fn, _, s = found
    moved = minimum_image(xn - x, box)
    rate = escape_rate(f, fn, moved)
    if not 0.0 < rate < ESCAPE_RATE:
        return found, 0
    xn = wrap(xn, box)
    ext = (1.0 / rate - 1.0) * moved
    near = near_pairs(xn, box, r_near)
    ext = ext * float(np.min(step_factors(model, xn, box, ext, act, near, max_step)))
    tiny = resolution(box)
    if act.m:
        d = minimum_image(xn[act.pairs[:, 0]] - xn[act.pairs[:, 1]], box)
        held = np.sqrt(np.sum(d * d, axis=1))
    calls = 0
    while float(np.sqrt(np.max(np.sum(ext * ext, axis=1)))) > float(
            np.sqrt(np.max(np.sum(moved * moved, axis=1)))):
        xt = xn + ext
        if act.m:
            xt = project(xt, box, act, held, tiny)
        step = xt - xn
        xt = shift_fn(xt)
        try:
            et, ft, auxt = force_fn(xt)
        except BondOverstretched:      # a finitely extensible bond past its contour length
            ext = 0.5 * ext
            continue
        calls += 1
        if float(np.sum(fn * step)) > 0.0 and accept(en, et, fn, ft, step, 1.0):
            return (xt, et, ft, auxt, s), calls
        ext = 0.5 * ext
    return found, calls
