"""Reading result cubes: a campaign's fixed parameters, coordinate values, the replicas among
the seeds, means over seeds, zero crossings and extrema of sampled curves. Used by the figures,
the comparison with the paper and the reports (tested in tests/test_figures.py)."""
from __future__ import annotations

import json

import numpy as np

from pipeline.campaign.params import PARAMS

__all__ = ["param", "param_or_default", "coord_values", "replicas", "seed_mean", "zero_crossings",
           "locate_extrema"]


def param(ds, name, default=None):
    """A fixed parameter of the campaign: scalar coord, attr, ``param_<name>`` attr, or an
    entry of a JSON ``params`` attr; ``default`` when absent."""
    if name in ds.coords and ds[name].ndim == 0:
        return ds[name].item()
    for key in (name, f"param_{name}", f"params.{name}"):
        if key in ds.attrs:
            v = ds.attrs[key]
            return v.item() if hasattr(v, "item") and np.ndim(v) == 0 else v
    for key in ("params", "parameters", "fixed_params"):
        if key in ds.attrs:
            try:
                d = json.loads(ds.attrs[key])
            except (TypeError, ValueError):
                continue
            if isinstance(d, dict) and name in d:
                return d[name]
    return default


def param_or_default(ds, name):
    """A fixed parameter of the campaign (:func:`param`), or its default of the parameter table
    when the cube lacks it (cubes of older versions)."""
    return param(ds, name, PARAMS[name].default)


def coord_values(ds, dim):
    return [v.item() if hasattr(v, "item") else v for v in ds[dim].values]


def replicas(keys, axis=-1):
    """Mask of the entries along ``axis`` of the task keys ``keys`` that repeat an earlier one:
    the seeds of a seed-free task (a perfect lattice) are one task stored once per seed, and a
    mean over them must count it once."""
    k = np.moveaxis(np.asarray(keys).astype(str), axis, -1)
    dup = np.zeros(k.shape, bool)
    for j in range(1, k.shape[-1]):
        dup[..., j] = (k[..., :j] == k[..., j:j + 1]).any(axis=-1)
    return np.moveaxis(dup, -1, axis)


def zero_crossings(x, y):
    """Abscissae where ``y(x)`` crosses zero, by linear interpolation between samples.

    Parameters
    ----------
    x, y : 1-D arrays of equal length (any units); x increasing. NaN pairs are dropped.

    Returns
    -------
    ndarray of the crossing positions [units of x], increasing. A sample that is exactly zero
    counts once (as a crossing if the sign differs on its two sides or it is an end point of
    a zero run); touching zero without changing sign is not a crossing.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x and y must be 1-D of equal length: got {x.shape} and {y.shape}")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    out = []
    s = np.sign(y)
    nz = np.flatnonzero(s != 0)
    # Walk over consecutive non-zero samples; a sign change between them is one crossing.
    for a, b in zip(nz[:-1], nz[1:]):
        if s[a] == s[b]:
            continue
        if b == a + 1:
            out.append(x[a] - y[a] * (x[b] - x[a]) / (y[b] - y[a]))
        else:  # exact zeros in between: the crossing is the middle of the zero run
            out.append(0.5 * (x[a + 1] + x[b - 1]))
    return np.asarray(out, dtype=float)


def locate_extrema(x, y):
    """Interior local maxima and minima of a sampled curve, from its cubic-spline interpolant.

    The samples are interpolated by a not-a-knot cubic spline (exact for a cubic polynomial);
    the extrema are the roots of the spline's derivative strictly inside the sampled range,
    classified by the sign of the second derivative. For a curve smooth on the scale of the
    spacing h the position error is O(h^3): about 1e-4 for the fig9 grid (h = 0.05) on curves
    like the paper's (tested to 1e-3 on analytic curves).

    Parameters
    ----------
    x, y : 1-D arrays (any units); NaN pairs are dropped; x strictly increasing.

    Returns
    -------
    (maxima, minima) : two arrays of shape (k, 2) with rows ``[x_extremum, y_extremum]``,
    sorted by x. End points are never reported.
    """
    from scipy.interpolate import CubicSpline

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    empty = np.zeros((0, 2))
    if len(x) < 4:
        return empty, empty
    if np.any(np.diff(x) <= 0):
        raise ValueError("locate_extrema: x must be strictly increasing")
    cs = CubicSpline(x, y)
    roots = np.unique(np.round(cs.derivative().roots(extrapolate=False), 12))
    h = np.min(np.diff(x))
    maxima, minima = [], []
    for r in roots:
        if not (x[0] + 1e-9 * h < r < x[-1] - 1e-9 * h):
            continue
        curv = float(cs(r, 2))
        if curv < 0:
            maxima.append((r, float(cs(r))))
        elif curv > 0:
            minima.append((r, float(cs(r))))
    return np.asarray(maxima, float).reshape(-1, 2), np.asarray(minima, float).reshape(-1, 2)


def seed_mean(da, err=None):
    """Mean over the ``seed`` dim with its standard error.

    Returns ``(mean, error)``: the error is the standard error of the mean over seeds
    (std with ddof=1 / sqrt(n), 0 for a single seed) combined in quadrature with the per-seed
    errors ``err`` (``sqrt(sum err^2) / n``) when given. Without a ``seed`` dim, returns
    ``(da, err)`` (err may be None).
    """
    if "seed" not in da.dims:
        return da, err
    n = da.count("seed")
    mean = da.mean("seed", skipna=True)
    sem = (da.std("seed", ddof=1, skipna=True) / np.sqrt(n)).fillna(0.0)
    if err is not None and "seed" in err.dims:
        per = np.sqrt((err.where(np.isfinite(da)) ** 2).sum("seed", skipna=True)) / n
        sem = np.sqrt(sem**2 + per.fillna(0.0) ** 2)
    return mean, sem
