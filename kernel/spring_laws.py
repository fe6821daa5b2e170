"""Force laws of one bond of the spring network: Hookean, FENE and inverse-Langevin chains.

The paper (Section 2.4, eqns 32-41) models the host matrix with Gaussian chain statistics,
i.e. Hookean springs, and names the Langevin statistics of freely-jointed chains (FJC) and the
FENE springs that approximate them as the way to large strains (Section 7). Each law here is a
function U(r) of the bond length r [m] with three properties that keep everything built on the
Hookean network exact in the small-strain limit:

    U(r0) = 0,   U'(r0) = 0,   U''(r0) = chi,

r0 the bond's rest length (its length in the starting structure) and chi [N/m] the calibrated
spring constant (``springs.calibrate_chi``). So the start stays stress-free at E = 0, the harmonic
expansion of ``kernel.harmonic`` and ``kernel.linear`` is that of every law, and the small-strain
network modulus equals Y~ (eqn 31) whatever the law.

Laws (x = r / L_c, L_c = max_extension * r0 the contour length, x0 = 1 / max_extension):

- ``hookean``: U = chi (r - r0)^2 / 2 (Gaussian chains; the default).
- ``langevin``: a freely-jointed chain of n Kuhn segments of length b pulled to x has the
  tension f = (kT/b) L^-1(x) and the free energy n kT g(x), g(x) = x beta + ln(beta / sinh beta),
  beta = L^-1(x) (Kuhn and Gruen; dg/dx = beta), with L(beta) = coth(beta) - 1/beta. The bond is
  U = A [g(x) - g(x0) - beta0 (x - x0)], beta0 = L^-1(x0), A = chi L_c^2 L'(beta0): the chain's
  energy minus its tension at the rest length times the stretch. L^-1 is computed exactly (to
  rounding): Newton's method on L(beta) = x inside the bracket 3x <= beta <= 1/(1 - x), started
  from Cohen's Pade approximant x (3 - x^2) / (1 - x^2). Small x: L^-1 = 3x + 9x^3/5 + ...
  (the Gaussian chain); x -> 1: L^-1 = 1/(1 - x) up to exponentially small terms.
- ``fene``: Warner's FENE spring, the classic closed form of the same chain, L^-1(x) ~ 3x/(1-x^2)
  (right at small x, the pole at full extension with 3/2 of the exact residue): w(x) =
  -ln(1 - x^2)/2, U = A [w(x) - w(x0) - w'(x0) (x - x0)], A = chi L_c^2 (1 - x0^2)^2/(1 + x0^2).
  Energy and force diverge at r = L_c. (Not the "expand" FENE -ln(1 - ((r - r0)/D)^2), which is
  symmetric about r0: it diverges in compression as well, which no chain does.)

Why the tilt -U_chain'(r0) (r - r0): a chain whose ends sit at r0 pulls with a tension
f(r0) > 0 (f(r0) = 3 kT r0/(n b^2) Gaussian); in the unstrained elastomer that tension is
balanced by the matrix around it (the incompressibility pressure of rubber elasticity), which the
bead-spring model has no term for. Subtracting the constant force f(r0) along every bond is that
balance, so the start is stress-free as the Hookean model's is. Limits: the balance is a constant
force along each bond, not the isotropic pressure of an incompressible network, so at large strain
the model is a network of tension-free chains rather than a rubber continuum (at small strain the
calibration fixes the modulus either way); in compression the net force f(r) - f(r0) stays finite
(-f(r0) at r -> 0) and is softer than Hookean, in extension it stiffens, and both laws lock at
r = L_c: the stiffening towards full extension that Section 7 expects to reduce large strains.

Default maximum extension, DEFAULT_MAX_EXTENSION = 4 (n = 16 Kuhn segments): a chain of n segments
whose Gaussian end-to-end distance sqrt(n) b is the rest length r0 has the contour length
L_c = n b = sqrt(n) r0. The Gaussian (Hookean) approximation holds up to about one third of the
contour length (the usual textbook bound; there the exact FJC tension L^-1(1/3) = 1.0746 exceeds
the Gaussian 3x by 7.5 %), and the paper states that its Gaussian springs hold up to |Sigma_z| of
30-40 % (Section 7). Putting r = 1.35 r0 at L_c / 3 gives L_c = 4.05 r0, so max_extension = 4:
the most nonlinear chain for which the paper's own statement holds. It is of the size of the
locking stretches fitted to rubber networks (about 5 for natural rubber in the Arruda-Boyce
eight-chain fit of Treloar's data). The spring stands for the network strands between two
inclusions, not one molecule (a single chain spanning r0 ~ 1 um with b ~ 1 nm would have
L_c = r0^2 / b ~ 1000 r0 and never feel its limit): strands in series stretch by the bond's
ratio, so the bond inherits their limiting stretch sqrt(n).

A bond at or beyond L_c has no energy: ``BondOverstretched`` (a ValueError) names it.

Numba layer: ``law_constants(code, max_extension)`` once per call, then ``bond_pair`` per bond
(energy [J] and dU/dr [N]); ``bond_stiffness`` gives d2U/dr2 [N/m].
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from numba import njit

# the vocabulary and default live in kernel.constants (the default is derived above)
from .constants import DEFAULT_MAX_EXTENSION, DEFAULT_SPRING_LAW, SPRING_LAWS

__all__ = ["SPRING_LAWS", "DEFAULT_SPRING_LAW", "DEFAULT_MAX_EXTENSION", "HOOKEAN", "FENE",
           "LANGEVIN", "BondOverstretched", "law_code", "resolve_max_extension", "law_constants",
           "bond_pair", "bond_stiffness", "pair_energy_force", "langevin", "langevin_slope",
           "log_sinhc", "inverse_langevin"]


HOOKEAN, FENE, LANGEVIN = 0, 1, 2
"""Integer codes of SPRING_LAWS for the Numba loops."""


class BondOverstretched(ValueError):
    """A FENE or Langevin bond at or beyond its maximum extension (contour length L_c).

    Parameters
    ----------
    bond : int
        Row of the bond list.
    particles : (int, int)
        The bonded particles (i, j).
    length : float
        The bond's length [m].
    max_length : float
        Its contour length L_c [m].
    law : str
        The spring law.
    """

    def __init__(self, *, bond, particles, length, max_length, law):
        self.bond = int(bond)
        self.particles = (int(particles[0]), int(particles[1]))
        self.length = float(length)
        self.max_length = float(max_length)
        self.law = law
        super().__init__(
            f"bond {self.bond} (particles {self.particles[0]}-{self.particles[1]}) has length "
            f"{self.length:.6e} m >= its maximum extension {self.max_length:.6e} m: a {law} "
            f"chain cannot stretch to its contour length (raise max_extension, or the field "
            f"stretches the network beyond its chains)")

    def __reduce__(self):   # picklable across worker processes (keyword-only constructor)
        return (_rebuild_overstretched, (self.bond, self.particles, self.length,
                                         self.max_length, self.law))


def _rebuild_overstretched(bond, particles, length, max_length, law):
    return BondOverstretched(bond=bond, particles=particles, length=length,
                             max_length=max_length, law=law)


def law_code(law) -> int:
    """Integer code of a spring-law name for the Numba loops.

    Parameters
    ----------
    law : str
        One of ``SPRING_LAWS``.

    Returns
    -------
    int
        Its index in ``SPRING_LAWS`` (HOOKEAN, FENE, LANGEVIN).

    Raises
    ------
    ValueError
        For an unknown name, listing the allowed ones.
    """
    try:
        return SPRING_LAWS.index(law)
    except ValueError:
        raise ValueError(f"unknown spring law {law!r}: allowed are "
                         f"{', '.join(SPRING_LAWS)}") from None


def resolve_max_extension(law, max_extension=None) -> float:
    """Maximum extension L_c / r0 for a law, with its default.

    Parameters
    ----------
    law : str
        One of ``SPRING_LAWS``.
    max_extension : float or None, optional
        L_c / r0 [1]; None: DEFAULT_MAX_EXTENSION for fene and langevin, inf for hookean.

    Returns
    -------
    float
        L_c / r0 [1] (inf for hookean: no limit).

    Raises
    ------
    ValueError
        For an unknown law, a finite value for hookean (it would be ignored), or a value <= 1 or
        not finite (the contour length must exceed the rest length).
    """
    code = law_code(law)
    if code == HOOKEAN:
        if max_extension is not None and max_extension != math.inf:
            raise ValueError(f"max_extension applies to the fene and langevin laws only; "
                             f"hookean springs have none (got max_extension = {max_extension!r})")
        return math.inf
    if max_extension is None:
        return DEFAULT_MAX_EXTENSION
    lam = float(max_extension)
    if not (math.isfinite(lam) and lam > 1.0):
        raise ValueError(f"max_extension (contour length / rest length) must be a finite number "
                         f"> 1, got {max_extension!r}")
    return lam


# ----------------------------------------------------------------------------------------------
# The Langevin function and its inverse

# Taylor coefficients c_n = 2^(2n) B_2n / (2n)! (Bernoulli numbers):
# L(b) = sum c_n b^(2n-1), ln(sinh b / b) = sum c_n b^(2n) / (2n). Used below _SERIES_BELOW, where
# coth b - 1/b cancels; 12 terms leave a truncation error below 2e-17 relative there.
_BERNOULLI = [Fraction(1, 6), Fraction(-1, 30), Fraction(1, 42), Fraction(-1, 30), Fraction(5, 66),
              Fraction(-691, 2730), Fraction(7, 6), Fraction(-3617, 510), Fraction(43867, 798),
              Fraction(-174611, 330), Fraction(854513, 138), Fraction(-236364091, 2730)]
_C = [Fraction(2 ** (2 * n)) * b / math.factorial(2 * n) for n, b in enumerate(_BERNOULLI, 1)]
_C_L = np.array([float(c) for c in _C])                                   # L(b) / b in b^2
_C_SLOPE = np.array([float((2 * n - 1) * c) for n, c in enumerate(_C, 1)])  # L'(b) in b^2
_C_LOG = np.array([float(c / (2 * n)) for n, c in enumerate(_C, 1)])       # ln sinhc / b^2
_SERIES_BELOW = 0.5
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)


@njit(cache=True)
def _horner(coefficients, z):
    s = 0.0
    for k in range(coefficients.shape[0] - 1, -1, -1):
        s = s * z + coefficients[k]
    return s


@njit(cache=True)
def langevin(b):
    """Langevin function L(b) = coth(b) - 1/b (series below 0.5, where the difference cancels).

    Parameters
    ----------
    b : float
        Argument, b >= 0 [1].

    Returns
    -------
    float
        L(b) [1].
    """
    if b < _SERIES_BELOW:
        return _horner(_C_L, b * b) * b
    return 1.0 / math.tanh(b) - 1.0 / b


@njit(cache=True)
def _langevin_minus_one(b):
    # L(b) - 1 without rounding L near 1 (the Newton function at x -> 1)
    if b < _SERIES_BELOW:
        return langevin(b) - 1.0
    return 2.0 / math.expm1(2.0 * b) - 1.0 / b


@njit(cache=True)
def langevin_slope(b):
    """Derivative of the Langevin function, L'(b) = 1/b^2 - 1/sinh(b)^2.

    Parameters
    ----------
    b : float
        Argument, b >= 0 [1].

    Returns
    -------
    float
        L'(b) [1] (1/3 at b = 0).
    """
    if b < _SERIES_BELOW:
        return _horner(_C_SLOPE, b * b)
    sh = math.sinh(b)
    return 1.0 / (b * b) - 1.0 / (sh * sh)


@njit(cache=True)
def log_sinhc(b):
    """ln(sinh(b) / b), whose derivative is L(b) (series, direct, and asymptotic forms).

    Parameters
    ----------
    b : float
        Argument, b >= 0 [1].

    Returns
    -------
    float
        ln(sinh(b) / b) [1].
    """
    if b < _SERIES_BELOW:
        b2 = b * b
        return _horner(_C_LOG, b2) * b2
    if b < 20.0:
        return math.log(math.sinh(b) / b)
    return b - math.log(2.0 * b) + math.log1p(-math.exp(-2.0 * b))


@njit(cache=True)
def inverse_langevin(x):
    """Inverse Langevin function beta = L^-1(x), exact to rounding (module docstring).

    Cohen's Pade approximant as start, then safeguarded Newton steps within the bounds
    3x <= beta <= 1/(1 - x).

    Parameters
    ----------
    x : float
        Relative extension r / L_c [1], 0 <= x < 1.

    Returns
    -------
    float
        beta [1]: 0 for x <= 0, inf for x >= 1.
    """
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return math.inf
    omx = 1.0 - x
    lo = 3.0 * x                     # L(b) <= b/3
    hi = 1.0 / omx                   # L(b) >= 1 - 1/b
    b = x * (3.0 - x * x) / (omx * (1.0 + x))       # Cohen's Pade approximant
    if not (lo <= b <= hi):
        b = 0.5 * (lo + hi)
    near_one = x > 0.5
    for _ in range(200):
        # L(b) - x; near x = 1 as (L(b) - 1) + (1 - x), which keeps its relative precision
        f = _langevin_minus_one(b) + omx if near_one else langevin(b) - x
        if f == 0.0:
            return b
        if f > 0.0:
            hi = b
        else:
            lo = b
        nb = b - f / langevin_slope(b)
        if not (lo < nb < hi):
            nb = 0.5 * (lo + hi)
        if abs(nb - b) <= 4.0 * 2.220446049250313e-16 * nb:
            return nb
        b = nb
    return b


# ----------------------------------------------------------------------------------------------
# Pair functions

@njit(cache=True)
def law_constants(code, max_extension):
    """Constants shared by all bonds of a law (they depend on x0 = 1/max_extension only).

    Parameters
    ----------
    code : int
        Law code (``law_code``).
    max_extension : float
        L_c / r0 [1].

    Returns
    -------
    (float, float)
        fene: (x0, (1 - x0^2)/(1 + x0^2)); langevin: (beta0 = L^-1(x0), L'(beta0));
        hookean: (0, 0).
    """
    if code == FENE:
        x0 = 1.0 / max_extension
        return x0, (1.0 - x0 * x0) / (1.0 + x0 * x0)
    if code == LANGEVIN:
        beta0 = inverse_langevin(1.0 / max_extension)
        return beta0, langevin_slope(beta0)
    return 0.0, 0.0


_C_FENE = np.array([1.0 / (2.0 * k) for k in range(2, 17)])


@njit(cache=True)
def _fene_excess(t):
    # -(log1p(-t) + t) / 2 = sum_{k>=2} t^k / (2k): series for small |t|, where the sum cancels
    if abs(t) < 0.05:
        return _horner(_C_FENE, t) * t * t
    return -0.5 * (math.log1p(-t) + t)


@njit(cache=True)
def bond_pair(code, r, r0, chi, max_extension, c0, c1):
    """Energy and tension of one bond (Numba).

    Parameters
    ----------
    code : int
        Law code (``law_code``).
    r : float
        Bond length [m]; fene and langevin need r < L_c (the caller checks: ``x >= 1`` has no
        energy).
    r0 : float
        Rest length [m].
    chi : float
        Spring constant at the rest length [N/m].
    max_extension : float
        L_c / r0 [1].
    c0, c1 : float
        ``law_constants(code, max_extension)``.

    Returns
    -------
    energy : float
        U [J], zero at the rest length.
    dudr : float
        dU/dr [N].
    """
    if code == HOOKEAN:
        stretch = r - r0
        return 0.5 * chi * stretch * stretch, chi * stretch
    lc = max_extension * r0
    x = r / lc
    dx = (r - r0) / lc
    if code == FENE:
        x0 = c0
        d0 = 1.0 - x0 * x0
        # w'(x) - w'(x0) = dx (1 + x x0) / ((1 - x^2)(1 - x0^2)); A = chi lc^2 d0^2/(1 + x0^2)
        dudr = chi * lc * dx * (1.0 + x * x0) * c1 / ((1.0 - x) * (1.0 + x))
        # w(x) - w(x0) - w'(x0) dx = dx^2 / (2 d0) + excess(t), t = (x^2 - x0^2) / d0
        t = dx * (x + x0) / d0
        u = dx * dx / (2.0 * d0) + _fene_excess(t)
        return chi * lc * lc * d0 * c1 * u, dudr
    beta0 = c0
    beta = inverse_langevin(x)
    return chi * lc * lc * c1 * _langevin_excess(beta, beta0, x), chi * lc * c1 * (beta - beta0)


@njit(cache=True)
def _langevin_excess(beta, beta0, x):
    # g(x) - g(x0) - beta0 (x - x0) = x (beta - beta0) - (ln sinhc beta - ln sinhc beta0)
    #                               = int_beta0^beta (L(beta) - L(s)) ds.
    # Near the rest length the first form cancels to second order (relative error ~ eps/dbeta^2);
    # there the integral by 8-point Gauss-Legendre is exact to rounding (L is analytic within
    # pi of the real axis, so the rule's error is ~ (|dbeta| / 2 pi)^16).
    db = beta - beta0
    if abs(db) < 0.5:
        lb = langevin(beta)
        half = 0.5 * db
        mid = beta0 + half
        s = 0.0
        for k in range(_GL_NODES.shape[0]):
            s += _GL_WEIGHTS[k] * (lb - langevin(mid + half * _GL_NODES[k]))
        return s * half
    return x * db - (log_sinhc(beta) - log_sinhc(beta0))


@njit(cache=True)
def bond_stiffness(code, r, r0, chi, max_extension, c0, c1):
    """Stiffness d2U/dr2 of one bond (Numba); chi at r = r0 for every law.

    Parameters
    ----------
    code : int
        Law code (``law_code``).
    r : float
        Bond length [m]; fene and langevin need r < L_c (the caller checks: ``x >= 1`` has no
        energy).
    r0 : float
        Rest length [m].
    chi : float
        Spring constant at the rest length [N/m].
    max_extension : float
        L_c / r0 [1].
    c0, c1 : float
        ``law_constants(code, max_extension)``.

    Returns
    -------
    float
        d2U/dr2 [N/m].
    """
    if code == HOOKEAN:
        return chi
    x = r / (max_extension * r0)
    if code == FENE:
        x0 = c0
        d = (1.0 - x) * (1.0 + x)
        return chi * (1.0 - x0 * x0) * c1 * (1.0 + x * x) / (d * d)
    return chi * c1 / langevin_slope(inverse_langevin(x))


@njit(cache=True)
def _pair_arrays(code, r, r0, chi, max_extension, energy, dudr, stiffness):
    c0, c1 = law_constants(code, max_extension)
    for m in range(r.shape[0]):
        if code != HOOKEAN and r[m] >= max_extension * r0[m]:
            energy[m] = math.inf
            dudr[m] = math.inf
            stiffness[m] = math.inf
            continue
        e, f = bond_pair(code, r[m], r0[m], chi, max_extension, c0, c1)
        energy[m] = e
        dudr[m] = f
        stiffness[m] = bond_stiffness(code, r[m], r0[m], chi, max_extension, c0, c1)


def pair_energy_force(r, rest, *, chi, law=DEFAULT_SPRING_LAW, max_extension=None):
    """Energy, tension and stiffness of bonds of length r.

    Bonds at or beyond L_c get inf (the system loop ``springs.springs`` raises
    ``BondOverstretched`` instead).

    Parameters
    ----------
    r : array_like
        Bond lengths [m].
    rest : array_like
        Rest lengths [m], broadcast to the shape of r.
    chi : float
        Spring constant at the rest length [N/m].
    law : str, optional
        One of ``SPRING_LAWS`` (default hookean).
    max_extension : float or None, optional
        L_c / r0 [1] (``resolve_max_extension``).

    Returns
    -------
    energy : ndarray
        U [J], shape of r.
    dudr : ndarray
        Tension dU/dr [N].
    stiffness : ndarray
        d2U/dr2 [N/m].

    Raises
    ------
    ValueError
        For an unknown law or a bad max_extension.
    """
    code = law_code(law)
    lam = resolve_max_extension(law, max_extension)
    r = np.asarray(r, dtype=np.float64)
    shape = r.shape
    r1 = np.ascontiguousarray(r.reshape(-1))
    r0 = np.ascontiguousarray(np.broadcast_to(np.asarray(rest, dtype=np.float64), shape)
                              .reshape(-1))
    out = [np.empty_like(r1) for _ in range(3)]
    _pair_arrays(code, r1, r0, float(chi), lam, *out)
    return tuple(o.reshape(shape) for o in out)
