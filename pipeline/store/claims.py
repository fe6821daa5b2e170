"""A store shared by several runs at once: per-task claims, the store lock, the cube lock.

A run claims each task it is about to compute: ``results/claims/<key>.claim``, created with
``O_CREAT | O_EXCL`` (atomic on local file systems and on NFS v3 and later), holding the
owner (run id, campaign, host, machine tag, pid). Another run finding the claim leaves the task
to its owner and waits for the record. While a run holds claims, a heartbeat thread touches
them every :data:`HEARTBEAT_FRACTION` of the claim timeout. A claim is stale, and taken over,
when

- its owner ran on this machine (same :func:`pipeline.store.machine.machine_tag`) and its pid
  is not running: a crashed or killed run, taken over at once; or
- its heartbeat is older than the claim timeout (a run on another host that died, or a host
  that went away), measured against the file system's own clock (a file touched now), so
  clocks of different hosts need not agree.

Claims are released as soon as the task's record is written, and all at the end of a run.
Taking over a stale claim and creating claims happen under the store lock, a
:class:`filelock.FileLock` on ``results/locks/store.lock`` held for milliseconds; assembling
and writing a cube happen under ``results/locks/<name>.nc.lock``, so the last writer writes
the cube of the most records (records are only ever added). filelock (maintained, used by pip,
virtualenv and tox) gives ``flock`` locks that the kernel releases when a process dies, so a
crashed run never leaves a lock held; on NFS, Linux clients map ``flock`` to NFS byte-range
locks (NLM for v3, built in for v4), which work across hosts unless the mount has ``nolock``
or ``local_lock=``: there the store lock only excludes runs of one host. What stays safe
without it is said in docs/campaigns.md: claims are still created atomically; two runs taking
over the same stale claim at the same instant may then both compute that task, and records
and cubes are written atomically either way.
"""
from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import socket
import threading
import time
import uuid
from pathlib import Path

from pipeline.errors import StoreError
from pipeline.store.machine import is_dead_here, machine_tag
from pipeline.store.provenance import utc_now

__all__ = ["Claims", "CLAIM_TIMEOUT", "LOCK_TIMEOUT", "store_lock", "cube_lock"]

log = logging.getLogger("pipeline.store")

CLAIM_TIMEOUT = 600.0
"""Default seconds without a heartbeat after which a claim of a run on another machine is
stale (``claim_timeout=`` / ``--claim-timeout``; every run sharing a store must use the same or
a larger value than the heartbeat interval of the others)."""

HEARTBEAT_FRACTION = 0.2
"""Heartbeat interval as a fraction of the claim timeout (5 missed beats make a claim stale)."""

LOCK_TIMEOUT = 300.0
"""Default seconds to wait for the store or a cube lock (held for milliseconds, and while a
cube is assembled) before giving up with a StoreError that names the lock."""

CLAIMS_DIR, LOCKS_DIR, SUFFIX = "claims", "locks", ".claim"


def _lock(root: Path, name: str, timeout: float):
    import filelock
    d = Path(root) / LOCKS_DIR
    if d.is_symlink():
        raise StoreError(d, "a symbolic link where the directory of locks belongs: nothing "
                            "under results/ is followed", "remove the link, then rerun")
    d.mkdir(parents=True, exist_ok=True)
    return filelock.FileLock(d / name, timeout=timeout)


@contextlib.contextmanager
def _held(root: Path, name: str, timeout: float):
    import filelock
    lock = _lock(root, name, timeout)
    try:
        with lock:
            yield
    except filelock.Timeout:
        raise StoreError(lock.lock_file, f"lock not obtained within {timeout:g} s "
                         "(lock_timeout): another run holds it", "wait for that run, or "
                         "raise lock_timeout / --lock-timeout") from None


def store_lock(root: Path, timeout: float = LOCK_TIMEOUT):
    """The store lock (claims are created and taken over under it)."""
    return _held(root, "store.lock", timeout)


def cube_lock(root: Path, name: str, timeout: float = LOCK_TIMEOUT):
    """The lock of cube ``name`` (held while it is assembled and written)."""
    return _held(root, f"{name}.nc.lock", timeout)


