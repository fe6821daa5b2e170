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
    """Energy [J], forces (N, 3) [N] and virial (3, 3) [J] of one interaction term."""

    energy: float
    forces: np.ndarray
    virial: np.ndarray


def total(*terms: EFV) -> EFV:
    """Sum of several terms acting on the same particles."""
    if not terms:
        raise ValueError("total() needs at least one term")
    energy = float(sum(t.energy for t in terms))
    forces = np.sum([t.forces for t in terms], axis=0)
    virial = np.sum([t.virial for t in terms], axis=0)
    return EFV(energy, forces, virial)


def zero(n: int) -> EFV:
    """The term of no interaction on n particles."""
    return EFV(0.0, np.zeros((n, 3)), np.zeros((3, 3)))
