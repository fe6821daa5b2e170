"""Tests of kernel.spring_laws and the spring laws of kernel.springs / kernel.forcefield.

References derived independently of the code under test:
- the Langevin function from numpy's coth formula, its inverse from scipy's brentq and from the
  series 3x + 9x^3/5 + 297x^5/175 + ... (small x) and 1/(1 - x) (x -> 1);
- the Langevin chain energy as the numerical integral (scipy quad) of the freely-jointed chain
  tension (kT/b) (L^-1(x) - L^-1(x0)), the FENE energy from Warner's closed form;
- forces = -grad E and virial = -dE/d(strain) by central differences;
- the Hookean limit with the Taylor coefficient U'''(r0) written out by hand for each law, per
  pair and per bond of a network;
- the network modulus from the finite-strain energy (affine on Bravais lattices, L-BFGS relaxed
  otherwise) against the harmonic calibration;
- the Hookean network (also graded) against U = sum_b chi w_b (r_b - r0_b)^2 / 2, its gradient
  and virial written in vectorised NumPy, within bounds on rounding derived term by term.
"""
import math
import pickle

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad
from scipy.optimize import brentq

from kernel import forcefield as ff, lattice, linear, solvers, spring_laws as sl, springs, theory
from kernel.space import minimum_image, stretched_box

SIGMA = 200e-9
ETA = 0.0083
LAWS = sl.SPRING_LAWS
NONLINEAR = ("fene", "langevin")


def _structure(kind, **kw):
    if kind == "random":
        kw.setdefault("n_particles", 100)
    else:
        kw.setdefault("n_cells", 2 if kind == "fcc" else 3)
    return lattice.make_structure(kind, eta=ETA, sigma=SIGMA, **kw)


def _langevin_np(b):
    return 1.0 / np.tanh(b) - 1.0 / b


def _inverse_langevin_ref(x):
    """L^-1 by bracketed root finding on the coth formula (valid where it does not cancel)."""
    return brentq(lambda b: _langevin_np(b) - x, 3.0 * x, 1.0 / (1.0 - x), xtol=1e-300,
                  rtol=8.9e-16, maxiter=500)


# ---------------------------------------------------------------------------------------------
# The Langevin function and its inverse


def test_langevin_function_against_coth_formula_and_series():
    b = np.concatenate([np.linspace(0.5, 30.0, 200), [0.7, 1.0, 5.0, 100.0]])
    # the coth formula itself rounds to ~3 eps / b^2 relative
    assert_allclose([sl.langevin(v) for v in b], _langevin_np(b), rtol=1e-14)
    assert_allclose([sl.langevin_slope(v) for v in b], 1 / b ** 2 - 1 / np.sinh(b) ** 2,
                    rtol=3e-14)
    assert_allclose([sl.log_sinhc(v) for v in b[b < 30]],
                    np.log(np.sinh(b[b < 30]) / b[b < 30]), rtol=1e-14)
    # large b: ln(sinh b / b) = b - ln(2b) + ln(1 - e^-2b)
    assert_allclose(sl.log_sinhc(400.0), 400.0 - math.log(800.0), rtol=1e-16)
    # small b: the first Taylor terms
    for v in (1e-8, 1e-4, 1e-2):
        assert_allclose(sl.langevin(v), v / 3 - v ** 3 / 45 + 2 * v ** 5 / 945, rtol=1e-15)
        assert_allclose(sl.langevin_slope(v), 1 / 3 - v ** 2 / 15 + 2 * v ** 4 / 189 - v ** 6 / 675,
                        rtol=1e-15)
        assert_allclose(sl.log_sinhc(v), v ** 2 / 6 - v ** 4 / 180 + v ** 6 / 2835, rtol=1e-15)
    # the series and the closed form meet continuously at the switch (b = 0.5)
    lo, hi = np.nextafter(0.5, 0.0), 0.5
    assert_allclose(sl.langevin(lo), sl.langevin(hi), rtol=1e-15)
    assert_allclose(sl.langevin_slope(lo), sl.langevin_slope(hi), rtol=1e-15)
    assert_allclose(sl.log_sinhc(lo), sl.log_sinhc(hi), rtol=1e-14)


