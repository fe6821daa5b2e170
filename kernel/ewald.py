"""Ewald sums for z-aligned point dipoles in an orthorhombic periodic box.

Gaussian form times ``prefactor`` (SI: prefactor = 1/(4 pi EPS0 eps_m) [m/F], so energies are in J
when mu is in C m and lengths in m).  M2 = sum_i mu_i^2, M_z = sum_i mu_i, V = Lx Ly Lz.

    U = U_real + U_recip + U_self + U_surface

- real space (pair u_ij = mu_i mu_j [B(r) - z^2 C(r)], r = r_i - r_j minimum image, r < r_cut):
  B = [erfc(a r) + (2 a r/sqrt(pi)) e^{-a^2 r^2}] / r^3,
  C = [3 erfc(a r) + (2 a r/sqrt(pi)) (3 + 2 a^2 r^2) e^{-a^2 r^2}] / r^5,
  D = [15 erfc(a r) + (2 a r/sqrt(pi)) (15 + 10 a^2 r^2 + 4 a^4 r^4) e^{-a^2 r^2}] / r^7,
  F_i = mu_i mu_j [C r + 2 z C z_hat - z^2 D r]   (dB/dr = -r C, dC/dr = -r D).
- reciprocal: U = (2 pi / V) sum_{k != 0} e^{-k^2/4a^2} (k_z^2 / k^2) |S(k)|^2,
  S(k) = sum_j mu_j e^{i k.r_j}; the k_z = 0 plane contributes nothing and k, -k are equal, so
  we sum k_z > 0 and double.  k = 2 pi (n_x/L_x, n_y/L_y, n_z/L_z) inside the ellipsoid
  sum_a (n_a / k_max_a)^2 <= 1.
- self: -(2 a^3 / (3 sqrt(pi))) M2.
- surface: (2 pi / V) D_z M_z^2 with D_z from ``boundary`` (see ``BOUNDARIES``).

Virial convention of ``kernel.efv`` (W_ab = sum_pairs r_a F_b = -dU/d eps_ba for r -> (1+eps) r with
the dipoles fixed in the lab frame).  Reciprocal virial (derived here by differentiating U with
k -> (1 - eps^T) k; it is Aguado & Madden's eq. 46 with M_a = delta_az S):
  W_ab = (2 pi / V) sum_k |S|^2 [ f (delta_ab - 2 k_a k_b (1/k^2 + 1/4a^2)) + 2 g k_b k_z delta_az ],
  g = e^{-k^2/4a^2}/k^2, f = g k_z^2.  Surface: W_aa = (2 pi M_z^2 / V) (D - L_a dD/dL_a).
All checked against finite differences of the energy in tests/test_ewald.py.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from scipy import special

from . import demag
from .efv import EFV, total

# Boundary conventions: tin-foil (no surface term), box-shaped vacuum sample (volume-averaged
# Aharoni factor), box-shaped sample seen at its centre (centre depolarising factor), sphere
# (D = 1/3) and slab normal to z (D = 1, Yeh & Berkowitz).
from .constants import BOUNDARIES

_SQRT_PI = math.sqrt(math.pi)


@dataclass(frozen=True)
class EwaldParams:
    """Ewald parameters and their error estimates.

    alpha : splitting parameter [1/m]; r_cut : real-space cutoff [m] (below half the shortest side);
    k_max : integer reciprocal cutoffs (n_x, n_y, n_z) of the ellipsoidal cut;
    est_force_error : estimated absolute RMS force error [N] (|dF| per particle, rms over particles);
    est_energy_error : estimated systematic energy error per particle [J] (mean-field cutoff tails);
    est_real_force_error, est_recip_force_error : the two parts [N];
    accuracy : the relative target the parameters were tuned for (None if set by hand).
    mesh, order : optional PME parameters for ``reciprocal_method="pme"``.
    """

    alpha: float
    r_cut: float
    k_max: tuple
    est_force_error: float = float("nan")
    est_energy_error: float = float("nan")
    est_real_force_error: float = float("nan")
    est_recip_force_error: float = float("nan")
    accuracy: float | None = None
    mesh: tuple | None = None
    order: int | None = None


# --------------------------------------------------------------------------------------------
# validation helpers
def _as_box(box):
    box = np.asarray(box, dtype=np.float64)
    if box.shape != (3,) or not np.all(np.isfinite(box)) or np.any(box <= 0):
        raise ValueError(f"box must be three finite positive lengths [Lx, Ly, Lz] in m, got {box!r}")
    return box


def _as_system(positions, mu, box):
    box = _as_box(box)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {positions.shape}")
    mu = np.asarray(mu, dtype=np.float64)
    if mu.shape != (positions.shape[0],):
        raise ValueError(f"mu must have shape (N,) = ({positions.shape[0]},), got {mu.shape}")
    if not np.all(np.isfinite(positions)) or not np.all(np.isfinite(mu)):
        raise ValueError("positions and mu must be finite (found NaN or inf)")
    # Wrap into [0, L): the cell list needs it; the energy is periodic so this changes nothing.
    positions = np.ascontiguousarray(positions - np.floor(positions / box) * box)
    positions = np.where(positions >= box, positions - box, positions)
    return positions, np.ascontiguousarray(mu), box


def _check_alpha(alpha):
    if not (np.isfinite(alpha) and alpha > 0):
        raise ValueError(f"alpha must be a finite positive inverse length [1/m], got {alpha!r}")


def _check_rcut(r_cut, box):
    if not (np.isfinite(r_cut) and r_cut > 0):
        raise ValueError(f"r_cut must be a finite positive length [m], got {r_cut!r}")
    if r_cut >= 0.5 * box.min():
        raise ValueError(
            f"r_cut must be below half the shortest box side (minimum image): got {r_cut:.6g} m "
            f"for shortest side {box.min():.6g} m (limit {0.5 * box.min():.6g} m); "
            "raise alpha and k_max instead (ewald.tune does this)")


def _check_kmax(k_max):
    try:
        km = tuple(int(v) for v in k_max)
    except TypeError:
        raise ValueError(f"k_max must be three non-negative integers (n_x, n_y, n_z), got {k_max!r}")
    if len(km) != 3 or any(v < 0 for v in km) or any(int(v) != v for v in k_max):
        raise ValueError(f"k_max must be three non-negative integers (n_x, n_y, n_z), got {k_max!r}")
    return km


# --------------------------------------------------------------------------------------------
# real space
@njit(cache=True)
def _cell_list(pos, box, nc):
    n = pos.shape[0]
    ncell = nc[0] * nc[1] * nc[2]
    cell_of = np.empty(n, np.int64)
    counts = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        cx = min(int(pos[i, 0] / box[0] * nc[0]), nc[0] - 1)
        cy = min(int(pos[i, 1] / box[1] * nc[1]), nc[1] - 1)
        cz = min(int(pos[i, 2] / box[2] * nc[2]), nc[2] - 1)
        c = (cx * nc[1] + cy) * nc[2] + cz
        cell_of[i] = c
        counts[c + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    return cell_of, start, order


@njit(cache=True, parallel=True)
def _real_kernel(ps, ms, box, alpha, rc, nc, st, start, order, e_i, f, w, field, bad):
    """Full (i, all j) loop over cells of side >= r_cut/st (stencil +-st cells), positions ``ps`` and
    moments ``ms`` sorted by cell (contiguous inner loops).  Row order[p] of every output is written
    by the one thread that handles sorted particle p: results do not depend on the thread count."""
    n = ps.shape[0]
    rc2 = rc * rc
    a2 = alpha * alpha
    c0 = 2.0 * alpha / math.sqrt(math.pi)
    # coincident up to the rounding of wrapping into the box (x + L - L != x in floating point)
    tiny2 = (1e-12 * min(box[0], min(box[1], box[2]))) ** 2
    hx = 0.5 * box[0]
    hy = 0.5 * box[1]
    hz = 0.5 * box[2]
    span = 2 * st + 1
    for p in prange(n):
        xi = ps[p, 0]
        yi = ps[p, 1]
        zi = ps[p, 2]
        cx = min(int(xi / box[0] * nc[0]), nc[0] - 1)
        cy = min(int(yi / box[1] * nc[1]), nc[1] - 1)
        cz = min(int(zi / box[2] * nc[2]), nc[2] - 1)
        nox = span if nc[0] >= span else nc[0]
        noy = span if nc[1] >= span else nc[1]
        noz = span if nc[2] >= span else nc[2]
        phi = 0.0
        fx = 0.0
        fy = 0.0
        fz = 0.0
        wxx = 0.0
        wxy = 0.0
        wxz = 0.0
        wyx = 0.0
        wyy = 0.0
        wyz = 0.0
        wzx = 0.0
        wzy = 0.0
        wzz = 0.0
        nbad = 0
        # With a full stencil the image shift is fixed per neighbour cell (no branch per pair);
        # an axis with fewer than 2 st + 1 cells visits each cell once with a per-pair minimum image.
        mix = nc[0] < span
        miy = nc[1] < span
        miz = nc[2] < span
        for ox in range(nox):
            if mix:
                ccx = ox
                sx = 0.0
            else:
                raw = cx + ox - st
                # wrap without integer division (raw is within one box length of [0, nc))
                if raw < 0:
                    ccx = raw + nc[0]
                    sx = -box[0]
                elif raw >= nc[0]:
                    ccx = raw - nc[0]
                    sx = box[0]
                else:
                    ccx = raw
                    sx = 0.0
            for oy in range(noy):
                if miy:
                    ccy = oy
                    sy = 0.0
                else:
                    raw = cy + oy - st
                    # wrap without integer division (raw is within one box length of [0, nc))
                    if raw < 0:
                        ccy = raw + nc[1]
                        sy = -box[1]
                    elif raw >= nc[1]:
                        ccy = raw - nc[1]
                        sy = box[1]
                    else:
                        ccy = raw
                        sy = 0.0
                for oz in range(noz):
                    if miz:
                        ccz = oz
                        sz = 0.0
                    else:
                        raw = cz + oz - st
                        # wrap without integer division (raw is within one box length of [0, nc))
                        if raw < 0:
                            ccz = raw + nc[2]
                            sz = -box[2]
                        elif raw >= nc[2]:
                            ccz = raw - nc[2]
                            sz = box[2]
                        else:
                            ccz = raw
                            sz = 0.0
                    cc = (ccx * nc[1] + ccy) * nc[2] + ccz
                    x0 = xi - sx
                    y0 = yi - sy
                    z0 = zi - sz
                    for q in range(start[cc], start[cc + 1]):
                        if q == p:
                            continue
                        dx = x0 - ps[q, 0]
                        dy = y0 - ps[q, 1]
                        dz = z0 - ps[q, 2]
                        if mix:
                            if dx > hx:
                                dx -= box[0]
                            elif dx < -hx:
                                dx += box[0]
                        if miy:
                            if dy > hy:
                                dy -= box[1]
                            elif dy < -hy:
                                dy += box[1]
                        if miz:
                            if dz > hz:
                                dz -= box[2]
                            elif dz < -hz:
                                dz += box[2]
                        r2 = dx * dx + dy * dy + dz * dz
                        if r2 >= rc2:
                            continue
                        if r2 <= tiny2:
                            nbad += 1
                            continue
                        r = math.sqrt(r2)
                        ir2 = 1.0 / r2
                        ar2 = a2 * r2
                        ex = c0 * r * math.exp(-ar2)
                        erc = math.erfc(alpha * r)
                        B = (erc + ex) * ir2 / r
                        C = (3.0 * erc + ex * (3.0 + 2.0 * ar2)) * ir2 * ir2 / r
                        D = (15.0 * erc + ex * (15.0 + ar2 * (10.0 + 4.0 * ar2))) * ir2 * ir2 * ir2 / r
                        mj = ms[q]
                        phi += mj * (B - dz * dz * C)
                        s = mj * (C - dz * dz * D)
                        gx = s * dx
                        gy = s * dy
                        gz = s * dz + 2.0 * mj * dz * C
                        fx += gx
                        fy += gy
                        fz += gz
                        wxx += dx * gx
                        wxy += dx * gy
                        wxz += dx * gz
                        wyx += dy * gx
                        wyy += dy * gy
                        wyz += dy * gz
                        wzx += dz * gx
                        wzy += dz * gy
                        wzz += dz * gz
        i = order[p]
        mi = ms[p]
        e_i[i] = 0.5 * mi * phi
        field[i] = -phi
        f[i, 0] = mi * fx
        f[i, 1] = mi * fy
        f[i, 2] = mi * fz
        # each pair is visited from both ends: half of r_a F_b per visit
        h = 0.5 * mi
        w[i, 0] = h * wxx
        w[i, 1] = h * wxy
        w[i, 2] = h * wxz
        w[i, 3] = h * wyx
        w[i, 4] = h * wyy
        w[i, 5] = h * wyz
        w[i, 6] = h * wzx
        w[i, 7] = h * wzy
        w[i, 8] = h * wzz
        bad[i] = nbad


@njit(cache=True, parallel=True)
def _half_pairs(ps, box, rc, nc, st, start, counts, qs, dxyz, nfound, fill):
    """Half neighbour list: for sorted particle p, the q > p within r_cut and their separation
    vectors (minimum image).  fill=False: nfound[p] = capacity (candidate count, no distance
    tests); fill=True: rows counts[p] .. counts[p] + nfound[p] (counts = capacity prefix sums).
    Each p is handled by one thread."""
    n = ps.shape[0]
    rc2 = rc * rc
    hx = 0.5 * box[0]
    hy = 0.5 * box[1]
    hz = 0.5 * box[2]
    span = 2 * st + 1
    for p in prange(n):
        xi = ps[p, 0]
        yi = ps[p, 1]
        zi = ps[p, 2]
        cx = min(int(xi / box[0] * nc[0]), nc[0] - 1)
        cy = min(int(yi / box[1] * nc[1]), nc[1] - 1)
        cz = min(int(zi / box[2] * nc[2]), nc[2] - 1)
        mix = nc[0] < span
        miy = nc[1] < span
        miz = nc[2] < span
        nox = nc[0] if mix else span
        noy = nc[1] if miy else span
        noz = nc[2] if miz else span
        k = counts[p] if fill else 0
        for ox in range(nox):
            if mix:
                ccx = ox
                sx = 0.0
            else:
                raw = cx + ox - st
                # wrap without integer division (raw is within one box length of [0, nc))
                if raw < 0:
                    ccx = raw + nc[0]
                    sx = -box[0]
                elif raw >= nc[0]:
                    ccx = raw - nc[0]
                    sx = box[0]
                else:
                    ccx = raw
                    sx = 0.0
            for oy in range(noy):
                if miy:
                    ccy = oy
                    sy = 0.0
                else:
                    raw = cy + oy - st
                    # wrap without integer division (raw is within one box length of [0, nc))
                    if raw < 0:
                        ccy = raw + nc[1]
                        sy = -box[1]
                    elif raw >= nc[1]:
                        ccy = raw - nc[1]
                        sy = box[1]
                    else:
                        ccy = raw
                        sy = 0.0
                for oz in range(noz):
                    if miz:
                        ccz = oz
                        sz = 0.0
                    else:
                        raw = cz + oz - st
                        # wrap without integer division (raw is within one box length of [0, nc))
                        if raw < 0:
                            ccz = raw + nc[2]
                            sz = -box[2]
                        elif raw >= nc[2]:
                            ccz = raw - nc[2]
                            sz = box[2]
                        else:
                            ccz = raw
                            sz = 0.0
                    cc = (ccx * nc[1] + ccy) * nc[2] + ccz
                    x0 = xi - sx
                    y0 = yi - sy
                    z0 = zi - sz
                    if not fill:
                        # capacity pass: an upper bound (all candidates), no distance tests
                        k += max(0, start[cc + 1] - max(start[cc], p + 1))
                        continue
                    for q in range(max(start[cc], p + 1), start[cc + 1]):
                        dx = x0 - ps[q, 0]
                        dy = y0 - ps[q, 1]
                        dz = z0 - ps[q, 2]
                        if mix:
                            if dx > hx:
                                dx -= box[0]
                            elif dx < -hx:
                                dx += box[0]
                        if miy:
                            if dy > hy:
                                dy -= box[1]
                            elif dy < -hy:
                                dy += box[1]
                        if miz:
                            if dz > hz:
                                dz -= box[2]
                            elif dz < -hz:
                                dz += box[2]
                        if dx * dx + dy * dy + dz * dz < rc2:
                            qs[k] = q
                            dxyz[k, 0] = dx
                            dxyz[k, 1] = dy
                            dxyz[k, 2] = dz
                            k += 1
        if fill:
            nfound[p] = k - counts[p]
        else:
            nfound[p] = k


@njit(cache=True, parallel=True)
def _half_math(ps, ms, alpha, offs, nfound, qs, dxyz, tiny2, pg, f_p, w_p, phi_p, bad):
    """Pair math once per pair (list from _half_pairs): stores g = -grad_r(B - z^2 C) and B - z^2 C
    per pair for the partner's gather, and accumulates the first member's own sums."""
    n = ps.shape[0]
    a2 = alpha * alpha
    c0 = 2.0 * alpha / math.sqrt(math.pi)
    for p in prange(n):
        phi = 0.0
        fx = 0.0
        fy = 0.0
        fz = 0.0
        wxx = 0.0
        wxy = 0.0
        wxz = 0.0
        wyx = 0.0
        wyy = 0.0
        wyz = 0.0
        wzx = 0.0
        wzy = 0.0
        wzz = 0.0
        nb = 0
        for k in range(offs[p], offs[p] + nfound[p]):
            dx = dxyz[k, 0]
            dy = dxyz[k, 1]
            dz = dxyz[k, 2]
            r2 = dx * dx + dy * dy + dz * dz
            if r2 <= tiny2:
                nb += 1
                pg[k, 0] = 0.0
                pg[k, 1] = 0.0
                pg[k, 2] = 0.0
                pg[k, 3] = 0.0
                continue
            r = math.sqrt(r2)
            ir2 = 1.0 / r2
            ar2 = a2 * r2
            ex = c0 * r * math.exp(-ar2)
            erc = math.erfc(alpha * r)
            B = (erc + ex) * ir2 / r
            C = (3.0 * erc + ex * (3.0 + 2.0 * ar2)) * ir2 * ir2 / r
            D = (15.0 * erc + ex * (15.0 + ar2 * (10.0 + 4.0 * ar2))) * ir2 * ir2 * ir2 / r
            pot = B - dz * dz * C
            s = C - dz * dz * D
            gx = s * dx
            gy = s * dy
            gz = s * dz + 2.0 * dz * C
            pg[k, 0] = gx
            pg[k, 1] = gy
            pg[k, 2] = gz
            pg[k, 3] = pot
            mq = ms[qs[k]]
            phi += mq * pot
            fx += mq * gx
            fy += mq * gy
            fz += mq * gz
            # the whole pair's r_a F_b is booked on its first member
            wxx += mq * dx * gx
            wxy += mq * dx * gy
            wxz += mq * dx * gz
            wyx += mq * dy * gx
            wyy += mq * dy * gy
            wyz += mq * dy * gz
            wzx += mq * dz * gx
            wzy += mq * dz * gy
            wzz += mq * dz * gz
        mp = ms[p]
        phi_p[p] = phi
        f_p[p, 0] = mp * fx
        f_p[p, 1] = mp * fy
        f_p[p, 2] = mp * fz
        w_p[p, 0] = mp * wxx
        w_p[p, 1] = mp * wxy
        w_p[p, 2] = mp * wxz
        w_p[p, 3] = mp * wyx
        w_p[p, 4] = mp * wyy
        w_p[p, 5] = mp * wyz
        w_p[p, 6] = mp * wzx
        w_p[p, 7] = mp * wzy
        w_p[p, 8] = mp * wzz
        bad[p] = nb


@njit(cache=True)
def _transpose(n, offs, nfound, qs):
    """For each q, the pair indices k with qs[k] = q, in increasing k (deterministic)."""
    cnt = np.zeros(n + 1, np.int64)
    for p in range(n):
        for k in range(offs[p], offs[p] + nfound[p]):
            cnt[qs[k] + 1] += 1
    toff = np.cumsum(cnt)
    fillp = toff[:-1].copy()
    tk = np.empty(toff[-1], np.int64)
    tp = np.empty(toff[-1], np.int64)
    for p in range(n):
        for k in range(offs[p], offs[p] + nfound[p]):
            q = qs[k]
            tk[fillp[q]] = k
            tp[fillp[q]] = p
            fillp[q] += 1
    return toff, tk, tp


@njit(cache=True, parallel=True)
def _half_gather(ms, order, toff, tk, tp, pg, phi_p, f_p, w_p, e_i, f, w, field):
    """Second members: F_q -= mu_q mu_p g, phi_q += mu_p pot; then write rows in original order."""
    n = ms.shape[0]
    for q in prange(n):
        phi = phi_p[q]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for t in range(toff[q], toff[q + 1]):
            k = tk[t]
            mp = ms[tp[t]]
            phi += mp * pg[k, 3]
            fx += mp * pg[k, 0]
            fy += mp * pg[k, 1]
            fz += mp * pg[k, 2]
        mq = ms[q]
        i = order[q]
        e_i[i] = 0.5 * mq * phi
        field[i] = -phi
        f[i, 0] = f_p[q, 0] - mq * fx
        f[i, 1] = f_p[q, 1] - mq * fy
        f[i, 2] = f_p[q, 2] - mq * fz
        for c in range(9):
            w[i, c] = w_p[q, c]


_HALF_LIST = True
"""Real space by a half neighbour list (pair math once per pair, then a gather per particle;
every row written by one thread, all sums in a fixed order) instead of the full double loop
(_real_kernel, kept as the reference it is tested against)."""

_STENCIL = 1
"""Cells of side >= r_cut and a +-1 stencil (27 cells).  A +-2 stencil of r_cut/2 cells has fewer
candidates (15.6 r_c^3 instead of 27 r_c^3) but was measured slower at BCC N = 1024: with ~2
particles per cell the per-cell overhead dominates."""


def _cells(box, r_cut, n):
    nc = np.maximum(1, np.floor(_STENCIL * box / r_cut).astype(np.int64))
    # cap the number of cells (a sparse system with a tiny cutoff would allocate too many)
    while nc.prod() > max(125, 4 * n) and nc.max() > 2 * _STENCIL + 1:
        nc = np.where(nc == nc.max(), np.maximum(2 * _STENCIL + 1, nc // 2), nc)
    return nc


def _real_raw(positions, mu, box, alpha, r_cut):
    """Gaussian-form real-space per-particle energy, forces, per-particle virial, field."""
    n = positions.shape[0]
    nc = _cells(box, r_cut, n)
    _, start, order = _cell_list(positions, box, nc)
    ps = np.ascontiguousarray(positions[order])
    ms = np.ascontiguousarray(mu[order])
    e_i = np.empty(n)
    f = np.empty((n, 3))
    w = np.empty((n, 9))
    field = np.empty(n)
    bad = np.empty(n, np.int64)
    if _HALF_LIST:
        nfound = np.zeros(n, np.int64)
        dq = np.empty(0, np.int64)
        dd = np.empty((0, 3))
        _half_pairs(ps, box, float(r_cut), nc, _STENCIL, start, nfound, dq, dd, nfound, False)
        offs = np.zeros(n + 1, np.int64)
        np.cumsum(nfound, out=offs[1:])
        cap = int(offs[-1])
        qs = np.empty(cap, np.int64)
        dxyz = np.empty((cap, 3))
        _half_pairs(ps, box, float(r_cut), nc, _STENCIL, start, offs, qs, dxyz, nfound, True)
        pg = np.empty((cap, 4))
        phi_p = np.empty(n)
        f_p = np.empty((n, 3))
        w_p = np.empty((n, 9))
        tiny2 = (1e-12 * box.min()) ** 2
        _half_math(ps, ms, float(alpha), offs, nfound, qs, dxyz, tiny2, pg, f_p, w_p, phi_p, bad)
        toff, tk, tp = _transpose(n, offs, nfound, qs)
        _half_gather(ms, order, toff, tk, tp, pg, phi_p, f_p, w_p, e_i, f, w, field)
    else:
        _real_kernel(ps, ms, box, float(alpha), float(r_cut), nc, _STENCIL, start, order,
                     e_i, f, w, field, bad)
    if bad.any():
        i = int(np.argmax(bad > 0))
        raise ValueError(f"positions overlap exactly: particle {i} coincides with another particle "
                         "(or its periodic image, to 1e-12 of the box); point dipoles need distinct "
                         "positions")
    return e_i, f, w, field


def real_space(positions, mu, box, *, alpha, r_cut, prefactor) -> EFV:
    """Real-space Ewald term for z-dipoles.

    positions (N, 3) [m]; mu (N,) z-moments [C m]; box (3,) [m]; alpha [1/m]; r_cut [m] (< half the
    shortest side); prefactor [m/F] (1/(4 pi EPS0 eps_m)).  Returns EFV in J, N, J.
    """
    positions, mu, box = _as_system(positions, mu, box)
    _check_alpha(alpha)
    _check_rcut(r_cut, box)
    e_i, f, w, _ = _real_raw(positions, mu, box, alpha, r_cut)
    # serial reductions over per-particle arrays: identical for any thread count
    return EFV(prefactor * float(np.sum(e_i)), prefactor * f,
               prefactor * np.sum(w, axis=0).reshape(3, 3))


# --------------------------------------------------------------------------------------------
# reciprocal space
def _kgroups(k_max):
    """(n_x, n_y) columns of the half-space ellipsoid with their n_z extent (n_z = 1..nzmax)."""
    return _kgroups_cached(tuple(int(v) for v in k_max))[0]


@functools.lru_cache(maxsize=64)
def _kgroups_cached(k_max):
    """Columns, their offsets and the integer k-vectors in kernel order (cached: the Python loops
    cost ~ms, as much as a small reciprocal sum)."""
    cols = _kgroups_build(k_max)
    offs = np.concatenate(([0], np.cumsum(cols[:, 2]))).astype(np.int64)
    nk = int(offs[-1])
    nvec = np.empty((nk, 3))
    for c, (nx, ny, nzmax) in enumerate(cols):
        o = offs[c]
        nvec[o:o + nzmax, 0] = nx
        nvec[o:o + nzmax, 1] = ny
        nvec[o:o + nzmax, 2] = np.arange(1, nzmax + 1)
    for a in (cols, offs, nvec):
        a.setflags(write=False)
    return cols, offs, nvec


def _kgroups_build(k_max):
    kx, ky, kz = k_max
    if kz == 0:
        return np.zeros((0, 3), np.int64)
    cols = []
    for nx in range(-kx, kx + 1):
        for ny in range(-ky, ky + 1):
            q = (nx / kx) ** 2 if kx else (0.0 if nx == 0 else 2.0)
            q += (ny / ky) ** 2 if ky else (0.0 if ny == 0 else 2.0)
            if q > 1.0:
                continue
            nzmax = int(math.floor(kz * math.sqrt(max(0.0, 1.0 - q)) + 1e-12))
            if nzmax >= 1:
                cols.append((nx, ny, nzmax))
    return np.array(cols, dtype=np.int64).reshape(-1, 3)


@njit(cache=True)
def _tables(pos, box, kx, ky, kz):
    n = pos.shape[0]
    ex = np.empty((n, 2 * kx + 1), np.complex128)
    ey = np.empty((n, 2 * ky + 1), np.complex128)
    ez = np.empty((n, kz + 1), np.complex128)
    for i in range(n):
        e1 = complex(math.cos(2 * math.pi * pos[i, 0] / box[0]), math.sin(2 * math.pi * pos[i, 0] / box[0]))
        ex[i, kx] = 1.0
        for m in range(1, kx + 1):
            ex[i, kx + m] = ex[i, kx + m - 1] * e1
            ex[i, kx - m] = ex[i, kx + m].conjugate()
        e1 = complex(math.cos(2 * math.pi * pos[i, 1] / box[1]), math.sin(2 * math.pi * pos[i, 1] / box[1]))
        ey[i, ky] = 1.0
        for m in range(1, ky + 1):
            ey[i, ky + m] = ey[i, ky + m - 1] * e1
            ey[i, ky - m] = ey[i, ky + m].conjugate()
        e1 = complex(math.cos(2 * math.pi * pos[i, 2] / box[2]), math.sin(2 * math.pi * pos[i, 2] / box[2]))
        ez[i, 0] = 1.0
        for m in range(1, kz + 1):
            ez[i, m] = ez[i, m - 1] * e1
    return ex, ey, ez


@njit(cache=True, parallel=True, fastmath=True)
def _structure_factor(mu, ex, ey, ez, cols, offs, kx, ky, S):
    """S[k] for the k-vectors of each column; columns in parallel (each writes its own S rows)."""
    n = mu.shape[0]
    for c in prange(cols.shape[0]):
        nx = cols[c, 0] + kx
        ny = cols[c, 1] + ky
        nzmax = cols[c, 2]
        o = offs[c]
        for m in range(nzmax):
            S[o + m] = 0.0
        for j in range(n):
            exy = mu[j] * ex[j, nx] * ey[j, ny]
            for m in range(nzmax):
                S[o + m] += exy * ez[j, m + 1]


# fastmath lets LLVM vectorise the per-column reductions; the order is still fixed per particle,
# so results stay identical for any thread count.
@njit(cache=True, parallel=True, fastmath=True)
def _recip_forces(mu, ex, ey, ez, cols, offs, kx, ky, cS, kxy, dkz, f, field):
    """F_i = mu_i sum_k k Im(e^{ik.r_i} cS_k), field_i = -sum_k Re(e^{ik.r_i} cS_k), cS = coef S*.

    Within a column (n_x, n_y fixed) k_x, k_y are constant and k_z = m dkz, so the force sums are
    accumulated per column and multiplied by k once (fewer flops per (particle, k-vector))."""
    n = mu.shape[0]
    for i in prange(n):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        phi = 0.0
        for c in range(cols.shape[0]):
            nx = cols[c, 0] + kx
            ny = cols[c, 1] + ky
            nzmax = cols[c, 2]
            o = offs[c]
            exy = ex[i, nx] * ey[i, ny]
            er = exy.real
            ei = exy.imag
            t0 = 0.0
            t1 = 0.0
            for m in range(nzmax):
                z = ez[i, m + 1]
                # e = exy * z
                pr = er * z.real - ei * z.imag
                pi_ = er * z.imag + ei * z.real
                s = cS[o + m]
                im = pr * s.imag + pi_ * s.real
                phi += pr * s.real - pi_ * s.imag
                t0 += im
                t1 += im * (m + 1)
            fx += kxy[c, 0] * t0
            fy += kxy[c, 1] * t0
            fz += dkz * t1
        f[i, 0] = mu[i] * fx
        f[i, 1] = mu[i] * fy
        f[i, 2] = mu[i] * fz
        field[i] = -phi


def _recip_raw(positions, mu, box, alpha, k_max, need_forces=True):
    """Gaussian-form reciprocal energy, forces, virial (3,3) and field."""
    n = positions.shape[0]
    V = float(np.prod(box))
    # columns and k-vectors in the order the kernels walk them
    cols, offs, nvec = _kgroups_cached(tuple(int(v) for v in k_max))
    if cols.shape[0] == 0:
        return 0.0, np.zeros((n, 3)), np.zeros((3, 3)), np.zeros(n)
    nk = int(offs[-1])
    kvec = 2.0 * np.pi * nvec / box
    k2 = np.sum(kvec * kvec, axis=1)
    g = np.exp(-k2 / (4.0 * alpha * alpha)) / k2
    fw = g * kvec[:, 2] ** 2                      # e^{-k^2/4a^2} k_z^2 / k^2
    ex, ey, ez = _tables(positions, box, int(k_max[0]), int(k_max[1]), int(k_max[2]))
    S = np.empty(nk, np.complex128)
    _structure_factor(mu, ex, ey, ez, cols, offs, int(k_max[0]), int(k_max[1]), S)
    S2 = S.real ** 2 + S.imag ** 2
    # half space (k_z > 0) doubled
    energy = (4.0 * np.pi / V) * float(np.sum(fw * S2))
    h = 1.0 / k2 + 1.0 / (4.0 * alpha * alpha)
    wts = (4.0 * np.pi / V) * S2
    vir = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            term = fw * ((1.0 if a == b else 0.0) - 2.0 * kvec[:, a] * kvec[:, b] * h)
            if a == 2:
                term = term + 2.0 * g * kvec[:, b] * kvec[:, 2]
            vir[a, b] = float(np.sum(wts * term))
    f = np.zeros((n, 3))
    field = np.zeros(n)
    if need_forces:
        cS = (8.0 * np.pi / V) * fw * np.conj(S)
        kxy = np.ascontiguousarray(2.0 * np.pi * cols[:, :2] / box[:2])
        _recip_forces(mu, ex, ey, ez, cols, offs, int(k_max[0]), int(k_max[1]), cS, kxy,
                      2.0 * np.pi / box[2], f, field)
    return energy, f, vir, field


def reciprocal(positions, mu, box, *, alpha, k_max, prefactor) -> EFV:
    """Reciprocal-space Ewald term for z-dipoles (structure-factor sum, k_z > 0 half space).

    positions (N, 3) [m]; mu (N,) [C m]; box (3,) [m]; alpha [1/m]; k_max (n_x, n_y, n_z) integer
    cutoffs of the ellipsoid sum_a (n_a/k_max_a)^2 <= 1; prefactor [m/F].  Returns EFV (J, N, J).
    """
    positions, mu, box = _as_system(positions, mu, box)
    _check_alpha(alpha)
    km = _check_kmax(k_max)
    e, f, vir, _ = _recip_raw(positions, mu, box, alpha, km)
    return EFV(prefactor * e, prefactor * f, prefactor * vir)


# --------------------------------------------------------------------------------------------
# self and surface
def self_term(mu, box, *, alpha, prefactor) -> EFV:
    """Self energy -(2 alpha^3 / (3 sqrt(pi))) sum mu_i^2 (times prefactor) [J]; no forces, no virial
    (it does not depend on positions or box at fixed alpha)."""
    _as_box(box)
    _check_alpha(alpha)
    mu = np.asarray(mu, dtype=np.float64)
    e = -(2.0 * alpha ** 3 / (3.0 * _SQRT_PI)) * float(np.sum(mu * mu))
    return EFV(prefactor * e, np.zeros((mu.shape[0], 3)), np.zeros((3, 3)))


def depolarisation_factor(box, boundary) -> tuple[float, np.ndarray]:
    """D_z [1] of a boundary convention and its gradient dD_z/dL_a [1/m] (zero for fixed shapes)."""
    box = _as_box(box)
    if boundary not in BOUNDARIES:
        raise ValueError(f"unknown boundary {boundary!r}; allowed: {', '.join(BOUNDARIES)}")
    if boundary == "tinfoil":
        return 0.0, np.zeros(3)
    if boundary == "vacuum-sphere":
        return 1.0 / 3.0, np.zeros(3)
    if boundary == "slab":
        return 1.0, np.zeros(3)
    if boundary == "vacuum-box":
        return demag.prism_demag_z(*box), demag.prism_demag_z_grad(*box)
    return demag.prism_center_depol_z(*box), demag.prism_center_depol_z_grad(*box)


def surface(positions, mu, box, *, boundary, prefactor) -> EFV:
    """Surface (boundary) term (2 pi / V) D_z M_z^2 (times prefactor) [J], M_z = sum mu_i.

    It depends on positions only through nothing at all (M_z is position independent for fixed
    dipoles), so its forces are exactly zero.  Virial W_aa = (2 pi M_z^2 / V)(D - L_a dD/dL_a),
    consistent with -dU/d(strain) for every diagonal box deformation (volume changes included);
    fixed-shape terms (sphere, slab) are isotropic and add nothing to W_zz - (W_xx + W_yy)/2.
    """
    box = _as_box(box)
    mu = np.asarray(mu, dtype=np.float64)
    n = mu.shape[0]
    D, dD = depolarisation_factor(box, boundary)
    V = float(np.prod(box))
    Mz = float(np.sum(mu))
    c = 2.0 * np.pi * Mz * Mz / V
    vir = np.diag(c * (D - box * dD))
    return EFV(prefactor * c * D, np.zeros((n, 3)), prefactor * vir)


# --------------------------------------------------------------------------------------------
# sum, field
def _params_tuple(params):
    if not isinstance(params, EwaldParams):
        raise ValueError(f"params must be an ewald.EwaldParams (see ewald.tune), got {type(params).__name__}")
    return params.alpha, params.r_cut, params.k_max


def dipolar(positions, mu, box, *, params, boundary, prefactor, reciprocal_method="ewald") -> EFV:
    """Total dipolar energy [J], forces [N] and virial [J]: real + reciprocal + self + surface.

    params : EwaldParams (``tune``); boundary : one of BOUNDARIES; prefactor [m/F];
    reciprocal_method : "ewald" (structure factor, this module) or "pme" (kernel.pme.reciprocal,
    needs params.mesh and params.order).
    """
    alpha, r_cut, k_max = _params_tuple(params)
    if boundary not in BOUNDARIES:
        raise ValueError(f"unknown boundary {boundary!r}; allowed: {', '.join(BOUNDARIES)}")
    positions, mu, box = _as_system(positions, mu, box)
    terms = [real_space(positions, mu, box, alpha=alpha, r_cut=r_cut, prefactor=prefactor)]
    if reciprocal_method == "ewald":
        terms.append(reciprocal(positions, mu, box, alpha=alpha, k_max=k_max, prefactor=prefactor))
    elif reciprocal_method == "pme":
        from . import pme  # Engineer E's module; imported lazily so ewald works without it
        if params.mesh is None or params.order is None:
            raise ValueError("reciprocal_method='pme' needs params.mesh and params.order")
        terms.append(pme.reciprocal(positions, mu, box, alpha=alpha, mesh=params.mesh,
                                    order=params.order, prefactor=prefactor))
    else:
        raise ValueError(f"unknown reciprocal_method {reciprocal_method!r}; allowed: 'ewald', 'pme'")
    terms.append(self_term(mu, box, alpha=alpha, prefactor=prefactor))
    terms.append(surface(positions, mu, box, boundary=boundary, prefactor=prefactor))
    return total(*terms)


def field_z(positions, mu, box, *, params, boundary) -> np.ndarray:
    """Gaussian-form z-field at each dipole from all the others and all periodic images [C/m^2].

    E_i = -dU/dmu_i / prefactor (U the total Ewald energy with the given boundary); the SI field in
    a matrix of permittivity eps_m is prefactor * E_i = E_i / (4 pi EPS0 eps_m) [V/m].  The self
    term removes the dipole's own field; the images of i itself are included.
    """
    alpha, r_cut, k_max = _params_tuple(params)
    positions, mu, box = _as_system(positions, mu, box)
    _check_alpha(alpha)
    _check_rcut(r_cut, box)
    km = _check_kmax(k_max)
    D, _ = depolarisation_factor(box, boundary)
    _, _, _, fr = _real_raw(positions, mu, box, alpha, r_cut)
    _, _, _, fk = _recip_raw(positions, mu, box, alpha, km)
    V = float(np.prod(box))
    return fr + fk + (4.0 * alpha ** 3 / (3.0 * _SQRT_PI)) * mu - (4.0 * np.pi / V) * D * np.sum(mu)


# --------------------------------------------------------------------------------------------
# error estimates and tuning
def force_scale(box, n, mu_rms, *, prefactor) -> float:
    """Reference force 3 prefactor mu_rms^2 / d^4 [N], d = (V/n)^(1/3) (head-to-tail at the mean
    spacing): accuracies are RMS force errors relative to it."""
    box = _as_box(box)
    d = (float(np.prod(box)) / n) ** (1.0 / 3.0)
    return 3.0 * prefactor * mu_rms ** 2 / d ** 4


def real_force_error(box, n, mu_rms, *, alpha, r_cut, prefactor) -> float:
    """Wang-Holm real-space RMS force error estimate [N] (x = alpha r_cut, M2 = n mu_rms^2),
    times _REAL_SAFETY = 1.3 (calibrated for aligned dipoles, see below):
    dF_r = M2 / sqrt(V a^4 r_c^9 N) sqrt(13/6 C^2 + 2/15 D^2 - 13/15 C D) e^{-x^2},
    C = 4x^4 + 6x^2 + 3, D = 8x^6 + 20x^4 + 30x^2 + 15 (times prefactor).  Vectorised in alpha, r_cut."""
    V = float(np.prod(box))
    M2 = n * mu_rms ** 2
    x = np.asarray(alpha) * np.asarray(r_cut)
    x2 = x * x
    C = 4 * x2 * x2 + 6 * x2 + 3
    D = 8 * x2 ** 3 + 20 * x2 * x2 + 30 * x2 + 15
    q = np.sqrt(np.maximum(13.0 / 6.0 * C * C + 2.0 / 15.0 * D * D - 13.0 / 15.0 * C * D, 0.0))
    return (_REAL_SAFETY * prefactor * M2 / np.sqrt(V * np.asarray(alpha) ** 4 * np.asarray(r_cut) ** 9 * n)
            * q * np.exp(-x2))


# Wang-Holm's real-space estimate is derived for randomly oriented dipoles; for z-aligned dipoles
# at random positions it was measured 0.75-1.0 times the true RMS error (N = 128-200, cubic and
# L_z/L_x = 0.4, 2.5 boxes), so it is multiplied by this factor to stay conservative
# (tests/test_ewald.py::test_error_estimates).
_REAL_SAFETY = 1.3


def recip_force_error_axis(L, n, mu_rms, *, V, alpha, n_c, prefactor):
    """Wang-Holm reciprocal RMS force error [N] of the integer cutoff n_c along an axis of length L:
    (8 pi M2 a / V) sqrt(2 pi n_eff^3 / (15 N)) e^{-pi^2 n_c^2 / (a^2 L^2)} (times prefactor).

    Wang-Holm's n_c^3 stands, in their cubic box, for the number of k-vectors per unit k^3 times
    k_c^3, i.e. (k_c L/2 pi)^3 = k_c^3 V/(2 pi)^3; in an orthorhombic box we use that meaning,
    n_eff^3 = n_c^3 V / L^3.  With the literal n_c^3 the estimate was measured 3 times pessimistic
    for L_z/L_x = 4 and this form is within 1.4 (tests/test_ewald.py::test_error_estimates)."""
    M2 = n * mu_rms ** 2
    n_c = np.asarray(n_c, dtype=float)
    alpha = np.asarray(alpha)
    n_eff3 = n_c ** 3 * V / L ** 3
    return (prefactor * 8 * np.pi * M2 * alpha / V * np.sqrt(2 * np.pi * n_eff3 / (15 * n))
            * np.exp(-np.pi ** 2 * n_c ** 2 / (alpha ** 2 * L ** 2)))


def recip_force_error(box, n, mu_rms, *, alpha, k_max, prefactor) -> float:
    """Reciprocal RMS force error [N]: the three per-axis estimates added in quadrature."""
    box = _as_box(box)
    V = float(np.prod(box))
    return float(np.sqrt(sum(recip_force_error_axis(box[a], n, mu_rms, V=V, alpha=alpha,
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
    box = _as_box(box)
    V = float(np.prod(box))
    rho = n / V
    m2 = mu_rms ** 2
    x = alpha * r_cut
    tau = math.erfc(x) + 2 * x / _SQRT_PI * math.exp(-x * x)
    rc5C = 3 * math.erfc(x) + 2 * x / _SQRT_PI * (3 + 2 * x * x) * math.exp(-x * x)
    # truncated - exact = - (tail) ; the tail of the energy is -(2pi/3) rho mu^2 tau
    dU_real = (2 * np.pi / 3) * rho * m2 * tau
    dP_real = (4 * np.pi / 15) * rho ** 2 * m2 * rc5C
    kc = min(2 * np.pi * k_max[a] / box[a] for a in range(3))
    uc = kc / (2 * alpha)
    I2 = uc * math.exp(-uc * uc) / 2 + _SQRT_PI * math.erfc(uc) / 4      # int_uc^inf u^2 e^{-u^2}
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
    ``tune(..., pressure_accuracy=...)`` instead."""
    box = _as_box(box)
    mu = np.asarray(mu, dtype=np.float64)
    V = float(np.prod(box))
    Mz2 = float(np.sum(mu)) ** 2
    x = alpha * r_cut
    tau = math.erfc(x) + 2 * x / _SQRT_PI * math.exp(-x * x)
    rc5C = 3 * math.erfc(x) + 2 * x / _SQRT_PI * (3 + 2 * x * x) * math.exp(-x * x)
    e = -(2 * np.pi / 3) * Mz2 / V * tau
    w = -(2 * np.pi / 15) * Mz2 / V * rc5C * np.diag([1.0, 1.0, 3.0])
    return EFV(prefactor * e, np.zeros((mu.shape[0], 3)), prefactor * w)


# cost model (CPU seconds per unit, 1 thread; measured with time.process_time on BCC N = 1024 on
# the shared 2-core machine, which was heavily loaded: only the ratios matter for the choice):
# a real-space candidate pair (once per unordered pair, half list), an accepted unordered pair
# (erfc, exp, B, C, D, forces, virial, list, transpose and gather), and one (particle, k-vector)
# in the two reciprocal passes.
_COST_CAND = 6.0e-9
_COST_PAIR = 9.0e-8
_COST_KP = 5.0e-9
_TUNE_MARGIN = 0.7


def _cost(n, box, r_cut, k_max):
    V = float(np.prod(box))
    rho = n / V
    nc = _cells(box, r_cut, n)
    span = 2 * _STENCIL + 1
    cell_vol = np.prod(np.where(nc >= span, span, nc) * box / nc)
    real = 0.5 * n * rho * (cell_vol * _COST_CAND + 4.0 / 3.0 * np.pi * r_cut ** 3 * _COST_PAIR)
    nk = (2.0 / 3.0) * np.pi * max(k_max[0], 0.5) * max(k_max[1], 0.5) * k_max[2]
    return real + n * nk * _COST_KP


R_CUT_MARGIN = 0.97
"""Largest r_cut as a fraction of half the shortest side (see ``tune``)."""


def tune(box, n, mu_rms, *, accuracy, prefactor, energy_accuracy=None, pressure_accuracy=None,
         n_alpha=160) -> EwaldParams:
    """Cheapest (alpha, r_cut, k_max) meeting a relative RMS force target.

    box (3,) [m]; n particles; mu_rms [C m]; accuracy: RMS force error / ``force_scale`` [1];
    prefactor [m/F].  Optional controls of the systematic cutoff biases (``cutoff_bias``):
    energy_accuracy relative to prefactor mu_rms^2/d^3 per particle, pressure_accuracy for
    P_z - P_xy relative to prefactor mu_rms^2/d^6 (d = (V/n)^(1/3)).

    Scan: alpha on a log grid; for each alpha and each split of the squared error budget between
    real and reciprocal space, r_cut is the smallest cutoff meeting the Wang-Holm real-space
    estimate and each n_a the smallest integer meeting a third of the reciprocal budget (the
    per-axis estimate); the cheapest by the cost model wins.  r_cut is capped just below half the
    shortest side (minimum image); the scan then moves to larger alpha (more k-vectors), which
    always succeeds, so anisotropic boxes (L_z/L_x = 0.4 .. 2.5 and beyond) never fail.
    """
    box = _as_box(box)
    if not (np.isfinite(accuracy) and 0 < accuracy < 1):
        raise ValueError(f"accuracy must be a relative RMS force error in (0, 1), got {accuracy!r}")
    if int(n) != n or n < 1:
        raise ValueError(f"n must be a positive particle count, got {n!r}")
    if not (np.isfinite(mu_rms) and mu_rms > 0):
        raise ValueError(f"mu_rms must be a positive dipole moment [C m], got {mu_rms!r}")
    V = float(np.prod(box))
    d = (V / n) ** (1.0 / 3.0)
    # aim the estimate at _TUNE_MARGIN x target: the estimates scatter by +-30 % around the measured
    # error (perturbed lattices in L_z/L_x = 0.4 boxes came out 4 % above a target met exactly)
    target = _TUNE_MARGIN * accuracy * force_scale(box, n, mu_rms, prefactor=prefactor)
    # 3 % below the minimum-image limit: the solvers keep parameters until a side moves by 1 %
    # (forcefield.EwaldTuner), so the box may shrink a little under fixed parameters.
    rc_max = 0.5 * box.min() * R_CUT_MARGIN
    # grid: alpha (rows) x budget split s (columns), everything vectorised
    al = np.geomspace(0.3 / d, 40.0 / d, n_alpha)[:, None]
    s = np.array([0.2, 0.35, 0.5, 0.65, 0.8])[None, :]
    t_r = target * np.sqrt(s) + 0 * al
    t_k = target * np.sqrt((1.0 - s) / 3.0) + 0 * al
    A = al + 0 * s
    ok = real_force_error(box, n, mu_rms, alpha=A, r_cut=rc_max, prefactor=prefactor) <= t_r
    # smallest r_cut by bisection in r on the decreasing branch x = alpha r >= 1
    lo = np.minimum(1.0 / A, rc_max)
    hi = np.full_like(A, rc_max)
    lo_ok = real_force_error(box, n, mu_rms, alpha=A, r_cut=lo, prefactor=prefactor) <= t_r
    hi = np.where(lo_ok, lo, hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        good = real_force_error(box, n, mu_rms, alpha=A, r_cut=mid, prefactor=prefactor) <= t_r
        hi = np.where(good, mid, hi)
        lo = np.where(good, lo, mid)
    r_cut = hi
    nn = np.arange(1, 600)
    km = np.zeros(A.shape + (3,), dtype=np.int64)
    for a in range(3):
        err = recip_force_error_axis(box[a], n, mu_rms, V=V, alpha=al[:, :, None], n_c=nn[None, None, :],
                                     prefactor=prefactor)          # (n_alpha, 1, nn)
        good = (err <= t_k[:, :, None]) & (nn[None, None, :] >= A[:, :, None] * box[a] / np.pi)
        has = good.any(axis=2)
        ok &= has
        km[..., a] = nn[np.argmax(good, axis=2)]
    if energy_accuracy is not None or pressure_accuracy is not None:
        # tighten r_cut and k_max until the mean-field cutoff biases (cutoff_bias) are below the
        # targets, half of each budget to real and half to reciprocal space
        rho = n / V
        m2 = mu_rms ** 2
        x_need = np.zeros_like(A)
        u_need = np.zeros_like(A)
        xs = np.linspace(0.5, 12.0, 2300)
        us = np.linspace(0.5, 12.0, 2300)
        tau = special.erfc(xs) + 2 * xs / _SQRT_PI * np.exp(-xs * xs)
        rc5C = 3 * special.erfc(xs) + 2 * xs / _SQRT_PI * (3 + 2 * xs * xs) * np.exp(-xs * xs)
        I2 = us * np.exp(-us * us) / 2 + _SQRT_PI * special.erfc(us) / 4
        I4 = 1.5 * I2 + us ** 3 * np.exp(-us * us) / 2
        if energy_accuracy is not None:
            te = 0.5 * energy_accuracy * prefactor * m2 / d ** 3
            xr = xs[np.argmax((2 * np.pi / 3) * rho * m2 * prefactor * tau <= te)]
            x_need = np.maximum(x_need, xr)
            eu = (m2 / (3 * np.pi)) * 8 * prefactor * A[..., None] ** 3 * I2          # (.., us)
            u_need = np.maximum(u_need, us[np.argmax(eu <= te, axis=-1)])
        if pressure_accuracy is not None:
            tp = 0.5 * pressure_accuracy * prefactor * m2 / d ** 6
            xr = xs[np.argmax((4 * np.pi / 15) * rho ** 2 * m2 * prefactor * rc5C <= tp)]
            x_need = np.maximum(x_need, xr)
            pu = np.abs((rho * m2 / np.pi) * 8 * prefactor * A[..., None] ** 3
                        * ((2 / 3 - 4 / 15) * I2 - (4 / 15) * I4))
            u_need = np.maximum(u_need, us[np.argmax(pu <= tp, axis=-1)])
        r_cut = np.maximum(r_cut, x_need / A)
        ok &= r_cut <= rc_max
        for a in range(3):
            km[..., a] = np.maximum(km[..., a], np.ceil(A * u_need * box[a] / np.pi - 1e-9).astype(np.int64))
    best = None
    for i, j in zip(*np.nonzero(ok)):
        alpha, rc, k3 = float(A[i, j]), float(r_cut[i, j]), tuple(int(v) for v in km[i, j])
        cost = _cost(n, box, rc, k3)
        if best is None or cost < best[0]:
            best = (cost, alpha, rc, k3)
    if best is None:
        raise ValueError(f"no Ewald parameters meet accuracy {accuracy:g} for box {box} with "
                         f"n = {n} (r_cut limited to {rc_max:.4g} m); widen the alpha grid")
    _, alpha, r_cut, km = best
    er = float(real_force_error(box, n, mu_rms, alpha=alpha, r_cut=r_cut, prefactor=prefactor))
    ek = recip_force_error(box, n, mu_rms, alpha=alpha, k_max=km, prefactor=prefactor)
    b = cutoff_bias(box, n, mu_rms, alpha=alpha, r_cut=r_cut, k_max=km, prefactor=prefactor)
    return EwaldParams(alpha=float(alpha), r_cut=float(r_cut), k_max=km,
                       est_force_error=math.hypot(er, ek),
                       est_energy_error=float(abs(b["energy_real"]) + abs(b["energy_recip"])),
                       est_real_force_error=er, est_recip_force_error=ek, accuracy=float(accuracy))
