"""Cubes combined the way xarray users combine files, each cube's provenance kept.

Every parameter is a coordinate in every cube of a scene (pipeline.store.cube), so cubes whose
grids tile without overlap combine with ``xr.open_mfdataset(paths, combine="by_coords")``.
Cubes that differ in a fixed parameter (a scalar coordinate) need it as a dimension first::

    xr.open_mfdataset(paths, preprocess=expand_fixed, combine="by_coords",
                      combine_attrs=combine_provenance)

:func:`pipeline.api.open_cubes` does this for stored cubes, verified, turning into length-1
dimensions only the fixed parameters that vary among the cubes or are dimensions of another.
"""
from __future__ import annotations

import json

import numpy as np
import xarray as xr

__all__ = ["expand_fixed", "combine_provenance", "combine_cubes", "fixed_parameters", "RESOLVED"]

RESOLVED = ("N", "n_cells")
"""Parameters the expansion resolves per lattice (pipeline.campaign.expand): a coordinate on
the grid of any cube with several lattices, so :func:`expand_fixed` leaves them scalar by
default (as dimensions they would clash with those coordinates; combining broadcasts them)."""


def fixed_parameters(ds: xr.Dataset) -> list[str]:
    """The campaign parameters stored as scalar coordinates of ``ds`` (its fixed ones)."""
    from pipeline.campaign.params import PARAMS
    return [n for n in ds.coords if ds[n].ndim == 0 and n in PARAMS]


def expand_fixed(ds: xr.Dataset, names=None) -> xr.Dataset:
    """``ds`` with the fixed parameters ``names`` (default: all of :func:`fixed_parameters`
    but :data:`RESOLVED`) made into length-1 dimensions (dimension coordinates with their
    units), every data variable gaining them; usable as ``preprocess=`` of
    ``xr.open_mfdataset``."""
    names = ([n for n in fixed_parameters(ds) if n not in RESOLVED] if names is None
             else [n for n in names if n in ds.coords and ds[n].ndim == 0])
    return ds.expand_dims(names) if names else ds


def _same(a, b) -> bool:
    try:
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))
    except (TypeError, ValueError):
        return a == b


def _plain(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value.item() if isinstance(value, np.generic) else value


def combine_provenance(attrs_list, context=None) -> dict:
    """``combine_attrs`` for xarray's combine functions: the attributes all inputs share, and
    for cubes (global attributes with ``campaign``) ``provenance``: a JSON list of every input
    cube's own global attributes (nested combinations flattened). The combination is no stored
    cube, so it carries no ``checksum``."""
    attrs_list = [dict(a) for a in attrs_list]
    if not attrs_list:
        return {}
    first = attrs_list[0]
    out = {k: v for k, v in first.items()
           if all(k in a and _same(a[k], v) for a in attrs_list[1:])}
    if not any("campaign" in a or "provenance" in a for a in attrs_list):
        return out
    sources = []
    for a in attrs_list:
        if "provenance" in a:
            sources += json.loads(a["provenance"])
        else:
            sources.append({k: _plain(v) for k, v in a.items()})
    out["provenance"] = json.dumps(sources, sort_keys=True, default=str)
    out["n_cubes"] = len(sources)
    out.pop("checksum", None)
    return out


def combine_cubes(datasets) -> xr.Dataset:
    """Cubes of one scene (loaded Datasets) combined into one, as :func:`pipeline.api.open_cubes`
    describes: the fixed parameters that vary among them, or are a dimension of another, made
    length-1 dimensions; ``source_cube`` naming each task's cube; ``xarray.combine_by_coords``
    (an outer merge where the grids do not tile a hypercube); grid points no cube has get status
    ``missing``. Raises ValueError for cubes of different scenes or overlapping with different
    values."""
    scenes = sorted({str(ds.attrs.get("scene")) for ds in datasets})
    if len(scenes) > 1:
        raise ValueError(f"cubes of one scene combine; these are of {', '.join(scenes)}")
    dims = {d for ds in datasets for d in ds.dims}
    fixed = [dict((n, ds[n].values.item()) for n in fixed_parameters(ds)) for ds in datasets]
    names = set().union(*fixed)
    on_grid = {n for ds in datasets for n in ds.coords if ds[n].ndim and n not in ds.dims}
    vary = {n for n in names - on_grid if n in dims or len({repr(f.get(n)) for f in fixed}) > 1}
    prepared = []
    for ds in datasets:
        ds = _broadcast_resolved(ds.copy(), datasets)
        ds["source_cube"] = xr.full_like(ds["status"], str(ds.attrs.get("campaign", "")),
                                         dtype=object)
        ds["source_cube"].attrs = {"long_name": "campaign cube the task comes from"}
        prepared.append(expand_fixed(ds, sorted(vary & set(ds.coords))))
    try:
        out = xr.combine_by_coords(prepared, combine_attrs=combine_provenance,
                                   data_vars="all", coords="different", compat="no_conflicts",
                                   join="outer")
    except ValueError:  # grids that do not tile a hypercube: an outer merge
        out = xr.merge(prepared, compat="no_conflicts", join="outer",
                       combine_attrs=combine_provenance)
    return _fill_holes(out)


def _broadcast_resolved(ds: xr.Dataset, datasets) -> xr.Dataset:
    """``ds`` with each scalar :data:`RESOLVED` parameter spread along the dimensions another
    cube stores it on (N of a random-only cube along its one-value lattice axis, beside a cube
    whose N is resolved per lattice), so the combination sees no conflict."""
    for n in RESOLVED:
        if n not in ds.coords or ds[n].ndim:
            continue
        dims = next((o[n].dims for o in datasets if n in o.coords and o[n].ndim), None)
        if dims and all(d in ds.dims for d in dims):
            value = xr.DataArray(ds[n].values.item(), attrs=ds[n].attrs)
            ds = ds.assign_coords({n: value.expand_dims({d: ds[d].values for d in dims})})
    return ds


def _fill_holes(ds: xr.Dataset) -> xr.Dataset:
    """Grid points no cube has: status ``missing`` (and its flag), empty texts."""
    hole = ds["status"].isnull()
    if not bool(hole.any()):
        return ds
    ds["status"] = ds["status"].where(~hole, "missing")
    for v in ("message", "task_key", "kernel_hash", "source_cube", "worker"):
        if v in ds:
            ds[v] = ds[v].where(~ds[v].isnull(), "")
    meanings = (str(ds["status_flag"].attrs.get("flag_meanings", "")).split()
                if "status_flag" in ds else [])
    if "missing" in meanings:
        attrs = ds["status_flag"].attrs
        ds["status_flag"] = ds["status_flag"].fillna(meanings.index("missing")).astype("int8")
        ds["status_flag"].attrs = attrs
    return ds
