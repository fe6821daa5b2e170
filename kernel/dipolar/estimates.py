"""Error estimates of the dipolar Ewald sum for z-aligned dipoles (force errors are absolute RMS
errors over particles, |dF| per particle, in N; times ``prefactor`` [m/F] in SI).

- ``force_scale``: the unit of every relative accuracy, 3 prefactor mu_rms^2 / d^4 with
  d = (V/n)^(1/3) (head-to-tail force at the mean spacing).
- ``real_force_error``: Wang & Holm (J. Chem. Phys. 115, 6351 (2001)) real-space estimate times
  the one safety factor ``REAL_SAFETY`` (measured for aligned dipoles, see there).
- ``kspace_force_error``: Wang-Holm reciprocal estimate of the plain-Ewald k-sum, per axis.
- ``spme_force_error``: empirical SPME reciprocal estimate, fitted to measured errors.
- ``cutoff_bias``, ``real_space_tail``: the mean-field systematic errors of the truncated sums
  (energy and pressure anisotropy), which force-error targets do not control.
"""
from __future__ import annotations

import math

import numpy as np

from ..efv import EFV
from .common import as_box
from .pair import SQRT_PI

__all__ = ["force_scale", "REAL_SAFETY", "real_force_error", "kspace_force_error_axis",
           "kspace_force_error", "spme_force_error", "cutoff_bias", "real_space_tail"]


def force_scale(box, n, mu_rms, *, prefactor) -> float:
    """Reference force of the accuracies: RMS force errors are relative to it.

    Parameters
    ----------
    box : (3,) array [m]
    n : int
        Number of dipoles.
    mu_rms : float [C m]
    prefactor : float [m/F]

    Returns
    -------
    float [N]
        3 prefactor mu_rms^2 / d^4 with d = (V/n)^(1/3) the mean spacing.
    """
    d = (float(np.prod(box)) / n) ** (1.0 / 3.0)
    return 3.0 * prefactor * mu_rms**2 / d**4


REAL_SAFETY = 2.2
"""Wang-Holm's real-space estimate assumes random orientations and positions; for z-aligned
dipoles on perturbed lattices the truncated tail has a systematic part it misses. Measured
(``python benchmarks/bench_forcefield.py --parts safety``: real-space RMS error against a tiled
reference, exact erfc; random N = 250 and SC/BCC/FCC with sites moved by 0.01-0.2 d, L_z/L_x = 1,
0.4, 2.5): measured / estimate is 1.1-1.5 for random positions and at most 2.08 (FCC, 0.05 d) at
the parameters either tuner picks for accuracies 1e-3 .. 1e-7, so 2.2 covers them all; over the
whole r_cut grid it reaches 3.0 only where r_cut sits on a lattice shell at alpha r_cut 4.5."""


def real_force_error(box, n, mu_rms, *, alpha, r_cut, prefactor) -> float:
    """Wang-Holm real-space RMS force error [N] times ``REAL_SAFETY`` (x = alpha r_cut,
    M2 = n mu_rms^2): dF_r = M2 / sqrt(V a^4 r_c^9 N) sqrt(13/6 C^2 + 2/15 D^2 - 13/15 C D) e^{-x^2},
    C = 4x^4 + 6x^2 + 3, D = 8x^6 + 20x^4 + 30x^2 + 15 (times prefactor)."""
    V = float(np.prod(box))
    M2 = n * mu_rms**2
    x = alpha * r_cut
    C = 4 * x**4 + 6 * x**2 + 3
    D = 8 * x**6 + 20 * x**4 + 30 * x**2 + 15
    val = 13.0 / 6.0 * C**2 + 2.0 / 15.0 * D**2 - 13.0 / 15.0 * C * D
    return float(REAL_SAFETY * prefactor * M2 / math.sqrt(V * alpha**4 * r_cut**9 * n)
                 * math.sqrt(max(val, 0.0)) * math.exp(-x * x))


