"""Mutual induction (paper eqn 14): against dense linear solves built independently, closed
forms on a simple cubic lattice, and the size of the effect at the paper's spacing."""
import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import dipolar, induction
from kernel.constants import EPS0

SIGMA = 200e-9


def _alpha_p_for(c):
    """alpha_p [C m^2/V] with alpha_p / (4 pi EPS0) = c [m^3]."""
    return 4 * np.pi * EPS0 * c


def test_two_dipoles_in_a_huge_box_against_2x2_solve():
    # z-field of dipole mu_j at separation r: mu_j (3 z^2/r^2 - 1)/r^3 (Gaussian, paper eqn 18)
    L = 2000 * SIGMA
    box = np.array([L, L, L])
    pos = np.array([[0.5 * L, 0.5 * L, 0.5 * L], [0.5 * L + 1.0 * SIGMA, 0.5 * L, 0.5 * L + 1.5 * SIGMA]])
    d = pos[1] - pos[0]
    r = np.linalg.norm(d)
    g = (3 * d[2] ** 2 / r ** 2 - 1) / r ** 3
    c = 0.25 * SIGMA ** 3               # large coupling: a visible effect
    mu0 = np.array([1e-24, 0.7e-24])
    # (1 - c g J) mu = mu0 with J the exchange matrix
    A = np.array([[1.0, -c * g], [-c * g, 1.0]])
    expected = np.linalg.solve(A, mu0)
    p = dipolar.tune(box, 2, 1e-24, accuracy=1e-9, prefactor=1.0, method="ewald")
    mu, info = induction.induce(pos, box, mu0=mu0, alpha_p=_alpha_p_for(c), eps_m=2.0, params=p,
                                boundary="vacuum-box-center", tol=1e-13)
    assert info["converged"]
    # images at 2000 sigma and the surface term change mu by < 1e-9 relative
    assert_allclose(mu, expected, rtol=1e-8)
    assert_allclose(info["max_rel_change"], np.max(np.abs(expected - mu0) / mu0), rtol=1e-6)


@pytest.fixture(scope="module")
def periodic():
    rng = np.random.default_rng(4)
    n = 12
    box = np.array([4.0, 4.5, 5.0]) * SIGMA * 2
    while True:
        pos = rng.random((n, 3)) * box
        dd = pos[:, None] - pos[None]
        dd -= box * np.round(dd / box)
        if (np.sqrt((dd ** 2).sum(-1)) + 9 * np.eye(n)).min() > SIGMA:
            break
    mu0 = rng.normal(1.0, 0.2, n) * 1e-24
    p = dipolar.tune(box, n, 1e-24, accuracy=1e-10, prefactor=1.0, method="ewald")
    return pos, box, mu0, p


def _dense(pos, box, p, boundary):
    """A_ij = -dG_i/dmu_j, one column per unit dipole (G is linear in mu)."""
    n = len(pos)
    return -np.column_stack([dipolar.field_z(pos, np.eye(n)[j], box, params=p, boundary=boundary)
                             for j in range(n)])


@pytest.mark.parametrize("boundary", ["tinfoil", "vacuum-box"])
def test_periodic_against_dense_solve(periodic, boundary):
    pos, box, mu0, p = periodic
    c = 0.125 * SIGMA ** 3 * 0.9       # beta R^3 with beta = 0.9
    A = _dense(pos, box, p, boundary)
    assert_allclose(A, A.T, rtol=1e-8, atol=1e-10 * np.abs(A).max())   # Hessian: symmetric
    expected = np.linalg.solve(np.eye(len(pos)) + c * A, mu0)
    mu, info = induction.induce(pos, box, mu0=mu0, alpha_p=_alpha_p_for(c), eps_m=2.0, params=p,
                                boundary=boundary, tol=1e-12)
    assert info["converged"] and info["method"] == "fixed-point"
    assert_allclose(mu, expected, rtol=1e-10)
    assert info["residual"] < 1e-11


def test_gmres_fallback_when_fixed_point_diverges(periodic):
    pos, box, mu0, p = periodic
    A = _dense(pos, box, p, "tinfoil")
    lam = np.linalg.eigvalsh(0.5 * (A + A.T))
    c = 1.5 / np.abs(lam).max()        # spectral radius 1.5: fixed point cannot converge
    M = np.eye(len(pos)) + c * A
    expected = np.linalg.solve(M, mu0)
    mu, info = induction.induce(pos, box, mu0=mu0, alpha_p=_alpha_p_for(c), eps_m=2.0, params=p,
                                boundary="tinfoil", tol=1e-12, max_iter=500)
    assert info["method"] == "gmres" and info["converged"]
    assert_allclose(mu, expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max())


def test_sc_lattice_closed_form_and_paper_size():
    """SC at the paper's spacing r_p = 4 sigma, beta = (100-2)/(100+4): with tin foil the local
    field of a perfect cubic lattice is G = (4 pi/3) rho mu, so mu = mu0 / (1 - beta eta) exactly;
    with vacuum-box at ell = 1 it vanishes (mu = mu0).  The change is below 1 %, the paper's
    'weak' regime (its estimate 1/(8 eps_m r*^3) = 1e-3 is one neighbour's field over E)."""
    n = 3
    rp = 4 * SIGMA
    g = np.arange(n) * rp
    pos = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    box = np.full(3, n * rp)
    beta = (100 - 2) / (100 + 4)
    R = SIGMA / 2
    eta = (4 * np.pi / 3) * R ** 3 / rp ** 3
    alpha_p = 4 * np.pi * EPS0 * R ** 3 * beta          # eqn 15
    E = 250e6
    mu0 = np.full(len(pos), alpha_p * E)
    p = dipolar.tune(box, len(pos), mu0[0], accuracy=1e-10, prefactor=1.0, method="ewald")
    mu, info = induction.induce(pos, box, mu0=mu0, alpha_p=alpha_p, eps_m=2.0, params=p,
                                boundary="tinfoil")
    assert_allclose(mu, mu0 / (1 - beta * eta), rtol=1e-9)
    assert_allclose(info["max_rel_change"], beta * eta / (1 - beta * eta), rtol=1e-6)
    assert info["max_rel_change"] < 0.01
    mu, info = induction.induce(pos, box, mu0=mu0, alpha_p=alpha_p, eps_m=2.0, params=p,
                                boundary="vacuum-box")
    assert_allclose(mu, mu0, rtol=1e-9)


def test_validation(periodic):
    pos, box, mu0, p = periodic
    with pytest.raises(ValueError, match="unknown boundary 'open'.*tinfoil"):
        induction.induce(pos, box, mu0=mu0, alpha_p=1e-30, eps_m=2.0, params=p, boundary="open")
    with pytest.raises(ValueError, match="alpha_p must be"):
        induction.induce(pos, box, mu0=mu0, alpha_p=-1.0, eps_m=2.0, params=p, boundary="tinfoil")
    with pytest.raises(ValueError, match="eps_m must be"):
        induction.induce(pos, box, mu0=mu0, alpha_p=1e-30, eps_m=0.0, params=p, boundary="tinfoil")
