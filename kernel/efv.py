"""The one result type every interaction term returns: energy, forces and virial.

Virial convention (used by every term, tested against -dE/d(strain)):
``virial[a, b] = sum over pairs of r_ij[a] * F_ij[b]`` with ``r_ij = r_i - r_j`` (minimum image)
and ``F_ij`` the force on i from j; the configurational pressure tensor is ``virial / V``.
For a box stretch at constant volume, L_z = lam * L_z0, L_x = L_y = L_0 / sqrt(lam):
``-dE/dlam = (virial_zz - (virial_xx + virial_yy) / 2) / lam``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


class EFV(NamedTuple):
    """Energy, forces and virial of one interaction term.

    Parameters
    ----------
    energy : float
        Potential energy [J].
    forces : ndarray, shape (N, 3)
        Force on each particle [N].
    virial : ndarray, shape (3, 3)
        Virial [J], ``sum over pairs r_ij[a] F_ij[b]`` (module docstring); pressure = virial / V.
    """

    energy: float
    forces: np.ndarray
    virial: np.ndarray
