"""Newton relaxation that holds pairs at the stiff core: the relaxation of every quasistatic box.

Each iteration (``newton_step``) solves the Newton model of ``hessian.newton_hessian`` with the
pairs at the core as an active set of distance constraints (``active``): their multipliers are
the forces that balance everything else on them, the model sends each to the gap at which the
core carries that load, and every cluster of touching particles is one block of the
conjugate-gradient preconditioner, so the core's stiffness (10^5-10^6 chi at Y = 300 Pa)
conditions nothing. The dipoles enter the model out to ``hessian.dipole_range`` (at a soft
matrix the dipolar curvature between pairs 3-9 sigma apart is several chi; left out, it turns
the convergence linear with factors ~0.9 per step). H is only the metric: the converged state
is a zero of the full forces, core included.

Step control (``steps.step_factors``): every particle at most ``max_step`` (default 0.2 sigma),
clusters as one body, pairs that are not active never closer than half their gap nor deeper in
the skin than the load the core holds; the pairs of the active set are put back at the
distance the linear step predicts (``active.project``, the second-order correction of turning
pairs). Then the step is halved until the energy decreases (Armijo) or the largest force does;
first the step scaled particle by particle (when it is a descent direction), then the whole
step scaled uniformly, then steepest descent. The halving starts from twice the last accepted fraction (at most 1:
a model that keeps overestimating the step saves its halvings) and ends when the step moves no
particle by more than the rounding of its coordinates. Levenberg-Marquardt shift: from the
last iteration's (``_next_shift``): a quarter after every full step, larger after a cut one.

When every candidate fails, a second pass accepts a step whose energy change integrated from the
forces (trapezoid) decreases by Armijo's amount while the energy itself stays within its noise:
the truncated real-space sum jumps where a pair crosses r_cut (measured: +7.1e-25 J for a move of
1e-15 m of a pair parked 1.2e-16 m inside r_cut, against a decrease of 2.3e-25 J along the step),
which the forces do not see. An accepted step that leaves a saddle slowly (the force along it
grows by less than ``escape.ESCAPE_RATE`` per step) is moved on along itself to the one-
dimensional saddle-free Newton point (``escape``). Both only act where the first pass failed or
the relaxation climbs out of a saddle: random N = 1024, Y = 300 Pa, 100 MV/m, seed 4 (fig6-strong)
stalled at 1.72e-14 N (its largest force error 5.1e-17 N against accuracy 1e-9) after 556 steps;
now 153 steps from the same start (3.1 s CPU; ~2200 with the second pass alone).

Measured on random N = 128, Y = 300 Pa, 250 MV/m, vacuum-box-center at accuracy 1e-5 (the
case that ended "max force 7e-9 N still above 1.6e-16 N after 200 Newton steps" with the
previous Newton, block-Jacobi CG and a shift of the diagonal): 113 iterations (141 force calls)
from the linear warm start to 1e-16 N, 99 pairs held; N = 512: 147 iterations, 367 pairs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kernel.space import wrap
from kernel.spring_laws import BondOverstretched

from .active import hold_gap, project
from .escape import ESCAPE_STEPS, extrapolate, slow_escape
from .hessian import dipole_range, near_pairs
from .newton_step import model_step, saddle_free_correction
from .steps import gap_scale, resolution, step_factors

__all__ = ["NewtonResult", "newton_minimize", "gap_scale", "saddle_free_correction"]

ARMIJO = 1e-4
"""Sufficient decrease of the energy along the step, in units of s F.dx."""

ENERGY_ROUNDING = 1e3
"""A step that lowers the largest force is accepted without an energy decrease only if the
energy rises by no more than its own noise (``_energy_noise``): this many eps times the sum of
|energy terms| (the rounding of a sum over N pair terms and an FFT, sqrt(N) eps ~ 30 eps at
N = 1024, times a margin), or a cut-off crossing (est_force_error r_cut, 6e-22 J at
Y = 300 Pa, 250 MV/m, accuracy 1e-5). Near the minimum the decrease itself is below that
(f^2 / chi ~ 1e-28 J); a step that climbs towards a saddle from afar raises the energy far
above it (1e-18 J for a curvature of -77 chi at 1e-9 m: the displaced BCC saddle of
tests/test_solvers.py, which the largest-force rule alone let the relaxation converge to)."""


@dataclass(frozen=True)
class NewtonResult:
    """positions [m], energy [J], forces [N], aux (Evaluation), max_force [N], n_iter,
    n_force_evals, converged, message; stats: CG iterations, corrected and shifted steps."""

    positions: np.ndarray
    energy: float
    forces: np.ndarray
    aux: Any
    max_force: float
    n_iter: int
    n_force_evals: int
    converged: bool
    message: str
    stats: dict = field(default_factory=dict)


def _fmax(f) -> float:
    return float(np.sqrt(np.max(np.sum(f * f, axis=1))))


def _targets(model, step, cand, s):
    """Distances [m] the active pairs are put at after the step s cand: the linear prediction,
    never closer than the gap of the load the core holds (``active.hold_gap``) nor than the
    pair is now, whichever is smaller (a pair pressed deeper only moves out, by s J cand)."""
    act = step.act
    lin = act.r + s * (act.J @ cand.reshape(-1))
    return np.maximum(lin, np.minimum(act.r, act.contact + hold_gap(model)))


def _energy_noise(aux, e) -> float:
    """The energy's own noise [J]: ENERGY_ROUNDING eps (|U_spring| + |U_el| + |U_core|), or the
    jump of a pair crossing the real-space cut-off, bounded by the RMS force error estimate
    times r_cut, whichever is larger."""
    parts = [getattr(aux, k, None) for k in ("U_spring", "U_el", "U_core")]
    scale = sum(abs(v) for v in parts if v is not None and math.isfinite(v)) or abs(e)
    params = getattr(aux, "params", None)
    cut = (float(getattr(params, "est_force_error", 0.0) or 0.0)
           * float(getattr(params, "r_cut", 0.0) or 0.0))
    return max(ENERGY_ROUNDING * float(np.finfo(float).eps) * scale, cut)


def _decreases(e, en, f, fn, moved, fmax, fmn, slope, s, noise, smooth):
    """Whether a trial point is accepted: Armijo on the energy, or the largest force lower with
    the energy within its noise; with ``smooth`` (the second pass, ``_line_search``) also the
    energy change integrated from the forces (trapezoid, -(F + F_n).moved / 2) decreasing by
    Armijo's amount with the energy within its noise."""
    if not (math.isfinite(en) and math.isfinite(fmn)):
        return False
    if en <= e - ARMIJO * s * slope or (fmn < fmax and en <= e + noise):
        return True
    return smooth and en <= e + noise and (
        -0.5 * float(np.sum((f + fn) * moved)) <= -ARMIJO * s * slope)


