"""Plain-Ewald reciprocal sum for z-aligned dipoles (structure factor over an ellipsoid of k).

    U_recip = (2 pi / V) sum_{k != 0} e^{-k^2/4a^2} (k_z^2 / k^2) |S(k)|^2,  S(k) = sum_j mu_j e^{i k.r_j}

(Gaussian form times ``prefactor``). The k_z = 0 plane contributes nothing and k, -k are equal,
so the sum runs over k_z > 0 and is doubled; k = 2 pi (n_x/L_x, n_y/L_y, n_z/L_z) inside the
ellipsoid sum_a (n_a / k_max_a)^2 <= 1. Virial (derived by differentiating U with
k -> (1 - eps^T) k; Aguado & Madden's eq. 46 with M_a = delta_az S):
  W_ab = (2 pi / V) sum_k |S|^2 [ f (delta_ab - 2 k_a k_b (1/k^2 + 1/4a^2)) + 2 g k_b k_z delta_az ],
  g = e^{-k^2/4a^2}/k^2, f = g k_z^2.  Field at dipole i: -dU/dmu_i = -sum_k Re(e^{ik.r_i} c S*_k).
Exact for its k_max (no mesh): the slow, trusted reciprocal part, and the fast one for a few
dozen particles. Every row is written by one thread in a fixed order: results do not depend on
the thread count.

Units: positions [m], mu [C m], box [m], alpha [1/m], prefactor [m/F]; J, N, J; field [C/m^2].
"""
from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit, prange

from ..efv import EFV
from .common import as_system, check_alpha, check_k_max

__all__ = ["reciprocal", "reciprocal_field", "n_kvectors"]


@functools.lru_cache(maxsize=64)
def _kgroups_cached(k_max):
    """Columns, their offsets and the integer k-vectors in kernel order (cached: the Python loops
    cost ~ms, as much as a small reciprocal sum)."""
    cols = _kgroups_build(k_max)
    offs = np.concatenate(([0], np.cumsum(cols[:, 2]))).astype(np.int64)
    nk = int(offs[-1])
    nvec = np.empty((nk, 3))
    for c, (nx, ny, nzmax) in enumerate(cols):
        o = offs[c]
        nvec[o:o + nzmax, 0] = nx
        nvec[o:o + nzmax, 1] = ny
        nvec[o:o + nzmax, 2] = np.arange(1, nzmax + 1)
    for a in (cols, offs, nvec):
        a.setflags(write=False)
    return cols, offs, nvec


def _kgroups_build(k_max):
    kx, ky, kz = k_max
    if kz == 0:
        return np.zeros((0, 3), np.int64)
    cols = []
    for nx in range(-kx, kx + 1):
        for ny in range(-ky, ky + 1):
            q = (nx / kx) ** 2 if kx else (0.0 if nx == 0 else 2.0)
            q += (ny / ky) ** 2 if ky else (0.0 if ny == 0 else 2.0)
            if q > 1.0:
                continue
            nzmax = int(math.floor(kz * math.sqrt(max(0.0, 1.0 - q)) + 1e-12))
            if nzmax >= 1:
                cols.append((nx, ny, nzmax))
    return np.array(cols, dtype=np.int64).reshape(-1, 3)


@njit(cache=True)
def _tables(pos, box, kx, ky, kz):
    n = pos.shape[0]
    ex = np.empty((n, 2 * kx + 1), np.complex128)
    ey = np.empty((n, 2 * ky + 1), np.complex128)
    ez = np.empty((n, kz + 1), np.complex128)
    for i in range(n):
        e1 = complex(math.cos(2 * math.pi * pos[i, 0] / box[0]), math.sin(2 * math.pi * pos[i, 0] / box[0]))
        ex[i, kx] = 1.0
        for m in range(1, kx + 1):
            ex[i, kx + m] = ex[i, kx + m - 1] * e1
            ex[i, kx - m] = ex[i, kx + m].conjugate()
        e1 = complex(math.cos(2 * math.pi * pos[i, 1] / box[1]), math.sin(2 * math.pi * pos[i, 1] / box[1]))
        ey[i, ky] = 1.0
        for m in range(1, ky + 1):
            ey[i, ky + m] = ey[i, ky + m - 1] * e1
            ey[i, ky - m] = ey[i, ky + m].conjugate()
        e1 = complex(math.cos(2 * math.pi * pos[i, 2] / box[2]), math.sin(2 * math.pi * pos[i, 2] / box[2]))
        ez[i, 0] = 1.0
        for m in range(1, kz + 1):
            ez[i, m] = ez[i, m - 1] * e1
    return ex, ey, ez


@njit(cache=True, parallel=True, fastmath=True)
def _structure_factor(mu, ex, ey, ez, cols, offs, kx, ky, S):
    """S[k] for the k-vectors of each column; columns in parallel (each writes its own S rows)."""
    n = mu.shape[0]
    for c in prange(cols.shape[0]):
        nx = cols[c, 0] + kx
        ny = cols[c, 1] + ky
        nzmax = cols[c, 2]
        o = offs[c]
        for m in range(nzmax):
            S[o + m] = 0.0
        for j in range(n):
            exy = mu[j] * ex[j, nx] * ey[j, ny]
            for m in range(nzmax):
                S[o + m] += exy * ez[j, m + 1]


