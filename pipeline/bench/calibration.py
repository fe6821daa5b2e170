"""The data behind the error estimates: the SPME reciprocal fit (``estimates._REC_FIT``, part
``calibrate``) and the real-space safety factor (``estimates.REAL_SAFETY``, part ``safety``)."""
from __future__ import annotations

import math

import numba
import numpy as np

from kernel import dipolar
from kernel.dipolar import estimates, kspace, real, spme

from .systems import rms


def _print(*a):
    print(*a, flush=True)


def run_calibrate(args, records):
    """Measured SPME reciprocal error vs (order, alpha h), and with only x and y or only z coarse:
    the data behind estimates._REC_FIT and estimates.XY_SHARE."""
    _print("\n== calibration: SPME reciprocal RMS force error vs exact Ewald k-sum (N=1024 random) ==")
    rng = np.random.default_rng(args.seed)
    box = np.array([8.0, 8.0, 8.0])
    pos = rng.random((1024, 3)) * box
    mu = np.ones(1024)
    for alpha in (1.0, 1.6):
        km = tuple(int(math.ceil(2 * alpha * math.sqrt(36) * L / (2 * math.pi))) + 1 for L in box)
        ref = kspace.reciprocal(pos, mu, box, alpha=alpha, k_max=km, prefactor=1.0)
        for p in (4, 5, 6, 7, 8):
            for K in (16, 24, 32, 48):
                r = spme.reciprocal(pos, mu, box, alpha=alpha, mesh=(K, K, K), order=p, prefactor=1.0)
                err = rms(r.forces - ref.forces)
                est = estimates.spme_force_error(box, 1024, 1.0, alpha=alpha, mesh=(K,) * 3, order=p,
                                                 prefactor=1.0)
                _print(f"  alpha {alpha} order {p} K {K:3d} alpha h {alpha * 8 / K:.3f}: "
                       f"measured {err:.3e} estimate {est:.3e} ratio {est / err:.2f}")
        # the axis split (estimates.XY_SHARE): one spacing coarse, the other axes at K = 96
        for p in (5, 7, 9):
            for K in (16, 24, 32, 48):
                e_xy, e_z = (rms(spme.reciprocal(pos, mu, box, alpha=alpha, mesh=m, order=p,
                                                 prefactor=1.0).forces - ref.forces)
                             for m in ((K, K, 96), (96, 96, K)))
                _print(f"  alpha {alpha} order {p} K {K:3d}: coarse x, y {e_xy:.3e}, coarse z "
                       f"{e_z:.3e}: share {e_xy / e_z:.3f} (XY_SHARE {estimates.XY_SHARE})")


# systems of the safety part: (name, lattice or "random", cells per axis, displacement / d)
SAFETY_SYSTEMS = [("random", "random", 0, 0.0), ("bcc-0.01", "bcc", 5, 0.01),
                  ("bcc-0.05", "bcc", 5, 0.05), ("bcc-0.2", "bcc", 5, 0.2),
                  ("fcc-0.05", "fcc", 4, 0.05), ("sc-0.05", "sc", 6, 0.05)]
SAFETY_SHAPES = (1.0, 0.4, 2.5)            # L_z / L_x at the same volume
SAFETY_X = (3.0, 3.5, 4.0, 4.5)            # alpha r_cut
SAFETY_RC = np.arange(1.0, 3.01, 0.125)    # r_cut / d, the tuners' grid


def safety_system(kind, n_cells, shape, displacement, rng):
    """Unit density (d = 1), L_z/L_x = shape: a lattice with every site moved by ``displacement``
    in a random direction, or 250 random positions at least 0.5 apart. Returns (pos, box)."""
    f = np.array([shape ** (-1 / 3), shape ** (-1 / 3), shape ** (2 / 3)])
    if kind == "random":
        box = np.full(3, 250 ** (1 / 3)) * f
        pos = []
        while len(pos) < 250:
            p = rng.random(3) * box
            dd = np.array(pos) - p if pos else np.ones((1, 3))
            dd -= box * np.round(dd / box)
            if np.min(np.sum(dd * dd, axis=1)) >= 0.25:
                pos.append(p)
        return np.array(pos), box
    basis = {"sc": [[0, 0, 0]], "bcc": [[0, 0, 0], [.5, .5, .5]],
             "fcc": [[0, 0, 0], [.5, .5, 0], [.5, 0, .5], [0, .5, .5]]}[kind]
    g = np.arange(n_cells)
    s = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(float)
    sites = np.concatenate([s + b for b in np.array(basis, float)])
    a = len(basis) ** (1 / 3)                      # cubic cell side at unit density
    v = rng.normal(size=sites.shape)
    v /= np.linalg.norm(v, axis=1)[:, None]
    box = n_cells * a * f
    return (sites * a * f + displacement * v) % box, box


