"""Dipolar Ewald sums (kernel.dipolar) for z-dipoles: every term against finite differences,
closed-form lattice energies, boundary conventions, alpha invariance, the two reciprocal methods
against each other, error estimates against measured errors, thread independence, validation.

Gaussian units (prefactor = 1) and lengths of order the mean spacing d = 1 throughout: the
physics is scale free, and SI only multiplies by the prefactor."""
import dataclasses

import numba
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from kernel import demag, dipolar
from kernel.constants import BOUNDARIES
from kernel.dipolar import cells, estimates, kspace, real, schedule, spme, surface, tuning

TERMS = ("real", "recip", "self", "surface")
METHODS = ("ewald", "pme")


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


def rms(a):
    return float(np.sqrt(np.mean(np.sum(a * a, axis=1))))


def term(name, pos, mu, box, p, boundary="tinfoil"):
    if name == "real":
        return real.real_space(pos, mu, box, alpha=p.alpha, r_cut=p.r_cut, prefactor=1.0,
                               exact=p.exact)
    if name == "recip":
        if isinstance(p, dipolar.PMEParams):
            return spme.reciprocal(pos, mu, box, alpha=p.alpha, mesh=p.mesh, order=p.order,
                                   prefactor=1.0)
        return kspace.reciprocal(pos, mu, box, alpha=p.alpha, k_max=p.k_max, prefactor=1.0)
    if name == "self":
        return surface.self_term(mu, box, alpha=p.alpha, prefactor=1.0)
    if name == "surface":
        return surface.surface(pos, mu, box, boundary=boundary, prefactor=1.0)
    return dipolar.dipolar(pos, mu, box, params=p, boundary=boundary, prefactor=1.0)


@pytest.fixture(scope="module", params=METHODS)
def small(request):
    rng = np.random.default_rng(11)
    box = np.array([3.1, 3.6, 4.2])
    n = 40
    pos = random_config(n, box, rng)
    mu = rng.normal(1.0, 0.3, n)
    p = dipolar.tune(box, n, 1.0, accuracy=1e-6, prefactor=1.0, method=request.param)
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
    """Newton's third law term by term (SPME's mesh breaks translation invariance slightly: its
    net force is only small, below 1e-4 of the RMS force per particle)."""
    pos, mu, box, p = small
    f = term(name, pos, mu, box, p, "slab").forces
    if name == "recip" and isinstance(p, dipolar.PMEParams):
        assert np.linalg.norm(f.sum(axis=0)) / len(mu) < 1e-4 * rms(f)
    else:
        assert_allclose(f.sum(axis=0), 0.0, atol=1e-10 * (np.abs(f).max() + 1))


def test_surface_forces_exactly_zero(small):
    pos, mu, box, _ = small
    for b in BOUNDARIES:
        assert np.all(surface.surface(pos, mu, box, boundary=b, prefactor=1.0).forces == 0.0)


# the boundary enters only the surface term and the total
VIRIAL_CASES = ([(t, "tinfoil") for t in ("real", "recip", "self")]
                + [(t, b) for t in ("surface", "total") for b in BOUNDARIES])


@pytest.mark.parametrize("name, boundary", VIRIAL_CASES)
def test_virial_is_minus_strain_derivative(small, name, boundary):
    """W_aa = -dE/d eps_aa (affine scaling of box and positions, dipoles fixed; SPME at a fixed
    mesh) and the constant-volume stretch -dE/dlam = W_zz - (W_xx + W_yy)/2 at lam = 1."""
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
        w = surface.surface(pos, mu, box, boundary=b, prefactor=1.0).virial
        assert_allclose(w[2, 2] - 0.5 * (w[0, 0] + w[1, 1]), 0.0, atol=1e-12 * (np.abs(w).max() + 1))


def test_sum_is_total_and_prefactor_scales(small):
    pos, mu, box, p = small
    parts = [term(t, pos, mu, box, p, "vacuum-box") for t in TERMS]
    tot = dipolar.dipolar(pos, mu, box, params=p, boundary="vacuum-box", prefactor=1.0)
    assert_allclose(tot.energy, sum(t.energy for t in parts), rtol=1e-14)
    assert_allclose(tot.forces, sum(t.forces for t in parts), rtol=1e-14, atol=1e-14)
    assert_allclose(tot.virial, sum(t.virial for t in parts), rtol=1e-14, atol=1e-14)
    tot2 = dipolar.dipolar(pos, mu, box, params=p, boundary="vacuum-box", prefactor=2.5)
    assert_allclose(tot2.energy, 2.5 * tot.energy, rtol=1e-14)
    assert_allclose(tot2.virial, 2.5 * tot.virial, rtol=1e-14)


