"""The results store: one netCDF record per task, cubes assembled from records, a run log.

Layout (under the results directory, see :func:`results_dir`)::

    tasks/<key>.nc     one record per finished task (shared by all campaigns)
    <name>.nc          the cube of campaign <name>, assembled from the records (pipeline.store.cube)
    runs.jsonl         append-only log of campaign runs (provenance)
    index.jsonl        what each record was when last checked (pipeline.store.index)
    figures/           made by pipeline.figures.make from the cubes only

Records (:mod:`pipeline.store.records`) are written by ONE process (the parent of the dask
run, as results arrive: concurrent netCDF writes fail, xarray issues 3781/6000), atomically and
never through a planted link (:mod:`pipeline.store.safe_io`, :mod:`pipeline.store.netcdf`): a
killed run leaves either the complete record or none.
"""
from __future__ import annotations

import errno
import hashlib
import json
import logging
import os
import tempfile
from pathlib import Path

import xarray as xr

from pipeline.errors import CubeUnreadable, StoreCorrupted, StoreError
from pipeline.store import provenance, safe_io
from pipeline.store.claims import CLAIM_TIMEOUT, LOCK_TIMEOUT, Claims, cube_lock
from pipeline.store.cubefile import read_cube_file, write_cube_file
from pipeline.store.index import INDEX_NAME, RecordIndex
from pipeline.store.netcdf import write_advice, write_netcdf
from pipeline.store.records import build_record, verify_record

log = logging.getLogger("pipeline.store")


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()

STORE_DIRS = {"tasks": "the directory of task records", "claims": "the directory of task "
              "claims", "locks": "the directory of locks", "figures": "the directory of figures"}
"""The directories of a store (a symbolic link in their place is refused)."""

ENV_RESULTS = "ELECTROSTRICTION_RESULTS"
"""Environment variable naming the results directory (``--results`` / ``results=`` override)."""


def results_dir(path: str | os.PathLike | None = None) -> Path:
    """The results directory: ``path`` if given, else $ELECTROSTRICTION_RESULTS, else
    ``results/`` in the current directory (never the package's own checkout)."""
    if path is not None:
        return Path(path)
    if os.environ.get(ENV_RESULTS):
        return Path(os.environ[ENV_RESULTS])
    return Path.cwd() / "results"



def _make_dir(d: Path) -> None:
    """Create directory ``d`` (and its parents); StoreError naming it and what to do if not."""
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StoreError(d, f"cannot create: {exc.strerror or exc}",
                         write_advice(d / "x")) from None

