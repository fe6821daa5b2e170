"""Periodic orthorhombic space: wrapping, minimum image, the constant-volume stretched box and
the ell distortion. One owner for these conventions; Numba loops that need the minimum image
inline call :func:`min_image_1d`.

Units: lengths in m; a box is (3,) side lengths (L_x, L_y, L_z) of an orthorhombic cell with a
corner at the origin.
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["wrap", "minimum_image", "min_image_1d", "stretched_box", "distortion_scale"]


def wrap(positions, box):
    """Wrap positions into the periodic box.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Box side lengths (L_x, L_y, L_z) [m].

    Returns
    -------
    ndarray, shape (N, 3)
        Positions in [0, L) [m] (never equal to L: ``np.mod`` can round up, which is undone).
    """
    box = np.asarray(box, dtype=np.float64)
    p = np.mod(positions, box)
    return np.where(p >= box, p - box, p)


def minimum_image(d, box):
    """Minimum-image displacement vectors.

    Parameters
    ----------
    d : array_like, shape (..., 3)
        Displacements [m].
    box : array_like, shape (3,)
        Box side lengths [m].

    Returns
    -------
    ndarray, shape (..., 3)
        ``d - L round(d / L)`` per axis [m], each component within [-L/2, L/2].
    """
    box = np.asarray(box, dtype=np.float64)
    return d - box * np.round(d / box)


@njit(cache=True, inline="always")
def min_image_1d(d, length):
    """Minimum image of one displacement component (Numba, inlined in the kernels' loops).

    Parameters
    ----------
    d : float
        Displacement component [m].
    length : float
        Period along that axis [m].

    Returns
    -------
    float
        ``d - length round(d / length)`` [m].
    """
    return d - length * np.round(d / length)


def stretched_box(box0, lam):
    """Constant-volume tetragonal box stretched along z.

    Parameters
    ----------
    box0 : array_like, shape (3,)
        Reference box [m].
    lam : float
        Stretch ratio L_z / L_z0 [1].

    Returns
    -------
    ndarray, shape (3,)
        (L_x0 / sqrt(lam), L_y0 / sqrt(lam), lam L_z0) [m].
    """
    return np.asarray(box0, float) * np.array([lam ** -0.5, lam ** -0.5, lam])


def distortion_scale(ell):
    """Axis factors of the constant-volume distortion c/a = ell (paper Section 5.3).

    Parameters
    ----------
    ell : float
        Distortion c/a [1].

    Returns
    -------
    ndarray, shape (3,)
        (ell^(-1/3), ell^(-1/3), ell^(2/3)) [1]; their product is 1.
    """
    return np.array([ell ** (-1.0 / 3.0), ell ** (-1.0 / 3.0), ell ** (2.0 / 3.0)])
