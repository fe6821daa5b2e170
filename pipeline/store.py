"""The results store: one netCDF record per task, cubes assembled from records, a run log.

Layout (under the results directory, see :func:`results_dir`)::

    tasks/<key>.nc     one record per finished task (shared by all campaigns)
    <name>.nc          the cube of campaign <name>, assembled from the records
    runs.jsonl         append-only log of campaign runs (provenance)
    figures/           made by pipeline.figures from the cubes only

Records are written by ONE process (the parent of the dask run, as results arrive: concurrent
netCDF writes fail, xarray issues 3781/6000), atomically: the file is written to a temporary
name in the same directory, flushed, then ``os.replace``-d into place, so a killed run leaves
either the complete record or none. On load a record is re-checked (STYLE.md point 10): it must
open, its stored ``key`` must equal its file name and the SHA-256 of its stored canonical task
JSON; otherwise it is corrupt and treated as missing (recomputed), never as complete.

The cube (STYLE.md point 13) is built from the campaign's full grid and filled from the
records: a missing or failed task is NaN plus its ``status`` ("missing" / "failed") and
``message``.
"""
from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import xarray as xr

from kernel.constants import TASK_STATUSES as STATUSES

from . import keys as _keys
from .campaign import PARAMS, Campaign, key_params, project_root
from .errors import StoreCorrupted

ENV_RESULTS = "ELECTROSTRICTION_RESULTS"
"""Environment variable naming the results directory (used by tests; --results overrides)."""

# netCDF metadata of every data variable a scene may produce (SPEC "Results store schema").
VARIABLES = {
    "strain": ("1", "strain along the field, (L_z - L_z0)/L_z0"),
    "strain_err": ("1", "error estimate of the strain"),
    "U_el": ("J", "electrostatic energy per particle"),
    "P_z": ("Pa", "pressure tensor component zz"),
    "P_xy": ("Pa", "lateral pressure (P_xx + P_yy)/2"),
    "chi": ("N m-1", "spring constant"),
    "Y_MD": ("Pa", "modulus of the spring network (uniaxial, constant volume)"),
    "mu": ("C m", "dipole moment per particle (RMS)"),
    "force_rms_error": ("N", "RMS error of the dipolar forces"),
    "force_rms_error_est": ("N", "estimated RMS error of the dipolar forces (Wang-Holm)"),
    "energy_error": ("J", "error of the electrostatic energy per particle"),
    "wall_time": ("s", "wall-clock run time of the task"),
    "n_force_evals": ("1", "number of force evaluations"),
    "n_contacts": ("1", "pairs held by the repulsive core at the equilibrium"),
    "E_first_contact": ("V/m", "smallest field at which relaxation pulls a pair into the core "
                               "(NaN without contact)"),
    "strain_coefficient": ("m2 V-2", "linear-response strain coefficient Sigma/E^2"),
    "strain_coefficient_err": ("m2 V-2", "error estimate of the strain coefficient"),
    "strain_coefficient_frozen": ("m2 V-2", "frozen-structure part of Sigma/E^2 (dipolar "
                                            "stress of the start)"),
    "strain_coefficient_relaxation": ("m2 V-2", "relaxation part of Sigma/E^2 (dipolar forces "
                                                "moving the particles)"),
    "strain_frozen": ("1", "frozen-structure part of the linear-response strain"),
    "strain_frozen_err": ("1", "error estimate of the frozen-structure part"),
    "strain_relaxation": ("1", "relaxation part of the linear-response strain"),
    "strain_relaxation_err": ("1", "error estimate of the relaxation part"),
    "dP_dip": ("Pa", "dipolar P_z - P_xy of the starting structure"),
    "Y_relaxed": ("Pa", "relaxed modulus of the spring network (uniaxial, constant volume)"),
    "cg_iterations": ("1", "conjugate-gradient iterations of the linear-response solves"),
    "time_per_eval": ("s", "wall-clock time per force evaluation"),
    "alpha": ("m-1", "Ewald splitting parameter"),
    "r_cut": ("m", "Ewald real-space cutoff"),
    "k_max": ("1", "largest reciprocal-space index (max over axes)"),
    "mesh": ("1", "SPME mesh points per axis (max over axes)"),
    "order": ("1", "SPME B-spline interpolation order"),
    "strain_maxwell": ("1", "Maxwell strain of the composite (eqn 26 with eqns 30-31)"),
    "strain_theory": ("1", "closed-form electrostriction strain"),
    "N_actual": ("1", "number of particles simulated"),
    "L_z": ("m", "box length along the field"),
    "L_x": ("m", "box length along x, normal to the field"),
    "L_y": ("m", "box length along y, normal to the field"),
    "lateral_ratio": ("1", "lateral strain ratio L_x/L_y - 1 (orthorhombic relaxation; 0 when "
                           "tetragonal)"),
    "lateral_ratio_err": ("1", "error estimate of the lateral strain ratio"),
    "eps_eff": ("1", "effective permittivity of the composite (eqn 30)"),
    "Y_eff": ("Pa", "composite modulus (eqn 31)"),
    "r_p": ("m", "lattice constant"),
    "A": ("1", "stability coefficient of psi (eqn A4)"),
    "E_c": ("V m-1", "critical clamping field (eqn A5)"),
    "Gamma": ("1", "dipolar coupling parameter (eqn 22)"),
    "positions_start": ("m", "particle positions of the starting structure"),
    "positions_final": ("m", "particle positions at the result"),
    "box_start": ("m", "box edges of the starting structure"),
    "box_final": ("m", "box edges at the result"),
    "P_z_t": ("Pa", "pressure tensor zz vs time (block averages)"),
    "P_xy_t": ("Pa", "lateral pressure vs time (block averages)"),
    "strain_t": ("1", "strain vs time"),
    "cycle_time": ("s", "simulation time at the end of each protocol cycle"),
    "cycle_strain": ("1", "strain during each protocol cycle"),
    "cycle_dP": ("Pa", "mean P_z - P_xy gathered in each protocol cycle"),
    "atom": ("1", "particle index"),
    "xyz": ("1", "Cartesian component"),
    "cycle": ("1", "protocol cycle (Appendix B)"),
}