class Claims:
    """The claims of one run (``run_id``) on the store at ``root``."""

    def __init__(self, root, *, run_id: str, campaign: str = "",
                 timeout: float = CLAIM_TIMEOUT, lock_timeout: float = LOCK_TIMEOUT):
        if not timeout > 0:
            raise ValueError(f"claim timeout must be positive, got {timeout!r}")
        self.root = Path(root)
        self.dir = self.root / CLAIMS_DIR
        self.timeout, self.lock_timeout = float(timeout), float(lock_timeout)
        self.owner = {"run_id": run_id, "campaign": campaign, "host": socket.gethostname(),
                      "machine": machine_tag(), "pid": os.getpid(), "since": utc_now()}
        self.held: set[str] = set()
        self._mutex = threading.Lock()
        self._clock = self.dir / f".clock-{machine_tag()}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self._swept = False

    # --- files -----------------------------------------------------------------------------
    def path(self, key: str) -> Path:
        return self.dir / f"{key}{SUFFIX}"

    def _prepare_dir(self) -> None:
        if self.dir.is_symlink():
            raise StoreError(self.dir, "a symbolic link where the directory of task claims "
                             "belongs: nothing under results/ is followed",
                             "remove the link, then rerun")
        self.dir.mkdir(parents=True, exist_ok=True)

    def _sweep_clocks(self) -> None:
        """Remove the clock files runs killed on this machine left behind (once per run)."""
        if self._swept:
            return
        self._swept = True
        for e in os.scandir(self.dir):
            parts = e.name.split("-")
            if (e.name.startswith(".clock-") and len(parts) == 4 and parts[2].isdigit()
                    and is_dead_here(parts[1], int(parts[2]))):
                with contextlib.suppress(OSError):
                    os.unlink(e.path)

    def _now(self) -> float:
        """The file system's clock: the mtime of a file of ours touched now (this host's
        clock when the directory cannot be written, e.g. a read-only status)."""
        try:
            fd = os.open(self._clock, os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError:
            return time.time()
        try:
            os.utime(fd)
            return os.fstat(fd).st_mtime
        finally:
            os.close(fd)

    def read(self, key: str) -> tuple[dict | None, float | None]:
        """(owner, mtime) of the claim of ``key``; (None, None) when there is none; owner {}
        for a claim that cannot be read as one (garbled: stale)."""
        try:
            fd = os.open(self.path(key), os.O_RDONLY | os.O_NOFOLLOW)
        except FileNotFoundError:
            return None, None
        except OSError:
            return {}, 0.0
        try:
            st = os.fstat(fd)
            text = os.read(fd, 65536)
        finally:
            os.close(fd)
        try:
            owner = json.loads(text)
        except ValueError:
            owner = {}
        return (owner if isinstance(owner, dict) else {}), st.st_mtime

    def stale(self, owner: dict, mtime: float, now: float) -> bool:
        """The stale-claim rule (module docstring)."""
        try:
            dead = is_dead_here(str(owner["machine"]), int(owner["pid"]))
        except (KeyError, TypeError, ValueError):
            return True
        return dead or now - mtime > self.timeout

    def _write_new(self, key: str) -> bool:
        data = json.dumps(self.owner, sort_keys=True).encode()
        try:
            fd = os.open(self.path(key), os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW,
                         0o644)
        except FileExistsError:
            return False
        try:
            os.write(fd, data)
        finally:
            os.close(fd)
        return True

    def _take_over(self, key: str) -> None:
        from pipeline.store.safe_io import atomic_write_text
        atomic_write_text(self.path(key), json.dumps(self.owner, sort_keys=True))

    # --- claiming --------------------------------------------------------------------------
    def acquire(self, keys) -> tuple[list, dict]:
        """Claim ``keys``: (keys now ours, {key: owner} of those a live run holds)."""
        mine, others = [], {}
        self._prepare_dir()
        with store_lock(self.root, self.lock_timeout):
            self._sweep_clocks()
            now = self._now()
            for key in keys:
                if self._write_new(key):
                    mine.append(key)
                    continue
                owner, mtime = self.read(key)
                if owner is not None and owner.get("run_id") == self.owner["run_id"]:
                    mine.append(key)
                elif owner is None or self.stale(owner, mtime, now):
                    if owner:
                        log.info("task %s: stale claim of run %s (%s:%s) taken over", key[:12],
                                 owner.get("run_id"), owner.get("host"), owner.get("pid"))
                    self._take_over(key)
                    mine.append(key)
                else:
                    others[key] = owner
        with self._mutex:
            self.held.update(mine)
        return mine, others

    def release(self, keys) -> None:
        """Remove our claims of ``keys`` (a claim another run took over is left alone)."""
        keys = [k for k in keys if k in self.held]
        with self._mutex:
            self.held.difference_update(keys)
        for key in keys:
            owner, _ = self.read(key)
            if owner and owner.get("run_id") == self.owner["run_id"]:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self.path(key))

    def release_all(self) -> None:
        self.release(list(self.held))
        with contextlib.suppress(OSError):
            os.unlink(self._clock)

    def refresh(self) -> None:
        """The heartbeat: touch every claim still ours; warn about one taken over."""
        with self._mutex:
            keys = list(self.held)
        for key in keys:
            owner, _ = self.read(key)
            if owner and owner.get("run_id") == self.owner["run_id"]:
                with contextlib.suppress(OSError):
                    os.utime(self.path(key))
                continue
            with self._mutex:
                self.held.discard(key)
            log.warning("task %s: this run's claim was taken over by run %s (no heartbeat for "
                        "%g s, claim_timeout); both may compute it", key[:12],
                        (owner or {}).get("run_id"), self.timeout)

    @contextlib.contextmanager
    def heartbeat(self):
        """While active, a daemon thread calls :meth:`refresh` every
        ``HEARTBEAT_FRACTION * timeout`` seconds."""
        stop = threading.Event()

        def beat():
            while not stop.wait(self.timeout * HEARTBEAT_FRACTION):
                try:
                    self.refresh()
                except OSError as exc:  # a store gone read-only: the claims go stale
                    log.warning("claims not refreshed (%s)", exc)
        thread = threading.Thread(target=beat, name="claims-heartbeat", daemon=True)
        thread.start()
        try:
            yield self
        finally:
            stop.set()
            thread.join()

    def live(self, keys) -> dict:
        """{key: owner} of the claims of ``keys`` held by live runs (for ``status``)."""
        if not self.dir.is_dir() or self.dir.is_symlink():
            return {}
        try:
            names = {e.name for e in os.scandir(self.dir)}
        except OSError as exc:
            if exc.errno in (errno.ENOENT, errno.ENOTDIR):
                return {}
            raise
        out = {}
        now = None
        for key in keys:
            if f"{key}{SUFFIX}" not in names:
                continue
            owner, mtime = self.read(key)
            if owner is None:
                continue
            now = self._now() if now is None else now
            if not self.stale(owner, mtime, now):
                out[key] = owner
        if now is not None and not self.held:  # a look only (status): leave no clock behind
            with contextlib.suppress(OSError):
                os.unlink(self._clock)
        return out
