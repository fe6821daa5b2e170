"""Ewald lattice sums of z-dipoles on a Bravais lattice: the energy per particle and the
force-constant (dynamical) matrix at any wavevector, for the infinite lattice.

For two equal z-dipoles V(r) = -p d_z^2 (1/r) (p = prefactor mu^2 [J m^3], the pair energy of
eqn 21), so

- the energy per particle in tin-foil surroundings is U = -(p / 2) S, S = sum_{R != 0}
  d_z^2 (1/R) (conditionally convergent: the tin-foil sum omits the G = 0 term); S = 4 pi / (3 v)
  on every cubic lattice (the Lorentz cavity field);
- the force-constant tensor of a pair is -p t_ab(R), t_ab = d_a d_b d_z d_z (1/r) (decays as
  r^-5: its sums converge absolutely), and the Bloch block of the Hessian of the lattice is
  D(k) = -p [T(0) - T(k)], T(k) = sum_{R != 0} t(R) exp(i k.R).

Both by Ewald summation, 1/r = erfc(alpha r)/r + erf(alpha r)/r: the real part with Smith's B_n
functions, the smooth part on the reciprocal lattice (for T: (4 pi / v) sum_G (q_a q_b q_z^2 /
q^2) exp(-q^2 / 4 alpha^2) at q = k + G; at k != 0 the G = 0 term is the long-wavelength
depolarisation of the mode, at k = 0 it vanishes), minus the smooth part's value at r = 0
((8 alpha^5 / (5 sqrt pi)) (delta_ab + 2 delta_az delta_bz) for T, -4 alpha^3 / (3 sqrt pi) for
S). Converged to about 1e-12 relative (EWALD_DECAY). The trace of T(k) is exactly 0 (the
Laplacian of 1/r vanishes), so -D(k) always has a positive eigenvalue.

Units: SI; lattice vectors in m, wavevectors in 1/m.
"""
from __future__ import annotations

import functools
import math

import numpy as np
from scipy.special import erfc

from kernel.space import distortion_scale

__all__ = ["primitive_cell", "reciprocal_cell", "dipole_tensor_sum", "dipole_sum_zz",
           "dipolar_blocks", "EWALD_DECAY"]

EWALD_DECAY = 6.5
"""alpha r_cut = q_cut / (2 alpha) = 6.5: erfc(6.5) = 4e-20 and exp(-6.5^2) = 5e-19, so both
Ewald parts are converged to about 1e-12 relative with the fourth derivatives' prefactors."""

_PRIMITIVE = {
    "sc": np.eye(3),
    "bcc": 0.5 * np.array([[-1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, -1.0]]),
    "fcc": 0.5 * np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 0.0]]),
}
_SQRT_PI = math.sqrt(math.pi)


def primitive_cell(kind, *, r_p, ell=1.0):
    """Primitive vectors of a (distorted) Bravais lattice.

    Parameters
    ----------
    kind : {"sc", "bcc", "fcc"}
        Bravais lattice.
    r_p : float
        Cubic lattice constant [m].
    ell : float, optional
        Constant-volume distortion c/a [1] (x, y scaled by ell^-1/3, z by ell^2/3, as
        ``kernel.lattice``).

    Returns
    -------
    ndarray, shape (3, 3)
        Primitive vectors as rows [m].

    Raises
    ------
    ValueError
        For a kind that is not a Bravais lattice (random).
    """
    if kind not in _PRIMITIVE:
        raise ValueError(f"the onset needs a Bravais lattice: kind must be one of "
                         f"{', '.join(_PRIMITIVE)}, got {kind!r}")
    return _PRIMITIVE[kind] * (r_p * distortion_scale(ell))[None, :]


def reciprocal_cell(cell):
    """Reciprocal vectors of a cell.

    Parameters
    ----------
    cell : array_like, shape (3, 3)
        Lattice vectors a_i as rows [m].

    Returns
    -------
    ndarray, shape (3, 3)
        Reciprocal vectors b_i as rows, a_i . b_j = 2 pi delta_ij [1/m].
    """
    return 2.0 * math.pi * np.linalg.inv(np.asarray(cell, float)).T


@functools.lru_cache(maxsize=64)
def _index_box(span):
    """Integer vectors n with |n_i| <= span_i, (m, 3) (cached: the path revisits the same few)."""
    n = np.stack(np.meshgrid(*[np.arange(-s, s + 1) for s in span], indexing="ij"),
                 axis=-1).reshape(-1, 3).astype(float)
    n.flags.writeable = False
    return n


def _points_within(cell, radius, *, include_origin):
    """All lattice vectors n . cell with |.| <= radius, (m, 3)."""
    recip = reciprocal_cell(cell)
    span = tuple(int(math.ceil(radius * np.linalg.norm(recip[i]) / (2.0 * math.pi)))
                 for i in range(3))
    r = _index_box(span) @ np.asarray(cell, float)
    d2 = np.einsum("ij,ij->i", r, r)
    keep = d2 <= radius * radius
    if not include_origin:
        keep &= d2 > 0
    return r[keep]


def _alpha(cell):
    # balances the real and reciprocal term counts (about 160 each at EWALD_DECAY)
    return _SQRT_PI / abs(np.linalg.det(cell)) ** (1.0 / 3.0)


def _b_functions(r, alpha, n_max):
    """Smith's B_0 .. B_n_max of erfc(alpha r)/r at distances r (m,): B_n = -(1/r) dB_{n-1}/dr."""
    b = [erfc(alpha * r) / r]
    gauss = np.exp(-(alpha * r) ** 2) / (alpha * _SQRT_PI)
    for n in range(1, n_max + 1):
        b.append(((2 * n - 1) * b[-1] + (2.0 * alpha * alpha) ** n * gauss) / (r * r))
    return b


