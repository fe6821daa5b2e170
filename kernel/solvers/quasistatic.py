"""Temperature-zero quasistatic solver: the box where the relaxed P_z and P_xy balance.

lam is found by Brent's method on g(lam) = P_zz - P_xy of the relaxed state (``relaxed``;
-dE/dlam = V g / lam: the stationary point of the relaxed energy under the stretch). Steps:

1. ``_bracket``: from lam_1 = 1 + g(1)/Y_MD (the elastic part of g has slope -Y_MD at lam = 1)
   secant steps, at least doubling, never past the box where the affinely stretched start
   touches (``path.contact_limits``), until g changes sign (g > 0 below the root and < 0 above
   by construction: the root is a minimum of the relaxed energy along lam);
2. Brent's root in the bracket, then ``_equilibrium_check``: forces below f_tol and the
   residual P_z - P_xy within 10 strain_tol Y_MD (a jump of g across the root, e.g. a contact
   that snaps at that box, is no balance);
3. ``_saddle_check`` (perfect lattices by default, which are balanced by symmetry even where they
   are a saddle): the lowest curvature at fixed box (3 force calls on a Bravais lattice, Lanczos
   otherwise); with the bracket orientation of step 1 this decides whether the balance point is
   a minimum of the relaxed energy in positions and box together (Schur complement). A saddle is
   displaced along its soft mode, relaxed, and the balance searched again from there.

Outcomes: ``converged``; ``contact`` when pairs are held by the core at the balance (with
n_contacts and E_first_contact, ``contact.first_contact_field``); ``clamped`` only where no
equilibrium exists: no balance before the structure touches, or a pair pressed beyond what the
core holds (``relaxed.CORE_FORCE_LIMIT``); ``not-converged`` (budget, tolerance, no sign change);
``failed`` for kernel errors. Every status but converged and contact stores strain NaN.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from kernel.forcefield import EwaldTuner, Model, pressure_tensor
from kernel.space import minimum_image, wrap

from .budget import Budget, BudgetExceeded, check_count, check_strain_step
from .contact import first_contact_field
from .path import contact_limits, start_point
from .relaxed import (CORE_FORCE_LIMIT, AffineOverlap, RelaxationFailed, RelaxedIntoContact,
                      RelaxedPath, core_overloaded)
from .result import Recorder, StrainResult, zero_field_result
from .stability import lattice_lowest_curvature, lowest_curvature

SADDLE_CURVATURE = -1e-4
"""Lowest curvature (in units of chi) below which a balance point is a saddle. Above it a mode
is marginal at the force field's accuracy: the zero modes of a BCC lattice (the translations,
which on its cubic site grid also sit at the k equivalent to k = 0, so the Bloch check can
report them as the lowest) read -9.1e-8 N/m = -2.7e-6 chi with SPME at accuracy 1e-4 but
-1.6e-12 N/m at 1e-6, so the threshold sits 30 times above that noise."""

RESIDUAL_FACTOR = 10.0
"""A balance point's |P_z - P_xy| may be at most this many times Y_MD strain_tol."""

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
    halves back towards frm; so does a box whose relaxation fails (a long step into a
    collapse: shorter steps follow it). Returns (cand, g) or None at the contact limit;
    RelaxationFailed when even a step of the tolerance fails."""
    while True:
        try:
            return cand, path.g(cand)
        except AffineOverlap:
            limits["hi" if cand > frm else "lo"] = cand
            cand = 0.5 * (frm + cand)
            if abs(cand - frm) < max(strain_tol, 1e-3 * abs(cand - lam_start)):
                return None
        except RelaxationFailed:
            cand = 0.5 * (frm + cand)
            if abs(cand - frm) < max(strain_tol, 1e-3 * abs(cand - lam_start)):
                raise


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


def _saddle_check(path, model, root, state, msg):
    """Lowest curvature at the balance point: (_Stop "converged" with the curvature in the
    message, None) for a minimum; for a saddle (None, (positions, message)): the lattice
    displaced along the soft mode and relaxed at this box, the start of a new search."""
    box = path.box(root)
    params = path.tuner.params(box)
    ffn = path.rec.force_function(box, params)
    n0 = path.rec.n_force_evals
    found = lattice_lowest_curvature(ffn, state.positions, state.ev.forces, box,
                                     sigma=model.sigma, radii=model.radii)
    how = "Bloch blocks of the lattice"
    if found is None:
        found = lowest_curvature(ffn, state.positions, state.ev.forces, model)
        how = "Lanczos"
    kmin, vec = found
    path.check_calls += path.rec.n_force_evals - n0
    msg += (f"; lowest curvature {kmin:.3e} N/m ({how}, {path.rec.n_force_evals - n0} force "
            f"calls)")
    if not kmin < SADDLE_CURVATURE * model.chi:
        return _Stop("converged", msg, root, np.nan), None
    amp = 0.05 * model.sigma * math.sqrt(model.n)     # 0.05 sigma per particle (RMS)
    x = state.positions
    res = path.relax(ffn, wrap(x + amp * vec.reshape(-1, 3), box), box)
    ci = res.aux.core_info
    dmax = float(np.max(np.abs(minimum_image(res.positions - x, box))))
    where = (f"collapses into contact ({ci.n_contacts} pair(s), r_min = "
             f"{ci.min_distance / model.sigma:.4f} sigma)" if ci.n_contacts
             else f"relaxes to another structure (max displacement {dmax / model.sigma:.3f} "
                  f"sigma)")
    return None, (res.positions, msg + f": the lattice is a saddle; displaced along the soft "
                                       f"mode it {where}; balance searched again from there "
                                       f"(its curvature is not checked: no lattice symmetry "
                                       f"holds it at a saddle)")


def _first_contact(path, message, held):
    """(E_first_contact [V/m], force calls, message) when relaxing the solve's start pulled pairs
    into the core (``contact.first_contact_field``; also when that relaxation failed), else
    (NaN, 0, message; with the reason when the reported state holds pairs: ``held``)."""
    origin = path.origin
    if not origin.reached_core(origin.lam_start):
        if held:
            message += ("; no pair in contact in the start box at this field (the contacts "
                        "formed along the path): no first-contact field")
        return np.nan, 0, message
    try:
        e_fc, evals = first_contact_field(origin)
    except BudgetExceeded as exc:
        return np.nan, 0, message + f"; first-contact field not found: {exc}"
    return e_fc, evals, message + f"; first contact at E = {e_fc:.4g} V/m"


def _record(rec, path, stop: _Stop, record, first_contact, extra=None) -> StrainResult:
    """The StrainResult of the relaxed state at stop.lam (status contact for a balance with
    pairs held by the core); with ``first_contact``, E_first_contact whenever the start state
    holds pairs in contact, whatever the outcome."""
    model = rec.model
    state = path.state(stop.lam)
    x, ev, dp, params = state.positions, state.ev, state.dP, state.params
    box = path.box(stop.lam)
    visited = path.earlier + path.visited
    det = {"lam": stop.lam, "residual_dP": dp, "f_tol": path.f_tol,
           "n_relax_steps": path.n_relax, "n_boxes": len(visited),
           "n_tunes": path.tuner.n_tunes, "n_stability_evals": path.check_calls} | (extra or {})
    series = None
    if record:
        arr = np.array([(a, b, c) for a, b, c in visited], float)
        series = {"lam": arr[:, 0], "strain": arr[:, 0] - 1.0, "dP": arr[:, 1],
                  "n_contacts": arr[:, 2]}
    status, message = stop.status, stop.message
    e_fc = np.nan
    ci = ev.core_info
    if ci.n_contacts > 0 and status == "converged":
        status = "contact"
        message += (f"; {ci.n_contacts} pair(s) held by the core (r_min = "
                    f"{ci.min_distance / model.sigma:.4f} sigma)")
    if first_contact and status != "failed":
        e_fc, n_fc, message = _first_contact(path, message, ci.n_contacts > 0)
        if n_fc:
            det["first_contact_evals"] = n_fc
    return rec.result(status=status, message=message, strain=stop.lam - 1.0,
                      strain_err=stop.strain_err, P=pressure_tensor(ev, box), ev=ev, params=params,
                      box=box, positions=x, series=series, details=det, E_first_contact=e_fc)


def _equilibrium_check(path, model, state, strain_tol, slope=None) -> str | None:
    """Why the state at the root is no equilibrium, or None: relaxed forces below f_tol and the
    residual P_z - P_xy within RESIDUAL_FACTOR strain_tol times the slope of g there (Y_MD, or
    the steeper ``slope`` [Pa] of a continuous branch: pairs pressed into the stiff core)."""
    f = state.ev.forces
    fmax = float(np.sqrt(np.max(np.sum(f * f, axis=1))))
    if not fmax < path.f_tol:
        why = f"max force {fmax:.3e} N above f_tol {path.f_tol:.3e} N"
        if path.last_relax is not None and not path.last_relax.converged:
            why += f" (relaxation: {path.last_relax.message})"
        fre = getattr(state.params, "est_force_error", None)
        if fre is not None and path.f_tol < fre:
            why += (f"; f_tol is below the force field's RMS force error {fre:.2e} N: raise "
                    f"strain_tol or f_tol, or lower accuracy")
        return why
    stiff = max(model.Y_MD, abs(slope)) if slope is not None else model.Y_MD
    if abs(state.dP) > RESIDUAL_FACTOR * stiff * strain_tol:
        return (f"P_z - P_xy = {state.dP:.3e} Pa at the root exceeds {RESIDUAL_FACTOR:g} "
                f"strain_tol times the slope {stiff:.3g} Pa: it jumps across the bracket (a "
                f"contact that forms at this box)")
    return None


SLOPE_JUMP = 4.0
"""g is continuous across Brent's last pair of states when its secant slope there is at most
this many times the secant slopes just outside them (and the contacts are the same); a jump
has a slope of order (its step in g) / strain_tol instead."""


def _straddle(path, root):
    """(near, far) lams of the adjacent cached states around the root with opposite signs of g
    (near: on the side of the path's start), the secant slope of g between them [Pa] and
    whether g is continuous there (SLOPE_JUMP); None if there is no such pair."""
    lams = sorted(path.states)
    g = {q: path.states[q].dP for q in lams}
    for k in range(len(lams) - 1):
        a, b = lams[k], lams[k + 1]
        if np.sign(g[a]) != np.sign(g[b]) and a <= root <= b:
            break
    else:
        return None
    slope = (g[b] - g[a]) / (b - a)
    outer = []
    if k > 0:
        outer.append(abs((g[a] - g[lams[k - 1]]) / (a - lams[k - 1])))
    if k + 2 < len(lams):
        outer.append(abs((g[lams[k + 2]] - g[b]) / (lams[k + 2] - b)))
    continuous = (path.states[a].contacts == path.states[b].contacts and bool(outer)
                  and abs(slope) <= SLOPE_JUMP * max(outer))
    near, far = (a, b) if abs(a - path.lam_start) < abs(b - path.lam_start) else (b, a)
    return near, far, slope, continuous


def _branch_jump(path, near, far):
    """The restart past a jump of g between the relaxed states at near and far (a contact that
    forms or releases at that box): (lam, positions, why) of the state on the far side from the
    path's start, the state the box is in once it has passed the jump."""
    sa, sb = path.states[near], path.states[far]
    gained, lost = len(sb.contacts - sa.contacts), len(sa.contacts - sb.contacts)
    what = ", ".join(t for t in (f"{gained} pair(s) enter the core" if gained else "",
                                 f"{lost} pair(s) leave it" if lost else "") if t)
    why = (f"at strain {far - 1:.6e} g jumps from {sa.dP:.3e} to {sb.dP:.3e} Pa ("
           f"{what or 'another structure, the same contacts'}): no balance there; the state "
           f"past the jump ({len(sb.contacts)} pair(s) in contact) continued from there")
    return far, sb.positions, why


def _solve(path, model, lam_start, strain_tol, max_expansions, stability_check, fixed_tol=False):
    """The balance point on ``path``: (_Stop, None), or (None, restart) with restart =
    (kind "saddle" | "branch", lam, positions, why, working strain_tol): a new search starts
    there. fixed_tol: strain_tol is the working tolerance as given (restarts)."""
    g0 = path.g(lam_start)
    if g0 == 0.0:
        return _Stop("converged", "P_z = P_xy at the start", lam_start, 0.0), None
    # first guess from the elastic slope -Y_MD (exact in the linear regime)
    step = g0 / model.Y_MD
    lo_lam, hi_lam = contact_limits(model)
    step = float(np.clip(step, 0.5 * (lo_lam - lam_start), 0.5 * (hi_lam - lam_start)))
    # strains below the absolute tolerance are still resolved to 0.1 % of themselves
    # (Y = 3 GPa gives strains of 1e-9): the working tolerance is relative there
    if not fixed_tol:
        strain_tol = min(strain_tol, max(1e-3 * abs(step), 1e-14))
    br = _bracket(path, lam_start, g0, step, {"lo": lo_lam, "hi": hi_lam}, strain_tol,
                  max_expansions)
    if isinstance(br, _Stop):
        return br, None
    try:
        root = brentq(path.g, br.lo, br.hi, xtol=strain_tol, rtol=4 * np.finfo(float).eps,
                      maxiter=200)
    except AffineOverlap as exc:   # pairs snap together between the bracket's relaxed ends
        return _Stop("not-converged", f"no balance found: inside the bracket [{br.lo - 1:.6e}, "
                     f"{br.hi - 1:.6e}] {exc}", path.visited[-1][0], np.nan), None
    # report the visited box closest to the root (its relaxed state is the one returned)
    state = path.state(root)
    around = _straddle(path, root)
    slope = around[2] if around is not None and around[3] else None
    err = math.hypot(strain_tol, abs(state.dP) / max(model.Y_MD, abs(slope or 0.0)))
    msg = (f"Brent root of P_z - P_xy in [{br.lo - 1:.6e}, {br.hi - 1:.6e}] to {strain_tol:g}; "
           f"residual {state.dP:.3e} Pa; {path.n_relax} Newton steps")
    if slope is not None and abs(slope) > 10.0 * model.Y_MD:
        msg += f"; local slope of P_z - P_xy {slope:.3e} Pa (stiff: pairs pressed together)"
    why = _equilibrium_check(path, model, state, strain_tol, slope)
    if why is not None:
        if around is not None and not around[3] and _forces_ok(path, state):
            return None, ("branch", *_branch_jump(path, around[0], around[1]), strain_tol)
        return _Stop("not-converged", msg + f"; no equilibrium: {why}", root, err), None
    if stability_check is True or (stability_check == "auto" and path.n_relax == 0
                                   and model.electrostatics):
        stop, restart = _saddle_check(path, model, root, state, msg)
        if restart is not None:
            return None, ("saddle", root, *restart, strain_tol)
        msg = stop.message
    return _Stop("converged", msg, root, err), None


def _forces_ok(path, state) -> bool:
    f = state.ev.forces
    return float(np.sqrt(np.max(np.sum(f * f, axis=1)))) < path.f_tol


def _search(path, model, lam_start, strain_tol, max_expansions, stability_check):
    """_solve with its restarts (at most MAX_RESTARTS from saddles, MAX_BRANCH_RESTARTS from
    jumps of g) and the outcomes of the exceptions; returns (_Stop or None, path, notes).

    A restart continues from a relaxed state (the displaced saddle, or the state past a jump
    with its contacts) on a new path that keeps the solve's origin and the boxes visited."""
    notes = ""
    restarts = {"saddle": 0, "branch": 0}
    fixed_tol = False
    while True:
        try:
            stop, restart = _solve(path, model, lam_start, strain_tol, max_expansions,
                                   stability_check, fixed_tol)
        except RelaxedIntoContact as exc:
            lam, ci = exc.args
            f = core_overloaded(model, ci)
            return _Stop("clamped", notes + f"dipolar clamping: relaxing at strain {lam - 1:.4e} "
                         f"pressed a pair against the core with {f:.3g} F_c, beyond the "
                         f"{CORE_FORCE_LIMIT:g} F_c it holds ({ci.n_contacts} pair(s) in "
                         f"contact, r_min = {ci.min_distance / model.sigma:.4f} sigma): the "
                         f"collapse runs away", lam, np.nan), path, notes
        except BudgetExceeded as exc:
            if not path.states:
                return None, path, notes + str(exc)
            return _Stop("not-converged", notes + str(exc), path.visited[-1][0], np.nan), path, notes
        except RelaxationFailed as exc:
            lam, why = exc.args
            if not path.states:
                return None, path, notes + f"relaxation at strain {lam - 1:.4e} failed: {why}"
            return _Stop("not-converged", notes + f"relaxation at strain {lam - 1:.4e} did not "
                         f"reach f_tol: {why}", path.visited[-1][0], np.nan), path, notes
        if restart is None:
            stop.message = notes + stop.message
            return stop, path, notes
        kind, lam, positions, why, tol = restart
        notes += why + "; "
        restarts[kind] += 1
        limit = MAX_RESTARTS if kind == "saddle" else MAX_BRANCH_RESTARTS
        if restarts[kind] > limit:
            what = "a saddle" if kind == "saddle" else "g still jumps across the balance"
            return _Stop("not-converged", notes + f"{what} after {limit} restarts",
                         path.visited[-1][0], np.nan), path, notes
        path = RelaxedPath(model, lam_start=lam, x_start=positions, tuner=path.tuner,
                           rec=path.rec, f_tol=path.f_tol, max_steps=path.max_steps, after=path)
        lam_start = lam
        if kind == "saddle":
            stability_check = False
        else:
            strain_tol, fixed_tol = tol, True


MAX_RESTARTS = 2
"""Saddle restarts of the balance search (each from a relaxed, displaced structure)."""

MAX_BRANCH_RESTARTS = 4
"""Restarts from the state past a jump of g (a contact that forms or releases at the jump)."""


def check_options(*, strain_tol, f_tol, max_relax_steps, max_expansions, stability_check):
    """The quasistatic options checked (``solve_quasistatic``): (strain_tol, max_relax_steps,
    max_expansions) as numbers; ValueError naming the option otherwise."""
    strain_tol = check_strain_step("strain_tol", strain_tol)
    if f_tol is not None and not (math.isfinite(f_tol) and f_tol > 0):
        raise ValueError(f"f_tol must be a finite force > 0 [N] or None, got {f_tol!r}")
    max_relax_steps = check_count("max_relax_steps", max_relax_steps)
    max_expansions = check_count("max_expansions", max_expansions)
    if stability_check not in (True, False, "auto"):
        raise ValueError(f"stability_check must be True, False or 'auto', got {stability_check!r}")
    return strain_tol, max_relax_steps, max_expansions


def begin_solve(model, *, max_force_evals, max_seconds, **options):
    """The recorder of a quasistatic solve (tetragonal or orthorhombic) with its budget, and the
    checked options (``check_options``): (rec, strain_tol, max_relax_steps, max_expansions)."""
    rec = Recorder(model, "quasistatic",
                   Budget(max_force_evals=max_force_evals, max_seconds=max_seconds))
    return (rec, *check_options(**options))


def checked_displacement(initial_displacement, shape):
    """The warm start as given (None or a callable) or as a finite (N,3) array [m]."""
    if initial_displacement is not None and not callable(initial_displacement):
        initial_displacement = np.asarray(initial_displacement, float)
        if initial_displacement.shape != shape or not np.all(np.isfinite(initial_displacement)):
            raise ValueError(f"initial_displacement must have shape {shape} [m] and be "
                             f"finite, got shape {initial_displacement.shape}")
    return initial_displacement


def solve_quasistatic(model: Model, *, strain_tol=1e-6, f_tol=None, max_relax_steps=200,
                      max_expansions=40, record=False, start=None, stability_check="auto",
                      initial_displacement=None, first_contact=True, max_force_evals=2000,
                      max_seconds=None) -> StrainResult:
    """Temperature-zero balance point of P_z and P_xy (see module docstring).

    Parameters
    ----------
    model : forcefield.Model.
    strain_tol : absolute tolerance of the strain [1] (Brent's xtol on lam; default 1e-6, at
        least ``budget.MIN_STRAIN_TOL``); tightened to 1e-3 of the linear first guess when the
        strain is smaller than that.
    f_tol : relaxation force tolerance [N]; default strain_tol * chi * median rest length (the
        remaining displacement error is then about strain_tol / n_b of a bond).
    max_relax_steps : Newton steps per relaxation. max_expansions : bracket expansions before
        giving up.
    record : keep the (lam, P_z - P_xy) pairs of every box visited in ``series``.
    start : (positions, box) on the tetragonal path to start from (see ``solve_md``).
    stability_check : True, False or "auto" (default: when no relaxation was needed, i.e. a
        perfect lattice, which is balanced by symmetry even where it is a saddle). Lowest
        curvature at the balance point at fixed box: 3 force calls on a Bravais lattice
        (``stability.lattice_lowest_curvature``), Lanczos otherwise; below SADDLE_CURVATURE chi
        the structure is displaced along that mode, relaxed, and the balance searched again
        from there (the message says so).
    initial_displacement : warm start of the relaxations, (N,3) [m] or ``f(box) -> (N,3)``
        (``relaxed`` module docstring), e.g. the linear-response displacement.
    first_contact : with status ``contact``, find E_first_contact (``contact``; a few tens of
        force calls).
    max_force_evals (default 2000), max_seconds [s] (default None) : the budget
        (``budget.Budget``; None: no limit): the solve stops with status not-converged (strain
        NaN) before a force call beyond either.
    """
    rec, strain_tol, max_relax_steps, max_expansions = begin_solve(
        model, max_force_evals=max_force_evals, max_seconds=max_seconds, strain_tol=strain_tol,
        f_tol=f_tol, max_relax_steps=max_relax_steps, max_expansions=max_expansions,
        stability_check=stability_check)
    if not model.electrostatics and start is None:
        return zero_field_result(rec)
    lam_start, x_start = start_point(model, start)
    initial_displacement = checked_displacement(initial_displacement, x_start.shape)
    f_tol = strain_tol * model.chi * float(np.median(model.rest)) if f_tol is None else f_tol
    path = RelaxedPath(model, lam_start=lam_start, x_start=x_start, tuner=EwaldTuner(model),
                       rec=rec, f_tol=f_tol, max_steps=max_relax_steps,
                       initial_displacement=initial_displacement)
    try:
        stop, path, notes = _search(path, model, lam_start, strain_tol, max_expansions,
                                    stability_check)
        if stop is None:
            e_fc = np.nan
            if first_contact:   # the start box failed: its first contact is still defined
                e_fc, _, notes = _first_contact(path, notes, False)
            return rec.result(strain=np.nan, strain_err=np.nan, status="not-converged",
                              message=notes, box=model.box0, positions=model.positions0,
                              E_first_contact=e_fc)
    except Exception as exc:
        if not path.states:
            return rec.result(strain=np.nan, strain_err=np.nan, status="failed",
                              message=f"{type(exc).__name__}: {exc}", box=model.box0,
                              positions=model.positions0)
        stop = _Stop("failed", f"{type(exc).__name__}: {exc}", path.visited[-1][0], np.nan)
    return _record(rec, path, stop, record, first_contact,
                   {"saddle": "saddle" in stop.message})
