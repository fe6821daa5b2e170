"""Smooth particle-mesh Ewald (SPME) reciprocal term for z-aligned point dipoles, orthorhombic box.

Essmann et al., J. Chem. Phys. 103, 8577 (1995), specialised to dipoles that all point along z.
In Gaussian form the plain-Ewald reciprocal energy is (REFERENCES.md)

    E_k = (2 pi / V) sum_{k != 0} exp(-k^2 / 4 alpha^2) (k_z^2 / k^2) |S(k)|^2,
    S(k) = sum_j mu_j exp(i k . r_j),

so with all moments along z the dipolar problem is a *scalar* one: spread the scalar mu_j on the
mesh with cardinal B-splines of order p (one spread per particle), FFT, multiply by the influence
function ``C(k) = (2 pi / V) exp(-k^2/4 alpha^2) (k_z^2 / k^2) |b(k)|^2`` (|b|^2 the Euler
exponential-spline correction, Essmann eqn 4.4), inverse FFT to get dE/dQ on the mesh, and
differentiate the B-splines analytically for the forces. The factor k_z^2 in C(k) is the
``mu_j d/dz`` of the dipole density applied in k-space, so no extra FFTs are needed: two real
FFTs per evaluation. The k_z = 0 plane carries no weight. The z-field at dipole i is
-dE/dmu_i = -sum_m W(u_i - m) dE/dQ(m): the same interpolation, without the derivative.

Virial: the SPME energy depends on the box only through C(k) (the mesh lives in fractional
coordinates and the moments are fixed in the lab frame), so W_ab = -dE/d(strain_ab) follows from
differentiating C(k) at fixed mesh charges; it is the Aguado-Madden dipolar formula of
REFERENCES.md with |S|^2 -> |b|^2 |Q^|^2 (tested against finite differences of the box).

Memory: one complex mesh (K1, K2, K3 // 2 + 1), kept between calls; the spread writes its real
view, the FFTs run in place (2-D transforms of groups of planes, then the x axis) and the inverse
leaves the potential in the same real view; no B-spline weights are stored (``bspline``).

Thread independence: spreading adds each mesh point's contributions in a fixed order (chunks of
x planes, ``bspline.spread``), gathering is parallel over particles (each thread writes its own
rows) and energy/virial are reduced serially over planes, so results are bit-identical for any
number of Numba threads.

Units: positions [m], box [m], mu [C m], alpha [1/m], prefactor [m/F] (1/(4 pi eps0 eps_m));
energies [J], forces [N], virials [J]; field in Gaussian form [C/m^2] (times the prefactor: V/m).
"""
from __future__ import annotations

import math

import numba
import numpy as np
import scipy.fft
from numba import njit, prange

from ..efv import EFV
from . import bspline
from .bspline import bspline_moduli, bspline_row as _bspline_row  # noqa: F401 (tests use it)
from .common import as_system, check_alpha, check_mesh_order, work_array

__all__ = ["reciprocal", "reciprocal_field", "reciprocal_sorted", "Reciprocal", "bspline_moduli",
           "SLAB_BYTES", "GATHER_PIECE", "GATHER_TASKS"]

