"""Harmonic small-strain response of the spring network: one stiffness operator, one CG.

Expanding the spring energy (``kernel.springs``) around a force-free start in the particle
displacements u [m] and the constant-volume uniaxial strain eps (L_z -> (1 + eps) L_z,
L_x,y -> L / sqrt(1 + eps)) gives ``E = chi [u.K1.u / 2 + eps u.f1 + eps^2 (a + p) / 2]``:

- K1 (3N x 3N, dimensionless): sum over bonds of kb / chi = (1 - tau) n n^T + tau I on the
  (i, i), (j, j) blocks and minus it on (i, j), (j, i); n the bond's unit vector, tau = (r - r0)/r
  (zero on a stress-free start);
- f1 (N, 3) [m]: the force coupling, sum over bonds of +-kb G d with G = diag(-1/2, -1/2, 1)
  (d(bond vector)/d eps = G d);
- a + p [m^2]: the affine term sum (G d).kb.(G d) and the tension against the path's curvature
  d2(d)/d eps^2 = diag(3/4, 3/4, 0) d.

Graded springs (``springs.bond_weights``): bond b has the spring constant chi w_b, so each
bond's kb / chi above is multiplied by w_b, in K1, f1 and a + p alike (w_b = 1 without weights,
bit for bit).

Minimising over u: u = -eps K1^+ f1 and the relaxed modulus Y = chi (a + p - f1.K1^+.f1) / V.
K1 is applied matrix-free (a Numba loop over bonds: no assembly, 5-10x less memory traffic than a
sparse matrix) and solved by block-Jacobi preconditioned conjugate gradients. Everything is
linear in chi, so the response is computed once per unit chi; ``network_response`` keeps the
last result so the chi calibration (``springs.linear_response_modulus``) and the dipolar linear
response (``kernel.linear``) of one model share one solve.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import threading
from dataclasses import dataclass

import numpy as np
from numba import njit

from .space import min_image_1d

__all__ = ["NetworkResponse", "network_response", "clear_cache", "CG_RTOL"]


CG_RTOL = 1e-8
"""Relative energy-norm error at which the CG solves stop, ||x - x*||_K <= CG_RTOL ||x*||_K: the
relaxed modulus (a quadratic form, error ||x - x*||_K^2) is then exact to CG_RTOL^2. The error
estimate behind it (``_pcg``) was measured at 0.14-2.3 times the true squared error (random
networks, N = 120-600, against a dense pseudo-inverse: tests/test_harmonic.py)."""

_CG_WINDOW = 8   # iterations per block of the geometric tail estimate of the CG error


@njit(cache=True)
def _network_terms(positions, box, bonds, rest, weights, unit, tension, coupling, blocks):
    """Per bond at chi = 1: unit vector and tension ratio tau = (r - r0) / r (bond stiffness
    kb / chi = w_b [(1 - tau) u u^T + tau I]); per particle the affine coupling f = sum kb G d and
    the 3x3 diagonal stiffness blocks. Returns (a + p [m^2], sum over bonds of |kb G d|^2 [m^2]).
    Serial: fixed-order sums, the same bits on any number of threads."""
    coupling[:] = 0.0
    blocks[:] = 0.0
    affine = 0.0
    fb2 = 0.0
    d = np.empty(3)
    gd = np.empty(3)
    for m in range(bonds.shape[0]):
        i = bonds[m, 0]
        j = bonds[m, 1]
        for a in range(3):
            d[a] = min_image_1d(positions[i, a] - positions[j, a], box[a])
        r = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        tau = (r - rest[m]) / r
        tension[m] = tau
        ud = 0.0
        # affine displacement gradient G = diag(-1/2, -1/2, 1): d(bond vector)/d eps = G d
        gd[0] = -0.5 * d[0]
        gd[1] = -0.5 * d[1]
        gd[2] = d[2]
        for a in range(3):
            unit[m, a] = d[a] / r
            ud += unit[m, a] * gd[a]
        g2 = 0.0
        wb = weights[m]
        for a in range(3):
            k = wb * ((1.0 - tau) * ud * unit[m, a] + tau * gd[a])
            coupling[i, a] += k
            coupling[j, a] -= k
            fb2 += k * k
            g2 += gd[a] * gd[a]
            for b in range(3):
                kab = wb * ((1.0 - tau) * unit[m, a] * unit[m, b] + (tau if a == b else 0.0))
                blocks[i, a, b] += kab
                blocks[j, a, b] += kab
        # second derivative of the path itself: d2(d)/d eps^2 = diag(3/4, 3/4, 0) d, against the
        # bond tension
        affine += wb * ((1.0 - tau) * ud * ud + tau * g2 + tau * 0.75 * (d[0] * d[0] + d[1] * d[1]))
    return affine, fb2


@njit(cache=True)
def _stiffness_apply(bonds, unit, tension, weights, x, out):
    """out = K1 x (chi = 1): each bond adds kb (x_i - x_j) to i and subtracts it from j."""
    out[:] = 0.0
    for m in range(bonds.shape[0]):
        i = bonds[m, 0]
        j = bonds[m, 1]
        tau = tension[m]
        wb = weights[m]
        s = 0.0
        for a in range(3):
            s += unit[m, a] * (x[i, a] - x[j, a])
        for a in range(3):
            y = wb * ((1.0 - tau) * s * unit[m, a] + tau * (x[i, a] - x[j, a]))
            out[i, a] += y
            out[j, a] -= y


@njit(cache=True)
def _block_apply(dinv, r, z):
    for i in range(r.shape[0]):
        for a in range(3):
            z[i, a] = dinv[i, a, 0] * r[i, 0] + dinv[i, a, 1] * r[i, 1] + dinv[i, a, 2] * r[i, 2]


@njit(cache=True)
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        for k in range(3):
            s += a[i, k] * b[i, k]
    return s


@njit(cache=True)
def _pcg(bonds, unit, tension, weights, dinv, b, x, rtol, atol, maxiter, window, alphas, betas):
    """Block-Jacobi preconditioned CG for K1 x = b from x = 0 (b without translation part).

    ||x_k - x*||_K^2 = sum_{j >= k} alpha_j rho_j (Hestenes-Stiefel; rho_j = r_j.z_j), so the
    squared energy-norm error left after iteration k is estimated from the last two windows of
    these terms as a geometric tail S2 q / (1 - q), q = S2 / S1; stop when it is below
    rtol^2 sum_j alpha_j rho_j (= ||x*||_K^2) or when |r| <= atol.
    Returns (iterations, estimated squared error [b.x units], converged)."""
    n = b.shape[0]
    x[:] = 0.0
    r = b.copy()
    z = np.empty_like(b)
    p = np.empty_like(b)
    q = np.empty_like(b)
    terms = np.zeros(maxiter)
    _block_apply(dinv, r, z)
    p[:] = z
    rho = _dot(r, z)
    total = 0.0
    err2 = math.inf
    if math.sqrt(_dot(r, r)) <= atol:
        return 0, 0.0, True
    for k in range(maxiter):
        _stiffness_apply(bonds, unit, tension, weights, p, q)
        pq = _dot(p, q)
        if not pq > 0.0:
            return k, err2, False
        alpha = rho / pq
        for i in range(n):
            for a in range(3):
                x[i, a] += alpha * p[i, a]
                r[i, a] -= alpha * q[i, a]
        terms[k] = alpha * rho
        total += terms[k]
        alphas[k] = alpha
        _block_apply(dinv, r, z)
        rho_new = _dot(r, z)
        beta = rho_new / rho
        betas[k] = beta
        rho = rho_new
        for i in range(n):
            for a in range(3):
                p[i, a] = z[i, a] + beta * p[i, a]
        if math.sqrt(_dot(r, r)) <= atol:
            return k + 1, 0.0, True
        if k + 1 >= 2 * window:
            s1 = 0.0
            s2 = 0.0
            for j in range(k + 1 - 2 * window, k + 1 - window):
                s1 += terms[j]
            for j in range(k + 1 - window, k + 1):
                s2 += terms[j]
            if s2 < s1:
                ratio = s2 / s1
                err2 = s2 * ratio / (1.0 - ratio)
                if err2 <= rtol * rtol * total:
                    return k + 1, err2, True
    return maxiter, err2, False


@dataclass(frozen=True, eq=False)
class NetworkResponse:
    """Harmonic small-strain response of a spring network per unit spring constant.

    The spring energy around the start is ``chi [u.K1.u / 2 + eps u.f1 + eps^2 affine / 2]``
    (module docstring; K = chi K1, f = chi f1). Everything here is chi-independent. The first six
    fields are in the solver's particle order (solver index k is particle order[k]: sorted by cell,
    so the bond loop touches nearby memory); the others in the particles' own order.

    Parameters
    ----------
    order : ndarray, shape (N,)
        The solver's particle order.
    bonds : ndarray, shape (M, 2)
        Bonds renumbered to the solver order.
    unit : ndarray, shape (M, 3)
        Bond unit vectors [1].
    tension : ndarray, shape (M,)
        Tension ratio (r - r0)/r [1].
    weights : ndarray, shape (M,)
        The bonds' spring-constant weights w_b [1] (ones without grading).
    dinv : ndarray, shape (N, 3, 3)
        Inverse diagonal blocks of K1 (the preconditioner) [1].
    coupling : ndarray, shape (N, 3)
        Force coupling f1 [m].
    affine : float
        Affine term a + p per chi [m^2].
    volume : float
        Box volume [m^3].
    relaxation : ndarray, shape (N, 3)
        ``K1^+ f1`` [m]: the non-affine displacement field per unit strain is minus this.
    cg_iterations : int
        CG iterations of the relaxation solve.
    cg_error2 : float
        Estimated squared K1-norm error of relaxation [m^2] (= the error of f1.relaxation).
    ritz_min : float
        Lowest Ritz value of the preconditioned K1 from the CG's Lanczos coefficients [1], ~ its
        lowest eigenvalue.
    """

    order: np.ndarray
    bonds: np.ndarray
    unit: np.ndarray
    tension: np.ndarray
    weights: np.ndarray
    dinv: np.ndarray
    coupling: np.ndarray
    affine: float
    volume: float
    relaxation: np.ndarray
    cg_iterations: int
    cg_error2: float
    ritz_min: float

    @property
    def modulus_per_chi(self) -> float:
        """Relaxed constant-volume uniaxial modulus per unit chi, (a + p - f1.K1^+.f1) / V [1/m]."""
        return (self.affine - float(np.sum(self.coupling * self.relaxation))) / self.volume

    @property
    def affine_modulus_per_chi(self) -> float:
        """Affine (unrelaxed) modulus per unit chi, (a + p) / V [1/m]."""
        return self.affine / self.volume

    def apply(self, x):
        """Matrix-free product K1 x (chi = 1).

        Parameters
        ----------
        x : array_like, shape (N, 3)
            Displacement field [m], in the particles' own order.

        Returns
        -------
        ndarray, shape (N, 3)
            K1 x [m].
        """
        xs = np.ascontiguousarray(np.asarray(x, dtype=np.float64)[self.order])
        out = np.empty_like(xs)
        _stiffness_apply(self.bonds, self.unit, self.tension, self.weights, xs, out)
        return self._unsort(out)

    def jacobi_norm2(self, rhs):
        """Squared norm rhs.M^-1.rhs with M the block diagonal of K1.

        Parameters
        ----------
        rhs : array_like, shape (N, 3)
            A force-like field (any unit).

        Returns
        -------
        float
            rhs.M^-1.rhs (rhs units squared).
        """
        b = np.asarray(rhs, dtype=np.float64)[self.order]
        return float(np.einsum("ia,iab,ib->", b, self.dinv, b))

    def _unsort(self, xs):
        x = np.empty_like(xs)
        x[self.order] = xs
        return x

    def solve(self, rhs, *, rtol=CG_RTOL, atol=0.0):
        """Pseudo-inverse solve K1^+ rhs by preconditioned CG (the translation part of rhs removed first).

        Parameters
        ----------
        rhs : array_like, shape (N, 3)
            Force field (any unit).
        rtol : float, optional
            Relative energy-norm error at which CG stops (default ``CG_RTOL``).
        atol : float, optional
            Residual norm (rhs units) below which the solve stops (a rhs that vanishes by symmetry up
            to rounding has nothing to solve).

        Returns
        -------
        x : ndarray, shape (N, 3)
            Solution with zero mean.
        iterations : int
            CG iterations.
        error2 : float
            Estimated squared K1-norm error of x.

        Raises
        ------
        RuntimeError
            When CG does not converge within 3N + 100 iterations.
        """
        x, it, err2, _, _ = self._solve(rhs, rtol=rtol, atol=atol)
        return x, it, err2

    def _solve(self, rhs, *, rtol, atol):
        b = np.ascontiguousarray(np.asarray(rhs, dtype=np.float64)[self.order])
        b -= b.mean(axis=0)
        n = b.shape[0]
        maxiter = 3 * n + 100          # CG ends in at most 3N - 3 steps in exact arithmetic
        alphas = np.zeros(maxiter)
        betas = np.zeros(maxiter)
        x = np.empty_like(b)
        it, err2, ok = _pcg(self.bonds, self.unit, self.tension, self.weights, self.dinv, b, x,
                            float(rtol), float(atol), maxiter, _CG_WINDOW, alphas, betas)
        if not ok:
            raise RuntimeError(f"linear-response solve did not converge ({it} CG iterations)")
        x -= x.mean(axis=0)
        return self._unsort(x), it, err2, alphas[:it], betas[:it]


def _lowest_ritz(alphas, betas):
    """Lowest eigenvalue of the Lanczos tridiagonal matrix of a CG run (Saad, Iterative Methods,
    section 6.7.3): diagonal 1/alpha_k + beta_{k-1}/alpha_{k-1}, off-diagonal sqrt(beta_k)/alpha_k."""
    from scipy.linalg import eigvalsh_tridiagonal
    if len(alphas) == 0:
        return math.nan
    diag = 1.0 / alphas
    diag[1:] += betas[:-1] / alphas[:-1]
    off = np.sqrt(betas[:-1]) / alphas[:-1]
    return float(eigvalsh_tridiagonal(diag, off, select="i", select_range=(0, 0))[0])


_RESPONSE_CACHE: dict = {}
_CACHE_LOCK = threading.Lock()


def clear_cache():
    """Forget the kept response (benchmarks time the solve from scratch)."""
    with _CACHE_LOCK:
        _RESPONSE_CACHE.clear()


def _geometry_key(*arrays):
    h = hashlib.blake2b(digest_size=20)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(memoryview(a).cast("B"))
    return h.digest()


def _solver_order(positions, box, bonds, rest, weights):
    """Particles sorted by cells of about 16 particles (z fastest), bonds renumbered and sorted
    by their first particle: the matrix-free product then reads and writes nearby memory
    (measured 1.5x faster at N = 65,536 than the insertion order of a random structure)."""
    n = positions.shape[0]
    nc = max(1, int(round((n / 16.0) ** (1.0 / 3.0))))
    cell = np.minimum(np.floor(positions / box * nc).astype(np.int64) % nc, nc - 1)
    order = np.argsort((cell[:, 0] * nc + cell[:, 1]) * nc + cell[:, 2], kind="stable")
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    b = rank[bonds]
    rows = np.lexsort((b[:, 1], b[:, 0]))
    return (order, np.ascontiguousarray(b[rows]), np.ascontiguousarray(rest[rows]),
            np.ascontiguousarray(weights[rows]))


def network_response(positions, box, bonds, rest, *, weights=None) -> NetworkResponse:
    """The network's harmonic response per unit chi (see ``NetworkResponse``), one CG solve.

    The last result is kept (keyed by a hash of the arrays): the chi calibration of
    ``forcefield.build_model`` and ``kernel.linear`` on the same model then share one solve.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Force-free start [m].
    box : array_like, shape (3,)
        Periodic box [m].
    bonds : array_like, shape (M, 2)
        Bonded particle pairs.
    rest : array_like, shape (M,)
        Rest lengths [m].
    weights : array_like, shape (M,), optional
        The bonds' spring-constant weights [1] (``springs.bond_weights``; None: all 1).

    Returns
    -------
    NetworkResponse

    Raises
    ------
    ValueError
        For a particle without bonds or a weight that is not a positive number.
    RuntimeError
        When CG does not converge.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    box = np.ascontiguousarray(box, dtype=np.float64)
    bonds = np.ascontiguousarray(bonds, dtype=np.int64)
    rest = np.ascontiguousarray(rest, dtype=np.float64)
    m = bonds.shape[0]
    weights = (np.ones(m) if weights is None
               else np.ascontiguousarray(weights, dtype=np.float64))
    if weights.shape != (m,) or not np.all(np.isfinite(weights) & (weights > 0)):
        raise ValueError(f"bond weights must be {m} finite numbers > 0 (one per bond), got "
                         f"shape {weights.shape}")
    key = _geometry_key(positions, box, bonds, rest, weights)
    with _CACHE_LOCK:
        hit = _RESPONSE_CACHE.get(key)
    if hit is not None:
        return hit
    n = positions.shape[0]
    if np.any(np.bincount(bonds.reshape(-1), minlength=n) == 0):
        raise ValueError("network has a particle without bonds: no stiffness")
    order, bonds_s, rest_s, weights_s = _solver_order(positions, box, bonds, rest, weights)
    unit = np.empty((m, 3))
    tension = np.empty(m)
    coupling = np.empty((n, 3))
    blocks = np.empty((n, 3, 3))
    affine, fb2 = _network_terms(np.ascontiguousarray(positions[order]), box, bonds_s, rest_s,
                                 weights_s, unit, tension, coupling, blocks)
    # a tiny multiple of the trace keeps a block invertible when a particle's bonds are coplanar
    # (any symmetric positive definite preconditioner is valid)
    tr = np.trace(blocks, axis1=1, axis2=2)
    dinv = np.linalg.inv(blocks + 1e-9 * tr[:, None, None] * np.eye(3))
    resp = NetworkResponse(order=order, bonds=bonds_s, unit=unit, tension=tension,
                           weights=weights_s, dinv=dinv,
                           coupling=np.zeros((n, 3)), affine=float(affine),
                           volume=float(np.prod(box)), relaxation=np.zeros((n, 3)),
                           cg_iterations=0, cg_error2=0.0, ritz_min=math.nan)
    coupling = resp._unsort(coupling)
    # Absolute floor from the size of the individual bond couplings: on a Bravais lattice f
    # vanishes by symmetry up to rounding and there is nothing to relax.
    x, it, err2, alphas, betas = resp._solve(coupling, rtol=CG_RTOL, atol=1e-13 * math.sqrt(fb2))
    resp = dataclasses.replace(resp, coupling=coupling, relaxation=x, cg_iterations=int(it),
                               cg_error2=float(err2), ritz_min=_lowest_ritz(alphas, betas))
    with _CACHE_LOCK:
        _RESPONSE_CACHE.clear()      # one network at a time: a task builds one model
        _RESPONSE_CACHE[key] = resp
    return resp
