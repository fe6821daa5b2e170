"""The real-space engine of the dipolar Ewald sum: one cell-list half-list loop for z-dipoles.

    U_real = sum_{pairs, r < r_cut} mu_i mu_j (B - z^2 C)      (``pair``: B, C, D and the forces)

Cells are at least r_cut/2 wide across and r_cut/4 (or r_cut/2) along z; every particle visits the
half shell of its cell as z-rows of cells whose periodic shift is known (no minimum-image branch
per pair), each row cut to the particle's own window of the cut sphere; the pairs inside r_cut
are compacted and then evaluated in short vectorisable stages. Each pair is computed once, by the
row of its first member: the reaction goes to a per-chunk buffer (chunks are fixed row ranges,
not threads; each buffer covers only the particles its rows can reach, ``cells.reaction_windows``)
and the buffers are summed in chunk order, energies and virials are summed per chunk and then in
chunk order, so the bits never depend on the number of threads or on which thread ran a chunk
(the 2-thread scheduler, ``schedule``, relies on that).

Besides energy, forces and virial it returns, when asked, the Gaussian z-field at every dipole,
E_i = -dU_real/dmu_i = -sum_j mu_j (B - z^2 C) (mutual induction). ``exact=True`` evaluates erfc
and exp per pair instead of the table (tight references; automatic when alpha r_cut is beyond
the table).

Units: positions [m], mu [C m], box [m], alpha [1/m], r_cut [m], prefactor [m/F]; energies [J],
forces [N], virial [J] (``kernel.efv`` convention), field in Gaussian form [C/m^2] (times the
prefactor: V/m).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..efv import EFV
from . import cells
from .common import as_system, check_alpha, check_r_cut, raise_overlap, work_array
from .pair import BCD_TABLE, TABLE_X_MAX, bcd

__all__ = ["RowsPlan", "real_space", "real_space_field", "CHUNKS"]

CHUNKS = 8
"""Fixed row ranges of the half list, each with its own reaction buffer (summed in this order)."""



@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _real_rows(xs, ys, zs, ms, cxyz, cstart, nc, csize, rows, L, alpha, rc, tab, exact, R, win,
               acc, bad, cap, c0, c1, P):
    """Half-list real space over z-rows of cells, chunks c0 .. c1-1 of the rows; arrays sorted by
    cell (z fastest). A chunk's results do not depend on which call or thread computes it.

    Row i collects the pairs with j in its half shell (each pair once): pass 1 tests the contiguous
    particle range of each z-row with the periodic shift of the row known (no minimum-image
    branches) and compacts the pairs inside r_cut (at most ``cap`` - 1 candidates per row);
    pass 2 evaluates them (``pair.bcd``). F_i and the reactions -F_ij go to chunk ch's window of
    R: rows win[ch, 1] .. + win[ch, 2] hold particles win[ch, 0] + k (mod N), every particle the
    chunk's rows can reach (x columns of its rows to +q); energy and virial to acc[ch], the first
    coincident pair's row (or -1) to bad[ch]; with P (None compiles the field away) the
    potentials sum_j mu_j (B - z^2 C) of both members go to P (same windows).
    """
    n = xs.shape[0]
    nch = win.shape[0]
    n0, n1, n2 = nc[0], nc[1], nc[2]
    Lx, Ly, Lz = L[0], L[1], L[2]
    rc2 = rc * rc
    csx, csy = csize[0], csize[1]
    icsz = 1.0 / csize[2]
    zpad = 1e-9 * csize[2]  # rounding margin: a cell the window touches is never missed
    for ch in prange(c0, c1):
        i0 = (ch * n) // nch
        i1 = ((ch + 1) * n) // nch
        lo = win[ch, 0]
        off = win[ch, 1]
        for k in range(off, off + win[ch, 2]):
            R[k, 0] = 0.0
            R[k, 1] = 0.0
            R[k, 2] = 0.0
            if P is not None:
                P[k] = 0.0
        bj = np.empty(cap, dtype=np.int64)
        bx = np.empty(cap)
        by = np.empty(cap)
        bz = np.empty(cap)
        br = np.empty(cap)
        bB = np.empty(cap)
        bC = np.empty(cap)
        bD = np.empty(cap)
        e = 0.0
        wxx = 0.0
        wyy = 0.0
        wzz = 0.0
        wxy = 0.0
        wxz = 0.0
        wyz = 0.0
        wzx = 0.0
        wzy = 0.0
        first_bad = -1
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
                    # unsigned indices: Numba emits no negative-index wrap for them (the
                    # candidate loop took 0.8 of 1.6 ms at BCC N = 1024, 1e-4; 15 % less)
                    mu_ = np.uint64(m)
                    ju = np.uint64(j0)
                    ju1 = np.uint64(j1)
                    while ju < ju1:
                        dx = xo - xs[ju]
                        dy = yo - ys[ju]
                        dz = zo - zs[ju]
                        r2 = dx * dx + dy * dy + dz * dz
                        bj[mu_] = ju
                        bx[mu_] = dx
                        by[mu_] = dy
                        bz[mu_] = dz
                        br[mu_] = r2
                        if r2 < rc2:
                            mu_ += np.uint64(1)
                        ju += np.uint64(1)
                    m = np.int64(mu_)
            # stage A (no gathers, vectorisable): 1/r; short dependency chains in stage B
            nb = 0
            for q in range(m):
                r2 = br[q]
                if r2 == 0.0:  # coincident dipoles: reported by the wrapper
                    nb += 1
                    r2 = rc2  # any finite value; the wrapper raises
                bD[q] = r2
                br[q] = 1.0 / math.sqrt(r2)
            if nb > 0 and first_bad < 0:
                first_bad = i
            # stage B: B, C, D (from the table: x = alpha r < alpha r_cut, inside it)
            for q in range(m):
                bB[q], bC[q], bD[q] = bcd(bD[q], br[q], alpha, tab, exact)
            # stage C: pair forces, energy, virial, reactions
            mi = ms[i]
            fx = 0.0
            fy = 0.0
            fz = 0.0
            phi = 0.0
            for q in range(m):
                j = bj[q]
                ju = np.uint64(j)
                dx = bx[q]
                dy = by[q]
                dz = bz[q]
                C = bC[q]
                mm = mi * ms[ju]
                z2 = dz * dz
                pot = bB[q] - z2 * C
                e += mm * pot
                tt = mm * (C - z2 * bD[q])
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
                k = j - lo
                if k < 0:
                    k += n
                ku = np.uint64(off + k)
                R[ku, 0] -= gx_
                R[ku, 1] -= gy_
                R[ku, 2] -= gz_
                if P is not None:
                    phi += ms[ju] * pot
                    P[ku] += mi * pot
            k = i - lo
            if k < 0:
                k += n
            R[off + k, 0] += fx
            R[off + k, 1] += fy
            R[off + k, 2] += fz
            if P is not None:
                P[off + k] += phi
        bad[ch] = first_bad
        acc[ch, 0] = e
        acc[ch, 1] = wxx
        acc[ch, 2] = wyy
        acc[ch, 3] = wzz
        acc[ch, 4] = wxy
        acc[ch, 5] = wxz
        acc[ch, 6] = wyz
        acc[ch, 7] = wzx
        acc[ch, 8] = wzy


@njit(cache=True, nogil=True, parallel=True)
def _reduce_chunks(R, win, order, F, P, G):
    """F[order[i]] = sum of particle i's entries in the chunk windows, in chunk order (parallel
    over particles, own rows); with P, G[order[i]] = -the same sum of P (the field)."""
    n = order.shape[0]
    nch = win.shape[0]
    for i in prange(n):
        o = order[i]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        p = 0.0
        for c in range(nch):
            k = i - win[c, 0]
            if k < 0:
                k += n
            if k < win[c, 2]:
                k += win[c, 1]
                fx += R[k, 0]
                fy += R[k, 1]
                fz += R[k, 2]
                if P is not None:
                    p += P[k]
        F[o, 0] = fx
        F[o, 1] = fy
        F[o, 2] = fz
        if P is not None:
            G[o] = -p


@njit(cache=True, nogil=True)
def _sum_chunks(acc):
    """Serial fixed-order energy/virial sums over chunks."""
    t = np.zeros(acc.shape[1])
    for c in range(acc.shape[0]):
        for a in range(acc.shape[1]):
            t[a] += acc[c, a]
    return t


class RowsPlan:
    """One real-space evaluation: cell-sorted arrays and result buffers (the caller thread's work
    arrays), computed chunk by chunk by ``run`` (from any threads, each chunk once) and summed in
    a fixed order by ``finish``, so the bits never depend on who ran which chunk.

    Arguments as ``real_space`` (checked there); field: also accumulate the z-field. The sorted
    particles (xs, ys, zs, ms; ``unsort`` maps arrays in that order back) serve SPME too."""

    def __init__(self, positions, mu, box, *, alpha, r_cut, exact=False, field=False):
        n = positions.shape[0]
        self.n, self.box, self.alpha, self.r_cut = n, box, float(alpha), float(r_cut)
        # the table covers x = alpha r < TABLE_X_MAX only
        self.exact = bool(exact) or self.alpha * self.r_cut >= TABLE_X_MAX
        self.nc, self.csize, self.rows = cells.layout(n, box, self.r_cut)
        self.xs, self.ys, self.zs, self.ms, self.cs, self.cstart, self.order = cells.cell_sort(
            positions, mu, box, self.nc)
        self.win = cells.reaction_windows(self.cs, self.cstart, self.nc, CHUNKS, cells.Q)
        self.cap = cells.candidate_bound(self.cstart, self.rows, n)
        total = int(self.win[-1, 1] + self.win[-1, 2])
        self.R = work_array("R", (total, 3))  # each chunk zeroes its own window
        self.P = work_array("P", (total,)) if field else None
        self.acc = np.empty((CHUNKS, 9))
        self.bad = np.empty(CHUNKS, dtype=np.int64)

    def run(self, c0, c1):
        """Compute chunks c0 .. c1 - 1 (of CHUNKS)."""
        _real_rows(self.xs, self.ys, self.zs, self.ms, self.cs, self.cstart, self.nc, self.csize,
                   self.rows, self.box, self.alpha, self.r_cut, BCD_TABLE, self.exact, self.R,
                   self.win, self.acc, self.bad, self.cap, c0, c1, self.P)

    def unsort(self, a):
        """An array (N, ...) in the sorted order -> the same in the input order (a new array)."""
        out = np.empty_like(a)
        out[self.order] = a
        return out

    def finish(self, prefactor):
        """(EFV [J, N, J] times prefactor, Gaussian z-field (N,) or None) once every chunk ran."""
        if np.any(self.bad >= 0):
            raise_overlap(int(self.order[int(self.bad[self.bad >= 0][0])]))
        F = np.empty((self.n, 3))
        G = np.empty(self.n) if self.P is not None else None
        _reduce_chunks(self.R, self.win, self.order, F, self.P, G)
        t = _sum_chunks(self.acc)
        W = np.array([[t[1], t[4], t[5]],
                      [t[4], t[2], t[6]],
                      [t[7], t[8], t[3]]])
        if prefactor != 1.0:
            F *= prefactor
        return EFV(float(prefactor * t[0]), F, prefactor * W), G


def _plan(positions, mu, box, alpha, r_cut, exact, field):
    positions, mu, box = as_system(positions, mu, box)
    check_alpha(alpha)
    check_r_cut(r_cut, box)
    plan = RowsPlan(positions, mu, box, alpha=alpha, r_cut=r_cut, exact=exact, field=field)
    plan.run(0, CHUNKS)
    return plan


def real_space(positions, mu, box, *, alpha, r_cut, prefactor, exact=False) -> EFV:
    """Real-space Ewald term of z-dipoles.

    Parameters
    ----------
    positions : (N, 3) array [m]
        Any real values (wrapped here).
    mu : (N,) array [C m]
        z-moments.
    box : (3,) array [m]
        Orthorhombic periodic box.
    alpha : float [1/m]
        Ewald splitting parameter.
    r_cut : float [m]
        Real-space cutoff, at most half the shortest side.
    prefactor : float [m/F]
        1/(4 pi EPS0 eps_m).
    exact : bool
        erfc and exp per pair instead of the B, C, D table (tight references).

    Returns
    -------
    EFV
        energy [J], forces (N, 3) [N], virial (3, 3) [J] of the pairs within r_cut.
    """
    return _plan(positions, mu, box, alpha, r_cut, exact, False).finish(prefactor)[0]


def real_space_field(positions, mu, box, *, alpha, r_cut, exact=False) -> np.ndarray:
    """Gaussian z-field of the real-space term at each dipole, -dU_real/dmu_i / prefactor.

    Parameters
    ----------
    positions, mu, box, alpha, r_cut, exact
        As ``real_space``.

    Returns
    -------
    (N,) array [C/m^2]
        The field in the input order.
    """
    return _plan(positions, mu, box, alpha, r_cut, exact, True).finish(1.0)[1]
