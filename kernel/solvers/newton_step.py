"""One Newton step of the relaxation (``newton``): the model, its solution, its safeguards.

The model is ``hessian.newton_hessian`` with the contacts as an active set (``active``): with
b = F + J^T (nu - K (r - r*) - f_core(r)) (the active pairs pulled to their target gaps r*,
the other forces as they are; b = F exactly with the core's own radial law, ``radial="core"``),
the step solves (H + lam I) dx = b by conjugate gradients preconditioned with the inverse of the
cluster blocks (``active.block_preconditioner``). Safeguards, in this order:

1. CG meets negative curvature (a head-to-tail pair outside the core, about to snap into
   contact): the near dipole pair blocks of the pairs that are not active are replaced by their
   absolute values (``saddle_free_correction``: that pair moves along its force by
   force / |curvature|, the others keep their Newton step);
2. then a Levenberg-Marquardt shift lam I [N/m], from chi up by factors of 4: it damps only the
   modes softer than lam, so a local problem does not throttle the stiff contact corrections.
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
import scipy.sparse as sparse

from kernel.springs import pair_stiffness_matrix

from .active import ActiveSet, active_set, block_preconditioner
from .hessian import R_NEAR, close_pairs, dipole_pair_blocks, newton_hessian

__all__ = ["Step", "model_step", "saddle_free_correction"]

_REG = 1e-10
"""Diagonal added to the model, in units of chi: the translations are its null space (b has no
translation part); 1e-10 chi moves no physical mode."""


@dataclass(frozen=True)
class Step:
    """dx (N, 3) [m] (mean removed), the active set, the shift lam [N/m] it took, CG
    iterations, whether the saddle-free correction was needed, the radial model used."""

    dx: np.ndarray
    act: ActiveSet
    lam: float
    n_cg: int
    corrected: bool
    radial: str


def saddle_free_correction(model, x, box, exclude=None):
    """Sparse (3N,3N) [N/m] that turns each near dipole pair block (pairs within R_NEAR sigma,
    those with keys i N + j in ``exclude`` left out) into its absolute value: + 2 |l| v v^T for
    every negative eigenvalue l (eigenvector v) of the pair block; None if there is none. A
    head-to-tail pair outside the core has a negative curvature along its axis (it is about to
    snap into contact); with the block made positive Newton moves it along its force by
    (force / |curvature|) instead of damping every particle's step."""
    if not model.electrostatics:
        return None
    pairs, d = close_pairs(x, box, R_NEAR * model.sigma)
    if exclude is not None and len(exclude) and len(pairs):
        keep = ~np.isin(pairs[:, 0] * model.n + pairs[:, 1], exclude)
        pairs, d = pairs[keep], d[keep]
    if len(pairs) == 0:
        return None
    blocks = dipole_pair_blocks(d, model.prefactor * model.mu[pairs[:, 0]] * model.mu[pairs[:, 1]])
    lam, vec = np.linalg.eigh(blocks)
    neg = np.minimum(lam, 0.0)
    if not np.any(neg < 0):
        return None
    fix = -2.0 * np.einsum("mak,mk,mbk->mab", vec, neg, vec)
    return pair_stiffness_matrix(pairs, fix, model.n)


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


def _solve(model, x, box, H, b, act, lam, cg_rtol):
    """(dx, lam, CG iterations, corrected) of the safeguarded solve (module docstring)."""
    n3 = H.shape[0]
    eye = sparse.identity(n3, format="csr")
    corrected, bound, n_cg = False, None, 0
    while True:
        A = (H + (lam + _REG * model.chi) * eye).tocsr()
        dx, ok, k = _pcg(A, b, block_preconditioner(A, act.labels), cg_rtol, n3)
        n_cg += k
        if ok and float(b @ dx) > 0.0:
            return dx, lam, n_cg, corrected
        if not corrected:
            corrected = True
            fix = saddle_free_correction(model, x, box, act.keys(model.n) if act.m else None)
            if fix is not None:
                H = (H + fix).tocsr()
                continue
        if bound is None:
            bound = float(abs(H).sum(axis=1).max())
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
    for radial in ("target", "core"):
        H = newton_hessian(model, x, box, near, act, radial=radial)
        b = _rhs(model, f, act, radial)
        dx, lam, n_cg, corrected = _solve(model, x, box, H, b, act, lam, cg_rtol)
        dx = dx.reshape(-1, 3)
        dx = dx - dx.mean(axis=0)
        if float(np.sum(f * dx)) > 0.0 or not act.m:
            break
    return Step(dx, act, lam, n_cg, corrected, radial)
