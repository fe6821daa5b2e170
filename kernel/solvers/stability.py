"""Stability checks shared by the solvers: the fastest mode (time step) and the lowest
curvature of the energy at a balance point (is it a minimum or a saddle?).

- ``stiffest_frequency``: omega_max^2 = 2 max_i (sum of spring constants at i)/m
  + 2 (24 prefactor mu^2 / r_min^5)/m (head-to-tail curvature at the closest pair; factor 2:
  reduced mass) + 2 k_core(r_min)/m if a pair is inside the core skin (factor 2 in the spring
  part: Gershgorin bound of the network Hessian). Safe: omega_max dt <= SAFE_OMEGA_DT = 0.5
  (about 13 steps per shortest period). Polydisperse particles (masses m_i, graded springs
  k_b = w_b k): the Gershgorin bound of the mass-weighted Hessian M^-1/2 H M^-1/2,
  max_i sum_{b at i} k_b (1/m_i + 1/sqrt(m_i m_j)); the dipoles 2 x 24 prefactor
  max(mu) max(mu/m) / r_min^5 (mu_i mu_j (1/m_i + 1/m_j) <= 2 max(mu) max(mu/m)); the core
  max over pairs in range of k_core(h_ij) (1/m_i + 1/m_j).
- ``lattice_lowest_curvature``: exact on a perfect Bravais lattice from 3 force calls (Bloch
  blocks of the block-circulant Hessian);
- ``lowest_curvature``: Lanczos (scipy eigsh) on finite-difference Hessian-vector products
  (about 80 force calls at N = 1024), for any configuration.
"""
from __future__ import annotations

import math

import numpy as np

from kernel import core, lattice, springs
from kernel.forcefield import Model

from .hessian import close_pairs

__all__ = ["SAFE_OMEGA_DT", "stiffest_frequency", "safe_time_step", "slow_frequency",
           "DIPOLAR_CONTACT_COORDINATION", "lowest_curvature", "lattice_lowest_curvature"]

SAFE_OMEGA_DT = 0.5
"""Largest omega_max dt accepted (velocity Verlet is stable below 2; 0.5 keeps the energy error
of the fastest mode around 3 %)."""


def stiffest_frequency(model: Model, positions, box) -> tuple[float, dict]:
    """Upper bound omega_max [rad/s] of the fastest mode at this configuration, and its parts."""
    m = model.mass
    k_bond = model.chi if model.spring_law == "hookean" else springs.max_bond_stiffness(
        positions, box, model.bonds, model.rest, chi=model.chi, law=model.spring_law,
        max_extension=model.max_extension)      # nonlinear laws stiffen with extension
    r_min = lattice.min_distance(positions, box) if model.n > 1 else math.inf
    if model.radii is not None:
        return _polydisperse_frequency(model, positions, box, k_bond, r_min)
    nb = springs.bonds_per_particle(model.bonds, model.n)
    w2 = {"springs": 2.0 * k_bond * float(nb.max()) / m, "dipoles": 0.0, "core": 0.0}
    if model.electrostatics:
        mu2 = float(np.max(model.mu ** 2))
        w2["dipoles"] = 2.0 * 24.0 * model.prefactor * mu2 / r_min ** 5 / m
    if r_min < model.core.r_cut:
        w2["core"] = 2.0 * float(core.contact_stiffness(r_min, params=model.core)) / m
    omega = math.sqrt(sum(w2.values()))
    return omega, {k: math.sqrt(v) for k, v in w2.items()} | {"r_min": r_min}


def _polydisperse_frequency(model, positions, box, k_bond, r_min):
    """``stiffest_frequency`` for per-particle masses, graded springs and contact distances
    (module docstring). k_bond: the largest bond stiffness per unit weight [N/m]."""
    m = np.broadcast_to(np.asarray(model.mass, float), (model.n,))
    i, j = model.bonds[:, 0], model.bonds[:, 1]
    w = np.ones(len(i)) if model.bond_weights is None else model.bond_weights
    cross = k_bond * w / np.sqrt(m[i] * m[j])
    rows = (np.bincount(i, k_bond * w / m[i] + cross, model.n)
            + np.bincount(j, k_bond * w / m[j] + cross, model.n))
    w2 = {"springs": float(rows.max()), "dipoles": 0.0, "core": 0.0}
    if model.electrostatics:
        mu = np.abs(model.mu)
        w2["dipoles"] = (2.0 * 24.0 * model.prefactor * float(mu.max()) * float(np.max(mu / m))
                         / r_min ** 5)
    pairs, d = close_pairs(positions, box, model.core.r_cut)
    if len(pairs):
        r = np.sqrt(np.sum(d * d, axis=1))
        inside = r < model.core.pair_r_cut(pairs)
        if np.any(inside):
            p = pairs[inside]
            k = core.contact_stiffness(r[inside], params=model.core, contact=model.core.contact(p))
            w2["core"] = float(np.max(k * (1.0 / m[p[:, 0]] + 1.0 / m[p[:, 1]])))
    omega = math.sqrt(sum(w2.values()))
    return omega, {k: math.sqrt(v) for k, v in w2.items()} | {"r_min": r_min}


