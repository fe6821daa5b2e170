"""The record index ``results/index.jsonl``: what each record was when last verified, so that
``status`` answers from one read and hash per task instead of decoding every record.

One JSON line per record written or verified::

    {"key": ..., "size": bytes, "mtime_ns": ..., "ctime_ns": ..., "ino": ..., "sha256": hex
     digest of the file's bytes, "state": "done" | "failed" | "corrupt" | "unverified",
     "kernel_hash": ...}

The index is only a cache, and never trusted on metadata alone: an entry is used only while
the file's size, mtime, ctime and inode are those it names AND the SHA-256 of the file's bytes
is the one it names (the state of a record is a function of its bytes, so equal bytes verify
the same way: a same-size record overwritten in place with its mtime restored is opened and
verified again). Reading and hashing a 11 kB record takes 33 us here, decoding it 8 ms.
Otherwise (or without an entry, or when the file is missing or garbled) the record is verified
again and a fresh line appended. The last line of a key wins.
Lines are appended with ``O_APPEND`` in one write each (concurrent campaigns do not garble
each other's lines); the file is rewritten atomically (:func:`pipeline.store.safe_io.atomic_write_text`,
never through a planted link) when superseded lines dominate it. A line lost to a concurrent
rewrite only costs one more verification later.
"""
from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from pipeline.store import safe_io

log = logging.getLogger(__name__)

INDEX_NAME = "index.jsonl"

_FIELDS = ("key", "size", "mtime_ns", "ctime_ns", "ino", "sha256", "state", "kernel_hash")


def _signature(st: os.stat_result) -> tuple:
    return (st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino)


class RecordIndex:
    """The index file of one results directory (read lazily, once per instance)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._entries: dict[str, dict] | None = None
        self._disabled = False

    def _load(self) -> dict[str, dict]:
        if self._entries is not None:
            return self._entries
        entries: dict[str, dict] = {}
        lines = safe_io.read_lines(self.path) if not self.path.is_symlink() else []
        bad = 0
        for line in lines:
            try:
                e = json.loads(line)
                if not isinstance(e, dict) or set(_FIELDS) - set(e):
                    raise ValueError
                entries[str(e["key"])] = e
            except ValueError:
                bad += 1
        self._entries = entries
        if bad or self.path.is_symlink() or len(lines) > 2 * len(entries) + 100:
            self._rewrite()
        return entries

    def lookup(self, key: str, st: os.stat_result, sha256: str) -> dict | None:
        """The entry of ``key`` if it describes the file with stat ``st`` whose bytes have the
        digest ``sha256``, else None."""
        e = self._load().get(key)
        if (e is None or (e["size"], e["mtime_ns"], e["ctime_ns"], e["ino"]) != _signature(st)
                or e["sha256"] != sha256):
            return None
        return e

    def known(self, key: str) -> bool:
        """Whether the index holds an entry for ``key`` (whatever file it described)."""
        return key in self._load()

    def put(self, key: str, st: os.stat_result, sha256: str, *, state: str,
            kernel_hash: str) -> None:
        """Record that the file of ``key`` with stat ``st`` and bytes of digest ``sha256`` was
        found in ``state``."""
        entries = self._load()
        size, mtime_ns, ctime_ns, ino = _signature(st)
        e = {"key": key, "size": size, "mtime_ns": mtime_ns, "ctime_ns": ctime_ns, "ino": ino,
             "sha256": sha256, "state": state, "kernel_hash": str(kernel_hash)}
        entries[key] = e
        if self._disabled:
            return
        try:
            safe_io.append_line(self.path, json.dumps(e, sort_keys=True))
        except OSError:  # a planted link (ELOOP), or the directory is not writable
            self._rewrite()

    def _rewrite(self) -> None:
        if self._disabled:
            return
        text = "".join(json.dumps(e, sort_keys=True) + "\n" for e in self._entries.values())
        try:
            safe_io.atomic_write_text(self.path, text)
        except OSError as exc:
            # a cache only: without it status opens every record, nothing is wrong
            log.debug("record index %s not written (%s); status verifies records instead",
                      self.path, exc)
            self._disabled = True