def test_inverse_langevin_exact():
    mid = np.linspace(0.17, 0.97, 81)     # beta >= 0.53, where the coth reference is exact
    assert_allclose([sl.inverse_langevin(x) for x in mid],
                    [_inverse_langevin_ref(x) for x in mid], rtol=1e-14)
    # small extension: the Gaussian chain 3x and its corrections
    for x in (1e-300, 1e-12, 1e-6, 1e-3, 0.03):
        series = (3 * x + 9 / 5 * x ** 3 + 297 / 175 * x ** 5 + 1539 / 875 * x ** 7
                  + 126117 / 67375 * x ** 9)
        assert_allclose(sl.inverse_langevin(x), series, rtol=2e-15)
    # full extension: 1/(1 - x) up to terms of order beta^2 exp(-2 beta)
    for omx in (1e-2, 1e-4, 1e-8, 1e-12):
        x = 1.0 - omx
        assert_allclose(sl.inverse_langevin(x), 1.0 / (1.0 - x), rtol=1e-12)
    assert sl.inverse_langevin(0.0) == 0.0 and sl.inverse_langevin(1.0) == math.inf
    # round trip everywhere
    xs = np.concatenate([np.logspace(-10, -0.31, 40), 1 - np.logspace(-10, -0.31, 40)])
    assert_allclose([sl.langevin(sl.inverse_langevin(x)) for x in xs], xs, rtol=1e-15)


# ---------------------------------------------------------------------------------------------
# Pair laws


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("lam", [1.3, 4.0, 30.0])
def test_stress_free_with_stiffness_chi_at_rest(law, lam):
    rest = np.array([0.7e-6, 1.0e-6, 1.9e-6])
    chi = 3.7e-4
    e, f, k = sl.pair_energy_force(rest, rest, chi=chi, law=law,
                                   max_extension=None if law == "hookean" else lam)
    assert_allclose(e, 0.0, atol=1e-30)
    assert np.all(np.abs(f) <= 1e-15 * chi * rest)      # rounding of r - r0 = 0
    assert_allclose(k, chi, rtol=1e-14)


def _radii(lam, n=41):
    return np.linspace(0.15, 0.995 * lam, n)


@pytest.mark.parametrize("law", NONLINEAR)
@pytest.mark.parametrize("lam", [1.5, 4.0, 25.0])
def test_pair_tension_and_stiffness_are_derivatives(law, lam):
    r0, chi = 1e-6, 2e-3
    r = _radii(lam) * r0
    h = 1e-6 * r0
    e, f, k = sl.pair_energy_force(r, r0, chi=chi, law=law, max_extension=lam)
    ep, fp, _ = sl.pair_energy_force(r + h, r0, chi=chi, law=law, max_extension=lam)
    em, fm, _ = sl.pair_energy_force(r - h, r0, chi=chi, law=law, max_extension=lam)
    # central differences: error (h/(L_c - r))^2 relative near the pole, rounding elsewhere
    assert_allclose((ep - em) / (2 * h), f, rtol=2e-6, atol=1e-9 * chi * r0)
    assert_allclose((fp - fm) / (2 * h), k, rtol=2e-6)


@pytest.mark.parametrize("lam", [1.5, 4.0, 25.0])
def test_langevin_energy_is_integral_of_chain_tension(lam):
    # f = (kT/b) (L^-1(x) - L^-1(x0)); with A = chi L_c^2 L'(beta0) the prefactor kT/b = A/L_c
    r0, chi = 1e-6, 1.0
    lc = lam * r0
    x0 = 1.0 / lam
    beta0 = _inverse_langevin_ref(x0)
    a = chi * lc ** 2 * (1 / beta0 ** 2 - 1 / np.sinh(beta0) ** 2)

    def tension(r):
        return a / lc * (_inverse_langevin_ref(r / lc) - beta0)

    r = np.array([0.2, 0.6, 0.95, 1.05, 1.5, 0.9 * lam, 0.99 * lam]) * r0
    r = r[r < 0.995 * lc]
    e, f, _ = sl.pair_energy_force(r, r0, chi=chi, law="langevin", max_extension=lam)
    expected = [quad(tension, r0, ri, epsabs=0, epsrel=1e-12, limit=200)[0] for ri in r]
    assert_allclose(e, expected, rtol=1e-9)
    assert_allclose(f, [tension(ri) for ri in r], rtol=1e-12)


@pytest.mark.parametrize("lam", [1.5, 4.0, 25.0])
def test_fene_is_warners_spring_tilted_to_zero_force_at_rest(lam):
    r0, chi = 1e-6, 1.0
    lc = lam * r0
    x0 = 1 / lam
    h = chi * (1 - x0 ** 2) ** 2 / (1 + x0 ** 2)      # U''(r0) = chi
    r = _radii(lam) * r0
    x = r / lc
    warner = -0.5 * h * lc ** 2 * np.log(1 - x ** 2)
    w0 = -0.5 * h * lc ** 2 * math.log(1 - x0 ** 2)
    tension0 = h * lc * x0 / (1 - x0 ** 2)
    e, f, _ = sl.pair_energy_force(r, r0, chi=chi, law="fene", max_extension=lam)
    assert_allclose(e, warner - w0 - tension0 * (r - r0), rtol=1e-9, atol=1e-12 * chi * lc ** 2)
    assert_allclose(f, h * lc * x / (1 - x ** 2) - tension0, rtol=1e-12, atol=1e-14 * chi * lc)


