"""Parameters of least estimated cost at a requested accuracy, the cost models, the method choice.

Both tuners scan the same real-space side: for each r_cut on a grid (multiples of the mean
spacing d, plus just below half the shortest side) and each split of the squared error budget
between real and reciprocal space, alpha is the smallest splitting parameter whose real-space
estimate (``estimates.real_force_error``) meets the real share; the reciprocal side then takes
the cheapest cutoff meeting its share: integer k_max per axis for plain Ewald
(``estimates.kspace_force_error_axis``), an FFT-friendly mesh per B-spline order for SPME
(``estimates.spme_force_error``). The cheapest candidate by the cost model wins. r_cut never
exceeds half the shortest side, and a larger alpha always helps in k-space, so anisotropic boxes
(L_z/L_x = 0.4 .. 2.5 and beyond) never fail.

Accuracy is an RMS force error relative to ``estimates.force_scale`` (3 prefactor mu_rms^2/d^4).
Units: box [m], mu_rms [C m], prefactor [m/F]; costs in ms.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from scipy import special

from .common import as_box
from .estimates import (cutoff_bias, force_scale, kspace_force_error, kspace_force_error_axis,
                        mesh_spacings, real_force_error, spme_force_error)
from .kspace import n_kvectors
from .pair import SQRT_PI
from .params import EwaldParams, PMEParams
from .schedule import PARALLEL_2_FRACTION, runs_concurrently

__all__ = ["choose_method", "tune", "tune_ewald", "tune_spme", "tune_spme_orders", "calibrate_cost",
           "cost_ms", "R_CUT_MARGIN", "EXACT_BELOW"]

R_CUT_MARGIN = 0.97
"""Largest r_cut as a fraction of half the shortest side: the solvers keep parameters until a side
moves by 1 % (forcefield.EwaldTuner), so the box may shrink a little under fixed parameters."""

EXACT_BELOW = 1e-9
"""Accuracies at or below this get the exact-erfc real space: the b, c, d table's own error is
about 1e-11 of the largest pair force (measured against math.erfc), 100x below."""

# plain Ewald aims its estimate at this fraction of the target: its estimates scatter by +-30 %
# around the measured error (perturbed lattices in L_z/L_x = 0.4 boxes came out 4 % above a
# target met exactly); the SPME estimate is fitted on random positions, the worst case
_EWALD_MARGIN = 0.7

# Cost model [ms, 1 thread] of one evaluation: real-space pairs within r_cut (the half-shell
# candidates scale as r_cut^3 too and are folded into the per-pair constant), B-spline points
# (spread + gather), mesh points (two real FFTs + influence loop), (particle, k-vector) pairs of
# the plain-Ewald sum (both passes). Constants from least-squares fits to CPU-time measurements
# (BCC N = 1024, 8192; r_cut 1.6-3.2 d; orders 4-8, meshes 16^3-64^3), then re-measured by
# ``calibrate_cost`` (the force-field benchmark runs it first; these are the medians of 5 runs of
# it on a quiet machine); kvec is 0.225 x the pair constant, the ratio of 3 runs of
# ``calibrate_cost`` on the shared (loaded) machine, 0.22-0.23.
_COST = {"pair": 2.5e-5, "spline": 2.2e-6, "mesh": 2.25e-5, "kvec": 5.6e-6, "fixed": 1.06}


def choose_method(n) -> str:
    """The faster reciprocal method for n particles.

    Parameters
    ----------
    n : int
        Number of dipoles (>= 1).

    Returns
    -------
    str
        'pme' (smooth PME) or 'ewald' (plain structure-factor Ewald).

    Notes
    -----
    Measured (force-field benchmark, BCC N = 16 .. 2662, accuracy 1e-5, 1 thread, each method
    tuned by its own tuner): plain Ewald 1.4 ms vs SPME 1.6 ms at N = 16, SPME faster from N = 54
    (2.0 vs 1.6 ms) and 2x, 4.5x, 3x faster at N = 128, 432, 1024 (5-9x at N = 1024 for 1e-4 ..
    1e-6). Plain Ewald's O(N k^3) sum only competes for a few dozen particles. The order held
    after both methods came to share the real-space engine (scaling part, loaded machine: plain
    Ewald / SPME time 0.67 at N = 16, 1.3 at N = 54, 1.9 at N = 128)."""
    if int(n) != n or n < 1:
        raise ValueError(f"n must be a positive particle count, got {n!r}")
    return "pme" if n >= 50 else "ewald"


def tune(box, n, mu_rms, *, accuracy, prefactor, method="auto", spread=1.0, **options):
    """Parameters of least estimated cost at a relative RMS force accuracy.

    Parameters
    ----------
    box : (3,) array [m]
        Orthorhombic periodic box.
    n : int
        Number of dipoles.
    mu_rms : float [C m]
        RMS moment.
    accuracy : float
        Target RMS force error relative to ``estimates.force_scale`` (3 prefactor mu_rms^2/d^4).
    prefactor : float [m/F]
        1/(4 pi EPS0 eps_m).
    method : {"auto", "pme", "ewald"}
        "auto": ``choose_method(n)``.
    spread : float
        The moments' ``estimates.moment_spread`` (1: equal moments); SPME's reciprocal estimate
        is scaled by it, plain Ewald's error does not depend on it.
    **options
        Passed to ``tune_spme`` or ``tune_ewald`` (e.g. ``threads``, ``energy_accuracy``).

    Returns
    -------
    PMEParams or EwaldParams
        With the estimated force error [N] and the cost-model time [ms] filled in.
    """
    if method == "auto":
        method = choose_method(n)
    if method == "pme":
        return tune_spme(box, n, mu_rms, accuracy=accuracy, prefactor=prefactor, spread=spread,
                         **options)
    if method == "ewald":
        return tune_ewald(box, n, mu_rms, accuracy=accuracy, prefactor=prefactor, **options)
    raise ValueError(f"unknown method {method!r}; allowed: 'auto', 'ewald', 'pme'")


def _check_request(box, n, mu_rms, accuracy):
    box = as_box(box)
    if not (np.isfinite(accuracy) and 0 < accuracy < 1):
        raise ValueError(f"accuracy must be a relative RMS force error in (0, 1), got {accuracy!r}")
    if int(n) != n or n < 1:
        raise ValueError(f"n must be a positive particle count, got {n!r}")
    if not (np.isfinite(mu_rms) and mu_rms > 0):
        raise ValueError(f"mu_rms must be a finite positive dipole moment [C m], got {mu_rms!r}")
    return box


def _r_cut_grid(box, n):
    d = (float(np.prod(box)) / n) ** (1.0 / 3.0)
    return np.append(d * np.arange(1.0, 6.01, 0.125), 0.5 * box.min() * R_CUT_MARGIN)


def _alpha_for(box, n, mu_rms, r_cut, t_real, prefactor):
    """Smallest alpha [1/m] whose real-space estimate at r_cut is <= t_real (geometric bisection;
    the estimate decreases with alpha r_cut)."""
    lo, hi = 0.1 / r_cut, 20.0 / r_cut
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if real_force_error(box, n, mu_rms, alpha=mid, r_cut=r_cut, prefactor=prefactor) > t_real:
            lo = mid
        else:
            hi = mid
    return hi


def _pairs(box, n, r_cut):
    """Unordered pairs within r_cut at uniform density."""
    return 0.5 * n * (n / float(np.prod(box))) * 4.0 / 3.0 * math.pi * r_cut**3


def cost_ms(box, n, r_cut, *, mesh=None, order=None, k_max=None, threads=1, concurrent=None):
    """Estimated ms of one evaluation: SPME (mesh, order) or plain Ewald (k_max). SPME on >= 2
    threads: concurrent real and reciprocal parts cost the reciprocal mesh phase (all but the
    gathering) or half the sum, whichever is larger (the gathering and the real-space chunks are
    shared between the threads), the stage-wise
    path PARALLEL_2_FRACTION of the 1-thread sum; ``concurrent=None`` follows the rule by n of
    ``schedule.runs_concurrently``. Plain Ewald is costed on one thread."""
    t_real = _COST["pair"] * _pairs(box, n, r_cut)
    if k_max is not None:
        return t_real + _COST["kvec"] * n * n_kvectors(k_max) + _COST["fixed"]
    t_spline = _COST["spline"] * n * order**3
    t_rec = t_spline + _COST["mesh"] * float(np.prod(mesh))
    if threads >= 2:
        # concurrent: the caller's mesh phase (spreading, about half the spline points' cost,
        # and the FFTs) against the helper's real space; the gathering and the chunks left are
        # shared (``schedule``)
        if runs_concurrently(concurrent, n):
            return max(t_rec - 0.5 * t_spline, 0.5 * (t_real + t_rec)) + _COST["fixed"]
        return PARALLEL_2_FRACTION * (t_real + t_rec) + _COST["fixed"]
    return t_real + t_rec + _COST["fixed"]


def calibrate_cost(repeats=7) -> dict:
    """Measure the cost-model constants on this machine (CPU time, current thread count) and
    install them; returns the new constants [ms per pair / spline point / mesh point / kvec].

    A few seconds: real space and both reciprocal sums on 1024 random dipoles (box 8, r_cut 1.6,
    2.5; mesh 16^3 order 8 and mesh 48^3 order 4; k_max 6 and 10), so the tuning follows the
    machine it runs on."""
    from .kspace import reciprocal as kspace_reciprocal
    from .real import real_space
    from .spme import reciprocal as spme_reciprocal

    rng = np.random.default_rng(0)
    box = np.array([8.0, 8.0, 8.0])
    n = 1024
    pos = rng.random((n, 3)) * box
    mu = np.ones(n)

    def cpu_ms(fn):
        fn()
        ts = []
        for _ in range(repeats):
            t0 = time.process_time()
            fn()
            ts.append(1e3 * (time.process_time() - t0))
        return float(np.min(ts))  # min: least disturbed by other load on a shared machine

    t_r1 = cpu_ms(lambda: real_space(pos, mu, box, alpha=1.2, r_cut=2.5, prefactor=1.0))
    t_r0 = cpu_ms(lambda: real_space(pos, mu, box, alpha=1.2, r_cut=1.6, prefactor=1.0))
    c_pair = max((t_r1 - t_r0) / (_pairs(box, n, 2.5) - _pairs(box, n, 1.6)), 1e-7)

    def spme(m, p):
        return cpu_ms(lambda: spme_reciprocal(pos, mu, box, alpha=1.5, mesh=(m, m, m), order=p,
                                              prefactor=1.0))
    t_a, t_b, t_c = spme(16, 8), spme(48, 4), spme(16, 4)
    c_spline = max((t_a - t_c) / (n * (8**3 - 4**3)), 1e-8)
    c_mesh = max((t_b - t_c) / (48**3 - 16**3), 1e-8)
    t_k = [cpu_ms(lambda k=k: kspace_reciprocal(pos, mu, box, alpha=1.5, k_max=(k, k, k),
                                                prefactor=1.0)) for k in (6, 10)]
    c_kvec = max((t_k[1] - t_k[0]) / (n * (n_kvectors((10,) * 3) - n_kvectors((6,) * 3))), 1e-9)
    fixed = (max(t_c - c_spline * n * 64 - c_mesh * 16**3, 0.0)
             + max(t_r0 - c_pair * _pairs(box, n, 1.6), 0.0))
    _COST.update({"pair": c_pair, "spline": c_spline, "mesh": c_mesh, "kvec": c_kvec,
                  "fixed": fixed})
    return dict(_COST)


def _fft_friendly(kmin: int) -> int:
    k = max(int(kmin), 4)
    while True:
        m = k
        for f in (2, 3, 5):
            while m % f == 0:
                m //= f
        if m == 1:
            return k
        k += 1


def tune_spme(box, n, mu_rms, *, accuracy, prefactor, orders=(4, 5, 6, 7, 8, 9, 10), r_cuts=None,
              rec_scale=1.0, threads=1, spread=1.0, z_fine=False) -> PMEParams:
    """Cheapest SPME (alpha, r_cut, mesh, order) for a relative RMS force accuracy.

    Error model: the real-space estimate plus the empirical SPME reciprocal estimate (random
    positions; times ``rec_scale``: 1 is safe everywhere, about 0.3 fits slightly perturbed
    lattices, where the aliasing error is 2-5x lower; and times ``spread``, the moments'
    ``estimates.moment_spread``, 1 for equal moments), combined in quadrature; cost model
    ``cost_ms`` for ``threads`` Numba threads (on >= 2 threads both ways of using them are costed
    and the cheaper is stored in ``concurrent``). r_cuts [m]: the grid (default multiples of d).
    z_fine: a mesh finer along z than across, as the force error of z-dipoles allows
    (``estimates.mesh_spacings``; BCC N = 1024: 5-15 % faster at equal measured force error);
    off by default because the virial's x and y components need the x and y spacing (the
    linear method's virial error on stretched perfect lattices grew 1.75x with it,
    benchmarks/bench_linear_error.py), and the strains come from the virial.
    """
    best = tune_spme_orders(box, n, mu_rms, accuracy=accuracy, prefactor=prefactor, orders=orders,
                            r_cuts=r_cuts, rec_scale=rec_scale, threads=threads, spread=spread,
                            z_fine=z_fine)
    return min(best.values(), key=lambda p: p.est_time_ms)


def tune_spme_orders(box, n, mu_rms, *, accuracy, prefactor, orders=(4, 5, 6, 7, 8, 9, 10),
                     r_cuts=None, rec_scale=1.0, threads=1, spread=1.0, z_fine=False) -> dict:
    """{order: the cheapest SPME parameters of that B-spline order}, arguments as ``tune_spme``
    (which takes the cheapest of them): the force-field benchmark times the best of each order,
    since the cost model's ranking between orders is only a rough guide."""
    box = _check_request(box, n, mu_rms, accuracy)
    if not rec_scale > 0:
        raise ValueError(f"rec_scale must be > 0, got {rec_scale}")
    if not (np.isfinite(spread) and spread >= 1.0):
        raise ValueError(f"spread (sqrt(mean mu^4) / mean mu^2) must be a finite number >= 1, "
                         f"got {spread!r}")
    rec_scale = rec_scale * spread
    target = accuracy * force_scale(box, n, mu_rms, prefactor=prefactor)
    d = (float(np.prod(box)) / n) ** (1.0 / 3.0)
    best = {}
    for rc in (_r_cut_grid(box, n) if r_cuts is None else r_cuts):
        if rc > 0.5 * box.min():
            continue
        for split in (0.5, 0.7, 0.85):
            t_real = target * math.sqrt(split)
            t_rec = target * math.sqrt(1.0 - split)
            alpha = _alpha_for(box, n, mu_rms, rc, t_real, prefactor)
            for p in orders:
                # per-axis mesh from the reciprocal estimate: (alpha h)^e A <= allowed, the same
                # spacing on every axis or (z_fine) the equal-share split
                allowed = t_rec / (rec_scale * prefactor * mu_rms**2 * math.sqrt(n / float(np.prod(box)))
                                   * alpha**2.5 * math.sqrt(alpha * d))
                ah_z, ah_xy = mesh_spacings(allowed, p, z_fine=z_fine)
                mesh = tuple(_fft_friendly(max(p, math.ceil(alpha * L / ah)))
                             for L, ah in zip(box, (ah_xy, ah_xy, ah_z)))
                est = math.hypot(
                    real_force_error(box, n, mu_rms, alpha=alpha, r_cut=rc, prefactor=prefactor),
                    rec_scale * spme_force_error(box, n, mu_rms, alpha=alpha, mesh=mesh, order=p,
                                                 prefactor=prefactor))
                for conc in ((True, False) if threads >= 2 else (None,)):
                    cost = cost_ms(box, n, rc, mesh=mesh, order=p, threads=threads, concurrent=conc)
                    if p not in best or cost < best[p].est_time_ms:
                        best[p] = PMEParams(float(alpha), float(rc), mesh, int(p),
                                            est_force_error=float(est), est_time_ms=float(cost),
                                            accuracy=float(accuracy), concurrent=conc)
    if not best:
        raise ValueError(f"no r_cut fits the box {box}: need r_cut <= min(box)/2")
    return {p: _with_exact(v) for p, v in best.items()}


