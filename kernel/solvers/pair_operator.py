"""A sum of pair terms as a linear operator: the Newton model without a sparse matrix.

The model of ``newton_step`` is H = sum over pairs (i, j) of [[B, -B], [-B, B]] (one 3x3 block
B per spring, dipole pair and active contact) plus a diagonal shift. ``PairOperator`` keeps the
pairs and blocks and applies H in one serial Numba loop (the same order every call: results do
not depend on the number of threads); ``BlockInverse`` inverts its cluster-diagonal blocks (3x3
for a particle in no cluster) for the preconditioner. Building a CSR matrix of the same terms
cost more than the conjugate gradients themselves (measured: 14 ms per iteration at N = 128).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
from numba import njit

__all__ = ["PairOperator", "BlockInverse"]


@njit(cache=True)
def _matvec(pairs, blocks, shift, v, out):
    """out = (sum of pair terms + shift) v; v, out (3N,)."""
    for k in range(v.shape[0]):
        out[k] = shift * v[k]
    for m in range(pairs.shape[0]):
        i3 = 3 * pairs[m, 0]
        j3 = 3 * pairs[m, 1]
        d0 = v[i3] - v[j3]
        d1 = v[i3 + 1] - v[j3 + 1]
        d2 = v[i3 + 2] - v[j3 + 2]
        for a in range(3):
            y = blocks[m, a, 0] * d0 + blocks[m, a, 1] * d1 + blocks[m, a, 2] * d2
            out[i3 + a] += y
            out[j3 + a] -= y


@njit(cache=True)
def _diagonal_blocks(pairs, blocks, n, shift):
    """(N, 3, 3): each particle's diagonal block, sum of its pairs' B plus shift I."""
    out = np.zeros((n, 3, 3))
    for m in range(pairs.shape[0]):
        for a in range(3):
            for b in range(3):
                out[pairs[m, 0], a, b] += blocks[m, a, b]
                out[pairs[m, 1], a, b] += blocks[m, a, b]
    for i in range(n):
        for a in range(3):
            out[i, a, a] += shift
    return out


class PairOperator:
    """H = sum of pair terms + shift I [N/m] on 3N: ``parts`` a tuple of (pairs (M, 2),
    blocks (M, 3, 3) [N/m]) (more terms are another part: nothing is copied)."""

    def __init__(self, pairs, blocks, n, shift=0.0, parts=None):
        if parts is None:
            parts = ((np.ascontiguousarray(pairs, np.int64),
                      np.ascontiguousarray(blocks, np.float64)),)
        self.parts = parts
        self.n = int(n)
        self.shift = float(shift)

    def __matmul__(self, v):
        v = np.ascontiguousarray(v, np.float64)
        out = np.empty(3 * self.n)
        _matvec(self.parts[0][0], self.parts[0][1], self.shift, v, out)
        extra = np.empty(3 * self.n)
        for pairs, blocks in self.parts[1:]:
            _matvec(pairs, blocks, 0.0, v, extra)
            out += extra
        return out

    def shifted(self, shift) -> "PairOperator":
        return PairOperator(None, None, self.n, shift, self.parts)

    def plus(self, pairs, blocks) -> "PairOperator":
        """This operator with more pair terms."""
        part = (np.ascontiguousarray(pairs, np.int64), np.ascontiguousarray(blocks, np.float64))
        return PairOperator(None, None, self.n, self.shift, self.parts + (part,))

    def gershgorin(self) -> float:
        """An upper bound [N/m] of |eigenvalues| of the pair terms: the largest absolute row
        sum (each pair's |B| enters the rows of i and j twice: diagonal and off-diagonal)."""
        acc = np.zeros((3, self.n))
        for pairs, blocks in self.parts:
            rows = 2.0 * np.abs(blocks).sum(axis=2)          # (M, 3)
            for a in range(3):
                acc[a] += (np.bincount(pairs[:, 0], rows[:, a], self.n)
                           + np.bincount(pairs[:, 1], rows[:, a], self.n))
        return float(acc.max()) if self.n else 0.0

    def diagonal_blocks(self):
        out = _diagonal_blocks(self.parts[0][0], self.parts[0][1], self.n, self.shift)
        for pairs, blocks in self.parts[1:]:
            out += _diagonal_blocks(pairs, blocks, self.n, 0.0)
        return out

    def to_csr(self):
        """The same operator as a sparse matrix (tests, diagnostics)."""
        from kernel.springs import pair_stiffness_matrix
        m = self.shift * sparse.identity(3 * self.n)
        for pairs, blocks in self.parts:
            m = m + pair_stiffness_matrix(pairs, blocks, self.n)
        return m.tocsr()


@njit(cache=True)
def _cluster_inverses(diag, pairs, blocks, labels, members, starts, assemble_only):
    """Every cluster's dense block (inverted unless ``assemble_only``), flattened: cluster c
    (members members[starts[c]:starts[c + 1]], s of them) at offset 9 sum_{c' < c} s_c'^2;
    its diagonal from ``diag``, its off-diagonal from the inner pairs."""
    n_cl = starts.shape[0] - 1
    local = np.empty(diag.shape[0], np.int64)
    offsets = np.zeros(n_cl + 1, np.int64)
    for c in range(n_cl):
        s = starts[c + 1] - starts[c]
        offsets[c + 1] = offsets[c] + 9 * s * s
        for k in range(s):
            local[members[starts[c] + k]] = k
    cluster_of = np.full(diag.shape[0], -1, np.int64)
    for c in range(n_cl):
        for k in range(starts[c], starts[c + 1]):
            cluster_of[members[k]] = c
    dense = np.zeros(offsets[n_cl])
    for c in range(n_cl):
        s3 = 3 * (starts[c + 1] - starts[c])
        for k in range(starts[c], starts[c + 1]):
            li = local[members[k]]
            for a in range(3):
                for b in range(3):
                    dense[offsets[c] + (3 * li + a) * s3 + 3 * li + b] = diag[members[k], a, b]
    for m in range(pairs.shape[0]):
        i, j = pairs[m, 0], pairs[m, 1]
        c = cluster_of[i]
        if c < 0 or cluster_of[j] != c:
            continue
        s3 = 3 * (starts[c + 1] - starts[c])
        li, lj = local[i], local[j]
        for a in range(3):
            for b in range(3):
                dense[offsets[c] + (3 * li + a) * s3 + 3 * lj + b] -= blocks[m, a, b]
                dense[offsets[c] + (3 * lj + a) * s3 + 3 * li + b] -= blocks[m, b, a]
    if not assemble_only:
        dense = _invert_clusters(dense, offsets, starts)
    return dense, offsets


@njit(cache=True)
def _invert_clusters(dense, offsets, starts):
    """The flattened cluster blocks, each replaced by its inverse."""
    for c in range(starts.shape[0] - 1):
        s3 = 3 * (starts[c + 1] - starts[c])
        blk = np.empty((s3, s3))
        for a in range(s3):
            for b in range(s3):
                blk[a, b] = dense[offsets[c] + a * s3 + b]
        inv = np.linalg.inv(blk)
        for a in range(s3):
            for b in range(s3):
                dense[offsets[c] + a * s3 + b] = inv[a, b]
    return dense


@njit(cache=True)
def _apply(single, inv_single, members, starts, dense, offsets, r, out):
    """out = M r (``BlockInverse``)."""
    for k in range(single.shape[0]):
        i3 = 3 * single[k]
        for a in range(3):
            out[i3 + a] = (inv_single[k, a, 0] * r[i3] + inv_single[k, a, 1] * r[i3 + 1]
                           + inv_single[k, a, 2] * r[i3 + 2])
    for c in range(starts.shape[0] - 1):
        s = starts[c + 1] - starts[c]
        s3 = 3 * s
        for p in range(s):
            ip = 3 * members[starts[c] + p]
            for a in range(3):
                acc = 0.0
                row = offsets[c] + (3 * p + a) * s3
                for q in range(s):
                    iq = 3 * members[starts[c] + q]
                    acc += (dense[row + 3 * q] * r[iq] + dense[row + 3 * q + 1] * r[iq + 1]
                            + dense[row + 3 * q + 2] * r[iq + 2])
                out[ip + a] = acc


class BlockInverse:
    """Inverse of the cluster-diagonal blocks of a ``PairOperator`` (clusters: ``labels`` (N,);
    a particle alone in its cluster gets its 3x3 block), applied as ``M @ r``."""

    def __init__(self, op: PairOperator, labels):
        diag = op.diagonal_blocks()
        sizes = np.bincount(labels)
        single = sizes[labels] == 1
        self.single = np.flatnonzero(single)
        self.inv_single = np.ascontiguousarray(np.linalg.inv(diag[self.single]))
        grouped = np.flatnonzero(~single)
        self.members = np.ascontiguousarray(grouped[np.argsort(labels[grouped], kind="stable")])
        counts = np.bincount(labels[self.members], minlength=len(sizes))
        counts = counts[counts > 0]
        self.starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.dense, self.offsets = None, None
        for pairs, blocks in op.parts:     # the cluster blocks need every part's inner pairs
            dense, self.offsets = _cluster_inverses(diag, pairs, blocks,
                                                    np.asarray(labels, np.int64),
                                                    self.members, self.starts, True)
            self.dense = dense if self.dense is None else self.dense + dense
            diag = np.zeros_like(diag)      # the diagonal enters once
        self.dense = _invert_clusters(self.dense, self.offsets, self.starts)

    def __matmul__(self, r):
        out = np.empty(r.shape[0])
        _apply(self.single, self.inv_single, self.members, self.starts, self.dense,
               self.offsets, np.ascontiguousarray(r), out)
        return out
