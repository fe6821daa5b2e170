"""Pairs within a range: a serial cell list for the Newton model's long dipole range.

``close_pairs(x, box, r)`` gives the pairs (i < j) closer than r [m] with d = x_i - x_j
(minimum image), like ``kernel.lattice.close_pairs`` (a periodic k-d tree), in a fixed order
(cells, then particles). With at least 3 cells of side >= r along every axis each pair is
found once in the 27 neighbouring cells; otherwise the k-d tree is used. Measured at N = 1024,
r = 9 sigma (25,000 pairs): the tree 12 ms, the cell list about 2 ms.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from kernel import lattice
from kernel.space import wrap

__all__ = ["close_pairs"]


@njit(cache=True)
def _cells(x, box, n_side):
    n = x.shape[0]
    ncell = n_side[0] * n_side[1] * n_side[2]
    head = -np.ones(ncell, np.int64)
    nxt = -np.ones(n, np.int64)
    cidx = np.empty((n, 3), np.int64)
    for i in range(n):
        for a in range(3):
            cidx[i, a] = int(math.floor(x[i, a] / box[a] * n_side[a])) % n_side[a]
        c = (cidx[i, 0] * n_side[1] + cidx[i, 1]) * n_side[2] + cidx[i, 2]
        nxt[i] = head[c]
        head[c] = i
    return head, nxt, cidx


@njit(cache=True)
def _pairs(x, box, r, n_side, fill, out_pairs, out_d):
    """Count the pairs (fill False) or write them (fill True); returns the count."""
    head, nxt, cidx = _cells(x, box, n_side)
    r2 = r * r
    half = 0.5 * box
    count = 0
    for i in range(x.shape[0]):
        for ox in range(-1, 2):
            for oy in range(-1, 2):
                for oz in range(-1, 2):
                    cx = (cidx[i, 0] + ox) % n_side[0]
                    cy = (cidx[i, 1] + oy) % n_side[1]
                    cz = (cidx[i, 2] + oz) % n_side[2]
                    j = head[(cx * n_side[1] + cy) * n_side[2] + cz]
                    while j >= 0:
                        if j > i:
                            dx = x[i, 0] - x[j, 0]
                            dy = x[i, 1] - x[j, 1]
                            dz = x[i, 2] - x[j, 2]
                            # wrapped positions: |d| < L, one image shift at most
                            if dx > half[0]:
                                dx -= box[0]
                            elif dx < -half[0]:
                                dx += box[0]
                            if dy > half[1]:
                                dy -= box[1]
                            elif dy < -half[1]:
                                dy += box[1]
                            if dz > half[2]:
                                dz -= box[2]
                            elif dz < -half[2]:
                                dz += box[2]
                            if dx * dx + dy * dy + dz * dz < r2:
                                if fill:
                                    out_pairs[count, 0] = i
                                    out_pairs[count, 1] = j
                                    out_d[count, 0] = dx
                                    out_d[count, 1] = dy
                                    out_d[count, 2] = dz
                                count += 1
                        j = nxt[j]
    return count


def close_pairs(positions, box, r):
    """Pairs (M, 2) closer than r [m] (minimum image) and their vectors d = x_i - x_j (M, 3)."""
    box = np.asarray(box, float)
    n_side = np.floor(box / r).astype(np.int64)
    if np.any(n_side < 3):
        return lattice.close_pairs(positions, box, r)
    x = np.ascontiguousarray(wrap(np.asarray(positions, float), box))
    pairs, d = np.empty((0, 2), np.int64), np.empty((0, 3))
    m = _pairs(x, box, float(r), n_side, False, pairs, d)
    pairs, d = np.empty((m, 2), np.int64), np.empty((m, 3))
    _pairs(x, box, float(r), n_side, True, pairs, d)
    return pairs, d