class Store:
    """The results directory: task records, their index, cubes and the run log."""

    def __init__(self, root: str | os.PathLike | None = None, *,
                 lock_timeout: float = LOCK_TIMEOUT):
        self.root = results_dir(root)
        self.lock_timeout = float(lock_timeout)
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
    def layout_problems(self, dirs=("tasks", "claims", "locks")) -> list[StoreError]:
        """Entries that stop the store from working: the results directory or ``tasks/``
        being something other than a directory, or a symbolic link where one of ``dirs`` of
        :data:`STORE_DIRS` belongs (nothing under results/ is followed; figures/ matters only
        to figures)."""
        out = []
        for d, what in ((self.root, "the results directory"),
                        (self.tasks_dir, "the directory of task records")):
            if d.exists() and not d.is_dir():
                out.append(StoreError(d, f"a file where {what} belongs",
                                      f"move it away (e.g. mv {d} {d}.bak), then rerun"))
                return out
        for name in dirs:
            d, what = self.root / name, STORE_DIRS[name]
            if d.is_symlink():
                out.append(StoreError(d, f"a symbolic link where {what} belongs: nothing under "
                                         "the results directory is followed, for reading or "
                                         "writing", f"replace it by a directory (e.g. rm {d}; "
                                         f"mkdir {d}), or give the real place as --results"))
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
            _make_dir(d)
        try:  # a name of its own: concurrent campaigns probe the same directory
            fd, probe = tempfile.mkstemp(dir=self.tasks_dir, prefix=".write-probe.")
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise StoreError(self.tasks_dir, f"cannot write: {exc.strerror or exc}",
                             write_advice(self.tasks_dir / "x")) from None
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
        ds = build_record(key=key, scene=scene, params=params, result=result)
        problems = self.layout_problems()
        if problems:
            raise problems[0]
        _make_dir(self.tasks_dir)
        path = self.record_path(key)
        # no fill value: NaN is stored as itself and read back bit for bit (the checksum)
        write_netcdf(ds, path, {v: {"_FillValue": None} for v in ds.variables
                                 if ds.variables[v].dtype.kind == "f"})
        state = "failed" if ds.attrs["status"] == "failed" else "done"
        st, data = safe_io.read_file(path)
        self.index.put(key, st, _digest(data), state=state, kernel_hash=ds.attrs["kernel_hash"])
        return path

    # --- reading -------------------------------------------------------------------------
    def load_record(self, key: str) -> tuple[str, xr.Dataset | None, str]:
        """(state, dataset, reason): the record of ``key`` read, verified and loaded in memory.

        ``state`` is one of :data:`RECORD_STATES`; ``dataset`` is None when missing or
        corrupt; ``reason`` says why a record is corrupt or unverified ("" otherwise)."""
        got = self._read(key)
        if isinstance(got[0], str):
            return got
        return self._verified(key, *got)

    def _tasks_linked(self) -> bool:
        return os.path.islink(self.tasks_dir)

    def _read(self, key: str):
        """(stat, bytes) of the record file of ``key``, or the (state, None, reason) of a file
        that is missing or not a regular file (a link is never read through, nor a linked
        tasks/ directory: its records count as missing, and a run refuses it)."""
        if self._tasks_linked():
            return "missing", None, ""
        try:
            return safe_io.read_file(os.path.join(self.tasks_dir, key + ".nc"))
        except (FileNotFoundError, NotADirectoryError):
            return "missing", None, ""
        except IsADirectoryError:
            return "corrupt", None, "a directory where a record belongs"
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                return "corrupt", None, "a symbolic link where a record belongs"
            return "corrupt", None, f"unreadable ({exc.strerror or exc})"
        except ValueError:
            return "corrupt", None, "not a regular file"

    def _verified(self, key: str, st, data: bytes) -> tuple[str, xr.Dataset | None, str]:
        state, ds, reason = self._verify(key, data)
        self.index.put(key, st, _digest(data), state=state,
                       kernel_hash=ds.attrs.get("kernel_hash", "") if ds is not None else "")
        return state, (ds if state != "corrupt" else None), reason

    @staticmethod
    def _verify(key: str, data: bytes) -> tuple[str, xr.Dataset | None, str]:
        return verify_record(key, data)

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
        code than this process runs. One read and SHA-256 of the file when the index holds an
        entry for these bytes (pipeline.store.index); otherwise the record is verified."""
        got = self._read(key)
        if isinstance(got[0], str):
            return got[0], False
        st, data = got
        entry = self.index.lookup(key, st, _digest(data))
        if entry is None:
            state, ds, _ = self._verified(key, st, data)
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
        """Write the cube atomically to ``<root>/<name>.nc`` with its checksum (set in
        ``cube.attrs`` too); StoreError when it cannot. Callers that assemble from records hold
        :meth:`cube_lock` around assembling and writing."""
        _make_dir(self.root)
        path = self.cube_path(name)
        cube.attrs["checksum"] = write_cube_file(cube, path)
        st, data = safe_io.read_file(path)
        self.index.put(f"cube:{name}", st, _digest(data), state="verified", kernel_hash="")
        return path

    def check_cube(self, name: str, *, decode: bool = False):
        """(state, dataset, reason) of the stored cube ``name`` (one of
        :data:`pipeline.store.cubefile.CUBE_STATES`), its checksum verified; ``dataset`` the
        cube as ``xarray.open_dataset`` decodes it when ``decode`` and the cube is verified (or
        foreign). The index remembers the SHA-256 of the bytes of a cube verified (or written)
        here: the same bytes are not verified again, and other bytes are named in ``reason``
        even when what a reader decodes verifies (bytes no reader decodes were changed)."""
        from pipeline.store.netcdf import open_bytes
        path = self.cube_path(name)
        try:
            st, data = safe_io.read_file(path)
        except (OSError, ValueError):
            st = data = None
        known = self.index.known(f"cube:{name}")
        if data is not None and self.index.lookup(f"cube:{name}", st, _digest(data)):
            return "verified", (open_bytes(data) if decode else None), ""
        state, raw, reason, data = read_cube_file(path)
        if state == "verified" and st is not None:
            if known:
                reason = ("its bytes are not those indexed when it was last written or "
                          "verified here, and its data verify (bytes no reader decodes "
                          "changed, or another writer's index line was lost)")
                log.info("%s: %s", path, reason)
            self.index.put(f"cube:{name}", st, _digest(data), state="verified", kernel_hash="")
        if state in ("verified", "foreign"):
            return state, (xr.decode_cf(raw) if decode else None), reason
        return state, None, reason

    def load_cube(self, name: str) -> xr.Dataset:
        """The stored cube ``<root>/<name>.nc`` loaded in memory, its checksum verified.

        FileNotFoundError when there is none; CubeUnreadable (the reason, and how to rebuild)
        when it fails its checksum, cannot be read or was written before cubes carried one
        (:func:`pipeline.api.load` rebuilds such a cube from its records instead)."""
        state, ds, reason = self.check_cube(name, decode=True)
        if state == "missing":
            raise FileNotFoundError(f"no cube {self.cube_path(name)}: run `python -m pipeline "
                                    f"campaign {name}.yaml` first")
        if state not in ("verified", "foreign"):
            raise CubeUnreadable(self.cube_path(name), reason)
        return ds

    def cube_names(self) -> list[str]:
        """Names of the cubes stored in the results directory (files and links ``*.nc``)."""
        try:
            return sorted(e.name[:-3] for e in os.scandir(self.root)
                          if e.name.endswith(".nc") and not e.name.startswith("."))
        except (FileNotFoundError, NotADirectoryError):
            return []

    # --- sharing the store ---------------------------------------------------------------
    def claims(self, *, run_id: str, campaign: str = "", timeout: float = CLAIM_TIMEOUT):
        """The task claims of run ``run_id`` (:class:`pipeline.store.claims.Claims`)."""
        return Claims(self.root, run_id=run_id, campaign=campaign, timeout=timeout,
                      lock_timeout=self.lock_timeout)

    def cube_lock(self, name: str):
        """Context manager: the lock of cube ``name`` (pipeline.store.claims)."""
        return cube_lock(self.root, name, self.lock_timeout)

    # --- run log -------------------------------------------------------------------------
    def append_run(self, entry: dict) -> None:
        """Append one JSON line to runs.jsonl (append-only provenance). A link there is never
        written through: it is replaced by a new run log (its target left as it was)."""
        line = json.dumps(entry, sort_keys=True, default=str)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            try:
                safe_io.append_line(self.run_log, line, fsync=True)
            except OSError as exc:
                if exc.errno != errno.ELOOP:
                    raise
                log.warning("%s was a symbolic link: replaced by a new run log (the file it "
                            "pointed to is left as it was)", self.run_log)
                safe_io.atomic_write_text(self.run_log, line + "\n")
        except OSError as exc:
            raise StoreError(self.run_log, f"cannot append: {exc.strerror or exc}",
                             write_advice(self.run_log)) from None

    def runs(self) -> list[dict]:
        """All entries of the run log (lines that are not UTF-8 JSON objects, e.g. one cut by
        a kill, are skipped; a link there is not read: no entries)."""
        out = []
        if self.run_log.is_symlink():
            return out
        for line in safe_io.read_lines(self.run_log):
            try:
                entry = json.loads(line)
            except ValueError:
                continue
            if isinstance(entry, dict):
                out.append(entry)
        return out