def _with_exact(params):
    return dataclasses.replace(params, exact=bool(params.accuracy <= EXACT_BELOW))


def _bias_needs(box, n, mu_rms, prefactor, energy_accuracy, pressure_accuracy):
    """(x_need, u_need(alpha)) of the mean-field cutoff biases (``estimates.cutoff_bias``): alpha
    r_cut >= x_need and k_c >= 2 alpha u_need(alpha) keep each below half its target (times the
    margin of the force estimates: the mean-field biases predict the measured ones to ~30 %)."""
    V = float(np.prod(box))
    rho, m2, d = n / V, mu_rms**2, (V / n) ** (1.0 / 3.0)
    xs = np.linspace(0.5, 12.0, 2300)
    tau = special.erfc(xs) + 2 * xs / SQRT_PI * np.exp(-xs * xs)
    rc5C = 3 * special.erfc(xs) + 2 * xs / SQRT_PI * (3 + 2 * xs * xs) * np.exp(-xs * xs)
    I2 = xs * np.exp(-xs * xs) / 2 + SQRT_PI * special.erfc(xs) / 4   # int_u^inf u^2 e^{-u^2}
    I4 = 1.5 * I2 + xs**3 * np.exp(-xs * xs) / 2                       # int_u^inf u^4 e^{-u^2}
    real, recip = [], []                                                # (bias(xs), target) pairs
    if energy_accuracy is not None:
        te = 0.5 * _EWALD_MARGIN * energy_accuracy * prefactor * m2 / d**3
        real.append(((2 * np.pi / 3) * rho * m2 * prefactor * tau, te))
        recip.append(((m2 / (3 * np.pi)) * 8 * prefactor * I2, te))
    if pressure_accuracy is not None:
        tp = 0.5 * _EWALD_MARGIN * pressure_accuracy * prefactor * m2 / d**6
        real.append(((4 * np.pi / 15) * rho**2 * m2 * prefactor * rc5C, tp))
        recip.append((np.abs((rho * m2 / np.pi) * 8 * prefactor
                             * ((2 / 3 - 4 / 15) * I2 - (4 / 15) * I4)), tp))
    x_need = max([xs[np.argmax(b <= t)] for b, t in real], default=0.0)

    def u_need(alpha):  # the reciprocal biases scale as alpha^3
        return max([xs[np.argmax(alpha**3 * b <= t)] for b, t in recip], default=0.0)
    return x_need, u_need


