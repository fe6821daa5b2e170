"""The run: every task submitted to dask, each result handed to the parent as it arrives (the
parent is the only store writer), Ctrl-C handled (pipeline.execute's docstring)."""
from __future__ import annotations

import contextlib
import logging
import signal
import sys
import threading
import time

from pipeline.errors import ExecutionError
from pipeline.execute.cluster import (check_workers, connect, dashboard, processes, shutdown,
                                      start_local_cluster)
from pipeline.execute.guard import GUARD_ADVICE, unguarded_script_call
from pipeline.execute.tasks import run_task, warm_up
from pipeline.store import provenance

__all__ = ["run_tasks"]

log = logging.getLogger("pipeline.execute")

LOST_SCHEDULER_AFTER = 10.0
"""Seconds without a connection to the scheduler after which the run stops."""

HEARTBEAT = 30.0
"""Seconds between progress lines while no task finishes and stderr is not a terminal."""


class _SigintStops:
    """While active (main thread only): the first SIGINT sets ``stop``; a second raises
    KeyboardInterrupt, abandoning the clean-up."""

    def __init__(self):
        self.stop = threading.Event()
        self._old = None

    def _handle(self, signum, frame):
        if self.stop.is_set():
            raise KeyboardInterrupt
        self.stop.set()

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def _progress_bar(total: int, label: str, enabled: bool):
    from tqdm.auto import tqdm
    tty = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    return tqdm(total=total, desc=label or "tasks", unit="task", file=sys.stderr,
                disable=not enabled, mininterval=0.5 if tty else HEARTBEAT,
                bar_format="{desc}: {percentage:3.0f}%|{bar:24}| {n_fmt}/{total_fmt} done"
                           "{postfix} [{elapsed}<{remaining}, {rate_fmt}]",
                postfix="0 failed")


def _lost_result(exc: BaseException) -> dict:
    from distributed import KilledWorker
    why = (": its worker died, e.g. out of memory or a crash in compiled code"
           if isinstance(exc, KilledWorker) else "")
    return {"outputs": {}, "status": "failed", "wall_time": float("nan"), "started": "",
            "message": f"{type(exc).__name__}: {exc}{why}"}


def run_tasks(tasks, *, on_result, workers: int = 2, scheduler: str | None = None,
              client=None, progress: bool = True, label: str = "") -> dict:
    """Run ``tasks`` on dask; call ``on_result(task, result)`` in this process as each ends.

    workers : local worker processes (LocalCluster), when neither scheduler nor client.
    scheduler : address of an existing dask scheduler.
    client : a distributed Client to use (not closed here).
    Returns timing figures {'warmup': s, 'startup': s, 'run': s}. Raises KeyboardInterrupt
    after a Ctrl-C (every finished result written first), ExecutionError when the cluster
    cannot run the tasks, and whatever ``on_result`` raises (the run stops there).
    """
    timings = {"warmup": 0.0, "startup": 0.0, "run": 0.0}
    if not tasks:
        return timings
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if client is None and scheduler is None:
        where = unguarded_script_call()
        if where:
            raise ExecutionError(f"{where}: the campaign is started at the top level of the "
                                 f"script; {GUARD_ADVICE}")
    own_client = client is None
    cluster, local_workers = None, []
    t0 = time.perf_counter()
    if scheduler:  # before the warm-up: a wrong address fails at once
        client = connect(scheduler)
    try:
        # compile once here, before any local worker exists (numba issue 4807): one tiny task
        # per distinct code path (random insertion, md vs quasistatic, induction)
        paths = {}
        for t in tasks:
            p = t.params
            paths.setdefault((t.scene, p.get("lattice") == "random", p.get("method"),
                              p.get("induction")), t)
        log.info("%s: %d task(s) to run; compiling/loading Numba code here first (%d tiny "
                 "task(s))", label, len(tasks), len(paths))
        tw = time.perf_counter()
        timings["warmup"] = sum(warm_up(t.scene, t.params) for t in paths.values())
        log.info("%s: warm-up %.1f s; starting %s", label, time.perf_counter() - tw,
                 f"on {scheduler}" if scheduler else "on the given client" if client
                 else f"{workers} local worker process(es)")
        if client is None:
            cluster, client = start_local_cluster(workers)
        local_workers = processes(check_workers(client)) if cluster else []
        timings["startup"] = time.perf_counter() - t0 - timings["warmup"]
        link = dashboard(client)
        if link:
            log.info("%s: dask dashboard %s", label, link)
        t1 = time.perf_counter()
        try:
            interrupted = _run_all(client, tasks, on_result, progress=progress, label=label,
                                   address=scheduler or getattr(client, "scheduler", None))
        finally:
            timings["run"] = time.perf_counter() - t1
    finally:
        shutdown(client if own_client else None, cluster, local_workers)
    if interrupted:
        raise KeyboardInterrupt
    return timings


