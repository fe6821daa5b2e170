"""Smooth particle-mesh Ewald (SPME) for z-aligned point dipoles in an orthorhombic box.

Reciprocal part (Essmann et al., J. Chem. Phys. 103, 8577 (1995)) specialised to dipoles that all
point along z. In Gaussian form the plain-Ewald reciprocal energy is (REFERENCES.md)

    E_k = (2 pi / V) sum_{k != 0} exp(-k^2 / 4 alpha^2) (k_z^2 / k^2) |S(k)|^2,
    S(k) = sum_j mu_j exp(i k . r_j),

so with all moments along z the dipolar problem is a *scalar* one: spread the scalar mu_j on the
mesh with cardinal B-splines of order p (one spread per particle), FFT, multiply by the influence
function ``C(k) = (2 pi / V) exp(-k^2/4 alpha^2) (k_z^2 / k^2) |b(k)|^2`` (|b|^2 the Euler
exponential-spline correction, Essmann eqn 4.4), inverse FFT to get dE/dQ on the mesh, and
differentiate the B-splines analytically for the forces. The factor k_z^2 in C(k) is the
``mu_j d/dz`` of the dipole density applied in k-space, so no extra FFTs are needed: two real
FFTs per evaluation. The k_z = 0 plane carries no weight.

Virial: the SPME energy depends on the box only through C(k) (the mesh lives in fractional
coordinates and the moments are fixed in the lab frame), so W_ab = -dE/d(strain_ab) follows from
differentiating C(k) at fixed mesh charges; it is the Aguado-Madden dipolar formula of
REFERENCES.md with |S|^2 -> |b|^2 |Q^|^2 (tested against finite differences of the box).

Also here: ``real_space_cells``, a cell-list real-space term for z-aligned dipoles (the pair term
of two scalars), ``tune`` (parameters of least estimated time at a requested accuracy),
``dipolar_pme`` (real + PME reciprocal + self + surface) and ``choose_method``.

Units: SI throughout. Positions [m], box [m], mu [C m], alpha [1/m], prefactor [m/F]
(1/(4 pi eps0 eps_m)); energies [J], forces [N], virials [J]. Any consistent unit system works
(the benchmarks use reduced units with prefactor 1).

Thread independence: spreading is parallel over mesh x-planes (each thread writes its own planes,
particles visited in a fixed order), gathering is parallel over particles (each thread writes its
own rows), the real-space half list is parallel over a fixed number of row chunks (not threads),
each with its own force buffer for the reactions, summed in chunk order, and every energy/virial
is reduced serially over per-row arrays, so results are bit-identical for any number of Numba
threads (tests/test_pme.py).
"""
from __future__ import annotations

import itertools
import math
import threading
from dataclasses import dataclass

import numba
import numpy as np
import scipy.fft
from numba import njit, prange

from .efv import EFV

__all__ = [
    "PMEParams",
    "reciprocal",
    "real_space_cells",
    "self_energy",
    "dipolar_pme",
    "tune",
    "calibrate_cost",
    "force_scale",
    "choose_method",
    "estimate_real_error",
    "estimate_reciprocal_error",
    "bspline_moduli",
]

SQRT_PI = math.sqrt(math.pi)


# --------------------------------------------------------------------------------------------
# B-splines
# --------------------------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _bspline_row(w, p, theta, dtheta):
    """Cardinal B-spline weights theta[j] = M_p(w + j) and derivatives, j = 0..p-1, 0 <= w < 1.

    Recursion of Essmann et al. (1995) eqn 4.1: M_n(x) = x/(n-1) M_{n-1}(x) + (n-x)/(n-1) M_{n-1}(x-1).
    theta[j] multiplies the mesh point floor(u) - j.
    """
    # order 2: M_2(w) = 1 - |w - 1| on [0, 2] -> M_2(w) = w, M_2(w + 1) = 1 - w
    for j in range(p):
        theta[j] = 0.0
        dtheta[j] = 0.0
    theta[0] = w
    theta[1] = 1.0 - w
    for n in range(3, p + 1):
        if n == p:
            # derivative of M_p(x) = M_{p-1}(x) - M_{p-1}(x - 1), from the order p-1 weights
            dtheta[0] = theta[0]
            for j in range(1, p):
                dtheta[j] = theta[j] - theta[j - 1]
        # theta_n[j] = M_n(w + j) from theta_{n-1}[j] = M_{n-1}(w + j)
        inv = 1.0 / (n - 1)
        for j in range(n - 1, 0, -1):
            x = w + j
            theta[j] = inv * (x * theta[j] + (n - x) * theta[j - 1])
        theta[0] = inv * w * theta[0]
    if p == 2:
        dtheta[0] = 1.0
        dtheta[1] = -1.0


@njit(cache=True, inline="always")
def _bspline_into(w, p, th, dth, a, i):
    """_bspline_row writing into th[a, i, :], dth[a, i, :] (no temporaries in the hot loop)."""
    for j in range(p):
        th[a, i, j] = 0.0
    th[a, i, 0] = w
    th[a, i, 1] = 1.0 - w
    for n in range(3, p + 1):
        if n == p:
            dth[a, i, 0] = th[a, i, 0]
            for j in range(1, p):
                dth[a, i, j] = th[a, i, j] - th[a, i, j - 1]
        inv = 1.0 / (n - 1)
        for j in range(n - 1, 0, -1):
            x = w + j
            th[a, i, j] = inv * (x * th[a, i, j] + (n - x) * th[a, i, j - 1])
        th[a, i, 0] = inv * w * th[a, i, 0]


_COEF_CACHE: dict = {}


def _bspline_coeffs(p):
    """Polynomial coefficients in w (0 <= w < 1) of the mesh-ordered weights: th[t] =
    sum_k C[k, t] w^k = M_p(w + p - 1 - t) and dth[t] = sum_k D[k, t] w^k, from the recursion of
    _bspline_row carried out on polynomials in w (so the coefficients are the Taylor coefficients
    of M_p at the integers: modest sizes, no cancellation in Horner's rule for w in [0, 1))."""
    if p in _COEF_CACHE:
        return _COEF_CACHE[p]
    P = np.polynomial.polynomial
    th = [np.array([0.0, 1.0]), np.array([1.0, -1.0])]  # order 2: M_2(w) = w, M_2(w + 1) = 1 - w
    dth = None
    for n in range(3, p + 1):
        if n == p:
            dth = [th[0]] + [P.polysub(th[j], th[j - 1]) for j in range(1, p - 1)] + [-th[p - 2]]
        new = []
        for j in range(n):
            a = P.polymul([j, 1.0], th[j]) if j < n - 1 else np.zeros(1)
            b = P.polymul([n - j, -1.0], th[j - 1]) if j >= 1 else np.zeros(1)
            new.append(P.polyadd(a, b) / (n - 1))
        th = new
    C = np.zeros((p, p))
    D = np.zeros((p, p))
    for j in range(p):
        c = th[j]
        C[: len(c), p - 1 - j] = c
        d = dth[j]
        D[: len(d), p - 1 - j] = d
    _COEF_CACHE[p] = (C, D)
    return C, D


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _weights(pos, box, K, C, D, th, dth, base):
    """B-spline weights of every particle along the three axes (Horner's rule on the polynomial
    pieces of _bspline_coeffs; the three axes advance together, 3p independent chains per step);
    positions wrapped here. th[a, i, t] multiplies mesh point base[a, i] - (p - 1) + t."""
    n = pos.shape[0]
    p = C.shape[0]
    for i in prange(n):
        w0 = 0.0
        w1 = 0.0
        w2 = 0.0
        for a in range(3):
            s = pos[i, a] / box[a]
            s -= math.floor(s)
            u = s * K[a]
            b = int(math.floor(u))
            w = u - b
            if b >= K[a]:  # s == 1 - tiny rounds up to K
                b -= K[a]
            base[a, i] = b
            if a == 0:
                w0 = w
            elif a == 1:
                w1 = w
            else:
                w2 = w
        for t in range(p):
            c = C[p - 1, t]
            th[0, i, t] = c
            th[1, i, t] = c
            th[2, i, t] = c
            d = D[p - 2, t]
            dth[0, i, t] = d
            dth[1, i, t] = d
            dth[2, i, t] = d
        for k in range(p - 2, -1, -1):
            for t in range(p):
                c = C[k, t]
                th[0, i, t] = th[0, i, t] * w0 + c
                th[1, i, t] = th[1, i, t] * w1 + c
                th[2, i, t] = th[2, i, t] * w2 + c
        for k in range(p - 3, -1, -1):
            for t in range(p):
                d = D[k, t]
                dth[0, i, t] = dth[0, i, t] * w0 + d
                dth[1, i, t] = dth[1, i, t] * w1 + d
                dth[2, i, t] = dth[2, i, t] * w2 + d


_MODULI_CACHE: dict = {}


