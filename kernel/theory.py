"""Closed forms of the paper (SI units), with the paper's symbols.

Equations: 12 (F_d), 15/17 (via ``kernel.dipoles``), 21-23 (V_ij, coupling Gamma), 25-29 (Maxwell
pressure and strain, open circuit and constant voltage), 30 (Maxwell-Garnett eps~, solved as
written), 31 (Einstein mixing Y~), 36 (f_d), 38 (Y_MD from an energy density), 42 (chi guess),
47 (Maxwell strain coefficient), 48-52 (angular averages of the shell force), 53 (chain-chain
energy), A1-A5 (clamping stability psi, A, E_c) and 55 (polarisation-driven strain).

Where a printed number does not follow from the printed equation, the function computes the
equation and the docstring says what is printed (tests/test_theory.py checks both).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import k0

from .constants import EPS0, KB
from .dipoles import clausius_mossotti, dipole_moment, prefactor

K1_EINSTEIN = 2.5
K2_EINSTEIN = 14.1


def _pos(name, value):
    if not (np.all(np.isfinite(value)) and np.all(np.asarray(value) > 0)):
        raise ValueError(f"{name} must be > 0, got {value!r}")


def _eta(eta):
    if not (np.all(np.isfinite(eta)) and np.all(np.asarray(eta) >= 0) and np.all(np.asarray(eta) < 1)):
        raise ValueError(f"eta must be a volume fraction in [0, 1), got {eta!r}")


# ---------------------------------------------------------------------------------------------
# Section 2.1-2.2: dipoles and their free energy

def dipole_moment_general(E, *, sigma, eps_p, eps_m, alpha_p_z=1.0 / 3.0, alpha_m_z=1.0):
    """Eqn 10: bare dipole of an inclusion with general depolarisation factors.

    mu_p^0 = V_p (eps_p - eps_m) / (eps_m + (eps_p - eps_m) alpha_p^z)
    * eps0 eps_m E / (1 + (eps_m - 1) alpha_m^z).

    Parameters
    ----------
    E : float
        Applied field [V/m].
    sigma : float
        Inclusion diameter [m].
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1].
    alpha_p_z : float, optional
        Depolarisation factor of the inclusion along z [1] (1/3 for a sphere).
    alpha_m_z : float, optional
        Depolarisation factor of the host along z [1] (1 for a slab).

    Returns
    -------
    float
        mu_p^0 [C m].
    """
    v_p = math.pi * sigma ** 3 / 6.0
    return (v_p * (eps_p - eps_m) / (eps_m + (eps_p - eps_m) * alpha_p_z)
            * EPS0 * eps_m * E / (1.0 + (eps_m - 1.0) * alpha_m_z))


def polarisation_free_energy(E, *, sigma, eps_p, eps_m, alpha_p_z=1.0 / 3.0, alpha_m_z=1.0):
    """Eqn 12: F_d = -int_0^E mu_p^0 dE' = -mu_p^0(E) E / 2 for one inclusion.

    Parameters
    ----------
    E : float
        Applied field [V/m].
    sigma : float
        Inclusion diameter [m].
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1].
    alpha_p_z : float, optional
        Depolarisation factor of the inclusion along z [1] (1/3 for a sphere).
    alpha_m_z : float, optional
        Depolarisation factor of the host along z [1] (1 for a slab).

    Returns
    -------
    float
        F_d [J].
    """
    return -0.5 * dipole_moment_general(E, sigma=sigma, eps_p=eps_p, eps_m=eps_m,
                                        alpha_p_z=alpha_p_z, alpha_m_z=alpha_m_z) * E


def pair_energy(r, theta, *, mu_i, mu_j, eps_m):
    """Eqn 21: V_ij = mu_i mu_j (1 - 3 cos^2 theta) / (4 pi eps0 eps_m r^3).

    Parameters
    ----------
    r : float or array_like
        Pair distance [m].
    theta : float or array_like
        Angle between r_ij and z [rad].
    mu_i, mu_j : float
        z-dipoles [C m].
    eps_m : float
        Matrix relative permittivity [1].

    Returns
    -------
    float or ndarray
        V_ij [J].
    """
    return mu_i * mu_j * (1.0 - 3.0 * np.cos(theta) ** 2) * prefactor(eps_m) / r ** 3


def wigner_seitz_radius(*, eta, sigma):
    """r_p = (3 / (4 pi rho_p))^(1/3), rho_p = eta / V_p (eqn 22's 'nearest-neighbour distance').

    Parameters
    ----------
    eta : float
        Volume fraction [1], > 0.
    sigma : float
        Particle diameter [m], > 0.

    Returns
    -------
    float
        r_p [m].

    Raises
    ------
    ValueError
        Unless eta > 0 and sigma > 0.
    """
    _pos("eta", eta)
    _pos("sigma", sigma)
    rho = eta / (math.pi * sigma ** 3 / 6.0)
    return (3.0 / (4.0 * math.pi * rho)) ** (1.0 / 3.0)


def coupling_lattice(*, mu, eps_m, r_p, temperature, theta=0.0):
    """Eqn 22: coupling Gamma = |V_ij(r_p)| / (k_B T).

    Parameters
    ----------
    mu : float
        Dipole [C m].
    eps_m : float
        Matrix relative permittivity [1].
    r_p : float
        Pair distance [m].
    temperature : float
        Temperature [K], > 0.
    theta : float, optional
        Pair angle to z [rad] (default 0, head to tail).

    Returns
    -------
    float
        Gamma [1].

    Raises
    ------
    ValueError
        Unless temperature > 0.
    """
    _pos("temperature", temperature)
    return abs(pair_energy(r_p, theta, mu_i=mu, mu_j=mu, eps_m=eps_m)) / (KB * temperature)


def coupling_random(*, mu, eps_m, r_p, temperature):
    """Eqn 23 as printed: Gamma = mu^2 / (8 pi eps0 eps_m k_B T r_p^3).

    The printed value takes <|1 - 3 cos^2 theta|> = 1/2; the uniform average over the sphere is
    4 / (3 sqrt 3) = 0.770 (see ``mean_abs_angular_factor``), so eqn 23 is 0.65 of that average.

    Parameters
    ----------
    mu : float
        Dipole [C m].
    eps_m : float
        Matrix relative permittivity [1].
    r_p : float
        Wigner-Seitz radius [m].
    temperature : float
        Temperature [K], > 0.

    Returns
    -------
    float
        Gamma [1].

    Raises
    ------
    ValueError
        Unless temperature > 0.
    """
    _pos("temperature", temperature)
    return mu ** 2 / (8.0 * math.pi * EPS0 * eps_m * KB * temperature * r_p ** 3)


def dipolar_coupling(*, E, eta, eps_p, eps_m, Y, sigma=200e-9):
    """The coupling of the electro-elastic balance: the dipolar stress scale over the modulus.

        g = rho^2 mu^2 / (4 pi eps0 eps_m Y) = (9 / (4 pi)) eps0 beta^2 eta^2 E^2 / (eps_m Y)  [1],

    with rho = eta / V_p the number density and mu = 4 pi eps0 R^3 beta E the bare dipole of
    eqn 15 (slab host). Dipolar forces scale as mu^2 / (eps0 eps_m sigma^4) and spring forces as
    Y sigma (chi ~ Y sigma), with every length in units of sigma, so at a given structure (eta,
    lattice, ell, delta) the temperature-zero balance, strain included, depends on the
    materials and the field only through g (sigma cancels; it is a keyword for the check).

    Parameters
    ----------
    E : float
        Applied field [V/m].
    eta : float
        Volume fraction [1], 0 <= eta < 1.
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1].
    Y : float
        Young's modulus of the host [Pa], > 0.
    sigma : float, optional
        Particle diameter [m] (default 200 nm; g does not depend on it).

    Returns
    -------
    float
        g [1] (0 at E = 0 or eps_p = eps_m).

    Raises
    ------
    ValueError
        For Y <= 0 or eta outside [0, 1).
    """
    _pos("Y", Y)
    _eta(eta)
    rho = eta / (math.pi * sigma ** 3 / 6.0)
    mu = dipole_moment(E, sigma=sigma, eps_p=eps_p, eps_m=eps_m)
    return rho ** 2 * mu ** 2 * prefactor(eps_m) / Y


def mean_abs_angular_factor():
    """<|1 - 3 cos^2 theta|> over the unit sphere = 4 / (3 sqrt 3).

    Returns
    -------
    float
        0.7698 [1].
    """
    return 4.0 / (3.0 * math.sqrt(3.0))


# ---------------------------------------------------------------------------------------------
# Section 2.3: Maxwell pressure, mixing rules

def maxwell_pressure(E, *, eps_m):
    """Eqn 25: Maxwell pressure p = eps0 E^2 (1 - 1/eps_m) (open circuit).

    Parameters
    ----------
    E : float
        Applied field [V/m].
    eps_m : float
        Matrix relative permittivity [1].

    Returns
    -------
    float
        p [Pa].
    """
    return EPS0 * E ** 2 * (1.0 - 1.0 / eps_m)


def maxwell_strain(E, *, eps_m, Y):
    """Eqn 26: Sigma_M = -p / Y = -eps0 E^2 (1 - 1/eps_m) / Y (contraction).

    Parameters
    ----------
    E : float
        Applied field [V/m].
    eps_m : float
        Matrix relative permittivity [1].
    Y : float
        Modulus [Pa].

    Returns
    -------
    float
        Sigma_M [1], negative.
    """
    return -maxwell_pressure(E, eps_m=eps_m) / Y


def maxwell_pressure_voltage(E, *, eps_m):
    """Eqn 27: p^(V) = eps0 eps_m E_m^2 with E_m = E / eps_m, i.e. eps0 E^2 / eps_m (constant voltage).

    Parameters
    ----------
    E : float
        Applied field [V/m].
    eps_m : float
        Matrix relative permittivity [1].

    Returns
    -------
    float
        p^(V) [Pa].
    """
    return EPS0 * E ** 2 / eps_m


def maxwell_strain_voltage(E, *, eps_m, Y):
    """Eqn 28: Sigma_M^(V) = -p^(V) / Y = -eps0 E^2 / (eps_m Y).

    The paper prints the right-hand side without the minus sign; -p/Y (its own first equality,
    and eqn 29's positive ratio with eqn 26) fixes it negative.

    Parameters
    ----------
    E : float
        Applied field [V/m].
    eps_m : float
        Matrix relative permittivity [1].
    Y : float
        Modulus [Pa].

    Returns
    -------
    float
        Sigma_M^(V) [1], negative.
    """
    return -maxwell_pressure_voltage(E, eps_m=eps_m) / Y


def maxwell_strain_ratio(*, eps_m):
    """Eqn 29: Sigma_M / Sigma_M^(V) = eps_m - 1.

    Parameters
    ----------
    eps_m : float
        Matrix relative permittivity [1].

    Returns
    -------
    float
        The ratio [1].
    """
    return eps_m - 1.0


def effective_permittivity(*, eps_p, eps_m, eta):
    """Eqn 30 solved as written (implicit Maxwell-Garnett) for eps~.

    eps~ = eps_m (2 eps_m + eps_p - 2 eta (eps~ - eps_p)) / (2 eps_m + eps_p + eta (eps~ - eps_p))
    is the quadratic  eta x^2 + (2 eps_m + eps_p + 2 eta eps_m - eta eps_p) x
    - eps_m (2 eps_m + eps_p + 2 eta eps_p) = 0;  the root that tends to eps_m at eta = 0.

    Parameters
    ----------
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1].
    eta : float
        Volume fraction [1], 0 <= eta < 1.

    Returns
    -------
    float
        eps~ [1].

    Raises
    ------
    ValueError
        For eta outside [0, 1).
    """
    _eta(eta)
    b = 2.0 * eps_m + eps_p + 2.0 * eta * eps_m - eta * eps_p
    c = -eps_m * (2.0 * eps_m + eps_p + 2.0 * eta * eps_p)
    if eta == 0:
        return -c / b
    # Stable form of the + root: x = 2 (-c) / (b + sqrt(b^2 - 4 eta c)).
    return 2.0 * (-c) / (b + math.sqrt(b * b - 4.0 * eta * c))


def effective_permittivity_explicit(*, eps_p, eps_m, eta):
    """The usual explicit Maxwell-Garnett rule eps_m (1 + 2 eta beta) / (1 - eta beta), for comparison.

    (Eqn 30 with eps~ replaced by eps_m on the right.)

    Parameters
    ----------
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1].
    eta : float
        Volume fraction [1].

    Returns
    -------
    float
        eps~ [1].
    """
    beta = clausius_mossotti(eps_p=eps_p, eps_m=eps_m)
    return eps_m * (1.0 + 2.0 * eta * beta) / (1.0 - eta * beta)


def composite_modulus(*, Y, eta, k1=K1_EINSTEIN, k2=K2_EINSTEIN):
    """Eqn 31: Einstein mixing Y~ = Y (1 + k1 eta + k2 eta^2).

    Parameters
    ----------
    Y : float
        Host modulus [Pa], > 0.
    eta : float
        Volume fraction [1], 0 <= eta < 1.
    k1, k2 : float, optional
        Mixing coefficients [1] (default 2.5 and 14.1, the paper's).

    Returns
    -------
    float
        Y~ [Pa].

    Raises
    ------
    ValueError
        For Y <= 0 or eta outside [0, 1).
    """
    _pos("Y", Y)
    _eta(eta)
    return Y * (1.0 + k1 * eta + k2 * eta ** 2)


def maxwell_strain_coefficient(*, eps_p, eps_m, Y, eta):
    """Eqn 47: |Sigma_M| / E^2 = eps0 (1 - 1/eps~) / Y~ (eqn 26 with eqns 30-31).

    The paper prints 4.42e-17 for eps_p = 100, eps_m = 2, Y = 0.1 MPa, eta = 0.0083 (its Section 5
    prints eta = 0.083, a typo: see tests/test_theory.py). The strain itself is negative.

    Parameters
    ----------
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1].
    Y : float
        Host modulus [Pa].
    eta : float
        Volume fraction [1].

    Returns
    -------
    float
        |Sigma_M| / E^2 [m^2/V^2].
    """
    eps_t = effective_permittivity(eps_p=eps_p, eps_m=eps_m, eta=eta)
    return EPS0 * (1.0 - 1.0 / eps_t) / composite_modulus(Y=Y, eta=eta)


# ---------------------------------------------------------------------------------------------
# Section 2.4 and 3.1: elastic energy, modulus, spring constant

def elastic_energy_density(l, *, Y):
    """Eqn 36: f_d = (Y / 6) (sum_i l_i^2 - 3).

    Parameters
    ----------
    l : array_like, shape (3,)
        Stretch ratios (l_x, l_y, l_z) [1].
    Y : float
        Modulus [Pa].

    Returns
    -------
    float
        f_d [J/m^3].
    """
    l = np.asarray(l, dtype=float)
    return Y / 6.0 * (np.sum(l ** 2) - 3.0)


def modulus_from_energy_density(K, l):
    """Eqn 38 rearranged: Y_MD = 6 K / (sum_i l_i^2 - 3) (eqn 36 set equal to the network's eqn 37).

    Parameters
    ----------
    K : float
        Energy density measured at the stretch ratios l [J/m^3].
    l : array_like, shape (3,)
        Stretch ratios [1].

    Returns
    -------
    float
        Y_MD [Pa].
    """
    l = np.asarray(l, dtype=float)
    return 6.0 * K / (np.sum(l ** 2) - 3.0)


def spring_constant_guess(*, Y, r0):
    """Eqn 42: chi = Y / (rho_p r0^2) = (4 pi / 3) Y r0.

    Parameters
    ----------
    Y : float
        Modulus [Pa], > 0.
    r0 : float
        Nearest-neighbour distance [m], > 0.

    Returns
    -------
    float
        chi [N/m].

    Raises
    ------
    ValueError
        Unless Y > 0 and r0 > 0.
    """
    _pos("Y", Y)
    _pos("r0", r0)
    return 4.0 * math.pi / 3.0 * Y * r0


# ---------------------------------------------------------------------------------------------
# Section 5.1: shell force averages (eqns 48-52) and chain-chain energy (eqn 53)

def shell_force_z_average():
    """Eqn 49 integrated correctly: int_0^{pi/2} [(1 - 5 cos^2) cos + 2 cos] sin dtheta = 1/4.

    Eqn 48's e_mu is e_z, so its z-component is 2 cos theta, not the printed
    '2 cos theta cos theta'. The paper prints -3/4 (eqn 51): its antiderivative
    [-cos^2/2 + 5 cos^4/4] keeps only the first term; with the printed integrand the value would be
    -1/12. See ``shell_force_z_average_printed``.

    Returns
    -------
    float
        1/4 (units of A, rho = 1).
    """
    return 0.25


def shell_force_z_average_printed():
    """Eqn 51 as printed (integral of (1 - 5 cos^2) cos sin only).

    Returns
    -------
    float
        -3/4 (units of A, rho = 1).
    """
    return -0.75


def shell_force_xy_average():
    """Eqns 50, 52: -int_0^{pi/2} (1 - 5 cos^2) sin^2 dtheta = pi/16 (follows as printed).

    Returns
    -------
    float
        pi/16 (units of A).
    """
    return math.pi / 16.0


def chain_chain_energy(r, z, *, mu, eps_m, r_p, form="asymptotic"):
    """Eqn 53: energy per particle of a dipole chain next to a parallel chain.

    form="asymptotic" (as printed): (2 pi mu^2 / (eps0 eps_m r_p^3)) sqrt(r_p / r)
    exp(-2 pi r / r_p) cos(2 pi z / r_p).
    form="bessel": the leading Fourier term it approximates,
    (4 pi mu^2 / (eps0 eps_m r_p^3)) K0(2 pi r / r_p) cos(2 pi z / r_p)
    [= prefactor * (16 pi^2 mu^2 / r_p^3) K0 cos, from Poisson summation of the chain's pair
    energies; K0(x) ~ sqrt(pi / 2x) e^-x gives the printed form, so eqn 53 follows].

    Parameters
    ----------
    r : float or array_like
        Lateral distance between the chains [m].
    z : float or array_like
        Vertical shift [m].
    mu : float
        Moments along z [C m].
    eps_m : float
        Matrix relative permittivity [1].
    r_p : float
        Spacing along the chain [m].
    form : {"asymptotic", "bessel"}, optional
        Which expression.

    Returns
    -------
    float or ndarray
        Energy per particle [J].

    Raises
    ------
    ValueError
        For an unknown form.
    """
    x = 2.0 * np.pi * np.asarray(r) / r_p
    c = np.cos(2.0 * np.pi * np.asarray(z) / r_p)
    if form == "asymptotic":
        return 2.0 * math.pi * mu ** 2 / (EPS0 * eps_m * r_p ** 3) * np.sqrt(r_p / np.asarray(r)) \
            * np.exp(-x) * c
    if form == "bessel":
        return 4.0 * math.pi * mu ** 2 / (EPS0 * eps_m * r_p ** 3) * k0(x) * c
    raise ValueError(f"unknown form {form!r}: allowed are 'asymptotic', 'bessel'")


# ---------------------------------------------------------------------------------------------
# Appendix A: clamping stability

def stability_psi(r_reduced, *, A, rp_reduced):
    """Eqn A3: psi(r / sigma) = A (r_p* - r*)^2 r*^3, r* = r / sigma, r_p* = r_p / sigma.

    Parameters
    ----------
    r_reduced : float or array_like
        r* [1].
    A : float
        Eqn A4 coefficient [1] (``stability_A``).
    rp_reduced : float
        r_p* [1].

    Returns
    -------
    float or ndarray
        psi [1].
    """
    r = np.asarray(r_reduced, dtype=float)
    return A * (rp_reduced - r) ** 2 * r ** 3


def stability_psi_direct(r, *, E, sigma, eps_p, eps_m, Y, r_p):
    """Eqn A1 evaluated directly: psi = E_elastic / |V_ij(r, theta = 0)|.

    E_elastic of eqn A2 ((1/2) chi (r_p - r)^2, chi from eqn 42 with r0 = r_p) and mu from eqn 15.

    Parameters
    ----------
    r : float or array_like
        Pair distance [m].
    E : float
        Applied field [V/m].
    sigma : float
        Particle diameter [m].
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1].
    Y : float
        Host Young's modulus [Pa].
    r_p : float
        Lattice constant (rest distance of the pair) [m].

    Returns
    -------
    float or ndarray
        psi [1].
    """
    mu = dipole_moment(E, sigma=sigma, eps_p=eps_p, eps_m=eps_m)
    e_el = 0.5 * spring_constant_guess(Y=Y, r0=r_p) * (r_p - np.asarray(r)) ** 2
    return e_el / np.abs(pair_energy(np.asarray(r), 0.0, mu_i=mu, mu_j=mu, eps_m=eps_m))


def stability_A(*, E, sigma, eps_p, eps_m, Y, r_p, form="printed"):
    """Eqn A4 coefficient A of psi = A (r_p* - r*)^2 r*^3.

    form="printed": ((eps_p + 2 eps_m) / (eps_p - eps_m))^2 (2/3) (eps_m / eps0) Y r_p / (E^2 sigma).
    form="derived": what eqns A1-A2 with eqns 15, 21, 42 give: the same with 16/3 in place of 2/3
    (8 times the printed A; the printed value corresponds to mu = sqrt(8) times eqn 15).

    Parameters
    ----------
    E : float
        Applied field [V/m].
    sigma : float
        Particle diameter [m].
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1].
    Y : float
        Host Young's modulus [Pa].
    r_p : float
        Lattice constant (rest distance of the pair) [m].
    form : {"printed", "derived"}, optional
        Which coefficient.

    Returns
    -------
    float
        A [1].

    Raises
    ------
    ValueError
        For an unknown form.
    """
    inv_beta = 1.0 / clausius_mossotti(eps_p=eps_p, eps_m=eps_m)
    factor = {"printed": 2.0 / 3.0, "derived": 16.0 / 3.0}.get(form)
    if factor is None:
        raise ValueError(f"unknown form {form!r}: allowed are 'printed', 'derived'")
    return inv_beta ** 2 * factor * (eps_m / EPS0) * Y * r_p / (E ** 2 * sigma)


def critical_field(*, eps_p, eps_m, Y, rp_reduced, form="printed"):
    """Eqn A5: the clamping field E_c from psi(r = sigma) = 1, i.e. A (r_p* - 1)^2 = 1.

    E_c = (1/beta) (r_p* - 1) sqrt(Y eps_m r_p*) * C with
    form="printed": C = 0.19 MV/m (as printed);
    form="A4": C = sqrt(2 / (3 eps0)) = 0.274 MV/m, what the printed A4 actually gives
    (0.19 MV/m is sqrt(1 / (3 eps0)): A4 with 1/3 instead of 2/3);
    form="derived": C = sqrt(16 / (3 eps0)) = 0.776 MV/m from A1-A2 with eqns 15, 21, 42.
    The paper's E_c ~ 500 MV/m is the printed form with r_p* = 4 (SC, Fig. 11's r_p) and Y = 0.1 MPa.

    Parameters
    ----------
    eps_p, eps_m : float
        Relative permittivities of particle and matrix [1].
    Y : float
        Host modulus [Pa].
    rp_reduced : float
        r_p / sigma [1].
    form : {"printed", "A4", "derived"}, optional
        Which constant C.

    Returns
    -------
    float
        E_c [V/m].

    Raises
    ------
    ValueError
        For an unknown form.
    """
    inv_beta = 1.0 / clausius_mossotti(eps_p=eps_p, eps_m=eps_m)
    consts = {"printed": 0.19e6, "A4": math.sqrt(2.0 / (3.0 * EPS0)),
              "derived": math.sqrt(16.0 / (3.0 * EPS0))}
    if form not in consts:
        raise ValueError(f"unknown form {form!r}: allowed are {', '.join(consts)}")
    return inv_beta * (rp_reduced - 1.0) * math.sqrt(Y * eps_m * rp_reduced) * consts[form]


# ---------------------------------------------------------------------------------------------
# Eqn 55: polarisation-driven strain

def polarization_driven_strain_literal(*, dU_dell):
    """Eqn 55 as printed: Sigma_PD = -dU_el / d ell.

    Parameters
    ----------
    dU_dell : float
        dU_el/d ell, U_el per particle [J].

    Returns
    -------
    float
        -dU_el/d ell [J]: not a strain (the paper plots it on a rescaled axis).
    """
    return -dU_dell


def polarization_driven_strain(*, ell, dU_dell, rho, Y):
    """Eqn 55 in linear-response strain units.

    With L_z = lam L at constant volume the lattice distortion becomes ell lam^(3/2) (c -> lam c,
    a -> a / sqrt(lam)). The energy per volume at strain eps = lam - 1 is
    f(eps) = Y eps^2 / 2 + rho U_el(ell (1 + eps)^(3/2)); f'(eps) = 0 to first order gives
    Sigma_PD = -(3/2) ell rho dU_el/dell / Y. Assumes affine particle motion (exact for Bravais
    lattices) and the dipoles fixed.

    Parameters
    ----------
    ell : float
        Distortion c/a [1].
    dU_dell : float
        dU_el/d ell, U_el per particle [J].
    rho : float
        Number density N / V [1/m^3].
    Y : float
        Network modulus Y_MD [Pa], > 0.

    Returns
    -------
    float
        Sigma_PD [1].

    Raises
    ------
    ValueError
        Unless Y > 0.
    """
    _pos("Y", Y)
    return -1.5 * ell * rho * dU_dell / Y
