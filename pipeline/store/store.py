"""The results store: one netCDF record per task, cubes assembled from records, a run log.

Layout (under the results directory, see :func:`results_dir`)::

    tasks/<key>.nc     one record per finished task (shared by all campaigns)
    <name>.nc          the cube of campaign <name>, assembled from the records (pipeline.store.cube)
    runs.jsonl         append-only log of campaign runs (provenance)
    index.jsonl        what each record was when last checked (pipeline.store.index)
    figures/           made by pipeline.figures.make from the cubes only

Records are written by ONE process (the parent of the dask run, as results arrive: concurrent
netCDF writes fail, xarray issues 3781/6000), atomically and never through a planted link
(:mod:`pipeline.store.safe_io`): a killed run leaves either the complete record or none. The write
uses dask's synchronous scheduler, so a distributed Client alive in this process does not put
its cluster-wide lock around a local file (91 ms instead of 5 ms per record when it did).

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

import errno
import hashlib
import json
import logging
import os
import stat
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from pipeline.campaign import keys as _keys
from pipeline.store import safe_io
from pipeline.campaign.keys import key_params
from pipeline.errors import StoreCorrupted, StoreError
from pipeline.store import provenance
from pipeline.store.provenance import code_revision, package_versions, utc_now  # noqa: F401 (re-exported)
from pipeline.store.index import INDEX_NAME, RecordIndex
from pipeline.store.variables import VARIABLES, variable_attrs  # noqa: F401 (VARIABLES re-exported)

log = logging.getLogger(__name__)

ENV_RESULTS = "ELECTROSTRICTION_RESULTS"
"""Environment variable naming the results directory (``--results`` / ``results=`` override)."""

RECORD_FORMAT = 2
"""Layout version of a record: 2 adds ``checksum``, ``cpu_time``, ``worker`` and the worker's
provenance; records without a checksum (format 1) are ``unverified``."""

RECORD_STATES = ("done", "failed", "missing", "corrupt", "unverified")
"""What a task's record can be: ``done`` (verified, not failed), ``failed`` (verified, its task
failed: recomputed by the next run), ``missing``, ``corrupt`` (unreadable, mismatched or
altered), ``unverified`` (written before records carried a checksum)."""

def results_dir(path: str | os.PathLike | None = None) -> Path:
    """The results directory: ``path`` if given, else $ELECTROSTRICTION_RESULTS, else
    ``results/`` in the current directory (never the package's own checkout)."""
    if path is not None:
        return Path(path)
    if os.environ.get(ENV_RESULTS):
        return Path(os.environ[ENV_RESULTS])
    return Path.cwd() / "results"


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


def _write_advice(path) -> str:
    return (f"check that {Path(path).parent} is writable and its disk has free space, or "
            "choose another results directory (--results DIR / results=); every record "
            "written before is kept")


def _write_netcdf(ds: xr.Dataset, path: Path, encoding: dict | None = None) -> None:
    """``ds`` to ``path`` atomically; any failure as StoreError naming the file."""
    import dask
    try:
        with dask.config.set(scheduler="synchronous"), safe_io.atomic_path(path) as tmp:
            ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=encoding)
    except (OSError, RuntimeError) as exc:  # netCDF4 says "NetCDF: HDF error" on a full disk
        reason = str(exc) or type(exc).__name__
        if "HDF error" in reason:
            reason += " (often a full disk)"
        if isinstance(exc, IsADirectoryError) or path.is_dir():
            raise StoreError(path, "a directory where a file belongs",
                             "remove or rename it, then rerun") from None
        raise StoreError(path, f"cannot write: {reason}", _write_advice(path)) from None


