"""Slow, obviously correct NumPy reference sums for z-dipoles (tests and benchmarks only).

- Image blocks in vacuum: pair energy (Gaussian form, times ``prefactor``)
  phi_ij = mu_i mu_j (1 - 3 z^2/r^2) / r^3 with r = r_i - r_j; force on i:
  F = mu_i mu_j [3 r / r^5 (1 - 5 z^2/r^2) + 6 z z_hat / r^5]. A block is the (2K+1)^3 image
  cells n in [-K, K]^3 of the periodic box, surrounded by vacuum.
- The two Ewald sums term by term, all pairs and all k-vectors written out: ``ewald_real_pairs``
  (minimum image, r < r_cut) and ``ewald_kspace`` (every k in a box of integer cutoffs), the
  references of ``kernel.dipolar``'s real-space engine and reciprocal sums.
Units: positions [m], mu [C m], box [m], prefactor [m/F] -> energies [J], forces [N], virials [J],
fields in Gaussian form [C/m^2].
"""
from __future__ import annotations

import numpy as np
from scipy.special import erfc

from .efv import EFV
from .space import minimum_image


def _check(positions, mu, box, K):
    positions = np.asarray(positions, dtype=float)
    mu = np.asarray(mu, dtype=float)
    box = np.asarray(box, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 3 or mu.shape != (positions.shape[0],):
        raise ValueError("positions must be (N, 3) and mu (N,)")
    if box.shape != (3,) or not np.all(np.isfinite(box)) or np.any(box <= 0):
        raise ValueError(f"box must be three finite positive lengths, got {box!r}")
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(mu))):
        raise ValueError("positions and mu must be finite (found NaN or inf)")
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
    """Energy of the central cell in a block of (2K+1)^3 image cells in vacuum.

    1/2 sum_{i in cell} sum_{j in block, j != i} phi_ij. Converges (as K grows) to the Ewald energy
    with boundary ``vacuum-box-center`` (the field at the centre of a box-shaped sample).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m], finite.
    mu : array_like, shape (N,)
        z-dipoles [C m], finite.
    box : array_like, shape (3,)
        Periodic box [m], finite and > 0.
    K : int
        Image cells n in [-K, K]^3 around the central cell (K >= 0).
    prefactor : float, optional
        1 / (4 pi eps0 eps_m) [m/F]; 1 gives the Gaussian form.

    Returns
    -------
    float
        Energy [J] (Gaussian units when prefactor = 1).

    Raises
    ------
    ValueError
        For arrays of the wrong shape, non-finite values, a non-positive box or a bad K.
    """
    positions, mu, box, K = _check(positions, mu, box, K)
    _, shifts = _offsets(K, box)
    dr = positions[:, None, :] - positions[None, :, :]          # (N, N, 3)
    mm = mu[:, None] * mu[None, :]
    e = 0.0
    for s in shifts:                                              # one image cell at a time
        e += float(np.sum(mm * _pair_phi(dr + s)))               # i = j at s = 0 gives 0
    return prefactor * 0.5 * e


def block_energy_per_particle(positions, mu, box, *, K, prefactor=1.0) -> float:
    """Total energy of a finite block of (2K+1)^3 cells divided by its (2K+1)^3 N particles.

    Cells at offsets n and n' interact through n - n'; offset m occurs prod_a (2K+1-|m_a|) times, so
    E = 1/2 sum_{m in [-2K,2K]^3} w(m) sum_{i,j} phi(r_i - r_j + m L). Converges to the Ewald energy
    per particle with ``vacuum-box`` (volume-averaged Aharoni factor), slowly (~1/K).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m], finite.
    mu : array_like, shape (N,)
        z-dipoles [C m], finite.
    box : array_like, shape (3,)
        Periodic box [m], finite and > 0.
    K : int
        Image cells n in [-K, K]^3 around the central cell (K >= 0).
    prefactor : float, optional
        1 / (4 pi eps0 eps_m) [m/F]; 1 gives the Gaussian form.

    Returns
    -------
    float
        Energy per particle [J].

    Raises
    ------
    ValueError
        For arrays of the wrong shape, non-finite values, a non-positive box or a bad K.
    """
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
    """Forces on the central-cell particles from every other dipole of the block (images included).

    With images moving rigidly along with their originals this is -grad of ``central_cell_energy``
    (each image pair enters the energy twice with weight 1/2).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m], finite.
    mu : array_like, shape (N,)
        z-dipoles [C m], finite.
    box : array_like, shape (3,)
        Periodic box [m], finite and > 0.
    K : int
        Image cells n in [-K, K]^3 around the central cell (K >= 0).
    prefactor : float, optional
        1 / (4 pi eps0 eps_m) [m/F]; 1 gives the Gaussian form.

    Returns
    -------
    ndarray, shape (N, 3)
        Forces [N].

    Raises
    ------
    ValueError
        For arrays of the wrong shape, non-finite values, a non-positive box or a bad K.
    """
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


