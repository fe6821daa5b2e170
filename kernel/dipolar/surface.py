"""The self and surface (boundary) terms of the dipolar Ewald sum, with the depolarisation factors.

Gaussian form times ``prefactor``; M2 = sum_i mu_i^2, M_z = sum_i mu_i, V = L_x L_y L_z.

- self: -(2 alpha^3 / (3 sqrt(pi))) M2; no forces, no virial (independent of positions and box at
  fixed alpha); its field +(4 alpha^3 / (3 sqrt(pi))) mu_i removes the dipole's own field.
- surface: (2 pi / V) D_z M_z^2 with the depolarisation factor D_z of the boundary convention:
  tin-foil 0, box-shaped vacuum sample the volume-averaged Aharoni factor of the box
  (``kernel.demag.prism_demag_z``), the same sample seen at its centre the centre factor
  (``demag.prism_center_depol_z``), sphere 1/3, slab normal to z 1 (Yeh & Berkowitz). No
  forces (M_z does not depend on positions); virial W_aa = (2 pi M_z^2 / V)(D - L_a dD/dL_a);
  field -(4 pi / V) D_z M_z.
"""
from __future__ import annotations

import numpy as np

from .. import demag
from ..efv import EFV
from .common import as_box, as_system, check_alpha, check_boundary
from .pair import SQRT_PI

__all__ = ["self_energy", "self_term", "self_field", "depolarisation_factor", "surface",
           "surface_field"]


def self_energy(mu, *, alpha, prefactor) -> float:
    """Ewald self energy -(2 alpha^3 / (3 sqrt(pi))) sum mu^2 [J] (alpha [1/m], mu [C m])."""
    return float(-prefactor * 2.0 * alpha**3 / (3.0 * SQRT_PI) * np.dot(mu, mu))


def self_term(mu, box, *, alpha, prefactor) -> EFV:
    """The self term as an EFV [J, N, J]: ``self_energy``, zero forces, zero virial."""
    as_box(box)
    check_alpha(alpha)
    mu = np.asarray(mu, dtype=np.float64)
    if not np.all(np.isfinite(mu)):
        raise ValueError("mu must be finite (found NaN or inf)")
    return EFV(self_energy(mu, alpha=alpha, prefactor=prefactor), np.zeros((mu.shape[0], 3)),
               np.zeros((3, 3)))


def self_field(mu, *, alpha) -> np.ndarray:
    """Gaussian field (N,) [C/m^2] of the self term, -dU_self/dmu_i / prefactor."""
    return (4.0 * alpha**3 / (3.0 * SQRT_PI)) * mu


def depolarisation_factor(box, boundary) -> tuple[float, np.ndarray]:
    """Depolarisation factor of a boundary convention.

    Parameters
    ----------
    box : (3,) array [m]
    boundary : str
        One of ``kernel.constants.BOUNDARIES``.

    Returns
    -------
    (float, (3,) array)
        D_z [1] and its gradient dD_z/dL_a [1/m] (zero for the fixed shapes).
    """
    box = as_box(box)
    check_boundary(boundary)
    if boundary == "tinfoil":
        return 0.0, np.zeros(3)
    if boundary == "vacuum-sphere":
        return 1.0 / 3.0, np.zeros(3)
    if boundary == "slab":
        return 1.0, np.zeros(3)
    if boundary == "vacuum-box":
        return demag.prism_demag_z(*box), demag.prism_demag_z_grad(*box)
    return demag.prism_center_depol_z(*box), demag.prism_center_depol_z_grad(*box)


def surface(positions, mu, box, *, boundary, prefactor) -> EFV:
    """Surface term (2 pi / V) D_z M_z^2 (times prefactor) [J], M_z = sum mu_i, its exactly zero
    forces and virial W_aa = (2 pi M_z^2 / V)(D - L_a dD/dL_a) [J], consistent with -dU/d(strain)
    for every diagonal box deformation (volume changes included); fixed-shape terms (sphere, slab)
    are isotropic and add nothing to W_zz - (W_xx + W_yy)/2. positions (N, 3) [m] only set N."""
    positions, mu, box = as_system(positions, mu, box)
    D, dD = depolarisation_factor(box, boundary)
    V = float(np.prod(box))
    Mz = float(np.sum(mu))
    c = 2.0 * np.pi * Mz * Mz / V
    vir = np.diag(c * (D - box * dD))
    return EFV(prefactor * c * D, np.zeros((mu.shape[0], 3)), prefactor * vir)


def surface_field(mu, box, *, boundary) -> np.ndarray:
    """Gaussian field (N,) [C/m^2] of the surface term, -(4 pi / V) D_z M_z at every dipole."""
    D, _ = depolarisation_factor(box, boundary)
    return np.full(np.shape(mu), -(4.0 * np.pi / float(np.prod(box))) * D * float(np.sum(mu)))
