"""Tests of kernel.dipoles: eqns 14-17 and the electrostatic prefactor."""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import dipoles, theory
from kernel.constants import EPS0

SIGMA = 200e-9


def test_paper_dipole_moment_value():
    # Slab host (eqn 15), sigma = 200 nm, eps_p = 100, eps_m = 2, E = 250 MV/m:
    # mu = 4 pi eps0 (sigma/2)^3 (98/104) E, written out by hand.
    expected = 4 * math.pi * 8.8541878128e-12 * (100e-9) ** 3 * (98 / 104) * 250e6
    mu = dipoles.dipole_moment(250e6, sigma=SIGMA, eps_p=100.0, eps_m=2.0)
    assert_allclose(mu, expected, rtol=1e-14)
    assert_allclose(mu, 2.6211e-23, rtol=1e-4)


@pytest.mark.parametrize("eps_p,eps_m", [(100.0, 2.0), (10.0, 4.7), (2.0, 2.0), (1.5, 3.0)])
def test_slab_and_sphere_hosts_follow_from_eqn_10(eps_p, eps_m):
    # Eqn 10 with alpha_p^z = 1/3 (sphere) reduces to eqn 15 for a slab host (alpha_m^z = 1)
    # and to eqn 17 for a spherical host (alpha_m^z = 1/3).
    E = 1e6
    slab = theory.dipole_moment_general(E, sigma=SIGMA, eps_p=eps_p, eps_m=eps_m,
                                        alpha_p_z=1 / 3, alpha_m_z=1.0)
    sphere = theory.dipole_moment_general(E, sigma=SIGMA, eps_p=eps_p, eps_m=eps_m,
                                          alpha_p_z=1 / 3, alpha_m_z=1 / 3)
    tol = dict(rtol=1e-13, atol=1e-40)
    assert_allclose(dipoles.polarisability(sigma=SIGMA, eps_p=eps_p, eps_m=eps_m) * E, slab, **tol)
    assert_allclose(dipoles.dipole_moment(E, sigma=SIGMA, eps_p=eps_p, eps_m=eps_m, host="sphere"),
                    sphere, **tol)
    ratio = 3 * eps_m / (eps_m + 2)
    assert_allclose(dipoles.polarisability(sigma=SIGMA, eps_p=eps_p, eps_m=eps_m, host="sphere"),
                    ratio * dipoles.polarisability(sigma=SIGMA, eps_p=eps_p, eps_m=eps_m), **tol)


def test_no_contrast_no_dipole():
    # Section 4: eps_p = eps_m gives mu = 0.
    assert dipoles.dipole_moment(1e8, sigma=SIGMA, eps_p=3.0, eps_m=3.0) == 0.0


def test_dipole_scales_with_volume_and_field():
    a = dipoles.dipole_moment(1e6, sigma=SIGMA, eps_p=50.0, eps_m=2.0)
    b = dipoles.dipole_moment(2e6, sigma=2 * SIGMA, eps_p=50.0, eps_m=2.0)
    assert_allclose(b / a, 16.0, rtol=1e-14)
    arr = dipoles.dipole_moment(np.array([1e6, 3e6]), sigma=SIGMA, eps_p=50.0, eps_m=2.0)
    assert_allclose(arr, [a, 3 * a], rtol=1e-14)


def test_prefactor():
    assert_allclose(dipoles.prefactor(2.0), 1 / (8 * math.pi * EPS0), rtol=1e-15)
    # Two head-to-tail dipoles of 1e-23 C m at 1 um in eps_m = 2: -2 k mu^2 / r^3.
    u = -2 * dipoles.prefactor(2.0) * (1e-23) ** 2 / (1e-6) ** 3
    assert_allclose(u, -2 * 8.98755e9 / 2 * 1e-46 / 1e-18, rtol=1e-5)


@pytest.mark.parametrize("kwargs,match", [
    ({"sigma": -1.0, "eps_p": 10.0, "eps_m": 2.0}, "sigma must be a diameter > 0"),
    ({"sigma": SIGMA, "eps_p": 0.5, "eps_m": 2.0}, "eps_p must be a relative permittivity >= 1"),
    ({"sigma": SIGMA, "eps_p": 10.0, "eps_m": float("nan")}, "eps_m must be"),
    ({"sigma": SIGMA, "eps_p": 10.0, "eps_m": 2.0, "host": "cube"},
     "unknown host 'cube': allowed are slab, sphere"),
])
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        dipoles.polarisability(**kwargs)
    with pytest.raises(ValueError, match="eps_m must be a relative permittivity > 0"):
        dipoles.prefactor(0.0)