def _acceptance(noise):
    """The second pass's test of ``_decreases`` as accept(e, e_n, F, F_n, moved, s) for a step
    taken whole (``escape.extrapolate``)."""
    def accept(e, en, f, fn, moved, s):
        return _decreases(e, en, f, fn, moved, _fmax(f), _fmax(fn), float(np.sum(f * moved)),
                          s, noise, True)
    return accept


def _try(force_fn, shift_fn, x, box, model, step, cand, e, f, fmax, s, noise, smooth=False):
    """Halve s from the given start along cand: ((positions, energy, forces, aux, s) or None,
    force calls)."""
    slope = float(np.sum(f * cand))
    big = float(np.sqrt(np.max(np.sum(cand * cand, axis=1))))
    tiny = resolution(box)
    calls = 0
    while s * big > tiny:
        xn = x + s * cand
        if step.act.m:
            xn = project(xn, box, step.act, _targets(model, step, cand, s), tiny)
        moved = xn - x
        xn = shift_fn(xn)
        try:
            en, fn, auxn = force_fn(xn)
        except BondOverstretched:      # a finitely extensible bond past its contour length
            s *= 0.5
            continue
        calls += 1
        if _decreases(e, en, f, fn, moved, fmax, _fmax(fn), slope, s, noise, smooth):
            return (xn, en, fn, auxn, s), calls
        s *= 0.5
    return None, calls


def _descent(model, x, box, step, f, near, max_step):
    """The steepest-descent candidate: F / (the model's Gershgorin bound, at least lam),
    clipped like the Newton step (``steps.step_factors``)."""
    fc = f - f.mean(axis=0)
    scale = max(step.H.gershgorin(), step.lam, model.chi)
    dx = fc / scale
    return dx * step_factors(model, x, box, dx, step.act, near, max_step)[:, None]


