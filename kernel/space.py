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
    """Positions (N, 3) [m] wrapped into [0, L) (never equal to L: ``np.mod`` can round up)."""
    box = np.asarray(box, dtype=np.float64)
    p = np.mod(positions, box)
    return np.where(p >= box, p - box, p)


def minimum_image(d, box):
    """Minimum-image displacement vectors (..., 3) [m]."""
    box = np.asarray(box, dtype=np.float64)
    return d - box * np.round(d / box)


@njit(cache=True, inline="always")
def min_image_1d(d, length):
    """Minimum image of one displacement component d [m] in a period ``length`` [m]."""
    return d - length * np.round(d / length)


def stretched_box(box0, lam):
    """Constant-volume tetragonal box: L_z = lam L_z0, L_x,y = L_0 / sqrt(lam) [m]."""
    return np.asarray(box0, float) * np.array([lam ** -0.5, lam ** -0.5, lam])


def distortion_scale(ell):
    """Axis factors (ell^(-1/3), ell^(-1/3), ell^(2/3)) of the constant-volume distortion c/a = ell."""
    return np.array([ell ** (-1.0 / 3.0), ell ** (-1.0 / 3.0), ell ** (2.0 / 3.0)])
