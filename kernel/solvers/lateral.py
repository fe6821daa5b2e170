"""The constant-volume orthorhombic box: L_x, L_y and L_z changed separately.

A box is given by (lam, r): L_z = lam L_z0, L_x = L_x0 sqrt(r / lam), L_y = L_y0 / sqrt(r lam),
so L_x L_y L_z = V and r = (L_x / L_y) / (L_x0 / L_y0) (= L_x / L_y for every structure
``kernel.lattice`` builds). r = 1 is the tetragonal path (``path``). At a fixed r the boxes are
the tetragonal path of the laterally distorted start (``lateral_model``), so the tetragonal
machinery (``relaxed``, ``quasistatic``) finds the balance P_zz = (P_xx + P_yy)/2 at any r.

Generalised forces. In the logarithmic strains u = ln lam and w = ln r,
e_x = (w - u)/2, e_y = -(w + u)/2, e_z = u (e_x + e_y + e_z = 0: constant volume). An affine
change of the box changes the energy by dE = -V sum_a P_aa de_a (P = W / V, eqn 43: P > 0
pushes outwards); at relaxed positions (zero forces) the same holds for the relaxed energy
E*(u, w), whose position derivative vanishes. So

    -dE*/du = V (P_zz - (P_xx + P_yy)/2) = V g,     -dE*/dw = V (P_xx - P_yy)/2 = V q

(``generalised_forces``; the tetragonal solver's -dE/dlam = V g / lam is the first at w = 0).
The balanced box P_xx = P_yy = P_zz is g = q = 0; it is a minimum of E* when
K = -d(g, q)/d(u, w) [Pa], the Hessian of E* / V, is positive definite: K_uu > 0 and
S = K_ww - K_uw^2 / K_uu > 0. S is the stiffness along w of E* already minimised over u (at
the balance u*(w), dE*/dw = -V q since the u-derivative vanishes there): on a cubic lattice at
small fields it is the network's C' = (C11 - C12)/2 = Y_MD / 3, the modulus of the tetragonal
stretch itself (Y_MD = 3 C').
"""
from __future__ import annotations

import dataclasses

import numpy as np

from kernel import core
from kernel.space import stretched_box, wrap

from .path import factor_limits, start_arrays, start_positions, stretch

__all__ = ["lateral_factors", "orthorhombic_box", "lateral_model", "generalised_forces",
           "orthorhombic_start", "lateral_limits"]


def lateral_factors(r):
    """Axis factors (r^1/2, r^-1/2, 1) [1] of the constant-volume lateral distortion by r."""
    return np.array([r ** 0.5, r ** -0.5, 1.0])


def orthorhombic_box(box0, lam, r):
    """The box (L_x, L_y, L_z) [m] of (lam, r) for the start box ``box0`` [m]."""
    return stretched_box(np.asarray(box0, float) * lateral_factors(r), lam)


def lateral_model(model, r):
    """``model`` seen from the lateral ratio r: start box and positions distorted affinely by
    ``lateral_factors(r)`` (bonds, rest lengths, chi, dipoles, core unchanged, so its forces at
    any box are the model's); the model itself at r = 1."""
    if r == 1.0:
        return model
    f = lateral_factors(r)
    return dataclasses.replace(model, box0=model.box0 * f, positions0=model.positions0 * f)


def generalised_forces(P) -> tuple[float, float]:
    """(g, q) [Pa] of a pressure tensor P [Pa]: g = P_zz - (P_xx + P_yy)/2 = -dE*/du / V and
    q = (P_xx - P_yy)/2 = -dE*/dw / V (module docstring)."""
    return float(P[2, 2] - 0.5 * (P[0, 0] + P[1, 1])), float(0.5 * (P[0, 0] - P[1, 1]))


def orthorhombic_start(model, start):
    """(lam, r, positions) of a start given as (positions, box) or a ``StrainResult`` with a
    constant-volume orthorhombic box; None: the model's stress-free start (1, 1)."""
    if start is None:
        return 1.0, 1.0, model.positions0.copy()
    positions, box = start_arrays(start)
    box0 = model.box0
    lam = float(box[2] / box0[2])
    r = float((box[0] / box[1]) / (box0[0] / box0[1]))
    if not (lam > 0 and r > 0 and np.allclose(box, orthorhombic_box(box0, lam, r), rtol=1e-9)):
        raise ValueError(f"start box {box} does not have the volume of the model's box {box0} "
                         f"(constant volume: L_x L_y L_z = {float(np.prod(box0)):.6e} m^3)")
    return lam, r, start_positions(model, positions, box)


def lateral_limits(model, lam, r):
    """Range (r_lo, r_hi) of lateral ratios in which the model's start, distorted affinely to
    the box (lam, r'), keeps every pair outside the core skin (lam, r: a box where it does)."""
    def ok(x):
        f = lateral_factors(r * x) * stretch(lam)
        b = model.box0 * f
        return core.outside_range(wrap(model.positions0 * f, b), b, params=model.core)
    lo, hi = factor_limits(ok)
    return r * lo, r * hi
