"""Induced dipoles of the inclusions (paper eqns 14-17) and the electrostatic prefactor.

Spheres of diameter sigma (radius R = sigma / 2), permittivity eps_p, in a host of permittivity
eps_m; field E along z. Clausius-Mossotti factor beta = (eps_p - eps_m) / (eps_p + 2 eps_m).
Polydisperse spheres (radii R_i): eqn 15 per particle, mu_i = 4 pi eps0 R_i^3 beta E
(``polarisabilities``, ``structure_dipoles``).
"""
from __future__ import annotations

import math

import numpy as np

from .constants import EPS0

HOSTS = ("slab", "sphere")


def _check(sigma, eps_p, eps_m):
    if not (isinstance(sigma, (int, float)) and math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a diameter > 0 [m], got {sigma!r}")
    for name, value in (("eps_p", eps_p), ("eps_m", eps_m)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 1.0):
            raise ValueError(f"{name} must be a relative permittivity >= 1, got {value!r}")


def clausius_mossotti(*, eps_p, eps_m):
    """Clausius-Mossotti factor of a sphere in a host.

    Parameters
    ----------
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1].

    Returns
    -------
    float
        beta = (eps_p - eps_m) / (eps_p + 2 eps_m) [1].
    """
    return (eps_p - eps_m) / (eps_p + 2.0 * eps_m)


def polarisability(*, sigma, eps_p, eps_m, host="slab"):
    """Polarisability alpha_p of one sphere, mu = alpha_p E.

    host="slab" (eqn 15; alpha_m^z = 1, alpha_p^z = 1/3): alpha_p = 4 pi eps0 R^3 beta.
    host="sphere" (eqn 17): alpha_p = 4 pi eps0 R^3 beta * 3 eps_m / (eps_m + 2).

    Parameters
    ----------
    sigma : float
        Sphere diameter [m], R = sigma / 2.
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1], each >= 1.
    host : {"slab", "sphere"}, optional
        Shape of the host sample (``HOSTS``).

    Returns
    -------
    float
        alpha_p [C m^2 / V].

    Raises
    ------
    ValueError
        For a non-positive sigma, a permittivity below 1 or an unknown host.
    """
    _check(sigma, eps_p, eps_m)
    if host not in HOSTS:
        raise ValueError(f"unknown host {host!r}: allowed are {', '.join(HOSTS)}")
    r = 0.5 * sigma
    alpha = 4.0 * math.pi * EPS0 * r ** 3 * clausius_mossotti(eps_p=eps_p, eps_m=eps_m)
    if host == "sphere":
        alpha *= 3.0 * eps_m / (eps_m + 2.0)
    return alpha


def polarisabilities(*, radii, eps_p, eps_m, host="slab"):
    """Polarisabilities of spheres of given radii (polydisperse structures).

    Parameters
    ----------
    radii : array_like, shape (N,)
        Radii R_i [m], finite and > 0.
    eps_p, eps_m : float
        Relative permittivities [1].
    host : {"slab", "sphere"}, optional
        As ``polarisability``.

    Returns
    -------
    ndarray, shape (N,)
        alpha_i [C m^2 / V]: the formula of ``polarisability`` per particle, alpha_i = 4 pi eps0
        R_i^3 beta (slab host).

    Raises
    ------
    ValueError
        For radii that are not a 1-D array of positive lengths, or bad permittivities or host.
    """
    radii = np.asarray(radii, dtype=float)
    if radii.ndim != 1 or not np.all(np.isfinite(radii) & (radii > 0)):
        raise ValueError(f"radii must be a 1-D array of finite lengths > 0 [m], got {radii!r}")
    # unit-diameter polarisability (checks eps_p, eps_m, host) times (2 R_i)^3
    return polarisability(sigma=1.0, eps_p=eps_p, eps_m=eps_m, host=host) * (2.0 * radii) ** 3


def structure_dipoles(structure, *, E, eps_p, eps_m, host="slab"):
    """Bare dipoles of a structure in the applied field (eqn 15, no mutual induction).

    Parameters
    ----------
    structure : lattice.Structure
        Starting structure; its ``sigma`` or, polydisperse, its ``radii`` set the sizes.
    E : float
        Applied field along z [V/m].
    eps_p, eps_m : float
        Relative permittivities [1].
    host : {"slab", "sphere"}, optional
        As ``polarisability``.

    Returns
    -------
    mu : ndarray, shape (N,)
        z-dipoles mu_i = alpha_i E [C m].
    alpha_p : float or ndarray, shape (N,)
        Polarisability [C m^2 / V]: one float (monodisperse) or one per particle (polydisperse).
    """
    if not structure.polydisperse:
        alpha = polarisability(sigma=float(structure.sigma), eps_p=eps_p, eps_m=eps_m, host=host)
        return np.full(structure.n, alpha * E), alpha
    alpha = polarisabilities(radii=structure.radii, eps_p=eps_p, eps_m=eps_m, host=host)
    return alpha * E, alpha


def dipole_moment(E, *, sigma, eps_p, eps_m, host="slab"):
    """Dipole moment of one sphere in the applied field (eqns 14-17, without the mutual-induction sum).

    Parameters
    ----------
    E : float
        Applied field [V/m].
    sigma, eps_p, eps_m, host
        As ``polarisability``.

    Returns
    -------
    float
        mu = alpha_p E [C m].
    """
    return polarisability(sigma=sigma, eps_p=eps_p, eps_m=eps_m, host=host) * E


def prefactor(eps_m):
    """Electrostatic prefactor: SI energy = prefactor * Gaussian form.

    Parameters
    ----------
    eps_m : float
        Matrix relative permittivity [1], > 0.

    Returns
    -------
    float
        1 / (4 pi eps0 eps_m) [m/F].

    Raises
    ------
    ValueError
        For a non-finite or non-positive eps_m.
    """
    if not (isinstance(eps_m, (int, float)) and math.isfinite(eps_m) and eps_m > 0):
        raise ValueError(f"eps_m must be a relative permittivity > 0, got {eps_m!r}")
    return 1.0 / (4.0 * math.pi * EPS0 * eps_m)
