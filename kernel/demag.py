"""Demagnetising (depolarising) factors of box-shaped and spheroidal samples.

Used by the Ewald surface terms (``kernel.dipolar.surface``): a macroscopic sample with the shape of
the periodic box, in vacuum, adds (2 pi / V) D_z M_z^2 (Gaussian form) to the tin-foil energy.

- ``prism_demag_z``: volume-averaged (magnetometric) factor of a rectangular prism, Aharoni,
  J. Appl. Phys. 83, 3432 (1998), eqn 1.  A finite block of image cells converges to this in its
  total energy per particle (tests/test_direct.py).
- ``prism_center_depol_z``: the factor of the field at the prism centre, from two uniformly charged
  faces z = +-c: D_c = (2/pi) arctan(a b / (c sqrt(a^2 + b^2 + c^2))) (half-edges a, b, c).  The
  central cell of a finite block converges to this.

All sizes are full edge lengths [m] (any length unit: the factors are dimensionless and scale
invariant).  Derivatives (for the virial of box-shaped surface terms) are by complex step, which is
exact to rounding (both formulas are analytic in the edges near the real axis).
"""
from __future__ import annotations

import numpy as np


def _check_edges(Lx, Ly, Lz):
    for name, v in (("Lx", Lx), ("Ly", Ly), ("Lz", Lz)):
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"prism edge {name} must be a finite positive length, got {v!r}")


def _aharoni(a, b, c):
    """pi D_z / pi for half-edges a, b, c (real or complex, for complex-step derivatives)."""
    r = np.sqrt(a * a + b * b + c * c)
    rab = np.sqrt(a * a + b * b)
    rbc = np.sqrt(b * b + c * c)
    rac = np.sqrt(a * a + c * c)
    piD = ((b * b - c * c) / (2 * b * c) * np.log((r - a) / (r + a))
           + (a * a - c * c) / (2 * a * c) * np.log((r - b) / (r + b))
           + b / (2 * c) * np.log((rab + a) / (rab - a))
           + a / (2 * c) * np.log((rab + b) / (rab - b))
           + c / (2 * a) * np.log((rbc - b) / (rbc + b))
           + c / (2 * b) * np.log((rac - a) / (rac + a))
           + 2 * np.arctan(a * b / (c * r))
           + (a ** 3 + b ** 3 - 2 * c ** 3) / (3 * a * b * c)
           + (a * a + b * b - 2 * c * c) * r / (3 * a * b * c)
           + c * (rac + rbc) / (a * b)
           - (rab ** 3 + rbc ** 3 + rac ** 3) / (3 * a * b * c))
    return piD / np.pi


def _center(a, b, c):
    r = np.sqrt(a * a + b * b + c * c)
    return (2.0 / np.pi) * np.arctan(a * b / (c * r))


def prism_demag_z(Lx: float, Ly: float, Lz: float) -> float:
    """Volume-averaged demagnetising factor D_z of a rectangular prism (Aharoni 1998, eqn 1).

    Parameters
    ----------
    Lx, Ly, Lz : float
        Full edge lengths [m] (or any common unit: the factor is scale invariant), finite and > 0.

    Returns
    -------
    float
        D_z [1], in (0, 1); 1/3 for a cube, and D_x + D_y + D_z = 1 by permutation of the edges.

    Raises
    ------
    ValueError
        For an edge that is not a finite positive length.
    """
    _check_edges(Lx, Ly, Lz)
    return float(np.real(_aharoni(0.5 * Lx, 0.5 * Ly, 0.5 * Lz)))


def prism_center_depol_z(Lx: float, Ly: float, Lz: float) -> float:
    """Depolarising factor along z at the centre of a uniformly polarised prism.

    D_c = (2/pi) arctan(a b / (c sqrt(a^2 + b^2 + c^2))) with half-edges a, b, c [m]; the field of
    the two face charges +-P at z = +-c is -4 pi D_c P (Gaussian).

    Parameters
    ----------
    Lx, Ly, Lz : float
        Full edge lengths [m] (or any common unit: the factor is scale invariant), finite and > 0.

    Returns
    -------
    float
        D_c [1]; 1/3 for a cube.

    Raises
    ------
    ValueError
        For an edge that is not a finite positive length.
    """
    _check_edges(Lx, Ly, Lz)
    return float(_center(0.5 * Lx, 0.5 * Ly, 0.5 * Lz))


def _complex_step_grad(f, Lx, Ly, Lz):
    L = np.array([Lx, Ly, Lz], dtype=float)
    g = np.empty(3)
    for k in range(3):
        h = 1e-30 * L[k]
        Lc = L.astype(complex)
        Lc[k] += 1j * h
        g[k] = np.imag(f(0.5 * Lc[0], 0.5 * Lc[1], 0.5 * Lc[2])) / h
    return g


def prism_demag_z_grad(Lx: float, Ly: float, Lz: float) -> np.ndarray:
    """Gradient of ``prism_demag_z`` with respect to the edges (complex step, exact to rounding).

    Parameters
    ----------
    Lx, Ly, Lz : float
        Full edge lengths [m] (or any common unit: the factor is scale invariant), finite and > 0.

    Returns
    -------
    ndarray, shape (3,)
        (dD_z/dLx, dD_z/dLy, dD_z/dLz) [1/m].

    Raises
    ------
    ValueError
        For an edge that is not a finite positive length.
    """
    _check_edges(Lx, Ly, Lz)
    return _complex_step_grad(_aharoni, Lx, Ly, Lz)


def prism_center_depol_z_grad(Lx: float, Ly: float, Lz: float) -> np.ndarray:
    """Gradient of ``prism_center_depol_z`` with respect to the edges (complex step, exact to rounding).

    Parameters
    ----------
    Lx, Ly, Lz : float
        Full edge lengths [m] (or any common unit: the factor is scale invariant), finite and > 0.

    Returns
    -------
    ndarray, shape (3,)
        (dD_c/dLx, dD_c/dLy, dD_c/dLz) [1/m].

    Raises
    ------
    ValueError
        For an edge that is not a finite positive length.
    """
    _check_edges(Lx, Ly, Lz)
    return _complex_step_grad(_center, Lx, Ly, Lz)


def spheroid_demag_z(m: float) -> float:
    """Demagnetising factor along the symmetry axis z of a spheroid.

    Prolate (m > 1): N_z = [m/sqrt(m^2-1) ln(m + sqrt(m^2-1)) - 1]/(m^2-1);
    oblate (m < 1):  N_z = [1 - m/sqrt(1-m^2) arccos m]/(1-m^2); sphere 1/3 (series
    1/3 - (4/15)(m - 1) within 1e-4 of m = 1, where the closed forms cancel catastrophically).

    Parameters
    ----------
    m : float
        Aspect ratio c/a [1], > 0.

    Returns
    -------
    float
        N_z [1].

    Raises
    ------
    ValueError
        For a non-finite or non-positive m.
    """
    if not np.isfinite(m) or m <= 0:
        raise ValueError(f"spheroid aspect ratio m = c/a must be positive, got {m!r}")
    if abs(m - 1.0) < 1e-4:
        # Series about the sphere (the closed forms cancel catastrophically at m = 1):
        # N_z = 1/3 - (4/15)(m - 1) + O((m-1)^2).
        return 1.0 / 3.0 - 4.0 / 15.0 * (m - 1.0)
    if m > 1:
        s = np.sqrt(m * m - 1)
        return float((m / s * np.log(m + s) - 1) / (m * m - 1))
    s = np.sqrt(1 - m * m)
    return float((1 - m / s * np.arccos(m)) / (1 - m * m))