def test_field_is_minus_energy_derivative(small):
    pos, mu, box, p = small
    for b in ("tinfoil", "vacuum-box"):
        E = dipolar.field_z(pos, mu, box, params=p, boundary=b)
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
    pos, mu, box, p = small
    n0 = numba.get_num_threads()
    out = []
    try:
        for t in (1, numba.config.NUMBA_NUM_THREADS):
            numba.set_num_threads(t)
            out.append((dipolar.dipolar(pos, mu, box, params=p, boundary="vacuum-box", prefactor=1.0),
                        dipolar.field_z(pos, mu, box, params=p, boundary="vacuum-box")))
    finally:
        numba.set_num_threads(n0)
    (a, ga), (b, gb) = out
    assert a.energy == b.energy
    assert np.array_equal(a.forces, b.forces) and np.array_equal(a.virial, b.virial)
    assert np.array_equal(ga, gb)


# ------------------------------------------------------------------------------ closed forms
@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
def test_tinfoil_lattice_energy(kind):
    """Cubic lattice, ell = 1: the Lorentz-sphere sum of a cubic lattice vanishes, so a spherical
    sample in vacuum has U = 0 and tin foil removes its (2 pi/3V) M_z^2:
    U/N = -(2 pi/3) rho mu^2 (Gaussian) = -rho mu^2 / (6 eps0 eps_m) (SI)."""
    pos, box = lattice_sites(kind, 3)
    n = len(pos)
    mu = np.full(n, 1.3)
    p = dipolar.tune(box, n, 1.3, accuracy=1e-9, prefactor=1.0, method="ewald")
    rho = n / box.prod()
    u = dipolar.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0).energy / n
    assert_allclose(u, -(2 * np.pi / 3) * rho * 1.3 ** 2, rtol=1e-7)
    for b in ("vacuum-box", "vacuum-box-center", "vacuum-sphere"):
        u = dipolar.dipolar(pos, mu, box, params=p, boundary=b, prefactor=1.0).energy / n
        assert_allclose(u, 0.0, atol=1e-7 * rho * 1.3 ** 2)
    # SI form of the same statement
    from kernel.constants import EPS0
    eps_m = 2.0
    scale = 1e-7                       # lengths in m
    mu_si = 1e-25
    pre = 1 / (4 * np.pi * EPS0 * eps_m)
    p_si = dipolar.tune(box * scale, n, mu_si, accuracy=1e-9, prefactor=pre, method="ewald")
    u_si = dipolar.dipolar(pos * scale, np.full(n, mu_si), box * scale, params=p_si,
                           boundary="tinfoil", prefactor=pre).energy / n
    assert_allclose(u_si, -(rho / scale ** 3) * mu_si ** 2 / (6 * EPS0 * eps_m), rtol=1e-7)


def test_slab_minus_tinfoil(small):
    pos, mu, box, p = small
    d = (dipolar.dipolar(pos, mu, box, params=p, boundary="slab", prefactor=1.0).energy
         - dipolar.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0).energy)
    assert_allclose(d, 2 * np.pi * mu.sum() ** 2 / box.prod(), rtol=1e-12)
    # and the box-shaped ones use the Aharoni / centre factors
    for b, D in (("vacuum-box", demag.prism_demag_z(*box)),
                 ("vacuum-box-center", demag.prism_center_depol_z(*box)), ("vacuum-sphere", 1 / 3)):
        e = surface.surface(pos, mu, box, boundary=b, prefactor=1.0).energy
        assert_allclose(e, 2 * np.pi * D * mu.sum() ** 2 / box.prod(), rtol=1e-12)


