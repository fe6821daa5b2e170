"""Seed statistics of linear-response cubes: per grid point, the mean over the seeds whose
status is ``converged`` and whose value is finite, its standard error, and the count of the seeds
left out, by status (nothing is averaged silently); the groups of boundary conventions whose
values are identical."""
from __future__ import annotations

import numpy as np
import xarray as xr

PARTS = {"total": "strain_coefficient", "frozen": "strain_coefficient_frozen",
         "relaxation": "strain_coefficient_relaxation"}
"""Part name -> cube variable [m^2/V^2]."""


def seed_statistics(ds: xr.Dataset, parts=PARTS) -> xr.Dataset:
    """Mean and standard error over ``seed`` of each part, converged seeds only.

    Parameters
    ----------
    ds : a cube of the linear scene (variables of :data:`PARTS`, ``status``; optional
        ``strain_coefficient_err``).

    Returns
    -------
    Dataset with dim ``part`` plus every dim of the variables but ``seed``: ``mean``, ``sem``,
    ``std`` [m^2/V^2], ``n_used`` (seeds in the mean), ``n_excluded`` (seeds left out),
    ``excluded`` (counts by ``excluded_status``: each non-converged status present, and
    ``non-finite`` for converged seeds without a finite value), ``task_err`` (mean per-task
    error estimate of the total, when stored). A cube without a seed dim gives n_used 1 and a
    NaN standard error.
    """
    missing = [v for v in parts.values() if v not in ds]
    if missing or "status" not in ds:
        raise ValueError(f"not a linear-scene cube: missing {', '.join(missing or ['status'])}")
    status = ds["status"].astype(str)
    converged = status == "converged"
    out, excl = {}, []
    for part, var in parts.items():
        da = ds[var].astype(float)
        ok = converged.broadcast_like(da) & np.isfinite(da)
        good = da.where(ok)
        if "seed" in da.dims:
            n = ok.sum("seed")
            mean = good.mean("seed", skipna=True)
            std = good.std("seed", ddof=1, skipna=True).where(n > 1)
        else:
            n, mean, std = ok.astype(int), good, xr.full_like(good, np.nan)
        out[part] = xr.Dataset({"mean": mean, "std": std, "sem": std / np.sqrt(n),
                                "n_used": n, "n_excluded": (~ok).sum("seed") if "seed" in
                                da.dims else (~ok).astype(int)})
        if part == "total":
            st = status.broadcast_like(da)
            labels = sorted(set(np.unique(st.values)) - {"converged"})
            for lab in labels:
                excl.append(((st == lab)).sum("seed") if "seed" in st.dims
                            else (st == lab).astype(int))
            nonfinite = converged.broadcast_like(da) & ~np.isfinite(da)
            labels.append("non-finite")
            excl.append(nonfinite.sum("seed") if "seed" in da.dims else nonfinite.astype(int))
            excluded = xr.concat(excl, dim="excluded_status").assign_coords(
                excluded_status=np.array(labels, dtype=object))
    res = xr.concat(list(out.values()), dim="part").assign_coords(
        part=np.array(list(out), dtype=object))
    res["excluded"] = excluded
    if "strain_coefficient_err" in ds:
        e = ds["strain_coefficient_err"].where(converged)
        res["task_err"] = e.mean("seed", skipna=True) if "seed" in e.dims else e
    for name in ("mean", "sem", "std", "task_err"):
        if name in res:
            res[name].attrs["units"] = "m2 V-2"
    return res


def boundary_groups(ds: xr.Dataset) -> list:
    """The boundary conventions of a cube grouped by identical values of every part in every
    task (tinfoil, vacuum-sphere and slab coincide: a fixed sample shape adds no anisotropy,
    docs/boundaries.md). Returns lists of names, each led by its first convention in the cube."""
    if "boundary" not in ds.dims:
        return [[None]]
    names = [str(b) for b in ds["boundary"].values]
    groups = []
    for b in names:
        for g in groups:
            if all(np.array_equal(ds[v].sel(boundary=b).values, ds[v].sel(boundary=g[0]).values,
                                  equal_nan=True) for v in PARTS.values()):
                g.append(b)
                break
        else:
            groups.append([b])
    return groups


def group_label(group) -> str:
    """``tinfoil (= vacuum-sphere = slab)`` for a group of :func:`boundary_groups`."""
    head, *rest = group
    return f"{head}" + (f" (= {' = '.join(rest)})" if rest else "")


def excluded_text(stats) -> str:
    """The seeds a statistic left out, by status, as text ("excluded: none ..." when none)."""
    ex = stats["excluded"].sum([d for d in stats["excluded"].dims if d != "excluded_status"])
    bad = {str(k): int(v) for k, v in zip(ex["excluded_status"].values, ex.values) if v}
    return ("excluded: " + ", ".join(f"{v} {k}" for k, v in bad.items())) if bad \
        else "excluded: none (every seed converged)"