def safe_time_step(model: Model, positions=None, box=None) -> float:
    """Largest accepted time step [s]: SAFE_OMEGA_DT / omega_max (``stiffest_frequency``)."""
    positions = model.positions0 if positions is None else positions
    box = model.box0 if box is None else box
    return SAFE_OMEGA_DT / stiffest_frequency(model, positions, box)[0]


DIPOLAR_CONTACT_COORDINATION = 17.0
"""Gershgorin row sum of a close-packed cluster at contact in units of its nearest neighbour's
term: sum_j (sigma / r_j)^5 over an FCC lattice of nearest-neighbour distance sigma is
12 + 6 / 2^2.5 + 24 / 3^2.5 + 12 / 4^2.5 + ... = 16.89 (summed to |r| <= 8.5 sigma), rounded
up: the densest arrangement particles held at the core can take."""


def slow_frequency(model: Model, positions, box) -> tuple[float, dict]:
    """Upper bound omega_slow [rad/s] of the fastest mode of the slow forces of MD through
    contacts (springs and dipoles; the core is resolved by its own sub-steps,
    ``kernel.fast_pairs``), and its parts.

    Springs as ``stiffest_frequency`` at this configuration. Dipoles at contact, whatever the
    start: pairs pulled into the core sit at r ~ sigma, so the bound is the Gershgorin row of a
    close-packed cluster at contact, omega^2 = 2 x DIPOLAR_CONTACT_COORDINATION x 24 prefactor
    mu^2 / (sigma^5 m) (24 prefactor mu^2 / r^5: the head-to-tail curvature, the largest of a
    pair). Polydisperse: the largest over particles i of DIPOLAR_CONTACT_COORDINATION times
    the worst neighbour j at contact, 24 prefactor |mu_i mu_j| / (R_i + R_j)^5 (1/m_i +
    1/sqrt(m_i m_j)) (the mass-weighted Gershgorin row).
    """
    omega, parts = stiffest_frequency(model, positions, box)
    w2 = {"springs": parts["springs"] ** 2, "dipoles": 0.0}
    if model.electrostatics:
        w2["dipoles"] = DIPOLAR_CONTACT_COORDINATION * 24.0 * model.prefactor * (
            2.0 * float(np.max(model.mu ** 2)) / model.sigma ** 5 / model.mass
            if model.radii is None else _worst_contact_pair(model))
    omega = math.sqrt(sum(w2.values()))
    return omega, {k: math.sqrt(v) for k, v in w2.items()}


def _worst_contact_pair(model, chunk=512):
    """max_i max_j |mu_i mu_j| / (R_i + R_j)^5 (1/m_i + 1/sqrt(m_i m_j)) [C^2 m^-3 kg^-1]
    over all pairs (any two particles may meet at the core), in row chunks."""
    mu = np.abs(model.mu)
    r = np.asarray(model.radii, float)
    m = np.broadcast_to(np.asarray(model.mass, float), mu.shape)
    worst = 0.0
    for a in range(0, len(mu), chunk):
        i = slice(a, a + chunk)
        w = (mu[i, None] * mu[None, :] / (r[i, None] + r[None, :]) ** 5
             * (1.0 / m[i, None] + 1.0 / np.sqrt(m[i, None] * m[None, :])))
        worst = max(worst, float(w.max()))
    return worst


def lowest_curvature(ffn, x, f0, model, tol=1e-3):
    """Lowest eigenvalue [N/m] (and unit eigenvector, (3N,)) of the energy Hessian at x,
    translations projected out; Lanczos (scipy eigsh) on forward-difference products
    H v = -(F(x + h v) - F(x)) / h with h = 1e-4 sigma."""
    from scipy.sparse.linalg import LinearOperator, eigsh
    n3 = x.size
    h = 1e-4 * model.sigma

    def proj(v):
        v = v.reshape(-1, 3)
        return (v - v.mean(axis=0)).reshape(-1)

    def mv(v):
        v = proj(np.asarray(v, float).reshape(-1))
        nv = float(np.linalg.norm(v))
        if nv == 0.0:
            return np.zeros(n3)
        _, f1, _ = ffn(x + (h / nv) * v.reshape(-1, 3))
        return proj(-(f1 - f0).reshape(-1) * (nv / h))

    op = LinearOperator((n3, n3), matvec=mv, dtype=float)
    v0 = proj(np.random.default_rng(0).normal(size=n3))
    vals, vecs = eigsh(op, k=1, which="SA", tol=tol, v0=v0, maxiter=max(300, n3), ncv=min(n3, 20))
    v = vecs[:, 0]
    return float(vals[0]), v / np.linalg.norm(v)