def describe_variable(name: str) -> tuple[str, str]:
    """(units, long_name) of a data variable; unknown names get units '1' and their name."""
    return VARIABLES.get(name, ("1", name.replace("_", " ")))


# --- where things live ---------------------------------------------------------------------

def results_dir(path: str | os.PathLike | None = None) -> Path:
    """The results directory: ``path`` if given, else $ELECTROSTRICTION_RESULTS, else
    ``<project root>/results`` (the directory with pyproject.toml and campaigns/ above the
    current directory), else ``./results``."""
    if path is not None:
        return Path(path)
    if os.environ.get(ENV_RESULTS):
        return Path(os.environ[ENV_RESULTS])
    root = project_root()
    return (root / "results") if root is not None else Path("results")


# --- provenance ------------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def code_revision() -> dict:
    """{'revision': git describe, 'commit': full hash, 'dirty': bool} of this checkout."""
    here = Path(__file__).resolve().parent.parent
    out = {"revision": "unknown", "commit": "unknown", "dirty": False}

    def git(*args):
        return subprocess.run(["git", *args], cwd=here, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
    try:
        out["commit"] = git("rev-parse", "HEAD")
        out["revision"] = git("describe", "--always", "--dirty", "--tags")
        out["dirty"] = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        pass
    return out


@functools.lru_cache(maxsize=1)
def kernel_hash() -> str:
    """SHA-256 (first 16 hex digits) of the kernel's source files: stored in every record so a
    record computed by other kernel code is reported as stale, never silently reused unnoticed
    (the task key deliberately excludes code: see pipeline.keys)."""
    import kernel
    h = hashlib.sha256()
    for path in sorted(Path(kernel.__file__).resolve().parent.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def package_versions() -> dict:
    """Versions of Python and the packages the results depend on."""
    from importlib import metadata
    v = {"python": sys.version.split()[0]}
    for dist in ("electrostriction", "numpy", "numba", "scipy", "xarray", "netCDF4", "dask",
                 "distributed", "PyYAML"):
        try:
            v[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            v[dist] = "not installed"
    return v


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _attr_value(value):
    """A parameter value as a netCDF attribute (no bool or None in netCDF)."""
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if value is None:
        return "null"
    return value


# --- records ---------------------------------------------------------------------------------

class Store:
    """The results directory: task records, cubes and the run log."""

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = results_dir(root)
        self.tasks_dir = self.root / "tasks"

    # paths
    def record_path(self, key: str) -> Path:
        return self.tasks_dir / f"{key}.nc"

    def cube_path(self, name: str) -> Path:
        return self.root / f"{name}.nc"

    @property
    def run_log(self) -> Path:
        return self.root / "runs.jsonl"

    # writing
    def write_record(self, *, key: str, scene: str, params: dict, result: dict) -> Path:
        """Write one task's record atomically; returns its path.

        ``result``: ``{"outputs": {var: scalar | 1-D array}, "coords": {dim: 1-D array},
        "dims": {var: (dim,)}, "status": str, "message": str, "wall_time": float,
        "started": iso time}``.
        """
        text = _keys.canonical_json(scene, key_params(params))
        if hashlib.sha256(text.encode("ascii")).hexdigest() != key:
            raise ValueError(f"record key {key[:12]} does not match its parameters")
        # built in one go (Dataset.__setitem__ merges one variable at a time: slower)
        coords = {}
        for dim, values in (result.get("coords") or {}).items():
            units, long_name = describe_variable(dim) if dim != "time" else ("s", "time")
            coords[dim] = xr.Variable((dim,), np.asarray(values),
                                      {"units": units, "long_name": long_name})
        dims = result.get("dims") or {}
        data_vars = {}
        for var, value in (result.get("outputs") or {}).items():
            units, long_name = describe_variable(var)
            data_vars[var] = xr.Variable(tuple(dims.get(var, ())),
                                         np.asarray(value, dtype=np.float64),
                                         {"units": units, "long_name": long_name})
        ds = xr.Dataset(data_vars, coords=coords)
        ds.attrs.update({
            "key": key, "scene": scene, "task_json": text,
            "status": str(result.get("status", "failed")),
            "message": str(result.get("message", "")),
            "wall_time": float(result.get("wall_time", np.nan)),
            "started": str(result.get("started", "")),
            "written": utc_now(),
            "schema_version": _keys.SCHEMA_VERSION,
            "physics_version": _keys.PHYSICS_VERSION,
            "code_revision": code_revision()["revision"],
            "code_commit": code_revision()["commit"],
            "code_dirty": int(code_revision()["dirty"]),
            "kernel_hash": kernel_hash(),
            "package_versions": json.dumps(package_versions(), sort_keys=True),
        })
        self.tasks_dir.mkdir(parents=True, exist_ok=True)
        final = self.record_path(key)
        tmp = self.tasks_dir / f".{key}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
        try:
            ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4")
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, final)
        finally:
            if tmp.exists():
                tmp.unlink()
        return final

    # reading
    def read_record(self, key: str) -> xr.Dataset | None:
        """The record of ``key`` loaded in memory, or None if absent.

        Raises StoreCorrupted when the file exists but cannot be trusted.
        """
        path = self.record_path(key)
        if not path.exists():
            return None
        try:
            with xr.open_dataset(path, engine="netcdf4", cache=False) as ds:
                ds = ds.load()
        except Exception as exc:  # truncated, garbage, half-written: never complete
            raise StoreCorrupted([key], f"unreadable record ({type(exc).__name__})") from exc
        stored = ds.attrs.get("key")
        text = ds.attrs.get("task_json", "")
        if stored != key or hashlib.sha256(str(text).encode("ascii", "replace")).hexdigest() != key:
            raise StoreCorrupted([key], "record whose stored key does not match")
        return ds

    def state(self, key: str) -> str:
        """'done' (valid record, not failed), 'failed', 'corrupt' or 'missing'."""
        return self.inspect(key)[0]

    def inspect(self, key: str) -> tuple[str, bool]:
        """(state, stale): stale when a valid record was computed by other kernel code."""
        try:
            ds = self.read_record(key)
        except StoreCorrupted:
            return "corrupt", False
        if ds is None:
            return "missing", False
        stale = ds.attrs.get("kernel_hash") != kernel_hash()
        return ("failed" if ds.attrs.get("status") == "failed" else "done"), stale

    # cube
    def assemble(self, campaign: Campaign, tasks, *, scene_outputs=()) -> xr.Dataset:
        """The campaign's cube from its records (full grid; missing/failed are NaN + status)."""
        dims = campaign.dims
        shape = campaign.shape
        records = {}
        for t in tasks:
            try:
                ds = self.read_record(t.key)
            except StoreCorrupted:
                ds = None
            records[t.key] = ds
        # variables: those the scene declares plus any found in records; extra dims from records
        var_dims: dict[str, tuple] = {v: () for v in scene_outputs}
        extra_coords: dict[str, list] = {}
        for ds in records.values():
            if ds is None:
                continue
            for v in ds.data_vars:
                var_dims[v] = tuple(ds[v].dims)
            for d in ds.coords:
                extra_coords.setdefault(d, [])
                extra_coords[d].append(ds[d].values)
        union = {}
        for d, arrays in extra_coords.items():
            first = arrays[0]
            if all(a.shape == first.shape and np.array_equal(a, first) for a in arrays):
                union[d] = first
            else:
                union[d] = np.unique(np.concatenate(arrays))
        n = len(tasks)
        n_stale = sum(1 for ds in records.values()
                      if ds is not None and ds.attrs.get("kernel_hash") != kernel_hash())
        status = np.full(shape, "missing", dtype=object)
        message = np.full(shape, "", dtype=object)
        keys = np.full(shape, "", dtype=object)
        data = {v: np.full(shape + tuple(len(union[d]) for d in vd), np.nan)
                for v, vd in var_dims.items()}
        for t in tasks:
            keys[t.index] = t.key
            ds = records[t.key]
            if ds is None:
                state_path = self.record_path(t.key)
                if state_path.exists():  # corrupt: not a result; the next run recomputes it
                    message[t.index] = "corrupt record (will be recomputed)"
                continue
            status[t.index] = ds.attrs.get("status", "failed")
            message[t.index] = ds.attrs.get("message", "")
            for v, vd in var_dims.items():
                if v not in ds:
                    continue
                da = ds[v]
                if vd:
                    da = da.reindex({d: union[d] for d in vd})
                data[v][t.index] = da.values
        cube = xr.Dataset()
        for name, values in campaign.axes.items():
            spec = PARAMS.get(name)
            units, long_name = (spec.units, spec.long_name) if spec else ("1", name)
            if name == "seed" and name not in PARAMS:
                units, long_name = "1", "random seed of the structure"
            vals = np.asarray([int(v) if isinstance(v, bool) else v for v in values])
            if vals.dtype.kind in "U":
                vals = vals.astype(object)
            cube.coords[name] = xr.Variable((name,), vals, {"units": units,
                                                           "long_name": long_name})
        for d, values in union.items():
            units, long_name = ("s", "time") if d == "time" else describe_variable(d)
            cube.coords[d] = xr.Variable((d,), values, {"units": units, "long_name": long_name})
        for v, vd in var_dims.items():
            units, long_name = describe_variable(v)
            cube[v] = xr.Variable(dims + vd, data[v], {"units": units, "long_name": long_name})
        cube["status"] = xr.Variable(dims, status, {
            "units": "1", "long_name": "task status",
            "flag_values": " ".join(STATUSES + ("missing",))})
        cube["message"] = xr.Variable(dims, message, {"units": "1",
                                                      "long_name": "task message"})
        cube["task_key"] = xr.Variable(dims, keys, {"units": "1",
                                                    "long_name": "task record key (SHA-256)"})
        counts = {s: int(np.sum(status == s)) for s in set(status.ravel().tolist())}
        rev = code_revision()
        cube.attrs.update({
            "title": campaign.description or campaign.name,
            "campaign": campaign.name, "scene": campaign.scene,
            "campaign_source": str(campaign.source), "campaign_text": campaign.text,
            "n_tasks": n, "status_counts": json.dumps(counts, sort_keys=True),
            "kernel_hash": kernel_hash(), "n_stale_records": n_stale,
            "code_revision": rev["revision"], "code_commit": rev["commit"],
            "code_dirty": int(rev["dirty"]),
            "package_versions": json.dumps(package_versions(), sort_keys=True),
            "schema_version": _keys.SCHEMA_VERSION, "physics_version": _keys.PHYSICS_VERSION,
            "created": utc_now(),
        })
        for pname, value in campaign.fixed.items():
            cube.attrs[pname] = _attr_value(value)
        return cube

    def write_cube(self, name: str, cube: xr.Dataset) -> Path:
        """Write the cube atomically to ``<root>/<name>.nc``."""
        self.root.mkdir(parents=True, exist_ok=True)
        final = self.cube_path(name)
        tmp = self.root / f".{name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
        try:
            cube.to_netcdf(tmp, engine="netcdf4", format="NETCDF4")
            os.replace(tmp, final)
        finally:
            if tmp.exists():
                tmp.unlink()
        return final

    def load_cube(self, name: str) -> xr.Dataset:
        """The stored cube ``<root>/<name>.nc`` loaded in memory."""
        path = self.cube_path(name)
        if not path.exists():
            raise FileNotFoundError(f"no cube {path}: run `python -m pipeline campaign "
                                    f"{name}.yaml` first")
        with xr.open_dataset(path, engine="netcdf4", cache=False) as ds:
            return ds.load()

    # run log
    def append_run(self, entry: dict) -> None:
        """Append one JSON line to runs.jsonl (append-only provenance)."""
        self.root.mkdir(parents=True, exist_ok=True)
        line = json.dumps(entry, sort_keys=True, default=str)
        with open(self.run_log, "a") as fh:
            fh.write(line + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def runs(self) -> list[dict]:
        """All entries of the run log (unparseable lines, e.g. from a kill, are skipped)."""
        if not self.run_log.exists():
            return []
        out = []
        for line in self.run_log.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
        return out
