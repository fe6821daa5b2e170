"""Smooth particle-mesh Ewald (SPME) reciprocal term for z-aligned point dipoles, orthorhombic box.

Essmann et al., J. Chem. Phys. 103, 8577 (1995), specialised to dipoles that all point along z.
In Gaussian form the plain-Ewald reciprocal energy is (REFERENCES.md)

    E_k = (2 pi / V) sum_{k != 0} exp(-k^2 / 4 alpha^2) (k_z^2 / k^2) |S(k)|^2,
    S(k) = sum_j mu_j exp(i k . r_j),

so with all moments along z the dipolar problem is a *scalar* one: spread the scalar mu_j on the
mesh with cardinal B-splines of order p (one spread per particle), FFT, multiply by the influence
function ``C(k) = (2 pi / V) exp(-k^2/4 alpha^2) (k_z^2 / k^2) |b(k)|^2`` (|b|^2 the Euler
exponential-spline correction, Essmann eqn 4.4), inverse FFT to get dE/dQ on the mesh, and
differentiate the B-splines analytically for the forces. The factor k_z^2 in C(k) is the
``mu_j d/dz`` of the dipole density applied in k-space, so no extra FFTs are needed: two real
FFTs per evaluation. The k_z = 0 plane carries no weight. The z-field at dipole i is
-dE/dmu_i = -sum_m W(u_i - m) dE/dQ(m): the same interpolation, without the derivative.

Virial: the SPME energy depends on the box only through C(k) (the mesh lives in fractional
coordinates and the moments are fixed in the lab frame), so W_ab = -dE/d(strain_ab) follows from
differentiating C(k) at fixed mesh charges; it is the Aguado-Madden dipolar formula of
REFERENCES.md with |S|^2 -> |b|^2 |Q^|^2 (tested against finite differences of the box).

Thread independence: spreading is parallel over mesh x-planes (each thread writes its own planes,
particles visited in a fixed order), gathering is parallel over particles (each thread writes its
own rows) and energy/virial are reduced serially over planes, so results are bit-identical for
any number of Numba threads.

Units: positions [m], box [m], mu [C m], alpha [1/m], prefactor [m/F] (1/(4 pi eps0 eps_m));
energies [J], forces [N], virials [J]; field in Gaussian form [C/m^2] (times the prefactor: V/m).
"""
from __future__ import annotations

import math

import numba
import numpy as np
import scipy.fft
from numba import njit, prange

from ..efv import EFV
from .common import as_system, check_alpha, check_mesh_order, work_array

__all__ = ["reciprocal", "reciprocal_field", "bspline_moduli"]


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
                _horner_step(th, i, t, C[k, t], w0, w1, w2)
        for k in range(p - 3, -1, -1):
            for t in range(p):
                _horner_step(dth, i, t, D[k, t], w0, w1, w2)


@njit(cache=True, inline="always")
def _horner_step(out, i, t, c, w0, w1, w2):
    """One Horner step of the weight polynomials along the three axes at once."""
    out[0, i, t] = out[0, i, t] * w0 + c
    out[1, i, t] = out[1, i, t] * w1 + c
    out[2, i, t] = out[2, i, t] * w2 + c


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
def _gather(mu, base, th, dth, phi, sx, sy, sz, F, G):
    """F_i = -mu_i grad_i sum_m W(u_i - m) phi(m), parallel over particles (own rows); with G
    (None compiles it away) also the field G_i = -sum_m W(u_i - m) phi(m).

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
        pot = 0.0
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
                if G is not None:
                    pot += wx * wy * ax
        F[i, 0] = -mu[i] * sx * fx
        F[i, 1] = -mu[i] * sy * fy
        F[i, 2] = -mu[i] * sz * fz
        if G is not None:
            G[i] = -pot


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


def _kvectors(K, L):
    m = np.fft.fftfreq(K, d=1.0 / K)  # 0, 1, ..., -K/2 (Nyquist taken as negative), ..., -1
    return 2.0 * np.pi * m / L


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
    positions, mu, box = as_system(positions, mu, box)
    check_alpha(alpha)
    mesh, order = check_mesh_order(mesh, order)
    return reciprocal_terms(positions, mu, box, alpha=alpha, mesh=mesh, order=order,
                            prefactor=prefactor)[0]


def reciprocal_field(positions, mu, box, *, alpha, mesh, order) -> np.ndarray:
    """Gaussian z-field (N,) [C/m^2] of the SPME reciprocal term, -dE/dmu_i / prefactor.
    Arguments as ``reciprocal``."""
    positions, mu, box = as_system(positions, mu, box)
    check_alpha(alpha)
    mesh, order = check_mesh_order(mesh, order)
    return reciprocal_terms(positions, mu, box, alpha=alpha, mesh=mesh, order=order,
                            prefactor=1.0, field=True)[1]


def reciprocal_terms(positions, mu, box, *, alpha, mesh, order, prefactor, field=False):
    """(EFV, Gaussian field (N,) or None) of checked input (``reciprocal`` checks it)."""
    n = positions.shape[0]
    if n == 0:
        return EFV(0.0, np.zeros((0, 3)), np.zeros((3, 3))), np.zeros(0) if field else None
    K1, K2, K3 = mesh
    p = order
    # work arrays, fully overwritten below, reused between calls (common.work_array)
    th = work_array("th", (3, n, p))
    dth = work_array("dth", (3, n, p))
    base = work_array("base", (3, n), np.int64)
    Cw, Dw = _bspline_coeffs(p)  # [k, t]: coefficient of w^k in weight t
    _weights(positions, box, np.array(mesh, dtype=np.int64), Cw, Dw, th, dth, base)
    order_x, start_x = _bucket_x(base, K1)
    Q = work_array("Q", (K1, K2, K3))
    _spread(mu, base, th, K1, K2, K3, order_x, start_x, Q)
    workers = numba.get_num_threads()  # scipy.fft threads follow the Numba thread count
    Qh = scipy.fft.rfftn(Q, workers=workers, overwrite_x=True)
    kx, ky, kz, gx, gy, gz = _influence_axes(mesh, box, float(alpha), p)
    V = float(np.prod(box))
    acc = np.empty((K1, 9))
    _kspace(Qh, gx, gy, gz, kx, ky, kz, float(alpha), 2.0 * np.pi / V, 2.0 * K1 * K2 * K3, K3, acc)
    phi = scipy.fft.irfftn(Qh, s=mesh, workers=workers, overwrite_x=True)
    F = work_array("F_rec", (n, 3))  # returned as prefactor * F (a new array)
    G = np.empty(n) if field else None
    _gather(mu, base, th, dth, np.ascontiguousarray(phi), K1 / box[0], K2 / box[1], K3 / box[2], F, G)
    tot = _sum_planes(acc)  # serial, fixed-order reduction over planes
    W = np.array([[tot[1], tot[4], tot[5]],
                  [tot[4], tot[2], tot[6]],
                  [tot[7], tot[8], tot[3]]])
    return EFV(float(prefactor * tot[0]), prefactor * F, prefactor * W), G

