"""A Verlet pair list for the short-ranged fast forces of MD (``kernel.fast_pairs``).

The list holds every pair i < j closer than R_i + R_j + reach + b (reach: the range of the
forces beyond contact, b: the buffer) at the positions x_ref of its build. No pair outside it
can come within R_i + R_j + reach while every particle stays within b/2 of x_ref (Allen and
Tildesley, Computer Simulation of Liquids, 2nd ed., section 5.3); ``stale`` tests that, for the
end of a straight drift of dt (exact for a particle outside every listed pair, whose velocity
does not change during the inner loop of r-RESPA) or for the current positions.

Cells no smaller than the largest pair reach, at most about 2N of them (as ``kernel.core``). Serial
Numba loops: the same list (same order) whatever the number of threads.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from kernel.space import min_image_1d

__all__ = ["PairList"]


@njit(cache=True)
def _n_side(box, reach, n):
    # cells no smaller than the reach; at most ~2N cells (clearing the cell heads costs
    # O(cells); a larger cell only adds a few distance checks at these densities)
    side = np.empty(3, np.int64)
    for a in range(3):
        side[a] = max(int(math.floor(box[a] / reach)), 1)
    while side[0] * side[1] * side[2] > max(2 * n, 27) and max(side[0], side[1], side[2]) > 3:
        for a in range(3):
            side[a] = max(int(side[a] * 0.8), 1)
    return side


@njit(cache=True)
def build(x, box, radii, extra, pairs, active, is_active):
    """Pairs i < j with r < R_i + R_j + extra into pairs[:n], their particles (ascending) into
    active[:na]. Returns (n, na); n > len(pairs) means the capacity was too small (the count is
    complete, the list is not)."""
    npart = x.shape[0]
    rmax = 0.0
    for i in range(npart):
        rmax = max(rmax, radii[i])
    side = _n_side(box, 2.0 * rmax + extra, npart)
    nx, ny, nz = side[0], side[1], side[2]
    head = -np.ones(nx * ny * nz, np.int64)
    nxt = -np.ones(npart, np.int64)
    cell = np.empty((npart, 3), np.int64)
    for i in range(npart):
        for a in range(3):
            cell[i, a] = int(math.floor(x[i, a] / box[a] * side[a])) % side[a]
        c = (cell[i, 0] * ny + cell[i, 1]) * nz + cell[i, 2]
        nxt[i] = head[c]
        head[c] = i
        is_active[i] = False
    cap = pairs.shape[0]
    n = 0
    for i in range(npart):
        for ox in range(-1, 2):
            if nx < 3 and ox != 0 and (nx == 1 or ox == 1):
                continue        # fewer than 3 cells along x: visit each distinct cell once
            for oy in range(-1, 2):
                if ny < 3 and oy != 0 and (ny == 1 or oy == 1):
                    continue
                for oz in range(-1, 2):
                    if nz < 3 and oz != 0 and (nz == 1 or oz == 1):
                        continue
                    j = head[(((cell[i, 0] + ox) % nx) * ny + (cell[i, 1] + oy) % ny) * nz
                             + (cell[i, 2] + oz) % nz]
                    while j >= 0:
                        if j > i:
                            r2 = 0.0
                            for a in range(3):
                                d = min_image_1d(x[i, a] - x[j, a], box[a])
                                r2 += d * d
                            rc = radii[i] + radii[j] + extra
                            if r2 < rc * rc:
                                if n < cap:
                                    pairs[n, 0] = i
                                    pairs[n, 1] = j
                                n += 1
                                is_active[i] = True
                                is_active[j] = True
                        j = nxt[j]
    na = 0
    for i in range(npart):
        if is_active[i]:
            active[na] = i
            na += 1
    return n, na


@njit(cache=True)
def stale(x, v, x_ref, box, dt, half_b, only, n_only):
    """True when a particle (of ``only[:n_only]``, or every particle when n_only < 0) may be
    more than b/2 from its position at the last build by the end of a straight drift of dt [s]
    (dt = 0: at its current position)."""
    n = x.shape[0] if n_only < 0 else n_only
    for q in range(n):
        i = q if n_only < 0 else only[q]
        d2 = 0.0
        v2 = 0.0
        for a in range(3):
            d = min_image_1d(x[i, a] - x_ref[i, a], box[a])
            d2 += d * d
            v2 += v[i, a] * v[i, a]
        if math.sqrt(d2) + math.sqrt(v2) * dt > half_b:
            return True
    return False


@njit(cache=True)
def max_speed(v):
    """Largest |v_i| [m/s]."""
    m = 0.0
    for i in range(v.shape[0]):
        m = max(m, v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
    return math.sqrt(m)


class PairList:
    """The list's arrays (pairs, active particles), reference positions and buffer.

    n particles with contact radii ``radii`` (N,) [m]; reach [m]: the forces' range beyond
    contact; buffer [m]: the smallest b. ``counts`` = [pairs, active particles, builds].
    """

    def __init__(self, n, radii, reach, buffer):
        self.radii, self.reach, self.buffer = radii, reach, buffer
        self.pairs = np.empty((max(8 * n, 64), 2), np.int64)
        self.active = np.empty(n, np.int64)
        self.is_active = np.zeros(n, np.bool_)
        self.x_ref = np.empty((n, 3))
        self.counts = np.zeros(3, np.int64)
        self.half_b = 0.5 * buffer

    def build(self, x, box, v_dt=0.0):
        """Rebuild at x (N,3) [m] with b = max(buffer, 2.5 v_dt) (v_dt [m]: max |v| dt, so that
        the fresh list lasts a straight drift of the whole step)."""
        b = max(self.buffer, 2.5 * v_dt)
        while True:
            n, na = build(x, box, self.radii, self.reach + b, self.pairs, self.active,
                          self.is_active)
            if n <= len(self.pairs):
                break
            self.grow(n)
        self.counts[0], self.counts[1] = n, na
        self.counts[2] += 1
        self.half_b = 0.5 * b
        self.x_ref[:] = x

    def grow(self, n):
        """Room for 2n pairs (the contents are rebuilt by the caller)."""
        self.pairs = np.empty((2 * n, 2), np.int64)
