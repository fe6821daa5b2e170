"""The field of the first contact: the smallest E at which a relaxed pair enters the core.

Definition: relax the start structure in the start box (lam_start) at the field E'; E_first_contact
is the smallest E' for which that relaxation ends with a pair inside the core's skin
(r < sigma (1 + skin); polydisperse pairs r < R_i + R_j + skin sigma). Dipoles scale as E (also with mutual induction), so the trial models are
the task's model with mu scaled by E'/E and the same core and Ewald parameters (the relative
Ewald error does not depend on mu).

Search: bisection in E^2 on [0, E] (no pair is in contact at E' = 0: the starting structures
keep every pair beyond the core), to a relative width ``rtol`` in E (default 1 %: about 7
relaxations; no count of its own: the solve's budget bounds it). Each trial starts from the
relaxed state of the largest contact-free field found so
far (a continuation in the field, so the contact-free branch is followed up to its end) and stops
as soon as a pair reaches the core. Cost: a few Newton steps per contact-free trial, fewer per
contact trial; measured in ``details["first_contact_evals"]``.

The start box is used for every trial: at the paper's parameters the strain (1e-4) moves pair
distances by far less than the bisection's resolution; for soft matrices with strains of
percents the value belongs to the start box, not to the balance box of each field.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from kernel.space import wrap

from .relaxed import contact_stop

__all__ = ["first_contact_field"]


MIN_FIELD_FRACTION = 1e-8
"""The bisection ends when even E' = 1e-8 E still pulls a pair in: the dipolar forces there are
1e-16 of the task's, below what double precision resolves next to them (and the starting
structures keep every pair beyond the core at E' = 0)."""


def first_contact_field(path, *, rtol=1e-2):
    """E_first_contact [V/m] of ``path.model`` (see module docstring) and the number of force
    calls it took. path : a RelaxedPath of the solve (its origin's start, tuner, recorder and
    tolerances are used). The bisection runs until its width is rtol E_first_contact (or E'
    reaches MIN_FIELD_FRACTION E); every trial's force calls count in the solve's budget."""
    path = path.origin
    model = path.model
    rec = path.rec
    n0 = rec.n_force_evals
    E = model.E
    lam = path.lam_start
    box = path.box(lam)
    params = path.tuner.params(box)
    lo2, hi2 = 0.0, E * E
    x_lo = path.x_start
    warm = path._warm(box)
    while math.sqrt(hi2) - math.sqrt(lo2) > rtol * math.sqrt(hi2):
        if math.sqrt(hi2) < MIN_FIELD_FRACTION * E:
            break
        e2 = 0.5 * (lo2 + hi2)
        et = math.sqrt(e2)
        trial = dataclasses.replace(model, E=et, mu=model.mu * (et / E))
        ffn = rec.force_function(box, params, model=trial)
        # the linear-response part of the warm start scales as E^2; capped as on the path
        # (the linear displacement of a pair that snaps in would overlap it)
        x0 = wrap(path._capped(x_lo, warm * (e2 / (E * E)), box) if lo2 == 0.0 else x_lo, box)
        res = path.relax(ffn, x0, box, stop_fn=contact_stop, model=trial)
        if res.aux.core_info.n_contacts > 0:
            hi2 = e2
        elif res.converged:
            lo2, x_lo = e2, res.positions
        else:                      # neither: the trial did not settle; count it as contact
            hi2 = e2
    return float(np.sqrt(hi2)), rec.n_force_evals - n0
