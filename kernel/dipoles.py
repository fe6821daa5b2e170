"""Induced dipoles of the inclusions (paper eqns 14-17) and the electrostatic prefactor.

Spheres of diameter sigma (radius R = sigma / 2), permittivity eps_p, in a host of permittivity
eps_m; field E along z. Clausius-Mossotti factor beta = (eps_p - eps_m) / (eps_p + 2 eps_m).
"""
from __future__ import annotations

import math

from .constants import EPS0

HOSTS = ("slab", "sphere")


def _check(sigma, eps_p, eps_m):
    if not (isinstance(sigma, (int, float)) and math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a diameter > 0 [m], got {sigma!r}")
    for name, value in (("eps_p", eps_p), ("eps_m", eps_m)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 1.0):
            raise ValueError(f"{name} must be a relative permittivity >= 1, got {value!r}")


def clausius_mossotti(*, eps_p, eps_m):
    """beta = (eps_p - eps_m) / (eps_p + 2 eps_m) [1]."""
    return (eps_p - eps_m) / (eps_p + 2.0 * eps_m)


def polarisability(*, sigma, eps_p, eps_m, host="slab"):
    """Polarisability alpha_p [C m^2 / V] of one sphere, mu = alpha_p E.

    host="slab" (eqn 15; alpha_m^z = 1, alpha_p^z = 1/3): alpha_p = 4 pi eps0 R^3 beta.
    host="sphere" (eqn 17): alpha_p = 4 pi eps0 R^3 beta * 3 eps_m / (eps_m + 2).
    sigma : diameter [m]; eps_p, eps_m : relative permittivities [1].
    """
    _check(sigma, eps_p, eps_m)
    if host not in HOSTS:
        raise ValueError(f"unknown host {host!r}: allowed are {', '.join(HOSTS)}")
    r = 0.5 * sigma
    alpha = 4.0 * math.pi * EPS0 * r ** 3 * clausius_mossotti(eps_p=eps_p, eps_m=eps_m)
    if host == "sphere":
        alpha *= 3.0 * eps_m / (eps_m + 2.0)
    return alpha


def dipole_moment(E, *, sigma, eps_p, eps_m, host="slab"):
    """Dipole moment mu = alpha_p E [C m] of one sphere in the applied field E [V/m] (eqns 14-17,
    without the mutual-induction sum)."""
    return polarisability(sigma=sigma, eps_p=eps_p, eps_m=eps_m, host=host) * E


def prefactor(eps_m):
    """Electrostatic prefactor 1 / (4 pi eps0 eps_m) [m/F]: SI energy = prefactor * Gaussian form."""
    if not (isinstance(eps_m, (int, float)) and math.isfinite(eps_m) and eps_m > 0):
        raise ValueError(f"eps_m must be a relative permittivity > 0, got {eps_m!r}")
    return 1.0 / (4.0 * math.pi * EPS0 * eps_m)
