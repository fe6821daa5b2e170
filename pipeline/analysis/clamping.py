"""Clamping statistics of random composites from a cube of strain tasks (campaign clamping).

Each task stores ``E_first_contact`` [V/m]: the smallest field at which relaxation in the start
box pulls a pair into the repulsive core (``kernel.solvers.contact``: bisection in E^2 to 1 % in
E; the stored value is the upper end of the last bracket, so it is high by at most 1 %). A seed
whose start box has no contact at the task's field E has E_first_contact NaN: its first contact
lies above E (censored).

- ``first_contact_by_size``: per N, over seeds: mean, standard deviation, standard error,
  median (with the 68 % range of the order statistics), min and max of E_first_contact, and
  the number of censored seeds (then the mean is a lower bound and says so).
- ``contact_fraction``: per N, the fraction of seeds whose first contact lies below E, for a
  grid of fields E (the empirical distribution of E_first_contact), with its binomial error:
  sqrt(p (1 - p) / n) and the Wilson score interval (68 %), which stays inside [0, 1] and is
  not zero at p = 0 or 1.
- ``critical_fields``: eqn A5's E_c for the random composite (r_p* = 0.554 (V_p/eta)^(1/3) /
  sigma, the paper's section 4), as printed and as eqn A4 and eqns A1-A2 give it.
"""
from __future__ import annotations

import math

import numpy as np

from pipeline.analysis.cubes import param
from pipeline.campaign.params import PARAMS

__all__ = ["first_contact_by_size", "contact_fraction", "wilson_interval", "critical_fields",
           "random_rp_reduced", "E_FC_RESOLUTION"]

E_FC_RESOLUTION = 0.01
"""Relative width of the bisection bracket of E_first_contact (kernel.solvers.contact)."""


def _by_size(cube):
    """(N values, E_first_contact per N as a 1-D array over seeds, field of the tasks [V/m])."""
    if "E_first_contact" not in cube:
        raise ValueError("cube has no `E_first_contact` variable (campaign clamping)")
    da = cube["E_first_contact"]
    extra = [d for d in da.dims if d not in ("N", "seed")]
    if extra:
        raise ValueError(f"clamping statistics need dims (N, seed); the cube has also "
                         f"{', '.join(extra)}")
    sizes = [int(v) for v in cube["N"].values] if "N" in da.dims else [int(param(cube, "N"))]
    rows = []
    for k in range(len(sizes)):
        v = da.isel(N=k) if "N" in da.dims else da
        rows.append(np.atleast_1d(np.asarray(v.values, float)))
    E = float(param(cube, "E", math.nan))
    return sizes, rows, E


def _statuses(cube, k):
    if "status" not in cube:
        return None
    st = cube["status"]
    st = st.isel(N=k) if "N" in st.dims else st
    return np.atleast_1d(np.asarray(st.values).astype(str))


def first_contact_by_size(cube) -> dict:
    """Per N (module docstring): {N: {"n_seeds", "n_censored", "n_failed", "mean", "std",
    "sem", "median", "median_lo", "median_hi", "min", "max"}} [V/m], plus "E" [V/m] (the
    tasks' field: censored seeds have their first contact above it). Seeds whose task failed
    before relaxing the start box (no value, status failed or without a stored field) count
    as failed, not as censored."""
    sizes, rows, E = _by_size(cube)
    out = {"E": E}
    for k, (n, v) in enumerate(zip(sizes, rows)):
        st = _statuses(cube, k)
        ok = np.isfinite(v)
        failed = np.zeros_like(ok) if st is None else (~ok & (st == "failed"))
        vals = np.sort(v[ok])
        m = vals.size
        row = {"n_seeds": int(v.size), "n_censored": int(np.sum(~ok & ~failed)),
               "n_failed": int(np.sum(failed)), "n_values": int(m)}
        if m:
            row.update(mean=float(vals.mean()), min=float(vals[0]), max=float(vals[-1]),
                       median=float(np.median(vals)))
            row["std"] = float(vals.std(ddof=1)) if m > 1 else 0.0
            row["sem"] = row["std"] / math.sqrt(m)
            # 68 % range of the median from the binomial order statistics
            lo = max(0, int(math.floor(0.5 * m - 0.5 * math.sqrt(m))))
            hi = min(m - 1, int(math.ceil(0.5 * m + 0.5 * math.sqrt(m))) - 1)
            row["median_lo"], row["median_hi"] = float(vals[lo]), float(vals[hi])
        out[n] = row
    return out


def wilson_interval(k, n, z=1.0):
    """Wilson score interval (lo, hi) of a binomial fraction k/n at z standard deviations
    (z = 1: 68 %); (nan, nan) for n = 0."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def contact_fraction(cube, fields) -> dict:
    """Per N: {"E": fields [V/m], "fraction", "err" (sqrt(p(1-p)/n)), "lo", "hi" (Wilson 68 %),
    "n"}: the fraction of seeds with E_first_contact < E. Fields above the tasks' own field
    are NaN (a censored seed's first contact is unknown there); failed tasks are left out."""
    sizes, rows, E_task = _by_size(cube)
    fields = np.asarray(fields, float)
    out = {}
    for k, (size, v) in enumerate(zip(sizes, rows)):
        st = _statuses(cube, k)
        keep = np.ones(v.size, bool) if st is None else ~(~np.isfinite(v) & (st == "failed"))
        v = v[keep]
        n = v.size
        frac = np.array([np.sum(np.isfinite(v) & (v < e)) / n if n else math.nan
                         for e in fields])
        frac = np.where(fields <= E_task if math.isfinite(E_task) else True, frac, np.nan)
        lo, hi = np.full(fields.shape, np.nan), np.full(fields.shape, np.nan)
        for i, p in enumerate(frac):
            if np.isfinite(p):
                lo[i], hi[i] = wilson_interval(round(p * n), n)
        err = np.sqrt(frac * (1 - frac) / n) if n else np.full(fields.shape, np.nan)
        out[size] = {"E": fields, "fraction": frac, "err": err, "lo": lo, "hi": hi, "n": int(n)}
    return out


def random_rp_reduced(eta) -> float:
    """r_p* of the random composite: 0.554 (V_p / eta)^(1/3) / sigma (the paper's section 4,
    the mean nearest-neighbour distance of a Poisson distribution)."""
    return 0.554 * (math.pi / 6 / eta) ** (1 / 3)


def critical_fields(cube=None, **overrides) -> dict:
    """Eqn A5's E_c [V/m] of the random composite for the cube's (or the paper's) eps_p, eps_m,
    Y and eta: {"rp_reduced", "printed", "A4", "derived"} (``kernel.theory.critical_field``)."""
    from kernel import theory

    def value(name):
        if name in overrides:
            return float(overrides[name])
        return float(param(cube, name, PARAMS[name].default)) if cube is not None \
            else float(PARAMS[name].default)

    kw = {n: value(n) for n in ("eps_p", "eps_m", "Y")}
    rp = random_rp_reduced(value("eta"))
    out = {"rp_reduced": rp}
    for form in ("printed", "A4", "derived"):
        out[form] = theory.critical_field(rp_reduced=rp, form=form, **kw)
    return out
