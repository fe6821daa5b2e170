"""Which machine wrote a file, and whether a process of this machine still runs.

A pid names a process only on the machine (and in the pid namespace) that issued it: on a
file system shared by several hosts, or by containers of one host, "pid 4242 is not running
here" says nothing about a writer elsewhere. Files that carry a pid (temporary files, task
claims) therefore also carry :func:`machine_tag`, and a pid is judged only when the tag is
this machine's.
"""
from __future__ import annotations

import functools
import hashlib
import os
import socket

__all__ = ["machine_tag", "pid_running", "is_dead_here"]


def _read(path: str) -> str:
    try:
        with open(path, encoding="ascii", errors="replace") as fh:
            return fh.read().strip()
    except OSError:
        return ""


@functools.lru_cache(maxsize=1)
def machine_tag() -> str:
    """8 hex digits naming this host, boot and pid namespace (hostname, the kernel's boot id,
    the inode of /proc/self/ns/pid): equal for two processes only when their pids are
    comparable."""
    try:
        ns = str(os.stat("/proc/self/ns/pid").st_ino)
    except OSError:
        ns = ""
    text = "\0".join((socket.gethostname(), _read("/proc/sys/kernel/random/boot_id"), ns))
    return hashlib.sha256(text.encode("utf-8", "replace")).hexdigest()[:8]


def pid_running(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (another user's counts as running)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:
        return False
    return True


def is_dead_here(tag: str, pid: int) -> bool:
    """True when ``tag`` is this machine's and ``pid`` is not running: its writer is dead now.
    False for another machine's tag (nothing can be said from here)."""
    return tag == machine_tag() and not pid_running(pid)
