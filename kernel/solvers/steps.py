"""How far a relaxation step may go: the trust region of ``newton`` and the warm start's cap.

The core diverges at contact, so no step may bring a pair close to it; a Newton step that
predicts a large move of one soft mode must not throttle the rest. ``step_factors`` scales the
step particle by particle (each cluster of active pairs, ``active``, as one body):

- no particle moves more than ``max_step`` [m];
- no pair that is not active closes its gap r - (R_i + R_j) below half its value, nor below
  ``active.hold_gap`` (the gap of a pair pressed by the load the core holds): a pair that snaps
  into contact enters the skin, never deeper than the core is built for.

Factors are halved until every pair complies; a particle whose scaled move is below the
rounding of its coordinates (``resolution``) counts as standing still (the halving ends there,
derived from double precision, not from a count).
"""
from __future__ import annotations

import numpy as np

from .active import cluster_min, hold_gap
from .hessian import close_pairs

__all__ = ["resolution", "gap_scale", "step_factors"]


def resolution(box) -> float:
    """Smallest displacement [m] that changes a wrapped coordinate: 4 eps max(box)."""
    return 4.0 * float(np.finfo(float).eps) * float(np.max(box))


def gap_scale(x, dx, box, sigma, reach, floor=np.inf, radii=None):
    """Largest s in (0, 1] (halving) for which no close pair's gap r - sigma shrinks below half
    of min(its value, floor [m]); with ``radii`` (N,) [m] the gap is r - (R_i + R_j) (pairs
    searched within sigma + reach). Halving ends when the scaled step moves no particle by
    more than ``resolution``."""
    pairs, d = close_pairs(x, box, sigma + reach)
    if len(pairs) == 0:
        return 1.0
    contact = sigma if radii is None else radii[pairs[:, 0]] + radii[pairs[:, 1]]
    gap = np.sqrt(np.sum(d * d, axis=1)) - contact
    ddx = dx[pairs[:, 0]] - dx[pairs[:, 1]]
    big = float(np.sqrt(np.max(np.sum(dx * dx, axis=1))))
    s, tiny = 1.0, resolution(box)
    while s * big > tiny:
        new = np.sqrt(np.sum((d + s * ddx) ** 2, axis=1)) - contact
        if np.all(new >= 0.5 * np.minimum(gap, floor)):
            return s
        s *= 0.5
    return s


def _gap_pairs(model, x, box, near, reach, active_keys):
    """(pairs, d) of the pairs that are not active and within contact + reach."""
    radius = model.core.r_cut - model.core.width + reach
    if radius > near.radius:
        pairs, d = close_pairs(x, box, radius)
    else:
        inside = np.sum(near.d * near.d, axis=1) < radius * radius
        pairs, d = near.pairs[inside], near.d[inside]
    if len(pairs) and len(active_keys):
        keep = ~np.isin(pairs[:, 0] * model.n + pairs[:, 1], active_keys)
        pairs, d = pairs[keep], d[keep]
    return pairs, d


def step_factors(model, x, box, dx, act, near, max_step):
    """Per-particle factors (N,) in (0, 1] for the step dx (N, 3) [m] (module docstring);
    act: the ``active.ActiveSet``, near: the ``hessian.Near`` pairs of x."""
    n = model.n
    norms = np.sqrt(np.sum(dx * dx, axis=1))
    fac = cluster_min(act.labels, np.minimum(1.0, max_step / np.maximum(norms, 1e-300)))
    reach = 2.0 * float(np.max(norms * fac)) + model.core.width
    pairs, d = _gap_pairs(model, x, box, near, reach, act.keys(n) if act.m else ())
    if len(pairs) == 0:
        return fac
    i, j = pairs[:, 0], pairs[:, 1]
    contact = model.core.contact(pairs) if model.core.radii is not None else model.sigma
    gap = np.sqrt(np.sum(d * d, axis=1)) - contact
    floor = np.maximum(0.5 * gap, np.minimum(gap, hold_gap(model)))
    tiny = resolution(box)
    while True:
        new = np.sqrt(np.sum((d + fac[i, None] * dx[i] - fac[j, None] * dx[j]) ** 2,
                             axis=1)) - contact
        moving = np.maximum(fac[i] * norms[i], fac[j] * norms[j]) > tiny
        bad = (new < floor) & moving
        if not np.any(bad):
            return fac
        half = 0.5 * np.minimum(fac[i[bad]], fac[j[bad]])
        np.minimum.at(fac, i[bad], half)
        np.minimum.at(fac, j[bad], half)
        fac = cluster_min(act.labels, fac)