def kspace_force_error_axis(L, n, mu_rms, *, V, alpha, n_c, prefactor):
    """Wang-Holm reciprocal RMS force error [N] of the integer cutoff n_c along an axis of length L:
    (8 pi M2 a / V) sqrt(2 pi n_eff^3 / (15 N)) e^{-pi^2 n_c^2 / (a^2 L^2)} (times prefactor).

    Wang-Holm's n_c^3 stands, in their cubic box, for the number of k-vectors per unit k^3 times
    k_c^3, i.e. (k_c L/2 pi)^3 = k_c^3 V/(2 pi)^3; in an orthorhombic box we use that meaning,
    n_eff^3 = n_c^3 V / L^3.  With the literal n_c^3 the estimate was measured 3 times pessimistic
    for L_z/L_x = 4 and this form is within 1.4 (tests/test_dipolar.py::test_error_estimates)."""
    M2 = n * mu_rms ** 2
    n_c = np.asarray(n_c, dtype=float)
    alpha = np.asarray(alpha)
    n_eff3 = n_c ** 3 * V / L ** 3
    return (prefactor * 8 * np.pi * M2 * alpha / V * np.sqrt(2 * np.pi * n_eff3 / (15 * n))
            * np.exp(-np.pi ** 2 * n_c ** 2 / (alpha ** 2 * L ** 2)))


def kspace_force_error(box, n, mu_rms, *, alpha, k_max, prefactor) -> float:
    """Reciprocal RMS force error [N]: the three per-axis estimates added in quadrature."""
    box = as_box(box)
    V = float(np.prod(box))
    return float(np.sqrt(sum(kspace_force_error_axis(box[a], n, mu_rms, V=V, alpha=alpha,
                                                    n_c=k_max[a], prefactor=prefactor) ** 2
                             for a in range(3))))


def cutoff_bias(box, n, mu_rms, *, alpha, r_cut, k_max, prefactor) -> dict:
    """Mean-field systematic errors of the truncated sums for uncorrelated positions.

    Real space (sum over pairs beyond r_cut replaced by a uniform density rho = n/V; the sphere
    average of the aligned-dipole pair function is B - r^2 C/3 = -(4 a^3/(3 sqrt pi)) e^{-a^2 r^2}):
      dU_real/N = -(2 pi/3) rho mu^2 tau(x), tau = erfc(x) + (2x/sqrt pi) e^{-x^2} = r_c^3 B(r_c),
      dW_ab = -(2 pi/15) N rho mu^2 r_c^5 C(r_c) (delta_ab + 2 delta_az delta_bz)
    (from int_{r>r_c} r_a F_b d^3r by parts), so dP_z - dP_xy = -(4 pi/15) rho^2 mu^2 r_c^5 C(r_c).
    Reciprocal (|S(k)|^2 -> N mu^2 beyond the spherical cut k_c = min_a 2 pi n_a/L_a):
      dU_recip/N = -(mu^2/(3 pi)) int_{k_c}^inf k^2 e^{-k^2/4a^2} dk (the part left out, sign -),
      d(P_z - P_xy) = -(rho mu^2/pi) int k^2 e^{-k^2/4a^2} [2/3 - (4/15)(1 + k^2/4a^2)] dk
      (angular average of the k-space anisotropy weight f [2 - 2 k_z^2 h + (k_x^2 + k_y^2) h]).
    Returned as the error (truncated minus exact): energy per particle [J], pressure anisotropy
    [Pa in SI] for real and reciprocal parts.  Measured at force-tuned parameters, the sum
    predicts d(P_z - P_xy) within ~30 % for random configurations and perturbed SC/BCC/FCC
    (ell = 1 and 2.5): a systematic +3.5 x accuracy x prefactor mu^2/d^6, i.e. 6e-4 relative for
    BCC at accuracy 1e-4.  Energies of lattices scatter around it in sign and size.
    """
    box = as_box(box)
    V = float(np.prod(box))
    rho = n / V
    m2 = mu_rms ** 2
    x = alpha * r_cut
    tau = math.erfc(x) + 2 * x / SQRT_PI * math.exp(-x * x)
    rc5C = 3 * math.erfc(x) + 2 * x / SQRT_PI * (3 + 2 * x * x) * math.exp(-x * x)
    # truncated - exact = - (tail) ; the tail of the energy is -(2pi/3) rho mu^2 tau
    dU_real = (2 * np.pi / 3) * rho * m2 * tau
    dP_real = (4 * np.pi / 15) * rho ** 2 * m2 * rc5C
    kc = min(2 * np.pi * k_max[a] / box[a] for a in range(3))
    uc = kc / (2 * alpha)
    I2 = uc * math.exp(-uc * uc) / 2 + SQRT_PI * math.erfc(uc) / 4      # int_uc^inf u^2 e^{-u^2}
    I4 = 1.5 * I2 + uc ** 3 * math.exp(-uc * uc) / 2                     # int_uc^inf u^4 e^{-u^2}
    dU_recip = -(m2 / (3 * np.pi)) * 8 * alpha ** 3 * I2
    dP_recip = -(rho * m2 / np.pi) * 8 * alpha ** 3 * ((2 / 3 - 4 / 15) * I2 - (4 / 15) * I4)
    return {"energy_real": prefactor * dU_real, "energy_recip": prefactor * dU_recip,
            "aniso_real": prefactor * dP_real, "aniso_recip": prefactor * dP_recip}


