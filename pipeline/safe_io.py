"""Writes that never follow a planted link and never leave a half-written file.

Every file the pipeline writes (records, cubes, figures, the comparison table, the run log) goes
through these: the content is written to a new temporary file in the target's directory
(``O_CREAT | O_EXCL``, so an existing name or link is never opened) and renamed over the target
with ``os.replace``, which replaces a symlink itself rather than the file it points to. The run
log is appended with ``O_NOFOLLOW``.
"""
from __future__ import annotations

import contextlib
import os
import uuid
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_path", "append_line"]

TMP_SUFFIX = ".tmp"
"""Suffix of every temporary file (swept by the store's housekeeping)."""


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}{TMP_SUFFIX}")


@contextlib.contextmanager
def atomic_path(path):
    """Context manager yielding a fresh temporary path beside ``path``; on success the file
    written there replaces ``path`` atomically (fsynced first), on failure it is removed.

    For writers that want a file name (netCDF, matplotlib)."""
    path = Path(path)
    tmp = _tmp_name(path)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY | os.O_NOFOLLOW)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically without following a link at ``path``."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
    return path


def atomic_write_text(path, text: str) -> Path:
    """UTF-8 text version of :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def append_line(path, line: str) -> None:
    """Append one line (a newline is added) to ``path``, refusing to follow a link there
    (``OSError`` with errno ELOOP when ``path`` is a symlink)."""
    fd = os.open(Path(path), os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    with os.fdopen(fd, "a", encoding="utf-8") as fh:
        fh.write(line.rstrip("\n") + "\n")
