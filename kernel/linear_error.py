"""Error budget of the linear-response strain (``kernel.linear``), per point, from the Ewald
parameters actually used, the displacement field and the CG solves.

The strain is eps = -(W + x_f.F) / (V Y_relaxed): W = dE_dip/d eps of the start (a virial), x_f.F
the relaxation term (x_f = K1^+ f1, F the dipolar forces). Three kinds of error:

1. The cut-off bias of W. The truncated Ewald sums bias the virial systematically (the errors of
   all pairs add up with the same sign: an intensive stress, not a random force error). For
   uncorrelated positions its mean follows from the parameters alone:
   - real space: the pairs beyond r_cut at uniform density (``dipolar.estimates.cutoff_bias``),
     dW_real / V = -(4 pi / 15) rho^2 mu^2 r_c^5 C(r_c);
   - reciprocal space (``reciprocal_bias``): |S(k)|^2 -> sum_i mu_i^2 (the cross terms average
     to zero), so the bias is that of one dipole summed over the particles,
     dW_recip / V = (2 pi / V^2) sum_i mu_i^2 sum_{m != 0} [R(m) - 1] h(k_m) g(k_m),
     h = exp(-k^2 / 4 alpha^2) k_z^2 / k^2, g = d ln h / d eps = -2 - (k_perp^2 - 2 k_z^2)
     (1 / 4 alpha^2 + 1 / k^2), with R = 1 inside the plain-Ewald ellipsoid and 0 outside; for
     SPME R = prod_a |b_a(m_a)|^2 sum_l sinc^(2p)(m_a / K_a + l) inside the mesh's index range
     (Essmann's Euler factors times the position average of one particle's |Q^(m)|^2, from
     Parseval over its place in a mesh cell) and 0 beyond it. Exact discrete k-sums, no
     continuum approximation.
   Measured (random N = 1024, accuracy 1e-3 and 1e-5, SPME): the real part 2.59 and 3.84 units
   against 2.55 and 3.82 predicted, the reciprocal part 0.46 and 0.33 against 0.45 and 0.33 (unit
   accuracy x prefactor mu_rms^2 / d^6, d = (V/N)^(1/3)). Ordered structures deviate from the
   mean (discrete shells in real space, Bragg peaks in k-space) in either direction; the
   estimate is ``VIRIAL_SAFETY`` times the sum of the two biases' magnitudes
   (benchmarks/bench_linear_error.py measures the ratio).
2. The Ewald error of the relaxation term, propagated through the linear solve: x_f.F with F
   in error by dF, |x_f.dF| <= |x_f| |dF| (Cauchy-Schwarz: no assumption on how the force errors
   correlate, which matter here: they are systematic), |dF| = sqrt(N) x the estimated RMS force
   error (``est_force_error`` of the parameters, itself measured at 0.4-0.8 of the true error on
   these structures). Zero where x_f = 0 (a perfect Bravais lattice: f1 = 0 by symmetry).
3. The CG errors (``kernel.harmonic``): the modulus (a quadratic form) to its squared
   energy-norm error, the relaxation term to |e_f|_K |F|_K^+.

Units: SI; stresses in Pa, energies in J.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from kernel.dipolar import EwaldParams
from kernel.dipolar.estimates import cutoff_bias
from kernel.dipolar.spme import bspline_moduli

__all__ = ["reciprocal_bias", "virial_bias", "relaxation_error", "VIRIAL_SAFETY",
           "K_GAUSS_CUT"]

VIRIAL_SAFETY = 4.0
"""The error estimate of W over the sum of the magnitudes of its mean-field biases (real and
reciprocal). Measured actual error / (sum of the biases) (benchmarks/bench_linear_error.py,
accuracy 1e-3 .. 1e-6 against 1e-10): random N = 128 .. 4096 0.56-1.06 (median 0.98: the mean
field is the error), perturbed SC/BCC/FCC lattices (delta 0.1, 0.5) up to 1.74, perfect lattices
(3^3 and 5^3 cells, ell 0.5 .. 2) up to 2.67 (median 0.66): their shells and Bragg peaks scatter
around the mean field in either direction."""

K_GAUSS_CUT = 36.0
"""k-space terms with k^2 / 4 alpha^2 beyond this are left out of the bias sums (e^-36 = 2e-16
of the largest term)."""

_SINC_IMAGES = 24       # |l| <= 24 in sum_l sinc^(2p)(x + l): the tail is below 24^(-2p) ~ 1e-22


def _aliasing_factor(K, p, m):
    """|b(m)|^2 sum_l sinc^(2p)(m / K + l) at the integer indices m (any sign) [1]."""
    x = m[:, None] / K + np.arange(-_SINC_IMAGES, _SINC_IMAGES + 1)[None, :]
    a = np.sum(np.sinc(x) ** (2 * p), axis=1)
    return bspline_moduli(K, p)[np.mod(m, K)] * a


def _index_range(K):
    """The signed mesh indices of one FFT period (numpy.fft.fftfreq order): -K//2 .. (K-1)//2."""
    return -(K // 2), (K - 1) // 2


def _axis_factors(box, params, span):
    """Per-axis R factors (3, 2 span_max + 1) for SPME (0 beyond the mesh's index range), and
    the ellipsoid k_max (3,) for plain Ewald (zeros for SPME)."""
    width = 2 * int(max(span)) + 1
    rax = np.zeros((3, width))
    if isinstance(params, EwaldParams):
        return rax, np.asarray(params.k_max, dtype=np.int64)
    for a in range(3):
        lo, hi = _index_range(int(params.mesh[a]))
        m = np.arange(-span[a], span[a] + 1)
        inside = (m >= lo) & (m <= hi)
        off = int(max(span)) - span[a]
        rax[a, off:off + len(m)][inside] = _aliasing_factor(int(params.mesh[a]), int(params.order),
                                                              m[inside])
    return rax, np.zeros(3, dtype=np.int64)


@njit(cache=True)
def _bias_sums(box, alpha, span, rax, kmax):
    """(sum (R - 1) h, sum (R - 1) h g) over the integer vectors m != 0 with |m_a| <= span_a
    (module docstring); serial, fixed order."""
    inv4a2 = 0.25 / (alpha * alpha)
    cmax = int(max(span[0], max(span[1], span[2])))
    e_sum = 0.0
    w_sum = 0.0
    for mx in range(-span[0], span[0] + 1):
        kx = 2.0 * math.pi * mx / box[0]
        for my in range(-span[1], span[1] + 1):
            ky = 2.0 * math.pi * my / box[1]
            kp2 = kx * kx + ky * ky
            qxy = 0.0
            if kmax[2] > 0:
                qxy = (mx / kmax[0]) ** 2 + (my / kmax[1]) ** 2
            for mz in range(-span[2], span[2] + 1):
                if mz == 0:
                    continue                      # the k_z = 0 plane carries no weight
                kz = 2.0 * math.pi * mz / box[2]
                q = kp2 + kz * kz
                if q * inv4a2 > 36.0:
                    continue
                if kmax[2] > 0:
                    nz = math.floor(kmax[2] * math.sqrt(max(0.0, 1.0 - qxy)) + 1e-12)
                    r = 1.0 if (qxy <= 1.0 and abs(mz) <= nz) else 0.0
                else:
                    r = (rax[0, cmax + mx] * rax[1, cmax + my] * rax[2, cmax + mz])
                h = math.exp(-q * inv4a2) * kz * kz / q
                g = -2.0 - (kp2 - 2.0 * kz * kz) * (inv4a2 + 1.0 / q)
                e_sum += (r - 1.0) * h
                w_sum += (r - 1.0) * h * g
    return e_sum, w_sum


def reciprocal_bias(box, params, *, mu2_sum, prefactor):
    """Mean bias of the reciprocal sum for uncorrelated positions (module docstring, item 1).

    The truncated (plain Ewald) or meshed (SPME) sum minus the exact one; the k-sum runs over
    |k| <= 2 alpha sqrt(K_GAUSS_CUT).

    Parameters
    ----------
    box : array_like, shape (3,)
        Periodic box [m].
    params : dipolar.EwaldParams or dipolar.PMEParams
        The parameters actually used.
    mu2_sum : float
        sum_i mu_i^2 [C^2 m^2].
    prefactor : float
        1 / (4 pi eps0 eps_m) [m/F].

    Returns
    -------
    energy_bias : float
        Bias of the energy [J].
    strain_derivative_bias : float
        Bias of dE/d eps along the constant-volume path [J].
    """
    box = np.asarray(box, dtype=np.float64)
    alpha = float(params.alpha)
    kcut = 2.0 * alpha * math.sqrt(K_GAUSS_CUT)
    span = np.array([int(kcut * L / (2.0 * math.pi)) + 1 for L in box], dtype=np.int64)
    rax, kmax = _axis_factors(box, params, span)
    e_sum, w_sum = _bias_sums(box, alpha, span, rax, kmax)
    scale = prefactor * 2.0 * math.pi / float(np.prod(box)) * mu2_sum
    return scale * e_sum, scale * w_sum


def virial_bias(box, params, *, mu, prefactor):
    """Real and reciprocal mean-field biases of W = dE_dip/d eps (truncated minus exact).

    For uncorrelated positions of the moments ``mu``: ``cutoff_bias``'s real-space pressure
    anisotropy (W = -V (P_z - P_xy)) and ``reciprocal_bias``. The real-space tail is a sum over
    pairs, sum_{i != j} mu_i mu_j ~ (sum_i mu_i)^2: its moment is the mean |<mu>| (for unequal
    moments below mu_rms; equal moments: the same); the reciprocal bias is a sum over particles of
    mu_i^2.

    Parameters
    ----------
    box : array_like, shape (3,)
        Periodic box [m].
    params : dipolar.EwaldParams or dipolar.PMEParams
        The parameters actually used.
    mu : array_like, shape (N,)
        z-dipoles [C m].
    prefactor : float
        1 / (4 pi eps0 eps_m) [m/F].

    Returns
    -------
    real : float
        Real-space bias of W [J].
    reciprocal : float
        Reciprocal-space (or mesh) bias of W [J].
    """
    box = np.asarray(box, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    n = len(mu)
    volume = float(np.prod(box))
    k_max = params.k_max if isinstance(params, EwaldParams) else (1, 1, 1)   # real part only
    real = -volume * cutoff_bias(box, n, abs(float(np.mean(mu))), alpha=params.alpha,
                                 r_cut=params.r_cut, k_max=k_max,
                                 prefactor=prefactor)["aniso_real"]
    _, recip = reciprocal_bias(box, params, mu2_sum=float(np.sum(mu * mu)), prefactor=prefactor)
    return float(real), float(recip)


def relaxation_error(relaxation, force_rms_error):
    """Bound on the Ewald error of x_f.F (module docstring, item 2): |x_f| sqrt(N) dF.

    Parameters
    ----------
    relaxation : array_like, shape (N, 3)
        x_f = K1^+ f1 [m] (``harmonic.NetworkResponse.relaxation``).
    force_rms_error : float
        Estimated RMS force error dF per particle [N].

    Returns
    -------
    float
        The bound [J]; inf when dF is not finite.
    """
    x = np.asarray(relaxation, dtype=np.float64)
    if not math.isfinite(force_rms_error):
        return math.inf
    return float(np.linalg.norm(x) * math.sqrt(len(x)) * force_rms_error)
