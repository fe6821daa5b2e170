"""Is a balance point a minimum or a saddle? The lowest curvature at fixed box, read against
the noise of the force field.

The lowest curvature k_min of the energy at the balance (3 force calls on a Bravais lattice,
``stability.lattice_lowest_curvature``; Lanczos otherwise) comes from forward differences of
the forces at h = 1e-4 sigma, so it carries the force field's error: the Ewald/SPME forces are
not exactly translation invariant (mesh), and their error field is differentiated. Measured on
the zero mode of BCC with 3 cells per edge, tin-foil, Y = 0.1 MPa, at 4.40-4.45 GV/m (the
translations, which on the cubic site grid also sit at k equivalent to 0, so the Bloch check
reports them as the lowest; exact curvature 0): |k_min| = 0.3, 7.6, 11.3 and 32 est / sigma at
accuracy 1e-4, 1e-5, 1e-6 and 1e-7 (est: the Ewald parameters' RMS force error estimate),
i.e. -7.2e-5 chi at 1e-5 and -1.0e-5 chi at 1e-6: the fixed threshold -1e-4 chi called that
noise a saddle at 1e-5 (and not at 1e-6).

A balance is a saddle when k_min < saddle_threshold = -max(-SADDLE_CURVATURE chi,
SADDLE_NOISE est / sigma): SADDLE_NOISE = 100 is three times the largest measured noise
ratio. At the paper's fields (250 MV/m, est / sigma ~ 3e-8 chi at accuracy 1e-5) the noise
term is 2.7e-6 chi and the threshold stays -1e-4 chi; it takes over only where the dipolar
forces, hence the Ewald errors, are 10^2 times larger (fields of GV/m, or coarse accuracy).
A saddle is displaced along its soft mode, relaxed at the same box, and the balance searched
again from there (``quasistatic``).
"""
from __future__ import annotations

import math

import numpy as np

from kernel.space import minimum_image, wrap

from .bracket import Stop
from .stability import lattice_lowest_curvature, lowest_curvature

__all__ = ["SADDLE_CURVATURE", "SADDLE_NOISE", "saddle_threshold", "saddle_check"]

SADDLE_CURVATURE = -1e-4
"""Lowest curvature (in units of chi) below which a balance point is a saddle where the force
field's noise is smaller (module docstring)."""

SADDLE_NOISE = 100.0
"""The noise term of the saddle threshold in units of est_force_error / sigma [N/m]."""

SYMMETRY_KICK = 1e-3
"""RMS random displacement [sigma] added to a saddle displaced along its soft mode."""


def saddle_threshold(model, params) -> float:
    """The curvature [N/m] below which a balance is a saddle (module docstring); params: the
    Ewald parameters of the box (their est_force_error [N]; none: the chi term alone)."""
    est = float(getattr(params, "est_force_error", 0.0) or 0.0)
    return -max(-SADDLE_CURVATURE * model.chi, SADDLE_NOISE * est / model.sigma)


def saddle_check(path, model, root, state, msg):
    """Lowest curvature at the balance point: (_Stop "converged" with the curvature in the
    message, None) for a minimum; for a saddle (None, (positions, message)): the lattice
    displaced along the soft mode and relaxed at this box, the start of a new search."""
    box = path.box(root)
    params = path.tuner.params(box)
    ffn = path.rec.force_function(box, params)
    n0 = path.rec.n_force_evals
    found = lattice_lowest_curvature(ffn, state.positions, state.ev.forces, box,
                                     sigma=model.sigma, radii=model.radii)
    how = "Bloch blocks of the lattice"
    if found is None:
        found = lowest_curvature(ffn, state.positions, state.ev.forces, model)
        how = "Lanczos"
    kmin, vec = found
    path.check_calls += path.rec.n_force_evals - n0
    limit = saddle_threshold(model, params)
    msg += (f"; lowest curvature {kmin:.3e} N/m ({how}, {path.rec.n_force_evals - n0} force "
            f"calls; threshold {limit:.3e} N/m)")
    if not kmin < limit:
        return Stop("converged", msg, root, np.nan), None
    amp = 0.05 * model.sigma * math.sqrt(model.n)     # 0.05 sigma per particle (RMS)
    x = state.positions
    # the mode keeps part of the lattice's symmetry, and so would every Newton step: a fixed
    # random kick of SYMMETRY_KICK sigma lets the relaxation leave that subspace (from the
    # displaced BCC saddle at 8 E_c it otherwise ended on a saddle of curvature -77 chi)
    kick = SYMMETRY_KICK * model.sigma * np.random.default_rng(0).normal(size=x.shape)
    res = path.relax(ffn, wrap(x + amp * vec.reshape(-1, 3) + kick, box), box)
    ci = res.aux.core_info
    dmax = float(np.max(np.abs(minimum_image(res.positions - x, box))))
    where = (f"collapses into contact ({ci.n_contacts} pair(s), r_min = "
             f"{ci.min_distance / model.sigma:.4f} sigma)" if ci.n_contacts
             else f"relaxes to another structure (max displacement {dmax / model.sigma:.3f} "
                  f"sigma)")
    return None, (res.positions, msg + f": the lattice is a saddle; displaced along the soft "
                                       f"mode it {where}; balance searched again from there "
                                       f"(its curvature is not checked: no lattice symmetry "
                                       f"holds it at a saddle)")
