"""Harmonic network response (kernel.harmonic) against a dense, independently assembled
stiffness matrix: K = sum over bonds of chi [(1 - tau) n n^T + tau I] on the bond's blocks, the
solution by the pseudo-inverse (translations are its null space), the error estimate against the
true energy-norm error, and the Ritz value against the dense eigenvalues."""
import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import harmonic, lattice, springs
from kernel.space import minimum_image


def _network(kind="random", rest_scale=1.0, **kw):
    if kind == "random":
        s = lattice.make_structure("random", eta=0.02, sigma=200e-9, n_particles=kw.get("n", 50),
                                   seed=kw.get("seed", 1))
    else:
        s = lattice.make_structure(kind, eta=0.0083, sigma=200e-9, n_cells=3,
                                   delta=kw.get("delta", 0.0), seed=1)
    bonds, rest = springs.bond_network(s)
    return s.positions, s.box, bonds, rest * rest_scale


def _dense(positions, box, bonds, rest):
    """(K1 (3N, 3N), f1 (3N,), a + p) from the bond geometry, written out directly."""
    n = positions.shape[0]
    d = minimum_image(positions[bonds[:, 0]] - positions[bonds[:, 1]], box)
    r = np.linalg.norm(d, axis=1)
    g = np.diag([-0.5, -0.5, 1.0])
    K = np.zeros((3 * n, 3 * n))
    f = np.zeros(3 * n)
    a = 0.0
    for (i, j), dv, rv, r0 in zip(bonds, d, r, rest):
        nv = dv / rv
        tau = (rv - r0) / rv
        kb = (1 - tau) * np.outer(nv, nv) + tau * np.eye(3)
        for p, q, sgn in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            K[3 * p:3 * p + 3, 3 * q:3 * q + 3] += sgn * kb
        fb = kb @ (g @ dv)
        f[3 * i:3 * i + 3] += fb
        f[3 * j:3 * j + 3] -= fb
        a += (g @ dv) @ kb @ (g @ dv) + tau * dv @ np.diag([0.75, 0.75, 0.0]) @ dv
    return K, f, a


@pytest.mark.parametrize("kind,kw", [("random", {"n": 50, "seed": 1}), ("random", {"n": 60, "seed": 3}),
                                     ("sc", {"delta": 0.6})])
@pytest.mark.parametrize("rest_scale", [1.0, 0.99])
def test_response_matches_dense_pseudo_inverse(kind, kw, rest_scale):
    pos, box, bonds, rest = _network(kind, rest_scale, **kw)
    K, f, a = _dense(pos, box, bonds, rest)
    resp = harmonic.network_response(pos, box, bonds, rest)
    assert_allclose(resp.coupling.reshape(-1), f, rtol=0, atol=1e-12 * np.abs(f).max())
    assert_allclose(resp.affine, a, rtol=1e-12)
    x = np.linalg.pinv(K, rcond=1e-10, hermitian=True) @ f
    scale = np.abs(x).max()
    assert_allclose(resp.relaxation.reshape(-1), x, rtol=0, atol=1e-6 * scale)
    y = (a - f @ x) / np.prod(box)
    assert_allclose(resp.modulus_per_chi, y, rtol=1e-12)
    # any right-hand side: K1^+ b with b's translation part removed
    b = np.random.default_rng(1).normal(size=pos.shape)
    xb, it, err2 = resp.solve(b)
    bb = (b - b.mean(axis=0)).reshape(-1)
    assert_allclose(xb.reshape(-1), np.linalg.pinv(K, rcond=1e-10, hermitian=True) @ bb,
                    rtol=0, atol=1e-6 * np.abs(xb).max())
    assert_allclose(resp.apply(xb).reshape(-1), K @ xb.reshape(-1), rtol=0,
                    atol=1e-12 * np.abs(K @ xb.reshape(-1)).max())


def test_error_estimate_tracks_the_true_energy_norm_error():
    pos, box, bonds, rest = _network("random", n=120, seed=5)
    K, f, _ = _dense(pos, box, bonds, rest)
    resp = harmonic.network_response(pos, box, bonds, rest)
    exact = np.linalg.pinv(K, rcond=1e-10, hermitian=True) @ f
    for rtol in (1e-2, 1e-3, 1e-4):
        x, it, err2 = resp.solve(resp.coupling, rtol=rtol)
        e = x.reshape(-1) - exact
        true2 = e @ K @ e
        # the estimate is a geometric extrapolation of the Hestenes-Stiefel terms: same size
        assert 0.2 * true2 < err2 < 5 * true2, (rtol, err2, true2)
        assert true2 < 5 * rtol ** 2 * (f @ exact)
        # and the error of the quadratic form f.x is exactly the squared energy-norm error
        assert_allclose(f @ exact - f @ x.reshape(-1), true2, rtol=1e-3)


def test_lowest_ritz_value_bounds_the_spectrum():
    pos, box, bonds, rest = _network("random", n=60, seed=2)
    K, _, _ = _dense(pos, box, bonds, rest)
    resp = harmonic.network_response(pos, box, bonds, rest)
    n = pos.shape[0]
    m = np.zeros_like(K)
    for k, i in enumerate(resp.order):
        m[3 * i:3 * i + 3, 3 * i:3 * i + 3] = resp.dinv[k]
    lam = np.sort(np.linalg.eigvals(m @ K).real)[3:]          # three translations are zero
    assert lam[0] * (1 - 1e-8) <= resp.ritz_min < 2.0 * lam[0]
    # the bound kernel.linear uses without a displacement solve: b.K^+.b <= b.M^-1.b / lambda_min
    b = np.random.default_rng(3).normal(size=pos.shape)
    b -= b.mean(axis=0)
    assert_allclose(resp.jacobi_norm2(b), b.reshape(-1) @ m @ b.reshape(-1), rtol=1e-12)
    kplus = b.reshape(-1) @ np.linalg.pinv(K, rcond=1e-10, hermitian=True) @ b.reshape(-1)
    assert kplus <= resp.jacobi_norm2(b) / lam[0] * (1 + 1e-9)


def test_cache_and_bravais_lattice():
    pos, box, bonds, rest = _network("fcc")
    resp = harmonic.network_response(pos, box, bonds, rest)
    assert harmonic.network_response(pos.copy(), box.copy(), bonds.copy(), rest.copy()) is resp
    # f = 0 by symmetry: nothing to relax, no iteration, the affine modulus
    assert resp.cg_iterations == 0 and np.all(resp.relaxation == 0.0)
    assert_allclose(resp.modulus_per_chi,
                    springs.affine_modulus(pos, box, bonds, rest, chi=1.0), rtol=1e-12)
    other = harmonic.network_response(pos, box, bonds, rest * 0.99)
    assert other is not resp


def test_particle_without_bonds_is_refused():
    pos, box, bonds, rest = _network("random", n=50)
    keep = np.all(bonds != 0, axis=1)
    with pytest.raises(ValueError, match="particle without bonds"):
        harmonic.network_response(pos, box, bonds[keep], rest[keep])
