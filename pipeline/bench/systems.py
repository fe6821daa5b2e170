"""The benchmark's systems (reduced units: lattice constant 1, prefactor 1, unit z-dipoles) and
their converged reference."""
from __future__ import annotations

import math

import numpy as np

from kernel import dipolar
from kernel.dipolar import estimates

SYSTEMS = {  # name: (BCC cells per axis, c/a)
    "bcc1024": (8, 1.0),
    "bcc8192": (16, 1.0),
    "bct1024": (8, 2.0),
}
MAIN_SYSTEMS = ("bcc1024", "bcc8192")  # the table
TARGETS = (1e-4, 1e-6)


def bcc_system(n_cells, *, c_over_a=1.0, displacement=0.05, seed=0):
    """BCC (BCT for c/a != 1) with 2 n^3 sites, a^2 c = 1, each site moved by `displacement`
    in a uniformly random direction; all mu = 1. Returns (positions, mu, box), reduced units."""
    a = c_over_a ** (-1.0 / 3.0)
    cell = np.array([a, a, a * c_over_a])
    g = np.arange(n_cells)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    s = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1).astype(float)
    sites = np.concatenate([s, s + 0.5]) * cell
    rng = np.random.default_rng(seed)
    v = rng.normal(size=sites.shape)
    v /= np.linalg.norm(v, axis=1)[:, None]
    box = n_cells * cell
    pos = (sites + displacement * v) % box
    return pos, np.ones(len(pos)), box


def random_system(n, *, seed=0):
    """n uniformly random unit z-dipoles at unit density (box side n^(1/3))."""
    rng = np.random.default_rng(seed)
    box = np.full(3, n ** (1.0 / 3.0))
    return rng.random((n, 3)) * box, np.ones(n), box


def reference(pos, mu, box):
    """Converged plain Ewald with exact erfc: r_cut = L_min/2, alpha r_cut = 6, k-space cut where
    exp(-k^2/4 alpha^2) = exp(-40). Returns (EFV, settings dict)."""
    rc = 0.5 * float(np.min(box)) * (1 - 1e-9)
    alpha = 6.0 / rc
    kc = 2.0 * alpha * math.sqrt(40.0)
    k_max = tuple(int(math.ceil(kc * L / (2 * math.pi))) for L in box)
    prm = dipolar.EwaldParams(alpha=alpha, r_cut=rc, k_max=k_max, exact=True)
    res = dipolar.dipolar(pos, mu, box, params=prm, boundary="tinfoil", prefactor=1.0)
    n = len(mu)
    est = math.hypot(estimates.real_force_error(box, n, 1.0, alpha=alpha, r_cut=rc, prefactor=1.0),
                     estimates.kspace_force_error(box, n, 1.0, alpha=alpha, k_max=k_max, prefactor=1.0))
    return res, {"alpha": alpha, "r_cut": rc, "k_max": list(k_max), "est_force_error": est}


def rms(a):
    return float(np.sqrt(np.mean(np.sum(a * a, axis=1))))


def rel_error(res, ref):
    """RMS |dF| / RMS |F_ref| of an EFV against the reference EFV."""
    return rms(res.forces - ref.forces) / rms(ref.forces)
