"""Stability checks shared by the solvers: the fastest mode (time step and FIRE step) and the
lowest curvature of the energy at a balance point (is it a minimum or a saddle?).

- ``stiffest_frequency``: omega_max^2 = 2 max_i (sum of spring constants at i)/m
  + 2 (24 prefactor mu^2 / r_min^5)/m (head-to-tail curvature at the closest pair; factor 2:
  reduced mass) + 2 k_core(r_min)/m if a pair is inside the core skin (factor 2 in the spring
  part: Gershgorin bound of the network Hessian). Safe: omega_max dt <= SAFE_OMEGA_DT = 0.5
  (about 13 steps per shortest period).
- ``lowest_curvature``: Lanczos (scipy eigsh) on finite-difference Hessian-vector products.
"""
from __future__ import annotations

import math

import numpy as np

from kernel import core, lattice, springs
from kernel.forcefield import Model

__all__ = ["SAFE_OMEGA_DT", "stiffest_frequency", "safe_time_step", "lowest_curvature"]

SAFE_OMEGA_DT = 0.5
"""Largest omega_max dt accepted (velocity Verlet is stable below 2; 0.5 keeps the energy error
of the fastest mode around 3 %)."""


def stiffest_frequency(model: Model, positions, box) -> tuple[float, dict]:
    """Upper bound omega_max [rad/s] of the fastest mode at this configuration, and its parts."""
    m = model.mass
    nb = springs.bonds_per_particle(model.bonds, model.n)
    w2 = {"springs": 2.0 * model.chi * float(nb.max()) / m, "dipoles": 0.0, "core": 0.0}
    r_min = lattice.min_distance(positions, box) if model.n > 1 else math.inf
    if model.electrostatics:
        mu2 = float(np.max(model.mu ** 2))
        w2["dipoles"] = 2.0 * 24.0 * model.prefactor * mu2 / r_min ** 5 / m
    if r_min < model.core.r_cut:
        w2["core"] = 2.0 * float(core.contact_stiffness(r_min, params=model.core)) / m
    omega = math.sqrt(sum(w2.values()))
    return omega, {k: math.sqrt(v) for k, v in w2.items()} | {"r_min": r_min}


def safe_time_step(model: Model, positions=None, box=None) -> float:
    """Largest accepted time step [s]: SAFE_OMEGA_DT / omega_max (``stiffest_frequency``)."""
    positions = model.positions0 if positions is None else positions
    box = model.box0 if box is None else box
    return SAFE_OMEGA_DT / stiffest_frequency(model, positions, box)[0]


def lowest_curvature(ffn, x, f0, model, tol=1e-3):
    """Lowest eigenvalue [N/m] (and unit eigenvector, (3N,)) of the energy Hessian at x,
    translations projected out; Lanczos (scipy eigsh) on forward-difference products
    H v = -(F(x + h v) - F(x)) / h with h = 1e-4 sigma."""
    from scipy.sparse.linalg import LinearOperator, eigsh
    n3 = x.size
    h = 1e-4 * model.sigma

    def proj(v):
        v = v.reshape(-1, 3)
        return (v - v.mean(axis=0)).reshape(-1)

    def mv(v):
        v = proj(np.asarray(v, float).reshape(-1))
        nv = float(np.linalg.norm(v))
        if nv == 0.0:
            return np.zeros(n3)
        _, f1, _ = ffn(x + (h / nv) * v.reshape(-1, 3))
        return proj(-(f1 - f0).reshape(-1) * (nv / h))

    op = LinearOperator((n3, n3), matvec=mv, dtype=float)
    v0 = proj(np.random.default_rng(0).normal(size=n3))
    vals, vecs = eigsh(op, k=1, which="SA", tol=tol, v0=v0, maxiter=max(300, n3), ncv=min(n3, 20))
    v = vecs[:, 0]
    return float(vals[0]), v / np.linalg.norm(v)