def real_space_tail(mu, box, *, alpha, r_cut, prefactor) -> EFV:
    """Optional mean-field tail correction of the real-space cutoff (see ``cutoff_bias``):
    energy -(pi/3)(M_z^2/V) tau(x) and virial -(pi/15)(M_z^2/V) r_c^5 C(r_c)(delta_ab + 2 delta_az
    delta_bz) [J]; no forces.

    Measured (force-tuned parameters, accuracy 1e-3 .. 1e-7): it removes 3-15x of the P_z - P_xy
    bias for random configurations and perturbed cubic lattices, only ~2x in an L_z/L_x = 2.5
    lattice, and it makes lattice energies no better (their tails follow the shell structure).
    Its virial is not -d(energy)/d(strain) at fixed r_cut, so adding it would break the exact
    consistency of forces, energy and virial: ``dipolar`` does not add it.  Control the bias with
    ``tuning.tune_ewald(..., pressure_accuracy=...)`` instead."""
    box = as_box(box)
    mu = np.asarray(mu, dtype=np.float64)
    V = float(np.prod(box))
    Mz2 = float(np.sum(mu)) ** 2
    x = alpha * r_cut
    tau = math.erfc(x) + 2 * x / SQRT_PI * math.exp(-x * x)
    rc5C = 3 * math.erfc(x) + 2 * x / SQRT_PI * (3 + 2 * x * x) * math.exp(-x * x)
    e = -(2 * np.pi / 3) * Mz2 / V * tau
    w = -(2 * np.pi / 15) * Mz2 / V * rc5C * np.diag([1.0, 1.0, 3.0])
    return EFV(prefactor * e, np.zeros((mu.shape[0], 3)), prefactor * w)


# Empirical SPME reciprocal force error, calibrated against the exact Ewald k-sum (``kspace``)
# for N = 1024 uniformly random dipoles in a cube of side 8 (d = 0.79; benchmarks/
# bench_forcefield.py --parts calibrate repeats the measurement): orders 3..8, alpha L = 8, 12.8,
# 19.2, alpha h <= 0.55, least-squares fit of
#   dF_rms = prefactor mu_rms^2 sqrt(n/V) alpha^(5/2) (alpha d)^(1/2) A_p (alpha h)^(e_p),
# d = (V/n)^(1/3), h = L/K, on isotropic meshes (h the same on every axis). On anisotropic
# meshes the axes are not alike for z-dipoles: the z spacing dominates (the z-force and the
# moment density both take z-derivatives of the B-splines). Measured (N = 1024 random, alpha L
# = 8 and 12.8, orders 5, 7, 9, alpha h 0.17-0.8) with one spacing and the other axes at K = 96:
# the error with coarse x and y (z fine) is 0.08-0.22 of the error with coarse z (x, y fine;
# two random systems; `python -m pipeline bench --parts calibrate` prints it).
# So the error is A_p sqrt((t_z^2 + XY_SHARE^2 (t_x^2 + t_y^2) / 2) / (1 + XY_SHARE^2)), t_a =
# (alpha h_a)^e_p: the fit below on isotropic meshes (exactly), and on anisotropic ones the
# axes weighted as measured. The tuner keeps isotropic meshes unless asked (``z_fine``: forces
# alone; the virial's x and y components need the x and y spacing, see ``tuning.tune_spme``).
# The alpha^(5/2) sqrt(n/V) form is Wang-Holm's reciprocal scaling; the extra (alpha d)^(1/2)
# collapses the three alpha values to within a factor 1.8. Random positions are the worst case:
# for perturbed BCC lattices (delta = 0.05 d) the measured error is 2-5x lower, so the
# estimate is conservative there. (log10 A_p, e_p):
_REC_FIT = {
    3: (-0.13, 2.37),
    4: (-0.22, 3.59),
    5: (-0.15, 5.18),
    6: (-0.18, 6.32),
    7: (0.13, 8.04),
    8: (0.17, 9.20),
    # orders 9, 10: same system, alpha L = 8, 12.8, 19.2, 0.15 <= alpha h <= 0.6 (max residual 0.27)
    9: (0.88, 11.55),
    10: (0.89, 12.55),
}


