"""Orthorhombic quasistatic solver: L_x, L_y, L_z found together at constant volume.

The balanced box P_xx = P_yy = P_zz of the relaxed state, in the variables u = ln(L_z / L_z0)
and w = ln r, r = (L_x / L_y) / (L_x0 / L_y0), with the generalised forces
-dE*/du = V g and -dE*/dw = V q of ``lateral`` (g = P_zz - (P_xx + P_yy)/2,
q = (P_xx - P_yy)/2) and the Hessian K = -d(g, q)/d(u, w) of E*/V. A balance is a minimum when
K_uu > 0 and S = K_ww - K_uw^2 / K_uu > 0 (Schur complement; S is the stiffness along w of E*
already minimised over u). Steps:

1. the tetragonal balance at the start's ratio r0 (1 from the model's start): the tetragonal
   solver itself (``quasistatic``: bracket, Brent, equilibrium and saddle checks, contacts,
   clamping), at the box family of that ratio;
2. the lateral check: K from one relaxed state at w + LATERAL_STEP (forward differences of g
   and q: K_ww and K_uw, the latter also -dq/du since both derive from one energy) and K_uu
   from the tetragonal search (the secant from its start to its root); a perfect lattice stays
   a Bravais lattice in every box and needs no relaxation: one force call. If S > SOFT Y_MD and
   the Newton step |dw| = |q - K_uw g / K_uu| / S is below strain_tol, the tetragonal balance
   is the orthorhombic one: perfect SC, BCC and FCC lattices are balanced laterally by
   symmetry (q = 0), and this is where nearly all of them end;
3. stable (S > SOFT Y_MD) with q != 0 (disorder): Newton steps in (u, w) together with the
   fixed K (at most NEWTON_STEPS; one is usually enough), accepted when the next step is below
   the tolerances and the tetragonal solver's equilibrium check (forces, residual) and, where it
   applies, its saddle check pass;
4. soft (0 < S <= SOFT Y_MD), unstable (S <= 0), or step 3 gave up: the 1-D search of
   ``lateral_search`` along the force q (L_x > L_y where q = 0 by symmetry) for the root of q at
   the balance u*(w) (dE*/dw = -V q along u*(w)), stepping out from FIRST_UNSTABLE_STEP until q
   changes sign, then Brent's method; a soft start is accepted if q is restoring at that
   distortion, an unstable one never. The accepted balance is re-solved by the tetragonal
   solver (checks at that box) and has q falling through zero (S > 0 by the secant):
   with K_uu > 0 from the inner bracket's orientation, a minimum of E*.

Tolerances: strain_tol, absolute, in w (the relaxation's force tolerance is derived from
strain_tol and sets the noise of q; a finer lateral tolerance would chase it); in u that of the
tetragonal solver: strain_tol, or 1e-3 of the tetragonal strain where that is smaller.

Outcomes as ``quasistatic`` (the inner solve's status where it ends there): ``converged``,
``contact``, ``clamped`` (also: q keeps pushing until the laterally distorted structure
touches), ``not-converged``, ``failed``; strain and lateral_ratio NaN unless an equilibrium.
Measured (benchmarks/orthorhombic_scan.py, N = 27-108): perfect lattices 1 force call more
than the tetragonal solve, disordered ones (delta = 0.5) ~1.5 times its calls.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from kernel.constants import EQUILIBRIUM_STATUSES
from kernel.forcefield import EwaldTuner, Model, pressure_tensor

from .budget import MIN_STRAIN_TOL, BudgetExceeded
from .contact import first_contact_field
from .lateral import orthorhombic_start
from .lateral_search import (FIRST_UNSTABLE_STEP, NEWTON_STEPS, Balance, Balances, Unbalanced,
                             search_lateral)
from .balance import equilibrium_check as _equilibrium_check
from .bracket import Stop as _Stop
from .quasistatic import _record, begin_solve, checked_displacement, resolved_f_tol
from .saddle import saddle_check as _saddle_check
from .relaxed import AffineOverlap, RelaxedIntoContact
from .result import StrainResult, zero_field_result

__all__ = ["solve_orthorhombic", "LATERAL_STEP", "SOFT"]

LATERAL_STEP = 1e-3
"""Forward-difference step in w of the lateral check [1]. Measured: S and K_uw agree to
~1e-4 relative for h = 1e-4..3e-3 on BCC, FCC and SC with delta = 0.5 (relaxation noise and
the curvature of the stresses both small at this step)."""

SOFT = 1e-3
"""Reduced lateral stiffness S (in units of Y_MD) up to which the tetragonal balance is not
taken as stable without a look at a finite distortion (``lateral_search``). The elastic value
is Y_MD / 3 on cubic lattices and falls to ~0.005 Y_MD on strongly distorted ones (FCC at
ell = 2.5); the finite difference resolves S to ~1e-5 Y_MD."""


def _axial_stiffness(bal, model):
    """K_uu = -dg/du [Pa] at a balance: the secant from its path's start (g at the start over
    the log strain to the root), the elastic Y_MD where the start is the root itself."""
    lam0, g0, _ = bal.path.visited[0]
    du = math.log(bal.lam / lam0)
    k = g0 / du if du != 0.0 else math.nan
    return k if math.isfinite(k) and k > 0 else model.Y_MD


def _lateral_check(bals, bal, h=LATERAL_STEP):
    """(K, h): K [Pa] at a balance (module docstring, step 2); the step shrinks 8-fold, at
    most twice, where the probe touches; K None if it still does."""
    for _ in range(3):
        try:
            _, _, gw, qw = bals.state_at(bal, bal.lam, bal.r * math.exp(h))
        except (AffineOverlap, RelaxedIntoContact):
            h /= 8.0
            continue
        kuw, kww = -(gw - bal.g) / h, -(qw - bal.q) / h
        return np.array([[_axial_stiffness(bal, bals.model), kuw], [kuw, kww]]), h
    return None, h


def _reduced(K) -> float:
    """The reduced lateral stiffness S = K_ww - K_uw^2 / K_uu [Pa] (K_ww where K_uu <= 0)."""
    return float(K[1, 1] - K[0, 1] ** 2 / K[0, 0] if K[0, 0] > 0 else K[1, 1])


def _newton(K, S, g, q):
    """(du, dw) of the Newton step K (du, dw) = (g, q), through the Schur complement S."""
    kuu = K[0, 0] if K[0, 0] > 0 else math.inf
    dw = (q - K[0, 1] * g / kuu) / S
    return (g - K[0, 1] * dw) / kuu, dw


def _k_text(K, S, model):
    return (f"K = [[{K[0, 0]:.4g}, {K[0, 1]:.4g}], [{K[1, 0]:.4g}, {K[1, 1]:.4g}]] Pa, reduced "
            f"lateral stiffness S = {S:.4g} Pa ({S / model.Y_MD:.4g} Y_MD)")


def _series(bals):
    """Every relaxed state visited, in order: lam, r, strain, lateral_ratio, dP, dP_lateral."""
    rows = []
    r0 = bals.model.box0[0] / bals.model.box0[1]
    for path in bals.paths:
        for lam, dp, _ in path.visited:
            box = path.box(lam)
            P = pressure_tensor(path.states[lam].ev, box)
            r = (box[0] / box[1]) / r0
            rows.append((lam, r, dp, P[0, 0] - P[1, 1]))
    arr = np.array(rows, float).reshape(-1, 4)
    return {"lam": arr[:, 0], "r": arr[:, 1], "strain": arr[:, 0] - 1.0,
            "lateral_ratio": arr[:, 1] - 1.0, "dP": arr[:, 2], "dP_lateral": arr[:, 3]}


def _at_stop(bals, path, status, message) -> Balance:
    """A Balance for a stop that is no balance: the last state ``path`` visited."""
    lam = path.visited[-1][0]
    m0, m = bals.model.box0, path.model.box0
    return Balance(float((m[0] / m[1]) / (m0[0] / m0[1])), _Stop(status, message, lam, np.nan),
                   path, math.nan, math.nan)


def _finish(bals, bal, *, record, first_contact, first_path, lateral_err, extra,
            coupling=0.0):
    """The StrainResult of ``bal``'s relaxed state with its stop's status and message (contact
    with its first-contact field from the start path), lateral_ratio and the details. The
    strain error adds the lateral error carried over by the coupling |K_uw / K_uu| (the
    balance in u moves by that times the error in w)."""
    P = pressure_tensor(bal.state.ev, bal.path.box(bal.lam))
    det = {"relax": "orthorhombic", "r": bal.r, "P_xx": float(P[0, 0]), "P_yy": float(P[1, 1]),
           "P_zz": float(P[2, 2]), "residual_dP_lateral": float(P[0, 0] - P[1, 1]),
           "n_relax_steps": sum(p.n_relax for p in bals.paths),
           "n_boxes": sum(len(p.visited) for p in bals.paths),
           "n_stability_evals": sum(p.check_calls for p in bals.paths)} | extra
    res = _record(bals.rec, bal.path, bal.stop, False, False, det)
    e_fc, message = res.E_first_contact, res.message
    if res.status == "contact" and first_contact:
        try:
            e_fc, res.details["first_contact_evals"] = first_contact_field(first_path)
            message += f"; first contact at E = {e_fc:.4g} V/m"
        except BudgetExceeded as exc:
            message += f"; first-contact field not found: {exc}"
    lateral, err = bal.r - 1.0, lateral_err
    strain_err = res.strain_err
    if res.status not in EQUILIBRIUM_STATUSES:
        res.details["lateral_ratio_at_stop"] = lateral
        lateral, err = math.nan, math.nan
    elif coupling > 0:
        strain_err = math.hypot(strain_err, bal.lam * coupling * err / bal.r)
    return dataclasses.replace(res, message=message, E_first_contact=float(e_fc),
                               strain_err=float(strain_err),
                               lateral_ratio=float(lateral), lateral_ratio_err=float(err),
                               series=_series(bals) if record else None,
                               n_force_evals=bals.rec.n_force_evals,
                               wall_time=bals.rec.elapsed())


def _nothing(rec, status, message) -> StrainResult:
    """A result without any relaxed state: the start box, strain and lateral ratio NaN."""
    m = rec.model
    res = rec.result(strain=np.nan, strain_err=np.nan, status=status, message=message,
                     box=m.box0, positions=m.positions0, details={"relax": "orthorhombic"})
    return dataclasses.replace(res, lateral_ratio=math.nan, lateral_ratio_err=math.nan)


def _with_message(bal, message, status=None) -> Balance:
    stop = dataclasses.replace(bal.stop, message=message, status=status or bal.stop.status)
    return dataclasses.replace(bal, stop=stop)


def _newton_2d(bals, first, K, S, tol_u, tol):
    """Step 3: (accepted Balance, |last dw|) or (None, why the search takes over)."""
    model = bals.model
    cur = first
    for it in range(1, NEWTON_STEPS + 1):
        du, dw = _newton(K, S, cur.g, cur.q)
        lam, r = cur.lam * math.exp(du), cur.r * math.exp(dw)
        try:
            path, st, g, q = bals.state_at(cur, lam, r)
        except (AffineOverlap, RelaxedIntoContact) as exc:
            return None, f"Newton step {it} touched ({type(exc).__name__})"
        cur = Balance(r, _Stop("converged", "", lam, np.nan), path, g, q, robust=False)
        du, dw = _newton(K, S, g, q)
        if abs(du) < tol_u and abs(dw) < tol:
            break
    else:
        return None, f"{NEWTON_STEPS} Newton steps left a step ({du:.2e}, {dw:.2e})"
    why = _equilibrium_check(path, path.model, st, bals.strain_tol)
    if why is not None:
        return None, why
    msg = (f"{it} Newton step(s) in (ln L_z, ln L_x/L_y) with K: next step ({du:.2e}, {dw:.2e}) "
           f"below ({tol_u:.2g}, {tol:g}); residuals P_z - P_xy {g:.3e} Pa, P_xx - P_yy "
           f"{2 * q:.3e} Pa")
    if bals.stability_check is True:
        stop, restart = _saddle_check(path, path.model, lam, st, msg)
        if restart is not None:
            return None, "the positions at the Newton balance are a saddle"
        msg = stop.message
    err = math.hypot(tol_u, abs(g) / model.Y_MD)
    return dataclasses.replace(cur, stop=_Stop("converged", msg, lam, err)), abs(dw)


def _run(bals, lam0, r0, x0, warm, record, first_contact):
    """Steps 1-4 of the module docstring; the StrainResult."""
    model, rec, tol = bals.model, bals.rec, bals.strain_tol
    done = dict(record=record, first_contact=first_contact)
    try:
        first = bals.balance(r0, lam0, x0, warm)
    except Unbalanced as exc:
        r, stop, path = exc.args
        if stop is None:          # the start overlaps
            raise AffineOverlap(lam0) from None
        if not path.states:       # out of budget before the first state
            return _nothing(rec, "not-converged", stop.message)
        return _finish(bals, Balance(r, stop, path, math.nan, math.nan), first_path=path,
                       lateral_err=math.nan, extra={}, **done)
    done["first_path"] = first.path
    if bals.stability_check == "auto":
        # "auto" checks perfect lattices (no relaxation needed): decided by the tetragonal
        # solve, since a later box reached from a relaxed state may need none either
        bals.stability_check = bool(sum(p.n_relax for p in bals.paths) == 0
                                    and model.electrostatics)
    n0 = rec.n_force_evals
    K, h = _lateral_check(bals, first)
    extra = {"tetragonal_strain": first.lam - 1.0, "tetragonal_lateral_ratio": r0 - 1.0,
             "lateral_hessian": None if K is None else K.tolist(), "lateral_step": h}
    msg = first.stop.message + "; orthorhombic: "

    def evals():
        return {"lateral_check_evals": rec.n_force_evals - n0}

    if K is None:
        return _finish(bals, _with_message(first, msg + (
            f"lateral stability not established (boxes {LATERAL_STEP:g} down to {h:.1e} "
            f"beside the balance touch)")), lateral_err=math.nan,
            extra=extra | evals() | {"tetragonal_stable": None}, **done)
    S = _reduced(K)
    done["coupling"] = abs(K[0, 1] / K[0, 0])
    extra |= {"lateral_stiffness": S, "tetragonal_stable": bool(S > 0)}
    msg += _k_text(K, S, model)
    u_step = abs(math.log(first.lam / first.path.visited[0][0]))
    tol_u = min(tol, max(1e-3 * u_step, MIN_STRAIN_TOL))
    if S > SOFT * model.Y_MD:
        du, dw = _newton(K, S, first.g, first.q)
        if abs(dw) < tol:
            return _finish(bals, _with_message(first, msg + (
                f"; Newton step {dw:.2e} in ln(L_x/L_y) below {tol:g}: the tetragonal balance "
                f"is the orthorhombic one ({rec.n_force_evals - n0} force calls)")),
                lateral_err=first.r * max(abs(dw), tol),
                extra=extra | evals() | {"lateral_stiffness_final": S, "n_balances": 1},
                **done)
        bal, note = _newton_2d(bals, first, K, S, tol_u, tol)
        if bal is not None:
            return _finish(bals, _with_message(bal, msg + f"; {bal.stop.message}; tetragonal "
                                               f"balance at strain {first.lam - 1:.6e}"),
                           lateral_err=bal.r * max(note, tol),
                           extra=extra | evals() | {"lateral_stiffness_final": S,
                                                    "n_balances": 1}, **done)
        msg += f"; Newton in (u, w) gave up ({note}): search in L_x/L_y"
        d = 1.0 if dw > 0 else -1.0
        first_step = (du, dw)
    else:
        msg += (f"; soft (S <= {SOFT:g} Y_MD): q at a lateral distortion of "
                f"{FIRST_UNSTABLE_STEP:g} decides" if S > 0 else
                "; the tetragonal balance is unstable to an orthorhombic distortion")
        d = -1.0 if first.q < -1e-3 * model.Y_MD * tol else 1.0
        first_step = (0.0, d * FIRST_UNSTABLE_STEP)
    try:
        out = search_lateral(bals, first, d=d, first_step=first_step, first_ok=S > 0,
                             kuu=K[0, 0], tol=tol, tol_u=tol_u)
    except Unbalanced as exc:
        r, stop, path = exc.args
        last = next(p for p in bals.paths[::-1] if p.states)
        why = stop.message if stop is not None else "the structure touches"
        return _finish(bals, _at_stop(bals, last, "not-converged", msg + (
            f"; search in L_x/L_y at lateral ratio {r - 1:.4e}: {why}")),
            lateral_err=math.nan, extra=extra | evals(), **done)
    extra |= evals() | {"n_balances": out.n_balances}
    bal = out.balance
    if bal is None:
        last = next(p for p in bals.paths[::-1] if p.states)
        return _finish(bals, _at_stop(bals, last, "clamped", msg + f"; {out.why}"),
                       lateral_err=math.nan, extra=extra, **done)
    extra["lateral_stiffness_final"] = float(-out.slope)   # -dq/dw at the balance
    which = ("the tetragonal balance" if bal is first else
             f"lateral ratio {bal.r - 1:.6e} (tetragonal balance at strain {first.lam - 1:.6e})")
    return _finish(bals, _with_message(bal, msg + (
        f"; search in L_x/L_y: {out.n_balances} balances, accepted {which}: secant stiffness "
        f"-dq/dw = {-out.slope:.4g} Pa, step {out.step:.2e} below {tol:g}; {bal.stop.message}")),
        lateral_err=bal.r * out.step, extra=extra, **done)


def solve_orthorhombic(model: Model, *, strain_tol=1e-6, f_tol=None, max_relax_steps=None,
                       max_expansions=40, max_saddle_restarts=2, max_branch_restarts=4,
                       record=False, start=None, stability_check="auto",
                       initial_displacement=None, first_contact=True, max_force_evals=20_000,
                       max_seconds=None) -> StrainResult:
    """Temperature-zero balance P_xx = P_yy = P_zz with L_x, L_y, L_z free at constant volume
    (see module docstring). The options are ``solve_quasistatic``'s, with these differences:

    start : (positions, box) or a StrainResult with any constant-volume orthorhombic box
        (L_x L_y L_z = V; e.g. L_x / L_y = 1.02 with positions mapped affinely).
    strain_tol : also the absolute tolerance of ln(L_x / L_y).
    max_expansions : also the steps out of the search in L_x / L_y (``lateral_search``).
    initial_displacement : the warm start of the first (tetragonal) balance only.
    record : ``series`` with every relaxed state visited: lam, r, strain, lateral_ratio, dP
        (P_zz - P_xy), dP_lateral (P_xx - P_yy) [Pa].

    The result has lateral_ratio = r - 1 and lateral_ratio_err [1]; its strain_err includes the
    lateral error carried over by |K_uw / K_uu|. ``details``: relax ("orthorhombic"),
    tetragonal_strain (the balance at the start's ratio), lateral_hessian K [Pa] there,
    lateral_stiffness S [Pa] there, tetragonal_stable (S > 0), lateral_stiffness_final (S, or
    the secant -dq/dw [Pa] at the accepted balance), n_balances, lateral_check_evals (force
    calls after the tetragonal solve), P_xx, P_yy, P_zz [Pa], residual_dP_lateral
    (P_xx - P_yy) [Pa], r.
    """
    rec, strain_tol, max_relax_steps, limits = begin_solve(
        model, max_force_evals=max_force_evals, max_seconds=max_seconds, strain_tol=strain_tol,
        f_tol=f_tol, max_relax_steps=max_relax_steps, max_expansions=max_expansions,
        stability_check=stability_check, max_saddle_restarts=max_saddle_restarts,
        max_branch_restarts=max_branch_restarts)
    if not model.electrostatics and start is None:
        return dataclasses.replace(zero_field_result(rec), details={"relax": "orthorhombic"})
    lam0, r0, x0 = orthorhombic_start(model, start)
    initial_displacement = checked_displacement(initial_displacement, x0.shape)
    tuner = EwaldTuner(model)
    f_tol = resolved_f_tol(model, f_tol, strain_tol, tuner, lam0)
    bals = Balances(model, rec, tuner, f_tol, max_relax_steps, strain_tol, limits,
                    stability_check)
    try:
        return _run(bals, lam0, r0, x0, initial_displacement, record, first_contact)
    except Exception as exc:   # kernel errors: failed; the budget: not-converged
        status = "not-converged" if isinstance(exc, BudgetExceeded) else "failed"
        msg = str(exc) if status == "not-converged" else f"{type(exc).__name__}: {exc}"
        last = next((p for p in bals.paths[::-1] if p.states), None)
        if last is None:
            return _nothing(rec, status, msg)
        return _finish(bals, _at_stop(bals, last, status, msg), record=record,
                       first_contact=False, first_path=last, lateral_err=math.nan, extra={})