def bspline_moduli(K: int, p: int) -> np.ndarray:
    """|b(m)|^2 of Essmann eqn 4.4 for m = 0..K-1 (dimensionless).

    Where the denominator vanishes (odd p at the Nyquist index) the value is replaced by the mean of
    its neighbours, as mature SPME codes do; exp(-k^2/4alpha^2) is small there in any sane setting.
    """
    key = (int(K), int(p))
    if key in _MODULI_CACHE:
        return _MODULI_CACHE[key]
    # M_p at the integers 1..p-1
    th = np.zeros(p)
    dth = np.zeros(p)
    _bspline_row(0.0, p, th, dth)  # th[j] = M_p(j)
    m = np.arange(K)
    k = np.arange(p)
    den = np.abs(np.exp(2j * np.pi * np.outer(m, k) / K) @ th) ** 2
    out = np.empty(K)
    small = den < 1e-10
    out[~small] = 1.0 / den[~small]
    for i in np.nonzero(small)[0]:
        out[i] = 0.5 * (out[(i - 1) % K] + out[(i + 1) % K]) if not small[(i - 1) % K] else 0.0
    out.setflags(write=False)
    _MODULI_CACHE[key] = out
    return out


# --------------------------------------------------------------------------------------------
# Spreading, k-space, gathering
# --------------------------------------------------------------------------------------------
@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _spread(mu, base, th, K1, K2, K3, order_x, start_x, Q):
    """Q[m] = sum_j mu_j W(u_j - m), parallel over x-planes (each thread owns its planes).

    th[a, i, t] multiplies mesh point base[a, i] - (p - 1) + t. order_x: particles sorted by their
    x base index, start_x: bucket offsets (K1 + 1). Within a plane particles are added in that
    fixed order, so Q does not depend on the thread count. Each plane is accumulated in a buffer
    padded by p - 1 along z (no wrap in the innermost loop), then folded periodically into Q.
    """
    p = th.shape[2]
    for ix in prange(K1):
        P = np.zeros((K2, K3 + p - 1))
        for t in range(p):
            # particles whose x support contains plane ix at position t: base = ix + p - 1 - t
            b = (ix + p - 1 - t) % K1
            for s in range(start_x[b], start_x[b + 1]):
                i = order_x[s]
                wx = mu[i] * th[0, i, t]
                y0 = base[1, i] - (p - 1)
                z0 = base[2, i]  # padded column of mesh point base - (p - 1)
                thz = th[2, i]
                for ty in range(p):
                    iy = y0 + ty
                    if iy < 0:
                        iy += K2
                    wxy = wx * th[1, i, ty]
                    row = P[iy, z0:z0 + p]
                    for tz in range(p):
                        row[tz] += wxy * thz[tz]
        for iy in range(K2):
            for c in range(K3):
                Q[ix, iy, c] = P[iy, c + p - 1]
            for c in range(p - 1):
                Q[ix, iy, (c - p + 1) % K3] += P[iy, c]


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _kspace(Qh, gx, gy, gz, kx, ky, kz, alpha, c0, scale, K3, acc):
    """Multiply Qh by the influence function in place and accumulate energy and virial per x-plane.

    C(k) = c0 gx gy gz kz^2/k^2 with g = exp(-k^2/4 alpha^2) |b|^2 per axis, c0 = 2 pi / V.
    Energy E = sum_full C |Q^|^2; virial (Aguado-Madden, REFERENCES.md, |S|^2 -> |b|^2 |Q^|^2):
    W_ab = sum_full C |Q^|^2 [delta_ab - 2 k_a k_b (1/k^2 + 1/4 alpha^2) + 2 delta_az k_b / k_z].
    acc[ix, :] = (E, Wxx, Wyy, Wzz, Wxy, Wxz, Wyz, Wzx, Wzy) partial sums of plane ix.
    Qh is overwritten by scale * C * Qh (scale = 2 K1 K2 K3 so that irfftn gives dE/dQ).
    """
    n1, n2, n3 = Qh.shape
    inv4a2 = 0.25 / (alpha * alpha)
    for i in prange(n1):
        # plane sums in scalars (registers); the per-j parts that do not depend on l factored out
        s0 = 0.0
        sxx = 0.0
        syy = 0.0
        szz = 0.0
        sfxx = 0.0
        sfyy = 0.0
        sfzz = 0.0
        sfxy = 0.0
        sfxz = 0.0
        sfyz = 0.0
        sizx = 0.0
        sizy = 0.0
        kxi = kx[i]
        for j in range(n2):
            gxy = c0 * gx[i] * gy[j]
            kyj = ky[j]
            kxy2 = kxi * kxi + kyj * kyj
            ej = 0.0
            efz2 = 0.0
            efz = 0.0
            ef = 0.0
            eiz = 0.0
            for l in range(1, n3):  # k_z = 0 plane has no weight (k_z^2 factor)
                w = 2.0
                if 2 * l == K3:
                    w = 1.0
                kzl = kz[l]
                ik2 = 1.0 / (kxy2 + kzl * kzl)
                c = gxy * gz[l] * kzl * kzl * ik2
                q = Qh[i, j, l]
                e = w * c * (q.real * q.real + q.imag * q.imag)
                f = 2.0 * (ik2 + inv4a2)
                ej += e
                ef += e * f
                efz += e * f * kzl
                efz2 += e * f * kzl * kzl
                eiz += e / kzl
                Qh[i, j, l] = q * (scale * c)
            # l = 0 plane: zero weight
            Qh[i, j, 0] = 0.0
            s0 += ej
            sfxx += ef * kxi * kxi
            sfyy += ef * kyj * kyj
            sfzz += efz2
            sfxy += ef * kxi * kyj
            sfxz += efz * kxi
            sfyz += efz * kyj
            sizx += eiz * kxi
            sizy += eiz * kyj
        acc[i, 0] = s0
        acc[i, 1] = s0 - sfxx
        acc[i, 2] = s0 - sfyy
        acc[i, 3] = 3.0 * s0 - sfzz
        acc[i, 4] = -sfxy
        acc[i, 5] = -sfxz
        acc[i, 6] = -sfyz
        acc[i, 7] = -sfxz + 2.0 * sizx
        acc[i, 8] = -sfyz + 2.0 * sizy


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _gather(mu, base, th, dth, phi, sx, sy, sz, F):
    """F_i = -mu_i grad_i sum_m W(u_i - m) phi(m), parallel over particles (own rows).

    The z support of a particle is a contiguous row slice of phi unless it wraps (base < p - 1,
    a fraction (p - 1)/K3 of the particles), which takes the indexed loop.
    """
    n = mu.shape[0]
    p = th.shape[2]
    K1, K2, K3 = phi.shape
    for i in prange(n):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        x0 = base[0, i] - (p - 1)
        y0 = base[1, i] - (p - 1)
        z0 = base[2, i] - (p - 1)
        thz = th[2, i]
        dthz = dth[2, i]
        wrap = z0 < 0
        for tx in range(p):
            ix = x0 + tx
            if ix < 0:
                ix += K1
            wx = th[0, i, tx]
            dwx = dth[0, i, tx]
            for ty in range(p):
                iy = y0 + ty
                if iy < 0:
                    iy += K2
                ax = 0.0
                az = 0.0
                if not wrap:
                    row = phi[ix, iy, z0:z0 + p]
                    for tz in range(p):
                        v = row[tz]
                        ax += thz[tz] * v
                        az += dthz[tz] * v
                else:
                    for tz in range(p):
                        c = z0 + tz
                        if c < 0:
                            c += K3
                        v = phi[ix, iy, c]
                        ax += thz[tz] * v
                        az += dthz[tz] * v
                wy = th[1, i, ty]
                fx += dwx * wy * ax
                fy += wx * dth[1, i, ty] * ax
                fz += wx * wy * az
        F[i, 0] = -mu[i] * sx * fx
        F[i, 1] = -mu[i] * sy * fy
        F[i, 2] = -mu[i] * sz * fz


@njit(cache=True, nogil=True)
def _bucket_x(base, K1):
    """Counting sort of the particles by x base index (stable): (order, offsets (K1 + 1))."""
    n = base.shape[1]
    cnt = np.zeros(K1 + 1, dtype=np.int64)
    for i in range(n):
        cnt[base[0, i] + 1] += 1
    for b in range(K1):
        cnt[b + 1] += cnt[b]
    start = cnt.copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        b = base[0, i]
        order[cnt[b]] = i
        cnt[b] += 1
    return order, start


@njit(cache=True, nogil=True)
def _sum_planes(acc):
    tot = np.zeros(acc.shape[1])
    for i in range(acc.shape[0]):
        for a in range(acc.shape[1]):
            tot[a] += acc[i, a]
    return tot


_INFLUENCE_CACHE: dict = {}


