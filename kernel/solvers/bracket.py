"""The balance search along the tetragonal path: the bracket of the sign change of g.

From lam_start + step, secant steps (at least doubling) never past the box where the affinely
stretched start presses a pair beyond the load the core holds (``hold_limits``; moved where a
probe overlaps), until g = P_z - P_xy changes sign; at most ``max_expansions`` steps (a
``solve_quasistatic`` option; the message names it). ``Stop`` is how a solve ends (status,
message, the box reported, the strain error).

Why the core's hold and not its skin: a lattice that collapses uniformly (SC at Y = 300 Pa from
~175 MV/m, vacuum-box-center) brings every column into the skin at one box; its balance is
inside the skin, where the cores carry the dipolar load of the chains (about f_dip per pair,
within the 10 F_c the core holds). Stopping where the start enters the skin called that
contact equilibrium "clamped" (SC N = 1000 at 200 and 250 MV/m: "touches (lam -> 0.2562)").
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import dataclasses

from kernel import core
from kernel.space import stretched_box, wrap

from .active import CORE_FORCE_LIMIT, hold_gap
from .path import factor_limits, stretch
from .relaxed import AffineOverlap, RelaxationFailed

__all__ = ["Stop", "Bracket", "bracket", "touching", "hold_limits", "LIMIT_RESOLUTION"]

LIMIT_RESOLUTION = 1e-5
"""The bracket gives up on a balance this close to the hold limit, relative to the path from the
start: the skin band in which the cores carry the load is narrow (SC at Y = 10-300 Pa,
250 MV/m: lam 0.2554-0.2562 on a path of 0.74 from lam = 1, the balance at 0.2561); at 1e-3
the bracket stopped at 0.2561 with g still negative and called the collapse "clamped"."""


@dataclass
class Stop:
    """How a solve ends: status, message, lam of the reported box, strain_err [1]."""

    status: str
    message: str
    lam: float
    strain_err: float


@dataclass
class Bracket:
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


def _recheck(path, lim, limits, hold, side):
    """(lim, g) when the contact limit ``lim`` was set by the overlap of a farther state's affine
    image and the nearest relaxed state now maps to ``lim`` without one: the limit goes back to
    the hold limit ``hold[side]``. None when ``lim`` is the hold limit or the image of the
    nearest state overlaps too (the step then halves towards the limit as before, and the
    structure touches there once the step is below the limit's resolution). An overlapping
    image costs one force call (no relaxation).

    Measured on fig6-strong random N = 1024, 150 MV/m, seeds 6 and 12: the image of the state at
    lam = 1 overlapped at lam = 1.0201 (1.0252), lateral neighbours pressed together by the
    1 % lateral contraction; every state relaxed on the way there kept P_z - P_xy > 0 (0.69 Pa
    at 1.02011) and the bracket stopped "clamped" at that limit."""
    if lim == hold[side]:
        return None
    try:
        g = path.g(lim)
    except AffineOverlap:
        return None
    limits[side] = hold[side]
    return lim, g


def hold_limits(model):
    """lam range in which the affinely stretched start presses no pair closer than the gap at
    which the core carries CORE_FORCE_LIMIT F_c (``active.hold_gap``): beyond it no balance
    with the cores can exist (module docstring)."""
    held = dataclasses.replace(model.core, skin=hold_gap(model) / model.core.sigma)

    def ok(lam):
        b = stretched_box(model.box0, lam)
        return core.outside_range(wrap(model.positions0 * stretch(lam), b), b, params=held)
    return factor_limits(ok)


def touching(b, lim) -> Stop:
    return Stop("clamped", f"no balance of P_z and P_xy before the structure touches and is "
                 f"pressed into its cores beyond the {CORE_FORCE_LIMIT:g} F_c they hold (lam -> {lim:.4f}): "
                 f"the dipolar attraction wins over the springs and the cores (E beyond the "
                 f"clamping field)", b, np.nan)


def bracket(path, lam_start, g0, step, limits, strain_tol, max_expansions):
    """A sign change of g around the balance point, searched from lam_start + step: Bracket,
    or a _Stop when the structure touches first or max_expansions is exceeded. limits: the
    contact limits {"lo", "hi"} of lam (moved when a probe overlaps)."""
    if abs(step) < strain_tol:
        step = math.copysign(strain_tol, step)
    hold = dict(limits)
    a, ga = lam_start, g0
    pr = _probe(path, a, lam_start + step, limits, strain_tol, lam_start)
    if pr is None:
        return touching(a, lam_start + step)
    b, gb = pr
    n_exp = 0
    while np.sign(gb) == np.sign(ga):
        # secant extrapolation, at least doubling the step, never past contact
        n_exp += 1
        if n_exp > max_expansions:
            return Stop("not-converged", f"no sign change of P_z - P_xy found after "
                         f"{max_expansions} bracket expansions (raise max_expansions)", b,
                        abs(b - a))
        d = b - a
        est = b - gb * d / (gb - ga) if gb != ga else math.inf
        if math.isfinite(est) and (est - b) * d > 0:
            nxt = b + math.copysign(max(2.0 * abs(est - b), strain_tol), d)
        else:            # secant points back (non-linear, or softening): double the step
            nxt = b + 2.0 * d
        side = "hi" if d > 0 else "lo"
        lim = limits[side]
        pr = None
        if (nxt - lim) * np.sign(d) >= 0:
            # a limit set by the overlap of a farther state's image: probed from here first
            pr = _recheck(path, lim, limits, hold, side)
            nxt = 0.5 * (b + lim)
            # within LIMIT_RESOLUTION of the path to the limit (or the tolerance): no balance
            if pr is None and abs(lim - b) < max(strain_tol,
                                                 LIMIT_RESOLUTION * abs(lim - lam_start)):
                return touching(b, lim)
        if pr is None:
            pr = _probe(path, b, nxt, limits, strain_tol, lam_start)
        if pr is None:
            return touching(b, limits["hi"] if d > 0 else limits["lo"])
        a, ga = b, gb
        b, gb = pr
    return Bracket(*((a, b) if a < b else (b, a)))
