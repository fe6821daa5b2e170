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

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from kernel import core
from kernel.lattice import close_pairs
from kernel.spring_laws import pair_energy_force
from kernel.springs import pair_stiffness_matrix
from kernel.space import minimum_image, wrap

from . import neighbours
from .pair_operator import PairOperator

__all__ = ["approximate_hessian", "newton_hessian", "dipole_range", "close_pairs", "Near",
           "near_pairs", "R_NEAR"]

R_NEAR = 3.0
"""Range [sigma] of the dipolar pairs in the approximate Hessian, the smallest range of the
Newton model's."""

OMITTED_CURVATURE = 3.0
"""Fit of the soft-space norm of the dipolar curvature left out beyond r, in units of
A (sigma / r)^3 / sigma^5 (A = prefactor mu^2): 2.7-3.1 for r = 4-9.5 sigma, measured on a
relaxed contact state of random N = 128 at Y = 300 Pa, 250 MV/m against the finite-difference
Hessian of the full forces (projected on its modes below 100 chi)."""

RANGE_TOLERANCE = 0.25
"""Omitted curvature allowed in the Newton model, in units of chi: the Newton iteration then
contracts its error by about this factor per step on the softest modes (the softest modes of a
relaxed network are about chi)."""

RANGE_BOX_FRACTION = 0.45
"""The dipole range stays below this fraction of the shortest box side (minimum image)."""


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


@njit(cache=True)
def _dipole_blocks_loop(d, a):
    """``dipole_pair_blocks`` as one loop (the Newton model's many pairs: no temporaries)."""
    m = d.shape[0]
    out = np.empty((m, 3, 3))
    for k in range(m):
        x, y, z = d[k, 0], d[k, 1], d[k, 2]
        r2 = x * x + y * y + z * z
        r = math.sqrt(r2)
        r5 = r2 * r2 * r
        r7 = r5 * r2
        c0 = (-3.0 + 15.0 * z * z / r2) / r5
        c1 = (15.0 - 105.0 * z * z / r2) / r7
        c3 = 30.0 * z / r7
        v = (x, y, z)
        for i in range(3):
            for j in range(3):
                h = c1 * v[i] * v[j]
                if i == j:
                    h += c0
                if i == 2:
                    h += c3 * v[j]
                if j == 2:
                    h += c3 * v[i]
                if i == 2 and j == 2:
                    h -= 6.0 / r5
                out[k, i, j] = a[k] * h
    return out


@njit(cache=True)
def _central_blocks_loop(d, u2, u1_over_r):
    """``_central_blocks`` as one loop."""
    m = d.shape[0]
    out = np.empty((m, 3, 3))
    for k in range(m):
        r = math.sqrt(d[k, 0] ** 2 + d[k, 1] ** 2 + d[k, 2] ** 2)
        for i in range(3):
            for j in range(3):
                nn = d[k, i] * d[k, j] / (r * r)
                out[k, i, j] = u2[k] * nn + u1_over_r[k] * ((1.0 if i == j else 0.0) - nn)
    return out


def _spring_blocks(model, x, box, blocks=_central_blocks):
    """(bonds, blocks) of the spring network at x: any law, graded weights, tension included."""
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
    return bonds, blocks(d, stiffness, tension / r)


def _dipole_blocks(model, pairs, d, blocks=dipole_pair_blocks):
    return blocks(np.ascontiguousarray(d),
                  model.prefactor * model.mu[pairs[:, 0]] * model.mu[pairs[:, 1]])


def approximate_hessian(model, positions, box, *, r_near=None):
    """Sparse symmetric (3N,3N) approximate Hessian [N/m] at ``positions`` (see module doc):
    springs and core exact, dipoles of the pairs closer than ``r_near`` [m] (default
    R_NEAR sigma)."""
    n = model.n
    x = wrap(positions, box)
    r_near = R_NEAR * model.sigma if r_near is None else r_near
    bonds, sb = _spring_blocks(model, x, box)
    H = pair_stiffness_matrix(bonds, sb, n)
    pairs, dp = close_pairs(x, box, max(r_near, model.core.r_cut))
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
            if r_near < model.core.r_cut:      # the pair search went out to the core's range
                pairs, dp = pairs[rp < r_near], dp[rp < r_near]
            H = H + pair_stiffness_matrix(pairs, _dipole_blocks(model, pairs, dp), n)
    return H.tocsr()


def dipole_range(model, box):
    """Range [m] of the dipolar pairs in the Newton model: R_NEAR sigma, or the distance
    sigma (OMITTED_CURVATURE A / (RANGE_TOLERANCE chi sigma^5))^(1/3) beyond which the omitted
    curvature stays below RANGE_TOLERANCE chi (A = prefactor max(mu)^2, chi the weakest bond's
    constant), whichever is larger; never beyond RANGE_BOX_FRACTION of the shortest side
    (minimum images)."""
    if not model.electrostatics:
        return R_NEAR * model.sigma
    a = model.prefactor * float(np.max(np.abs(model.mu))) ** 2
    chi = model.chi * (1.0 if model.bond_weights is None else float(np.min(model.bond_weights)))
    reach = (OMITTED_CURVATURE * a / (RANGE_TOLERANCE * chi * model.sigma ** 5)) ** (1 / 3)
    return min(max(R_NEAR, reach) * model.sigma, RANGE_BOX_FRACTION * float(np.min(box)))


class Near(NamedTuple):
    """The pairs (M, 2) closer than ``radius`` [m] and their vectors d = x_i - x_j (M, 3) [m]."""

    pairs: np.ndarray
    d: np.ndarray
    radius: float


def near_pairs(x, box, radius) -> Near:
    """``Near`` of positions x (N, 3) [m] within ``radius`` [m] (minimum image; the cell list
    of ``neighbours``)."""
    pairs, d = neighbours.close_pairs(x, box, radius)
    return Near(pairs, d, float(radius))


def newton_hessian(model, x, box, near, act, *, radial="target"):
    """Sparse (3N,3N) [N/m] model of the Newton relaxation (``newton``, ``active``): springs,
    the dipoles of ``near`` (``Near``) and the active pairs of ``act`` with the multipliers'
    tangential term -nu/r (I - n n^T) and the radial stiffness at the target gap (``radial``
    "target") or at the present one ("core"); the core of released pairs left out. Returns
    a ``PairOperator`` whose first part is the springs (``bonds`` order), then the dipoles
    (``near`` order) if any, then the active pairs."""
    n = model.n
    bonds, sb = _spring_blocks(model, x, box, _central_blocks_loop)
    pairs, blocks = [bonds], [sb]
    if model.electrostatics and len(near.pairs):
        pairs.append(near.pairs)
        blocks.append(_dipole_blocks(model, near.pairs, near.d, _dipole_blocks_loop))
    if act.m:
        k = act.stiffness if radial == "target" else core.contact_stiffness(
            act.r, params=model.core, contact=None if model.core.radii is None else act.contact)
        pairs.append(act.pairs)
        blocks.append(_central_blocks_loop(np.ascontiguousarray(act.d), k, -act.nu / act.r))
    op = PairOperator(pairs[0], blocks[0], n)     # parts: springs, dipoles, active pairs
    for pp, bb in zip(pairs[1:], blocks[1:]):
        op = op.plus(pp, bb)
    return op