def _third_derivative(law, lam, chi, r0):
    """U'''(r0) by hand. FENE: A w'''(x0) / L_c^3 with w''' = 2x(3 + x^2)/(1 - x^2)^3.
    Langevin: U'' = chi L'(b0)/L'(b) so U''' = -chi L''(b0) / (L'(b0)^2 L_c)."""
    lc = lam * r0
    x0 = 1 / lam
    if law == "fene":
        a = chi * lc ** 2 * (1 - x0 ** 2) ** 2 / (1 + x0 ** 2)
        return a * 2 * x0 * (3 + x0 ** 2) / (1 - x0 ** 2) ** 3 / lc ** 3
    b = _inverse_langevin_ref(x0)
    l1 = 1 / b ** 2 - 1 / math.sinh(b) ** 2
    l2 = -2 / b ** 3 + 2 * math.cosh(b) / math.sinh(b) ** 3
    return -chi * l2 / (l1 ** 2 * lc)


@pytest.mark.parametrize("law", NONLINEAR)
@pytest.mark.parametrize("lam", [2.0, 4.0, 10.0])
def test_reduces_to_hookean_at_small_extension(law, lam):
    r0, chi = 1e-6, 1.0
    u3 = _third_derivative(law, lam, chi, r0)
    for d in (1e-2, 1e-3, 1e-4, -1e-3):
        r = r0 * (1 + d)
        s = r - r0
        e, f, _ = sl.pair_energy_force(np.array([r]), r0, chi=chi, law=law, max_extension=lam)
        eh, fh, _ = sl.pair_energy_force(np.array([r]), r0, chi=chi, law="hookean")
        # U = chi s^2/2 + U''' s^3/6 + O(s^4), U' = chi s + U''' s^2/2 + O(s^3): the relative
        # deviations from Hookean are U''' s/(3 chi) and U''' s/(2 chi), to O(s^2)
        assert_allclose(e[0] / eh[0] - 1, u3 * s / (3 * chi), rtol=20 * abs(d), atol=1e-9)
        assert_allclose(f[0] / fh[0] - 1, u3 * s / (2 * chi), rtol=20 * abs(d), atol=1e-9)
    assert u3 > 0          # stiffer in extension, softer in compression


@pytest.mark.parametrize("law", NONLINEAR)
@pytest.mark.parametrize("lam", [1.5, 4.0])
def test_network_forces_are_hookean_plus_the_cubic_term(law, lam):
    # Every bond b of the network, with its own rest length: U = chi s^2/2 + U3(r0_b) s^3/6 +
    # O(s^4), U3 = U'''(r0) by hand (_third_derivative), so F_law - F_hooke is the sum over the
    # bonds of -U3 s_b^2/2 along d_b/r_b, up to the next order, smaller by O(s/r0): with noise
    # a = 1e-3 sigma, |s/r0| <= 9e-4 and the remainder measured 0.1-0.45 % of the prediction.
    s = _structure("bcc", delta=0.6, seed=2)
    bonds, rest = springs.bond_network(s)
    chi = 1.3e-3
    u3 = _third_derivative(law, lam, chi, rest)
    remainder = []
    for a in (1e-2, 1e-3):
        pos = s.positions + a * SIGMA * np.random.default_rng(5).normal(size=s.positions.shape)
        f_law = springs.springs(pos, s.box, bonds, rest, chi=chi, law=law,
                                max_extension=lam).forces
        f_hooke = springs.springs(pos, s.box, bonds, rest, chi=chi).forces
        d = minimum_image(pos[bonds[:, 0]] - pos[bonds[:, 1]], s.box)
        r = np.linalg.norm(d, axis=1)
        f_b = -(0.5 * u3 * (r - rest) ** 2 / r)[:, None] * d
        cubic = np.zeros_like(pos)
        np.add.at(cubic, bonds[:, 0], f_b)
        np.add.at(cubic, bonds[:, 1], -f_b)
        remainder.append(np.abs(f_law - f_hooke - cubic).max() / np.abs(cubic).max())
    assert remainder[1] < 0.01
    assert 0.08 < remainder[1] / remainder[0] < 0.12       # the next order: O(s^3), ratio 1/10