def _influence_axes(mesh, box, alpha, p):
    """k vectors and per-axis factors exp(-k^2/4 alpha^2) |b(k)|^2 (cached: MD reuses them)."""
    key = (mesh, float(box[0]), float(box[1]), float(box[2]), alpha, p)
    out = _INFLUENCE_CACHE.get(key)
    if out is None:
        K1, K2, K3 = mesh
        kx = _kvectors(K1, box[0])
        ky = _kvectors(K2, box[1])
        kz = 2.0 * np.pi * np.arange(K3 // 2 + 1) / box[2]
        inv4a2 = 0.25 / alpha**2
        gx = np.exp(-kx**2 * inv4a2) * bspline_moduli(K1, p)
        gy = np.exp(-ky**2 * inv4a2) * bspline_moduli(K2, p)
        gz = np.exp(-kz**2 * inv4a2) * bspline_moduli(K3, p)[: K3 // 2 + 1]
        out = (kx, ky, kz, gx, gy, gz)
        for a in out:
            a.setflags(write=False)
        if len(_INFLUENCE_CACHE) > 16:
            _INFLUENCE_CACHE.clear()
        _INFLUENCE_CACHE[key] = out
    return out


_WORK = threading.local()


def _work(name, shape, dtype=np.float64):
    """A work array kept between calls, per Python thread (the concurrent real-space helper and
    the caller each have their own); contents undefined. Only for arrays that do not escape."""
    store = getattr(_WORK, "arrays", None)
    if store is None:
        store = _WORK.arrays = {}
    a = store.get(name)
    if a is None or a.shape != shape or a.dtype != dtype:
        a = np.empty(shape, dtype=dtype)
        store[name] = a
    return a


def _fft_sizes_ok(mesh):
    return all(int(k) >= 4 for k in mesh)


def _kvectors(K, L):
    m = np.fft.fftfreq(K, d=1.0 / K)  # 0, 1, ..., -K/2 (Nyquist taken as negative), ..., -1
    return 2.0 * np.pi * m / L


def _validate(positions, mu, box):
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    mu = np.ascontiguousarray(mu, dtype=np.float64)
    box = np.ascontiguousarray(box, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {positions.shape}")
    if mu.shape != (positions.shape[0],):
        raise ValueError(f"mu must have shape (N,) = ({positions.shape[0]},), got {mu.shape}")
    if box.shape != (3,) or not np.all(box > 0):
        raise ValueError(f"box must be three positive side lengths [m], got {box}")
    return positions, mu, box


def reciprocal(positions, mu, box, *, alpha, mesh, order, prefactor) -> EFV:
    """SPME reciprocal-space energy, forces and virial of z-aligned dipoles.

    Parameters
    ----------
    positions : (N, 3) array [m], any real values (wrapped internally).
    mu : (N,) array [C m], z-moments.
    box : (3,) array [m], orthorhombic periodic box.
    alpha : Ewald splitting parameter [1/m].
    mesh : three ints, mesh points per axis (>= max(4, order)); FFT-friendly sizes are fastest.
    order : B-spline order p (interpolation order; 3..12; p = 4..7 usual).
    prefactor : 1/(4 pi eps0 eps_m) [m/F].

    Returns
    -------
    EFV(energy [J], forces (N, 3) [N], virial (3, 3) [J]) of the reciprocal term
    (2 pi / V) sum_k exp(-k^2/4 alpha^2) k_z^2/k^2 |S(k)|^2, SPME-approximated.
    """
    positions, mu, box = _validate(positions, mu, box)
    mesh = tuple(int(k) for k in mesh)
    order = int(order)
    if len(mesh) != 3 or not _fft_sizes_ok(mesh):
        raise ValueError(f"mesh must be three ints >= 4, got {mesh}")
    if not 3 <= order <= 12:
        raise ValueError(f"order must be an int in 3..12, got {order}")
    if min(mesh) < order:
        raise ValueError(f"mesh {mesh} must be at least the B-spline order {order} along every axis")
    if not alpha > 0:
        raise ValueError(f"alpha must be > 0 [1/m], got {alpha}")
    n = positions.shape[0]
    if n == 0:
        return EFV(0.0, np.zeros((0, 3)), np.zeros((3, 3)))
    K1, K2, K3 = mesh
    p = order
    # work arrays, fully overwritten below, reused between calls (fresh MB-sized arrays page-fault:
    # about 3000 faults per call at N = 8192, 72^3, a large part of the reciprocal time)
    th = _work("th", (3, n, p))
    dth = _work("dth", (3, n, p))
    base = _work("base", (3, n), np.int64)
    Cw, Dw = _bspline_coeffs(p)  # [k, t]: coefficient of w^k in weight t
    _weights(positions, box, np.array(mesh, dtype=np.int64), Cw, Dw, th, dth, base)
    order_x, start_x = _bucket_x(base, K1)
    Q = _work("Q", (K1, K2, K3))
    _spread(mu, base, th, K1, K2, K3, order_x, start_x, Q)
    workers = numba.get_num_threads()  # scipy.fft threads follow the Numba thread count
    Qh = scipy.fft.rfftn(Q, workers=workers, overwrite_x=True)
    kx, ky, kz, gx, gy, gz = _influence_axes(mesh, box, float(alpha), p)
    V = float(np.prod(box))
    acc = np.empty((K1, 9))
    _kspace(Qh, gx, gy, gz, kx, ky, kz, float(alpha), 2.0 * np.pi / V, 2.0 * K1 * K2 * K3, K3, acc)
    phi = scipy.fft.irfftn(Qh, s=mesh, workers=workers, overwrite_x=True)
    F = _work("F_rec", (n, 3))  # returned as prefactor * F (a new array)
    _gather(mu, base, th, dth, np.ascontiguousarray(phi), K1 / box[0], K2 / box[1], K3 / box[2], F)
    tot = _sum_planes(acc)  # serial, fixed-order reduction over planes
    W = np.array([[tot[1], tot[4], tot[5]],
                  [tot[4], tot[2], tot[6]],
                  [tot[7], tot[8], tot[3]]])
    return EFV(float(prefactor * tot[0]), prefactor * F, prefactor * W)


# --------------------------------------------------------------------------------------------
# erfc(x) = exp(-x^2) erfcx(x): the real-space loop computes exp(-x^2) anyway, and erfcx is smooth,
# so a cubic-Hermite table of erfcx (h = 1/256 on [0, 8]: interpolation error < 1e-11 relative,
# checked in tests/test_pme.py against scipy.special.erfc) replaces the libm erfc call per pair.
# Beyond x = 8 the term is below 1e-28 and math.erfc is used.
_ERFCX_H = 1.0 / 256.0
_ERFCX_XMAX = 8.0


def _erfcx_table():
    from scipy.special import erfcx

    x = np.arange(0.0, _ERFCX_XMAX + 2 * _ERFCX_H, _ERFCX_H)
    f = erfcx(x)
    df = 2.0 * x * f - 2.0 / SQRT_PI
    h = _ERFCX_H
    f0, f1, d0, d1 = f[:-1], f[1:], df[:-1] * h, df[1:] * h
    # p(t) = c0 + c1 t + c2 t^2 + c3 t^3 on t in [0, 1]
    c0 = f0
    c1 = d0
    c2 = 3 * (f1 - f0) - 2 * d0 - d1
    c3 = 2 * (f0 - f1) + d0 + d1
    return np.ascontiguousarray(np.stack([c0, c1, c2, c3], axis=1))


_ERFCX_TAB = _erfcx_table()


@njit(cache=True, inline="always")
def _erfc_from_exp(x, ex, tab):
    """erfc(x) for x >= 0 given ex = exp(-x^2), via the erfcx table."""
    u = x * 256.0
    k = int(u)
    if k >= tab.shape[0] - 1:
        return math.erfc(x)
    t = u - k
    return ex * (tab[k, 0] + t * (tab[k, 1] + t * (tab[k, 2] + t * tab[k, 3])))


# --------------------------------------------------------------------------------------------
# Real space with cell lists, z-aligned dipoles
# --------------------------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _stencil(nc, csize, rc):
    """Neighbour cells of every cell, each unordered cell pair listed once.

    Cells are at least r_cut/2 wide, so offsets reach +-2; offsets whose gap to the home cell is
    >= r_cut are dropped. With >= 5 cells along every axis the half shell (offsets
    lexicographically >= 0) lists each pair once and balances the work between cells; with fewer
    cells (offsets wrap onto the same cell) the full shell is deduplicated and a pair is kept by
    the lower cell index. The home cell is always first. Returns (table padded with -1, counts).
    """
    n0, n1, n2 = nc[0], nc[1], nc[2]
    ncell = n0 * n1 * n2
    half = n0 >= 5 and n1 >= 5 and n2 >= 5
    out = -np.ones((ncell, 125), dtype=np.int64)
    cnt = np.zeros(ncell, dtype=np.int64)
    rc2 = rc * rc
    seen = np.zeros(ncell, dtype=np.int64) - 1
    for c in range(ncell):
        cx = c // (n1 * n2)
        cy = (c // n2) % n1
        cz = c % n2
        out[c, 0] = c
        cnt[c] = 1
        seen[c] = c
        for ox in range(-2, 3):
            gx = max(abs(ox) - 1, 0) * csize[0]
            for oy in range(-2, 3):
                gy = max(abs(oy) - 1, 0) * csize[1]
                for oz in range(-2, 3):
                    gz = max(abs(oz) - 1, 0) * csize[2]
                    if gx * gx + gy * gy + gz * gz >= rc2:
                        continue
                    if half and not (ox > 0 or (ox == 0 and (oy > 0 or (oy == 0 and oz > 0)))):
                        continue
                    cc = (((cx + ox) % n0) * n1 + (cy + oy) % n1) * n2 + (cz + oz) % n2
                    if seen[cc] == c or (not half and cc < c):
                        continue
                    seen[cc] = c
                    out[c, cnt[c]] = cc
                    cnt[c] += 1
    return out[:, : cnt.max()], cnt


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _real_pairs(xs, ys, zs, ms, cell_of, cstart, sten, scnt, L, alpha, rc, cap,
                Fs, es, ws, nbr, pf, nnb, tab, bad):
    """Half-list pass over the cell list; arrays sorted by cell (index order = cell order).

    Pair term for z-moments (REFERENCES.md, mu = mu e_z): U = mu_i mu_j (B - z^2 C),
    F_i = mu_i mu_j [(C - z^2 D) r + 2 C z e_z]. Each pair (i < j by cell, then index) is computed
    once, by the thread that owns row i: energy, virial and F_i go to row i, and the reaction
    -F_ij is stored in row i of the pair buffer (nbr, pf) for a serial scatter afterwards.
    Returns the largest neighbour count seen (> cap means the buffer overflowed).
    """
    n = xs.shape[0]
    rc2 = rc * rc
    a2 = alpha * alpha
    c2 = 2.0 * alpha / math.sqrt(math.pi)
    Lx, Ly, Lz = L[0], L[1], L[2]
    hx, hy, hz = 0.5 * Lx, 0.5 * Ly, 0.5 * Lz
    for i in prange(n):
        c = cell_of[i]
        xi = xs[i]
        yi = ys[i]
        zi = zs[i]
        mi = ms[i]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        e = 0.0
        wxx = 0.0
        wyy = 0.0
        wzz = 0.0
        wxy = 0.0
        wxz = 0.0
        wyz = 0.0
        wzx = 0.0
        wzy = 0.0
        k = 0
        nb = 0
        for t in range(scnt[c]):
            cc = sten[c, t]
            j0 = cstart[cc]
            if cc == c:
                j0 = i + 1
            for j in range(j0, cstart[cc + 1]):
                dx = xi - xs[j]
                dy = yi - ys[j]
                dz = zi - zs[j]
                if dx > hx:
                    dx -= Lx
                elif dx < -hx:
                    dx += Lx
                if dy > hy:
                    dy -= Ly
                elif dy < -hy:
                    dy += Ly
                if dz > hz:
                    dz -= Lz
                elif dz < -hz:
                    dz += Lz
                r2 = dx * dx + dy * dy + dz * dz
                if r2 >= rc2:
                    continue
                if r2 == 0.0:  # coincident dipoles: reported by the wrapper
                    nb += 1
                    continue
                r = math.sqrt(r2)
                ir = 1.0 / r
                inv2 = ir * ir
                ar2 = a2 * r2
                ex = math.exp(-ar2)
                g = c2 * r * ex
                ec = _erfc_from_exp(alpha * r, ex, tab)
                ir3 = inv2 * ir
                B = (ec + g) * ir3
                C = (3.0 * ec + g * (3.0 + 2.0 * ar2)) * ir3 * inv2
                D = (15.0 * ec + g * (15.0 + ar2 * (10.0 + 4.0 * ar2))) * ir3 * inv2 * inv2
                mm = mi * ms[j]
                z2 = dz * dz
                e += mm * (B - z2 * C)
                tt = mm * (C - z2 * D)
                gx_ = tt * dx
                gy_ = tt * dy
                gz_ = tt * dz + 2.0 * mm * C * dz
                fx += gx_
                fy += gy_
                fz += gz_
                wxx += dx * gx_
                wyy += dy * gy_
                wzz += dz * gz_
                wxy += dx * gy_
                wxz += dx * gz_
                wyz += dy * gz_
                wzx += dz * gx_
                wzy += dz * gy_
                if k < cap:
                    nbr[i, k] = j
                    pf[i, k, 0] = gx_
                    pf[i, k, 1] = gy_
                    pf[i, k, 2] = gz_
                k += 1
        nnb[i] = k
        bad[i] = nb
        Fs[i, 0] = fx
        Fs[i, 1] = fy
        Fs[i, 2] = fz
        es[i] = e
        ws[i, 0] = wxx
        ws[i, 1] = wyy
        ws[i, 2] = wzz
        ws[i, 3] = wxy
        ws[i, 4] = wxz
        ws[i, 5] = wyz
        ws[i, 6] = wzx
        ws[i, 7] = wzy


@njit(cache=True, nogil=True)
def _scatter_and_sum(Fs, es, ws, nbr, pf, nnb):
    """Serial, fixed-order reactions F_j -= F_ij and energy/virial sums (thread-count independent)."""
    n = Fs.shape[0]
    for i in range(n):
        for k in range(nnb[i]):
            j = nbr[i, k]
            Fs[j, 0] -= pf[i, k, 0]
            Fs[j, 1] -= pf[i, k, 1]
            Fs[j, 2] -= pf[i, k, 2]
    e = 0.0
    w = np.zeros(8)
    for i in range(n):
        e += es[i]
        for a in range(8):
            w[a] += ws[i, a]
    return e, w



# --------------------------------------------------------------------------------------------
# Real space, fast path (every axis has >= 5 cells): z-rows of cells, branch-free images,
# tabulated radial functions, deterministic parallel reactions.
#
# The pair functions of REFERENCES.md are B = b(x)/r^3, C = c(x)/r^5, D = d(x)/r^7 with x = alpha r
# and b = erfc + g, c = 3 erfc + g (3 + 2x^2), d = 15 erfc + g (15 + 10x^2 + 4x^4),
# g = (2/sqrt(pi)) x exp(-x^2): smooth bounded functions of x, tabulated with cubic Hermite
# interpolation (h = 1/256 on [0, 8]; absolute error < 1e-11 of their value at 0, checked in
# tests/test_pme.py against scipy), so a pair costs one sqrt and one division instead of exp + erfc.
def _bcd_table():
    from scipy.special import erfc

    h = _ERFCX_H
    x = np.arange(0.0, _ERFCX_XMAX + 2 * h, h)
    ex = np.exp(-x * x)
    g = 2.0 / SQRT_PI * x * ex
    e = erfc(x)
    de = -2.0 / SQRT_PI * ex
    dg = 2.0 / SQRT_PI * ex * (1.0 - 2.0 * x * x)
    f = [e + g, 3 * e + g * (3 + 2 * x * x), 15 * e + g * (15 + x * x * (10 + 4 * x * x))]
    df = [de + dg, 3 * de + dg * (3 + 2 * x * x) + g * 4 * x,
          15 * de + dg * (15 + x * x * (10 + 4 * x * x)) + g * (20 * x + 16 * x**3)]
    cols = []
    for fi, dfi in zip(f, df):
        f0, f1, d0, d1 = fi[:-1], fi[1:], dfi[:-1] * h, dfi[1:] * h
        cols += [f0, d0, 3 * (f1 - f0) - 2 * d0 - d1, 2 * (f0 - f1) + d0 + d1]
    return np.ascontiguousarray(np.stack(cols, axis=1))


_BCD_TAB = _bcd_table()

# Reactions of the half list go to a per-chunk force buffer; chunks are fixed row ranges (not
# threads) and are summed in chunk order, so forces do not depend on the thread count.
_REAL_CHUNKS = 8
_ROW_ZCELLS = 4  # fast path: cells >= r_cut/2 across, >= r_cut/_ROW_ZCELLS along the z-rows
_ROW_MAX_CELLS_PER_PARTICLE = 2.0


@njit(cache=True, nogil=True)
def _row_stencil(nc, csize, rc, q, qz):
    """Half shell as z-rows of cells: (ox, oy, oz_lo, oz_hi), offsets -q..q in x, y (cells >= r_cut/q)
    and -qz..qz in z (cells >= r_cut/qz), the home row first (oz from 0: the home cell, then j > i).
    Rows/ends whose gap to the home cell is >= r_cut are dropped (fine z cells prune each row to
    the cut sphere). Offsets are unwrapped (each image its own shift): needs >= q (qz) cells along
    x, y (z) and r_cut <= L/2, so that one image per pair lies inside r_cut."""
    out = np.zeros(((q + 1) * (2 * q + 1), 4), dtype=np.int64)
    nr = 0
    rc2 = rc * rc
    for ox in range(0, q + 1):
        gx = max(abs(ox) - 1, 0) * csize[0]
        for oy in range(-q, q + 1):
            if ox == 0 and oy < 0:
                continue
            gy = max(abs(oy) - 1, 0) * csize[1]
            lo = qz + 1
            hi = -qz - 1
            for oz in range(-qz, qz + 1):
                if ox == 0 and oy == 0 and oz < 0:
                    continue
                gz = max(abs(oz) - 1, 0) * csize[2]
                if gx * gx + gy * gy + gz * gz < rc2:
                    lo = min(lo, oz)
                    hi = max(hi, oz)
            if hi >= lo:
                out[nr, 0] = ox
                out[nr, 1] = oy
                out[nr, 2] = lo
                out[nr, 3] = hi
                nr += 1
    return out[:nr]


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _real_rows(xs, ys, zs, ms, cxyz, cstart, nc, csize, rows, L, alpha, rc, tab, R, es, ws, bad, c0, c1):
    """Half-list real space over z-rows of cells, chunks c0 .. c1-1 of the rows; arrays sorted by
    cell (z fastest). A chunk's results do not depend on which call or thread computes it.

    Row i collects the pairs with j in its half shell (each pair once): pass 1 tests the contiguous
    particle range of each z-row with the periodic shift of the row known (no minimum-image
    branches) and compacts the pairs inside r_cut; pass 2 evaluates them from the table.
    F_i and the reactions -F_ij go to R[chunk], energy/virial to row i of es/ws.
    """
    n = xs.shape[0]
    nch = R.shape[0]
    n0, n1, n2 = nc[0], nc[1], nc[2]
    Lx, Ly, Lz = L[0], L[1], L[2]
    rc2 = rc * rc
    a256 = alpha * 256.0
    csx, csy = csize[0], csize[1]
    icsz = 1.0 / csize[2]
    zpad = 1e-9 * csize[2]  # rounding margin: a cell the window touches is never missed
    for ch in prange(c0, c1):
        i0 = (ch * n) // nch
        i1 = ((ch + 1) * n) // nch
        Rc = R[ch]
        for i in range(n):
            Rc[i, 0] = 0.0
            Rc[i, 1] = 0.0
            Rc[i, 2] = 0.0
        bj = np.empty(n + 1, dtype=np.int64)
        bx = np.empty(n + 1)
        by = np.empty(n + 1)
        bz = np.empty(n + 1)
        br = np.empty(n + 1)
        bB = np.empty(n + 1)
        bC = np.empty(n + 1)
        bD = np.empty(n + 1)
        for i in range(i0, i1):
            xi = xs[i]
            yi = ys[i]
            zi = zs[i]
            cx = cxyz[i, 0]
            cy = cxyz[i, 1]
            cz = cxyz[i, 2]
            m = 0
            for r in range(rows.shape[0]):
                ax = cx + rows[r, 0]
                sx = 0.0
                if ax >= n0:
                    ax -= n0
                    sx = Lx
                ay = cy + rows[r, 1]
                sy = 0.0
                if ay >= n1:
                    ay -= n1
                    sy = Ly
                elif ay < 0:
                    ay += n1
                    sy = -Ly
                rowbase = (ax * n1 + ay) * n2
                # this particle's distance to the row's column across z -> its z window
                ox = rows[r, 0]
                oy = rows[r, 1]
                gx = 0.0
                if ox > 0:
                    gx = max((cx + ox) * csx - xi, 0.0)
                gy = 0.0
                if oy > 0:
                    gy = max((cy + oy) * csy - yi, 0.0)
                elif oy < 0:
                    gy = max(yi - (cy + oy + 1) * csy, 0.0)
                h2 = rc2 - gx * gx - gy * gy
                if h2 <= 0.0:
                    continue
                h = math.sqrt(h2) + zpad
                z_hi = min(cz + rows[r, 3], int(math.floor((zi + h) * icsz)))  # inclusive
                if r == 0:
                    z_lo = cz  # home row: from the home cell (j > i there)
                    z_hi = max(z_hi, cz)
                else:
                    z_lo = max(cz + rows[r, 2], int(math.floor((zi - h) * icsz)))
                    if z_hi < z_lo:
                        continue
                # up to three z pieces: below 0 (shift -Lz), inside, above n2 - 1 (shift +Lz)
                for piece in range(3):
                    if piece == 0:
                        if z_lo >= 0:
                            continue
                        a = z_lo + n2
                        b = min(z_hi, -1) + n2
                        sz = -Lz
                    elif piece == 1:
                        a = max(z_lo, 0)
                        b = min(z_hi, n2 - 1)
                        sz = 0.0
                        if a > b:
                            continue
                    else:
                        if z_hi < n2:
                            continue
                        a = max(z_lo, n2) - n2
                        b = z_hi - n2
                        sz = Lz
                    j0 = cstart[rowbase + a]
                    j1 = cstart[rowbase + b + 1]
                    if r == 0 and piece == 1 and a == cz:
                        j0 = i + 1  # home cell: j > i only
                    xo = xi - sx
                    yo = yi - sy
                    zo = zi - sz
                    for j in range(j0, j1):
                        dx = xo - xs[j]
                        dy = yo - ys[j]
                        dz = zo - zs[j]
                        r2 = dx * dx + dy * dy + dz * dz
                        bj[m] = j
                        bx[m] = dx
                        by[m] = dy
                        bz[m] = dz
                        if r2 < rc2:
                            m += 1
            mi = ms[i]
            fx = 0.0
            fy = 0.0
            fz = 0.0
            e = 0.0
            wxx = 0.0
            wyy = 0.0
            wzz = 0.0
            wxy = 0.0
            wxz = 0.0
            wyz = 0.0
            wzx = 0.0
            wzy = 0.0
            nb = 0
            # stage A (no gathers, vectorisable): 1/r; short dependency chains in stage B
            for q in range(m):
                r2 = bx[q] * bx[q] + by[q] * by[q] + bz[q] * bz[q]
                if r2 == 0.0:  # coincident dipoles: reported by the wrapper
                    nb += 1
                    r2 = rc2  # any finite value; the wrapper raises
                br[q] = 1.0 / math.sqrt(r2)
            # stage B: table look-up of b, c, d (x = alpha r < alpha r_cut, inside the table)
            for q in range(m):
                ir = br[q]
                u = (bx[q] * bx[q] + by[q] * by[q] + bz[q] * bz[q]) * ir * a256
                k = int(u)
                t = u - k
                inv2 = ir * ir
                ir3 = inv2 * ir
                bB[q] = (tab[k, 0] + t * (tab[k, 1] + t * (tab[k, 2] + t * tab[k, 3]))) * ir3
                bC[q] = (tab[k, 4] + t * (tab[k, 5] + t * (tab[k, 6] + t * tab[k, 7]))) * ir3 * inv2
                bD[q] = (tab[k, 8] + t * (tab[k, 9] + t * (tab[k, 10] + t * tab[k, 11]))) * ir3 * inv2 * inv2
            # stage C: pair forces, energy, virial, reactions
            for q in range(m):
                j = bj[q]
                dx = bx[q]
                dy = by[q]
                dz = bz[q]
                B = bB[q]
                C = bC[q]
                D = bD[q]
                mm = mi * ms[j]
                z2 = dz * dz
                e += mm * (B - z2 * C)
                tt = mm * (C - z2 * D)
                gx_ = tt * dx
                gy_ = tt * dy
                gz_ = tt * dz + 2.0 * mm * C * dz
                fx += gx_
                fy += gy_
                fz += gz_
                wxx += dx * gx_
                wyy += dy * gy_
                wzz += dz * gz_
                wxy += dx * gy_
                wxz += dx * gz_
                wyz += dy * gz_
                wzx += dz * gx_
                wzy += dz * gy_
                Rc[j, 0] -= gx_
                Rc[j, 1] -= gy_
                Rc[j, 2] -= gz_
            bad[i] = nb
            Rc[i, 0] += fx
            Rc[i, 1] += fy
            Rc[i, 2] += fz
            es[i] = e
            ws[i, 0] = wxx
            ws[i, 1] = wyy
            ws[i, 2] = wzz
            ws[i, 3] = wxy
            ws[i, 4] = wxz
            ws[i, 5] = wyz
            ws[i, 6] = wzx
            ws[i, 7] = wzy


@njit(cache=True, nogil=True, parallel=True)
def _reduce_chunks(R, order, F):
    """F[order[i]] = sum_c R[c, i] in chunk order (parallel over particles, own rows)."""
    nch = R.shape[0]
    n = R.shape[1]
    for i in prange(n):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for c in range(nch):
            fx += R[c, i, 0]
            fy += R[c, i, 1]
            fz += R[c, i, 2]
        o = order[i]
        F[o, 0] = fx
        F[o, 1] = fy
        F[o, 2] = fz


@njit(cache=True, nogil=True)
def _sum_rows(es, ws):
    """Serial fixed-order energy/virial sums over rows."""
    e = 0.0
    w = np.zeros(8)
    for i in range(es.shape[0]):
        e += es[i]
        for a in range(8):
            w[a] += ws[i, a]
    return e, w



@njit(cache=True, nogil=True)
def _cell_sort(positions, mu, box, nc):
    """Wrap positions into the box and counting-sort them by cell (z fastest); serial, O(N).

    Returns xs, ys, zs, ms (sorted, wrapped [m]), cell index triples (N, 3), cell offsets
    cstart (n_cells + 1) and order (sorted -> original index); ties keep the input order.
    """
    n = positions.shape[0]
    n0, n1, n2 = nc[0], nc[1], nc[2]
    ncell = n0 * n1 * n2
    cell = np.empty(n, dtype=np.int64)
    cidx = np.empty((n, 3), dtype=np.int64)
    wp = np.empty((n, 3))
    cnt = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(n):
        for a in range(3):
            s = positions[i, a] / box[a]
            s -= math.floor(s)
            c = int(s * nc[a])
            if c >= nc[a]:
                c = nc[a] - 1
            cidx[i, a] = c
            wp[i, a] = s * box[a]
        c = (cidx[i, 0] * n1 + cidx[i, 1]) * n2 + cidx[i, 2]
        cell[i] = c
        cnt[c + 1] += 1
    for c in range(ncell):
        cnt[c + 1] += cnt[c]
    cstart = cnt.copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cell[i]
        order[cnt[c]] = i
        cnt[c] += 1
    xs = np.empty(n)
    ys = np.empty(n)
    zs = np.empty(n)
    ms = np.empty(n)
    cs = np.empty((n, 3), dtype=np.int64)
    for k in range(n):
        i = order[k]
        xs[k] = wp[i, 0]
        ys[k] = wp[i, 1]
        zs[k] = wp[i, 2]
        ms[k] = mu[i]
        cs[k, 0] = cidx[i, 0]
        cs[k, 1] = cidx[i, 1]
        cs[k, 2] = cidx[i, 2]
    return xs, ys, zs, ms, cs, cstart, order


_STENCIL_CACHE: dict = {}
_CAP_HINT: dict = {}


def real_space_cells(positions, mu, box, *, alpha, r_cut, prefactor) -> EFV:
    """Real-space Ewald term of z-aligned dipoles with a cell list (minimum image).

    U = sum_{i<j, r<r_cut} mu_i mu_j (B(r) - z^2 C(r)) with the B, C of REFERENCES.md.
    positions [m], mu [C m], box [m], alpha [1/m], r_cut [m] (<= half the shortest side),
    prefactor [m/F]. Returns EFV [J, N, J]. Same physics as ``ewald.real_space``, but each pair
    is evaluated once (half list). Fast path (cells of >= r_cut/2 across, r_cut/4 along z, not
    many more cells than particles): ``_real_rows``,
    reactions in fixed chunk buffers; otherwise a general stencil with a serial reaction scatter.
    """
    positions, mu, box = _validate(positions, mu, box)
    layout = _real_layout(positions.shape[0], box, alpha, r_cut)
    plan = _fast_plan(positions, mu, box, layout, alpha, r_cut)
    if plan is not None:
        plan.run(0, _REAL_CHUNKS)
        return plan.finish(prefactor)
    _, nc, _, key = layout
    n = positions.shape[0]
    sten, scnt = _STENCIL_CACHE[key]
    s = positions / box
    s -= np.floor(s)
    cidx = np.minimum((s * nc).astype(np.int64), nc - 1)
    cell = (cidx[:, 0] * nc[1] + cidx[:, 1]) * nc[2] + cidx[:, 2]
    order = np.argsort(cell, kind="stable")
    cell_sorted = cell[order]
    cstart = np.searchsorted(cell_sorted, np.arange(int(np.prod(nc)) + 1)).astype(np.int64)
    ps = s[order] * box
    xs = np.ascontiguousarray(ps[:, 0])
    ys = np.ascontiguousarray(ps[:, 1])
    zs = np.ascontiguousarray(ps[:, 2])
    ms = np.ascontiguousarray(mu[order])
    rho = n / float(np.prod(box))
    # half-list rows hold about half the neighbours; random positions fluctuate well above that
    cap = max(int(0.8 * rho * 4.0 / 3.0 * math.pi * r_cut**3) + 40, _CAP_HINT.get((n, float(r_cut)), 0))
    while True:
        Fs = np.empty((n, 3))
        es = np.empty(n)
        ws = np.empty((n, 8))
        nbr = np.empty((n, cap), dtype=np.int64)
        pf = np.empty((n, cap, 3))
        nnb = np.empty(n, dtype=np.int64)
        bad = np.empty(n, dtype=np.int64)
        _real_pairs(xs, ys, zs, ms, cell_sorted, cstart, sten, scnt, box, float(alpha),
                    float(r_cut), cap, Fs, es, ws, nbr, pf, nnb, _ERFCX_TAB, bad)
        if bad.any():
            i = int(order[int(np.argmax(bad > 0))])
            raise ValueError(f"positions overlap exactly: particle {i} coincides with another particle "
                             "(or its periodic image); point dipoles need distinct positions")
        kmax = int(nnb.max()) if n else 0
        if kmax <= cap:
            break
        cap = kmax + 8  # rare: a dense spot; redo with room for it (remembered below)
        if len(_CAP_HINT) > 64:
            _CAP_HINT.clear()
        _CAP_HINT[(n, float(r_cut))] = cap
    e, w = _scatter_and_sum(Fs, es, ws, nbr, pf, nnb)
    F = np.empty((n, 3))
    F[order] = Fs
    W = np.array([[w[0], w[3], w[4]],
                  [w[3], w[1], w[5]],
                  [w[6], w[7], w[2]]])
    return EFV(float(prefactor * e), prefactor * F, prefactor * W)


def _real_layout(n, box, alpha, r_cut):
    """Cell layout of real_space_cells: (fast, nc, csize, stencil-cache key); fills the cache."""
    if not (r_cut > 0 and r_cut <= 0.5 * box.min() * (1 + 1e-12)):
        raise ValueError(f"r_cut must be in (0, min(box)/2 = {0.5 * box.min():g}] [m], got {r_cut}")
    if not alpha > 0:
        raise ValueError(f"alpha must be > 0 [1/m], got {alpha}")
    # fast path (_real_rows): cells >= r_cut/2 across and >= r_cut/4 along z (the z-rows are then
    # pruned closer to the cut sphere), when there are enough cells per axis for distinct offsets
    # and not many more cells than particles; else r_cut/2 along z; the general stencil covers the rest
    q = 2
    for qz in (_ROW_ZCELLS, 2):
        nc = np.floor(np.array([q, q, qz]) * box / r_cut).astype(np.int64)
        # (offsets are unwrapped, each with its own periodic shift, and r_cut <= L/2 leaves one
        # image per pair inside r_cut, so offsets reaching the same cell twice are fine; >= q (qz)
        # cells keep every offset within one wrap)
        if (nc[:2].min() >= q and nc[2] >= qz
                and nc.prod() <= max(_ROW_MAX_CELLS_PER_PARTICLE * n, 125 * qz / q)):
            break
    else:
        q = 0
    # the fast path reads b, c, d from the table only (x = alpha r < alpha r_cut < 8 - h)
    fast = q >= 2 and alpha * r_cut * 256.0 < _BCD_TAB.shape[0] - 2
    if not fast:
        nc = np.maximum(np.floor(2.0 * box / r_cut).astype(np.int64), 1)
        # cap the number of cells for sparse systems (memory of the stencil table)
        while nc.prod() > max(125, 2 * n) and nc.max() > 5:
            nc = np.where(nc == nc.max(), np.maximum(5, nc // 2), nc)
    csize = box / nc
    key = (fast, q, qz, tuple(nc), tuple(np.round(csize, 12)), float(r_cut))
    if key not in _STENCIL_CACHE:
        if len(_STENCIL_CACHE) > 32:
            _STENCIL_CACHE.clear()
        _STENCIL_CACHE[key] = (_row_stencil(nc, csize, float(r_cut), q, qz) if fast
                               else _stencil(nc, csize, float(r_cut)))
    return fast, nc, csize, key


def _fast_plan(positions, mu, box, layout, alpha, r_cut):
    """A _RowsPlan for a fast-path layout of ``_real_layout``, else None (general stencil)."""
    fast, nc, csize, key = layout
    if not fast:
        return None
    return _RowsPlan(positions, mu, box, nc, csize, _STENCIL_CACHE[key], float(alpha), float(r_cut))


class _RowsPlan:
    """One fast-path real-space evaluation: cell-sorted arrays and result buffers (the caller
    thread's work arrays), computed chunk by chunk by ``run`` (from any threads, each chunk once)
    and summed in a fixed order by ``finish``, so the bits never depend on who ran which chunk."""

    def __init__(self, positions, mu, box, nc, csize, rows, alpha, r_cut):
        n = positions.shape[0]
        self.n, self.box = n, box
        self.xs, self.ys, self.zs, self.ms, self.cs, self.cstart, self.order = _cell_sort(positions, mu, box, nc)
        self.nc, self.csize, self.rows, self.alpha, self.r_cut = nc, csize, rows, alpha, r_cut
        self.R = _work("R", (_REAL_CHUNKS, n, 3))  # each chunk zeroes its own buffer
        self.es = _work("es", (n,))
        self.ws = _work("ws", (n, 8))
        self.bad = _work("bad", (n,), np.int64)

    def run(self, c0, c1):
        _real_rows(self.xs, self.ys, self.zs, self.ms, self.cs, self.cstart, self.nc, self.csize,
                   self.rows, self.box, self.alpha, self.r_cut, _BCD_TAB, self.R, self.es, self.ws,
                   self.bad, c0, c1)

    def finish(self, prefactor) -> EFV:
        if self.bad.any():
            i = int(self.order[int(np.argmax(self.bad > 0))])
            raise ValueError(f"positions overlap exactly: particle {i} coincides with another particle "
                             "(or its periodic image); point dipoles need distinct positions")
        F = _work("F_real", (self.n, 3))  # returned as prefactor * F (a new array)
        _reduce_chunks(self.R, self.order, F)
        e, w = _sum_rows(self.es, self.ws)
        W = np.array([[w[0], w[3], w[4]],
                      [w[3], w[1], w[5]],
                      [w[6], w[7], w[2]]])
        return EFV(float(prefactor * e), prefactor * F, prefactor * W)


def self_energy(mu, *, alpha, prefactor) -> float:
    """Ewald self energy -(2 alpha^3 / (3 sqrt(pi))) sum mu^2 [J] (alpha [1/m], mu [C m])."""
    return float(-prefactor * 2.0 * alpha**3 / (3.0 * SQRT_PI) * np.dot(mu, mu))


# --------------------------------------------------------------------------------------------
# Parameters, error estimates, tuning
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PMEParams:
    """Parameters of a dipolar SPME evaluation.

    alpha [1/m], r_cut [m], mesh (3 ints), order (B-spline order), est_force_error [N] absolute
    RMS force error estimate, est_time_ms [ms] cost-model estimate (1 thread, this machine),
    accuracy [1] the relative target the parameters were tuned for. concurrent: how ``dipolar_pme``
    uses >= 2 Numba threads: True runs real space and reciprocal concurrently (one thread each),
    False runs each stage data-parallel, None (default) decides by N (``TASK_SPLIT_MAX_N``). Both
    give the bits of a 1-thread evaluation; ``tune(threads=2)`` picks the cheaper one.
    """

    alpha: float
    r_cut: float
    mesh: tuple
    order: int
    est_force_error: float = float("nan")
    est_time_ms: float = float("nan")
    accuracy: float = float("nan")
    concurrent: bool | None = None


# Wang-Holm's real-space estimate assumes random orientations and positions. Measured for z-aligned
# dipoles: 0.75-1.0x the true error at random positions (Engineer A, tests/test_ewald.py), and
# 0.5x on the perturbed BCC lattices of pipeline/bench.py (alpha r_c = 3.6-4.1; the truncated
# lattice tail is systematic), so it is multiplied by this factor to stay conservative on both.
REAL_SAFETY = 2.2


def estimate_real_error(box, n, mu_rms, *, alpha, r_cut, prefactor) -> float:
    """Wang-Holm (2001) real-space RMS force error [N] (REFERENCES.md), M^2 = n mu_rms^2,
    times REAL_SAFETY (measured for aligned dipoles, see above)."""
    V = float(np.prod(box))
    M2 = n * mu_rms**2
    x = alpha * r_cut
    C = 4 * x**4 + 6 * x**2 + 3
    D = 8 * x**6 + 20 * x**4 + 30 * x**2 + 15
    val = 13.0 / 6.0 * C**2 + 2.0 / 15.0 * D**2 - 13.0 / 15.0 * C * D
    return float(REAL_SAFETY * prefactor * M2 / math.sqrt(V * alpha**4 * r_cut**9 * n)
                 * math.sqrt(max(val, 0.0)) * math.exp(-x * x))


# Empirical SPME reciprocal force error, calibrated against the exact Ewald k-sum
# (kernel.ewald.reciprocal) for N = 1024 uniformly random dipoles in a cube of side 8 (d = 0.79)
# (pipeline/bench.py --calibrate repeats the measurement): orders 3..8, alpha L = 8, 12.8, 19.2,
# alpha h <= 0.55, least-squares fit of
#   dF_rms = prefactor mu_rms^2 sqrt(n/V) alpha^(5/2) (alpha d)^(1/2) A_p (alpha h)^(e_p),
# d = (V/n)^(1/3), h = L/K; anisotropic meshes combine the axes as sqrt(mean_a(term_a^2)).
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


def estimate_reciprocal_error(box, n, mu_rms, *, alpha, mesh, order, prefactor) -> float:
    """Empirical SPME reciprocal RMS force error [N] (calibration described at _REC_FIT).

    box [m], mu_rms [C m], alpha [1/m], mesh (3 ints), order in 3..10, prefactor [m/F].
    """
    if int(order) not in _REC_FIT:
        raise ValueError(f"no error calibration for order {order}; calibrated orders: {sorted(_REC_FIT)}")
    la, e = _REC_FIT[int(order)]
    box = np.asarray(box, dtype=float)
    h = box / np.asarray(mesh, dtype=float)
    V = float(np.prod(box))
    d = (V / n) ** (1.0 / 3.0)
    terms = (10.0**la * np.minimum(alpha * h, 1.0) ** e) ** 2
    return float(prefactor * mu_rms**2 * math.sqrt(n / V) * alpha**2.5 * math.sqrt(alpha * d)
                 * math.sqrt(terms.mean()))


def force_scale(box, n, mu_rms, *, prefactor) -> float:
    """3 prefactor mu_rms^2 / d^4 with d = (V/n)^(1/3) [N] (the project's relative-accuracy unit)."""
    d = (float(np.prod(box)) / n) ** (1.0 / 3.0)
    return 3.0 * prefactor * mu_rms**2 / d**4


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


# Cost model [ms, 1 thread] of one dipolar_pme call: real-space pairs within r_cut and candidate
# pairs of the half cell stencil (cells >= r_cut/2: about 15.6 r_cut^3 of volume per particle),
# B-spline points (spread + gather) and mesh points (two real FFTs + influence loop). Constants
# from least-squares fits to CPU-time measurements of real_space_cells and reciprocal (BCC
# N = 1024, 8192; r_cut 1.6-3.2 d; orders 4-8, meshes 16^3-64^3) on this (shared, loaded) 2-core
# machine, then re-measured by ``calibrate_cost`` (pipeline/bench.py runs it first; these defaults
# are the medians of 5 runs of it at 05:27 UTC on 2026-12-13, quiet machine, after the z-row real
# space and the reciprocal work-array changes). Pairs and stencil candidates both scale as r_cut^3,
# so the candidate cost is folded into the per-pair constant; the per-mesh-point constant includes
# both FFTs and the influence loop.
_COST = {"pair": 2.5e-5, "candidate": 0.0, "spline": 2.2e-6, "mesh_log": 0.0,
         "mesh": 2.25e-5, "fixed": 1.06}


# 2-thread time of the stage-wise data-parallel path as a fraction of the 1-thread time: measured
# 0.63-0.82 (dipolar_pme, BCC N = 1024 .. 65536, meshes 36^3 .. 130^3, min of 40, 2026-12-16);
# short parallel regions and scipy.fft's poor 2-worker scaling keep it well above 1/2
PARALLEL_2_FRACTION = 0.75


def _cost_ms(box, n, r_cut, mesh, order, threads=1, concurrent=None):
    """Estimated ms of one dipolar_pme call. On >= 2 threads: concurrent real and reciprocal parts
    cost the reciprocal part or half the sum, whichever is larger (the real-space chunks are shared
    between the threads), the stage-wise parallel path PARALLEL_2_FRACTION of the 1-thread
    sum; ``concurrent=None`` follows dipolar_pme's default rule (by n)."""
    rho = n / float(np.prod(box))
    cand = 0.5 * n * rho * 15.6 * r_cut**3
    pairs = 0.5 * n * rho * 4.0 / 3.0 * math.pi * r_cut**3
    ktot = float(np.prod(mesh))
    t_real = _COST["pair"] * pairs + _COST["candidate"] * cand
    t_rec = (_COST["spline"] * n * order**3
             + ktot * (_COST["mesh_log"] * math.log2(max(ktot, 2.0)) + _COST["mesh"]))
    if threads >= 2:
        # concurrent: the real-space chunks fill the reciprocal thread once its part is done
        if _runs_concurrently(concurrent, n):
            return max(t_rec, 0.5 * (t_real + t_rec)) + _COST["fixed"]
        return PARALLEL_2_FRACTION * (t_real + t_rec) + _COST["fixed"]
    return t_real + t_rec + _COST["fixed"]


def calibrate_cost(repeats=7) -> dict:
    """Measure the cost-model constants of ``_cost_ms`` on this machine (CPU time, current thread
    count) and install them; returns the new constants [ms per pair / spline point / mesh point].

    About two seconds: real_space_cells and reciprocal on 1024 random dipoles (box 8, r_cut 1.6, 2.5;
    mesh 16^3 order 8 and mesh 48^3 order 4), so the tuning follows the machine it runs on.
    """
    import time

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

    rho = n / 512.0
    # both cut-offs on the fast z-row path of real_space_cells (r_cut 1.0 would take the general one)
    t_r1 = cpu_ms(lambda: real_space_cells(pos, mu, box, alpha=1.2, r_cut=2.5, prefactor=1.0))
    t_r0 = cpu_ms(lambda: real_space_cells(pos, mu, box, alpha=1.2, r_cut=1.6, prefactor=1.0))
    pairs = lambda rc: 0.5 * n * rho * 4.0 / 3.0 * math.pi * rc**3  # noqa: E731
    c_pair = max((t_r1 - t_r0) / (pairs(2.5) - pairs(1.6)), 1e-7)
    t_a = cpu_ms(lambda: reciprocal(pos, mu, box, alpha=1.5, mesh=(16, 16, 16), order=8, prefactor=1.0))
    t_b = cpu_ms(lambda: reciprocal(pos, mu, box, alpha=1.5, mesh=(48, 48, 48), order=4, prefactor=1.0))
    t_c = cpu_ms(lambda: reciprocal(pos, mu, box, alpha=1.5, mesh=(16, 16, 16), order=4, prefactor=1.0))
    c_spline = max((t_a - t_c) / (n * (8**3 - 4**3)), 1e-8)
    c_mesh = max((t_b - t_c) / (48**3 - 16**3), 1e-8)
    fixed = max(t_c - c_spline * n * 64 - c_mesh * 16**3, 0.0) + max(t_r0 - c_pair * pairs(1.6), 0.0)
    _COST.update({"pair": c_pair, "candidate": 0.0, "spline": c_spline, "mesh_log": 0.0,
                  "mesh": c_mesh, "fixed": fixed})
    return dict(_COST)


def _ewald_margin() -> float:
    """The r_cut margin below half the shortest side shared with ``ewald.tune``."""
    from .ewald import R_CUT_MARGIN
    return R_CUT_MARGIN


def tune(box, n, mu_rms, *, accuracy, prefactor, orders=(4, 5, 6, 7, 8, 9, 10), r_cuts=None,
         rec_scale=1.0, threads=1) -> PMEParams:
    """Cheapest (alpha, r_cut, mesh, order) for a relative RMS force accuracy.

    accuracy is the RMS force error divided by ``force_scale`` (3 prefactor mu_rms^2 / d^4).
    Error model: Wang-Holm real-space estimate (times REAL_SAFETY) plus the empirical SPME
    reciprocal estimate (random positions; times ``rec_scale``: 1 is safe everywhere, about 0.3
    fits slightly perturbed lattices, where the aliasing error is 2-5x lower), combined in
    quadrature; cost model ``_cost_ms`` for ``threads`` Numba threads (on >= 2 threads both ways of
    using them are costed and the cheaper is stored in ``concurrent``). All documented in this module.
    box [m], mu_rms [C m], prefactor [m/F]. Raises ValueError for impossible requests.
    """
    box = np.asarray(box, dtype=float)
    if not accuracy > 0:
        raise ValueError(f"accuracy must be > 0 (relative RMS force error), got {accuracy}")
    if not rec_scale > 0:
        raise ValueError(f"rec_scale must be > 0, got {rec_scale}")
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    target = accuracy * force_scale(box, n, mu_rms, prefactor=prefactor)
    d = (float(np.prod(box)) / n) ** (1.0 / 3.0)
    if r_cuts is None:
        r_cuts = np.append(d * np.arange(1.0, 6.01, 0.125), 0.5 * box.min() * _ewald_margin())
    best = None
    for rc in r_cuts:
        if rc > 0.5 * box.min():
            continue
        for split in (0.5, 0.7, 0.85):
            t_real = target * math.sqrt(split)
            t_rec = target * math.sqrt(1.0 - split)
            # alpha from the real-space estimate (monotone decreasing in alpha r_cut)
            lo, hi = 0.1 / rc, 20.0 / rc
            for _ in range(60):
                mid = math.sqrt(lo * hi)
                if estimate_real_error(box, n, mu_rms, alpha=mid, r_cut=rc, prefactor=prefactor) > t_real:
                    lo = mid
                else:
                    hi = mid
            alpha = hi
            for p in orders:
                # per-axis mesh from the reciprocal estimate: (alpha h)^e A <= allowed
                la, e = _REC_FIT[p]
                allowed = t_rec / (rec_scale * prefactor * mu_rms**2 * math.sqrt(n / float(np.prod(box)))
                                   * alpha**2.5 * math.sqrt(alpha * d))
                ah = (allowed / 10.0**la) ** (1.0 / e)
                mesh = tuple(_fft_friendly(max(p, math.ceil(alpha * L / ah))) for L in box)
                est = math.hypot(
                    estimate_real_error(box, n, mu_rms, alpha=alpha, r_cut=rc, prefactor=prefactor),
                    rec_scale * estimate_reciprocal_error(box, n, mu_rms, alpha=alpha, mesh=mesh,
                                                          order=p, prefactor=prefactor))
                for conc in ((True, False) if threads >= 2 else (None,)):
                    cost = _cost_ms(box, n, rc, mesh, p, threads, conc)
                    if best is None or cost < best[0]:
                        best = (cost, PMEParams(float(alpha), float(rc), mesh, int(p), float(est),
                                                float(cost), float(accuracy), conc))
    if best is None:
        raise ValueError(f"no r_cut fits the box {box}: need r_cut <= min(box)/2")
    return best[1]


# --------------------------------------------------------------------------------------------
# Total and method choice
# --------------------------------------------------------------------------------------------
# dipolar_pme on >= 2 Numba threads, params.concurrent None: up to this many particles the real-space
# and reciprocal terms are computed concurrently (one thread each) instead of each stage in
# parallel; measured on the 2-core machine (pipeline/bench.py), BCC N = 1024: see the commit log.
# Above it the better way depends on the balance of the two parts (concurrent 19.2 vs stage-wise
# 20.7 ms at N = 8192 mesh 75^3, but 36.5 vs 31.3 ms at mesh 90^3 order 10): tune decides.
TASK_SPLIT_MAX_N = 3000


def _runs_concurrently(concurrent, n) -> bool:
    """PMEParams.concurrent resolved: None means concurrent up to TASK_SPLIT_MAX_N particles."""
    return (n <= TASK_SPLIT_MAX_N) if concurrent is None else bool(concurrent)

_POOL = None


def _concurrent_terms(positions, mu, box, params, prefactor, rkw):
    """(real_space_cells, reciprocal) on two threads, each on 1 Numba thread: a helper thread takes
    real-space chunks while this thread computes the reciprocal part and then takes the chunks
    left (fast path; the general real-space path runs whole on the helper)."""
    global _POOL
    import os
    if _POOL is None or _POOL[0] != os.getpid():  # a pool inherited through fork has no thread
        from concurrent.futures import ThreadPoolExecutor
        _POOL = (os.getpid(), ThreadPoolExecutor(max_workers=1, thread_name_prefix="pme-real"))
    layout = _real_layout(positions.shape[0], box, rkw["alpha"], rkw["r_cut"])
    plan = _fast_plan(positions, mu, box, layout, rkw["alpha"], rkw["r_cut"])
    chunks = itertools.count()  # next() is atomic under the GIL: each chunk is taken once

    def take_chunks():
        for c in chunks:
            if c >= _REAL_CHUNKS:
                return
            plan.run(c, c + 1)

    def real_job():
        numba.set_num_threads(1)  # thread-local setting of the helper thread
        if plan is None:
            return real_space_cells(positions, mu, box, **rkw)
        take_chunks()
        return None

    fut = _POOL[1].submit(real_job)
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        t_rec = reciprocal(positions, mu, box, alpha=params.alpha, mesh=params.mesh,
                           order=params.order, prefactor=prefactor)
        if plan is not None:
            take_chunks()
    finally:
        numba.set_num_threads(old)
        t_real = fut.result()  # waits; re-raises the helper's exception
    if plan is not None:
        t_real = plan.finish(rkw["prefactor"])  # raises for overlapping dipoles
    return t_real, t_rec


def dipolar_pme(positions, mu, box, *, params: PMEParams, boundary="tinfoil", prefactor,
                real="cells") -> EFV:
    """Total dipolar Ewald energy/forces/virial with the SPME reciprocal part.

    real space: ``real="cells"`` uses ``real_space_cells`` here, ``real="ewald"`` uses
    ``kernel.ewald.real_space``; the self energy is ``self_energy`` (the formula of
    ``ewald.self_term``: no forces, no virial), the surface term comes from ``kernel.ewald``
    (tin-foil needs none). Units as in ``reciprocal``; boundary one of ``ewald.BOUNDARIES``.
    """
    positions, mu, box = _validate(positions, mu, box)
    try:
        from . import ewald  # Engineer A's module
    except ImportError:  # pragma: no cover - only before kernel/ewald.py lands
        ewald = None
    if real not in ("cells", "ewald") or (real == "ewald" and ewald is None):
        raise ValueError(f"real must be 'cells' or 'ewald' (needs kernel.ewald), got {real!r}")
    rkw = dict(alpha=params.alpha, r_cut=params.r_cut, prefactor=prefactor)
    threads = numba.get_num_threads()
    if real == "cells" and threads >= 2 and _runs_concurrently(params.concurrent, positions.shape[0]):
        # small systems on >= 2 threads: real space and reciprocal run concurrently, one Numba
        # thread each (the kernels release the GIL). Per-stage data parallelism scales poorly here
        # (short parallel regions, thread wake-ups, FFTs of a few 10^4 points); the kernels are
        # thread-count independent, so the results are the same bits as on one thread.
        t_real, t_rec = _concurrent_terms(positions, mu, box, params, prefactor, rkw)
    else:
        if real == "cells":
            t_real = real_space_cells(positions, mu, box, **rkw)
        else:
            t_real = ewald.real_space(positions, mu, box, **rkw)
        t_rec = reciprocal(positions, mu, box, alpha=params.alpha, mesh=params.mesh,
                           order=params.order, prefactor=prefactor)
    # self term: energy only (no forces, no virial at fixed alpha), the formula of ewald.self_term
    energy = t_real.energy + t_rec.energy + self_energy(mu, alpha=params.alpha, prefactor=prefactor)
    forces = t_real.forces + t_rec.forces
    virial = t_real.virial + t_rec.virial
    if boundary != "tinfoil":
        if ewald is None:
            raise ValueError(f"boundary {boundary!r} needs kernel.ewald.surface; only 'tinfoil' works without it")
        t_s = ewald.surface(positions, mu, box, boundary=boundary, prefactor=prefactor)
        energy += t_s.energy
        forces += t_s.forces
        virial = virial + t_s.virial
    return EFV(energy, forces, virial)


def choose_method(n, box, accuracy) -> str:
    """'pme' or 'ewald' (plain structure-factor Ewald) for n particles in box at a relative accuracy.

    Rule from pipeline/bench.py (scaling part: BCC N = 16 .. 2662, accuracy 1e-5, 1 thread, both
    methods tuned by their own ``tune``; 2026-12-13, shared machine): plain Ewald 1.4 ms vs SPME
    1.6 ms at N = 16, SPME faster from N = 54 (2.0 vs 1.6 ms) and 2x, 4.5x, 3x faster at N = 128,
    432, 1024 (main table: 5-9x at N = 1024 for 1e-4 .. 1e-6). Plain Ewald's O(N k^3) sum only
    competes for a few dozen particles, where both take about a millisecond. box [m] and accuracy
    are accepted so the rule can grow an accuracy/shape dependence without changing callers.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    return "pme" if n >= 50 else "ewald"
