"""Demagnetising factors: Aharoni's published values, the sum rule, and the centre factor checked
against a direct numerical integration of the field of the two charged faces."""
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import integrate

from kernel import demag


@pytest.mark.parametrize("edges, expected", [
    ((1, 1, 1), 1.0 / 3.0),
    ((1, 1, 2), 0.198316),      # Aharoni 1998, Table I
    ((1, 1, 10), 0.045731),
    ((1, 1, 0.1), 0.805078),
])
def test_prism_published_values(edges, expected):
    assert_allclose(demag.prism_demag_z(*edges), expected, atol=6e-7)


@pytest.mark.parametrize("edges", [(1, 2, 3), (0.3, 1, 5), (2, 2, 0.4), (1, 1, 2.5)])
def test_prism_sum_rule(edges):
    a, b, c = edges
    s = demag.prism_demag_z(a, b, c) + demag.prism_demag_z(b, c, a) + demag.prism_demag_z(c, a, b)
    assert_allclose(s, 1.0, rtol=1e-12)


def test_scale_invariance_and_xy_symmetry():
    assert_allclose(demag.prism_demag_z(2, 3, 5), demag.prism_demag_z(20, 30, 50), rtol=1e-12)
    assert_allclose(demag.prism_demag_z(2, 3, 5), demag.prism_demag_z(3, 2, 5), rtol=1e-12)


def _centre_factor_by_integration(Lx, Ly, Lz):
    # Face charges +-P at z = +-c: each gives E_z = -P * (solid angle of the face seen from the
    # centre) = -P int int c / (x^2 + y^2 + c^2)^(3/2) dx dy, so E_z = -2 P Omega = -4 pi D P.
    a, b, c = 0.5 * Lx, 0.5 * Ly, 0.5 * Lz
    omega, _ = integrate.dblquad(lambda y, x: c / (x * x + y * y + c * c) ** 1.5, -a, a, -b, b,
                                 epsabs=1e-12, epsrel=1e-12)
    return 2 * omega / (4 * np.pi)


@pytest.mark.parametrize("edges", [(1, 1, 1), (1, 1.3, 0.7), (1, 1, 2.5), (2, 0.5, 0.4)])
def test_centre_factor_against_integration(edges):
    assert_allclose(demag.prism_center_depol_z(*edges), _centre_factor_by_integration(*edges),
                    rtol=1e-9)


def test_centre_factor_cube():
    assert_allclose(demag.prism_center_depol_z(1, 1, 1), 1.0 / 3.0, rtol=1e-14)


@pytest.mark.parametrize("f, g", [(demag.prism_demag_z, demag.prism_demag_z_grad),
                                  (demag.prism_center_depol_z, demag.prism_center_depol_z_grad)])
def test_gradients_by_central_differences(f, g):
    L = np.array([1.0, 1.7, 0.6])
    h = 1e-5
    fd = [(f(*(L + h * e)) - f(*(L - h * e))) / (2 * h) for e in np.eye(3)]
    assert_allclose(g(*L), fd, rtol=1e-7, atol=1e-10)
    # D is scale invariant: sum_a L_a dD/dL_a = 0
    assert_allclose(np.dot(L, g(*L)), 0.0, atol=1e-12)


@pytest.mark.parametrize("m", [0.2, 0.5, 0.9999, 1.0, 1.00005, 2.0, 5.0])
def test_spheroid_against_integral(m):
    # Independent form: N_z = (m/2) int_0^inf ds / ((s + m^2)^(3/2) (s + 1)) for axes (1, 1, m)
    val, _ = integrate.quad(lambda s: 1.0 / ((s + m * m) ** 1.5 * (s + 1.0)), 0, np.inf,
                            epsabs=1e-13, epsrel=1e-12)
    assert_allclose(demag.spheroid_demag_z(m), 0.5 * m * val, rtol=2e-7)


@pytest.mark.parametrize("bad", [(0, 1, 1), (1, -1, 1), (1, 1, np.nan)])
def test_bad_edges_raise(bad):
    with pytest.raises(ValueError, match="finite positive"):
        demag.prism_demag_z(*bad)
    with pytest.raises(ValueError, match="finite positive"):
        demag.prism_center_depol_z(*bad)