def _line_search(force_fn, shift_fn, x, box, model, step, max_step, near, e, f, fmax, s0,
                 noise):
    """The accepted move (module docstring), halving from s0: (found or None, force calls)."""
    fac = step_factors(model, x, box, step.dx, step.act, near, max_step)
    local = step.dx * fac[:, None]
    cands = [local] if float(np.sum(f * local)) > 0.0 else []
    if float(np.min(fac)) < 1.0 or not cands:
        cands.append(step.dx * float(np.min(fac)))
    cands.append(None)               # the steepest-descent fallback, built if needed
    calls = 0
    for smooth in (False, True):
        for cand in cands:
            start = s0
            if cand is None:
                cand, start = _descent(model, x, box, step, f, near, max_step), 1.0
            found, n = _try(force_fn, shift_fn, x, box, model, step, cand, e, f, fmax, start,
                            noise, smooth)
            calls += n
            if found is not None:
                return found, calls
    return None, calls


def _next_shift(lam, s, chi) -> float:
    """The Levenberg-Marquardt shift [N/m] after a step accepted at the fraction s: a quarter
    after a full step (0 below chi); (the larger of lam and chi) / s after a cut one: the shift
    that would have made the model's step about as long as the accepted one (a mode of
    curvature k << lam moves by g / (k + lam)), so a model that keeps proposing a far move
    along a nearly flat mode is damped along it instead of cut to nothing every step
    (measured: random N = 128 at 25 MV/m, Y = 300 Pa took 4198 steps at s = 1e-11..1e-5
    without it)."""
    if s == 1.0:
        return 0.25 * lam if lam >= 4.0 * chi else 0.0
    return max(lam, chi) / s


def newton_minimize(force_fn, x0, *, model, box, f_tol, max_iter=None, shift_fn=None,
                    max_step=None, cg_rtol=1e-3, stop_fn=None) -> NewtonResult:
    """Minimise the energy of ``force_fn`` (positions -> (energy, forces, aux)) from x0 (N,3) [m]
    at ``box`` until max |F_i| < f_tol [N] (module docstring). max_iter: Newton steps (None: no
    limit of its own; the force function's budget bounds it); max_step [m] per particle and
    iteration (default 0.2 sigma); cg_rtol: relative preconditioned CG residual;
    ``stop_fn(x, aux) -> str | None`` ends it early (converged=False)."""
    max_step = 0.2 * model.sigma if max_step is None else max_step
    shift_fn = (lambda p: p) if shift_fn is None else shift_fn
    x = np.array(x0, float)
    e, f, aux = force_fn(x)
    evals, lam, it, s, slow = 1, 0.0, 0, 1.0, 0
    r_near = dipole_range(model, box)
    stats = {"n_cg": 0, "n_corrected": 0, "n_shifted": 0, "n_core_radial": 0,
             "n_escape": 0, "dipole_range": r_near}

    def result(ok, msg):
        return NewtonResult(x, float(e), f, aux, _fmax(f), it, evals, ok, msg, stats)

    while True:
        fmax = _fmax(f)
        if not (math.isfinite(fmax) and math.isfinite(e)):
            return result(False, f"non-finite energy or force after {it} Newton steps")
        if fmax < f_tol:
            return result(True, f"max force {fmax:.3e} N below {f_tol:.3e} N after {it} "
                                f"Newton steps")
        why = stop_fn(x, aux) if stop_fn is not None else None
        if why:
            return result(False, why)
        if max_iter is not None and it >= max_iter:
            return result(False, f"max force {fmax:.3e} N still above {f_tol:.3e} N after "
                                 f"{max_iter} Newton steps (raise max_relax_steps)")
        near = near_pairs(wrap(x, box), box, r_near)
        step = model_step(model, wrap(x, box), box, f, near, lam, cg_rtol)
        stats["n_cg"] += step.n_cg
        stats["n_corrected"] += step.corrected
        stats["n_shifted"] += step.lam > 0.0
        stats["n_core_radial"] += step.radial == "core"
        found, n_ev = _line_search(force_fn, shift_fn, wrap(x, box), box, model, step,
                                   max_step, near, e, f, fmax, min(1.0, 2.0 * s),
                                   _energy_noise(aux, e))
        evals += n_ev
        if found is None:
            return result(False, f"line search failed after {it} Newton steps (max force "
                                 f"{fmax:.3e} N): no decrease down to steps at the rounding "
                                 f"of the positions")
        slow = slow + 1 if slow_escape(wrap(x, box), box, f, found) else 0
        if slow > ESCAPE_STEPS:
            moved_on, n_ev = extrapolate(force_fn, shift_fn, model, box, step.act,
                                         wrap(x, box), found, f, max_step, r_near,
                                         _acceptance(_energy_noise(aux, e)))
            evals += n_ev
            stats["n_escape"] += moved_on is not found
            found = moved_on
        x, e, f, aux, s = found
        lam = _next_shift(step.lam, s, model.chi)
        it += 1
