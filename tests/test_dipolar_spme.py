"""Smooth PME for z-dipoles (kernel.dipolar.spme) and the plain-Ewald k-sum (kernel.dipolar.kspace)
against independent references.

References: the k-sum written out in NumPy over every k-vector (kernel.direct.ewald_kspace),
central finite differences of the energy in positions, moments and box lengths, and the B-spline
recursion written out.
"""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import direct
from kernel.dipolar import kspace, spme


def _system(n, box, seed):
    rng = np.random.default_rng(seed)
    box = np.asarray(box, dtype=float)
    return rng.random((n, 3)) * box, rng.normal(1.0, 0.3, n), box


def _rms(a):
    return float(np.sqrt(np.mean(np.sum(a * a, axis=1))))


def _kmax(box, alpha, tol=1e-16):
    # exp(-k^2/4a^2) < tol beyond k = 2 pi n / L
    kc = 2.0 * alpha * math.sqrt(-math.log(tol))
    return tuple(int(math.ceil(kc * L / (2 * math.pi))) + 1 for L in box)


BOXES = {"cubic": (6.0, 6.0, 6.0), "c/a=2": (4.7622, 4.7622, 9.5244), "c/a=0.4": (8.1433, 8.1433, 3.2573)}


@pytest.mark.parametrize("shape", list(BOXES))
def test_reciprocal_matches_plain_ewald(shape):
    pos, mu, box = _system(80, BOXES[shape], seed=1)
    alpha = 1.1
    ref = kspace.reciprocal(pos, mu, box, alpha=alpha, k_max=_kmax(box, alpha), prefactor=1.0)
    mesh = tuple(int(4 * math.ceil(1.25 * alpha * L)) for L in box)  # alpha h ~ 0.2
    got = spme.reciprocal(pos, mu, box, alpha=alpha, mesh=mesh, order=7, prefactor=1.0)
    scale = _rms(ref.forces)
    assert _rms(got.forces - ref.forces) / scale < 1e-5
    assert_allclose(got.energy, ref.energy, rtol=1e-6, atol=1e-6 * abs(ref.energy))
    assert_allclose(got.virial, ref.virial, atol=1e-5 * np.abs(ref.virial).max())
    g_ref = kspace.reciprocal_field(pos, mu, box, alpha=alpha, k_max=_kmax(box, alpha))
    g = spme.reciprocal_field(pos, mu, box, alpha=alpha, mesh=mesh, order=7)
    assert_allclose(g, g_ref, atol=1e-5 * np.abs(g_ref).max())


def test_numpy_kspace_reference_agrees_with_both_methods():
    """The NumPy k-sum over a box of k-vectors and the ellipsoidal k-sum: two independent codes
    of the same formula (energy, forces, field); SPME on a fine mesh agrees too."""
    pos, mu, box = _system(30, (5.0, 5.0, 7.0), seed=2)
    alpha = 1.0
    km = _kmax(box, alpha, tol=1e-12)
    E, F, G = direct.ewald_kspace(pos, mu, box, alpha=alpha, k_max=km)
    big = (km[0] + 2, km[1] + 2, km[2] + 2)
    ref = kspace.reciprocal(pos, mu, box, alpha=alpha, k_max=big, prefactor=1.0)
    assert_allclose(ref.energy, E, rtol=1e-10)
    assert_allclose(ref.forces, F, atol=1e-9 * np.abs(F).max())
    assert_allclose(kspace.reciprocal_field(pos, mu, box, alpha=alpha, k_max=big), G,
                    atol=1e-9 * np.abs(G).max())
    got = spme.reciprocal(pos, mu, box, alpha=alpha, mesh=(32, 32, 40), order=8, prefactor=1.0)
    assert_allclose(got.energy, E, rtol=1e-6)


def test_error_decreases_with_mesh_and_order():
    pos, mu, box = _system(60, (5.0, 5.0, 7.5), seed=3)
    alpha = 1.2
    ref = kspace.reciprocal(pos, mu, box, alpha=alpha, k_max=_kmax(box, alpha), prefactor=1.0)

    def err(m, p):
        mesh = (m, m, int(1.5 * m))
        got = spme.reciprocal(pos, mu, box, alpha=alpha, mesh=mesh, order=p, prefactor=1.0)
        return _rms(got.forces - ref.forces) / _rms(ref.forces)

    by_mesh = [err(m, 5) for m in (12, 16, 24, 32)]
    by_order = [err(20, p) for p in (3, 4, 5, 6, 7, 8)]
    assert all(a > 1.5 * b for a, b in zip(by_mesh, by_mesh[1:])), by_mesh
    assert all(a > 1.2 * b for a, b in zip(by_order, by_order[1:])), by_order


def test_forces_and_field_are_minus_gradients():
    pos, mu, box = _system(40, (5.0, 5.0, 8.0), seed=4)
    kw = dict(alpha=1.0, mesh=(16, 16, 24), order=5)
    res = spme.reciprocal(pos, mu, box, prefactor=1.0, **kw)
    g = spme.reciprocal_field(pos, mu, box, **kw)
    h = 1e-5
    for i, a in [(0, 0), (3, 1), (7, 2), (11, 2)]:
        p1, p2 = pos.copy(), pos.copy()
        p1[i, a] += h
        p2[i, a] -= h
        fd = -(spme.reciprocal(p1, mu, box, prefactor=1.0, **kw).energy
               - spme.reciprocal(p2, mu, box, prefactor=1.0, **kw).energy) / (2 * h)
        assert_allclose(res.forces[i, a], fd, rtol=1e-6, atol=1e-7 * _rms(res.forces))
        m1, m2 = mu.copy(), mu.copy()
        m1[i] += h
        m2[i] -= h
        fd = -(spme.reciprocal(pos, m1, box, prefactor=1.0, **kw).energy
               - spme.reciprocal(pos, m2, box, prefactor=1.0, **kw).energy) / (2 * h)
        assert_allclose(g[i], fd, rtol=1e-6, atol=1e-8 * np.abs(g).max())
    # quadratic in mu: E = -1/2 sum mu_i G_i
    assert_allclose(res.energy, -0.5 * np.dot(mu, g), rtol=1e-12)


@pytest.mark.parametrize("shape", ["cubic", "c/a=2", "c/a=0.4"])
def test_virial_is_minus_strain_derivative(shape):
    """W_aa = -dE/d eps_aa for L_a -> (1 + eps) L_a with positions scaled along (fixed mesh)."""
    pos, mu, box = _system(40, BOXES[shape], seed=5)
    kw = dict(alpha=1.0, mesh=(20, 20, 20), order=6, prefactor=1.0)
    res = spme.reciprocal(pos, mu, box, **kw)
    h = 1e-6
    for a in range(3):
        s = np.ones(3)
        s[a] = 1 + h
        ep = spme.reciprocal(pos * s, mu, box * s, **kw).energy
        s[a] = 1 - h
        em = spme.reciprocal(pos * s, mu, box * s, **kw).energy
        assert_allclose(res.virial[a, a], -(ep - em) / (2 * h), rtol=1e-6, atol=1e-8 * abs(res.energy))


def test_total_force_nearly_zero():
    pos, mu, box = _system(100, (6.0, 6.0, 6.0), seed=6)
    res = spme.reciprocal(pos, mu, box, alpha=1.2, mesh=(24, 24, 24), order=6, prefactor=1.0)
    assert np.linalg.norm(res.forces.sum(axis=0)) / len(mu) < 1e-4 * _rms(res.forces)


def test_parameters_change_the_result():
    pos, mu, box = _system(30, (5.0, 5.0, 5.0), seed=10)
    base = dict(alpha=1.0, mesh=(16, 16, 16), order=5, prefactor=1.0)
    e0 = spme.reciprocal(pos, mu, box, **base).energy
    for k, v in [("alpha", 1.3), ("mesh", (16, 16, 20)), ("order", 4), ("prefactor", 2.0)]:
        assert spme.reciprocal(pos, mu, box, **{**base, k: v}).energy != e0, k


def test_bspline_weights_match_recursion():
    def M(n, x):
        if n == 2:
            return np.where((x >= 0) & (x <= 2), 1 - np.abs(x - 1), 0.0)
        return x / (n - 1) * M(n - 1, x) + (n - x) / (n - 1) * M(n - 1, x - 1)

    for p in (3, 4, 6, 8):
        th, dth = np.zeros(p), np.zeros(p)
        spme._bspline_row(0.37, p, th, dth)
        x = 0.37 + np.arange(p)
        assert_allclose(th, M(p, x), atol=1e-15)
        assert_allclose(dth, (M(p, x + 1e-6) - M(p, x - 1e-6)) / 2e-6, atol=1e-8)
        assert_allclose(th.sum(), 1.0, rtol=1e-14)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(mesh=(16, 16), order=5), "mesh must be three ints"),
        (dict(mesh=(16, 16, 3), order=3), "mesh must be three ints >= 4"),
        (dict(mesh=(16, 16, 6), order=7), "at least the B-spline order"),
        (dict(mesh=(16, 16, 16), order=2), "order must be an int in 3..12"),
        (dict(mesh=(16, 16, 16), order=5, alpha=-1.0), "alpha must be a finite positive"),
    ],
)
def test_reciprocal_rejects_bad_input(kwargs, match):
    pos, mu, box = _system(5, (4.0, 4.0, 4.0), seed=12)
    kw = dict(alpha=1.0, prefactor=1.0)
    kw.update(kwargs)
    with pytest.raises(ValueError, match=match):
        spme.reciprocal(pos, mu, box, **kw)


def test_plane_groups_and_particle_order_do_not_change_the_result(monkeypatch):
    """Two code paths in one process: the FFTs in many small plane groups (SLAB_BYTES of one
    plane) against one group, and particles in cell order (as dipolar sends them) against the
    input order. Same arithmetic per mesh point up to the order of additions: 1e-12."""
    pos, mu, box = _system(300, (6.0, 6.5, 7.0), seed=32)
    kw = dict(alpha=1.2, mesh=(24, 25, 27), order=6, prefactor=1.0)
    one = spme.reciprocal(pos, mu, box, **kw)
    monkeypatch.setattr(spme, "SLAB_BYTES", 1)
    many = spme.reciprocal(pos, mu, box, **kw)
    perm = np.random.default_rng(3).permutation(len(mu))
    shuffled = spme.reciprocal(pos[perm], mu[perm], box, **kw)
    for r in (many, shuffled):
        assert_allclose(r.energy, one.energy, rtol=1e-12)
        assert_allclose(r.virial, one.virial, atol=1e-12 * np.abs(one.virial).max())
    assert_allclose(many.forces, one.forces, atol=1e-12 * np.abs(one.forces).max())
    assert_allclose(shuffled.forces, one.forces[perm], atol=1e-12 * np.abs(one.forces).max())


def _spread_gather_by_hand(pos, mu, box, mesh, p, phi):
    """Q = sum_j mu_j W(u_j - m), F_i = -mu_i grad_i sum_m W phi, G_i = -sum_m W phi, particle by
    particle with the Essmann recursion (bspline.bspline_row) and explicit periodic indices."""
    from kernel.dipolar import bspline
    K = np.array(mesh)
    Q = np.zeros(mesh)
    F = np.zeros((len(mu), 3))
    G = np.zeros(len(mu))
    th = np.zeros((3, p))
    dth = np.zeros((3, p))
    for i, (r, m) in enumerate(zip(pos, mu)):
        u = (r / box % 1.0) * K
        b = np.floor(u).astype(int)
        for a in range(3):
            bspline.bspline_row(u[a] - b[a], p, th[a], dth[a])  # th[j] multiplies point b - j
        idx = [(b[a] - np.arange(p)) % K[a] for a in range(3)]
        W = np.einsum("i,j,k->ijk", th[0], th[1], th[2])
        block = np.ix_(*idx)
        Q[block] += m * W
        ph = phi[block]
        G[i] = -np.sum(W * ph)
        for a in range(3):
            ws = [dth[c] if c == a else th[c] for c in range(3)]
            F[i, a] = -m * K[a] / box[a] * np.sum(np.einsum("i,j,k->ijk", *ws) * ph)
    return Q, F, G


@pytest.mark.parametrize("p", [4, 7, 8, 9, 12])
@pytest.mark.parametrize("mesh", [(12, 13, 16), (14, 12, 15)])
def test_spread_and_gather_with_padded_rows_match_the_recursion(p, mesh):
    """The kernels store the z weights in rows padded to 8 or 12 with zeros (bspline.z_width) and
    read and write rows of that width where they fit in the padded mesh row (even and odd K3:
    1 or 2 padding entries), the wrap-around rows point by point: against the B-spline
    recursion particle by particle, with the padding of the potential filled with large values
    that a non-zero padded weight would pick up. 80 particles, some at the z wrap."""
    from kernel.dipolar import bspline
    rng = np.random.default_rng(p)
    box = np.array([3.1, 2.9, 3.7])
    pos = rng.random((80, 3)) * box
    pos[:10, 2] = box[2] * (1 - rng.random(10) * 0.05)  # near the top of z: rows that wrap
    mu = rng.normal(1.0, 0.3, 80)
    K1, K2, K3 = mesh
    Kp = 2 * (K3 // 2 + 1)
    phi_mesh = rng.normal(size=mesh)
    phi = np.full((K1, K2, Kp), 1e6)
    phi[:, :, :K3] = phi_mesh
    Q_ref, F_ref, G_ref = _spread_gather_by_hand(pos, mu, box, mesh, p, phi_mesh)
    C, D = bspline.bspline_coeffs(p)
    xs, ys, zs = (np.ascontiguousarray(pos[:, a]) for a in range(3))
    Q = np.zeros((K1, K2, Kp))
    order, start = bspline.x_buckets(xs, box[0], K1)
    bspline.spread(xs, ys, zs, mu, box, K1, K2, K3, C, order, start,
                   bspline.spread_chunks(K1, p), Q)
    assert_allclose(Q[:, :, :K3], Q_ref, rtol=0, atol=1e-14 * np.abs(Q_ref).max())
    assert np.all(Q[:, :, K3:] == 0.0)  # the padding stays empty
    F = np.empty((80, 3))
    G = np.empty(80)
    bspline.gather(xs, ys, zs, mu, box, K3, C, D, phi, F, G, None, 0, bspline.n_blocks(80))
    assert_allclose(F, F_ref, rtol=0, atol=1e-12 * np.abs(F_ref).max())
    assert_allclose(G, G_ref, rtol=0, atol=1e-12 * np.abs(G_ref).max())


def test_z_spacing_dominates_the_reciprocal_error_of_z_dipoles():
    """The SPME error model's axis split (estimates.XY_SHARE): with x and y coarse and z fine the
    reciprocal force error is at most XY_SHARE of the error with z coarse and x, y fine, at the
    same spacing; the estimate of the coarse-x-and-y mesh, relative to the isotropic mesh of that
    spacing, is at least the measured ratio, and every estimate covers the measured error
    (reference: the exact k-sum; alpha h = 0.26 and 0.35, where the isotropic fit is
    conservative)."""
    from kernel.dipolar import estimates

    rng = np.random.default_rng(5)
    box = np.full(3, 7.0)
    n = 400
    pos, mu = rng.random((n, 3)) * box, np.ones(n)
    alpha, fine = 1.2, 72
    ref = kspace.reciprocal(pos, mu, box, alpha=alpha, k_max=_kmax(box, alpha), prefactor=1.0)
    for order in (5, 7):
        for K in (24, 32):
            err, est = {}, {}
            for name, mesh in (("iso", (K, K, K)), ("xy", (K, K, fine)), ("z", (fine, fine, K))):
                got = spme.reciprocal(pos, mu, box, alpha=alpha, mesh=mesh, order=order, prefactor=1.0)
                err[name] = _rms(got.forces - ref.forces)
                est[name] = estimates.spme_force_error(box, n, 1.0, alpha=alpha, mesh=mesh,
                                                       order=order, prefactor=1.0)
            assert err["xy"] <= estimates.XY_SHARE * err["z"], (order, K, err)
            # coarse x, y: the model's share of the isotropic error is at least the measured one
            assert est["xy"] / est["iso"] >= err["xy"] / err["iso"], (order, K, err, est)
            for name in err:
                assert err[name] <= est[name], (order, K, name, err, est)


def test_mesh_spacings_meet_the_allowed_error_with_the_fewest_points():
    """mesh_spacings: its spacings give exactly the allowed error in spme_force_error's form, and
    moving error between the axes at the same total costs more mesh points (1 / h_x h_y h_z)."""
    from kernel.dipolar import estimates

    s = estimates.XY_SHARE
    for order in (5, 8):
        la, e = estimates._REC_FIT[order]
        allowed = 10.0**la * 0.3**e

        def err2(ahz, ahx, ahy):
            t = [(10.0**la * a**e) ** 2 for a in (ahx, ahy, ahz)]
            return (t[2] + s * s * (t[0] + t[1]) / 2) / (1 + s * s)

        hz, hxy = estimates.mesh_spacings(allowed, order, z_fine=True)
        assert err2(hz, hxy, hxy) == pytest.approx(allowed**2, rel=1e-12)
        assert hxy > hz
        for f in (0.9, 1.03):  # z spacing changed by f, x and y re-solved for the same error
            z2 = (10.0**la * (f * hz) ** e) ** 2
            rest = allowed**2 * (1 + s * s) - z2
            hx = (rest / (s * s) / 10.0 ** (2 * la)) ** (0.5 / e)
            assert err2(f * hz, hx, hx) == pytest.approx(allowed**2, rel=1e-9)
            assert 1 / (f * hz * hx * hx) > 1 / (hz * hxy * hxy)