@pytest.mark.parametrize("law", NONLINEAR)
def test_stiffen_in_extension_soften_in_compression(law):
    r0, chi = 1e-6, 1.0
    r = np.linspace(0.2, 3.9, 60) * r0
    r = r[np.abs(r - r0) > 1e-3 * r0]
    _, f, _ = sl.pair_energy_force(r, r0, chi=chi, law=law, max_extension=4.0)
    hooke = chi * (r - r0)
    assert np.all(f[r > r0] > hooke[r > r0])
    assert np.all(np.abs(f[r < r0]) < np.abs(hooke[r < r0]))
    assert np.all(np.sign(f) == np.sign(hooke))


@pytest.mark.parametrize("law,residue", [("langevin", 1.0), ("fene", 0.5)])
def test_tension_diverges_at_contour_length(law, residue):
    # Langevin: L^-1(x) -> 1/(1 - x); Warner's FENE has the pole x/(1 - x^2) -> 1/(2 (1 - x)).
    # In units of the law's prefactor A / L_c (FENE: A/L_c = chi L_c (1-x0^2)^2/(1+x0^2)).
    r0, chi, lam = 1e-6, 1.0, 4.0
    lc, x0 = lam * r0, 1 / lam
    pref = (chi * lc * (1 - x0 ** 2) ** 2 / (1 + x0 ** 2) if law == "fene" else
            chi * lc * sl.langevin_slope(sl.inverse_langevin(x0)))
    for omx in (1e-4, 1e-7):
        _, f, _ = sl.pair_energy_force(np.array([lc * (1 - omx)]), r0, chi=chi, law=law,
                                       max_extension=lam)
        assert_allclose(f[0] * omx / pref, residue, rtol=3 * omx + 1e-9)
    e, f, k = sl.pair_energy_force(np.array([lc, 1.1 * lc]), r0, chi=chi, law=law,
                                   max_extension=lam)
    assert np.all(np.isinf(e)) and np.all(np.isinf(f)) and np.all(np.isinf(k))


# ---------------------------------------------------------------------------------------------
# The network: Hookean from the formula, forces, virial, overstretching


EPS = np.finfo(float).eps


def _hookean_from_the_formula(positions, box, bonds, rest, chi, weights=None):
    """U = sum_b chi w_b (r_b - r0_b)^2 / 2 with its gradient and virial, vectorised NumPy.

    r_b = |d_b|, d_b = x_i - x_j (minimum image); dU/dx_i = chi w_b (r_b - r0_b) d_b / r_b =
    -dU/dx_j; virial[a, c] = sum_b d_b[a] F_b[c] with F_b = -dU/dx_i the force on i from j
    (``kernel.efv``). Returns (energy [J], forces (N, 3) [N], virial (3, 3) [J]) and the sizes
    of the per-bond rounding errors (``_rounding_bounds``).
    """
    k = chi * (np.ones(len(rest)) if weights is None else np.asarray(weights, float))
    d = positions[bonds[:, 0]] - positions[bonds[:, 1]]
    d -= box * np.round(d / box)
    r = np.sqrt(np.sum(d * d, axis=1))
    s = r - rest
    e_b = 0.5 * k * s ** 2
    g = -k * s / r
    f_b = g[:, None] * d
    forces = np.zeros_like(positions)
    np.add.at(forces, bonds[:, 0], f_b)
    np.add.at(forces, bonds[:, 1], -f_b)
    virial = np.einsum("ba,bc->ac", d, f_b)
    # d_b is rounded relative to the coordinates it is the difference of, not to r_b
    lam = r + np.abs(positions).max() + box.max()
    ad, ag = np.abs(d), np.abs(g)
    scales = (e_b + k * np.abs(s) * lam,
              np.abs(f_b) + (lam * (ag + k))[:, None],
              (ad[:, :, None] * ad[:, None, :] * (ag + k * lam / r)[:, None, None]
               + lam[:, None, None] * (ad[:, :, None] + ad[:, None, :]) * ag[:, None, None]))
    return (float(e_b.sum()), forces, virial), scales


