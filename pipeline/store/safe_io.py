"""Writes that never follow a planted link and never leave a half-written file.

Every file the pipeline writes (records, cubes, figures, the comparison table, the run log) goes
through these: the content is written to a new temporary file in the target's directory
(``O_CREAT | O_EXCL``, so an existing name or link is never opened) and renamed over the target
with ``os.replace``, which replaces a symlink itself rather than the file it points to. The run
log is appended with ``O_NOFOLLOW``.

Temporary files are named ``.<target>.<machine>-<pid>.<8 hex>.tmp`` (``machine``:
:func:`pipeline.store.machine.machine_tag`); :func:`sweep_stale_tmp` removes those a killed
writer left behind (never a live writer's: see its rules).
"""
from __future__ import annotations

import contextlib
import os
import re
import stat
import time
import uuid
from pathlib import Path

from pipeline.store.machine import is_dead_here, machine_tag, pid_running

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_path", "append_line",
           "read_lines", "read_file", "sweep_stale_tmp"]

TMP_SUFFIX = ".tmp"
"""Suffix of every temporary file (swept by the store's housekeeping)."""


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{machine_tag()}-{os.getpid()}.{uuid.uuid4().hex[:8]}"
                          f"{TMP_SUFFIX}")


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


def append_line(path, line: str, *, fsync: bool = False) -> None:
    """Append one line (a newline is added) to ``path``, refusing to follow a link there
    (``OSError`` with errno ELOOP when ``path`` is a symlink). The line goes out in one
    ``write`` (O_APPEND), so concurrent appenders do not interleave within a line."""
    data = (line.rstrip("\n") + "\n").encode("utf-8")
    fd = os.open(Path(path), os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    try:
        os.write(fd, data)
        if fsync:
            os.fsync(fd)
    finally:
        os.close(fd)


def read_file(path) -> tuple[os.stat_result, bytes]:
    """(stat, bytes) of the regular file ``path``, read through one descriptor opened without
    following a link (OSError ELOOP for a link; IsADirectoryError or ValueError for anything
    but a regular file); the stat is the descriptor's, so it describes the bytes returned."""
    fd = os.open(Path(path), os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_NONBLOCK", 0))
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(21, "Is a directory", str(path))
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{path}: not a regular file")
        chunks, size = [], 0
        while True:
            chunk = os.read(fd, max(st.st_size - size, 0) + 65536)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        return st, b"".join(chunks)
    finally:
        os.close(fd)


def read_lines(path) -> list[str]:
    """The lines of a text file that decode as UTF-8 (others, e.g. a line cut by a kill or
    bytes written by something else, are skipped); ``[]`` when the file does not exist."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return []
    out = []
    for raw in data.split(b"\n"):
        try:
            out.append(raw.decode("utf-8"))
        except UnicodeDecodeError:
            continue
    return [line for line in out if line.strip()]


_TMP_NAME = re.compile(r"^\..+\.(?:(?P<tag>[0-9a-f]{8})-)?(?P<pid>\d+)\.[0-9a-f]{8}"
                       + re.escape(TMP_SUFFIX) + "$")

STALE_TMP_AGE = 60.0
"""Seconds after which a temporary file named without a machine tag (written by an older
version) whose pid is not running here is stale: a margin for writers on other hosts."""

ABANDONED_TMP_AGE = 24 * 3600.0
"""Seconds after which any temporary file is stale, whoever wrote it."""


def _stale(m: re.Match, age: float) -> bool:
    if age > ABANDONED_TMP_AGE:
        return True
    pid = int(m.group("pid"))
    if m.group("tag"):  # this machine's writer is dead now; another machine's: wait
        return is_dead_here(m.group("tag"), pid)
    return age > STALE_TMP_AGE and not pid_running(pid)


def sweep_stale_tmp(directory, *, now: float | None = None) -> list[Path]:
    """Remove the temporary files a killed writer left in ``directory``; returns them.

    A file is stale when its name is one of ours and either its machine tag is this
    machine's and its writer's pid is not running (a writer killed a moment ago is dead now),
    or it is older than :data:`ABANDONED_TMP_AGE` (a writer on another host of a shared file
    system: its pid means nothing here). Names without a tag (older versions) are stale after
    :data:`STALE_TMP_AGE` when their pid is not running here. A live writer's file is never
    touched; links and directories are never followed or removed."""
    now = time.time() if now is None else now
    removed = []
    try:
        entries = list(os.scandir(directory))
    except (FileNotFoundError, NotADirectoryError):
        return removed
    for entry in entries:
        m = _TMP_NAME.match(entry.name)
        if not m:
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except FileNotFoundError:
            continue
        if not entry.is_file(follow_symlinks=False):
            continue
        if _stale(m, now - st.st_mtime):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed
