"""Ewald sums for z-dipoles: every term against finite differences, closed-form lattice energies,
boundary conventions, alpha invariance, error estimates against measured errors, validation.

Gaussian units (prefactor = 1) and lengths of order the mean spacing d = 1 throughout: the
physics is scale free, and SI only multiplies by the prefactor."""
import numpy as np
import pytest
from numpy.testing import assert_allclose

from kernel import demag, ewald

TERMS = ("real", "recip", "self", "surface")


# ------------------------------------------------------------------------------ configurations
def lattice_sites(kind, n):
    """SC/BCC/FCC sites on n^3 cubic cells of side 1 (own helper: independent of kernel.lattice)."""
    g = np.arange(n)
    sc = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T.astype(float)
    basis = {"sc": [[0, 0, 0]], "bcc": [[0, 0, 0], [.5, .5, .5]],
             "fcc": [[0, 0, 0], [.5, .5, 0], [.5, 0, .5], [0, .5, .5]]}[kind]
    pos = np.vstack([sc + np.array(b) for b in basis])
    return pos, np.full(3, float(n))


def random_config(n, box, rng, dmin=0.5):
    """Uniform random positions with a minimum separation (no pathological near contacts)."""
    pos = []
    while len(pos) < n:
        p = rng.random(3) * box
        if pos:
            d = np.array(pos) - p
            d -= box * np.round(d / box)
            if np.min(np.sum(d * d, axis=1)) < dmin ** 2:
                continue
        pos.append(p)
    return np.array(pos)


def box_of(shape, n):
    """Box with L_z/L_x = shape (L_x = L_y) holding n particles at unit density."""
    b = np.array([1.0, 1.0, shape])
    return b * (n / b.prod()) ** (1.0 / 3.0)


def term(name, pos, mu, box, p, boundary="tinfoil"):
    if name == "real":
        return ewald.real_space(pos, mu, box, alpha=p.alpha, r_cut=p.r_cut, prefactor=1.0)
    if name == "recip":
        return ewald.reciprocal(pos, mu, box, alpha=p.alpha, k_max=p.k_max, prefactor=1.0)
    if name == "self":
        return ewald.self_term(mu, box, alpha=p.alpha, prefactor=1.0)
    if name == "surface":
        return ewald.surface(pos, mu, box, boundary=boundary, prefactor=1.0)
    return ewald.dipolar(pos, mu, box, params=p, boundary=boundary, prefactor=1.0)


@pytest.fixture(scope="module")
def small():
    rng = np.random.default_rng(11)
    box = np.array([3.1, 3.6, 4.2])
    n = 40
    pos = random_config(n, box, rng)
    mu = rng.normal(1.0, 0.3, n)
    p = ewald.tune(box, n, 1.0, accuracy=1e-6, prefactor=1.0)
    return pos, mu, box, p


# ------------------------------------------------------------------------------ derivatives
@pytest.mark.parametrize("name", ["real", "recip", "total"])
def test_forces_are_minus_gradient(small, name):
    pos, mu, box, p = small
    f = term(name, pos, mu, box, p, "vacuum-box").forces
    h = 1e-6
    for i in (0, 7, 23):
        for a in range(3):
            pp, pm = pos.copy(), pos.copy()
            pp[i, a] += h
            pm[i, a] -= h
            fd = -(term(name, pp, mu, box, p, "vacuum-box").energy
                   - term(name, pm, mu, box, p, "vacuum-box").energy) / (2 * h)
            assert_allclose(f[i, a], fd, rtol=1e-6, atol=1e-6 * np.abs(f).max())


@pytest.mark.parametrize("name", TERMS)
def test_total_force_zero(small, name):
    pos, mu, box, p = small
    f = term(name, pos, mu, box, p, "slab").forces
    assert_allclose(f.sum(axis=0), 0.0, atol=1e-10 * (np.abs(f).max() + 1))


def test_surface_forces_exactly_zero(small):
    pos, mu, box, _ = small
    for b in ewald.BOUNDARIES:
        assert np.all(ewald.surface(pos, mu, box, boundary=b, prefactor=1.0).forces == 0.0)


# the boundary enters only the surface term and the total
VIRIAL_CASES = ([(t, "tinfoil") for t in ("real", "recip", "self")]
                + [(t, b) for t in ("surface", "total") for b in ewald.BOUNDARIES])


@pytest.mark.parametrize("name, boundary", VIRIAL_CASES)
def test_virial_is_minus_strain_derivative(small, name, boundary):
    """W_aa = -dE/d eps_aa (affine scaling of box and positions, dipoles fixed) and the
    constant-volume stretch -dE/dlam = W_zz - (W_xx + W_yy)/2 at lam = 1."""
    pos, mu, box, p = small
    w = term(name, pos, mu, box, p, boundary).virial
    h = 1e-6
    scale = np.abs(term("total", pos, mu, box, p, boundary).virial).max()
    for a in range(3):
        sp = np.ones(3); sp[a] += h
        sm = np.ones(3); sm[a] -= h
        fd = -(term(name, pos * sp, mu, box * sp, p, boundary).energy
               - term(name, pos * sm, mu, box * sm, p, boundary).energy) / (2 * h)
        assert_allclose(w[a, a], fd, rtol=1e-6, atol=1e-7 * scale)
    # constant-volume stretch L_z = lam L_z0, L_x,y = L / sqrt(lam)
    def E(lam):
        s = np.array([lam ** -0.5, lam ** -0.5, lam])
        return term(name, pos * s, mu, box * s, p, boundary).energy
    fd = -(E(1 + h) - E(1 - h)) / (2 * h)
    assert_allclose(w[2, 2] - 0.5 * (w[0, 0] + w[1, 1]), fd, rtol=1e-6, atol=1e-7 * scale)


def test_fixed_shape_surface_adds_no_anisotropy(small):
    pos, mu, box, _ = small
    for b in ("vacuum-sphere", "slab", "tinfoil"):
        w = ewald.surface(pos, mu, box, boundary=b, prefactor=1.0).virial
        assert_allclose(w[2, 2] - 0.5 * (w[0, 0] + w[1, 1]), 0.0, atol=1e-12 * (np.abs(w).max() + 1))


def test_sum_is_total_and_prefactor_scales(small):
    pos, mu, box, p = small
    parts = [term(t, pos, mu, box, p, "vacuum-box") for t in TERMS]
    tot = ewald.dipolar(pos, mu, box, params=p, boundary="vacuum-box", prefactor=1.0)
    assert_allclose(tot.energy, sum(t.energy for t in parts), rtol=1e-14)
    assert_allclose(tot.forces, sum(t.forces for t in parts), rtol=1e-14, atol=1e-14)
    tot2 = ewald.dipolar(pos, mu, box, params=p, boundary="vacuum-box", prefactor=2.5)
    assert_allclose(tot2.energy, 2.5 * tot.energy, rtol=1e-14)
    assert_allclose(tot2.virial, 2.5 * tot.virial, rtol=1e-14)


def test_field_is_minus_energy_derivative(small):
    pos, mu, box, p = small
    for b in ("tinfoil", "vacuum-box"):
        E = ewald.field_z(pos, mu, box, params=p, boundary=b)
        for i in (0, 5, 31):
            h = 1e-6
            mp, mm = mu.copy(), mu.copy()
            mp[i] += h
            mm[i] -= h
            fd = -(term("total", pos, mp, box, p, b).energy - term("total", pos, mm, box, p, b).energy) / (2 * h)
            assert_allclose(E[i], fd, rtol=1e-6, atol=1e-7 * np.abs(E).max())
        # U is quadratic in mu: U = -1/2 sum mu_i E_i
        assert_allclose(term("total", pos, mu, box, p, b).energy, -0.5 * np.dot(mu, E), rtol=1e-11)


def test_thread_count_does_not_change_results(small):
    import numba
    pos, mu, box, p = small
    n0 = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a = ewald.dipolar(pos, mu, box, params=p, boundary="vacuum-box", prefactor=1.0)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        b = ewald.dipolar(pos, mu, box, params=p, boundary="vacuum-box", prefactor=1.0)
    finally:
        numba.set_num_threads(n0)
    assert a.energy == b.energy
    assert np.array_equal(a.forces, b.forces) and np.array_equal(a.virial, b.virial)


# ------------------------------------------------------------------------------ closed forms
@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
def test_tinfoil_lattice_energy(kind):
    """Cubic lattice, ell = 1: the Lorentz-sphere sum of a cubic lattice vanishes, so a spherical
    sample in vacuum has U = 0 and tin foil removes its (2 pi/3V) M_z^2:
    U/N = -(2 pi/3) rho mu^2 (Gaussian) = -rho mu^2 / (6 eps0 eps_m) (SI)."""
    pos, box = lattice_sites(kind, 3)
    n = len(pos)
    mu = np.full(n, 1.3)
    p = ewald.tune(box, n, 1.3, accuracy=1e-9, prefactor=1.0)
    rho = n / box.prod()
    u = ewald.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0).energy / n
    assert_allclose(u, -(2 * np.pi / 3) * rho * 1.3 ** 2, rtol=1e-7)
    for b in ("vacuum-box", "vacuum-box-center", "vacuum-sphere"):
        u = ewald.dipolar(pos, mu, box, params=p, boundary=b, prefactor=1.0).energy / n
        assert_allclose(u, 0.0, atol=1e-7 * rho * 1.3 ** 2)
    # SI form of the same statement
    from kernel.constants import EPS0
    eps_m = 2.0
    scale = 1e-7                       # lengths in m
    mu_si = 1e-25
    pre = 1 / (4 * np.pi * EPS0 * eps_m)
    p_si = ewald.tune(box * scale, n, mu_si, accuracy=1e-9, prefactor=pre)
    u_si = ewald.dipolar(pos * scale, np.full(n, mu_si), box * scale, params=p_si,
                         boundary="tinfoil", prefactor=pre).energy / n
    assert_allclose(u_si, -(rho / scale ** 3) * mu_si ** 2 / (6 * EPS0 * eps_m), rtol=1e-7)


def test_slab_minus_tinfoil(small):
    pos, mu, box, p = small
    d = (ewald.dipolar(pos, mu, box, params=p, boundary="slab", prefactor=1.0).energy
         - ewald.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0).energy)
    assert_allclose(d, 2 * np.pi * mu.sum() ** 2 / box.prod(), rtol=1e-12)
    # and the box-shaped ones use the Aharoni / centre factors
    for b, D in (("vacuum-box", demag.prism_demag_z(*box)),
                 ("vacuum-box-center", demag.prism_center_depol_z(*box)), ("vacuum-sphere", 1 / 3)):
        e = ewald.surface(pos, mu, box, boundary=b, prefactor=1.0).energy
        assert_allclose(e, 2 * np.pi * D * mu.sum() ** 2 / box.prod(), rtol=1e-12)


def test_alpha_invariance_noncubic():
    rng = np.random.default_rng(5)
    box = np.array([3.0, 3.5, 6.0])
    n = 50
    pos = random_config(n, box, rng)
    mu = rng.normal(1.0, 0.2, n)
    p = ewald.tune(box, n, 1.0, accuracy=1e-10, prefactor=1.0)
    # a second, quite different split: alpha 1.6x larger, r_cut from the estimate, more k-vectors
    a2 = 1.6 * p.alpha
    x = p.alpha * p.r_cut
    km2 = tuple(int(np.ceil(k * 1.6)) + 1 for k in p.k_max)
    p2 = ewald.EwaldParams(alpha=a2, r_cut=min(x / a2 * 1.05, 0.499 * box.min()), k_max=km2)
    for b in ("tinfoil", "vacuum-box"):
        r1 = ewald.dipolar(pos, mu, box, params=p, boundary=b, prefactor=1.0)
        r2 = ewald.dipolar(pos, mu, box, params=p2, boundary=b, prefactor=1.0)
        fs = ewald.force_scale(box, n, 1.0, prefactor=1.0)
        assert_allclose(r1.energy, r2.energy, rtol=1e-9, atol=1e-9 * n)
        assert_allclose(r1.forces, r2.forces, atol=3e-9 * fs)
        assert_allclose(r1.virial, r2.virial, atol=1e-8 * np.abs(r1.virial).max())


# ------------------------------------------------------------------------------ error estimates
def _perturbed_lattice(n_cells, shape, rng, amp=0.05):
    pos, box = lattice_sites("bcc", n_cells)
    s = np.array([shape ** (-1 / 3), shape ** (-1 / 3), shape ** (2 / 3)])   # L_z/L_x = shape, same V
    pos, box = pos * s, box * s
    return pos + amp * rng.normal(size=pos.shape), box


@pytest.mark.parametrize("kind", ["random", "lattice"])
@pytest.mark.parametrize("shape", [1.0, 0.4, 2.5])
def test_error_estimates(kind, shape):
    """Measured RMS force error meets the target and the estimate is conservative but close:
    measured/2 <= estimate <= 10 measured (reference: tuned at 1e-12)."""
    rng = np.random.default_rng(int(shape * 10) + (kind == "lattice"))
    if kind == "random":
        n = 128
        box = box_of(shape, n)
        pos = random_config(n, box, rng)
    else:
        pos, box = _perturbed_lattice(4, shape, rng)
        n = len(pos)
    mu = np.ones(n)
    fs = ewald.force_scale(box, n, 1.0, prefactor=1.0)
    ref = ewald.tune(box, n, 1.0, accuracy=1e-12, prefactor=1.0)
    f_ref = ewald.dipolar(pos, mu, box, params=ref, boundary="tinfoil", prefactor=1.0).forces
    for acc in (1e-3, 1e-5, 1e-7):
        p = ewald.tune(box, n, 1.0, accuracy=acc, prefactor=1.0)
        f = ewald.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0).forces
        meas = np.sqrt(np.mean(np.sum((f - f_ref) ** 2, axis=1)))
        assert meas <= acc * fs, (acc, meas / fs)
        assert p.est_force_error <= acc * fs * (1 + 1e-9)
        assert meas / 2 <= p.est_force_error <= 10 * meas, (acc, meas / fs, p.est_force_error / fs)


@pytest.mark.parametrize("shape", [0.4, 1.0, 2.5])
def test_tune_respects_minimum_image(shape):
    box = box_of(shape, 250)
    for acc in (1e-3, 1e-7):
        p = ewald.tune(box, 250, 1.0, accuracy=acc, prefactor=1.0)
        assert p.r_cut < 0.5 * box.min()
        assert min(p.k_max) >= 1


# ------------------------------------------------------------------------------ parameters, errors
def test_each_parameter_matters(small):
    pos, mu, box, p = small
    base = ewald.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0)
    variants = [ewald.EwaldParams(alpha=p.alpha * 0.7, r_cut=p.r_cut, k_max=p.k_max),
                ewald.EwaldParams(alpha=p.alpha, r_cut=p.r_cut * 0.6, k_max=p.k_max),
                ewald.EwaldParams(alpha=p.alpha, r_cut=p.r_cut, k_max=tuple(max(1, k // 2) for k in p.k_max))]
    fs = ewald.force_scale(box, len(mu), 1.0, prefactor=1.0)
    for v in variants:
        r = ewald.dipolar(pos, mu, box, params=v, boundary="tinfoil", prefactor=1.0)
        err = np.sqrt(np.mean(np.sum((r.forces - base.forces) ** 2, axis=1)))
        assert err > 10 * p.est_force_error, v    # a visibly worse result
        assert err < 1.0 * fs                    # ... but still the same physics
    # boundary matters; mu and box matter
    assert ewald.dipolar(pos, mu, box, params=p, boundary="slab", prefactor=1.0).energy != base.energy


def test_validation_messages(small):
    pos, mu, box, p = small
    with pytest.raises(ValueError, match="unknown boundary 'metal'.*tinfoil, vacuum-box"):
        ewald.dipolar(pos, mu, box, params=p, boundary="metal", prefactor=1.0)
    with pytest.raises(ValueError, match="box must be three finite positive"):
        ewald.dipolar(pos, mu, np.array([1.0, -1.0, 1.0]), params=p, boundary="tinfoil", prefactor=1.0)
    with pytest.raises(ValueError, match="r_cut must be below half the shortest box side"):
        ewald.real_space(pos, mu, box, alpha=p.alpha, r_cut=0.6 * box.min(), prefactor=1.0)
    with pytest.raises(ValueError, match="r_cut must be a finite positive"):
        ewald.real_space(pos, mu, box, alpha=p.alpha, r_cut=-1.0, prefactor=1.0)
    with pytest.raises(ValueError, match="alpha must be"):
        ewald.reciprocal(pos, mu, box, alpha=0.0, k_max=p.k_max, prefactor=1.0)
    with pytest.raises(ValueError, match="k_max must be three non-negative integers"):
        ewald.reciprocal(pos, mu, box, alpha=p.alpha, k_max=(3, -1, 2), prefactor=1.0)
    bad = pos.copy()
    bad[3] = bad[8]
    with pytest.raises(ValueError, match="positions overlap exactly"):
        ewald.dipolar(bad, mu, box, params=p, boundary="tinfoil", prefactor=1.0)
    bad = pos.copy()
    bad[3] = bad[8] + box * np.array([1, 0, -1])          # coincides with an image
    with pytest.raises(ValueError, match="positions overlap exactly"):
        ewald.real_space(bad, mu, box, alpha=p.alpha, r_cut=p.r_cut, prefactor=1.0)
    with pytest.raises(ValueError, match=r"mu must have shape"):
        ewald.real_space(pos, mu[:-1], box, alpha=p.alpha, r_cut=p.r_cut, prefactor=1.0)
    with pytest.raises(ValueError, match="accuracy must be"):
        ewald.tune(box, 40, 1.0, accuracy=0.0, prefactor=1.0)


def test_force_scale():
    box = np.array([2.0, 2.0, 2.0])
    assert_allclose(ewald.force_scale(box, 8, 3.0, prefactor=0.5), 3 * 0.5 * 9.0 / 1.0 ** 4)


# ------------------------------------------------------------------------------ cutoff biases
def _aniso(w, V):
    return (w[2, 2] - 0.5 * (w[0, 0] + w[1, 1])) / V


@pytest.fixture(scope="module")
def random250():
    rng = np.random.default_rng(0)
    n = 250
    box = np.full(3, n ** (1 / 3))
    return random_config(n, box, rng), np.ones(n), box


def test_cutoff_bias_predictions_random(random250):
    """Mean-field tails (cutoff_bias) against the measured truncation errors of each sum."""
    pos, mu, box = random250
    n, V = len(mu), box.prod()
    alpha = 1.6
    ref = ewald.reciprocal(pos, mu, box, alpha=alpha, k_max=(22, 22, 22), prefactor=1.0)
    r = ewald.reciprocal(pos, mu, box, alpha=alpha, k_max=(8, 8, 8), prefactor=1.0)
    b = ewald.cutoff_bias(box, n, 1.0, alpha=alpha, r_cut=1.0, k_max=(8, 8, 8), prefactor=1.0)
    assert_allclose((r.energy - ref.energy) / n, b["energy_recip"], rtol=0.3)
    assert_allclose(_aniso(r.virial, V) - _aniso(ref.virial, V), b["aniso_recip"], rtol=0.3)
    alpha = 1.2
    ref = ewald.real_space(pos, mu, box, alpha=alpha, r_cut=0.499 * box.min(), prefactor=1.0)
    r = ewald.real_space(pos, mu, box, alpha=alpha, r_cut=2.0, prefactor=1.0)
    b = ewald.cutoff_bias(box, n, 1.0, alpha=alpha, r_cut=2.0, k_max=(8, 8, 8), prefactor=1.0)
    assert_allclose((r.energy - ref.energy) / n, b["energy_real"], rtol=0.5)
    assert_allclose(_aniso(r.virial, V) - _aniso(ref.virial, V), b["aniso_real"], rtol=0.5)
    # the optional tail correction removes most of the real-space anisotropy bias here
    t = ewald.real_space_tail(mu, box, alpha=alpha, r_cut=2.0, prefactor=1.0)
    before = abs(_aniso(r.virial, V) - _aniso(ref.virial, V))
    after = abs(_aniso(r.virial + t.virial, V) - _aniso(ref.virial, V))
    assert after < 0.5 * before


@pytest.mark.parametrize("kind", ["random", "bcc"])
def test_pressure_and_energy_control(kind, random250):
    """tune(pressure_accuracy=...) keeps |d(P_z - P_xy)| below target * mu^2/d^6 even at a loose force
    target (where the real-space cutoff bias alone would be ~10x too large)."""
    if kind == "random":
        pos, mu, box = random250
    else:
        rng = np.random.default_rng(2)
        pos, box = lattice_sites("bcc", 5)
        pos = pos + 0.03 * rng.normal(size=pos.shape)
        mu = np.ones(len(pos))
    n, V = len(mu), box.prod()
    d = (V / n) ** (1 / 3)
    ref = ewald.dipolar(pos, mu, box, params=ewald.tune(box, n, 1.0, accuracy=1e-12, prefactor=1.0),
                        boundary="tinfoil", prefactor=1.0)
    for target in (1e-4, 1e-5):
        p = ewald.tune(box, n, 1.0, accuracy=1e-3, prefactor=1.0, pressure_accuracy=target,
                       energy_accuracy=target)
        r = ewald.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0)
        assert abs(_aniso(r.virial, V) - _aniso(ref.virial, V)) < target / d ** 6
        assert abs(r.energy - ref.energy) / n < target / d ** 3


@pytest.mark.parametrize("box", [np.array([5.0, 6.0, 7.0]), np.array([3.0, 3.0, 12.0])])
def test_half_list_matches_full_double_loop(box, monkeypatch):
    """The production half neighbour list against the plain full (i, j) loop kernel."""
    rng = np.random.default_rng(9)
    n = 120
    pos = random_config(n, box, rng)
    mu = rng.normal(1.0, 0.3, n)
    for rc in (1.3, 0.49 * box.min()):
        a = ewald.real_space(pos, mu, box, alpha=1.5, r_cut=rc, prefactor=1.0)
        monkeypatch.setattr(ewald, "_HALF_LIST", False)
        b = ewald.real_space(pos, mu, box, alpha=1.5, r_cut=rc, prefactor=1.0)
        monkeypatch.setattr(ewald, "_HALF_LIST", True)
        assert_allclose(a.energy, b.energy, rtol=1e-13)
        assert_allclose(a.forces, b.forces, rtol=1e-12, atol=1e-13 * np.abs(b.forces).max())
        assert_allclose(a.virial, b.virial, rtol=1e-12, atol=1e-13 * np.abs(b.virial).max())
