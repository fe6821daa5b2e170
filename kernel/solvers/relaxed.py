"""Relaxed states along the tetragonal path, cached by the box parameter lam.

``RelaxedPath.state(lam)`` relaxes the positions with FIRE at the box lam (skipped when the max
force is already below tolerance, as on a perfect lattice, which is balanced by symmetry) and
returns the relaxed positions, the evaluation, g(lam) = P_z - P_xy [Pa] and the Ewald
parameters. Each relaxation starts from the nearest cached state mapped affinely to the new box
(the start itself for the first one).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from kernel import integrators
from kernel.forcefield import pressure_tensor
from kernel.space import stretched_box, wrap

from .path import stretch
from .result import pressure_difference

__all__ = ["RelaxedState", "RelaxedPath", "AffineOverlap", "RelaxedIntoContact", "contact_stop"]


class AffineOverlap(Exception):
    """The affinely stretched configuration overlaps: a box beyond contact. args: (lam,)."""


class RelaxedIntoContact(Exception):
    """Relaxation at a box pulled pairs into the core: dipolar clamping. args: (lam, CoreInfo)."""


class RelaxedState(NamedTuple):
    """positions (N,3) [m], evaluation, dP = P_z - P_xy [Pa], Ewald parameters."""

    positions: np.ndarray
    ev: object
    dP: float
    params: object


def contact_stop(state):
    """FIRE stop function: ends the descent when a pair is inside the core's skin."""
    ci = state.aux.core_info
    if ci.n_contacts > 0:
        return f"{ci.n_contacts} pair(s) reached the core"
    return None


class RelaxedPath:
    """Relaxed states of ``model`` along the path (see module docstring).

    lam_start, x_start : the start (positions [m] at the box lam_start); tuner : EwaldTuner;
    rec : the solve's Recorder (counted, budget-checked force functions); f_tol [N],
    max_fire_steps : per relaxation; dt0 [s] : initial FIRE step.
    ``states`` lam -> RelaxedState; ``visited`` (lam, dP, n_contacts) in the order computed;
    ``n_fire`` FIRE steps in all; ``last_fire`` the last FIRE result (None if none ran).
    """

    def __init__(self, model, *, lam_start, x_start, tuner, rec, f_tol, max_fire_steps, dt0):
        self.model = model
        self.lam_start = lam_start
        self.x_start = x_start
        self.tuner = tuner
        self.rec = rec
        self.f_tol = f_tol
        self.max_fire_steps = max_fire_steps
        self.dt0 = dt0
        self.states: dict[float, RelaxedState] = {}
        self.visited: list[tuple[float, float, int]] = []
        self.n_fire = 0
        self.last_fire = None

    def box(self, lam):
        return stretched_box(self.model.box0, lam)

    def _affine_start(self, lam, box):
        if self.states:
            near = min(self.states, key=lambda q: abs(q - lam))
            x0 = self.states[near].positions * stretch(lam / near)
        else:
            x0 = self.x_start * stretch(lam / self.lam_start)
        return wrap(x0, box)

    def relax(self, ffn, x0, box):
        """FIRE from x0 at ``box`` until max |F| < f_tol or a pair reaches the core."""
        res = integrators.fire_minimize(ffn, x0, dt0=self.dt0, f_tol=self.f_tol,
                                        max_steps=self.max_fire_steps, masses=self.model.mass,
                                        shift_fn=lambda p: wrap(p, box), stop_fn=contact_stop)
        self.n_fire += res.n_steps
        return res

    def state(self, lam) -> RelaxedState:
        if lam in self.states:
            return self.states[lam]
        box = self.box(lam)
        x0 = self._affine_start(lam, box)
        params = self.tuner.params(box)
        ffn = self.rec.force_function(box, params)
        e, f, ev = ffn(x0)
        fmax = float(np.sqrt(np.max(np.sum(f * f, axis=1))))
        if ev.core_info.n_overlaps > 0:
            raise AffineOverlap(lam)     # the affine map of the nearest relaxed state overlaps
        if not (math.isfinite(e) and math.isfinite(fmax)):
            raise FloatingPointError(f"non-finite energy or force at lam = {lam!r}")
        x = x0
        if fmax >= self.f_tol:   # a perfect lattice is balanced by symmetry: no relaxation
            res = self.relax(ffn, x0, box)
            self.rec.counter[0] -= 1  # fire_minimize re-evaluates x0 (counted twice otherwise)
            if res.aux.core_info.n_contacts > 0:
                st = RelaxedState(res.positions, res.aux,
                                  pressure_difference(pressure_tensor(res.aux, box)), params)
                self.states[lam] = st
                self.visited.append((lam, st.dP, res.aux.core_info.n_contacts))
                raise RelaxedIntoContact(lam, res.aux.core_info)
            if not res.converged and not math.isfinite(res.max_force):
                raise FloatingPointError(f"relaxation at lam = {lam!r}: {res.message}")
            x, ev = res.positions, res.aux
            self.last_fire = res
        st = RelaxedState(x, ev, pressure_difference(pressure_tensor(ev, box)), params)
        self.states[lam] = st
        self.visited.append((lam, st.dP, ev.core_info.n_contacts))
        return st

    def g(self, lam) -> float:
        """P_z - P_xy [Pa] of the relaxed state at lam."""
        return self.state(lam).dP