def _rounding_bounds(positions, bonds, scales):
    """Bounds [J, N, J] on |kernel - reference| from rounding alone, term by term.

    Each path rounds the components of d_b by <= 2 eps lam_b, lam_b = r_b + max|x| + max L (a
    difference of coordinates, then the minimum-image shift), hence r_b and s_b = r_b - r0_b
    by <= 4 eps lam_b, and g_b = -chi w_b s_b / r_b by <= 4 eps chi w_b lam_b / r_b +
    3 eps |g_b|. So a bond's energy e_b errs by <= 8 eps (e_b + chi w_b |s_b| lam_b), a force
    component g d by <= 8 eps (|g d| + lam (|g| + chi w)), a virial term g d_a d_c by
    <= 8 eps (|d_a d_c| (|g| + chi w lam / r) + lam (|d_a| + |d_c|) |g|) (``scales``). A sum
    of n terms in any order adds <= n eps sum |term| (the kernel sums serially, NumPy
    pairwise). Both paths err: factor 2.
    """
    e_s, f_s, w_s = scales
    m = len(bonds)
    per_particle = np.zeros_like(positions)
    np.add.at(per_particle, bonds[:, 0], f_s)
    np.add.at(per_particle, bonds[:, 1], f_s)
    n_at = np.bincount(bonds.reshape(-1), minlength=len(positions))[:, None]
    return (2 * (8 + m) * EPS * float(e_s.sum()), 2 * (8 + n_at) * EPS * per_particle,
            2 * (8 + m) * EPS * w_s.sum(axis=0))


def _stretched_network(kind="fcc", stretch=1.5, noise=0.1, seed=0, **kw):
    """Network strained well into the nonlinear range: L_z * stretch at constant volume, plus
    random displacements (noise sigma)."""
    s = _structure(kind, **kw)
    bonds, rest = springs.bond_network(s)
    box = stretched_box(s.box, stretch)
    rng = np.random.default_rng(seed)
    pos = s.positions * box / s.box + noise * SIGMA * rng.normal(size=s.positions.shape)
    return pos, box, bonds, rest


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("kind,kw", [("fcc", {"ell": 1.3}), ("random", {"seed": 4})])
def test_hookean_network_is_the_formula(kind, kw, weighted):
    pos, box, bonds, rest = _stretched_network(kind, **kw)
    chi = 2.7e-3
    weights = (np.random.default_rng(3).uniform(0.2, 3.0, len(bonds)) if weighted else None)
    (energy, forces, virial), scales = _hookean_from_the_formula(pos, box, bonds, rest, chi,
                                                                 weights)
    tol_e, tol_f, tol_w = _rounding_bounds(pos, bonds, scales)
    # the bounds are rounding-sized (measured 2e-12 to 3e-11 of the quantities; the kernel's
    # errors 1e-7 to 2e-4 of the bounds): a relative change of 1e-10 in any term would show
    assert tol_e < 1e-10 * energy and np.all(tol_f < 1e-10 * np.abs(forces).max())
    assert np.all(tol_w < 1e-10 * np.abs(virial).max())
    for law_kw in ({}, {"law": "hookean"}, {"law": "hookean", "max_extension": math.inf}):
        efv = springs.springs(pos, box, bonds, rest, chi=chi, weights=weights, **law_kw)
        assert abs(efv.energy - energy) <= tol_e
        assert np.all(np.abs(efv.forces - forces) <= tol_f)
        assert np.all(np.abs(efv.virial - virial) <= tol_w)
    # unit weights are no weights: the loop multiplies chi by 1.0 (springs' docstring)
    plain = springs.springs(pos, box, bonds, rest, chi=chi)
    ones = springs.springs(pos, box, bonds, rest, chi=chi, weights=np.ones(len(bonds)))
    assert ones.energy == plain.energy
    assert np.array_equal(ones.forces, plain.forces) and np.array_equal(ones.virial, plain.virial)


def _law_kw(law, lam):
    return {"law": law, "max_extension": None if law == "hookean" else lam}


@pytest.mark.parametrize("law,lam", [("hookean", None), ("fene", 4.0), ("fene", 1.35),
                                     ("langevin", 4.0), ("langevin", 1.35)])
def test_network_forces_are_minus_gradient(law, lam):
    pos, box, bonds, rest = _stretched_network()
    chi = 2.5e-3
    kw = _law_kw(law, lam)
    efv = springs.springs(pos, box, bonds, rest, chi=chi, **kw)
    d = minimum_image(pos[bonds[:, 0]] - pos[bonds[:, 1]], box)
    stretch = np.linalg.norm(d, axis=1) / rest
    assert stretch.max() > 1.25 and stretch.min() < 0.8     # well into the nonlinear range
    h = 1e-5 * SIGMA
    for i in (0, 7, 31):
        for a in range(3):
            p, m = pos.copy(), pos.copy()
            p[i, a] += h
            m[i, a] -= h
            fd = -(springs.springs(p, box, bonds, rest, chi=chi, **kw).energy
                   - springs.springs(m, box, bonds, rest, chi=chi, **kw).energy) / (2 * h)
            assert_allclose(efv.forces[i, a], fd, rtol=1e-6, atol=1e-8 * np.abs(efv.forces).max())
    assert_allclose(efv.forces.sum(axis=0), 0.0, atol=1e-12 * np.abs(efv.forces).max())
    # the energy is the sum of the pair energies
    e, _, _ = sl.pair_energy_force(np.linalg.norm(d, axis=1), rest, chi=chi, **kw)
    assert_allclose(efv.energy, e.sum(), rtol=1e-13)