def ewald_real_pairs(positions, mu, box, *, alpha, r_cut, prefactor=1.0):
    """Real-space Ewald term of z-dipoles over all minimum-image pairs with r < r_cut.

    U = 1/2 sum_{i != j} mu_i mu_j (B - z^2 C) with B, C, D of ``kernel.dipolar.pair`` (written here
    with scipy's erfc); W_ab = 1/2 sum r_a F_b.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m], finite.
    mu : array_like, shape (N,)
        z-dipoles [C m], finite.
    box : array_like, shape (3,)
        Periodic box [m], finite and > 0.
    alpha : float
        Ewald splitting parameter [1/m].
    r_cut : float
        Real-space cutoff [m].
    prefactor : float, optional
        1 / (4 pi eps0 eps_m) [m/F]; 1 gives the Gaussian form.

    Returns
    -------
    efv : EFV
        Energy [J], forces (N, 3) [N], virial (3, 3) [J].
    field : ndarray, shape (N,)
        Gaussian-form z-field at each particle [C/m^2] (not multiplied by prefactor).

    Raises
    ------
    ValueError
        For arrays of the wrong shape, non-finite values, a non-positive box or a bad K.
    """
    positions, mu, box, _ = _check(positions, mu, box, 0)
    d = positions[:, None, :] - positions[None, :, :]
    d = minimum_image(d, box)
    r = np.linalg.norm(d, axis=2)
    np.fill_diagonal(r, np.inf)
    m = r < r_cut
    rr = np.where(m, r, 1.0)
    x = alpha * rr
    g = 2 * x / np.sqrt(np.pi) * np.exp(-x * x)
    B = (erfc(x) + g) / rr**3
    C = (3 * erfc(x) + g * (3 + 2 * x * x)) / rr**5
    D = (15 * erfc(x) + g * (15 + 10 * x * x + 4 * x**4)) / rr**7
    z = d[..., 2]
    pot = np.where(m, B - z * z * C, 0.0)
    mm = mu[:, None] * mu[None, :]
    fp = np.where(m, mm * (C - z * z * D), 0.0)[..., None] * d
    fp[..., 2] += np.where(m, 2 * mm * C * z, 0.0)
    energy = 0.5 * np.sum(mm * pot)
    virial = 0.5 * np.einsum("ija,ijb->ab", d, fp)
    return EFV(prefactor * energy, prefactor * fp.sum(axis=1), prefactor * virial), -pot @ mu


def ewald_kspace(positions, mu, box, *, alpha, k_max, prefactor=1.0):
    """Reciprocal Ewald term summed over every k-vector of a box of integer cutoffs.

    (2 pi/V) sum_{k != 0} e^{-k^2/4 alpha^2} k_z^2/k^2 |S(k)|^2 over every k = 2 pi n / L with
    |n_a| <= k_max_a (a box, not the ellipsoid).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m], finite.
    mu : array_like, shape (N,)
        z-dipoles [C m], finite.
    box : array_like, shape (3,)
        Periodic box [m], finite and > 0.
    alpha : float
        Ewald splitting parameter [1/m].
    k_max : sequence of 3 int
        Largest |n_a| per axis.
    prefactor : float, optional
        1 / (4 pi eps0 eps_m) [m/F]; 1 gives the Gaussian form.

    Returns
    -------
    energy : float
        Reciprocal energy [J].
    forces : ndarray, shape (N, 3)
        Forces [N].
    field : ndarray, shape (N,)
        Gaussian-form z-field [C/m^2] (not multiplied by prefactor).

    Raises
    ------
    ValueError
        For arrays of the wrong shape, non-finite values, a non-positive box or a bad K.
    """
    positions, mu, box, _ = _check(positions, mu, box, 0)
    V = np.prod(box)
    grids = np.meshgrid(*[np.arange(-k, k + 1) for k in k_max], indexing="ij")
    K = np.stack([2 * np.pi * g.ravel() / L for g, L in zip(grids, box)], axis=1)
    K = K[K[:, 2] != 0]
    k2 = np.sum(K * K, axis=1)
    w = 2 * np.pi / V * np.exp(-k2 / (4 * alpha**2)) * K[:, 2] ** 2 / k2
    ph = np.exp(1j * positions @ K.T)
    S = (mu[:, None] * ph).sum(axis=0)
    energy = float(np.sum(w * np.abs(S) ** 2))
    forces = -2.0 * (np.real(np.conj(S)[None, :] * 1j * mu[:, None] * ph) * w[None, :]) @ K
    field = -2.0 * np.real(ph * np.conj(S)[None, :]) @ w
    return prefactor * energy, prefactor * forces, field