SLAB_BYTES = 32 << 20
"""Largest transient buffer [bytes] of the plane-by-plane 2-D FFTs (``_fft_forward``): the mesh
itself is one complex array transformed in place, so the peak memory of an evaluation is about
one mesh (plus this) instead of three. Any value gives the same results."""


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _kspace(Qh, gx, gy, gz, kx, ky, kz, alpha, c0, scale, K3, acc):
    """Multiply Qh by the influence function in place and accumulate energy and virial per x-plane.

    C(k) = c0 gx gy gz kz^2/k^2 with g = exp(-k^2/4 alpha^2) |b|^2 per axis, c0 = 2 pi / V.
    Energy E = sum_full C |Q^|^2; virial (Aguado-Madden, REFERENCES.md, |S|^2 -> |b|^2 |Q^|^2):
    W_ab = sum_full C |Q^|^2 [delta_ab - 2 k_a k_b (1/k^2 + 1/4 alpha^2) + 2 delta_az k_b / k_z].
    acc[ix, :] = (E, Wxx, Wyy, Wzz, Wxy, Wxz, Wyz, Wzx, Wzy) partial sums of plane ix.
    Qh is overwritten by scale * C * Qh (scale = 2 K1 K2 K3 so that irfftn gives dE/dQ).
    """
    n1, n2, n3 = Qh.shape
    inv4a2 = 0.25 / (alpha * alpha)
    for i in prange(n1):
        # plane sums in scalars (registers); the per-j parts that do not depend on l factored out
        s0 = 0.0
        sfxx = 0.0
        sfyy = 0.0
        sfzz = 0.0
        sfxy = 0.0
        sfxz = 0.0
        sfyz = 0.0
        sizx = 0.0
        sizy = 0.0
        kxi = kx[i]
        for j in range(n2):
            gxy = c0 * gx[i] * gy[j]
            kyj = ky[j]
            kxy2 = kxi * kxi + kyj * kyj
            ej = 0.0
            efz2 = 0.0
            efz = 0.0
            ef = 0.0
            eiz = 0.0
            for l in range(1, n3):  # k_z = 0 plane has no weight (k_z^2 factor)
                w = 2.0
                if 2 * l == K3:
                    w = 1.0
                kzl = kz[l]
                ik2 = 1.0 / (kxy2 + kzl * kzl)
                c = gxy * gz[l] * kzl * kzl * ik2
                q = Qh[i, j, l]
                e = w * c * (q.real * q.real + q.imag * q.imag)
                f = 2.0 * (ik2 + inv4a2)
                ej += e
                ef += e * f
                efz += e * f * kzl
                efz2 += e * f * kzl * kzl
                eiz += e / kzl
                Qh[i, j, l] = q * (scale * c)
            # l = 0 plane: zero weight
            Qh[i, j, 0] = 0.0
            s0 += ej
            sfxx += ef * kxi * kxi
            sfyy += ef * kyj * kyj
            sfzz += efz2
            sfxy += ef * kxi * kyj
            sfxz += efz * kxi
            sfyz += efz * kyj
            sizx += eiz * kxi
            sizy += eiz * kyj
        acc[i, 0] = s0
        acc[i, 1] = s0 - sfxx
        acc[i, 2] = s0 - sfyy
        acc[i, 3] = 3.0 * s0 - sfzz
        acc[i, 4] = -sfxy
        acc[i, 5] = -sfxz
        acc[i, 6] = -sfyz
        acc[i, 7] = -sfxz + 2.0 * sizx
        acc[i, 8] = -sfyz + 2.0 * sizy


@njit(cache=True, nogil=True, parallel=True)
def _zero(Q):
    for i in prange(Q.shape[0]):
        Q[i] = 0.0


