"""Pairs held at the core as an active set of distance constraints (the Newton relaxation's
treatment of contacts, ``newton``).

A pair inside the core's skin (r < R_i + R_j + w) is *active*: its core force is replaced, in
the Newton model only, by a distance constraint with multiplier nu (the contact force, > 0
repulsive). The multipliers are the least-squares balance of every other force on the pair,

    nu = argmin | F_soft + J^T nu |,   F_soft = F - J^T f_core(r),

with J (M, 3N) the constraint gradients (n at i, -n at j, n = (x_i - x_j) / r). At an
equilibrium they equal the core forces exactly, so the model below is then the exact Hessian.
A pair whose multiplier is not repulsive (nu <= 0: the other forces pull it apart) is
*released*: it leaves the set and the core is left out of the model for it (the core and the
other forces both push it out of the skin).

Why not the core's own Hessian: a pair pressed deeper than its balance (a Newton step that
overshot into the core) carries a core force many times the load it balances, and the core's
tangential term -f/r (I - n n^T) then makes the Hessian indefinite (measured: -0.78 N/m, 5000
chi, on the 2 particles of such a pair in random N = 128 at Y = 300 Pa, 250 MV/m); a shift that
makes it positive damps every particle. With nu in place of f the tangential term is the one of
the balanced pair, and the radial target follows the core's load law: the pair is sent to the
gap h*(nu) = w (1 + nu / F_c)^(-1/(n+1)) (``core.gap_at_force``) with the core's stiffness
K = U''(h*) there, so one step puts it at its balance however far the power law is from its
tangent. The model of an active pair's core is U ~ -nu (r - r*) + K (r - r*)^2 / 2.

Every cluster of particles connected by active pairs moves as one body in the step control
(``cluster_min``) and is one block of the preconditioner (``pair_operator.BlockInverse``): the core's
stiffness (10^5-10^6 chi) lives inside the clusters, so inverting their blocks leaves the
conjugate gradients only the soft couplings between clusters.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sparse
from scipy.sparse.csgraph import connected_components

from kernel import core
from kernel.space import minimum_image

from .pair_jacobian import PairJacobian

__all__ = ["ActiveSet", "active_set", "jacobian", "project", "cluster_min", "hold_gap",
           "CORE_FORCE_LIMIT"]

CORE_FORCE_LIMIT = 10.0
"""Largest pair force the core holds, in units of its force scale F_c: ``forcefield.build_model``
chooses F_c so that pairs pressed by up to 10 F_c keep a gap above 0.83 of the skin. A pair
pressed harder is beyond what the model's hard spheres are built for: the collapse runs away."""

_REG = 1e-12
"""Relative regularisation of J J^T (its diagonal is 2): redundant contact loops make it
singular; 1e-12 picks the least-norm multipliers without moving the others measurably."""


@dataclass(frozen=True)
class ActiveSet:
    """The active pairs of one configuration (module docstring).

    pairs (M, 2), d (M, 3) [m] = x_i - x_j (minimum image), r (M,) [m], contact (M,) [m] the
    contact distances, f_core (M,) [N] their core forces, nu (M,) [N] the multipliers, target
    (M,) [m] = contact + h*(nu), stiffness (M,) [N/m] = U''(h*), J the ``PairJacobian``, labels (N,)
    the cluster of each particle, released: pairs in the skin left out (nu <= 0).
    """

    pairs: np.ndarray
    d: np.ndarray
    r: np.ndarray
    contact: np.ndarray
    f_core: np.ndarray
    nu: np.ndarray
    target: np.ndarray
    stiffness: np.ndarray
    J: object
    labels: np.ndarray
    released: int

    @property
    def m(self) -> int:
        return len(self.r)

    def keys(self, n) -> np.ndarray:
        """Pair keys i N + j (i < j) of the active pairs."""
        return self.pairs[:, 0] * n + self.pairs[:, 1]


def jacobian(pairs, unit, n) -> PairJacobian:
    """The (M, 3N) gradients of the pair distances: +unit at i, -unit at j."""
    return PairJacobian(pairs, unit, n)


def _least_squares(J, rhs):
    """(J J^T + reg) y = rhs."""
    return J.gram_solve(rhs, _REG)


def _labels(n, pairs):
    if len(pairs) == 0:
        return np.arange(n)
    g = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _contact_arg(params, contact):
    return None if params.radii is None else contact


def active_set(model, pairs, d, r, forces) -> ActiveSet:
    """The active set of the pairs (M, 2) at distances r [m] (vectors d [m]) given the total
    forces (N, 3) [N]: those inside the skin whose least-squares multiplier is repulsive."""
    p = model.core
    n = model.n
    contact = p.contact(pairs) if p.radii is not None else np.full(len(r), p.sigma)
    inside = r < contact + p.width
    pairs, d, r, contact = pairs[inside], d[inside], r[inside], contact[inside]
    f_core = core.pair_force(r, params=p, contact=_contact_arg(p, contact))
    released = 0
    while True:
        J = jacobian(pairs, d / r[:, None], n)
        nu = (_least_squares(J, -(J @ (forces.reshape(-1) - J.T @ f_core))) if len(r)
              else np.zeros(0))
        keep = nu > 0.0
        if np.all(keep):
            break
        released += int(np.count_nonzero(~keep))   # terminates: the set shrinks every pass
        pairs, d, r, contact, f_core = pairs[keep], d[keep], r[keep], contact[keep], f_core[keep]
    target = contact + core.gap_at_force(nu, params=p)
    stiffness = core.contact_stiffness(target, params=p, contact=_contact_arg(p, contact))
    return ActiveSet(pairs, d, r, contact, f_core, nu, target, stiffness, J, _labels(n, pairs),
                     released)


def hold_gap(model):
    """The smallest gap [m] a step may give a pair: that of a pair pressed with the load the
    core holds (CORE_FORCE_LIMIT F_c; beyond it the collapse runs away)."""
    return float(core.gap_at_force(CORE_FORCE_LIMIT * model.core.force_scale, params=model.core))


def project(x, box, act: ActiveSet, target, resolution):
    """x (N, 3) [m] moved by the least displacement that puts every active pair at the
    distance ``target`` (M,) [m] (Gauss-Newton on r(x) = target; quadratic, so a few passes
    reach ``resolution`` [m]): the second-order correction of a step that turns pairs about
    each other (a tangential move of t lengthens r by t^2 / 2r)."""
    i, j = act.pairs[:, 0], act.pairs[:, 1]
    prev = np.inf
    while True:
        d = minimum_image(x[i] - x[j], box)
        r = np.sqrt(np.sum(d * d, axis=1))
        c = r - target
        worst = float(np.max(np.abs(c)))
        if worst <= resolution or worst >= prev:    # reached, or rounding decides
            return x
        prev = worst
        J = jacobian(act.pairs, d / r[:, None], x.shape[0])
        x = x - (J.T @ _least_squares(J, c)).reshape(-1, 3)


def cluster_min(labels, values):
    """Each particle's value replaced by the smallest one of its cluster."""
    low = np.full(int(labels.max()) + 1, np.inf)
    np.minimum.at(low, labels, values)
    return low[labels]
