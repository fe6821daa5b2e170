"""netCDF files written atomically (:mod:`pipeline.store.safe_io`) with dask's synchronous
scheduler, so a distributed Client alive in this process does not put its cluster-wide lock
around a local file (91 ms instead of 5 ms per record when it did); every failure is a
StoreError naming the file and what to do."""
from __future__ import annotations

from pathlib import Path

import xarray as xr

from pipeline.errors import StoreError
from pipeline.store import safe_io

__all__ = ["write_netcdf", "write_advice"]


def write_advice(path) -> str:
    return (f"check that {Path(path).parent} is writable and its disk has free space, or "
            "choose another results directory (--results DIR / results=); every record "
            "written before is kept")


def write_netcdf(ds: xr.Dataset, path: Path, encoding: dict | None = None) -> None:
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
        raise StoreError(path, f"cannot write: {reason}", write_advice(path)) from None
