"""Tests of kernel.theory: the paper's closed forms against independent derivations, and which of
the paper's printed numbers follow from its own equations."""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad
from scipy.optimize import brentq, minimize_scalar
from scipy.special import k0

from kernel import dipoles, lattice, theory
from kernel.constants import EPS0, KB

SIGMA = 200e-9
PAPER = dict(eps_p=100.0, eps_m=2.0)
Y = 0.1e6


# ---------------------------------------------------------------------------------------------
# Eqns 30, 31, 47: mixing rules and the Maxwell strain coefficient

def test_paper_section5_numbers_follow_from_eta_0_0083():
    # Section 5 prints eta = 0.083, but the printed eps~ = 2.06, Y~ = 0.103 MPa and eqn 47's
    # 4.42e-17 follow (to <= 0.8 %) from eta = 0.0083, the value used everywhere else:
    # eta = 0.0083 gives eps~ = 2.047, Y~ = 0.1022 MPa, coefficient 4.433e-17;
    # eta = 0.083 would give eps~ = 2.51, Y~ = 0.130 MPa, coefficient 4.08e-17. So 0.083 is a typo.
    eps_t = theory.effective_permittivity(eta=0.0083, **PAPER)
    y_t = theory.composite_modulus(Y=Y, eta=0.0083)
    coef = theory.maxwell_strain_coefficient(Y=Y, eta=0.0083, **PAPER)
    assert_allclose(eps_t, 2.06, rtol=1e-2)
    assert_allclose(y_t, 0.103e6, rtol=1e-2)
    assert_allclose(coef, 4.42e-17, rtol=1e-2)
    assert abs(theory.effective_permittivity(eta=0.083, **PAPER) / 2.06 - 1) > 0.2
    assert abs(theory.composite_modulus(Y=Y, eta=0.083) / 0.103e6 - 1) > 0.2
    assert abs(theory.maxwell_strain_coefficient(Y=Y, eta=0.083, **PAPER) / 4.42e-17 - 1) > 0.05
    # The printed 4.42e-17 is exactly eps0 (1 - 1/2.06) / 0.103 MPa (the rounded values).
    assert_allclose(EPS0 * (1 - 1 / 2.06) / 0.103e6, 4.42e-17, rtol=1e-3)
    # Hand evaluation of eqn 31: 1 + 2.5 * 0.0083 + 14.1 * 0.0083^2 = 1.02172135.
    assert_allclose(y_t / Y, 1.02172135, rtol=1e-8)


@pytest.mark.parametrize("eta", [0.0, 1e-3, 0.0083, 0.1, 0.3])
@pytest.mark.parametrize("eps_p,eps_m", [(100.0, 2.0), (5.0, 4.7), (1.0, 3.0)])
def test_maxwell_garnett_solves_eqn_30(eta, eps_p, eps_m):
    x = theory.effective_permittivity(eps_p=eps_p, eps_m=eps_m, eta=eta)
    rhs = eps_m * (2 * eps_m + eps_p - 2 * eta * (x - eps_p)) / (2 * eps_m + eps_p + eta * (x - eps_p))
    assert_allclose(x, rhs, rtol=1e-13)
    assert x > 0
    if eta == 0.0:
        assert_allclose(x, eps_m, rtol=1e-15)
    # Agrees with the explicit Maxwell-Garnett rule to first order in eta.
    ex = theory.effective_permittivity_explicit(eps_p=eps_p, eps_m=eps_m, eta=eta)
    assert abs(x - ex) <= 5 * eps_m * eta ** 2 + 1e-14


def test_maxwell_garnett_no_contrast():
    assert_allclose(theory.effective_permittivity(eps_p=3.0, eps_m=3.0, eta=0.2), 3.0, rtol=1e-14)


# ---------------------------------------------------------------------------------------------
# Eqns 25-29

