"""Where a result came from: code version, kernel source hash, package versions, host, time.

A record stores the provenance of the process that COMPUTED it (the dask worker: see
:func:`worker_provenance`), not of the parent that wrote it, so a mixed cluster shows up.
Versions come from the installed package metadata (``importlib.metadata``), so an install
without git still says which release it runs; a git checkout adds ``git describe``.
"""
from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import os
import socket
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from pipeline import __version__

DISTRIBUTIONS = ("electrostriction", "numpy", "numba", "scipy", "xarray", "netCDF4", "dask",
                 "distributed", "PyYAML")
"""Packages whose versions the results depend on (recorded in every record and cube)."""


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


@functools.lru_cache(maxsize=1)
def code_revision() -> dict:
    """{'revision', 'commit', 'dirty', 'version'} of the running code.

    ``version`` is the installed package version (:data:`pipeline.__version__`); ``revision``
    is ``git describe`` when the package is imported from a git checkout, else
    ``electrostriction <version>``; ``commit`` the full hash or ``"unknown"``.
    """
    here = Path(__file__).resolve().parents[2]  # the checkout: pipeline/store/provenance.py
    out = {"revision": f"electrostriction {__version__}", "commit": "unknown", "dirty": False,
           "version": __version__}
    if not (here / ".git").exists():
        return out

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
    (the task key deliberately excludes code: see pipeline.campaign.keys)."""
    import kernel
    h = hashlib.sha256()
    root = Path(kernel.__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def package_versions() -> dict:
    """Versions of Python and the packages the results depend on (installed metadata)."""
    v = {"python": sys.version.split()[0]}
    for dist in DISTRIBUTIONS:
        try:
            v[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            v[dist] = "not installed"
    return v


def worker_provenance() -> dict:
    """The provenance of THIS process (run on each dask worker): host, pid, kernel hash, code
    revision and package versions."""
    rev = code_revision()
    return {"host": socket.gethostname(), "pid": os.getpid(), "kernel_hash": kernel_hash(),
            "version": rev["version"], "code_revision": rev["revision"],
            "code_commit": rev["commit"], "code_dirty": rev["dirty"],
            "package_versions": package_versions()}