# fastmath lets LLVM vectorise the per-column reductions; the order is still fixed per particle,
# so results stay identical for any thread count.
@njit(cache=True, parallel=True, fastmath=True)
def _recip_forces(mu, ex, ey, ez, cols, offs, kx, ky, cS, kxy, dkz, f, field):
    """F_i = mu_i sum_k k Im(e^{ik.r_i} cS_k), field_i = -sum_k Re(e^{ik.r_i} cS_k), cS = coef S*.

    Within a column (n_x, n_y fixed) k_x, k_y are constant and k_z = m dkz, so the force sums are
    accumulated per column and multiplied by k once (fewer flops per (particle, k-vector))."""
    n = mu.shape[0]
    for i in prange(n):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        phi = 0.0
        for c in range(cols.shape[0]):
            nx = cols[c, 0] + kx
            ny = cols[c, 1] + ky
            nzmax = cols[c, 2]
            o = offs[c]
            exy = ex[i, nx] * ey[i, ny]
            er = exy.real
            ei = exy.imag
            t0 = 0.0
            t1 = 0.0
            for m in range(nzmax):
                z = ez[i, m + 1]
                # e = exy * z
                pr = er * z.real - ei * z.imag
                pi_ = er * z.imag + ei * z.real
                s = cS[o + m]
                im = pr * s.imag + pi_ * s.real
                phi += pr * s.real - pi_ * s.imag
                t0 += im
                t1 += im * (m + 1)
            fx += kxy[c, 0] * t0
            fy += kxy[c, 1] * t0
            fz += dkz * t1
        f[i, 0] = mu[i] * fx
        f[i, 1] = mu[i] * fy
        f[i, 2] = mu[i] * fz
        field[i] = -phi


def reciprocal_terms(positions, mu, box, *, alpha, k_max, prefactor, field=False):
    """(EFV, Gaussian field (N,) or None) of checked input (``reciprocal`` checks it)."""
    n = positions.shape[0]
    V = float(np.prod(box))
    # columns and k-vectors in the order the kernels walk them
    cols, offs, nvec = _kgroups_cached(tuple(int(v) for v in k_max))
    if cols.shape[0] == 0:
        return EFV(0.0, np.zeros((n, 3)), np.zeros((3, 3))), np.zeros(n) if field else None
    nk = int(offs[-1])
    kvec = 2.0 * np.pi * nvec / box
    k2 = np.sum(kvec * kvec, axis=1)
    g = np.exp(-k2 / (4.0 * alpha * alpha)) / k2
    fw = g * kvec[:, 2] ** 2                      # e^{-k^2/4a^2} k_z^2 / k^2
    ex, ey, ez = _tables(positions, box, int(k_max[0]), int(k_max[1]), int(k_max[2]))
    S = np.empty(nk, np.complex128)
    _structure_factor(mu, ex, ey, ez, cols, offs, int(k_max[0]), int(k_max[1]), S)
    S2 = S.real ** 2 + S.imag ** 2
    # half space (k_z > 0) doubled
    energy = (4.0 * np.pi / V) * float(np.sum(fw * S2))
    h = 1.0 / k2 + 1.0 / (4.0 * alpha * alpha)
    wts = (4.0 * np.pi / V) * S2
    vir = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            term = fw * ((1.0 if a == b else 0.0) - 2.0 * kvec[:, a] * kvec[:, b] * h)
            if a == 2:
                term = term + 2.0 * g * kvec[:, b] * kvec[:, 2]
            vir[a, b] = float(np.sum(wts * term))
    f = np.empty((n, 3))
    G = np.empty(n)
    cS = (8.0 * np.pi / V) * fw * np.conj(S)
    kxy = np.ascontiguousarray(2.0 * np.pi * cols[:, :2] / box[:2])
    _recip_forces(mu, ex, ey, ez, cols, offs, int(k_max[0]), int(k_max[1]), cS, kxy,
                  2.0 * np.pi / box[2], f, G)
    return EFV(prefactor * energy, prefactor * f, prefactor * vir), G if field else None


def reciprocal(positions, mu, box, *, alpha, k_max, prefactor) -> EFV:
    """Reciprocal-space Ewald term for z-dipoles (structure-factor sum, k_z > 0 half space).

    Parameters
    ----------
    positions : (N, 3) array [m]
        Any real values.
    mu : (N,) array [C m]
        z-moments.
    box : (3,) array [m]
        Orthorhombic periodic box.
    alpha : float [1/m]
        Ewald splitting parameter.
    k_max : three ints
        (n_x, n_y, n_z) cutoffs of the ellipsoid sum_a (n_a / k_max_a)^2 <= 1.
    prefactor : float [m/F]
        1/(4 pi EPS0 eps_m).

    Returns
    -------
    EFV
        energy [J], forces (N, 3) [N], virial (3, 3) [J].
    """
    positions, mu, box = as_system(positions, mu, box)
    check_alpha(alpha)
    return reciprocal_terms(positions, mu, box, alpha=alpha, k_max=check_k_max(k_max),
                            prefactor=prefactor)[0]


def reciprocal_field(positions, mu, box, *, alpha, k_max) -> np.ndarray:
    """Gaussian z-field of the reciprocal term, -dU_recip/dmu_i / prefactor.

    Parameters
    ----------
    positions, mu, box, alpha, k_max
        As ``reciprocal``.

    Returns
    -------
    (N,) array [C/m^2]
    """
    positions, mu, box = as_system(positions, mu, box)
    check_alpha(alpha)
    return reciprocal_terms(positions, mu, box, alpha=alpha, k_max=check_k_max(k_max),
                            prefactor=1.0, field=True)[1]


def n_kvectors(k_max) -> int:
    """Number of k-vectors (k_z > 0 half space) of the ellipsoidal cut ``k_max``."""
    return int(_kgroups_cached(tuple(int(v) for v in k_max))[1][-1])