def test_maxwell_pressure_and_strains():
    E = 100e6
    p = theory.maxwell_pressure(E, eps_m=2.0)
    assert_allclose(p, 8.8541878128e-12 * 1e16 * 0.5, rtol=1e-14)
    assert_allclose(theory.maxwell_strain(E, eps_m=2.0, Y=Y), -p / Y, rtol=1e-15)
    # Constant voltage: p^(V) = eps0 eps_m E_m^2 with E_m = E / eps_m (eqn 27).
    pv = theory.maxwell_pressure_voltage(E, eps_m=4.7)
    assert_allclose(pv, EPS0 * 4.7 * (E / 4.7) ** 2, rtol=1e-14)
    sv = theory.maxwell_strain_voltage(E, eps_m=4.7, Y=Y)
    assert sv < 0     # a contraction, although eqn 28 prints +eps0 E^2 / (eps_m Y)
    # Eqn 29: ratio eps_m - 1; for eps_m = 2 both strains coincide (Section 5.1).
    assert_allclose(theory.maxwell_strain(E, eps_m=4.7, Y=Y) / sv, 3.7, rtol=1e-14)
    assert_allclose(theory.maxwell_strain_ratio(eps_m=4.7), 3.7, rtol=1e-15)
    assert_allclose(theory.maxwell_strain(E, eps_m=2.0, Y=Y),
                    theory.maxwell_strain_voltage(E, eps_m=2.0, Y=Y), rtol=1e-15)


# ---------------------------------------------------------------------------------------------
# Eqns 12, 21-23

def test_polarisation_free_energy_is_field_integral():
    E = 3e7
    kw = dict(sigma=SIGMA, alpha_p_z=1 / 3, alpha_m_z=0.4, **PAPER)
    integral, _ = quad(lambda e: theory.dipole_moment_general(e, **kw), 0, E)
    assert_allclose(theory.polarisation_free_energy(E, **kw), -integral, rtol=1e-12)