def _groups(K1, plane_bytes):
    g = max(1, min(K1, SLAB_BYTES // max(plane_bytes, 1)))
    return [(a, min(K1, a + g)) for a in range(0, K1, g)]


def _fft_forward(A, K3, workers):
    """In place: the real mesh in A's real view (rows padded to 2 (K3 // 2 + 1)) -> its r2c
    transform in A. 2-D transforms of groups of x planes (each group's output overwrites only
    its own planes), then the x axis in place."""
    R = A.view(np.float64)
    for a, b in _groups(A.shape[0], A[0].nbytes):
        A[a:b] = scipy.fft.rfft2(R[a:b, :, :K3], axes=(1, 2), workers=workers)
    out = scipy.fft.fft(A, axis=0, overwrite_x=True, workers=workers)
    if not np.shares_memory(out, A):  # an FFT library that ignored overwrite_x
        A[...] = out
    return A


def _fft_inverse(A, K3, workers):
    """In place: the inverse of ``_fft_forward`` (normalised by 1 / (K1 K2 K3)); returns the real
    view of A whose first K3 entries per row hold the mesh. Axis by axis: scipy's irfft2/irfftn
    took 2.3x the time of their 1-D parts (36^3 and 75^3 meshes, 1 thread)."""
    out = scipy.fft.ifft(A, axis=0, overwrite_x=True, workers=workers)
    if not np.shares_memory(out, A):
        A[...] = out
    R = A.view(np.float64)
    for a, b in _groups(A.shape[0], A[0].nbytes):
        part = scipy.fft.ifft(A[a:b], axis=1, overwrite_x=True, workers=workers)
        R[a:b, :, :K3] = scipy.fft.irfft(part, n=K3, axis=2, workers=workers)
    return R


@njit(cache=True, nogil=True)
def _sum_planes(acc):
    tot = np.zeros(acc.shape[1])
    for i in range(acc.shape[0]):
        for a in range(acc.shape[1]):
            tot[a] += acc[i, a]
    return tot


_INFLUENCE_CACHE: dict = {}


def _influence_axes(mesh, box, alpha, p):
    """k vectors and per-axis factors exp(-k^2/4 alpha^2) |b(k)|^2 (cached: MD reuses them)."""
    key = (mesh, float(box[0]), float(box[1]), float(box[2]), alpha, p)
    out = _INFLUENCE_CACHE.get(key)
    if out is None:
        K1, K2, K3 = mesh
        kx = _kvectors(K1, box[0])
        ky = _kvectors(K2, box[1])
        kz = 2.0 * np.pi * np.arange(K3 // 2 + 1) / box[2]
        inv4a2 = 0.25 / alpha**2
        gx = np.exp(-kx**2 * inv4a2) * bspline_moduli(K1, p)
        gy = np.exp(-ky**2 * inv4a2) * bspline_moduli(K2, p)
        gz = np.exp(-kz**2 * inv4a2) * bspline_moduli(K3, p)[: K3 // 2 + 1]
        out = (kx, ky, kz, gx, gy, gz)
        for a in out:
            a.setflags(write=False)
        if len(_INFLUENCE_CACHE) > 16:
            _INFLUENCE_CACHE.clear()
        _INFLUENCE_CACHE[key] = out
    return out


def _kvectors(K, L):
    m = np.fft.fftfreq(K, d=1.0 / K)  # 0, 1, ..., -K/2 (Nyquist taken as negative), ..., -1
    return 2.0 * np.pi * m / L


def reciprocal(positions, mu, box, *, alpha, mesh, order, prefactor) -> EFV:
    """SPME reciprocal-space energy, forces and virial of z-aligned dipoles.

    Parameters
    ----------
    positions : (N, 3) array [m], any real values (wrapped internally).
    mu : (N,) array [C m], z-moments.
    box : (3,) array [m], orthorhombic periodic box.
    alpha : Ewald splitting parameter [1/m].
    mesh : three ints, mesh points per axis (>= max(4, order)); FFT-friendly sizes are fastest.
    order : B-spline order p (interpolation order; 3..12; p = 4..7 usual).
    prefactor : 1/(4 pi eps0 eps_m) [m/F].

    Returns
    -------
    EFV(energy [J], forces (N, 3) [N], virial (3, 3) [J]) of the reciprocal term
    (2 pi / V) sum_k exp(-k^2/4 alpha^2) k_z^2/k^2 |S(k)|^2, SPME-approximated.
    """
    positions, mu, box = as_system(positions, mu, box)
    check_alpha(alpha)
    mesh, order = check_mesh_order(mesh, order)
    return reciprocal_terms(positions, mu, box, alpha=alpha, mesh=mesh, order=order,
                            prefactor=prefactor)[0]


def reciprocal_field(positions, mu, box, *, alpha, mesh, order) -> np.ndarray:
    """Gaussian z-field of the SPME reciprocal term, -dE/dmu_i / prefactor.

    Parameters
    ----------
    positions, mu, box, alpha, mesh, order
        As ``reciprocal``.

    Returns
    -------
    (N,) array [C/m^2]
    """
    positions, mu, box = as_system(positions, mu, box)
    check_alpha(alpha)
    mesh, order = check_mesh_order(mesh, order)
    return reciprocal_terms(positions, mu, box, alpha=alpha, mesh=mesh, order=order,
                            prefactor=1.0, field=True)[1]


def reciprocal_terms(positions, mu, box, *, alpha, mesh, order, prefactor, field=False):
    """(EFV, Gaussian field (N,) or None) of checked input (``reciprocal`` checks it); positions
    in any order and any real values."""
    pos = np.ascontiguousarray(positions.T)
    return reciprocal_sorted(pos[0], pos[1], pos[2], mu, box, alpha=alpha, mesh=mesh, order=order,
                             prefactor=prefactor, field=field)


def reciprocal_sorted(xs, ys, zs, ms, box, *, alpha, mesh, order, prefactor, field=False):
    """``reciprocal_terms`` of particles given as coordinate arrays xs, ys, zs (N,) [m] and
    moments ms (N,) [C m], forces and field in that order. Any order is right; particles sorted
    by cell (``real.RowsPlan``) make the mesh kernels local and fast."""
    ev = Reciprocal(xs, ys, zs, ms, box, alpha=alpha, mesh=mesh, order=order, field=field)
    ev.prepare()
    for k in range(ev.n_tasks):
        ev.task(k)
    return ev.finish(prefactor)


GATHER_PIECE = 1024
"""Particles per piece of the gathering that threads take in turn (``schedule``'s concurrent
way), 2 to GATHER_TASKS pieces: each costs a Python call (about 10 us), and pieces of about
0.6 ms (BCC N = 8192, order 7) let the thread that finished first take one more."""
GATHER_TASKS = 16


class Reciprocal:
    """One SPME reciprocal evaluation in two phases, so that two threads can share the second:
    ``prepare()`` (spread, FFTs, influence function: the potential on the mesh, energy and
    virial), then ``task(k)`` for k < ``n_tasks`` (the gathering of a range of particle blocks,
    from any thread, each once), then ``finish(prefactor)`` -> (EFV, Gaussian field or None).

    xs, ys, zs [m], ms [C m] (N,) in any order; out: row of the results for each particle (None:
    the same order), e.g. the real-space engine's ``order`` to return to the input order. The
    mesh is the preparing thread's work array (``common.work_array``)."""

    def __init__(self, xs, ys, zs, ms, box, *, alpha, mesh, order, field=False, out=None):
        self.xs, self.ys, self.zs, self.ms, self.box = xs, ys, zs, ms, box
        self.alpha, self.mesh, self.p = float(alpha), tuple(mesh), int(order)
        n = xs.shape[0]
        self.out = out
        self.F = np.empty((n, 3))  # every row written by the tasks
        self.G = np.empty(n) if field else None
        nb = bspline.n_blocks(n)
        tasks = min(nb, GATHER_TASKS, max(2, n // GATHER_PIECE))
        self.bounds = [k * nb // tasks for k in range(tasks + 1)] if tasks else [0]
        self.n_tasks = tasks if n else 0
        self.tot = np.zeros(9)
        self.phi = None
        self.C, self.D = bspline.bspline_coeffs(self.p)

    def prepare(self):
        if self.xs.shape[0] == 0:
            return
        xs, ys, zs, ms, box = self.xs, self.ys, self.zs, self.ms, self.box
        K1, K2, K3 = self.mesh
        border, bstart = bspline.x_buckets(xs, box[0], K1)
        # one complex mesh, reused between calls (common.work_array); spread into its real view
        A = work_array("mesh", (K1, K2, K3 // 2 + 1), np.complex128)
        Q = A.view(np.float64)
        _zero(Q)
        bspline.spread(xs, ys, zs, ms, box, K1, K2, K3, self.C, border, bstart,
                       bspline.spread_chunks(K1, self.p), Q)
        workers = numba.get_num_threads()  # scipy.fft threads follow the Numba thread count
        _fft_forward(A, K3, workers)
        kx, ky, kz, gx, gy, gz = _influence_axes(self.mesh, box, self.alpha, self.p)
        V = float(np.prod(box))
        acc = np.empty((K1, 9))
        _kspace(A, gx, gy, gz, kx, ky, kz, self.alpha, 2.0 * np.pi / V, 2.0 * K1 * K2 * K3, K3, acc)
        self.phi = _fft_inverse(A, K3, workers)
        self.tot = _sum_planes(acc)  # serial, fixed-order reduction over planes

    def task(self, k):
        """Gather forces (and field) of the particle blocks of piece k (< n_tasks)."""
        bspline.gather(self.xs, self.ys, self.zs, self.ms, self.box, self.mesh[2], self.C,
                       self.D, self.phi, self.F, self.G, self.out, self.bounds[k],
                       self.bounds[k + 1])

    def finish(self, prefactor):
        t = self.tot
        W = np.array([[t[1], t[4], t[5]],
                      [t[4], t[2], t[6]],
                      [t[7], t[8], t[3]]])
        F = self.F
        if prefactor != 1.0:
            F *= prefactor
        return EFV(float(prefactor * t[0]), F, prefactor * W), self.G
