"""Newton relaxation in the metric of an approximate Hessian: holds pairs in the stiff core.

Each iteration solves (H + tau D) dx = F by preconditioned conjugate gradients (3x3 block-Jacobi)
with H the sparse approximate Hessian (``hessian``), D the absolute value of its diagonal and
tau >= 0 a Levenberg-Marquardt shift. Where CG meets negative curvature (a head-to-tail pair
outside the core, about to snap into contact), the near dipole pair blocks are first replaced by
their absolute values (``saddle_free_correction``: that pair moves along its force, the others
keep their Newton step); only if CG still fails is tau raised, which damps every particle. The
step is capped so that no particle moves more than ``max_step`` and no gap r - sigma of a close
pair shrinks below half its value (the core diverges at contact), then halved until the energy
decreases (Armijo) or the largest force does. FIRE needs thousands of steps (and overlaps) once
a pair sits in the core, whose stiffness is 10^3-10^4 times chi; Newton sees that curvature
exactly. H is only the metric: the converged state is a zero of the full forces.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sparse

from kernel.spring_laws import BondOverstretched

from kernel.springs import pair_stiffness_matrix

from .hessian import R_NEAR, approximate_hessian, close_pairs, dipole_pair_blocks

__all__ = ["NewtonResult", "newton_minimize", "gap_scale"]


@dataclass(frozen=True)
class NewtonResult:
    """positions [m], energy [J], forces [N], aux (Evaluation), max_force [N], n_iter,
    n_force_evals, converged, message."""

    positions: np.ndarray
    energy: float
    forces: np.ndarray
    aux: Any
    max_force: float
    n_iter: int
    n_force_evals: int
    converged: bool
    message: str


def _block_jacobi(H):
    n3 = H.shape[0]
    idx = np.arange(n3).reshape(-1, 3)
    blocks = np.empty((n3 // 3, 3, 3))
    Hc = H.tocsr()
    for a in range(3):
        for b in range(3):
            blocks[:, a, b] = np.asarray(Hc[idx[:, a], idx[:, b]]).ravel()
    inv = np.linalg.inv(blocks + 1e-300 * np.eye(3)[None])
    rows = np.repeat(idx, 3, axis=1).ravel()
    cols = np.tile(idx, (1, 3)).ravel()
    return sparse.csr_matrix((inv.ravel(), (rows, cols)), shape=H.shape)


def _pcg(A, b, M, rtol, maxiter):
    """Preconditioned CG on A x = b; returns (x, ok): ok False at negative curvature."""
    x = np.zeros_like(b)
    r = b.copy()
    z = M @ r
    p = z.copy()
    rz = float(r @ z)
    bn = float(np.linalg.norm(b))
    for _ in range(maxiter):
        Ap = A @ p
        pAp = float(p @ Ap)
        if pAp <= 0.0:
            return x, False
        alpha = rz / pAp
        x += alpha * p
        r -= alpha * Ap
        if float(np.linalg.norm(r)) <= rtol * bn:
            return x, True
        z = M @ r
        rz_new = float(r @ z)
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x, True


def gap_scale(x, dx, box, sigma, reach, floor=np.inf, radii=None):
    """Largest s in (0, 1] (halving) for which no close pair's gap r - sigma shrinks below half
    of min(its value, floor [m]); with ``radii`` (N,) [m] the gap is r - (R_i + R_j) (pairs
    searched within sigma + reach)."""
    pairs, d = close_pairs(x, box, sigma + reach)
    if len(pairs) == 0:
        return 1.0
    contact = sigma if radii is None else radii[pairs[:, 0]] + radii[pairs[:, 1]]
    gap = np.sqrt(np.sum(d * d, axis=1)) - contact
    ddx = dx[pairs[:, 0]] - dx[pairs[:, 1]]
    s = 1.0
    for _ in range(40):
        new = np.sqrt(np.sum((d + s * ddx) ** 2, axis=1)) - contact
        if np.all(new >= 0.5 * np.minimum(gap, floor)):
            return s
        s *= 0.5
    return s


def gap_factors(x, dx, box, sigma, reach, radii=None):
    """Per-particle factors f_i in (0, 1] (halving) such that the relative step of every close
    pair, with its particles' steps scaled by f, shrinks its gap r - sigma (r - R_i - R_j with
    ``radii``) to no less than half: only the particles of pairs closing in slow down (one scale
    for all would throttle every particle to the pace of the fastest-closing pair)."""
    n = x.shape[0]
    f = np.ones(n)
    pairs, d = close_pairs(x, box, sigma + reach)
    if len(pairs) == 0:
        return f
    i, j = pairs[:, 0], pairs[:, 1]
    contact = sigma if radii is None else radii[i] + radii[j]
    gap = np.sqrt(np.sum(d * d, axis=1)) - contact
    for _ in range(40):
        new = np.sqrt(np.sum((d + f[i, None] * dx[i] - f[j, None] * dx[j]) ** 2,
                             axis=1)) - contact
        bad = new < 0.5 * gap
        if not np.any(bad):
            break
        np.minimum.at(f, i[bad], 0.5 * np.minimum(f[i[bad]], f[j[bad]]))
        np.minimum.at(f, j[bad], 0.5 * np.minimum(f[i[bad]], f[j[bad]]))
    return f


def saddle_free_correction(model, x, box):
    """Sparse (3N,3N) [N/m] that turns each near dipole pair block of the approximate Hessian
    into its absolute value: + 2 |l| v v^T for every negative eigenvalue l (eigenvector v) of
    the pair block. A head-to-tail pair outside the core has a negative curvature along its
    axis (it is about to snap into contact); with the block made positive Newton moves it along
    its force by (force / |curvature|) instead of damping every particle's step."""
    if not model.electrostatics:
        return None
    pairs, d = close_pairs(x, box, R_NEAR * model.sigma)
    if len(pairs) == 0:
        return None
    blocks = dipole_pair_blocks(d, model.prefactor * model.mu[pairs[:, 0]] * model.mu[pairs[:, 1]])
    lam, vec = np.linalg.eigh(blocks)
    neg = np.minimum(lam, 0.0)
    if not np.any(neg < 0):
        return None
    fix = -2.0 * np.einsum("mak,mk,mbk->mab", vec, neg, vec)
    return pair_stiffness_matrix(pairs, fix, model.n)