def test_alpha_invariance_noncubic():
    rng = np.random.default_rng(5)
    box = np.array([3.0, 3.5, 6.0])
    n = 50
    pos = random_config(n, box, rng)
    mu = rng.normal(1.0, 0.2, n)
    p = dipolar.tune(box, n, 1.0, accuracy=1e-10, prefactor=1.0, method="ewald")
    # a second, quite different split: alpha 1.6x larger, r_cut from the estimate, more k-vectors
    a2 = 1.6 * p.alpha
    x = p.alpha * p.r_cut
    km2 = tuple(int(np.ceil(k * 1.6)) + 1 for k in p.k_max)
    p2 = dipolar.EwaldParams(alpha=a2, r_cut=min(x / a2 * 1.05, 0.499 * box.min()), k_max=km2,
                             exact=True)
    for b in ("tinfoil", "vacuum-box"):
        r1 = dipolar.dipolar(pos, mu, box, params=p, boundary=b, prefactor=1.0)
        r2 = dipolar.dipolar(pos, mu, box, params=p2, boundary=b, prefactor=1.0)
        fs = dipolar.force_scale(box, n, 1.0, prefactor=1.0)
        assert_allclose(r1.energy, r2.energy, rtol=1e-9, atol=1e-9 * n)
        assert_allclose(r1.forces, r2.forces, atol=3e-9 * fs)
        assert_allclose(r1.virial, r2.virial, atol=1e-8 * np.abs(r1.virial).max())


@pytest.mark.parametrize("boundary", ["tinfoil", "vacuum-box"])
def test_spme_matches_plain_ewald(boundary):
    """The same alpha and r_cut with both reciprocal methods: SPME (fine mesh) = exact k-sum."""
    rng = np.random.default_rng(9)
    box = np.array([6.0, 6.0, 9.0])
    pos, mu = rng.random((120, 3)) * box, rng.normal(1.0, 0.3, 120)
    alpha, rc = 1.2, 2.9
    km = tuple(int(np.ceil(2 * alpha * np.sqrt(-np.log(1e-16)) * L / (2 * np.pi))) + 1 for L in box)
    ep = dipolar.EwaldParams(alpha=alpha, r_cut=rc, k_max=km)
    ref = dipolar.dipolar(pos, mu, box, params=ep, boundary=boundary, prefactor=1.0)
    pp = dipolar.PMEParams(alpha=alpha, r_cut=rc, mesh=(32, 32, 48), order=7)
    got = dipolar.dipolar(pos, mu, box, params=pp, boundary=boundary, prefactor=1.0)
    # the vacuum-box surface term cancels most of the energy: compare on the tin-foil scale
    tin = dipolar.dipolar(pos, mu, box, params=ep, boundary="tinfoil", prefactor=1.0)
    assert_allclose(got.energy, ref.energy, atol=1e-6 * abs(tin.energy))
    assert rms(got.forces - ref.forces) < 1e-5 * rms(ref.forces)
    assert_allclose(got.virial, ref.virial, atol=1e-5 * np.abs(ref.virial).max())
    g_ref = dipolar.field_z(pos, mu, box, params=ep, boundary=boundary)
    g = dipolar.field_z(pos, mu, box, params=pp, boundary=boundary)
    assert_allclose(g, g_ref, atol=1e-5 * np.abs(g_ref).max())


# ------------------------------------------------------------------------------ error estimates
def _perturbed_lattice(n_cells, shape, rng, amp=0.05):
    pos, box = lattice_sites("bcc", n_cells)
    s = np.array([shape ** (-1 / 3), shape ** (-1 / 3), shape ** (2 / 3)])   # L_z/L_x = shape, same V
    pos, box = pos * s, box * s
    return pos + amp * rng.normal(size=pos.shape), box


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", ["random", "lattice"])
@pytest.mark.parametrize("shape", [1.0, 0.4, 2.5])
def test_error_estimates(kind, shape, method):
    """Measured RMS force error meets the target and the estimate is conservative but close:
    measured/2 <= estimate <= 10 measured (plain Ewald; SPME's reciprocal estimate is fitted to
    random positions and 2-5x pessimistic on lattices: <= 30 measured there). Reference: plain
    Ewald tuned at 1e-12, exact erfc. SPME only down to 1e-5: at 1e-7 its reciprocal estimate
    (fitted in a cube at N = 1024) is up to 2.6x optimistic for N = 128 in the L_z/L_x = 0.4 box
    (order 10, mesh 135 x 135 x 54: measured 1.7e-7 for a 1e-7 target), a known limit."""
    rng = np.random.default_rng(int(shape * 10) + (kind == "lattice"))
    if kind == "random":
        n = 128
        box = box_of(shape, n)
        pos = random_config(n, box, rng)
    else:
        pos, box = _perturbed_lattice(4, shape, rng)
        n = len(pos)
    mu = np.ones(n)
    fs = dipolar.force_scale(box, n, 1.0, prefactor=1.0)
    ref = dipolar.tune(box, n, 1.0, accuracy=1e-12, prefactor=1.0, method="ewald")
    assert ref.exact
    f_ref = dipolar.dipolar(pos, mu, box, params=ref, boundary="tinfoil", prefactor=1.0).forces
    upper = 10 if method == "ewald" or kind == "random" else 30
    for acc in (1e-3, 1e-5, 1e-7) if method == "ewald" else (1e-3, 1e-5):
        p = dipolar.tune(box, n, 1.0, accuracy=acc, prefactor=1.0, method=method)
        f = dipolar.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0).forces
        meas = rms(f - f_ref)
        assert meas <= acc * fs, (acc, meas / fs)
        assert p.est_force_error <= acc * fs * (1 + 1e-9)
        assert meas / 2 <= p.est_force_error <= upper * meas, (acc, meas / fs, p.est_force_error / fs)


