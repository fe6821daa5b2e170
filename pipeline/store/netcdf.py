"""netCDF files written atomically (:mod:`pipeline.store.safe_io`) with dask's synchronous
scheduler, so a distributed Client alive in this process does not put its cluster-wide lock
around a local file (91 ms instead of 5 ms per record when it did); every failure is a
StoreError naming the file and what to do."""
from __future__ import annotations

from pathlib import Path

import xarray as xr

from pipeline.errors import StoreError
from pipeline.store import safe_io

__all__ = ["write_netcdf", "write_advice", "open_bytes", "RAW"]

RAW = {"mask_and_scale": False, "decode_times": False, "decode_timedelta": False}
"""Decoding options of a verification: the values as stored (no fill masking, no time units
applied), so a checksum does not depend on how a version of xarray decodes them."""


def open_bytes(data: bytes, **decode) -> xr.Dataset:
    """The netCDF file held in ``data`` as a Dataset loaded in memory (the bytes that were
    hashed are the bytes that are decoded: no second read of a file that may change)."""
    import netCDF4
    nc = netCDF4.Dataset("in-memory.nc", mode="r", memory=bytes(data))
    try:
        with xr.open_dataset(xr.backends.NetCDF4DataStore(nc), **decode) as ds:
            return ds.load()
    finally:
        if nc.isopen():
            nc.close()


def write_advice(path) -> str:
    return (f"check that {Path(path).parent} is writable and its disk has free space, or "
            "choose another results directory (--results DIR / results=); every record "
            "written before is kept")


def write_netcdf(ds: xr.Dataset, path: Path, encoding: dict | None = None, *,
                 finish=None) -> None:
    """``ds`` to ``path`` atomically; any failure as StoreError naming the file.

    ``finish(tmp)``: called on the complete temporary file before it replaces ``path``."""
    import dask
    try:
        with dask.config.set(scheduler="synchronous"), safe_io.atomic_path(path) as tmp:
            ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=encoding)
            if finish is not None:
                finish(tmp)
    except (OSError, RuntimeError) as exc:  # netCDF4 says "NetCDF: HDF error" on a full disk
        reason = str(exc) or type(exc).__name__
        if "HDF error" in reason:
            reason += " (often a full disk)"
        if isinstance(exc, IsADirectoryError) or path.is_dir():
            raise StoreError(path, "a directory where a file belongs",
                             "remove or rename it, then rerun") from None
        raise StoreError(path, f"cannot write: {reason}", write_advice(path)) from None