class _Results:
    """The results of one submission as they arrive: each handed to ``on_result`` once, the
    progress bar and the failure count kept, a result of other kernel code warned about."""

    def __init__(self, client, tasks, on_result, *, label: str, address):
        self.client, self.on_result, self.label, self.address = client, on_result, label, address
        self.futures = client.map(run_task, [t.scene for t in tasks], [t.params for t in tasks],
                                  [t.key for t in tasks], key=[f"task-{t.key}" for t in tasks],
                                  pure=False)
        self.by_future = dict(zip(self.futures, tasks))
        self.here = provenance.kernel_hash()
        self.foreign: set = set()
        self.handled: set = set()
        self.failed = 0

    def lost(self, why: str = "") -> ExecutionError:
        return ExecutionError(f"lost the connection to the dask scheduler at {self.address} "
                              f"({why or 'client ' + self.client.status}); every finished task "
                              "is stored: rerun to compute the rest")

    def handle(self, fut, bar) -> None:
        if fut.key in self.handled or fut.status not in ("finished", "error"):
            return  # cancelled: by a lost scheduler (checked by the caller) or another client
        try:
            result = (fut.result() if fut.status == "finished"
                      else _lost_result(fut.exception()))
        except Exception as exc:  # the result could not be fetched: the cluster went away
            raise self.lost(f"{type(exc).__name__}: {exc}") from None
        self.handled.add(fut.key)
        self._warn_foreign(result.get("provenance") or {})
        self.on_result(self.by_future[fut], result)
        self.failed += result.get("status") == "failed"
        bar.set_postfix_str(f"{self.failed} failed", refresh=False)
        bar.update(1)
        fut.release()

    def _warn_foreign(self, prov: dict) -> None:
        if prov and prov.get("kernel_hash") != self.here and prov.get("host") not in self.foreign:
            self.foreign.add(prov.get("host"))
            log.warning("%s: worker %s:%s ran other kernel code (%s; this process %s): its "
                        "records count as stale; install the same package version on every "
                        "node", self.label, prov.get("host"), prov.get("pid"),
                        prov.get("kernel_hash"), self.here)

    def keep_arrived(self, bar) -> None:
        """After a Ctrl-C: results that arrived with it are finished work; keep them, and start
        nothing more meanwhile."""
        arrived = [f for f in self.futures if f.status == "finished"]
        with contextlib.suppress(Exception):
            self.client.cancel([f for f in self.futures if not f.done()])
        for fut in arrived:
            self.handle(fut, bar)

    def check_complete(self) -> None:
        missing = len(self.futures) - len(self.handled)
        if missing:
            if self.client.status != "running":
                raise self.lost()
            raise ExecutionError(f"{missing} task(s) were cancelled on the dask cluster (by "
                                 "another client?); every finished task is stored: rerun to "
                                 "compute the rest")


def _run_all(client, tasks, on_result, *, progress: bool, label: str, address) -> bool:
    """Submit every task and handle results as they arrive; True when stopped by Ctrl-C."""
    from distributed import as_completed
    res = _Results(client, tasks, on_result, label=label, address=address)
    tty = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    try:
        with _SigintStops() as sigint, _progress_bar(len(tasks), label, progress) as bar:
            ac = as_completed(res.futures, loop=client.loop)
            last = lost_since = time.monotonic()
            while not ac.is_empty() and not sigint.stop.is_set():
                batch = ac.next_batch(block=False)
                for fut in batch:
                    res.handle(fut, bar)
                now = time.monotonic()
                if client.status == "running":
                    lost_since = now
                elif (client.status in ("closed", "failed")
                      or now - lost_since > LOST_SCHEDULER_AFTER):
                    raise res.lost()
                if batch:
                    last = now
                    continue
                sigint.stop.wait(0.1)
                if now - last > (1.0 if tty else HEARTBEAT):
                    bar.refresh()
                    last = now
            if sigint.stop.is_set():
                res.keep_arrived(bar)
                return True
        res.check_complete()
        return False
    finally:
        with contextlib.suppress(Exception):  # a client we do not own keeps running
            client.cancel([f for f in res.futures if not f.done()])