@pytest.mark.parametrize("law,lam", [("fene", 4.0), ("fene", 1.35), ("langevin", 4.0),
                                     ("langevin", 1.35)])
def test_network_virial_is_minus_strain_derivative(law, lam):
    pos, box, bonds, rest = _stretched_network(seed=1)
    kw = _law_kw(law, lam)
    efv = springs.springs(pos, box, bonds, rest, chi=1.0, **kw)
    h = 1e-6

    def energy_scaled(f):
        return springs.springs(pos * f, box * f, bonds, rest, chi=1.0, **kw).energy

    for a in range(3):
        fp, fm = np.ones(3), np.ones(3)
        fp[a] += h
        fm[a] -= h
        fd = -(energy_scaled(fp) - energy_scaled(fm)) / (2 * h)
        assert_allclose(efv.virial[a, a], fd, rtol=1e-6, atol=1e-9 * np.abs(efv.virial).max())
    lam_box = lambda s: np.array([s ** -0.5, s ** -0.5, s])
    fd = -(energy_scaled(lam_box(1 + h)) - energy_scaled(lam_box(1 - h))) / (2 * h)
    w = efv.virial
    assert_allclose(w[2, 2] - 0.5 * (w[0, 0] + w[1, 1]), fd, rtol=1e-6)
    assert_allclose(w, w.T, rtol=1e-14, atol=1e-14 * np.abs(w).max())


@pytest.mark.parametrize("law", LAWS)
def test_start_is_stress_free_for_every_law(law):
    s = _structure("bcc", delta=0.6, seed=2)
    bonds, rest = springs.bond_network(s)
    efv = springs.springs(s.positions, s.box, bonds, rest, chi=1.0, law=law)
    assert_allclose(efv.energy, 0.0, atol=bonds.shape[0] * (1e-14 * SIGMA) ** 2)
    assert_allclose(efv.forces, 0.0, atol=1e-13 * SIGMA)
    assert_allclose(efv.virial, 0.0, atol=bonds.shape[0] * 1e-13 * SIGMA ** 2)


@pytest.mark.parametrize("law", NONLINEAR)
def test_overstretched_bond_is_refused(law):
    # two particles, one bond of rest length 1 um in a large box
    box = np.full(3, 20e-6)
    bonds = np.array([[0, 1]])
    rest = np.array([1e-6])
    lam = 4.0
    below = np.array([[1e-6, 1e-6, 1e-6], [1e-6, 1e-6, 1e-6 + lam * 1e-6 * (1 - 1e-9)]])
    efv = springs.springs(below, box, bonds, rest, chi=1.0, law=law, max_extension=lam)
    assert np.isfinite(efv.energy) and np.all(np.isfinite(efv.forces))
    for length in (lam * 1e-6, 1.2 * lam * 1e-6):
        pos = np.array([[1e-6, 1e-6, 1e-6], [1e-6, 1e-6, 1e-6 + length]])
        with pytest.raises(sl.BondOverstretched,
                           match=rf"bond 0 \(particles 0-1\) has length {length:.6e} m >= its "
                                 rf"maximum extension 4\.000000e-06 m: a {law} chain") as info:
            springs.springs(pos, box, bonds, rest, chi=1.0, law=law, max_extension=lam)
        exc = info.value
        assert isinstance(exc, ValueError)
        assert (exc.bond, exc.particles, exc.law) == (0, (0, 1), law)
        assert_allclose((exc.length, exc.max_length), (length, 4e-6), rtol=1e-12)
        back = pickle.loads(pickle.dumps(exc))
        assert str(back) == str(exc) and back.bond == 0
    # Hookean springs have no limit
    assert np.isfinite(springs.springs(pos, box, bonds, rest, chi=1.0).energy)