def tune_ewald(box, n, mu_rms, *, accuracy, prefactor, energy_accuracy=None,
               pressure_accuracy=None, r_cuts=None) -> EwaldParams:
    """Cheapest plain-Ewald (alpha, r_cut, k_max) for a relative RMS force accuracy.

    The estimates aim at 0.7 x the target; each axis takes a third of the reciprocal budget and
    k_c >= 2 alpha. Optional controls of the systematic cutoff biases (``estimates.cutoff_bias``):
    energy_accuracy relative to prefactor mu_rms^2/d^3 per particle, pressure_accuracy for
    P_z - P_xy relative to prefactor mu_rms^2/d^6 (d = (V/n)^(1/3)), half of each budget to
    real and half to reciprocal space. r_cuts [m]: the grid (default multiples of d).
    """
    box = _check_request(box, n, mu_rms, accuracy)
    V = float(np.prod(box))
    target = _EWALD_MARGIN * accuracy * force_scale(box, n, mu_rms, prefactor=prefactor)
    x_need, u_need = _bias_needs(box, n, mu_rms, prefactor, energy_accuracy, pressure_accuracy)
    nn = np.arange(1, 600)
    best = None
    for rc in (_r_cut_grid(box, n) if r_cuts is None else r_cuts):
        if rc > 0.5 * box.min():
            continue
        for split in (0.2, 0.35, 0.5, 0.65, 0.8):
            alpha = _alpha_for(box, n, mu_rms, rc, target * math.sqrt(split), prefactor)
            alpha = max(alpha, x_need / rc)
            t_k = target * math.sqrt((1.0 - split) / 3.0)
            k_min = 2.0 * alpha * max(u_need(alpha), 1.0)     # k_c = 2 pi n / L >= 2 alpha u
            k_max = []
            for L in box:
                err = kspace_force_error_axis(L, n, mu_rms, V=V, alpha=alpha, n_c=nn,
                                              prefactor=prefactor)
                good = (err <= t_k) & (2 * np.pi * nn / L >= k_min * (1 - 1e-12))
                if good.any():
                    k_max.append(int(nn[np.argmax(good)]))
            if len(k_max) < 3:
                continue
            cost = cost_ms(box, n, rc, k_max=tuple(k_max))
            if best is None or cost < best[0]:
                best = (cost, float(alpha), float(rc), tuple(k_max))
    if best is None:
        raise ValueError(f"no Ewald parameters meet accuracy {accuracy:g} for box {box} with "
                         f"n = {n} (r_cut at most half the shortest side)")
    cost, alpha, r_cut, km = best
    er = real_force_error(box, n, mu_rms, alpha=alpha, r_cut=r_cut, prefactor=prefactor)
    ek = kspace_force_error(box, n, mu_rms, alpha=alpha, k_max=km, prefactor=prefactor)
    b = cutoff_bias(box, n, mu_rms, alpha=alpha, r_cut=r_cut, k_max=km, prefactor=prefactor)
    return _with_exact(EwaldParams(
        alpha=alpha, r_cut=r_cut, k_max=km, est_force_error=math.hypot(er, ek),
        est_energy_error=float(abs(b["energy_real"]) + abs(b["energy_recip"])),
        est_real_force_error=er, est_recip_force_error=ek, est_time_ms=float(cost),
        accuracy=float(accuracy)))