class Store:
    """The results directory: task records, their index, cubes and the run log."""

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = results_dir(root)
        self.tasks_dir = self.root / "tasks"
        self.index = RecordIndex(self.root / INDEX_NAME)

    # --- paths ---------------------------------------------------------------------------
    def record_path(self, key: str) -> Path:
        return self.tasks_dir / f"{key}.nc"

    def cube_path(self, name: str) -> Path:
        return self.root / f"{name}.nc"

    @property
    def run_log(self) -> Path:
        return self.root / "runs.jsonl"

    # --- layout and housekeeping ---------------------------------------------------------
    def layout_problems(self) -> list[StoreError]:
        """Entries that stop the store from working: the results directory or ``tasks/``
        being something other than a directory."""
        out = []
        for d, what in ((self.root, "the results directory"),
                        (self.tasks_dir, "the directory of task records")):
            if d.exists() and not d.is_dir():
                out.append(StoreError(d, f"a file where {what} belongs",
                                      f"move it away (e.g. mv {d} {d}.bak), then rerun"))
                break
        return out

    def prepare(self, keys=()) -> None:
        """Before a run writes: the layout is sound, the directories exist and are writable,
        no record path of ``keys`` is blocked by a directory, and temporary files that killed
        writers left behind are removed (:func:`pipeline.store.safe_io.sweep_stale_tmp`).

        Raises StoreError naming the path and what to do; nothing has been computed then."""
        problems = self.layout_problems()
        if problems:
            raise problems[0]
        for d in (self.root, self.tasks_dir):
            try:
                d.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(d, f"cannot create: {exc.strerror or exc}",
                                 _write_advice(d / "x")) from None
        try:  # a name of its own: concurrent campaigns probe the same directory
            fd, probe = tempfile.mkstemp(dir=self.tasks_dir, prefix=".write-probe.")
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise StoreError(self.tasks_dir, f"cannot write: {exc.strerror or exc}",
                             _write_advice(self.tasks_dir / "x")) from None
        for key in keys:
            path = self.record_path(key)
            if path.is_dir() and not path.is_symlink():
                raise StoreError(path, "a directory where the record of a task belongs",
                                 "remove or rename it, then rerun")
        swept = safe_io.sweep_stale_tmp(self.root) + safe_io.sweep_stale_tmp(self.tasks_dir)
        if swept:
            log.info("removed %d temporary file(s) left by killed writers in %s",
                     len(swept), self.root)

    # --- writing -------------------------------------------------------------------------
    def write_record(self, *, key: str, scene: str, params: dict, result: dict) -> Path:
        """Write one task's record atomically; returns its path.

        ``result``: ``{"outputs": {var: scalar | array}, "coords": {dim: 1-D array},
        "dims": {var: (dim, ...)}, "status": str, "message": str, "wall_time": s,
        "cpu_time": s, "started": iso time, "provenance": worker_provenance()}``; without
        ``provenance`` the task counts as computed by this process.
        Raises StoreError (nothing written) when the file cannot be written.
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
        problems = self.layout_problems()
        if problems:
            raise problems[0]
        try:
            self.tasks_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(self.tasks_dir, f"cannot create: {exc.strerror or exc}",
                             _write_advice(self.tasks_dir / "x")) from None
        path = self.record_path(key)
        # no fill value: NaN is stored as itself and read back bit for bit (the checksum)
        _write_netcdf(ds, path, {v: {"_FillValue": None} for v in ds.variables
                                 if ds.variables[v].dtype.kind == "f"})
        state = "failed" if ds.attrs["status"] == "failed" else "done"
        self.index.put(key, os.lstat(path), state=state, kernel_hash=ds.attrs["kernel_hash"])
        return path

    # --- reading -------------------------------------------------------------------------
    def load_record(self, key: str) -> tuple[str, xr.Dataset | None, str]:
        """(state, dataset, reason): the record of ``key`` read, verified and loaded in memory.

        ``state`` is one of :data:`RECORD_STATES`; ``dataset`` is None when missing or
        corrupt; ``reason`` says why a record is corrupt or unverified ("" otherwise)."""
        path = self.record_path(key)
        try:
            st = os.lstat(path)
        except (FileNotFoundError, NotADirectoryError):
            return "missing", None, ""
        if stat.S_ISLNK(st.st_mode):
            return "corrupt", None, "a symbolic link where a record belongs"
        if stat.S_ISDIR(st.st_mode):
            return "corrupt", None, "a directory where a record belongs"
        if not stat.S_ISREG(st.st_mode):
            return "corrupt", None, "not a regular file"
        state, ds, reason = self._verify(key, path)
        self.index.put(key, st, state=state,
                       kernel_hash=ds.attrs.get("kernel_hash", "") if ds is not None else "")
        return state, (ds if state != "corrupt" else None), reason

    @staticmethod
    def _verify(key: str, path: Path) -> tuple[str, xr.Dataset | None, str]:
        try:
            with xr.open_dataset(path, engine="netcdf4", cache=False, mask_and_scale=False,
                                 decode_times=False, decode_timedelta=False) as ds:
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

    def read_record(self, key: str) -> xr.Dataset | None:
        """The record of ``key`` loaded in memory, or None if absent.

        Raises StoreCorrupted when the file exists but cannot be trusted."""
        state, ds, reason = self.load_record(key)
        if state == "corrupt":
            raise StoreCorrupted([key], f"corrupt record: {reason}")
        return ds

    def state(self, key: str) -> str:
        """One of :data:`RECORD_STATES` (from the index when it still describes the file)."""
        return self.inspect(key)[0]

    def inspect(self, key: str) -> tuple[str, bool]:
        """(state, stale): stale when a done or failed record was computed by other kernel
        code than this process runs. One ``stat`` when the index describes the file."""
        try:  # os.path: Path objects cost more than the stat itself here
            st = os.lstat(os.path.join(self.tasks_dir, key + ".nc"))
        except (FileNotFoundError, NotADirectoryError):
            return "missing", False
        entry = self.index.lookup(key, st) if stat.S_ISREG(st.st_mode) else None
        if entry is None:
            state, ds, _ = self.load_record(key)
            record_hash = ds.attrs.get("kernel_hash") if ds is not None else None
        else:
            state, record_hash = entry["state"], entry["kernel_hash"]
        return state, (state in ("done", "failed") and record_hash != provenance.kernel_hash())

    # --- cubes ---------------------------------------------------------------------------
    def assemble(self, campaign, tasks, *, scene_outputs=(), records=None) -> xr.Dataset:
        """The campaign's cube (pipeline.store.cube.assemble) from its records; ``records`` maps
        keys to :meth:`load_record` results already at hand (the others are read now)."""
        from pipeline.store.cube import assemble
        loaded = dict(records or {})
        for t in tasks:
            if t.key not in loaded:
                loaded[t.key] = self.load_record(t.key)
        return assemble(campaign, tasks, loaded, scene_outputs=scene_outputs)

    def write_cube(self, name: str, cube: xr.Dataset) -> Path:
        """Write the cube atomically to ``<root>/<name>.nc`` (StoreError when it cannot)."""
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(self.root, f"cannot create: {exc.strerror or exc}",
                             _write_advice(self.root / "x")) from None
        path = self.cube_path(name)
        _write_netcdf(cube, path)
        return path

    def load_cube(self, name: str) -> xr.Dataset:
        """The stored cube ``<root>/<name>.nc`` loaded in memory.

        FileNotFoundError when there is none; StoreError when it cannot be read."""
        path = self.cube_path(name)
        if not path.exists():
            raise FileNotFoundError(f"no cube {path}: run `python -m pipeline campaign "
                                    f"{name}.yaml` first")
        try:
            with xr.open_dataset(path, engine="netcdf4", cache=False) as ds:
                return ds.load()
        except Exception as exc:
            raise StoreError(path, f"not a readable cube ({type(exc).__name__}: {exc})",
                             f"rerun `python -m pipeline campaign {name}.yaml` to rebuild it "
                             "from the task records") from None

    # --- run log -------------------------------------------------------------------------
    def append_run(self, entry: dict) -> None:
        """Append one JSON line to runs.jsonl (append-only provenance; never through a link)."""
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            safe_io.append_line(self.run_log, json.dumps(entry, sort_keys=True, default=str),
                                fsync=True)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise StoreError(self.run_log, "a symbolic link: the run log is never "
                                 "written through one", "remove the link, then rerun") from None
            raise StoreError(self.run_log, f"cannot append: {exc.strerror or exc}",
                             _write_advice(self.run_log)) from None

    def runs(self) -> list[dict]:
        """All entries of the run log (lines that are not UTF-8 JSON objects, e.g. one cut by
        a kill, are skipped)."""
        out = []
        for line in safe_io.read_lines(self.run_log):
            try:
                entry = json.loads(line)
            except ValueError:
                continue
            if isinstance(entry, dict):
                out.append(entry)
        return out
