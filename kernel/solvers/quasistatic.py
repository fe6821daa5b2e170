"""Temperature-zero quasistatic solver: the box where the relaxed P_z and P_xy balance.

lam is found by Brent's method on g(lam) = P_zz - P_xy of the relaxed state (``relaxed``;
-dE/dlam = V g / lam: the stationary point of the relaxed energy under the stretch). Steps:

1. ``bracket``: from lam_1 = 1 + g(1)/Y_MD (the elastic part of g has slope -Y_MD at lam = 1)
   secant steps, at least doubling, never past the box where the affinely stretched start
   presses a pair beyond what the core holds (``bracket.hold_limits``), until g changes sign (g > 0 below the root and < 0 above
   by construction: the root is a minimum of the relaxed energy along lam);
2. Brent's root in the bracket, then ``balance.equilibrium_check``: forces below f_tol and the
   residual P_z - P_xy within 10 strain_tol Y_MD (a jump of g across the root, e.g. a contact
   that snaps at that box, is no balance: the search restarts past it);
3. ``saddle.saddle_check`` (perfect lattices by default, which are balanced by symmetry even
   where they are a saddle): the lowest curvature at fixed box against a threshold that follows
   the force field's error; with the bracket orientation of step 1 this decides whether the
   balance point is a minimum of the relaxed energy in positions and box together (Schur
   complement). A saddle is displaced along its soft mode, relaxed, and the balance searched
   again from there.

Every limit is the caller's: the budget (max_force_evals, max_seconds; ``budget``) bounds every
force call, so the relaxations have no step limit of their own unless ``max_relax_steps`` is
given; max_expansions, max_saddle_restarts and max_branch_restarts are options, and a message
that reports one names it. Brent's iterations are bounded by the guarantee of his method
(k^2 for k bisections from the bracket to strain_tol). f_tol defaults to the larger of the
strain tolerance's force and the force field's error (``tolerances``).

Outcomes: ``converged``; ``contact`` when pairs are held by the core at the balance (with
n_contacts and E_first_contact, ``contact.first_contact_field``); ``clamped`` only where no
equilibrium exists: no balance before the structure touches, or a pair pressed beyond what the
core holds (``relaxed.CORE_FORCE_LIMIT``); ``not-converged`` (budget, tolerance, no sign change,
a limit the caller set); ``failed`` for kernel errors. Every status but converged and contact
stores strain NaN.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from kernel.forcefield import EwaldTuner, Model, pressure_tensor

from .balance import branch_jump, equilibrium_check, forces_ok, straddle
from .bracket import Stop, bracket, hold_limits
from .budget import Budget, BudgetExceeded, check_count, check_strain_step
from .contact import first_contact_field
from .path import start_point
from .relaxed import (CORE_FORCE_LIMIT, AffineOverlap, RelaxationFailed, RelaxedIntoContact,
                      RelaxedPath, core_overloaded)
from .result import Recorder, StrainResult, zero_field_result
from .saddle import SADDLE_CURVATURE, saddle_check
from .tolerances import default_f_tol, force_field_strain_resolution

__all__ = ["solve_quasistatic", "SearchLimits", "SADDLE_CURVATURE"]

_Stop, _straddle = Stop, straddle          # the names the orthorhombic solver and tests use


@dataclass(frozen=True)
class SearchLimits:
    """The caller's limits of one balance search: bracket expansions, restarts from saddles
    and from jumps of g (``solve_quasistatic`` options)."""

    max_expansions: int = 40
    max_saddle_restarts: int = 2
    max_branch_restarts: int = 4


def _brent_iterations(lo, hi, xtol) -> int:
    """Brent's guarantee: at most k^2 iterations for k bisections from [lo, hi] to xtol."""
    k = max(1, math.ceil(math.log2(max(hi - lo, xtol) / xtol)) + 1)
    return k * k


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


