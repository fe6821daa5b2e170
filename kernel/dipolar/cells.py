"""The cell list of the real-space engine (``real``): layout, counting sort by cell, the z-row
stencil of the half shell, and the sizes of the per-chunk buffers.

Cells are at least r_cut/2 wide across (``Q`` = 2 cells per r_cut) and r_cut/4 (or r_cut/2)
along z; particles are sorted by cell with z fastest, so a z-row of cells is one contiguous range.
Units: positions, box, r_cut [m].
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["Q", "layout", "cell_sort", "row_stencil", "reaction_windows", "candidate_bound"]

Q = 2
"""Cells per r_cut across (x, y): the half shell reaches Q columns of cells in +x."""
_ROW_ZCELLS = 4  # cells >= r_cut/2 across, >= r_cut/_ROW_ZCELLS along the z-rows
_MAX_CELLS_PER_PARTICLE = 2.0


@njit(cache=True, nogil=True)
def row_stencil(nc, csize, rc, q, qz):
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




@njit(cache=True, nogil=True)
def cell_sort(positions, mu, box, nc):
    """Wrap positions into the box and counting-sort them by cell (z fastest); serial, O(N).

    Returns xs, ys, zs, ms (sorted, wrapped [m]), cell index triples (N, 3) int32, cell offsets
    cstart (n_cells + 1) and order (sorted -> original index); ties keep the input order. The
    wrapped coordinates are recomputed in the last pass rather than stored (memory at N = 2^20).
    """
    n = positions.shape[0]
    n0, n1, n2 = nc[0], nc[1], nc[2]
    ncell = n0 * n1 * n2
    cell = np.empty(n, dtype=np.int64)
    cnt = np.zeros(ncell + 1, dtype=np.int64)
    c3 = np.empty(3, dtype=np.int64)
    w3 = np.empty(3)
    for i in range(n):
        _wrap_cell(positions, i, box, nc, c3, w3)
        c = (c3[0] * n1 + c3[1]) * n2 + c3[2]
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
    cs = np.empty((n, 3), dtype=np.int32)
    for k in range(n):
        i = order[k]
        _wrap_cell(positions, i, box, nc, c3, w3)
        xs[k] = w3[0]
        ys[k] = w3[1]
        zs[k] = w3[2]
        ms[k] = mu[i]
        cs[k, 0] = c3[0]
        cs[k, 1] = c3[1]
        cs[k, 2] = c3[2]
    return xs, ys, zs, ms, cs, cstart, order


@njit(cache=True, inline="always")
def _wrap_cell(positions, i, box, nc, c3, w3):
    for a in range(3):
        s = positions[i, a] / box[a]
        s -= math.floor(s)
        c = int(s * nc[a])
        if c >= nc[a]:
            c = nc[a] - 1
        c3[a] = c
        w3[a] = s * box[a]




_LAYOUT_CACHE: dict = {}


def layout(n, box, r_cut):
    """(cells per axis nc, cell size [m], z-row stencil) of the engine; cached per (n, box,
    r_cut) (a solver calls it with the same box many times; 17 us of NumPy on 3-vectors).

    Cells >= r_cut/2 across and >= r_cut/4 along z (the z-rows are then pruned closer to the cut
    sphere) when that gives not many more cells than particles, else r_cut/2 along z; a sparse
    system (still too many cells) gets coarser cells, down to 2 per axis: any cell at least
    r_cut/2 wide works with the +-2 stencil, which the gap test prunes. Offsets are unwrapped,
    each with its own periodic shift, and r_cut <= L/2 leaves one image per pair inside r_cut, so
    offsets reaching the same cell twice are fine; >= 2 cells keep every offset within one wrap.
    """
    key = (int(n), float(box[0]), float(box[1]), float(box[2]), float(r_cut))
    out = _LAYOUT_CACHE.get(key)
    if out is None:
        if len(_LAYOUT_CACHE) > 64:
            _LAYOUT_CACHE.clear()
        out = _LAYOUT_CACHE[key] = _layout(n, box, r_cut)
    return out


def _layout(n, box, r_cut):
    q = Q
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
    rows = row_stencil(nc, csize, float(r_cut), q, qz)
    return nc, csize, rows


@njit(cache=True, nogil=True)
def reaction_windows(cs, cstart, nc, nchunks, q):
    """(nchunks, 3) int64: for each fixed row range of the half list (chunk c holds the sorted
    rows c N / nchunks .. (c + 1) N / nchunks - 1) the first particle lo of its window, the
    window's offset in the shared buffer and its length W: particles lo .. lo + W - 1 (mod N),
    the x columns of the chunk's rows up to +q, every particle its pairs can reach. The
    reactions of a chunk need W rows instead of N (at N = 2^20: 1.3 N in all instead of 8 N)."""
    n = cs.shape[0]
    n0 = nc[0]
    col = nc[1] * nc[2]
    out = np.zeros((nchunks, 3), dtype=np.int64)
    off = 0
    for c in range(nchunks):
        i0, i1 = c * n // nchunks, (c + 1) * n // nchunks
        if i1 > i0:
            x0, x1 = cs[i0, 0], cs[i1 - 1, 0] + q + 1  # columns x0 .. x1 - 1
            lo = cstart[x0 * col]
            if x1 - x0 >= n0:
                w = n
            elif x1 <= n0:
                w = cstart[x1 * col] - lo
            else:  # wraps past the last column
                w = n + cstart[(x1 - n0) * col] - lo
            out[c, 0] = lo
            out[c, 1] = off
            out[c, 2] = w
            off += w
        else:
            out[c, 1] = off
    return out


@njit(cache=True, nogil=True)
def candidate_bound(cstart, rows, n):
    """Most candidates one row of the half list can test: the fullest cell times the cells of
    the stencil, at most N (the size of the per-chunk pair buffers)."""
    occ = 0
    for c in range(cstart.shape[0] - 1):
        occ = max(occ, cstart[c + 1] - cstart[c])
    cells = 0
    for r in range(rows.shape[0]):
        cells += rows[r, 3] - rows[r, 2] + 1
    return min(n, occ * cells) + 1