def test_overstretched_names_the_right_bond_in_a_network():
    pos, box, bonds, rest = _stretched_network(stretch=1.0, noise=0.0)
    m = 5
    i, j = bonds[m]
    pos = pos.copy()
    d = minimum_image(pos[j] - pos[i], box)
    pos[j] = pos[i] + d / np.linalg.norm(d) * 1.7 * rest[m]     # beyond max_extension 1.35
    with pytest.raises(sl.BondOverstretched) as info:
        springs.springs(pos, box, bonds, rest, chi=1.0, law="fene", max_extension=1.35)
    # the first bond of the list at or beyond 1.35 of its rest length is reported
    length = np.linalg.norm(minimum_image(pos[bonds[:, 0]] - pos[bonds[:, 1]], box), axis=1)
    first = int(np.flatnonzero(length >= 1.35 * rest)[0])
    assert info.value.bond == first and j in info.value.particles
    assert info.value.particles == tuple(bonds[first])
    assert_allclose(info.value.length, length[first], rtol=1e-14)


def test_law_validation():
    pos, box, bonds, rest = _stretched_network()
    with pytest.raises(ValueError, match="unknown spring law 'gauss': allowed are hookean, "
                                         "fene, langevin"):
        springs.springs(pos, box, bonds, rest, chi=1.0, law="gauss")
    with pytest.raises(ValueError, match="max_extension applies to the fene and langevin laws"):
        springs.springs(pos, box, bonds, rest, chi=1.0, max_extension=3.0)
    for bad in (1.0, 0.5, math.nan, math.inf, -2.0):
        with pytest.raises(ValueError, match="must be a finite number > 1"):
            springs.springs(pos, box, bonds, rest, chi=1.0, law="fene", max_extension=bad)
    assert sl.resolve_max_extension("langevin") == sl.DEFAULT_MAX_EXTENSION == 4.0
    assert sl.resolve_max_extension("hookean") == math.inf


def test_max_extension_changes_the_result():
    pos, box, bonds, rest = _stretched_network()
    for law in NONLINEAR:
        e = [springs.springs(pos, box, bonds, rest, chi=1.0, law=law, max_extension=lam).energy
             for lam in (1.35, 4.0, None)]
        assert e[0] > 1.05 * e[1] and e[2] == e[1]


