"""A campaign's cube from its task records, laid out as xarray and CF users expect.

The collector builds the full grid from the campaign and fills it from the records (STYLE.md
point 13): a missing, failed or corrupt task is NaN plus its ``status`` and ``message``.

- dims and dimension coordinates: the campaign's grid axes (units and long_name from
  :data:`pipeline.campaign.params.PARAMS`).
- every other parameter: a coordinate in every cube, with units and long_name: a scalar
  coordinate when all tasks ran it with one value, a coordinate on the grid when tasks
  resolved it to different values (N from n_cells per lattice), ``<axis>_resolved`` (a
  coordinate on the grid) when a grid axis was resolved to other values than it lists. So
  ``xr.open_mfdataset`` / ``xr.combine_by_coords`` of cubes of one scene whose grids tile
  without overlap line up, and :func:`pipeline.store.combine.expand_fixed` turns scalar
  parameters into length-1 dimensions for cubes that differ in a fixed parameter. A parameter
  left at None (n_cells when N is given) is not stored.
- data variables from the records (numbers NaN-filled, strings ""-filled), per-task
  ``cpu_time``, ``worker`` and ``kernel_hash``; ``status`` as text and ``status_flag`` as CF
  flags (flag_values/flag_meanings, named in each data variable's ``ancillary_variables``).
- global attributes: ``Conventions``, ``title``, ``history``, ``source``, ``references`` and the
  campaign's provenance.
"""
from __future__ import annotations

import json
import numpy as np
import xarray as xr

from kernel.constants import TASK_STATUSES

from pipeline import __version__
from pipeline.campaign import keys as _keys
from pipeline.campaign import PARAMS
from pipeline.store import provenance
from pipeline.store.cubefile import CUBE_FORMAT
from pipeline.store.provenance import code_revision, package_versions, utc_now
from pipeline.store.variables import variable_attrs

CONVENTIONS = "CF-1.8"

REFERENCES = ("E. Allahyarov, H. Loewen and L. Zhu, Phys. Chem. Chem. Phys. 17, 32479 (2015), "
              "doi:10.1039/C5CP05518A")

FLAG_MEANINGS = TASK_STATUSES + ("missing", "corrupt")
"""The vocabulary of ``status`` / ``status_flag``: task outcomes, then no or no usable record."""

_STRING = {"status": "task status", "message": "task message",
           "task_key": "task record key (SHA-256)",
           "kernel_hash": "hash of the kernel source that computed the task"}


def _param_attrs(name: str, values) -> dict:
    spec = PARAMS.get(name)
    long_name = spec.long_name if spec else name.replace("_", " ")
    if any(isinstance(v, str) for v in values):
        return {"long_name": long_name}
    return {"units": spec.units if spec else "1", "long_name": long_name}


def _values_array(values) -> np.ndarray:
    """A list of parameter values as an array: text as object, None as NaN (numbers)."""
    if any(isinstance(v, str) for v in values):
        return np.asarray(["" if v is None else str(v) for v in values], dtype=object)
    if all(isinstance(v, (bool, np.bool_)) for v in values):
        return np.asarray(values, dtype=bool)
    if all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=np.int64)
    return np.asarray([np.nan if v is None else float(v) for v in values], dtype=np.float64)


def _parameters(campaign, tasks, cube: xr.Dataset, dims: tuple, shape: tuple) -> None:
    """Dimension coordinates, scalar coordinates and per-task parameter variables."""
    for name, values in campaign.axes.items():
        cube.coords[name] = xr.Variable((name,), _values_array(list(values)),
                                        _param_attrs(name, values))
    names = sorted({p for t in tasks for p in t.params})
    for name in names:
        per_task = [t.params.get(name) for t in tasks]
        if name in campaign.axes:
            axis = campaign.axes[name]
            if all(v == axis[t.index[dims.index(name)]] for v, t in zip(per_task, tasks)):
                continue
            target = f"{name}_resolved"
        else:
            distinct = {json.dumps(v, default=str) for v in per_task}
            if len(distinct) == 1:
                value = per_task[0]
                if value is not None:
                    cube.coords[name] = xr.Variable((), _values_array([value])[0],
                                                    _param_attrs(name, [value]))
                continue
            target = name
        arr = _values_array(per_task)
        grid = np.empty(shape, dtype=arr.dtype) if arr.dtype != object else \
            np.full(shape, "", dtype=object)
        for v, t in zip(arr, tasks):
            grid[t.index] = v
        attrs = _param_attrs(name, per_task)
        attrs["long_name"] += " (as resolved for each task)"
        cube.coords[target] = xr.Variable(dims, grid, attrs)


def _fill_string_or_nan(kind: str, shape: tuple):
    return np.full(shape, "", dtype=object) if kind in "OUS" else np.full(shape, np.nan)


def _variables(datasets, scene_outputs):
    """(dims, kind) of every data variable (those the scene declares plus any found in the
    records), and the union of the records' extra coordinates with their attributes."""
    var_dims: dict[str, tuple] = {v: () for v in scene_outputs}
    var_kind: dict[str, str] = {v: "f" for v in scene_outputs}
    extra_coords: dict[str, list] = {}
    coord_attrs: dict[str, dict] = {}
    for ds in datasets:
        for v in ds.data_vars:
            var_dims[v] = tuple(ds[v].dims)
            var_kind[v] = ds[v].dtype.kind
        for d in ds.coords:
            extra_coords.setdefault(d, []).append(ds[d].values)
            coord_attrs[d] = dict(ds[d].attrs)
    union = {}
    for d, arrays in extra_coords.items():
        first = arrays[0]
        if all(a.shape == first.shape and np.array_equal(a, first) for a in arrays):
            union[d] = first
        else:
            union[d] = np.unique(np.concatenate(arrays))
    return var_dims, var_kind, union, coord_attrs


