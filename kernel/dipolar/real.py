"""The real-space engine of the dipolar Ewald sum: one cell-list half-list loop for z-dipoles.

    U_real = sum_{pairs, r < r_cut} mu_i mu_j (B - z^2 C)      (``pair``: B, C, D and the forces)

Cells are at least r_cut/2 wide across and r_cut/4 (or r_cut/2) along z; every particle visits the
half shell of its cell as z-rows of cells whose periodic shift is known (no minimum-image branch
per pair), each row cut to the particle's own window of the cut sphere; the pairs inside r_cut
are compacted and then evaluated in short vectorisable stages. Each pair is computed once, by the
row of its first member: the reaction goes to a per-chunk buffer (chunks are fixed row ranges,
not threads) and the buffers are summed in chunk order, energies and virials are summed serially
over rows, so the bits never depend on the number of threads or on which thread ran a chunk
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
from .common import as_system, check_alpha, check_r_cut, raise_overlap, work_array
from .pair import BCD_TABLE, TABLE_X_MAX, bcd

__all__ = ["RowsPlan", "real_space", "real_space_field", "CHUNKS"]

CHUNKS = 8
"""Fixed row ranges of the half list, each with its own reaction buffer (summed in this order)."""

_ROW_ZCELLS = 4  # cells >= r_cut/2 across, >= r_cut/_ROW_ZCELLS along the z-rows
_MAX_CELLS_PER_PARTICLE = 2.0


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
def _real_rows(xs, ys, zs, ms, cxyz, cstart, nc, csize, rows, L, alpha, rc, tab, exact, R, es, ws,
               bad, c0, c1, P):
    """Half-list real space over z-rows of cells, chunks c0 .. c1-1 of the rows; arrays sorted by
    cell (z fastest). A chunk's results do not depend on which call or thread computes it.

    Row i collects the pairs with j in its half shell (each pair once): pass 1 tests the contiguous
    particle range of each z-row with the periodic shift of the row known (no minimum-image
    branches) and compacts the pairs inside r_cut; pass 2 evaluates them (``pair.bcd``).
    F_i and the reactions -F_ij go to R[chunk], energy/virial to row i of es/ws; with P (None
    compiles the field away) the potentials sum_j mu_j (B - z^2 C) of both members go to P[chunk].
    """
    n = xs.shape[0]
    nch = R.shape[0]
    n0, n1, n2 = nc[0], nc[1], nc[2]
    Lx, Ly, Lz = L[0], L[1], L[2]
    rc2 = rc * rc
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
            if P is not None:
                P[ch, i] = 0.0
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
            phi = 0.0
            nb = 0
            # stage A (no gathers, vectorisable): 1/r; short dependency chains in stage B
            for q in range(m):
                r2 = bx[q] * bx[q] + by[q] * by[q] + bz[q] * bz[q]
                if r2 == 0.0:  # coincident dipoles: reported by the wrapper
                    nb += 1
                    r2 = rc2  # any finite value; the wrapper raises
                br[q] = 1.0 / math.sqrt(r2)
            # stage B: B, C, D (from the table: x = alpha r < alpha r_cut, inside it)
            for q in range(m):
                r2 = bx[q] * bx[q] + by[q] * by[q] + bz[q] * bz[q]
                bB[q], bC[q], bD[q] = bcd(r2, br[q], alpha, tab, exact)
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
                pot = B - z2 * C
                e += mm * pot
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
                if P is not None:
                    phi += ms[j] * pot
                    P[ch, j] += mi * pot
            bad[i] = nb
            Rc[i, 0] += fx
            Rc[i, 1] += fy
            Rc[i, 2] += fz
            if P is not None:
                P[ch, i] += phi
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
def _reduce_chunks(R, order, F, P, G):
    """F[order[i]] = sum_c R[c, i] in chunk order (parallel over particles, own rows); with P,
    G[order[i]] = -sum_c P[c, i] (the field)."""
    nch = R.shape[0]
    for i in prange(R.shape[1]):
        o = order[i]
        for a in range(3):
            f = 0.0
            for c in range(nch):
                f += R[c, i, a]
            F[o, a] = f
        if P is not None:
            p = 0.0
            for c in range(nch):
                p += P[c, i]
            G[o] = -p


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




_ROWS_CACHE: dict = {}


def _layout(n, box, r_cut):
    """(cells per axis nc, cell size [m], z-row stencil) of the engine; stencils are cached.

    Cells >= r_cut/2 across and >= r_cut/4 along z (the z-rows are then pruned closer to the cut
    sphere) when that gives not many more cells than particles, else r_cut/2 along z; a sparse
    system (still too many cells) gets coarser cells, down to 2 per axis: any cell at least
    r_cut/2 wide works with the +-2 stencil, which the gap test prunes. Offsets are unwrapped,
    each with its own periodic shift, and r_cut <= L/2 leaves one image per pair inside r_cut, so
    offsets reaching the same cell twice are fine; >= 2 cells keep every offset within one wrap.
    """
    q = 2
    for qz in (_ROW_ZCELLS, 2):
        nc = np.floor(np.array([q, q, qz]) * box / r_cut).astype(np.int64)
        if (nc[:2].min() >= q and nc[2] >= qz
                and nc.prod() <= max(_MAX_CELLS_PER_PARTICLE * n, 125 * qz / q)):
            break
    else:
        nc = np.maximum(nc, q)
        while nc.prod() > max(125, 2 * n) and nc.max() > q:
            nc = np.where(nc == nc.max(), np.maximum(q, nc // 2), nc)
    csize = box / nc
    key = (q, qz, tuple(nc), tuple(np.round(csize, 12)), float(r_cut))
    rows = _ROWS_CACHE.get(key)
    if rows is None:
        if len(_ROWS_CACHE) > 32:
            _ROWS_CACHE.clear()
        rows = _ROWS_CACHE[key] = _row_stencil(nc, csize, float(r_cut), q, qz)
    return nc, csize, rows


class RowsPlan:
    """One real-space evaluation: cell-sorted arrays and result buffers (the caller thread's work
    arrays), computed chunk by chunk by ``run`` (from any threads, each chunk once) and summed in
    a fixed order by ``finish``, so the bits never depend on who ran which chunk.

    Arguments as ``real_space`` (checked there); field: also accumulate the z-field."""

    def __init__(self, positions, mu, box, *, alpha, r_cut, exact=False, field=False):
        n = positions.shape[0]
        self.n, self.box, self.alpha, self.r_cut = n, box, float(alpha), float(r_cut)
        # the table covers x = alpha r < TABLE_X_MAX only
        self.exact = bool(exact) or self.alpha * self.r_cut >= TABLE_X_MAX
        self.nc, self.csize, self.rows = _layout(n, box, self.r_cut)
        self.xs, self.ys, self.zs, self.ms, self.cs, self.cstart, self.order = _cell_sort(
            positions, mu, box, self.nc)
        self.R = work_array("R", (CHUNKS, n, 3))  # each chunk zeroes its own buffer
        self.P = work_array("P", (CHUNKS, n)) if field else None
        self.es = work_array("es", (n,))
        self.ws = work_array("ws", (n, 8))
        self.bad = work_array("bad", (n,), np.int64)

    def run(self, c0, c1):
        """Compute chunks c0 .. c1 - 1 (of CHUNKS)."""
        _real_rows(self.xs, self.ys, self.zs, self.ms, self.cs, self.cstart, self.nc, self.csize,
                   self.rows, self.box, self.alpha, self.r_cut, BCD_TABLE, self.exact, self.R,
                   self.es, self.ws, self.bad, c0, c1, self.P)

    def finish(self, prefactor):
        """(EFV [J, N, J] times prefactor, Gaussian z-field (N,) or None) once every chunk ran."""
        if self.bad.any():
            raise_overlap(int(self.order[int(np.argmax(self.bad > 0))]))
        F = work_array("F_real", (self.n, 3))  # returned as prefactor * F (a new array)
        G = np.empty(self.n) if self.P is not None else None
        _reduce_chunks(self.R, self.order, F, self.P, G)
        e, w = _sum_rows(self.es, self.ws)
        W = np.array([[w[0], w[3], w[4]],
                      [w[3], w[1], w[5]],
                      [w[6], w[7], w[2]]])
        return EFV(float(prefactor * e), prefactor * F, prefactor * W), G


def _plan(positions, mu, box, alpha, r_cut, exact, field):
    positions, mu, box = as_system(positions, mu, box)
    check_alpha(alpha)
    check_r_cut(r_cut, box)
    plan = RowsPlan(positions, mu, box, alpha=alpha, r_cut=r_cut, exact=exact, field=field)
    plan.run(0, CHUNKS)
    return plan


def real_space(positions, mu, box, *, alpha, r_cut, prefactor, exact=False) -> EFV:
    """Real-space Ewald term of z-dipoles: EFV (energy [J], forces (N, 3) [N], virial [J]).

    positions (N, 3) [m] (any real values: wrapped here); mu (N,) z-moments [C m]; box (3,) [m];
    alpha [1/m]; r_cut [m] (at most half the shortest side); prefactor [m/F] (1/(4 pi EPS0
    eps_m)); exact: erfc and exp per pair instead of the table."""
    return _plan(positions, mu, box, alpha, r_cut, exact, False).finish(prefactor)[0]


def real_space_field(positions, mu, box, *, alpha, r_cut, exact=False) -> np.ndarray:
    """Gaussian z-field (N,) [C/m^2] of the real-space term at each dipole, -dU_real/dmu_i / prefactor.
    Arguments as ``real_space``."""
    return _plan(positions, mu, box, alpha, r_cut, exact, True).finish(1.0)[1]
