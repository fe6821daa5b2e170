"""Cube files ``results/<name>.nc``: written with a checksum of their data, verified on read.

A cube's ``checksum`` attribute is :func:`pipeline.store.records.record_checksum` of the file
as stored (every variable's name, dims, shape, dtype, attributes and bytes, and every global
attribute but ``checksum``), computed by reading the temporary file back raw
(:data:`pipeline.store.netcdf.RAW`: no fill masking, no time decoding, so the sum does not
depend on how an xarray version decodes) and added to that file before it replaces the cube.
A reader verifies the same sum on the bytes it decodes (one read: the netCDF is opened from
memory), so a changed value, attribute or coordinate, or a file that no longer parses, is
caught; bytes that no reader decodes (free space inside the HDF5 file) change nothing a reader
gets. A cube is ``verified``, ``corrupt`` (the reason says what: also a cube whose
``cube_format`` says it has a checksum but has none), ``unverified`` (a cube of an older
version: ``schema_version`` but no checksum), ``foreign`` (a netCDF file the pipeline did not
write: none of these attributes; used as it is, with a warning) or ``missing``. One flipped
byte cannot make a cube look unverified or foreign: it would have to remove two attributes.
"""
from __future__ import annotations

import errno
from pathlib import Path

import xarray as xr

from pipeline.store import safe_io
from pipeline.store.netcdf import RAW, open_bytes, write_netcdf
from pipeline.store.records import record_checksum

__all__ = ["CUBE_STATES", "write_cube_file", "read_cube_file"]

CUBE_STATES = ("verified", "corrupt", "unverified", "foreign", "missing")

CUBE_FORMAT = 2
"""Layout version of a cube: 2 adds ``checksum`` (``cube_format`` itself is in the sum)."""


def _add_checksum(tmp: Path) -> str:
    import netCDF4
    raw = open_bytes(Path(tmp).read_bytes(), **RAW)
    checksum = record_checksum(raw)
    with netCDF4.Dataset(tmp, mode="a") as nc:
        nc.setncattr("checksum", checksum)
    return checksum


def write_cube_file(cube: xr.Dataset, path: Path) -> str:
    """Write ``cube`` to ``path`` atomically with its checksum; returns the checksum."""
    out = {}

    def finish(tmp):
        out["checksum"] = _add_checksum(tmp)
    write_netcdf(cube, path, finish=finish)
    return out["checksum"]


def read_cube_file(path: Path) -> tuple[str, xr.Dataset | None, str, bytes | None]:
    """(state, raw dataset, reason, bytes) of the cube file ``path`` (never through a link).

    ``raw``: the dataset as stored (decode it with ``xarray.decode_cf`` for what
    ``xarray.open_dataset`` gives); None when missing or unreadable."""
    try:
        _, data = safe_io.read_file(path)
    except (FileNotFoundError, NotADirectoryError):
        return "missing", None, "", None
    except IsADirectoryError:
        return "corrupt", None, "a directory where a cube belongs", None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "corrupt", None, "a symbolic link where a cube belongs", None
        return "corrupt", None, f"unreadable ({exc.strerror or exc})", None
    except ValueError:
        return "corrupt", None, "not a regular file", None
    try:
        raw = open_bytes(data, **RAW)
    except Exception as exc:  # noqa: BLE001 - HDF5/netCDF raise many types for a bad file
        return "corrupt", None, f"not a readable netCDF file ({type(exc).__name__})", data
    stored = raw.attrs.get("checksum")
    if stored is None:
        if "cube_format" in raw.attrs:
            return "corrupt", raw, "its checksum attribute is missing", data
        if "schema_version" in raw.attrs:
            return "unverified", raw, "written before cubes carried a checksum", data
        return "foreign", raw, "not written by the pipeline (no checksum)", data
    if str(stored) != record_checksum(raw):
        return "corrupt", raw, "checksum mismatch: its contents changed after it was written", data
    return "verified", raw, "", data