def _fill(tasks, records, shape, var_dims, var_kind, union):
    """Per task: status, message, key, kernel hash and every variable's values (NaN or "" where
    a task has none)."""
    text = {name: np.full(shape, fill, dtype=object)
            for name, fill in (("status", "missing"), ("message", ""), ("task_key", ""),
                               ("kernel_hash", ""))}
    data = {v: _fill_string_or_nan(var_kind[v], shape + tuple(len(union[d]) for d in vd))
            for v, vd in var_dims.items()}
    for t in tasks:
        text["task_key"][t.index] = t.key
        state, ds, reason = records[t.key]
        if state == "corrupt":
            text["status"][t.index] = "corrupt"
            text["message"][t.index] = f"corrupt record ({reason}): recomputed by the next run"
            continue
        if ds is None:
            continue
        text["status"][t.index] = ds.attrs.get("status", "failed")
        text["message"][t.index] = ds.attrs.get("message", "")
        text["kernel_hash"][t.index] = ds.attrs.get("kernel_hash", "")
        for v, vd in var_dims.items():
            if v not in ds:
                continue
            da = ds[v].reindex({d: union[d] for d in vd}) if vd else ds[v]
            values = da.values
            data[v][t.index] = values.item() if values.ndim == 0 else values
    return text, data


def _status_flag(status: np.ndarray, dims: tuple) -> xr.Variable:
    """``status`` as CF flags (flag_values/flag_meanings)."""
    meanings = FLAG_MEANINGS + tuple(sorted(set(status.ravel().tolist()) - set(FLAG_MEANINGS)))
    flags = {s: i for i, s in enumerate(meanings)}
    values = np.array([flags[s] for s in status.ravel().tolist()], dtype=np.int8)
    return xr.Variable(dims, values.reshape(status.shape),
                       {"long_name": "task status flag", "standard_name": "status_flag",
                        "flag_values": np.arange(len(meanings), dtype=np.int8),
                        "flag_meanings": " ".join(meanings)})


def _global_attrs(campaign, tasks, status, hashes) -> dict:
    """CF global attributes and the campaign's provenance."""
    current = provenance.kernel_hash()
    counts = {s: int(np.sum(status == s)) for s in set(status.ravel().tolist())}
    record_hashes = sorted({h for h in hashes.ravel().tolist() if h})
    n_stale = int(sum(1 for h in hashes.ravel().tolist() if h and h != current))
    rev = code_revision()
    created = utc_now()
    return {
        "Conventions": CONVENTIONS,
        "title": campaign.description or campaign.name,
        "history": f"{created} cube assembled by electrostriction {__version__} from "
                   f"{len(tasks)} task records of campaign {campaign.name}",
        "source": f"electrostriction {__version__} ({rev['revision']}): Ewald dipoles and "
                  "spring network of hard inclusions in an elastomer",
        "references": REFERENCES,
        "campaign": campaign.name, "scene": campaign.scene,
        "campaign_source": str(campaign.source), "campaign_text": campaign.text,
        "n_tasks": len(tasks), "status_counts": json.dumps(counts, sort_keys=True),
        "kernel_hash": current, "record_kernel_hashes": json.dumps(record_hashes),
        "n_stale_records": n_stale,
        "electrostriction_version": __version__,
        "code_revision": rev["revision"], "code_commit": rev["commit"],
        "code_dirty": int(rev["dirty"]),
        "package_versions": json.dumps(package_versions(), sort_keys=True),
        "schema_version": _keys.SCHEMA_VERSION, "physics_version": _keys.PHYSICS_VERSION,
        "cube_format": CUBE_FORMAT, "created": created,
    }


def assemble(campaign, tasks, records: dict, *, scene_outputs=()) -> xr.Dataset:
    """The cube of ``campaign`` from ``records`` (key -> (state, dataset or None, reason), as
    :meth:`pipeline.store.Store.load_record` returns them)."""
    dims, shape = campaign.dims, campaign.shape
    datasets = [r[1] for r in records.values() if r[1] is not None and r[0] != "corrupt"]
    var_dims, var_kind, union, coord_attrs = _variables(datasets, scene_outputs)
    text, data = _fill(tasks, records, shape, var_dims, var_kind, union)
    cube = xr.Dataset()
    _parameters(campaign, tasks, cube, dims, shape)
    for d, values in union.items():
        cube.coords[d] = xr.Variable((d,), values, coord_attrs.get(d) or variable_attrs(d))
    for v, vd in var_dims.items():
        attrs = variable_attrs(v)
        if var_kind[v] not in "OUS":
            attrs["ancillary_variables"] = "status_flag"
        cube[v] = xr.Variable(dims + vd, data[v], attrs)
    cube["status"] = xr.Variable(dims, text["status"], {"long_name": _STRING["status"]})
    cube["status_flag"] = _status_flag(text["status"], dims)
    for name in ("message", "task_key", "kernel_hash"):
        cube[name] = xr.Variable(dims, text[name], {"long_name": _STRING[name]})
    cube.attrs.update(_global_attrs(campaign, tasks, text["status"], text["kernel_hash"]))
    return cube
