"""The gradients of pair distances, J (M, 3N), as an operator (``active``'s constraints).

Row k of J is +n_k at particle i and -n_k at j (pair (i, j), n = (x_i - x_j) / r). ``J @ v``,
``J.T @ y`` and the least-squares solve (J J^T + reg) y = rhs are serial Numba loops; J J^T is
block diagonal over the clusters the pairs form (pairs in different clusters share no
particle), so each cluster is solved densely on its own (clusters of touching particles are
chains and small aggregates: at most 21 particles in random N = 1024 at 250 MV/m, Y = 300 Pa).
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["PairJacobian"]


@njit(cache=True)
def _jv(pairs, unit, v):
    out = np.empty(pairs.shape[0])
    for k in range(pairs.shape[0]):
        i3, j3 = 3 * pairs[k, 0], 3 * pairs[k, 1]
        out[k] = (unit[k, 0] * (v[i3] - v[j3]) + unit[k, 1] * (v[i3 + 1] - v[j3 + 1])
                  + unit[k, 2] * (v[i3 + 2] - v[j3 + 2]))
    return out


@njit(cache=True)
def _jtv(pairs, unit, y, n):
    out = np.zeros(3 * n)
    for k in range(pairs.shape[0]):
        i3, j3 = 3 * pairs[k, 0], 3 * pairs[k, 1]
        for a in range(3):
            out[i3 + a] += y[k] * unit[k, a]
            out[j3 + a] -= y[k] * unit[k, a]
    return out


@njit(cache=True)
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True)
def _gram_solve(pairs, unit, rhs, n, reg):
    """(J J^T + reg I) y = rhs, cluster by cluster."""
    m = pairs.shape[0]
    parent = np.arange(n)
    for k in range(m):
        a, b = _find(parent, pairs[k, 0]), _find(parent, pairs[k, 1])
        if a != b:
            parent[max(a, b)] = min(a, b)
    root = np.empty(m, np.int64)
    for k in range(m):
        root[k] = _find(parent, pairs[k, 0])
    order = np.argsort(root, kind="mergesort")
    y = np.empty(m)
    start = 0
    while start < m:
        stop = start
        while stop < m and root[order[stop]] == root[order[start]]:
            stop += 1
        idx = order[start:stop]
        g = np.zeros((stop - start, stop - start))
        for p in range(stop - start):
            for q in range(p, stop - start):
                kp, kq = idx[p], idx[q]
                s = 0.0
                for ep in range(2):
                    for eq in range(2):
                        if pairs[kp, ep] == pairs[kq, eq]:
                            sign = (1.0 if ep == 0 else -1.0) * (1.0 if eq == 0 else -1.0)
                            s += sign * (unit[kp, 0] * unit[kq, 0] + unit[kp, 1] * unit[kq, 1]
                                         + unit[kp, 2] * unit[kq, 2])
                g[p, q] = s
                g[q, p] = s
            g[p, p] += reg
        sol = np.linalg.solve(g, rhs[idx])
        for p in range(stop - start):
            y[idx[p]] = sol[p]
        start = stop
    return y


class _Transposed:
    def __init__(self, jac):
        self.jac = jac

    def __matmul__(self, y):
        j = self.jac
        return _jtv(j.pairs, j.unit, np.ascontiguousarray(y, np.float64), j.n)


class PairJacobian:
    """J (M, 3N) of the pairs (M, 2) with unit vectors (M, 3): ``J @ v`` (3N,) -> (M,),
    ``J.T @ y`` (M,) -> (3N,), ``gram_solve(rhs)``."""

    def __init__(self, pairs, unit, n):
        self.pairs = np.ascontiguousarray(pairs, np.int64)
        self.unit = np.ascontiguousarray(unit, np.float64)
        self.n = int(n)
        self.T = _Transposed(self)

    def __matmul__(self, v):
        return _jv(self.pairs, self.unit, np.ascontiguousarray(v, np.float64))

    def gram_solve(self, rhs, reg):
        """y with (J J^T + reg I) y = rhs."""
        if len(self.pairs) == 0:
            return np.zeros(0)
        return _gram_solve(self.pairs, self.unit, np.ascontiguousarray(rhs, np.float64),
                           self.n, float(reg))
