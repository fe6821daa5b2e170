"""Writes monodisperse_reference.npz: numbers of the monodisperse model recorded with the code as
it was before polydispersity existed (main at 52c3e56), for ``tests/test_polydisperse.py``, which
checks that the default polydispersity 0 reproduces them bit for bit.

Only quantities of the modules that polydispersity changed are recorded (structures, bond
network, chi calibration, dipoles, masses, core, springs, the approximate Hessian's spring and
core parts, the time-step bound, the harmonic network response); none that depend on the Ewald
sums, which change for reasons of their own.

Usage (from a checkout of that revision): ``python tests/data/monodisperse_reference.py OUT.npz``
"""
import sys

import numpy as np

from kernel import core, forcefield, harmonic, lattice, springs
from kernel.solvers import hessian, stability

SIGMA = 200e-9
CASES = {
    "sc": ("sc", dict(eta=0.0083, n_cells=3, ell=1.3, delta=0.3, seed=2)),
    "bcc": ("bcc", dict(eta=0.0083, n_cells=3, seed=1)),
    "fcc": ("fcc", dict(eta=0.02, n_cells=3, ell=0.8, delta=0.5, seed=5)),
    "random": ("random", dict(eta=0.05, n_particles=128, ell=1.2, seed=3)),
}


def record():
    out = {}
    for name, (kind, kw) in CASES.items():
        s = lattice.make_structure(kind, sigma=SIGMA, **kw)
        bonds, rest = springs.bond_network(s)
        m = forcefield.build_model(s, E=250e6, Y=1e3, eps_p=100.0, eps_m=2.0,
                                   boundary="tinfoil")
        m0 = forcefield.build_model(s, E=0.0, Y=1e3, eps_p=100.0, eps_m=2.0, boundary="tinfoil")
        rng = np.random.default_rng(7)
        x0 = s.positions + rng.normal(scale=0.01 * SIGMA, size=s.positions.shape)
        for i, j in bonds:          # the first bonded pair that can be pushed into the skin alone
            x = x0.copy()
            d = x[j] - x[i]
            d -= s.box * np.round(d / s.box)
            x[j] = x[i] + d / np.linalg.norm(d) * 1.01 * SIGMA
            info = core.repulsion_with_info(x, s.box, params=m.core)[1]
            if info.n_contacts == 1 and info.n_overlaps == 0:
                break
        sp = springs.springs(x, s.box, bonds, rest, chi=m.chi)
        co, info = core.repulsion_with_info(x, s.box, params=m.core)
        H = hessian.approximate_hessian(m0, x, s.box)
        net = harmonic.network_response(s.positions, s.box, bonds, rest)
        out.update({
            f"{name}/positions": s.positions, f"{name}/box": s.box, f"{name}/bonds": bonds,
            f"{name}/rest": rest,
            f"{name}/model": np.array([m.chi, m.Y_MD, m.mass, m.core.force_scale, m.core.r_cut,
                                       m.alpha_p]),
            f"{name}/mu": m.mu,
            f"{name}/springs": np.concatenate([[sp.energy], sp.forces.ravel(), sp.virial.ravel()]),
            f"{name}/core": np.concatenate([[co.energy], co.forces.ravel(), co.virial.ravel(),
                                            [info.n_contacts, info.n_overlaps,
                                             info.min_distance]]),
            f"{name}/hessian": np.concatenate([H.diagonal(),
                                               H @ np.sin(np.arange(H.shape[0]) + 0.5)]),
            f"{name}/time_step": np.array([stability.stiffest_frequency(m, x, s.box)[0],
                                           stability.safe_time_step(m)]),
            f"{name}/network": np.concatenate([[net.affine, net.modulus_per_chi],
                                               net.relaxation.ravel()]),
        })
    return out


if __name__ == "__main__":
    np.savez_compressed(sys.argv[1], **record())
