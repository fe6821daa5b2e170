"""Temperature-zero quasistatic solver: the box where the relaxed P_z and P_xy balance.

lam is found by Brent's method on g(lam) = P_zz - P_xy of the relaxed state (``relaxed``;
-dE/dlam = V g / lam: the stationary point of the relaxed energy under the stretch). Steps:

1. ``_bracket``: from lam_1 = 1 + g(1)/Y_MD (the elastic part of g has slope -Y_MD at lam = 1)
   secant steps, at least doubling, never past the box where the affinely stretched start
   touches (``path.contact_limits``), until g changes sign;
2. Brent's root in the bracket;
3. ``_saddle_check`` (perfect lattices by default, which are balanced by symmetry even where they
   are a saddle): the lowest curvature of the energy at the balance point; if negative, the
   lattice is displaced along that mode and relaxed.

Outcomes: pairs pulled into the core by a relaxation, or no balance before the structure
touches, give ``clamped``; the saddle gives ``clamped`` (collapse into contact) or ``unstable``
(another structure); kernel errors give ``failed``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from kernel.forcefield import EwaldTuner, Model, pressure_tensor
from kernel.space import minimum_image, wrap

from .budget import Budget, BudgetExceeded, check_count, check_strain_step
from .path import contact_limits, start_point
from .relaxed import AffineOverlap, RelaxedIntoContact, RelaxedPath, RelaxedState
from .result import Recorder, StrainResult, pressure_difference, zero_field_result
from .stability import lowest_curvature, stiffest_frequency

__all__ = ["solve_quasistatic"]


@dataclass
class _Stop:
    """How a solve ends: status, message, lam of the reported box, strain_err [1]."""

    status: str
    message: str
    lam: float
    strain_err: float


@dataclass
class _Bracket:
    lo: float
    hi: float


def _probe(path, frm, cand, limits, strain_tol, lam_start):
    """g at cand; a box whose affine start overlaps moves the contact limit there and the probe
    halves back towards frm. Returns (cand, g) or None at the limit."""
    while True:
        try:
            return cand, path.g(cand)
        except AffineOverlap:
            limits["hi" if cand > frm else "lo"] = cand
            cand = 0.5 * (frm + cand)
            if abs(cand - frm) < max(strain_tol, 1e-3 * abs(cand - lam_start)):
                return None


def _touching(b, lim) -> _Stop:
    return _Stop("clamped", f"no balance of P_z and P_xy before the structure touches (lam -> "
                 f"{lim:.4f}): the dipolar attraction wins over the springs (E beyond the "
                 f"clamping field)", b, np.nan)


def _bracket(path, lam_start, g0, step, limits, strain_tol, max_expansions):
    """A sign change of g around the balance point, searched from lam_start + step: _Bracket,
    or a _Stop when the structure touches first or max_expansions is exceeded. limits: the
    contact limits {"lo", "hi"} of lam (moved when a probe overlaps)."""
    if abs(step) < strain_tol:
        step = math.copysign(strain_tol, step)
    a, ga = lam_start, g0
    pr = _probe(path, a, lam_start + step, limits, strain_tol, lam_start)
    if pr is None:
        return _touching(a, lam_start + step)
    b, gb = pr
    n_exp = 0
    while np.sign(gb) == np.sign(ga):
        # secant extrapolation, at least doubling the step, never past contact
        n_exp += 1
        if n_exp > max_expansions:
            return _Stop("not-converged", f"no sign change of P_z - P_xy found after "
                         f"{max_expansions} bracket expansions", b, abs(b - a))
        d = b - a
        est = b - gb * d / (gb - ga) if gb != ga else math.inf
        if math.isfinite(est) and (est - b) * d > 0:
            nxt = b + math.copysign(max(2.0 * abs(est - b), strain_tol), d)
        else:            # secant points back (non-linear, or softening): double the step
            nxt = b + 2.0 * d
        lim = limits["hi"] if d > 0 else limits["lo"]
        if (nxt - lim) * np.sign(d) >= 0:
            nxt = 0.5 * (b + lim)
            # within 0.1 % of the touching box (or the tolerance): no balance before contact
            if abs(lim - b) < max(strain_tol, 1e-3 * abs(lim - lam_start)):
                return _touching(b, lim)
        pr = _probe(path, b, nxt, limits, strain_tol, lam_start)
        if pr is None:
            return _touching(b, limits["hi"] if d > 0 else limits["lo"])
        a, ga = b, gb
        b, gb = pr
    return _Bracket(*((a, b) if a < b else (b, a)))


def _saddle_check(path, model, root, state: RelaxedState, msg) -> _Stop:
    """Lowest curvature at the balance point: a _Stop "converged" for a minimum (msg with the
    curvature appended); for a saddle the lattice is displaced along the soft mode, relaxed,
    and the _Stop says where it went."""
    box = path.box(root)
    params = path.tuner.params(box)
    ffn = path.rec.force_function(box, params)
    kmin, vec = lowest_curvature(ffn, state.positions, state.ev.forces, model)
    msg += f"; lowest curvature {kmin:.3e} N/m"
    if not kmin < -1e-6 * model.chi:
        return _Stop("converged", msg, root, np.nan)
    amp = 0.05 * model.sigma * math.sqrt(model.n)     # 0.05 sigma per particle (RMS)
    x = state.positions
    res = path.relax(ffn, wrap(x + amp * vec.reshape(-1, 3), box), box)
    ci = res.aux.core_info
    dmax = float(np.max(np.abs(minimum_image(res.positions - x, box))))
    path.states[root] = RelaxedState(res.positions, res.aux,
                                     pressure_difference(pressure_tensor(res.aux, box)), params)
    if ci.n_contacts > 0:
        return _Stop("clamped", msg + f": the lattice is a saddle; displaced along the soft mode "
                     f"it collapses into contact ({ci.n_contacts} pair(s), r_min = "
                     f"{ci.min_distance / model.sigma:.4f} sigma): dipolar clamping", root, np.nan)
    return _Stop("unstable", msg + f": the lattice is a saddle; displaced along the soft mode it "
                 f"relaxes to another structure (max displacement {dmax / model.sigma:.3f} "
                 f"sigma) at this box; strain not re-balanced", root, np.nan)


def _record(rec, path, stop: _Stop, record) -> StrainResult:
    """The StrainResult of the relaxed state at stop.lam."""
    model = rec.model
    x, ev, dp, params = path.state(stop.lam)
    box = path.box(stop.lam)
    det = {"lam": stop.lam, "residual_dP": dp, "f_tol": path.f_tol, "n_fire_steps": path.n_fire,
           "n_boxes": len(path.visited), "n_tunes": path.tuner.n_tunes}
    series = None
    if record:
        arr = np.array([(a, b) for a, b, _ in path.visited])
        series = {"lam": arr[:, 0], "strain": arr[:, 0] - 1.0, "dP": arr[:, 1]}
    status, message = stop.status, stop.message
    if ev.core_info.n_contacts > 0 and status == "converged":
        status = "clamped"
        message = (f"balance found with {ev.core_info.n_contacts} pair(s) held by the core "
                   f"(r_min = {ev.core_info.min_distance / model.sigma:.4f} sigma): dipolar "
                   f"clamping")
    return rec.result(status=status, message=message, strain=stop.lam - 1.0,
                      strain_err=stop.strain_err, P=pressure_tensor(ev, box), ev=ev, params=params,
                      box=box, positions=x, series=series, details=det)


def _solve(path, model, lam_start, strain_tol, max_expansions, stability_check) -> _Stop:
    g0 = path.g(lam_start)
    if g0 == 0.0:
        return _Stop("converged", "P_z = P_xy at the start", lam_start, 0.0)
    # first guess from the elastic slope -Y_MD (exact in the linear regime)
    step = g0 / model.Y_MD
    lo_lam, hi_lam = contact_limits(model)
    step = float(np.clip(step, 0.5 * (lo_lam - lam_start), 0.5 * (hi_lam - lam_start)))
    # strains below the absolute tolerance are still resolved to 0.1 % of themselves
    # (Y = 3 GPa gives strains of 1e-9): the working tolerance is relative there
    strain_tol = min(strain_tol, max(1e-3 * abs(step), 1e-14))
    br = _bracket(path, lam_start, g0, step, {"lo": lo_lam, "hi": hi_lam}, strain_tol,
                  max_expansions)
    if isinstance(br, _Stop):
        return br
    root = brentq(path.g, br.lo, br.hi, xtol=strain_tol, rtol=4 * np.finfo(float).eps,
                  maxiter=200)
    # report the visited box closest to the root (its relaxed state is the one returned)
    state = path.state(root)
    err = math.hypot(strain_tol, abs(state.dP) / model.Y_MD)
    msg = (f"Brent root of P_z - P_xy in [{br.lo - 1:.6e}, {br.hi - 1:.6e}] to {strain_tol:g}; "
           f"residual {state.dP:.3e} Pa; {path.n_fire} FIRE steps")
    if path.last_fire is not None and not path.last_fire.converged:
        return _Stop("not-converged", msg + f"; relaxation: {path.last_fire.message}", root, err)
    if stability_check is True or (stability_check == "auto" and path.n_fire == 0
                                   and model.electrostatics):
        stop = _saddle_check(path, model, root, state, msg)
        if stop.status != "converged":
            return stop
        msg = stop.message
    return _Stop("converged", msg, root, err)


def solve_quasistatic(model: Model, *, strain_tol=1e-6, f_tol=None, max_fire_steps=20000,
                      max_expansions=40, record=False, start=None, stability_check="auto",
                      max_force_evals=2000, max_seconds=None) -> StrainResult:
    """Temperature-zero balance point of P_z and P_xy (see module docstring).

    Parameters
    ----------
    model : forcefield.Model.
    strain_tol : absolute tolerance of the strain [1] (Brent's xtol on lam; default 1e-6, at
        least ``budget.MIN_STRAIN_TOL``); tightened to 1e-3 of the linear first guess when the
        strain is smaller than that.
    f_tol : FIRE force tolerance [N]; default strain_tol * chi * median rest length (the
        remaining displacement error is then about strain_tol / n_b of a bond).
    max_fire_steps : per relaxation. max_expansions : bracket expansions before giving up.
    max_force_evals (default 2000), max_seconds [s] (default None) : the budget
        (``budget.Budget``; None: no limit): the solve stops with status not-converged (strain
        NaN) before a force call beyond either.
    record : keep the (lam, P_z - P_xy) pairs of every box visited in ``series``.
    start : (positions, box) on the tetragonal path to start from (see ``solve_md``).
    stability_check : True, False or "auto" (default: when no relaxation was needed, i.e. a
        perfect lattice, which is balanced by symmetry even where it is a saddle). Lowest
        curvature of the energy at the balance point from about 20-60 force calls (Lanczos on
        finite-difference Hessian-vector products, translations projected out); if negative,
        the lattice is displaced along that mode and relaxed with FIRE: pairs reaching the core
        give status ``clamped`` (dipolar clamping, Appendix A), another structure gives
        ``unstable``. Either way the message says what was found.
    """
    rec = Recorder(model, "quasistatic",
                   Budget(max_force_evals=max_force_evals, max_seconds=max_seconds))
    strain_tol = check_strain_step("strain_tol", strain_tol)
    if f_tol is not None and not (math.isfinite(f_tol) and f_tol > 0):
        raise ValueError(f"f_tol must be a finite force > 0 [N] or None, got {f_tol!r}")
    max_fire_steps = check_count("max_fire_steps", max_fire_steps)
    max_expansions = check_count("max_expansions", max_expansions)
    if stability_check not in (True, False, "auto"):
        raise ValueError(f"stability_check must be True, False or 'auto', got {stability_check!r}")
    if not model.electrostatics and start is None:
        return zero_field_result(rec)
    lam_start, x_start = start_point(model, start)
    f_tol = strain_tol * model.chi * float(np.median(model.rest)) if f_tol is None else f_tol
    omega = stiffest_frequency(model, model.positions0, model.box0)[0]
    path = RelaxedPath(model, lam_start=lam_start, x_start=x_start, tuner=EwaldTuner(model),
                       rec=rec, f_tol=f_tol, max_fire_steps=max_fire_steps, dt0=0.1 / omega)
    try:
        stop = _solve(path, model, lam_start, strain_tol, max_expansions, stability_check)
    except RelaxedIntoContact as exc:
        lam, ci = exc.args
        stop = _Stop("clamped", f"dipolar clamping: relaxing at strain {lam - 1:.4e} pulled "
                     f"{ci.n_contacts} pair(s) into the core (r_min = "
                     f"{ci.min_distance / model.sigma:.4f} sigma); the strain is that of the box "
                     f"where it happened", lam, np.nan)
    except BudgetExceeded as exc:
        if not path.states:
            return rec.result(strain=np.nan, strain_err=np.nan, status="not-converged",
                              message=str(exc), box=model.box0, positions=model.positions0)
        stop = _Stop("not-converged", str(exc), path.visited[-1][0], np.nan)
    except Exception as exc:
        if not path.states:
            return rec.result(strain=np.nan, strain_err=np.nan, status="failed",
                              message=f"{type(exc).__name__}: {exc}", box=model.box0,
                              positions=model.positions0)
        stop = _Stop("failed", f"{type(exc).__name__}: {exc}", path.visited[-1][0], np.nan)
    return _record(rec, path, stop, record)