def _record(rec, path, stop: Stop, record, first_contact, extra=None) -> StrainResult:
    """The StrainResult of the relaxed state at stop.lam (status contact for a balance with
    pairs held by the core); with ``first_contact``, E_first_contact whenever the start state
    holds pairs in contact, whatever the outcome."""
    model = rec.model
    state = path.state(stop.lam)
    x, ev, dp, params = state.positions, state.ev, state.dP, state.params
    box = path.box(stop.lam)
    visited = path.earlier + path.visited
    det = {"lam": stop.lam, "residual_dP": dp, "f_tol": path.f_tol,
           "force_field_strain": force_field_strain_resolution(model, params),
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


def _solve(path, model, lam_start, strain_tol, limits, stability_check, fixed_tol=False):
    """The balance point on ``path``: (Stop, None), or (None, restart) with restart =
    (kind "saddle" | "branch", lam, positions, why, working strain_tol): a new search starts
    there. fixed_tol: strain_tol is the working tolerance as given (restarts)."""
    g0 = path.g(lam_start)
    if g0 == 0.0:
        return Stop("converged", "P_z = P_xy at the start", lam_start, 0.0), None
    # first guess from the elastic slope -Y_MD (exact in the linear regime)
    step = g0 / model.Y_MD
    lo_lam, hi_lam = hold_limits(model)
    step = float(np.clip(step, 0.5 * (lo_lam - lam_start), 0.5 * (hi_lam - lam_start)))
    # strains below the absolute tolerance are still resolved to 0.1 % of themselves
    # (Y = 3 GPa gives strains of 1e-9): the working tolerance is relative there
    if not fixed_tol:
        strain_tol = min(strain_tol, max(1e-3 * abs(step), 1e-14))
    br = bracket(path, lam_start, g0, step, {"lo": lo_lam, "hi": hi_lam}, strain_tol,
                 limits.max_expansions)
    if isinstance(br, Stop):
        return br, None
    try:
        root = brentq(path.g, br.lo, br.hi, xtol=strain_tol, rtol=4 * np.finfo(float).eps,
                      maxiter=_brent_iterations(br.lo, br.hi, strain_tol))
    except AffineOverlap as exc:   # pairs snap together between the bracket's relaxed ends
        return Stop("not-converged", f"no balance found: inside the bracket [{br.lo - 1:.6e}, "
                    f"{br.hi - 1:.6e}] {exc}", path.visited[-1][0], np.nan), None
    except RuntimeError as exc:    # beyond Brent's own bound: g is not continuous there
        if isinstance(exc, RelaxationFailed):
            raise
        return Stop("not-converged", f"no balance found: Brent's method in [{br.lo - 1:.6e}, "
                    f"{br.hi - 1:.6e}]: {exc}", path.visited[-1][0], np.nan), None
    # report the visited box closest to the root (its relaxed state is the one returned)
    state = path.state(root)
    around = straddle(path, root)
    slope = around[2] if around is not None and around[3] else None
    err = math.hypot(strain_tol, abs(state.dP) / max(model.Y_MD, abs(slope or 0.0)),
                     force_field_strain_resolution(model, state.params))
    msg = (f"Brent root of P_z - P_xy in [{br.lo - 1:.6e}, {br.hi - 1:.6e}] to {strain_tol:g}; "
           f"residual {state.dP:.3e} Pa; {path.n_relax} Newton steps")
    if slope is not None and abs(slope) > 10.0 * model.Y_MD:
        msg += f"; local slope of P_z - P_xy {slope:.3e} Pa (stiff: pairs pressed together)"
    why = equilibrium_check(path, model, state, strain_tol, slope)
    if why is not None:
        if around is not None and not around[3] and forces_ok(path, state):
            return None, ("branch", *branch_jump(path, around[0], around[1]), strain_tol)
        return Stop("not-converged", msg + f"; no equilibrium: {why}", root, err), None
    if stability_check is True or (stability_check == "auto" and path.n_relax == 0
                                   and model.electrostatics):
        stop, restart = saddle_check(path, model, root, state, msg)
        if restart is not None:
            return None, ("saddle", root, *restart, strain_tol)
        msg = stop.message
    return Stop("converged", msg, root, err), None


def _clamped(notes, lam, ci, model):
    f = core_overloaded(model, ci)
    return Stop("clamped", notes + f"dipolar clamping: relaxing at strain {lam - 1:.4e} pressed "
                f"a pair against the core with {f:.3g} F_c, beyond the {CORE_FORCE_LIMIT:g} F_c "
                f"it holds ({ci.n_contacts} pair(s) in contact, r_min = "
                f"{ci.min_distance / model.sigma:.4f} sigma): the collapse runs away", lam, np.nan)


def _search(path, model, lam_start, strain_tol, limits, stability_check):
    """_solve with its restarts (at most limits.max_saddle_restarts from saddles,
    limits.max_branch_restarts from jumps of g) and the outcomes of the exceptions; returns
    (Stop or None, path, notes).

    A restart continues from a relaxed state (the displaced saddle, or the state past a jump
    with its contacts) on a new path that keeps the solve's origin and the boxes visited."""
    notes = ""
    restarts = {"saddle": 0, "branch": 0}
    fixed_tol = False
    while True:
        try:
            stop, restart = _solve(path, model, lam_start, strain_tol, limits, stability_check,
                                   fixed_tol)
        except RelaxedIntoContact as exc:
            return _clamped(notes, *exc.args, model), path, notes
        except BudgetExceeded as exc:
            if not path.states:
                return None, path, notes + str(exc)
            return Stop("not-converged", notes + str(exc), path.visited[-1][0], np.nan), path, notes
        except RelaxationFailed as exc:
            lam, why = exc.args
            if not path.states:
                return None, path, notes + f"relaxation at strain {lam - 1:.4e} failed: {why}"
            return Stop("not-converged", notes + f"relaxation at strain {lam - 1:.4e} did not "
                        f"reach f_tol: {why}", path.visited[-1][0], np.nan), path, notes
        if restart is None:
            stop.message = notes + stop.message
            return stop, path, notes
        kind, lam, positions, why, tol = restart
        notes += why + "; "
        restarts[kind] += 1
        name = "max_saddle_restarts" if kind == "saddle" else "max_branch_restarts"
        if restarts[kind] > getattr(limits, name):
            what = "a saddle" if kind == "saddle" else "g still jumps across the balance"
            return Stop("not-converged", notes + f"{what} after {getattr(limits, name)} "
                        f"restarts (raise {name})", path.visited[-1][0], np.nan), path, notes
        path = RelaxedPath(model, lam_start=lam, x_start=positions, tuner=path.tuner,
                           rec=path.rec, f_tol=path.f_tol, max_steps=path.max_steps, after=path)
        lam_start = lam
        if kind == "saddle":
            stability_check = False
        else:
            strain_tol, fixed_tol = tol, True


def _cold_search(warm, notes, lam_start, x_start, strain_tol, limits, stability_check):
    """_search again from the affine start when the start box's relaxation from the warm start
    failed: measured on random N = 1024, Y = 300 Pa, 75 MV/m, vacuum-box-center (seeds 1-3:
    "line search failed after 138-278 Newton steps (max force 6e-13 - 3e-12 N)" from the
    linear-response start, whose displacements beyond the first-contact field put pairs where
    the relaxation stalls), the affine start relaxed to contact equilibria (+1.20 %, +1.40 %;
    ~300 Newton steps). The message keeps both. Those stalls were the Newton relaxation's slow
    escape from a weak saddle (``escape``): since then the three relax from the warm start
    (+1.235 %, +1.371 %, +1.288 %, 269-277 pairs); the restart stays for a warm start that
    fails otherwise."""
    path = RelaxedPath(warm.model, lam_start=lam_start, x_start=x_start, tuner=warm.tuner,
                       rec=warm.rec, f_tol=warm.f_tol, max_steps=warm.max_steps)
    head = f"from the linear warm start: {notes}; restarted from the affine start: "
    stop, path, notes = _search(path, warm.model, lam_start, strain_tol, limits,
                                stability_check)
    if stop is not None:
        stop.message = head + stop.message
    return stop, path, head + notes


def check_options(*, strain_tol, f_tol, max_relax_steps, max_expansions, stability_check,
                  max_saddle_restarts=2, max_branch_restarts=4):
    """The quasistatic options checked (``solve_quasistatic``): (strain_tol, max_relax_steps,
    SearchLimits); ValueError naming the option otherwise."""
    strain_tol = check_strain_step("strain_tol", strain_tol)
    if f_tol is not None and not (math.isfinite(f_tol) and f_tol > 0):
        raise ValueError(f"f_tol must be a finite force > 0 [N] or None, got {f_tol!r}")
    max_relax_steps = check_count("max_relax_steps", max_relax_steps, allow_none=True)
    limits = SearchLimits(check_count("max_expansions", max_expansions),
                          check_count("max_saddle_restarts", max_saddle_restarts, minimum=0),
                          check_count("max_branch_restarts", max_branch_restarts, minimum=0))
    if stability_check not in (True, False, "auto"):
        raise ValueError(f"stability_check must be True, False or 'auto', got {stability_check!r}")
    return strain_tol, max_relax_steps, limits


def begin_solve(model, *, max_force_evals, max_seconds, **options):
    """The recorder of a quasistatic solve (tetragonal or orthorhombic) with its budget, and the
    checked options (``check_options``): (rec, strain_tol, max_relax_steps, SearchLimits)."""
    rec = Recorder(model, "quasistatic",
                   Budget(max_force_evals=max_force_evals, max_seconds=max_seconds))
    return (rec, *check_options(**options))


def resolved_f_tol(model, f_tol, strain_tol, tuner, lam_start):
    """f_tol as given, or ``tolerances.default_f_tol`` at the start box's Ewald parameters."""
    if f_tol is not None:
        return f_tol
    from kernel.space import stretched_box
    return default_f_tol(model, strain_tol, tuner.params(stretched_box(model.box0, lam_start)))


def checked_displacement(initial_displacement, shape):
    """The warm start as given (None or a callable) or as a finite (N,3) array [m]."""
    if initial_displacement is not None and not callable(initial_displacement):
        initial_displacement = np.asarray(initial_displacement, float)
        if initial_displacement.shape != shape or not np.all(np.isfinite(initial_displacement)):
            raise ValueError(f"initial_displacement must have shape {shape} [m] and be "
                             f"finite, got shape {initial_displacement.shape}")
    return initial_displacement


def solve_quasistatic(model: Model, *, strain_tol=1e-6, f_tol=None, max_relax_steps=None,
                      max_expansions=40, max_saddle_restarts=2, max_branch_restarts=4,
                      record=False, start=None, stability_check="auto",
                      initial_displacement=None, first_contact=True, max_force_evals=20_000,
                      max_seconds=None) -> StrainResult:
    """Temperature-zero balance point of P_z and P_xy (see module docstring).

    Parameters
    ----------
    model : forcefield.Model.
    strain_tol : absolute tolerance of the strain [1] (Brent's xtol on lam; default 1e-6, at
        least ``budget.MIN_STRAIN_TOL``); tightened to 1e-3 of the linear first guess when the
        strain is smaller than that.
    f_tol : relaxation force tolerance [N]; default ``tolerances.default_f_tol``: the larger of
        strain_tol chi (median rest length) (the remaining displacement error is then about
        strain_tol of a bond) and the force field's RMS force error estimate at the start box.
    max_relax_steps : Newton steps per relaxation (default None: no limit of its own, the
        budget bounds it).
    max_expansions : bracket expansions before giving up (default 40).
    max_saddle_restarts, max_branch_restarts : restarts of the balance search from a saddle
        (default 2) and from the state past a jump of g (default 4).
    record : keep the (lam, P_z - P_xy) pairs of every box visited in ``series``.
    start : (positions, box) on the tetragonal path to start from (see ``solve_md``).
    stability_check : True, False or "auto" (default: when no relaxation was needed, i.e. a
        perfect lattice, which is balanced by symmetry even where it is a saddle). Lowest
        curvature at the balance point at fixed box: 3 force calls on a Bravais lattice
        (``stability.lattice_lowest_curvature``), Lanczos otherwise; below
        ``saddle.saddle_threshold`` (SADDLE_CURVATURE chi, or the force field's curvature noise
        where that is larger) the structure is displaced along that mode, relaxed, and the
        balance searched again from there (the message says so).
    initial_displacement : warm start of the relaxations, (N,3) [m] or ``f(box) -> (N,3)``
        (``relaxed`` module docstring), e.g. the linear-response displacement.
    first_contact : with status ``contact``, find E_first_contact (``contact``; a few tens of
        force calls).
    max_force_evals (default 20000), max_seconds [s] (default None) : the budget
        (``budget.Budget``; None: no limit): the solve stops with status not-converged (strain
        NaN) before a force call beyond either.
    """
    rec, strain_tol, max_relax_steps, limits = begin_solve(
        model, max_force_evals=max_force_evals, max_seconds=max_seconds, strain_tol=strain_tol,
        f_tol=f_tol, max_relax_steps=max_relax_steps, max_expansions=max_expansions,
        stability_check=stability_check, max_saddle_restarts=max_saddle_restarts,
        max_branch_restarts=max_branch_restarts)
    if not model.electrostatics and start is None:
        return zero_field_result(rec)
    lam_start, x_start = start_point(model, start)
    initial_displacement = checked_displacement(initial_displacement, x_start.shape)
    tuner = EwaldTuner(model)
    f_tol = resolved_f_tol(model, f_tol, strain_tol, tuner, lam_start)
    path = RelaxedPath(model, lam_start=lam_start, x_start=x_start, tuner=tuner,
                       rec=rec, f_tol=f_tol, max_steps=max_relax_steps,
                       initial_displacement=initial_displacement)
    try:
        stop, path, notes = _search(path, model, lam_start, strain_tol, limits, stability_check)
        if stop is None and initial_displacement is not None and path.unrelaxed:
            stop, path, notes = _cold_search(path, notes, lam_start, x_start, strain_tol, limits,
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
        stop = Stop("failed", f"{type(exc).__name__}: {exc}", path.visited[-1][0], np.nan)
    return _record(rec, path, stop, record, first_contact,
                   {"saddle": "saddle" in stop.message})