def test_coupling_parameters():
    mu = dipoles.dipole_moment(250e6, sigma=SIGMA, **PAPER)
    r_p = theory.wigner_seitz_radius(eta=0.0083, sigma=SIGMA)
    # r_p = (3 / (4 pi rho))^(1/3) with rho = eta / V_p: sigma / (2 eta^(1/3)).
    assert_allclose(r_p, SIGMA / (2 * 0.0083 ** (1 / 3)), rtol=1e-14)
    g22 = theory.coupling_lattice(mu=mu, eps_m=2.0, r_p=r_p, temperature=300.0)
    # Head to tail |V| = 2 mu^2 / (4 pi eps0 eps_m r^3), by hand.
    assert_allclose(g22, 2 * mu ** 2 / (4 * math.pi * EPS0 * 2.0 * r_p ** 3) / (KB * 300.0),
                    rtol=1e-14)
    assert 1.2e4 < g22 < 1.3e4     # Gamma ~ 1.24e4 >> 1 at 250 MV/m, 300 K: strong coupling
    g23 = theory.coupling_random(mu=mu, eps_m=2.0, r_p=r_p, temperature=300.0)
    assert_allclose(g23 / g22, 0.25, rtol=1e-14)
    # Eqn 23 uses <|1 - 3 cos^2|> = 1/2; the uniform spherical average is 4 / (3 sqrt 3) = 0.770.
    avg, _ = quad(lambda t: abs(1 - 3 * math.cos(t) ** 2) * math.sin(t) / 2, 0, math.pi,
                  points=[math.acos(1 / math.sqrt(3)), math.acos(-1 / math.sqrt(3))])
    assert_allclose(theory.mean_abs_angular_factor(), avg, rtol=1e-10)
    assert abs(avg - 0.5) > 0.25
    # Scalings: mu^2 ~ E^2, 1 / r^3, 1 / T.
    mu2 = dipoles.dipole_moment(125e6, sigma=SIGMA, **PAPER)
    assert_allclose(theory.coupling_lattice(mu=mu2, eps_m=2.0, r_p=2 * r_p, temperature=600.0),
                    g22 / 4 / 8 / 2, rtol=1e-14)
    # theta = 90 deg: side by side, |1 - 0| = 1: half the head-to-tail value.
    assert_allclose(theory.coupling_lattice(mu=mu, eps_m=2.0, r_p=r_p, temperature=300.0,
                                            theta=math.pi / 2), g22 / 2, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# Eqns 36, 38, 42

def test_elastic_energy_density_small_strain():
    # Eqn 36 for L_z -> (1+eps) L_z at constant volume: (Y/6)(l^2 + 2/l - 3) ~ Y eps^2 / 2.
    for eps in (1e-3, -1e-3):
        l = np.array([(1 + eps) ** -0.5, (1 + eps) ** -0.5, 1 + eps])
        f = theory.elastic_energy_density(l, Y=Y)
        assert_allclose(f, Y * eps ** 2 / 2, rtol=2e-3)
        assert_allclose(theory.modulus_from_energy_density(f, l), Y, rtol=1e-12)


def test_spring_constant_guess():
    r0 = 7e-7
    rho = 3 / (4 * math.pi * r0 ** 3)     # eqn 42's r0 = (3 / (4 pi rho))^(1/3)
    assert_allclose(theory.spring_constant_guess(Y=Y, r0=r0), Y / (rho * r0 ** 2), rtol=1e-14)


# ---------------------------------------------------------------------------------------------
# Eqns 48-52: shell force averages

def _force_eqn19(theta):
    """Bracket of eqn 19 for unit z-dipoles at unit distance, r_ji = (sin t, 0, cos t):
    (mu.mu) r - 5 (mu.r)^2 r + 2 (mu.r) mu (the 3 / r^5 prefactor dropped, as in A of eqn 49)."""
    r = np.array([math.sin(theta), 0.0, math.cos(theta)])
    mu = np.array([0.0, 0.0, 1.0])
    return (mu @ mu) * r - 5 * (mu @ r) ** 2 * r + 2 * (mu @ r) * mu


def test_shell_force_averages_eqns_49_to_52():
    # z-component of eqn 48/19, weighted sin(theta), upper hemisphere, rho = 1.
    z_avg, _ = quad(lambda t: _force_eqn19(t)[2] * math.sin(t), 0, math.pi / 2)
    xy_avg, _ = quad(lambda t: _force_eqn19(t)[0] * math.sin(t), 0, math.pi / 2)
    # Eqn 50/52: -A int (1 - 5 cos^2) sin^2 = pi/16: the printed value follows. (Eqn 50's leading
    # minus sign is the paper's; the radial x-component integral itself is -pi/16.)
    assert_allclose(xy_avg, -math.pi / 16, rtol=1e-12)
    assert_allclose(theory.shell_force_xy_average(), math.pi / 16, rtol=1e-15)
    # Eqn 49/51: the z-component of eqn 48 is (1 - 5 cos^2) cos + 2 cos (e_mu = e_z), which
    # integrates to +1/4, not the printed -3/4. The printed integrand "2 cos cos" would give
    # -1/12; the printed antiderivative [-cos^2/2 + 5 cos^4/4] drops the second term and gives
    # -3/4. So eqn 51's -3/4 does not follow from eqn 48 (the sign of the z-average flips).
    assert_allclose(z_avg, 0.25, rtol=1e-12)
    assert_allclose(theory.shell_force_z_average(), z_avg, rtol=1e-12)
    printed_integrand, _ = quad(lambda t: ((1 - 5 * math.cos(t) ** 2) * math.cos(t)
                                           + 2 * math.cos(t) ** 2) * math.sin(t), 0, math.pi / 2)
    assert_allclose(printed_integrand, -1 / 12, rtol=1e-12)
    first_term_only, _ = quad(lambda t: (1 - 5 * math.cos(t) ** 2) * math.cos(t) * math.sin(t),
                              0, math.pi / 2)
    assert_allclose(first_term_only, theory.shell_force_z_average_printed(), rtol=1e-12)
    # Over the whole sphere the z-force cancels (the paper's remark below eqn 50).
    full, _ = quad(lambda t: _force_eqn19(t)[2] * math.sin(t), 0, math.pi)
    assert abs(full) < 1e-14


# ---------------------------------------------------------------------------------------------
# Eqn 53: chain-chain energy

def _chain_direct(r, z, d, n_max=20000):
    """Gaussian-form energy of one z-dipole (unit moment) at (r, z) with a chain of unit z-dipoles
    at (0, 0, n d), |n| <= n_max (pair energy (1 - 3 cos^2) / rho^3)."""
    n = np.arange(-n_max, n_max + 1)
    dz = z - n * d
    rho2 = r * r + dz * dz
    return np.sum((1 - 3 * dz * dz / rho2) / rho2 ** 1.5)


def test_chain_chain_energy_against_direct_sum():
    d = 1.0
    mu, eps_m = 1.0, 1.0 / (4 * math.pi * EPS0)    # makes prefactor(eps_m) = 1 per eps0 units
    pref = dipoles.prefactor(eps_m)
    for r, z in ((1.0, 0.0), (1 / math.sqrt(2), 0.5), (0.5, 0.5), (0.8, 0.3)):
        direct = pref * _chain_direct(r, z, d)
        bessel = theory.chain_chain_energy(r, z, mu=mu, eps_m=eps_m, r_p=d, form="bessel")
        asym = theory.chain_chain_energy(r, z, mu=mu, eps_m=eps_m, r_p=d, form="asymptotic")
        # Poisson summation of the chain (hand derivation): Gaussian-form energy
        # sum_m>=1 16 pi^2 m^2 K0(2 pi m r/d) cos(2 pi m z/d) / d^3; seven terms match the direct
        # sum to 1e-6 here.
        terms = [16 * math.pi ** 2 * m * m * k0(2 * math.pi * m * r / d)
                 * math.cos(2 * math.pi * m * z / d) / d ** 3 for m in range(1, 8)]
        assert_allclose(pref * sum(terms), direct, rtol=1e-6)
        # The "bessel" form is the m = 1 term; it misses the m = 2 term (3.4 % at r = d/sqrt 2).
        assert_allclose(bessel, pref * terms[0], rtol=1e-12)
        assert abs(bessel - direct) <= 1.05 * abs(pref * sum(terms[1:])) + 1e-12 * abs(direct)
        # Eqn 53 = the K0 term with K0(x) ~ sqrt(pi / 2x) e^-x: error ~ 1/(8x) (2-4 %).
        assert_allclose(asym, bessel, rtol=0.05)
    # Signs (Section 5.1): SC neighbours (r = r_p, z = 0) repel; BCC (r_p/sqrt 2, r_p/2) and
    # FCC (r_p/2, r_p/2) attract.
    assert theory.chain_chain_energy(1.0, 0.0, mu=1e-23, eps_m=2.0, r_p=1.0) > 0
    assert theory.chain_chain_energy(1 / math.sqrt(2), 0.5, mu=1e-23, eps_m=2.0, r_p=1.0) < 0
    assert theory.chain_chain_energy(0.5, 0.5, mu=1e-23, eps_m=2.0, r_p=1.0) < 0
    assert _chain_direct(1.0, 0.0, 1.0) > 0 and _chain_direct(0.5, 0.5, 1.0) < 0


# ---------------------------------------------------------------------------------------------
# Appendix A

def test_stability_A_printed_is_one_eighth_of_derivation():
    # psi from A1-A2 (chi of eqn 42 with r0 = r_p, mu of eqn 15, V_ij of eqn 21 at theta = 0)
    # equals A (r_p* - r*)^2 r*^3 with A = (1/beta^2)(16/3)(eps_m/eps0) Y r_p/(E^2 sigma):
    # 8 times the printed A4 (2/3). Derivation: psi = (4 pi^2 eps0 eps_m Y r_p/(3 mu^2))
    # (r_p - r)^2 r^3 and mu^2 = (pi/2)^2 eps0^2 sigma^6 beta^2 E^2.
    E, r_p = 250e6, 4 * SIGMA
    r = np.linspace(1.0, 3.9, 7) * SIGMA
    direct = theory.stability_psi_direct(r, E=E, sigma=SIGMA, Y=Y, r_p=r_p, **PAPER)
    a_der = theory.stability_A(E=E, sigma=SIGMA, Y=Y, r_p=r_p, form="derived", **PAPER)
    a_pr = theory.stability_A(E=E, sigma=SIGMA, Y=Y, r_p=r_p, form="printed", **PAPER)
    assert_allclose(direct, theory.stability_psi(r / SIGMA, A=a_der, rp_reduced=4.0), rtol=1e-12)
    assert_allclose(a_der / a_pr, 8.0, rtol=1e-14)


def _crossings(A, rp=4.0):
    r = np.linspace(1.0, rp, 300001)
    s = theory.stability_psi(r, A=A, rp_reduced=rp) - 1.0
    return r[:-1][np.sign(s[:-1]) != np.sign(s[1:])], s


def test_fig11_crossing_structure():
    # psi = A (4 - r)^2 r^3 on sigma <= r <= r_p = 4 sigma. Its maximum is at r = 2.4
    # (d/dr: (4 - r) r^2 (12 - 5 r) = 0) with value 35.39 A, and psi(1) = 9 A. So:
    # psi < 1 everywhere iff A < 1/35.39 = 0.0283; psi(1) = 1 at A = 1/9 = 0.111.
    peak = (4 - 2.4) ** 2 * 2.4 ** 3
    assert_allclose(peak, 35.38944, rtol=1e-6)
    c, s = _crossings(0.015)
    assert len(c) == 0 and np.all(s < 0)                # A = 0.015: no crossing, clamping
    c, s = _crossings(0.028)                             # A = 0.028: just below the tangent
    assert len(c) == 0 and s.max() > -0.01               # ("single-point" within 1 %)
    c, s = _crossings(0.06)
    assert len(c) == 2 and s[0] < 0                      # two crossings, barrier in between
    c, s = _crossings(0.11)
    assert len(c) == 2 and abs(s[0]) < 0.011             # left crossing at r ~ sigma (1/9 = 0.111)
    # A = 0.15: psi > 1 from r = sigma up to a single crossing r_c < r_p; psi -> 0 at r = r_p,
    # so "above 1 for all separations" holds only on [sigma, r_c) (r_c is Fig. 11's filled dot).
    c, s = _crossings(0.15)
    assert len(c) == 1 and s[0] > 0 and 3.0 < c[0] < 4.0


def test_critical_field_A5():
    inv_beta = 104 / 98
    # Printed A5 with r_p* = 4 (SC; Fig. 11's r_p) and Y = 0.1 MPa: 541 MV/m, the paper's
    # "E_c ~ 500 MV/m". (BCC r_p* = 5.02 gives 811, FCC 6.32 gives 1206 MV/m.)
    e_c = theory.critical_field(Y=Y, rp_reduced=4.0, **PAPER)
    assert_allclose(e_c, inv_beta * 3 * math.sqrt(Y * 2 * 4) * 0.19e6, rtol=1e-14)
    assert 450e6 < e_c < 600e6
    # A5 from A4 with psi(sigma) = 1, i.e. A (r_p* - 1)^2 = 1 (A3 at r* = 1): solved numerically.
    r_p = 4.0 * SIGMA

    def eq(E, form):
        return theory.stability_A(E=E, sigma=SIGMA, Y=Y, r_p=r_p, form=form, **PAPER) * 9 - 1

    e_a4 = brentq(eq, 1e6, 1e11, args=("printed",), rtol=1e-14)
    assert_allclose(theory.critical_field(Y=Y, rp_reduced=4.0, form="A4", **PAPER), e_a4,
                    rtol=1e-10)
    # The constant that A4 gives is sqrt(2/(3 eps0)) = 0.274 MV/m, not the printed 0.19 MV/m;
    # 0.19 MV/m is sqrt(1/(3 eps0)) = 0.194 MV/m (A4 with 1/3 instead of 2/3): A5 does not follow.
    assert_allclose(e_a4 / (inv_beta * 3 * math.sqrt(Y * 2 * 4)), math.sqrt(2 / (3 * EPS0)),
                    rtol=1e-10)
    assert_allclose(math.sqrt(1 / (3 * EPS0)), 0.19e6, rtol=0.025)
    # From the first-principles psi (A1-A2 directly), psi(sigma) = 1:
    e_dir = brentq(lambda E: theory.stability_psi_direct(SIGMA, E=E, sigma=SIGMA, Y=Y, r_p=r_p,
                                                         **PAPER) - 1, 1e6, 1e12, rtol=1e-14)
    assert_allclose(theory.critical_field(Y=Y, rp_reduced=4.0, form="derived", **PAPER), e_dir,
                    rtol=1e-10)
    assert 2.0e9 < e_dir < 2.4e9


# ---------------------------------------------------------------------------------------------
# Eqn 55

def test_polarization_driven_strain_is_linear_response():
    # Model electrostatic energy per particle U(ell) = u0 (ell - 1.3)^2 + u1 ell; minimise
    # f(eps) = Y eps^2 / 2 + rho U(ell (1 + eps)^(3/2)) directly and compare with
    # -(3/2) ell rho U'(ell) / Y (small field: u0, u1 small compared with Y / rho).
    rho = 1e18
    u0, u1 = 1e-16, -0.5e-16
    U = lambda l: u0 * (l - 1.3) ** 2 + u1 * l
    dU = lambda l: 2 * u0 * (l - 1.3) + u1
    for ell in (0.7, 1.0, 1.8):
        res = minimize_scalar(lambda e: Y * e * e / 2 + rho * U(ell * (1 + e) ** 1.5),
                              bounds=(-0.1, 0.1), method="bounded", options={"xatol": 1e-14})
        pred = theory.polarization_driven_strain(ell=ell, dU_dell=dU(ell), rho=rho, Y=Y)
        assert 1e-4 < abs(pred) < 1e-2
        assert_allclose(res.x, pred, rtol=2e-2)   # linear response: relative error O(strain)
        assert theory.polarization_driven_strain_literal(dU_dell=dU(ell)) == -dU(ell)


def test_lattice_rho_for_eqn_55():
    # rho = N / V = eta / V_p for every structure (used with eqn 55).
    s = lattice.make_structure("bcc", eta=0.0083, sigma=SIGMA, n_cells=2, ell=1.5)
    assert_allclose(s.n / s.volume, 0.0083 / (math.pi * SIGMA ** 3 / 6), rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# Bad input

def test_bad_input():
    with pytest.raises(ValueError, match=r"eta must be a volume fraction in \[0, 1\)"):
        theory.effective_permittivity(eps_p=10.0, eps_m=2.0, eta=-0.1)
    with pytest.raises(ValueError, match="Y must be > 0"):
        theory.composite_modulus(Y=0.0, eta=0.01)
    with pytest.raises(ValueError, match="unknown form 'x': allowed are printed, A4, derived"):
        theory.critical_field(Y=Y, rp_reduced=4.0, form="x", **PAPER)
    with pytest.raises(ValueError, match="unknown form"):
        theory.chain_chain_energy(1.0, 0.0, mu=1.0, eps_m=2.0, r_p=1.0, form="exact")
    with pytest.raises(ValueError, match="temperature must be > 0"):
        theory.coupling_lattice(mu=1.0, eps_m=2.0, r_p=1.0, temperature=0.0)


def test_dipolar_coupling_is_the_stress_scale_over_the_modulus():
    """g = rho^2 mu^2 / (4 pi eps0 eps_m Y) with mu of eqn 15 equals the closed form
    (9/4pi) eps0 beta^2 eta^2 E^2 / (eps_m Y), independent of sigma, quadratic in E, and 0
    without contrast."""
    E, eta, eps_p, eps_m, Y = 2.5e8, 0.0083, 100.0, 2.0, 1e5
    beta = (eps_p - eps_m) / (eps_p + 2 * eps_m)
    closed = 9 / (4 * math.pi) * EPS0 * beta ** 2 * eta ** 2 * E ** 2 / (eps_m * Y)
    g = theory.dipolar_coupling(E=E, eta=eta, eps_p=eps_p, eps_m=eps_m, Y=Y)
    assert g == pytest.approx(closed, rel=1e-13)
    assert theory.dipolar_coupling(E=E, eta=eta, eps_p=eps_p, eps_m=eps_m, Y=Y,
                                   sigma=1e-6) == pytest.approx(g, rel=1e-13)
    assert theory.dipolar_coupling(E=E / 2, eta=eta, eps_p=eps_p, eps_m=eps_m,
                                   Y=Y / 4) == pytest.approx(g, rel=1e-13)
    assert theory.dipolar_coupling(E=E, eta=eta, eps_p=eps_m, eps_m=eps_m, Y=Y) == 0.0