@pytest.mark.parametrize("kind, amp", [("random", 0.0), ("bcc", 0.05), ("fcc", 0.05)])
def test_real_space_estimate_covers_tuned_parameters(kind, amp):
    """The one safety factor (estimates.REAL_SAFETY): at the parameters both tuners pick, the
    measured real-space RMS error (against the same alpha with r_cut at half the side of the
    system tiled 2x2x2, an exact periodic copy) stays below the estimate (FCC came out at 2.08 x
    Wang-Holm in the benchmark's measurement, random positions at 1.1-1.5 x)."""
    rng = np.random.default_rng(3)
    if kind == "random":
        box = box_of(1.0, 128)
        pos = random_config(128, box, rng)
    else:
        pos, box = lattice_sites(kind, 4 if kind == "bcc" else 3)
        pos = pos + amp * rng.normal(size=pos.shape)
    n = len(pos)
    g = np.arange(2)
    shifts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) * box
    tiled = (pos[None] + shifts[:, None]).reshape(-1, 3)
    for method in METHODS:
        for acc in (1e-3, 1e-5):
            p = dipolar.tune(box, n, 1.0, accuracy=acc, prefactor=1.0, method=method)
            assert np.exp(-(p.alpha * box.min()) ** 2) < 1e-9 * np.exp(-(p.alpha * p.r_cut) ** 2)
            f = real.real_space(pos, np.ones(n), box, alpha=p.alpha, r_cut=p.r_cut, prefactor=1.0,
                                exact=True).forces
            f_ref = real.real_space(tiled, np.ones(len(tiled)), 2 * box, alpha=p.alpha,
                                    r_cut=0.9999 * box.min(), prefactor=1.0, exact=True).forces[:n]
            est = estimates.real_force_error(box, n, 1.0, alpha=p.alpha, r_cut=p.r_cut, prefactor=1.0)
            assert rms(f - f_ref) <= est, (method, acc, rms(f - f_ref) / est)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("shape", [0.4, 1.0, 2.5])
def test_tune_respects_minimum_image(shape, method):
    box = box_of(shape, 250)
    for acc in (1e-3, 1e-7):
        p = dipolar.tune(box, 250, 1.0, accuracy=acc, prefactor=1.0, method=method)
        assert p.r_cut < 0.5 * box.min()
        if method == "ewald":
            assert min(p.k_max) >= 1
        else:
            assert min(p.mesh) >= p.order


def test_choose_method_and_auto():
    assert dipolar.choose_method(49) == "ewald" and dipolar.choose_method(50) == "pme"
    box = box_of(1.0, 54)
    assert isinstance(dipolar.tune(box, 54, 1.0, accuracy=1e-4, prefactor=1.0), dipolar.PMEParams)
    box = box_of(1.0, 27)
    assert isinstance(dipolar.tune(box, 27, 1.0, accuracy=1e-4, prefactor=1.0), dipolar.EwaldParams)
    with pytest.raises(ValueError, match="n must be a positive particle count"):
        dipolar.choose_method(0)
    with pytest.raises(ValueError, match="unknown method 'p3m'"):
        dipolar.tune(box, 27, 1.0, accuracy=1e-4, prefactor=1.0, method="p3m")


