"""What the dipolar terms share: input checks (the Numba kernels check nothing; one message per
kind of bad input, naming the argument, the unit and what was found) and per-thread work arrays."""
from __future__ import annotations

import math
import threading

import numpy as np

from kernel.constants import BOUNDARIES


def as_box(box) -> np.ndarray:
    """box (3,) [m] as a contiguous float array of three finite positive lengths."""
    box = np.ascontiguousarray(box, dtype=np.float64)
    if box.shape != (3,) or not np.all(np.isfinite(box)) or np.any(box <= 0):
        raise ValueError(f"box must be three finite positive lengths [Lx, Ly, Lz] in m, got {box!r}")
    return box


def _first_bad(a) -> int:
    return int(np.argmax(~np.isfinite(a).reshape(len(a), -1).all(axis=1)))


def as_system(positions, mu, box):
    """(positions (N, 3) [m], mu (N,) [C m], box (3,) [m]) as contiguous float arrays, finite."""
    box = as_box(box)
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {positions.shape}")
    mu = np.ascontiguousarray(mu, dtype=np.float64)
    if mu.shape != (positions.shape[0],):
        raise ValueError(f"mu must have shape (N,) = ({positions.shape[0]},), got {mu.shape}")
    for name, a in (("positions", positions), ("mu", mu)):
        # a sum is finite iff every entry is (or the sum overflowed: then look entry by entry);
        # np.isfinite(a).all() took 35 us of a 4 ms evaluation at N = 1024
        if not math.isfinite(float(np.sum(a))) and not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite: particle {_first_bad(a)} has NaN or inf")
    return positions, mu, box


def check_boundary(boundary):
    if boundary not in BOUNDARIES:
        raise ValueError(f"unknown boundary {boundary!r}; allowed: {', '.join(BOUNDARIES)}")


def check_alpha(alpha):
    if not (np.isfinite(alpha) and alpha > 0):
        raise ValueError(f"alpha must be a finite positive inverse length [1/m], got {alpha!r}")


def check_r_cut(r_cut, box):
    """0 < r_cut <= half the shortest side (one image per pair inside r_cut)."""
    if not (np.isfinite(r_cut) and r_cut > 0):
        raise ValueError(f"r_cut must be a finite positive length [m], got {r_cut!r}")
    if r_cut > 0.5 * box.min() * (1 + 1e-12):
        raise ValueError(
            f"r_cut must be at most half the shortest box side (minimum image): got {r_cut:.6g} m "
            f"for shortest side {box.min():.6g} m; raise alpha and the reciprocal cutoff instead "
            "(dipolar.tune does this)")


def check_k_max(k_max) -> tuple:
    """Three non-negative integer reciprocal cutoffs (n_x, n_y, n_z)."""
    try:
        km = tuple(int(v) for v in k_max)
        ok = len(km) == 3 and all(v >= 0 and v == w for v, w in zip(km, k_max))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"k_max must be three non-negative integers (n_x, n_y, n_z), got {k_max!r}")
    return km


def check_mesh_order(mesh, order) -> tuple:
    """(mesh, order) of SPME: three ints >= 4, B-spline order 3..12, no axis below the order."""
    mesh = tuple(int(k) for k in mesh)
    order = int(order)
    if len(mesh) != 3 or min(mesh) < 4:
        raise ValueError(f"mesh must be three ints >= 4, got {mesh}")
    if not 3 <= order <= 12:
        raise ValueError(f"order must be an int in 3..12, got {order}")
    if min(mesh) < order:
        raise ValueError(f"mesh {mesh} must be at least the B-spline order {order} along every axis")
    return mesh, order


def raise_overlap(i):
    raise ValueError(f"positions overlap exactly: particle {i} coincides with another particle "
                     "(or its periodic image); point dipoles need distinct positions")


_WORK = threading.local()


def work_array(name, shape, dtype=np.float64):
    """A work array kept between calls, per Python thread (the concurrent real-space helper and
    the caller each have their own); contents undefined. Only for arrays that do not escape:
    fresh MB-sized arrays page-fault on every call (about 3000 faults per call at N = 8192 with a
    72^3 mesh, a large part of the reciprocal time)."""
    store = getattr(_WORK, "arrays", None)
    if store is None:
        store = _WORK.arrays = {}
    a = store.get(name)
    if a is None or a.shape != shape or a.dtype != dtype:
        a = np.empty(shape, dtype=dtype)
        store[name] = a
    return a
