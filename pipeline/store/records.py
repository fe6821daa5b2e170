"""Task records: one netCDF file per task, built from a scene's result, and their checks.

A record proves its values (STYLE.md point 10): its stored ``key`` must equal its file name and
the SHA-256 of its stored canonical task JSON, and its ``checksum`` attribute (SHA-256 of every
variable's bytes, dims, attributes and the record's attributes, :func:`record_checksum`) must
match what is read back. A record failing either is ``corrupt``: never complete, recomputed by
the next run, and counted in ``status`` and the run log. Records written before records carried
a checksum are ``unverified``: recomputed by the next run too.

Each record also says who computed it: the worker's host and pid (``worker``), its CPU time
(``cpu_time``) beside the wall time, and the worker's kernel hash, code revision and package
versions (attributes).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import xarray as xr

from pipeline.campaign import keys as _keys
from pipeline.campaign.keys import key_params
from pipeline.store import provenance
from pipeline.store.provenance import utc_now
from pipeline.store.netcdf import RAW, open_bytes
from pipeline.store.variables import variable_attrs

__all__ = ["RECORD_FORMAT", "RECORD_STATES", "record_checksum", "build_record", "verify_record"]

RECORD_FORMAT = 2
"""Layout version of a record: 2 adds ``checksum``, ``cpu_time``, ``worker`` and the worker's
provenance; records without a checksum (format 1) are ``unverified``."""

RECORD_STATES = ("done", "failed", "missing", "corrupt", "unverified")
"""What a task's record can be: ``done`` (verified, not failed), ``failed`` (verified, its task
failed: recomputed by the next run), ``missing``, ``corrupt`` (unreadable, mismatched or
altered), ``unverified`` (written before records carried a checksum)."""


def record_checksum(ds: xr.Dataset) -> str:
    """SHA-256 of everything a record says: every variable's name, dims, shape, attributes
    and bytes (strings as UTF-8), and the record's attributes except ``checksum`` itself."""
    h = hashlib.sha256()

    def plain(value):
        return value.item() if isinstance(value, np.generic) else value

    for name in sorted(map(str, ds.variables)):
        var = ds.variables[name]
        arr = np.asarray(var.values)
        text = arr.dtype.kind in "OUS"
        head = [name, list(map(str, var.dims)), list(arr.shape),
                "str" if text else arr.dtype.str.lstrip("<>|="),
                sorted((str(k), plain(v)) for k, v in var.attrs.items())]
        h.update(json.dumps(head, default=str).encode())
        if text:
            for item in arr.ravel().tolist():
                b = str(item).encode("utf-8", "surrogatepass")
                h.update(len(b).to_bytes(8, "little") + b)
        else:
            h.update(np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<")).tobytes())
    attrs = sorted((str(k), plain(v)) for k, v in ds.attrs.items() if k != "checksum")
    h.update(json.dumps(attrs, default=str).encode())
    return "sha256:" + h.hexdigest()


def build_record(*, key: str, scene: str, params: dict, result: dict) -> xr.Dataset:
    """The record of one task as a Dataset, its checksum attribute set.

    ``result``: ``{"outputs": {var: scalar | array}, "coords": {dim: 1-D array},
    "dims": {var: (dim, ...)}, "status": str, "message": str, "wall_time": s,
    "cpu_time": s, "started": iso time, "provenance": worker_provenance()}``; without
    ``provenance`` the task counts as computed by this process. ValueError when ``key`` is not
    the hash of ``scene`` and ``params``.
    """
    text = _keys.canonical_json(scene, key_params(params))
    if hashlib.sha256(text.encode("ascii")).hexdigest() != key:
        raise ValueError(f"record key {key[:12]} does not match its parameters")
    prov = result.get("provenance") or provenance.worker_provenance()
    coords = {}
    for dim, values in (result.get("coords") or {}).items():
        attrs = {"units": "s", "long_name": "time"} if dim == "time" else variable_attrs(dim)
        coords[dim] = xr.Variable((dim,), np.asarray(values), attrs)
    dims = result.get("dims") or {}
    data_vars = {}
    for var, value in (result.get("outputs") or {}).items():
        data_vars[var] = xr.Variable(tuple(dims.get(var, ())),
                                     np.asarray(value, dtype=np.float64), variable_attrs(var))
    cpu = result.get("cpu_time")
    if cpu is not None:
        data_vars["cpu_time"] = xr.Variable((), np.float64(cpu), variable_attrs("cpu_time"))
    data_vars["worker"] = xr.Variable((), f"{prov['host']}:{prov['pid']}",
                                      variable_attrs("worker"))
    ds = xr.Dataset(data_vars, coords=coords)  # built in one go: faster than __setitem__
    ds.attrs.update({
        "key": key, "scene": scene, "task_json": text,
        "status": str(result.get("status", "failed")),
        "message": str(result.get("message", "")),
        "wall_time": float(result.get("wall_time", np.nan)),
        "cpu_time": float(np.nan if cpu is None else cpu),
        "started": str(result.get("started", "")),
        "written": utc_now(),
        "record_format": RECORD_FORMAT,
        "schema_version": _keys.SCHEMA_VERSION,
        "physics_version": _keys.PHYSICS_VERSION,
        "worker_host": str(prov["host"]), "worker_pid": int(prov["pid"]),
        "electrostriction_version": str(prov["version"]),
        "code_revision": str(prov["code_revision"]),
        "code_commit": str(prov["code_commit"]),
        "code_dirty": int(bool(prov["code_dirty"])),
        "kernel_hash": str(prov["kernel_hash"]),
        "package_versions": json.dumps(prov["package_versions"], sort_keys=True),
    })
    ds.attrs["checksum"] = record_checksum(ds)
    return ds


def verify_record(key: str, source: Path | bytes) -> tuple[str, xr.Dataset | None, str]:
    """(state, dataset, reason) of the record of ``key`` (a file path, or the file's bytes):
    read, its key and checksum checked (module docstring)."""
    try:
        if isinstance(source, (bytes, bytearray, memoryview)):
            ds = open_bytes(source, **RAW)
        else:
            with xr.open_dataset(source, engine="netcdf4", cache=False, **RAW) as ds:
                ds = ds.load()
    except Exception as exc:  # truncated, garbage, half-written: never complete
        return "corrupt", None, f"unreadable ({type(exc).__name__})"
    text = str(ds.attrs.get("task_json", ""))
    if (ds.attrs.get("key") != key
            or hashlib.sha256(text.encode("ascii", "replace")).hexdigest() != key):
        return "corrupt", ds, "its stored key does not match its file name or parameters"
    stored = ds.attrs.get("checksum")
    if stored is None:
        return "unverified", ds, "written before records carried a checksum"
    if stored != record_checksum(ds):
        return "corrupt", ds, "checksum mismatch: its contents changed after it was written"
    return ("failed" if ds.attrs.get("status") == "failed" else "done"), ds, ""