def _line_search(force_fn, shift_fn, x, dx, s, e, fmax, slope, halvings):
    """x + s dx with s halved until the energy decreases (Armijo; slope = F.dx > 0) or the
    largest force does: ((positions, energy, forces, aux, s) or None if none does, force
    calls)."""
    calls = 0
    for _ in range(halvings):
        xn = shift_fn(x + s * dx)
        try:
            en, fn, auxn = force_fn(xn)
        except BondOverstretched:      # a finitely extensible bond past its contour length
            s *= 0.5
            continue
        calls += 1
        fmn = float(np.sqrt(np.max(np.sum(fn * fn, axis=1))))
        if math.isfinite(en) and math.isfinite(fmn) and (
                en <= e - 1e-4 * s * slope or fmn < fmax):
            return (xn, en, fn, auxn, s), calls
        s *= 0.5
    return None, calls


def newton_minimize(force_fn, x0, *, model, box, f_tol, max_iter=200, shift_fn=None,
                    max_step=None, cg_rtol=1e-3, cg_maxiter=2000, stop_fn=None) -> NewtonResult:
    """Minimise the energy of ``force_fn`` (positions -> (energy, forces, aux)) from x0 (N,3) [m]
    at ``box`` until max |F_i| < f_tol [N] (see module docstring). max_step [m] per iteration
    (default 0.2 sigma); ``stop_fn(x, aux) -> str | None`` ends it early (converged=False)."""
    sigma = model.sigma
    max_step = 0.2 * sigma if max_step is None else max_step
    shift_fn = (lambda p: p) if shift_fn is None else shift_fn
    x = np.array(x0, float)
    e, f, aux = force_fn(x)
    evals = 1

    def result(it, ok, msg):
        fm = float(np.sqrt(np.max(np.sum(f * f, axis=1))))
        return NewtonResult(x, float(e), f, aux, fm, it, evals, ok, msg)

    tau = 0.0
    for it in range(max_iter + 1):
        fmax = float(np.sqrt(np.max(np.sum(f * f, axis=1))))
        if not (math.isfinite(fmax) and math.isfinite(e)):
            return result(it, False, f"non-finite energy or force after {it} Newton steps")
        if fmax < f_tol:
            return result(it, True, f"max force {fmax:.3e} N below {f_tol:.3e} N after {it} "
                                    f"Newton steps")
        if stop_fn is not None:
            why = stop_fn(x, aux)
            if why:
                return result(it, False, why)
        if it == max_iter:
            break
        H = approximate_hessian(model, x, box)
        # |diag|: a close head-to-tail pair outside the core has a negative diagonal (its
        # dipolar curvature beats the springs); a shift along it would never make A positive
        diag = np.abs(H.diagonal())
        fv = (f - f.mean(axis=0)).reshape(-1)
        fixed = False
        while True:
            A = H + sparse.diags(tau * diag + 1e-12 * float(np.mean(diag)))
            dx, ok = _pcg(A, fv, _block_jacobi(A), cg_rtol, cg_maxiter)
            if ok and float(fv @ dx) > 0.0:
                break
            if not fixed:          # negative curvature: first the saddle-free pair blocks
                fixed = True
                fix = saddle_free_correction(model, x, box)
                if fix is not None:
                    H = (H + fix).tocsr()
                    diag = np.abs(H.diagonal())
                    continue
            tau = max(4.0 * tau, 1e-3)
            if tau > 1e8:
                return result(it, False, "no descent direction (approximate Hessian)")
        dx = dx.reshape(-1, 3)
        dx -= dx.mean(axis=0)
        big = float(np.sqrt(np.max(np.sum(dx * dx, axis=1))))
        s = min(1.0, max_step / big) if big > 0 else 1.0
        reach = 2.0 * s * big + model.core.r_cut - sigma
        # first the step with only the closing pairs slowed down (if still a descent direction),
        # then the whole step scaled
        local = dx * gap_factors(x, s * dx, box, sigma, reach, radii=model.core.radii)[:, None]
        tries = [(local, 10)] if float(np.sum(f * local)) > 0.0 else []
        tries.append((dx, 30))
        for cand, halvings in tries:
            sc = s * gap_scale(x, s * cand, box, sigma, reach, radii=model.core.radii)
            found, n_ev = _line_search(force_fn, shift_fn, x, cand, sc, e, fmax,
                                       float(np.sum(f * cand)), halvings)
            evals += n_ev
            if found is not None:
                break
        if found is None:
            return result(it, False, f"line search failed after {it} Newton steps (max force "
                                     f"{fmax:.3e} N)")
        xn, en, fn, auxn, s = found
        x, e, f, aux = xn, en, fn, auxn
        tau = 0.25 * tau if s == 1.0 else tau
    return result(max_iter, False, f"max force {fmax:.3e} N still above {f_tol:.3e} N after "
                                   f"{max_iter} Newton steps")