def _fourth_derivative_zz(vec, b2, b3, b4):
    """d_a d_b d_z d_z of a radial function with Smith coefficients B2..B4 at vectors vec (m, 3):
    (delta_ab + 2 delta_az delta_bz) B2 - (delta_ab z^2 + 2 delta_az x_b z + 2 delta_bz x_a z
    + x_a x_b) B3 + x_a x_b z^2 B4, (m, 3, 3)."""
    z = vec[:, 2]
    eye = np.eye(3)
    ez = eye[2]
    xz = vec * z[:, None]
    xx = vec[:, :, None] * vec[:, None, :]
    t = (eye + 2.0 * np.outer(ez, ez))[None, :, :] * b2[:, None, None]
    t -= (eye[None, :, :] * (z * z)[:, None, None]
          + 2.0 * (ez[None, :, None] * xz[:, None, :] + xz[:, :, None] * ez[None, None, :])
          + xx) * b3[:, None, None]
    return t + xx * (z * z * b4)[:, None, None]


def dipole_tensor_sum(kvecs, cell):
    """Lattice sum T(k) = sum_{R != 0} d_a d_b d_z d_z (1/|R|) exp(i k.R) by Ewald (module docstring).

    Parameters
    ----------
    kvecs : array_like, shape (nk, 3) or (3,)
        Wavevectors [1/m].
    cell : array_like, shape (3, 3)
        Bravais lattice vectors as rows [m].

    Returns
    -------
    ndarray, shape (nk, 3, 3)
        T(k) [1/m^5], real (inversion symmetry), traceless.
    """
    kvecs = np.atleast_2d(np.asarray(kvecs, float))
    cell = np.asarray(cell, float)
    alpha = _alpha(cell)
    volume = abs(float(np.linalg.det(cell)))
    rvec = _points_within(cell, EWALD_DECAY / alpha, include_origin=False)
    r = np.sqrt(np.sum(rvec * rvec, axis=1))
    _, _, b2, b3, b4 = _b_functions(r, alpha, 4)
    out = np.einsum("kr,rab->kab", np.cos(kvecs @ rvec.T),
                    _fourth_derivative_zz(rvec, b2, b3, b4))
    kmax = float(np.max(np.linalg.norm(kvecs, axis=1)))
    gvec = _points_within(reciprocal_cell(cell), 2.0 * alpha * EWALD_DECAY + kmax,
                          include_origin=True)
    q = kvecs[:, None, :] + gvec[None, :, :]
    q2 = np.sum(q * q, axis=2)
    zero = q2 == 0.0                  # q = 0 (k = 0, G = 0): the limit of the term is 0
    w = np.where(zero, 0.0, q[:, :, 2] ** 2 / np.where(zero, 1.0, q2)
                 * np.exp(-q2 / (4.0 * alpha * alpha)))
    out += (4.0 * math.pi / volume) * np.einsum("kg,kga,kgb->kab", w, q, q)
    ez = np.eye(3)[2]
    return out - (8.0 * alpha ** 5 / (5.0 * _SQRT_PI)) * (np.eye(3) + 2.0 * np.outer(ez, ez))


def dipole_sum_zz(cell):
    """Tin-foil lattice sum S = sum_{R != 0} d_z^2 (1/|R|) (G = 0 term omitted).

    The energy per particle of the lattice of equal z-dipoles is -prefactor mu^2 S / 2.

    Parameters
    ----------
    cell : array_like, shape (3, 3)
        Bravais lattice vectors as rows [m].

    Returns
    -------
    float
        S [1/m^3]; 4 pi / (3 v) on every cubic lattice (v the volume per site).
    """
    cell = np.asarray(cell, float)
    alpha = _alpha(cell)
    volume = abs(float(np.linalg.det(cell)))
    rvec = _points_within(cell, EWALD_DECAY / alpha, include_origin=False)
    r = np.sqrt(np.sum(rvec * rvec, axis=1))
    _, b1, b2 = _b_functions(r, alpha, 2)
    real = float(np.sum(-b1 + rvec[:, 2] ** 2 * b2))
    gvec = _points_within(reciprocal_cell(cell), 2.0 * alpha * EWALD_DECAY, include_origin=False)
    g2 = np.sum(gvec * gvec, axis=1)
    recip = -(4.0 * math.pi / volume) * float(np.sum(gvec[:, 2] ** 2 / g2
                                                     * np.exp(-g2 / (4.0 * alpha * alpha))))
    return real + recip + 4.0 * alpha ** 3 / (3.0 * _SQRT_PI)


def dipolar_blocks(kvecs, cell, *, pair):
    """Bloch blocks D(k) = -pair [T(0) - T(k)] of the dipolar Hessian of the lattice.

    Parameters
    ----------
    kvecs : array_like, shape (nk, 3) or (3,)
        Wavevectors [1/m].
    cell : array_like, shape (3, 3)
        Bravais lattice vectors as rows [m].
    pair : float
        prefactor mu^2 [J m^3] (the z-dipoles' pair-energy constant of eqn 21).

    Returns
    -------
    ndarray, shape (nk, 3, 3)
        D(k) [N/m].
    """
    kvecs = np.atleast_2d(np.asarray(kvecs, float))
    t = dipole_tensor_sum(np.concatenate([np.zeros((1, 3)), kvecs]), cell)
    return -pair * (t[:1] - t[1:])
