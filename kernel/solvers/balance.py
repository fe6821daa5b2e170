"""Is Brent's root a balance? The checks at the root of g = P_z - P_xy.

``equilibrium_check``: the relaxed forces below f_tol and the residual |P_z - P_xy| within
RESIDUAL_FACTOR strain_tol times the slope of g (Y_MD, or the steeper slope of a continuous
branch: pairs pressed into the stiff core). ``straddle``/``branch_jump``: a sign change of g
between neighbouring relaxed states with different contacts and a secant far steeper than just
outside is a jump (a contact that forms or releases at that box), no balance; the search
restarts past it.
"""
from __future__ import annotations

import numpy as np

__all__ = ["RESIDUAL_FACTOR", "SLOPE_JUMP", "equilibrium_check", "forces_ok", "straddle",
           "branch_jump"]

RESIDUAL_FACTOR = 10.0
"""A balance point's |P_z - P_xy| may be at most this many times Y_MD strain_tol."""


def equilibrium_check(path, model, state, strain_tol, slope=None) -> str | None:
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


def straddle(path, root):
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


def branch_jump(path, near, far):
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



def forces_ok(path, state) -> bool:
    f = state.ev.forces
    return float(np.sqrt(np.max(np.sum(f * f, axis=1)))) < path.f_tol