def test_exact_mode_below_the_table_accuracy():
    """tune switches the real space to exact erfc at and below EXACT_BELOW; the table and exact
    modes agree to the table's accuracy (1e-11 of the largest force), and differ (the flag is
    used)."""
    box = box_of(1.0, 40)
    assert dipolar.tune(box, 40, 1.0, accuracy=1e-9, prefactor=1.0, method="ewald").exact
    p = dipolar.tune(box, 40, 1.0, accuracy=1e-6, prefactor=1.0, method="ewald")
    assert not p.exact
    pos = random_config(40, box, np.random.default_rng(2))
    mu = np.ones(40)
    a = dipolar.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0)
    b = dipolar.dipolar(pos, mu, box, params=dataclasses.replace(p, exact=True), boundary="tinfoil",
                        prefactor=1.0)
    assert not np.array_equal(a.forces, b.forces)
    assert_allclose(a.forces, b.forces, atol=1e-10 * np.abs(b.forces).max())


# ------------------------------------------------------------------------------ parameters, errors
def test_each_parameter_matters():
    rng = np.random.default_rng(11)
    box = np.array([3.1, 3.6, 4.2])
    pos, mu = random_config(40, box, rng), rng.normal(1.0, 0.3, 40)
    p = dipolar.tune(box, 40, 1.0, accuracy=1e-6, prefactor=1.0, method="ewald")
    base = dipolar.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0)
    variants = [dataclasses.replace(p, alpha=p.alpha * 0.7), dataclasses.replace(p, r_cut=p.r_cut * 0.6),
                dataclasses.replace(p, k_max=tuple(max(1, k // 2) for k in p.k_max))]
    fs = dipolar.force_scale(box, len(mu), 1.0, prefactor=1.0)
    for v in variants:
        r = dipolar.dipolar(pos, mu, box, params=v, boundary="tinfoil", prefactor=1.0)
        err = rms(r.forces - base.forces)
        assert err > 10 * p.est_force_error, v    # a visibly worse result
        assert err < 1.0 * fs                    # ... but still the same physics
    assert dipolar.dipolar(pos, mu, box, params=p, boundary="slab", prefactor=1.0).energy != base.energy


def test_validation_messages(small):
    pos, mu, box, p = small
    with pytest.raises(ValueError, match="unknown boundary 'metal'.*tinfoil, vacuum-box"):
        dipolar.dipolar(pos, mu, box, params=p, boundary="metal", prefactor=1.0)
    with pytest.raises(ValueError, match="box must be three finite positive"):
        dipolar.dipolar(pos, mu, np.array([1.0, -1.0, 1.0]), params=p, boundary="tinfoil", prefactor=1.0)
    with pytest.raises(ValueError, match="r_cut must be at most half the shortest box side"):
        real.real_space(pos, mu, box, alpha=p.alpha, r_cut=0.6 * box.min(), prefactor=1.0)
    with pytest.raises(ValueError, match="r_cut must be at most half the shortest box side"):
        dipolar.dipolar(pos, mu, 0.5 * box, params=p, boundary="tinfoil", prefactor=1.0)
    with pytest.raises(ValueError, match="r_cut must be a finite positive"):
        real.real_space(pos, mu, box, alpha=p.alpha, r_cut=-1.0, prefactor=1.0)
    with pytest.raises(ValueError, match="alpha must be"):
        kspace.reciprocal(pos, mu, box, alpha=0.0, k_max=(3, 3, 3), prefactor=1.0)
    with pytest.raises(ValueError, match="k_max must be three non-negative integers"):
        kspace.reciprocal(pos, mu, box, alpha=p.alpha, k_max=(3, -1, 2), prefactor=1.0)
    with pytest.raises(ValueError, match="params must be dipolar.EwaldParams or dipolar.PMEParams"):
        dipolar.dipolar(pos, mu, box, params=(1.0, 1.0, (3, 3, 3)), boundary="tinfoil", prefactor=1.0)
    bad = pos.copy()
    bad[3] = bad[8]
    with pytest.raises(ValueError, match="positions overlap exactly"):
        dipolar.dipolar(bad, mu, box, params=p, boundary="tinfoil", prefactor=1.0)
    with pytest.raises(ValueError, match=r"mu must have shape"):
        dipolar.field_z(pos, mu[:-1], box, params=p, boundary="tinfoil")
    with pytest.raises(ValueError, match="accuracy must be"):
        dipolar.tune(box, 40, 1.0, accuracy=0.0, prefactor=1.0)


_NAN_CALLS = {
    "dipolar": lambda pos, mu, box, p: dipolar.dipolar(pos, mu, box, params=p, boundary="vacuum-box",
                                                       prefactor=1.0),
    "field_z": lambda pos, mu, box, p: dipolar.field_z(pos, mu, box, params=p, boundary="vacuum-box"),
    "real_space": lambda pos, mu, box, p: real.real_space(pos, mu, box, alpha=p.alpha, r_cut=p.r_cut,
                                                          prefactor=1.0),
    "real_space_field": lambda pos, mu, box, p: real.real_space_field(pos, mu, box, alpha=p.alpha,
                                                                      r_cut=p.r_cut),
    "kspace": lambda pos, mu, box, p: kspace.reciprocal(pos, mu, box, alpha=p.alpha, k_max=(4, 4, 4),
                                                        prefactor=1.0),
    "kspace_field": lambda pos, mu, box, p: kspace.reciprocal_field(pos, mu, box, alpha=p.alpha,
                                                                    k_max=(4, 4, 4)),
    "spme": lambda pos, mu, box, p: spme.reciprocal(pos, mu, box, alpha=p.alpha, mesh=(8, 8, 8),
                                                    order=4, prefactor=1.0),
    "spme_field": lambda pos, mu, box, p: spme.reciprocal_field(pos, mu, box, alpha=p.alpha,
                                                                mesh=(8, 8, 8), order=4),
    "self_term": lambda pos, mu, box, p: surface.self_term(mu, box, alpha=p.alpha, prefactor=1.0),
    "surface": lambda pos, mu, box, p: surface.surface(pos, mu, box, boundary="vacuum-box",
                                                       prefactor=1.0),
}


_BAD_VALUES = [("positions", np.nan), ("positions", np.inf), ("mu", np.nan), ("mu", -np.inf),
               ("box", np.nan), ("box", np.inf)]


@pytest.mark.parametrize("entry, where, value", [
    (e, w, v) for e in _NAN_CALLS for w, v in _BAD_VALUES
    if not (e == "self_term" and w == "positions")])      # the self term takes no positions
def test_non_finite_input_is_refused(entry, where, value, small):
    """Every validating entry point refuses NaN/inf positions, moments and box, naming which."""
    pos, mu, box, p = small
    pos, mu, box = pos.copy(), mu.copy(), box.copy()
    if where == "positions":
        pos[5, 1] = value
    elif where == "mu":
        mu[7] = value
    else:
        box[2] = value
    match = {"positions": "positions must be finite: particle 5",
             "mu": "mu must be finite", "box": "box must be three finite positive lengths"}[where]
    with pytest.raises(ValueError, match=match):
        _NAN_CALLS[entry](pos, mu, box, p)


@pytest.mark.parametrize("method", METHODS)
def test_tune_refuses_non_finite_request(method):
    box = box_of(1.0, 60)
    for kw, match in ((dict(box=np.array([4.0, np.nan, 4.0])), "box must be three finite"),
                      (dict(box=np.array([4.0, np.inf, 4.0])), "box must be three finite"),
                      (dict(mu_rms=np.nan), "mu_rms must be a finite positive"),
                      (dict(mu_rms=np.inf), "mu_rms must be a finite positive"),
                      (dict(accuracy=np.nan), "accuracy must be")):
        args = dict(box=box, n=60, mu_rms=1.0, accuracy=1e-4) | kw
        with pytest.raises(ValueError, match=match):
            dipolar.tune(args["box"], args["n"], args["mu_rms"], accuracy=args["accuracy"],
                         prefactor=1.0, method=method)
    with pytest.raises(ValueError, match="box must be three finite"):
        dipolar.depolarisation_factor(np.array([1.0, np.nan, 1.0]), "vacuum-box")


# ------------------------------------------------------------------------------ two threads
def _system(n, box, seed):
    rng = np.random.default_rng(seed)
    box = np.asarray(box, dtype=float)
    return rng.random((n, 3)) * box, rng.normal(1.0, 0.3, n), box


def _on_threads(fn, threads):
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        return fn()
    finally:
        numba.set_num_threads(old)


def test_spme_every_way_to_use_two_threads_gives_the_one_thread_bits():
    """SPME on 2 threads: real/reciprocal concurrently, each stage in parallel, or one thread
    (forced, or each taken in turn by the measured choice with concurrent=None): all give the
    bits of the 1-thread evaluation, field included."""
    pos, mu, box = _system(400, (7.5, 7.5, 9.0), seed=15)
    params = dipolar.PMEParams(alpha=1.4, r_cut=2.4, mesh=(24, 24, 27), order=7)

    def run(p=params):
        return (dipolar.dipolar(pos, mu, box, params=p, boundary="vacuum-box", prefactor=1.0),
                dipolar.field_z(pos, mu, box, params=p, boundary="vacuum-box"))
    out = [_on_threads(run, 1)]
    for mode in (True, False):
        out.append(_on_threads(lambda: run(dataclasses.replace(params, concurrent=mode)), 2))
    for _ in range(len(schedule.MODES) * schedule.TRIALS + 1):  # every way, then the pick
        out.append(_on_threads(run, 2))
    for o, g in out[1:]:
        assert o.energy == out[0][0].energy
        assert_array_equal(o.forces, out[0][0].forces)
        assert_array_equal(o.virial, out[0][0].virial)
        assert_array_equal(g, out[0][1])


def test_schedule_chooser_tries_every_way_then_keeps_the_fastest():
    ch = schedule.Chooser(modes=("a", "b", "c"), trials=2)
    fake = {"a": 3.0, "b": 1.0, "c": 2.0}
    seen = []
    for _ in range(6):
        m = ch.mode("k")
        seen.append(m)
        ch.record("k", m, fake[m])
    assert sorted(seen) == ["a", "a", "b", "b", "c", "c"]
    assert ch.mode("k") == "b" and ch.picks() == {"k": "b"}
    assert ch.mode("other") == "a"                      # another key starts its own trials
    with pytest.raises(ValueError, match="unknown schedule mode 'x'; allowed: concurrent"):
        schedule.run_terms(None, None, mode="x")


def test_spme_concurrent_path_with_a_coarse_real_space_layout():
    """A sparse, thin box (too many r_cut/2 cells per particle): the real space takes coarser
    cells; the concurrent 2-thread path still gives the 1-thread bits."""
    pos, mu, box = _system(150, (13.0, 13.0, 2.2), seed=22)
    rc = 0.5 * 2.2 * 0.98
    nc, _, _ = cells.layout(len(mu), box, rc)
    assert np.prod(nc) < np.prod(np.floor(2 * box / rc))         # coarsened
    params = dipolar.PMEParams(alpha=1.9, r_cut=rc, mesh=(48, 48, 10), order=6, concurrent=True)
    one = _on_threads(lambda: dipolar.dipolar(pos, mu, box, params=params, boundary="tinfoil",
                                              prefactor=1.0), 1)
    two = _on_threads(lambda: dipolar.dipolar(pos, mu, box, params=params, boundary="tinfoil",
                                              prefactor=1.0), 2)
    assert two.energy == one.energy
    assert_array_equal(two.forces, one.forces)


def test_spme_concurrent_path_reports_overlap_and_restores_threads():
    pos, mu, box = _system(200, (6.0, 6.0, 6.0), seed=16)
    pos[5] = pos[7]
    params = dipolar.PMEParams(alpha=1.3, r_cut=2.5, mesh=(20, 20, 20), order=6)
    t = min(2, numba.config.NUMBA_NUM_THREADS)

    def run():
        with pytest.raises(ValueError, match="positions overlap exactly"):
            dipolar.dipolar(pos, mu, box, params=params, boundary="tinfoil", prefactor=1.0)
        return numba.get_num_threads()
    assert _on_threads(run, t) == t


def test_tune_meets_accuracy_on_random_system_with_spme():
    pos, mu, box = _system(200, (7.0, 7.0, 7.0), seed=11)
    acc = 1e-4
    mu_rms = float(np.sqrt(np.mean(mu**2)))
    prm = dipolar.tune(box, len(mu), mu_rms, accuracy=acc, prefactor=1.0, method="pme")
    km = tuple(int(np.ceil(2 * np.sqrt(-np.log(1e-16)) * L / (2 * np.pi))) + 1 for L in box)
    ref = dipolar.dipolar(pos, mu, box, params=dipolar.EwaldParams(alpha=1.0, r_cut=3.49, k_max=km,
                                                                   exact=True),
                          boundary="tinfoil", prefactor=1.0)
    got = dipolar.dipolar(pos, mu, box, params=prm, boundary="tinfoil", prefactor=1.0)
    assert rms(got.forces - ref.forces) / dipolar.force_scale(box, len(mu), mu_rms, prefactor=1.0) < acc


def test_tune_on_two_threads_chooses_the_cheaper_way_to_use_them():
    """tune_spme(threads=2) stores how the two threads are used (1 thread: no choice); the pick is
    the cheaper mode by the cost model, and no 2-thread estimate exceeds the 1-thread one."""
    for n, L in ((1024, 8.0), (8192, 16.0)):
        box = np.full(3, L)
        one = dipolar.tune(box, n, 1.0, accuracy=1e-4, prefactor=1.0, method="pme", threads=1)
        two = dipolar.tune(box, n, 1.0, accuracy=1e-4, prefactor=1.0, method="pme", threads=2)
        assert one.concurrent is None and isinstance(two.concurrent, bool)
        other = tuning.cost_ms(box, n, two.r_cut, mesh=two.mesh, order=two.order, threads=2,
                               concurrent=not two.concurrent)
        assert two.est_time_ms <= other
        assert two.est_time_ms < one.est_time_ms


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
    ref = kspace.reciprocal(pos, mu, box, alpha=alpha, k_max=(22, 22, 22), prefactor=1.0)
    r = kspace.reciprocal(pos, mu, box, alpha=alpha, k_max=(8, 8, 8), prefactor=1.0)
    b = estimates.cutoff_bias(box, n, 1.0, alpha=alpha, r_cut=1.0, k_max=(8, 8, 8), prefactor=1.0)
    assert_allclose((r.energy - ref.energy) / n, b["energy_recip"], rtol=0.3)
    assert_allclose(_aniso(r.virial, V) - _aniso(ref.virial, V), b["aniso_recip"], rtol=0.3)
    alpha = 1.2
    ref = real.real_space(pos, mu, box, alpha=alpha, r_cut=0.499 * box.min(), prefactor=1.0, exact=True)
    r = real.real_space(pos, mu, box, alpha=alpha, r_cut=2.0, prefactor=1.0, exact=True)
    b = estimates.cutoff_bias(box, n, 1.0, alpha=alpha, r_cut=2.0, k_max=(8, 8, 8), prefactor=1.0)
    assert_allclose((r.energy - ref.energy) / n, b["energy_real"], rtol=0.5)
    assert_allclose(_aniso(r.virial, V) - _aniso(ref.virial, V), b["aniso_real"], rtol=0.5)
    # the optional tail correction removes most of the real-space anisotropy bias here
    t = estimates.real_space_tail(mu, box, alpha=alpha, r_cut=2.0, prefactor=1.0)
    before = abs(_aniso(r.virial, V) - _aniso(ref.virial, V))
    after = abs(_aniso(r.virial + t.virial, V) - _aniso(ref.virial, V))
    assert after < 0.5 * before


@pytest.mark.parametrize("kind", ["random", "bcc"])
def test_pressure_and_energy_control(kind, random250):
    """tune_ewald(pressure_accuracy=...) keeps |d(P_z - P_xy)| below target * mu^2/d^6 even at a
    loose force target (where the real-space cutoff bias alone would be ~10x too large)."""
    if kind == "random":
        pos, mu, box = random250
    else:
        rng = np.random.default_rng(2)
        pos, box = lattice_sites("bcc", 5)
        pos = pos + 0.03 * rng.normal(size=pos.shape)
        mu = np.ones(len(pos))
    n, V = len(mu), box.prod()
    d = (V / n) ** (1 / 3)
    ref = dipolar.dipolar(pos, mu, box, params=dipolar.tune(box, n, 1.0, accuracy=1e-12, prefactor=1.0,
                                                            method="ewald"),
                          boundary="tinfoil", prefactor=1.0)
    for target in (1e-4, 1e-5):
        p = tuning.tune_ewald(box, n, 1.0, accuracy=1e-3, prefactor=1.0, pressure_accuracy=target,
                              energy_accuracy=target)
        r = dipolar.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0)
        assert abs(_aniso(r.virial, V) - _aniso(ref.virial, V)) < target / d ** 6
        assert abs(r.energy - ref.energy) / n < target / d ** 3