def real_space_error(pos, box, alpha, r_cut):
    """Measured RMS real-space force error [reduced] of the cutoff r_cut (unit dipoles, exact erfc)
    against the same alpha with r_cut half the shortest side of the system tiled m^3 times (an
    exact periodic copy), m large enough that erfc(alpha r_ref) < 1e-9 erfc(alpha r_cut)."""
    n = len(pos)
    m = 1
    while math.erfc(alpha * 0.5 * m * box.min()) > 1e-9 * math.erfc(alpha * r_cut):
        m += 1
    g = np.arange(m)
    shifts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) * box
    tiled = (pos[None] + shifts[:, None]).reshape(-1, 3)
    f = real.real_space(pos, np.ones(n), box, alpha=alpha, r_cut=r_cut, prefactor=1.0, exact=True)
    ref = real.real_space(tiled, np.ones(len(tiled)), m * box, alpha=alpha,
                          r_cut=0.4999 * m * box.min(), prefactor=1.0, exact=True)
    return rms(f.forces - ref.forces[:n])


def run_safety(args, records):
    """Measured real-space RMS force error / Wang-Holm estimate (without REAL_SAFETY) over the
    tuners' r_cut grid and at the parameters both tuners pick: the data behind REAL_SAFETY."""
    _print("\n== safety: real-space error / Wang-Holm estimate (no safety factor), z-dipoles ==")
    rng = np.random.default_rng(args.seed)
    worst_grid, worst_tuned = 0.0, 0.0
    for name, kind, n_cells, disp in SAFETY_SYSTEMS:
        for shape in SAFETY_SHAPES:
            pos, box = safety_system(kind, n_cells, shape, disp, rng)
            n = len(pos)

            def ratio(alpha, rc):
                wh = estimates.real_force_error(box, n, 1.0, alpha=alpha, r_cut=rc, prefactor=1.0)
                return real_space_error(pos, box, alpha, rc) / (wh / estimates.REAL_SAFETY)
            grid = [(rc, x, ratio(x / rc, rc)) for rc in SAFETY_RC if rc <= 0.5 * box.min()
                    for x in SAFETY_X]
            tuned = []
            for method in ("pme", "ewald"):
                for acc in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7):
                    p = dipolar.tune(box, n, 1.0, accuracy=acc, prefactor=1.0, method=method)
                    tuned.append((method, acc, p.r_cut, p.alpha * p.r_cut, ratio(p.alpha, p.r_cut)))
            g_max = max(grid, key=lambda t: t[2])
            t_max = max(tuned, key=lambda t: t[4])
            worst_grid, worst_tuned = max(worst_grid, g_max[2]), max(worst_tuned, t_max[4])
            _print(f"  {name:9s} L_z/L_x {shape:3.1f} N={n}: grid ratio {min(t[2] for t in grid):.2f}-"
                   f"{g_max[2]:.2f} (max at r_cut {g_max[0]:.3f} d, alpha r_cut {g_max[1]}); tuned "
                   f"{min(t[4] for t in tuned):.2f}-{t_max[4]:.2f} (max: {t_max[0]} {t_max[1]:g}, "
                   f"r_cut {t_max[2]:.3f} d)")
            records.append(dict(system=f"safety-{name}-{shape}", engine="real", target=float("nan"),
                                threads=numba.get_num_threads(), median_ms=float("nan"),
                                min_ms=float("nan"), max_ms=float("nan"), error=float("nan"),
                                settings={"grid": grid, "tuned": tuned}))
    _print(f"  worst ratio: grid {worst_grid:.2f}, tuned parameters {worst_tuned:.2f} "
           f"(REAL_SAFETY = {estimates.REAL_SAFETY})")
