"""Slow, obviously correct NumPy reference sums for z-dipoles in vacuum (tests only).

Pair energy (Gaussian form, times ``prefactor``): phi_ij = mu_i mu_j (1 - 3 z^2/r^2) / r^3 with
r = r_i - r_j; force on i: F = mu_i mu_j [3 r / r^5 (1 - 5 z^2/r^2) + 6 z z_hat / r^5].
A block is the (2K+1)^3 image cells n in [-K, K]^3 of the periodic box, surrounded by vacuum.
Units: positions [m], mu [C m], box [m], prefactor [m/F] -> energies [J], forces [N].
"""
from __future__ import annotations

import numpy as np


def _check(positions, mu, box, K):
    positions = np.asarray(positions, dtype=float)
    mu = np.asarray(mu, dtype=float)
    box = np.asarray(box, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 3 or mu.shape != (positions.shape[0],):
        raise ValueError("positions must be (N, 3) and mu (N,)")
    if box.shape != (3,) or np.any(box <= 0):
        raise ValueError(f"box must be three positive lengths, got {box!r}")
    if int(K) != K or K < 0:
        raise ValueError(f"K must be a non-negative integer, got {K!r}")
    return positions, mu, box, int(K)


def _offsets(K, box):
    g = np.arange(-K, K + 1)
    n = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    return n, n * box


def _pair_phi(dr):
    """(1 - 3 z^2/r^2)/r^3 for separation vectors dr (..., 3); r = 0 entries give 0."""
    r2 = np.sum(dr * dr, axis=-1)
    safe = np.where(r2 > 0, r2, 1.0)
    out = (1.0 - 3.0 * dr[..., 2] ** 2 / safe) / safe ** 1.5
    return np.where(r2 > 0, out, 0.0)


def central_cell_energy(positions, mu, box, *, K, prefactor=1.0) -> float:
    """Energy [J] of the central cell in a block of (2K+1)^3 cells in vacuum:
    1/2 sum_{i in cell} sum_{j in block, j != i} phi_ij.  Converges (as K grows) to the Ewald energy
    with boundary ``vacuum-box-center`` (the field at the centre of a box-shaped sample)."""
    positions, mu, box, K = _check(positions, mu, box, K)
    _, shifts = _offsets(K, box)
    dr = positions[:, None, :] - positions[None, :, :]          # (N, N, 3)
    mm = mu[:, None] * mu[None, :]
    e = 0.0
    for s in shifts:                                              # one image cell at a time
        e += float(np.sum(mm * _pair_phi(dr + s)))               # i = j at s = 0 gives 0
    return prefactor * 0.5 * e


def block_energy_per_particle(positions, mu, box, *, K, prefactor=1.0) -> float:
    """Total energy of a finite block of (2K+1)^3 cells divided by its (2K+1)^3 N particles [J].

    Cells at offsets n and n' interact through n - n'; offset m occurs prod_a (2K+1-|m_a|) times, so
    E = 1/2 sum_{m in [-2K,2K]^3} w(m) sum_{i,j} phi(r_i - r_j + m L).  Converges to the Ewald energy
    per particle with ``vacuum-box`` (volume-averaged Aharoni factor), slowly (~1/K)."""
    positions, mu, box, K = _check(positions, mu, box, K)
    n, shifts = _offsets(2 * K, box)
    w = np.prod(2 * K + 1 - np.abs(n), axis=1).astype(float)
    dr = positions[:, None, :] - positions[None, :, :]
    mm = mu[:, None] * mu[None, :]
    e = 0.0
    for wm, s in zip(w, shifts):
        e += wm * float(np.sum(mm * _pair_phi(dr + s)))
    return prefactor * 0.5 * e / ((2 * K + 1) ** 3 * positions.shape[0])


def central_cell_forces(positions, mu, box, *, K, prefactor=1.0) -> np.ndarray:
    """Forces (N, 3) [N] on the central-cell particles from every other dipole of the block
    (its own images included).  With images moving rigidly along with their originals this is
    -grad of ``central_cell_energy`` (each image pair enters the energy twice with weight 1/2)."""
    positions, mu, box, K = _check(positions, mu, box, K)
    _, shifts = _offsets(K, box)
    dr0 = positions[:, None, :] - positions[None, :, :]
    mm = mu[:, None] * mu[None, :]
    f = np.zeros_like(positions)
    for s in shifts:
        dr = dr0 + s
        r2 = np.sum(dr * dr, axis=-1)
        safe = np.where(r2 > 0, r2, 1.0)
        z = dr[..., 2]
        inv5 = np.where(r2 > 0, safe ** -2.5, 0.0)
        c = 3.0 * inv5 * (1.0 - 5.0 * z * z / safe)
        fij = c[..., None] * dr
        fij[..., 2] += 6.0 * z * inv5
        f += np.sum(mm[..., None] * fij, axis=1)
    return prefactor * f
