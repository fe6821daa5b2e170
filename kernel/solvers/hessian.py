"""A sparse approximation of the energy Hessian, the metric of the Newton relaxation (``newton``).

H ~ K_springs + K_core + K_dipoles,near: the spring network (any ``spring_laws`` law, graded
springs with their weights) and the repulsive core exactly (their pair Hessians
U'' n n^T + (U'/r)(I - n n^T), tension terms included; polydisperse pairs at their own contact
distance R_i + R_j), and the dipole-dipole
interaction of the pairs closer than ``r_near`` as the bare pair U = A (1 - 3 cos^2 theta) / r^3,
A = prefactor mu_i mu_j (z-dipoles). What is left out, the far dipolar field and its Ewald and
boundary parts, has curvatures of order prefactor mu^2 / r^5 at r >= r_near: at the paper's
parameters below 1 % of chi at r_near = 3 sigma, so the Newton iteration converges linearly by
that factor or better per step.
"""
from __future__ import annotations

import numpy as np

from kernel import core
from kernel.lattice import close_pairs
from kernel.spring_laws import pair_energy_force
from kernel.springs import pair_stiffness_matrix
from kernel.space import minimum_image, wrap

__all__ = ["approximate_hessian", "close_pairs", "R_NEAR"]

R_NEAR = 3.0
"""Range [sigma] of the dipolar pairs in the approximate Hessian."""


def _central_blocks(d, u2, u1_over_r):
    """U'' n n^T + (U'/r)(I - n n^T) per pair."""
    r = np.sqrt(np.sum(d * d, axis=1))
    nn = (d / r[:, None])[:, :, None] * (d / r[:, None])[:, None, :]
    return u2[:, None, None] * nn + u1_over_r[:, None, None] * (np.eye(3)[None] - nn)


def dipole_pair_blocks(d, a):
    """Hessian blocks d^2U/dd_a dd_b (M,3,3) [N/m] of U = a (1/r^3 - 3 z^2/r^5) [J], d (M,3) [m],
    a (M,) [J m^3] = prefactor mu_i mu_j."""
    r2 = np.sum(d * d, axis=1)
    r = np.sqrt(r2)
    z = d[:, 2]
    r5, r7, r9 = r ** 5, r ** 7, r ** 9
    eye = np.eye(3)[None]
    dd = d[:, :, None] * d[:, None, :]
    ez = np.zeros_like(d)
    ez[:, 2] = 1.0
    zd = ez[:, :, None] * d[:, None, :]
    h = (-3.0 / r5 + 15.0 * z * z / r7)[:, None, None] * eye
    h += (15.0 / r7 - 105.0 * z * z / r9)[:, None, None] * dd
    h += (-6.0 / r5)[:, None, None] * (ez[:, :, None] * ez[:, None, :])
    h += (30.0 * z / r7)[:, None, None] * (zd + np.swapaxes(zd, 1, 2))
    return a[:, None, None] * h


def approximate_hessian(model, positions, box):
    """Sparse symmetric (3N,3N) approximate Hessian [N/m] at ``positions`` (see module doc)."""
    n = model.n
    x = wrap(positions, box)
    bonds = np.asarray(model.bonds, np.int64)
    d = minimum_image(x[bonds[:, 0]] - x[bonds[:, 1]], box)
    r = np.sqrt(np.sum(d * d, axis=1))
    if model.spring_law == "hookean":    # the same arithmetic as the general law, fewer calls
        stiffness, tension = np.full(len(r), model.chi), model.chi * (r - model.rest)
    else:
        _, tension, stiffness = pair_energy_force(r, model.rest, chi=model.chi,
                                                  law=model.spring_law,
                                                  max_extension=model.max_extension)
    if model.bond_weights is not None:     # every law is linear in its spring constant
        stiffness, tension = stiffness * model.bond_weights, tension * model.bond_weights
    H = pair_stiffness_matrix(bonds, _central_blocks(d, stiffness, tension / r), n)
    pairs, dp = close_pairs(x, box, max(R_NEAR * model.sigma, model.core.r_cut))
    if len(pairs):
        rp = np.sqrt(np.sum(dp * dp, axis=1))
        inner = rp < model.core.pair_r_cut(pairs)
        if np.any(inner):
            rc = rp[inner]
            contact = None if model.core.radii is None else model.core.contact(pairs[inner])
            k = core.contact_stiffness(rc, params=model.core, contact=contact)
            f = core.pair_force(rc, params=model.core, contact=contact)          # -U'
            H = H + pair_stiffness_matrix(pairs[inner], _central_blocks(dp[inner], k, -f / rc), n)
        if model.electrostatics:
            a = model.prefactor * model.mu[pairs[:, 0]] * model.mu[pairs[:, 1]]
            H = H + pair_stiffness_matrix(pairs, dipole_pair_blocks(dp, a), n)
    return H.tocsr()
