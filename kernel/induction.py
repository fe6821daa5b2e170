"""Mutual induction of the z-dipoles (paper eqn 14, z-components only).

    mu_i = mu0_i + alpha_p eps_m E_loc,i,   E_loc,i = G_i(mu) / (4 pi EPS0 eps_m)

where G_i(mu) is the Gaussian-form z-field at i from all other dipoles and images
(``dipolar.field_z``, plain Ewald or SPME), so alpha_p eps_m E_loc,i = (alpha_p / (4 pi EPS0))
G_i(mu). G is linear in mu, G = -A mu with A the (symmetric) Hessian of the Gaussian Ewald energy
(SPME's too: its field interpolates the mesh potential with the spreading weights), so eqn 14 is
the linear system (1 + c A) mu = mu0, c = alpha_p / (4 pi EPS0) [m^3]; polydisperse particles
have their own alpha_i ~ R_i^3, c = diag(c_i) (the fixed point and GMRES need no symmetry).
Solved by fixed-point iteration (the paper's
regime: c A is a small perturbation, ~ 1/(8 eps_m r*^3)); if it does not contract it falls back to
GMRES on the same operator.
"""
from __future__ import annotations

import numpy as np

from . import dipolar
from .constants import BOUNDARIES, EPS0


def induce(positions, box, *, mu0, alpha_p, eps_m, params, boundary, tol=1e-10, max_iter=200):
    """Self-consistent z-dipoles of paper eqn 14 (fixed point, GMRES fallback).

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Positions [m].
    box : ndarray, shape (3,)
        Box [m].
    mu0 : array_like, shape (N,)
        Bare moments alpha_p E [C m].
    alpha_p : float or array_like, shape (N,)
        Polarisability [C m^2 / V], one for all or one per particle.
    eps_m : float
        Matrix relative permittivity [1] (enters only through the definition of E_loc:
        eps_m E_loc = Gaussian field / (4 pi EPS0)).
    params : dipolar.EwaldParams or dipolar.PMEParams
        Dipolar parameters for this box (``dipolar.tune``).
    boundary : str
        One of ``BOUNDARIES``.
    tol : float, optional
        Relative change of mu between iterations (max norm) at which the fixed point stops; the
        GMRES tolerance too.
    max_iter : int, optional
        Iteration cap of the fixed point and of GMRES.

    Returns
    -------
    mu : ndarray, shape (N,)
        Induced dipoles [C m].
    info : dict
        ``iterations``, ``max_rel_change`` (max |mu-mu0|/|mu0|), ``converged``, ``method``
        ("fixed-point" or "gmres"), ``residual`` (max |mu - mu0 - c G(mu)| / max|mu0|).

    Raises
    ------
    ValueError
        For polarisabilities of the wrong shape or sign, a non-positive eps_m, an unknown boundary
        or max_iter < 1.
    """
    mu0 = np.asarray(mu0, dtype=float)
    alpha_p = np.asarray(alpha_p, dtype=float) if np.ndim(alpha_p) else alpha_p
    if np.ndim(alpha_p) not in (0, 1) or (np.ndim(alpha_p) == 1 and alpha_p.shape != mu0.shape):
        raise ValueError(f"alpha_p must be one polarisability or one per particle {mu0.shape}, "
                         f"got shape {np.shape(alpha_p)}")
    if not np.all(np.isfinite(alpha_p) & (np.asarray(alpha_p) >= 0)):
        raise ValueError(f"alpha_p must be non-negative polarisabilities [C m^2/V], got {alpha_p!r}")
    if not (np.isfinite(eps_m) and eps_m > 0):
        raise ValueError(f"eps_m must be a positive relative permittivity, got {eps_m!r}")
    if boundary not in BOUNDARIES:
        raise ValueError(f"unknown boundary {boundary!r}; allowed: {', '.join(BOUNDARIES)}")
    if int(max_iter) < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter!r}")
    c = alpha_p / (4.0 * np.pi * EPS0)

    def G(m):
        return dipolar.field_z(positions, m, box, params=params, boundary=boundary)

    scale = float(np.max(np.abs(mu0))) or 1.0
    mu = mu0.copy()
    converged = False
    method = "fixed-point"
    it = 0
    prev = np.inf
    for it in range(1, int(max_iter) + 1):
        new = mu0 + c * G(mu)
        change = float(np.max(np.abs(new - mu))) / scale
        mu = new
        if change <= tol:
            converged = True
            break
        if change > prev:          # not contracting: the spectral radius of c A is >= 1
            break
        prev = change
    if not converged:
        from scipy.sparse.linalg import LinearOperator, gmres
        n = mu0.shape[0]
        op = LinearOperator((n, n), matvec=lambda m: m - c * G(np.asarray(m).ravel()), dtype=float)
        sol, flag = gmres(op, mu0, x0=mu, rtol=tol, atol=0.0, maxiter=int(max_iter))
        mu = np.asarray(sol)
        method = "gmres"
        converged = flag == 0
    resid = float(np.max(np.abs(mu - mu0 - c * G(mu)))) / scale
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(mu - mu0) / np.abs(mu0)
    info = {"iterations": it, "max_rel_change": float(np.nanmax(rel)) if rel.size else 0.0,
            "converged": bool(converged), "method": method, "residual": resid}
    return mu, info
