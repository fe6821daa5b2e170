"""The constant-volume tetragonal path both strain solvers move along.

A box on the path is L_z = lam L_z0, L_x = L_y = L_0 / sqrt(lam) (``kernel.space.stretched_box``);
positions follow a change of lam affinely (``stretch``). The orthorhombic relaxation (L_x, L_y,
L_z free at constant volume) is a family of these paths, one per lateral ratio (``lateral``).
"""
from __future__ import annotations

import math

import numpy as np

from kernel import core
from kernel.space import stretched_box, wrap

from .result import StrainResult

__all__ = ["stretch", "start_point", "start_arrays", "start_positions", "contact_limits",
           "factor_limits"]


def stretch(lam):
    """Axis factors (lam^-1/2, lam^-1/2, lam) [1] of the constant-volume stretch by lam."""
    return np.array([lam ** -0.5, lam ** -0.5, lam])


def start_point(model, start):
    """(lam, positions) of a start given as (positions, box) or a ``StrainResult`` on the path;
    None: the model's stress-free start (lam = 1)."""
    if start is None:
        return 1.0, model.positions0.copy()
    positions, box = start_arrays(start)
    lam = float(box[2] / model.box0[2])
    if not np.allclose(box, stretched_box(model.box0, lam), rtol=1e-9):
        raise ValueError(f"start box {box} is not on the constant-volume tetragonal path of the "
                         f"model's box {model.box0} (L_x = L_y = L_0 / sqrt(lam), L_z = lam L_z0)")
    return lam, start_positions(model, positions, box)


def start_arrays(start):
    """(positions, box as an array) [m] of a start given as (positions, box) or a StrainResult."""
    positions, box = (start.positions, start.box) if isinstance(start, StrainResult) else start
    return positions, np.asarray(box, float)


def start_positions(model, positions, box):
    """Start positions [m] checked against the model's shape and wrapped into ``box``."""
    positions = np.asarray(positions, float)
    if positions.shape != model.positions0.shape:
        raise ValueError(f"start positions must have shape {model.positions0.shape}, got "
                         f"{positions.shape}")
    return wrap(positions, box)


def contact_limits(model):
    """lam range in which the affinely stretched start keeps every pair outside the core skin."""
    def ok(lam):
        b = stretched_box(model.box0, lam)
        return core.outside_range(wrap(model.positions0 * stretch(lam), b), b, params=model.core)
    return factor_limits(ok)


def factor_limits(ok):
    """(lo, hi): the range of a box factor x in [1e-3, 1e3] around x = 1 (where ``ok`` holds)
    in which ``ok(x)`` holds, by bisection in log x on either side."""
    lims = []
    for far in (1e-3, 1e3):
        near = 1.0
        if ok(far):
            lims.append(far)
            continue
        for _ in range(24):   # bisection in log(x): 2^-24 relative in log is plenty
            mid = math.sqrt(near * far)
            if ok(mid):
                near = mid
            else:
                far = mid
        lims.append(near)
    return lims[0], lims[1]