XY_SHARE = 0.25
"""Bound on the SPME reciprocal force error with only x and y coarse, as a fraction of the error
with only z coarse at the same spacing (measured 0.08-0.22, above _REC_FIT)."""


def mesh_spacings(allowed, order, *, z_fine, xy_share=XY_SHARE):
    """(alpha h_z, alpha h_xy) of a mesh whose reciprocal term in ``spme_force_error``'s form
    equals ``allowed`` (the error in units of that function's prefactor). Without ``z_fine``
    the same spacing on every axis, A_p (alpha h)^e_p = allowed; with it the cheapest mesh for
    A_p sqrt((t_z^2 + s^2 (t_x^2 + t_y^2) / 2) / (1 + s^2)), t_a = (alpha h_a)^e_p, s = xy_share:
    the fewest mesh points (1 / h_x h_y h_z) put equal shares t_z^2 = s^2 t_xy^2 / 2 =
    (1 + s^2) (allowed / A_p)^2 / 3 on the three axes."""
    la, e = _REC_FIT[int(order)]
    if not z_fine:
        ah = (allowed / 10.0**la) ** (1.0 / e)
        return ah, ah
    share = (1.0 + xy_share**2) * (allowed / 10.0**la) ** 2 / 3.0
    return share ** (0.5 / e), (2.0 * share / xy_share**2) ** (0.5 / e)


def moment_spread(mu) -> float:
    """Spread of the moments: how much larger SPME's reciprocal error is than for equal moments.

    Parameters
    ----------
    mu : (N,) array [C m]

    Returns
    -------
    float
        sqrt(mean mu^4) / mean mu^2 [1]: 1 exactly when all |mu_i| are equal, larger for
        unequal (polydisperse) ones.

    Notes
    -----
    Why SPME needs it: its reciprocal error is dominated by each dipole's own aliasing force,
    proportional to mu_i^2, whose RMS over the particles is sqrt(mean mu^4), not the
    mean mu^2 = mu_rms^2 of ``spme_force_error`` (measured: the self part 92-97 % of the
    reciprocal RMS error of 200 random log-normal dipoles, polydispersity 0.5; that error was
    2.4-3.0 times the equal-moment one at the same positions, spread 4.7-8.1, so this factor is
    conservative). Plain Ewald's structure-factor sum has no such term."""
    a = np.abs(np.asarray(mu, dtype=np.float64))
    if a.size == 0 or np.all(a == a.flat[0]):
        return 1.0
    m2 = a * a
    return float(math.sqrt(np.mean(m2 * m2)) / np.mean(m2))


def spme_force_error(box, n, mu_rms, *, alpha, mesh, order, prefactor) -> float:
    """Empirical SPME reciprocal RMS force error [N] of z-dipoles (calibration described at
    _REC_FIT; the z spacing weighs most, the x and y spacings with XY_SHARE).

    box [m], mu_rms [C m], alpha [1/m], mesh (3 ints), order in 3..10, prefactor [m/F].
    """
    if int(order) not in _REC_FIT:
        raise ValueError(f"no error calibration for order {order}; calibrated orders: {sorted(_REC_FIT)}")
    la, e = _REC_FIT[int(order)]
    box = np.asarray(box, dtype=float)
    h = box / np.asarray(mesh, dtype=float)
    V = float(np.prod(box))
    d = (V / n) ** (1.0 / 3.0)
    t = (10.0**la * np.minimum(alpha * h, 1.0) ** e) ** 2
    terms = (t[2] + XY_SHARE**2 * (t[0] + t[1]) / 2.0) / (1.0 + XY_SHARE**2)
    return float(prefactor * mu_rms**2 * math.sqrt(n / V) * alpha**2.5 * math.sqrt(alpha * d)
                 * math.sqrt(terms))
