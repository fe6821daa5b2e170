"""One Newton step of the relaxation (``newton``): the model, its solution, its safeguards.

The model is ``hessian.newton_hessian`` with the contacts as an active set (``active``): with
b = F + J^T (nu - K (r - r*) - f_core(r)) (the active pairs pulled to their target gaps r*,
the other forces as they are; b = F exactly with the core's own radial law, ``radial="core"``),
the step solves (H + lam I) dx = b by conjugate gradients preconditioned with the inverse of the
cluster blocks (``pair_operator.BlockInverse``). Safeguards, in this order:

1. CG meets negative curvature (a head-to-tail pair outside the core, about to snap into
   contact): the near dipole pair blocks of the pairs that are not active are replaced by their
   absolute values (``saddle_free_correction``: that pair moves along its force by
   force / |curvature|, the others keep their Newton step);
2. then a Levenberg-Marquardt shift lam I [N/m], from chi up by factors of 4 (also when a
   cluster's block is singular): it damps only the modes softer than lam, so a local problem
   does not throttle the stiff contact corrections.
   It ends at the latest above twice the Gershgorin bound of H, where H + lam I is positive
   definite (diagonally dominant) and CG cannot fail;
3. the step with target gaps is a descent direction of the model, not always of the true
   energy (the core's power law is not its tangent); if F.dx <= 0 it is recomputed with the
   core's own radial force and stiffness (b = F: then F.dx > 0 for a positive definite model).

CG stops at a relative preconditioned residual ``cg_rtol`` (default 1e-3: an inexact Newton
step, contracting the error by about that factor), at the latest after 3N iterations (the
dimension: exact CG terminates there).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kernel.springs import pair_stiffness_matrix

from .active import ActiveSet, active_set
from .hessian import R_NEAR, close_pairs, dipole_pair_blocks, newton_hessian
from .pair_operator import BlockInverse

__all__ = ["Step", "model_step", "saddle_free_correction", "saddle_free_blocks"]

_REG = 1e-10
"""Diagonal added to the model, in units of chi: the translations are its null space (b has no
translation part); 1e-10 chi moves no physical mode."""


@dataclass(frozen=True)
class Step:
    """dx (N, 3) [m] (mean removed), the active set, the shift lam [N/m] it took, CG
    iterations, the correction level it needed (0: none), the radial model used, the model
    (a ``PairOperator``)."""

    dx: np.ndarray
    act: ActiveSet
    lam: float
    n_cg: int
    corrected: int
    radial: str
    H: object


def saddle_free_blocks(model, x, box, exclude=None, near=None):
    """(pairs, blocks) of the terms that turn each near dipole pair block (pairs within
    R_NEAR sigma, those with keys i N + j in ``exclude`` left out) into its absolute value:
    + 2 |l| v v^T for every negative eigenvalue l (eigenvector v) of the pair block; None if
    there is none. A head-to-tail pair outside the core has a negative curvature along its
    axis (it is about to snap into contact); with the block made positive Newton moves it along
    its force by (force / |curvature|) instead of damping every particle's step. ``near``: the
    ``hessian.Near`` pairs of x, if their range covers R_NEAR sigma (saves the search)."""
    if not model.electrostatics:
        return None
    if near is not None and near.radius >= R_NEAR * model.sigma:
        inside = np.sum(near.d * near.d, axis=1) < (R_NEAR * model.sigma) ** 2
        pairs, d = near.pairs[inside], near.d[inside]
    else:
        pairs, d = close_pairs(x, box, R_NEAR * model.sigma)
    if exclude is not None and len(exclude) and len(pairs):
        keep = ~np.isin(pairs[:, 0] * model.n + pairs[:, 1], exclude)
        pairs, d = pairs[keep], d[keep]
    if len(pairs) == 0:
        return None
    blocks = dipole_pair_blocks(d, model.prefactor * model.mu[pairs[:, 0]] * model.mu[pairs[:, 1]])
    lam, vec = np.linalg.eigh(blocks)
    neg = np.minimum(lam, 0.0)
    hit = np.any(neg < 0, axis=1)
    if not np.any(hit):
        return None
    fix = -2.0 * np.einsum("mak,mk,mbk->mab", vec[hit], neg[hit], vec[hit])
    return pairs[hit], fix


def near_pair_corrections(model, H, near, exclude):
    """(pair-mode terms, absolute-value terms): the two corrections of the near dipole pairs
    that are not active (keys ``exclude``), each (pairs, blocks) or None. H: the model
    (``PairOperator`` of ``hessian.newton_hessian``, its second part the dipole pairs of
    ``near``).

    For a pair whose dipole block B has a negative eigenvalue l (vector v), the mode
    u = (v, -v) / sqrt(2) has model curvature c = (v.D_i.v + v.D_j.v) / 2 + v.B_ij.v (D the
    diagonal blocks, B_ij the pair's dipole and spring blocks). The pair-mode term |c| v v^T
    (where c < 0) makes it +|c|: Newton then moves that pair along its force by force / |c|,
    about its distance from the saddle, doubling every step (a pair leaving a saddle needs a
    few steps, not a few tens). The absolute-value term 2 |l| v v^T turns every such B into
    |B| (``saddle_free_blocks``), which also removes negative curvature shared by several
    pairs."""
    if not model.electrostatics or len(H.parts) < 2:
        return None, None
    pairs, blocks = H.parts[1]
    cand = np.sum(near.d * near.d, axis=1) < (R_NEAR * model.sigma) ** 2
    if exclude is not None and len(exclude):
        cand &= ~np.isin(pairs[:, 0] * model.n + pairs[:, 1], exclude)
    if not np.any(cand):
        return None, None
    pairs, blocks = pairs[cand], blocks[cand]
    lam, vec = np.linalg.eigh(blocks)
    neg = lam < 0.0
    hit = np.any(neg, axis=1)
    if not np.any(hit):
        return None, None
    pairs, blocks, lam, vec, neg = pairs[hit], blocks[hit], lam[hit], vec[hit], neg[hit]
    absolute = -2.0 * np.einsum("mak,mk,mbk->mab", vec, np.minimum(lam, 0.0), vec)
    total = blocks + _bond_blocks(model, H, pairs)
    diag = H.diagonal_blocks()
    c = (0.5 * (np.einsum("mak,mab,mbk->mk", vec, diag[pairs[:, 0]], vec)
                + np.einsum("mak,mab,mbk->mk", vec, diag[pairs[:, 1]], vec))
         + np.einsum("mak,mab,mbk->mk", vec, total, vec))
    need = neg & (c < 0.0)
    mode = None
    if np.any(need):
        rows = np.any(need, axis=1)
        w = np.where(need, -c, 0.0)[rows]
        mode = (pairs[rows], np.einsum("mak,mk,mbk->mab", vec[rows], w, vec[rows]))
    return mode, (pairs, absolute)


def _bond_blocks(model, H, pairs):
    """The spring blocks (M, 3, 3) of ``pairs`` that are bonds (zero for the others); H's
    first part holds the springs in ``model.bonds`` order."""
    bonds = np.sort(np.asarray(model.bonds, np.int64), axis=1)
    bkeys = bonds[:, 0] * model.n + bonds[:, 1]
    order = np.argsort(bkeys)
    keys = pairs[:, 0] * model.n + pairs[:, 1]
    at = np.clip(np.searchsorted(bkeys[order], keys), 0, len(bkeys) - 1)
    bonded = bkeys[order][at] == keys
    out = np.zeros((len(pairs), 3, 3))
    out[bonded] = H.parts[0][1][order[at[bonded]]]
    return out


def saddle_free_correction(model, x, box, exclude=None):
    """``saddle_free_blocks`` as a sparse (3N,3N) matrix [N/m], or None."""
    found = saddle_free_blocks(model, x, box, exclude)
    return None if found is None else pair_stiffness_matrix(*found, model.n)


def _pcg(A, b, M, rtol, maxiter):
    """Preconditioned CG on A x = b: (x, ok, iterations); ok False at negative curvature."""
    x = np.zeros_like(b)
    r = b.copy()
    z = M @ r
    p = z.copy()
    rz = rz0 = float(r @ z)
    if rz0 <= 0.0:
        return x, rz0 == 0.0, 0
    for k in range(maxiter):
        ap = A @ p
        pap = float(p @ ap)
        if pap <= 0.0:
            return x, False, k
        alpha = rz / pap
        x += alpha * p
        r -= alpha * ap
        z = M @ r
        rz_new = float(r @ z)
        if rz_new <= rtol * rtol * rz0:
            return x, True, k + 1
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x, True, maxiter


def _rhs(model, f, act, radial):
    """b (3N,): F with the active pairs' core force replaced by the target model's."""
    b = f.reshape(-1).copy()
    if act.m and radial == "target":
        b += act.J.T @ (act.nu - act.stiffness * (act.r - act.target) - act.f_core)
    b = b.reshape(-1, 3)
    return (b - b.mean(axis=0)).reshape(-1)


def _solve(model, H, b, act, lam, cg_rtol, fixes):
    """(dx, lam, CG iterations, level) of the safeguarded solve (module docstring); H a
    ``PairOperator``; fixes: the corrections to try in turn (None entries skipped); level 0
    for the exact model, k for the k-th correction. The preconditioner is built from the most
    corrected model (measured: fewer Newton steps than one from the exact model, 97 against
    176 on random N = 128 at 250 MV/m, Y = 300 Pa) and kept until lam changes."""
    n3 = 3 * model.n
    reg = _REG * model.chi
    ops = [H] + [H.plus(*fx) for fx in fixes if fx is not None]
    bound, n_cg, first = None, 0, 0
    while True:
        try:
            M = BlockInverse(ops[-1].shifted(lam + reg), act.labels)
        except np.linalg.LinAlgError:   # a cluster's block is singular: shift it
            M = None
        for level in range(first, len(ops)) if M is not None else ():
            dx, ok, k = _pcg(ops[level].shifted(lam + reg), b, M, cg_rtol, n3)
            n_cg += k
            if ok and float(b @ dx) > 0.0:
                return dx, lam, n_cg, level
        first = len(ops) - 1
        if bound is None:
            bound = ops[-1].gershgorin()
        if lam > 2.0 * bound:       # A diagonally dominant, hence positive definite
            raise FloatingPointError(f"conjugate gradients failed on a positive definite "
                                     f"model (shift {lam:.3e} N/m above twice its Gershgorin "
                                     f"bound {bound:.3e} N/m): rounding")
        lam = max(4.0 * lam, model.chi)


def model_step(model, x, box, f, near, lam, cg_rtol) -> Step:
    """The Newton step at x (N, 3) [m] with forces f [N]; near: the ``hessian.Near`` pairs
    within the dipole range (at least the core's); lam [N/m] the shift to start from."""
    pairs, d = near.pairs, near.d
    r = np.sqrt(np.sum(d * d, axis=1))
    act = active_set(model, pairs, d, r, f)
    keys = act.keys(model.n) if act.m else None
    for radial in ("target", "core"):
        H = newton_hessian(model, x, box, near, act, radial=radial)
        b = _rhs(model, f, act, radial)
        dx, lam, n_cg, corrected = _solve(model, H, b, act, lam, cg_rtol,
                                          near_pair_corrections(model, H, near, keys))
        dx = dx.reshape(-1, 3)
        dx = dx - dx.mean(axis=0)
        if float(np.sum(f * dx)) > 0.0 or not act.m:
            break
    return Step(dx, act, lam, n_cg, corrected, radial, H)
