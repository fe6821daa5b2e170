"""Cardinal B-splines of smooth PME and the two particle-mesh kernels: spreading and gathering.

Weights are computed on the fly from the positions (Horner's rule on the polynomial pieces of
M_p, ``bspline_coeffs``), once per particle in each kernel: no (3, N, p) weight arrays are kept
(at N = 2^20 and p = 8 they were 400 MB, more than the mesh of 256^3).

- ``spread``: Q[m] = sum_j mu_j W(u_j - m), particles bucketed by their x base index; the
  buckets are cut into a fixed even number of chunks at least p - 1 planes wide, and even
  chunks then odd chunks are spread in parallel (chunks of one parity never write the same
  plane), so every mesh point gets its contributions in a fixed order whatever the thread count.
- ``gather``: F_i = -mu_i grad_i sum_m W(u_i - m) phi(m) and the field, parallel over blocks of
  particles (any range of blocks: two threads may share them), written in the caller's order.

Both read the mesh as a real array (K1, K2, Kp) of which the first K3 entries of each row are
used (Kp >= K3: the real view of the complex array that the FFTs work on in place, ``spme``).
Particles sorted by cell (``real``'s order) make both kernels walk the mesh locally (random
order cost 3.8 s of gathering at N = 2^20 on a 400^3 mesh, 1 thread).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["bspline_row", "bspline_coeffs", "bspline_moduli", "x_buckets", "spread", "gather",
           "n_blocks"]


@njit(cache=True, nogil=True)
def bspline_row(w, p, theta, dtheta):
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


def bspline_coeffs(p):
    """Polynomial coefficients in w (0 <= w < 1) of the mesh-ordered weights: th[t] =
    sum_k C[k, t] w^k = M_p(w + p - 1 - t) and dth[t] = sum_k D[k, t] w^k, from the recursion of
    ``bspline_row`` carried out on polynomials in w (so the coefficients are the Taylor
    coefficients of M_p at the integers: modest sizes, no cancellation in Horner's rule)."""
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
        C[: len(th[j]), p - 1 - j] = th[j]
        D[: len(dth[j]), p - 1 - j] = dth[j]
    for a in (C, D):
        a.setflags(write=False)
    _COEF_CACHE[p] = (C, D)
    return C, D


_MODULI_CACHE: dict = {}


def bspline_moduli(K: int, p: int) -> np.ndarray:
    """|b(m)|^2 of Essmann eqn 4.4 for m = 0..K-1 (dimensionless).

    Where the denominator vanishes (odd p at the Nyquist index) the value is replaced by the mean of
    its neighbours, as mature SPME codes do; exp(-k^2/4alpha^2) is small there in any sane setting.
    """
    key = (int(K), int(p))
    if key in _MODULI_CACHE:
        return _MODULI_CACHE[key]
    th = np.zeros(p)
    dth = np.zeros(p)
    bspline_row(0.0, p, th, dth)  # th[j] = M_p(j)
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


@njit(cache=True, inline="always")
def _base(x, L, K):
    """(base index b, fraction w) of coordinate x [m] on a K-point axis of length L: the weights
    multiply mesh points b - (p - 1) .. b. Wrapped here (any real x)."""
    s = x / L
    s -= math.floor(s)
    u = s * K
    b = int(math.floor(u))
    w = u - b
    if b >= K:  # s == 1 - tiny rounds up to K
        b -= K
    return b, w


_BLOCK = 64  # particles whose weights are computed together (SIMD across particles, L1 scratch)


@njit(cache=True, inline="always")
def z_width(p):
    """Width of the stored weight rows: p rounded up to 8 or 12 (the extra weights are 0), so
    the z loops of spreading and gathering have a fixed trip count the compiler vectorises
    (order 7: spreading 0.48 -> 0.33 ms at BCC N = 1024 on a 36^3 mesh, same bits)."""
    return 8 if p <= 8 else 12


@njit(cache=True, inline="always")
def _block_weights(frac, nb, C, tmp, out):
    """out[a, b, t] = sum_k C[k, t] frac[a, b]^k (Horner), axes a = 0..2, t = 0..p-1, particles
    b = 0..nb-1; entries t >= p of out are left alone (zero). Computed across particles in
    tmp[a, t, b] (SIMD over b) and then transposed: Horner along t for one particle at a time
    cost a third of the gathering."""
    p = C.shape[1]
    top = C.shape[0] - 1
    for a in range(3):
        w = frac[a]
        for t in range(p):
            row = tmp[a, t]
            c = C[top, t]
            for b in range(nb):
                row[b] = c
            for k in range(top - 1, -1, -1):
                c = C[k, t]
                for b in range(nb):
                    row[b] = row[b] * w[b] + c
    for a in range(3):
        for b in range(nb):
            for t in range(p):
                out[a, b, t] = tmp[a, t, b]


@njit(cache=True, inline="always")
def _block_bases(xs, ys, zs, idx, i0, nb, box, K1, K2, K3, base, frac):
    """Base indices (3, nb) and fractions (3, nb) of particles idx[i0 + b] (idx None: i0 + b)."""
    for b in range(nb):
        i = i0 + b if idx is None else idx[i0 + b]
        base[0, b], frac[0, b] = _base(xs[i], box[0], K1)
        base[1, b], frac[1, b] = _base(ys[i], box[1], K2)
        base[2, b], frac[2, b] = _base(zs[i], box[2], K3)


@njit(cache=True, nogil=True)
def _x_base(xs, L, K, out):
    for i in range(xs.shape[0]):
        out[i] = _base(xs[i], L, K)[0]


def x_buckets(xs, L, K):
    """(order, start): particles sorted by their x base index (stable counting sort), bucket
    offsets (K + 1)."""
    b = np.empty(xs.shape[0], dtype=np.int64)
    _x_base(xs, float(L), int(K), b)
    return _bucket(b, int(K))


@njit(cache=True, nogil=True)
def _bucket(b, K):
    n = b.shape[0]
    cnt = np.zeros(K + 1, dtype=np.int64)
    for i in range(n):
        cnt[b[i] + 1] += 1
    for k in range(K):
        cnt[k + 1] += cnt[k]
    start = cnt.copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[cnt[b[i]]] = i
        cnt[b[i]] += 1
    return order, start


def spread_chunks(K1, p):
    """Bucket bounds of the spreading chunks: an even number of chunks, each at least p - 1 x
    planes wide (so chunks of one parity write disjoint planes), or one chunk on a short axis."""
    nch = 2 * (K1 // (2 * (p - 1)))
    if nch < 2:
        nch = 1
    return np.array([k * K1 // nch for k in range(nch + 1)], dtype=np.int64)


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def spread(xs, ys, zs, ms, box, K1, K2, K3, C, order, start, bounds, Q):
    """Q[:, :, :K3] += sum_j mu_j W(u_j - m) (Q zeroed by the caller); particles in ``order``
    (``x_buckets``), chunks ``bounds`` (``spread_chunks``): even chunks, then odd ones."""
    p = C.shape[1]
    pw = z_width(p)
    nch = bounds.shape[0] - 1
    for parity in range(2):
        for c in prange((nch + 1 - parity) // 2):
            k = 2 * c + parity
            if k >= nch:
                continue
            base = np.empty((3, _BLOCK), dtype=np.int64)
            frac = np.empty((3, _BLOCK))
            th = np.zeros((3, _BLOCK, pw))
            tmp = np.empty((3, p, _BLOCK))
            s1 = start[bounds[k + 1]]
            for s0 in range(start[bounds[k]], s1, _BLOCK):
                nb = min(_BLOCK, s1 - s0)
                _block_bases(xs, ys, zs, order, s0, nb, box, K1, K2, K3, base, frac)
                _block_weights(frac, nb, C, tmp, th)
                for b in range(nb):
                    _spread_one(ms[order[s0 + b]], base[0, b], base[1, b], base[2, b], th, b,
                                Q, K1, K2, K3, p, pw)


@njit(cache=True, inline="always")
def _spread_one(m, bx, by, bz, th, b, Q, K1, K2, K3, p, pw):
    """Q[m] += mu W(u - m) of one particle (weights th[:, b], rows of width pw = z_width(p)).
    Indices unsigned: Numba emits no negative-index wrap for them."""
    z0 = bz - (p - 1)
    ub = np.uint64(b)
    fast = z0 >= 0 and z0 + pw <= Q.shape[2]  # the row's pw points inside the padded row
    uz = np.uint64(max(z0, 0))
    for tx in range(p):
        ix = bx - (p - 1) + tx
        if ix < 0:
            ix += K1
        uix = np.uint64(ix)
        ax = m * th[0, ub, tx]
        for ty in range(p):
            iy = by - (p - 1) + ty
            if iy < 0:
                iy += K2
            uiy = np.uint64(iy)
            axy = ax * th[1, ub, ty]
            if fast and pw == 8:
                for tz in range(8):
                    Q[uix, uiy, uz + np.uint64(tz)] += axy * th[2, ub, tz]
            elif fast:
                for tz in range(12):
                    Q[uix, uiy, uz + np.uint64(tz)] += axy * th[2, ub, tz]
            else:
                for tz in range(p):
                    iz = z0 + tz
                    if iz < 0:
                        iz += K3
                    Q[uix, uiy, np.uint64(iz)] += axy * th[2, ub, tz]


def n_blocks(n):
    """Blocks of particles (``_BLOCK`` each) that ``gather`` takes: the unit of work a thread
    takes in the concurrent 2-thread schedule."""
    return (int(n) + _BLOCK - 1) // _BLOCK


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def gather(xs, ys, zs, ms, box, K3, C, D, phi, F, G, out, b0, b1):
    """F_i = -mu_i grad_i sum_m W(u_i - m) phi(m) [phi's unit / m] for the particles of blocks
    b0 .. b1 - 1 (``n_blocks``), parallel over blocks (own rows); with G (None compiles it away)
    also G_i = -sum_m W(u_i - m) phi(m). Row out[i] of F and G gets particle i (out None: row i),
    so results land in the caller's order without a permutation pass.
    phi (K1, K2, Kp): the first K3 entries of each row are the mesh."""
    n = xs.shape[0]
    p = C.shape[1]
    pw = z_width(p)
    K1, K2 = phi.shape[0], phi.shape[1]
    sx, sy, sz = K1 / box[0], K2 / box[1], K3 / box[2]
    for blk in prange(b0, b1):
        i0 = blk * _BLOCK
        nb = min(_BLOCK, n - i0)
        base = np.empty((3, _BLOCK), dtype=np.int64)
        frac = np.empty((3, _BLOCK))
        th = np.zeros((3, _BLOCK, pw))
        dth = np.zeros((3, _BLOCK, pw))
        tmp = np.empty((3, p, _BLOCK))
        _block_bases(xs, ys, zs, None, i0, nb, box, K1, K2, K3, base, frac)
        _block_weights(frac, nb, C, tmp, th)
        _block_weights(frac, nb, D, tmp, dth)
        for b in range(nb):
            i = i0 + b
            ub = np.uint64(b)
            z0 = base[2, b] - (p - 1)
            fast = z0 >= 0  # the row's p points lie in the padded row (as before the padding)
            uz = np.uint64(max(z0, 0))
            fx = 0.0
            fy = 0.0
            fz = 0.0
            pot = 0.0
            for tx in range(p):
                ix = base[0, b] - (p - 1) + tx
                if ix < 0:
                    ix += K1
                uix = np.uint64(ix)
                wx = th[0, ub, tx]
                dwx = dth[0, ub, tx]
                for ty in range(p):
                    iy = base[1, b] - (p - 1) + ty
                    if iy < 0:
                        iy += K2
                    uiy = np.uint64(iy)
                    a0 = 0.0
                    az = 0.0
                    if fast:
                        # the order's own p terms (not the padded width): a wider loop lets
                        # fastmath reassociate the sum differently, and a collapse from a
                        # saddle is sensitive to those last bits (tests/test_solvers.py)
                        row = phi[uix, uiy, uz:uz + np.uint64(p)]
                        for tz in range(p):
                            v = row[tz]
                            a0 += th[2, ub, tz] * v
                            az += dth[2, ub, tz] * v
                    else:
                        for tz in range(p):
                            iz = z0 + tz
                            if iz < 0:
                                iz += K3
                            v = phi[uix, uiy, np.uint64(iz)]
                            a0 += th[2, ub, tz] * v
                            az += dth[2, ub, tz] * v
                    wy = th[1, ub, ty]
                    fx += dwx * wy * a0
                    fy += wx * dth[1, ub, ty] * a0
                    fz += wx * wy * az
                    if G is not None:
                        pot += wx * wy * a0
            o = i if out is None else out[i]
            F[o, 0] = -ms[i] * sx * fx
            F[o, 1] = -ms[i] * sy * fy
            F[o, 2] = -ms[i] * sz * fz
            if G is not None:
                G[o] = -pot