def _lattice_grid(x, box):
    """Integer grid coordinates (N,3) and grid sizes M (3,) of sites on a lattice whose
    fractional coordinates are multiples of 1/M_a (SC: M = n; BCC, FCC: 2n), or None."""
    rel = np.mod(x - x[0], box) / box                       # fractional coordinates in [0, 1)
    grid, sizes = np.empty(x.shape, np.int64), np.empty(3, np.int64)
    for a in range(3):
        v = np.sort(rel[:, a])
        m = 1 + int(np.count_nonzero(np.diff(v) > 1e-6))     # distinct coordinate values
        if v[-1] - v[0] > 1.0 - 1e-6:                         # a value wrapped next to 1
            m -= 1
        g = rel[:, a] * m
        gi = np.rint(g)
        if np.max(np.abs(g - gi)) > 1e-6:
            return None
        grid[:, a], sizes[a] = np.mod(gi.astype(np.int64), m), m
    keys = (grid[:, 0] * sizes[1] + grid[:, 1]) * sizes[2] + grid[:, 2]
    if len(np.unique(keys)) != len(x):
        return None
    # a Bravais lattice is invariant under its own translations: check a few of them
    site_set = np.zeros(int(np.prod(sizes)), bool)
    site_set[keys] = True
    for j in np.linspace(1, len(x) - 1, min(5, len(x) - 1)).astype(int):
        g = np.mod(grid + grid[j], sizes)
        if not np.all(site_set[(g[:, 0] * sizes[1] + g[:, 1]) * sizes[2] + g[:, 2]]):
            return None
    return grid, sizes


def lattice_lowest_curvature(ffn, x, f0, box, *, sigma, radii=None):
    """Lowest eigenvalue [N/m] and unit eigenvector (3N,) of the energy Hessian of a perfect
    Bravais lattice (SC, BCC, FCC, also stretched), translations excluded, from 3 force calls;
    None if ``x`` is not such a lattice, or if ``radii`` (N,) [m] are given and not all equal
    (particles of different sizes on the sites: not translation invariant).

    Every site is equivalent, so the Hessian is block-circulant: H_ij = Phi(R_j - R_i). One
    particle displaced by h = 1e-4 sigma along x, y, z gives Phi(R) for every R (forward
    differences of the forces, as ``lowest_curvature``), and the eigenvalues of H are those of
    the 3x3 Bloch blocks D(k) = sum_R Phi(R) exp(-i k.R) at the wavevectors k_a = 2 pi m_a / L_a
    of the box (one FFT over the site grid). k = 0 (the translations) is left out; the mode is
    u_j = Re(e exp(i k.R_j)) of the lowest block eigenvector e.
    """
    if radii is not None and np.ptp(np.asarray(radii, float)) > 0.0:
        return None
    lat = _lattice_grid(x, box)
    if lat is None:
        return None
    grid, sizes = lat
    h = 1e-4 * sigma
    phi = np.empty((len(x), 3, 3))
    for a in range(3):
        xp = x.copy()
        xp[0, a] += h
        _, f1, _ = ffn(xp)
        phi[:, :, a] = -(f1 - f0) / h                       # H[j b, 0 a] = Phi(R_0 - R_j)_ba
    # Phi(R_j - R_0) = H[0, j] = H[j, 0]^T: place it at the grid point of R_j - R_0
    table = np.zeros(tuple(sizes) + (3, 3))
    table[grid[:, 0], grid[:, 1], grid[:, 2]] = np.transpose(phi, (0, 2, 1))
    blocks = np.fft.fftn(table, axes=(0, 1, 2))
    blocks = 0.5 * (blocks + np.conj(np.swapaxes(blocks, -1, -2)))   # Hermitian part
    vals, vecs = np.linalg.eigh(blocks.reshape(-1, 3, 3))
    vals[0] = np.inf                                          # k = 0: translations
    best = int(np.argmin(vals[:, 0]))
    m = np.array(np.unravel_index(best, tuple(sizes)))
    phase = 2.0 * np.pi * (grid @ (m / sizes))
    e = vecs[best][:, 0]
    u = np.real(np.exp(1j * phase)[:, None] * e[None, :])
    if np.linalg.norm(u) < 1e-6 * math.sqrt(len(x)):          # the cosine part vanishes
        u = np.imag(np.exp(1j * phase)[:, None] * e[None, :])
    u = u - u.mean(axis=0)
    norm = np.linalg.norm(u)     # 0 when the softest k is a translation (BCC/FCC site grids)
    return float(vals[best, 0]), (u / norm if norm > 0 else u).reshape(-1)