def test_max_bond_stiffness():
    pos, box, bonds, rest = _stretched_network()
    d = minimum_image(pos[bonds[:, 0]] - pos[bonds[:, 1]], box)
    r = np.linalg.norm(d, axis=1)
    for law, lam in (("hookean", None), ("fene", 1.35), ("langevin", 1.35)):
        _, f, k = sl.pair_energy_force(r, rest, chi=2.0, **_law_kw(law, lam))
        expected = max(np.max(np.abs(k)), np.max(np.abs(f) / r))
        got = springs.max_bond_stiffness(pos, box, bonds, rest, chi=2.0, **_law_kw(law, lam))
        assert_allclose(got, expected, rtol=1e-14)
        if law != "hookean":
            assert got > 3.0 * 2.0            # much stiffer than chi near the contour length
    s = _structure("bcc")
    b, rs = springs.bond_network(s)
    for law in LAWS:
        assert_allclose(springs.max_bond_stiffness(s.positions, s.box, b, rs, chi=2.0, law=law),
                        2.0, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# Small-strain modulus, linear response and the model


def _affine_fd_modulus(s, bonds, rest, chi, eps, **kw):
    es = []
    for e in (-eps, 0.0, eps):
        box = springs.uniaxial_box(s.box, e)
        es.append(springs.springs(s.positions * box / s.box, box, bonds, rest, chi=chi,
                                  **kw).energy)
    return (es[0] + es[2] - 2 * es[1]) / (np.prod(s.box) * eps ** 2)


@pytest.mark.parametrize("kind,kw", [("sc", {}), ("bcc", {}), ("fcc", {"ell": 1.4}),
                                     ("bcc", {"ell": 0.7})])
@pytest.mark.parametrize("law", LAWS)
def test_lattice_modulus_is_the_calibrated_one_for_every_law(kind, kw, law):
    s = _structure(kind, **kw)
    bonds, rest = springs.bond_network(s)
    target = theory.composite_modulus(Y=300.0, eta=ETA)
    chi, y_md = springs.calibrate_chi(s, bonds, rest, Y_target=target)
    lk = _law_kw(law, 2.0)
    y = {eps: _affine_fd_modulus(s, bonds, rest, chi, eps, **lk) for eps in (1e-3, 5e-4)}
    # second difference: O(eps^2) anharmonic error (a quartic term: ratio 4 between the two)
    assert_allclose(y[5e-4], y_md, rtol=1e-6)
    assert abs(y[5e-4] / y_md - 1) <= abs(y[1e-3] / y_md - 1) + 1e-9


@pytest.mark.parametrize("law", LAWS)
def test_relaxed_modulus_is_the_calibrated_one_for_every_law(law):
    s = _structure("random", n_particles=100, seed=7)
    bonds, rest = springs.bond_network(s)
    chi, y_md = springs.calibrate_chi(s, bonds, rest, Y_target=1e4)
    y = springs.relaxed_modulus(s.positions, s.box, bonds, rest, chi=chi, strain=1e-3,
                                **_law_kw(law, 2.0))
    assert_allclose(y, y_md, rtol=2e-4)


def _model(s, *, E, law="hookean", lam=None, Y=300.0, boundary="vacuum-box-center", **kw):
    return ff.build_model(s, E=E, Y=Y, eps_p=100.0, eps_m=2.0, boundary=boundary,
                          spring_law=law, max_extension=lam, **kw)


def test_build_model_stores_the_law_and_evaluate_uses_it():
    s = _structure("bcc")
    m0 = ff.build_model(s, E=50e6, Y=300.0, eps_p=100.0, eps_m=2.0, boundary="tinfoil")
    assert m0.spring_law == "hookean" and m0.max_extension == math.inf
    models = {law: _model(s, E=50e6, law=law) for law in LAWS}
    assert models["fene"].max_extension == models["langevin"].max_extension == 4.0
    assert _model(s, E=50e6, law="fene", lam=2.5).max_extension == 2.5
    box = stretched_box(s.box, 1.2)
    x = s.positions * box / s.box
    u = {}
    for law, m in models.items():
        assert (m.chi, m.Y_MD) == (m0.chi, m0.Y_MD)
        params = ff.EwaldTuner(m).params(box)
        ev = ff.evaluate(m, x, box, params)
        sp = springs.springs(x, box, m.bonds, m.rest, chi=m.chi, **_law_kw(law, 4.0))
        assert ev.U_spring == sp.energy and np.array_equal(ev.W_spring, sp.virial)
        u[law] = ev.U_spring
    assert u["fene"] > u["langevin"] > 0 and abs(u["langevin"] / u["hookean"] - 1) > 1e-3
    with pytest.raises(ValueError, match="unknown spring law 'feen'"):
        _model(s, E=0.0, law="feen")
    with pytest.raises(ValueError, match="max_extension applies to the fene and langevin"):
        _model(s, E=0.0, law="hookean", lam=3.0)


@pytest.mark.parametrize("kind,kw", [("bcc", {"delta": 0.5, "seed": 3}), ("random", {"seed": 2})])
def test_linear_strain_is_the_same_for_every_law(kind, kw):
    s = _structure(kind, **kw)
    res = {law: linear.linear_strain(_model(s, E=20e6, law=law, boundary="tinfoil",
                                            lam=None if law == "hookean" else 1.5))
           for law in LAWS}
    ref = res["hookean"]
    assert ref.status == "converged" and ref.strain != 0.0
    for law in NONLINEAR:
        r = res[law]
        assert_allclose([r.strain, r.strain_frozen, r.strain_relaxation, r.Y_relaxed],
                        [ref.strain, ref.strain_frozen, ref.strain_relaxation, ref.Y_relaxed],
                        rtol=1e-12)
        assert_allclose(r.displacements, ref.displacements, rtol=0,
                        atol=1e-12 * np.abs(ref.displacements).max())


def test_quasistatic_strain_departs_from_hookean_in_proportion_to_the_strain():
    # Perfect BCC (balanced by symmetry: no relaxation), vacuum-box-center: it elongates. The
    # laws differ from Hookean at third order in the bond stretch, so the relative strain
    # difference is first order in the strain: |S_law / S_hooke - 1| = c |S| with c of order 1
    # (measured 0.1), the same c at two fields whose strains differ 37-fold.
    s = _structure("bcc")
    out = {}
    for E in (10e6, 60e6):
        for law in LAWS:
            r = solvers.solve_strain(_model(s, E=E, law=law), method="quasistatic",
                                     strain_tol=1e-10)
            assert r.status == "converged", r.message
            out[E, law] = r.strain
    assert 1e-4 < out[10e6, "hookean"] < 1e-3 < 5e-3 < out[60e6, "hookean"] < 1e-2
    for law in NONLINEAR:
        c = {E: (out[E, law] / out[E, "hookean"] - 1) / out[E, "hookean"] for E in (10e6, 60e6)}
        assert -1.0 < c[10e6] < -0.01                   # smaller elongation: stiffer chains
        assert_allclose(c[60e6], c[10e6], rtol=0.2)
