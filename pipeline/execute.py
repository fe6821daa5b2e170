"""Execution of tasks on dask.distributed, with the parent process as the only store writer.

``run_tasks(tasks, store, workers=2)`` starts a LocalCluster of ``workers`` single-threaded
worker processes (``processes=True, threads_per_worker=1``); ``scheduler="tcp://host:port"``
uses an existing cluster instead. Each task runs :func:`run_task` on a worker, which never
raises: a scene error becomes a result with status ``failed`` and the error text, and the other
tasks go on. The parent writes each record as its result arrives (one writer: concurrent netCDF
writes fail, xarray issues 3781/6000), so an interrupted run keeps every finished task.

Numba: worker processes get ``NUMBA_NUM_THREADS=1`` (and :func:`run_task` calls
``numba.set_num_threads(1)``) so that 2 workers on 2 cores do not oversubscribe. Before any
worker starts, the parent runs the scene once on a tiny copy of a task (:func:`warm_up`) so
the ``cache=True`` on-disk cache is complete and workers only read it (concurrent compilation
into the same cache is racy: numba issue 4807).

Results do not depend on the number of workers: each task is a pure function of its
parameters (seeded structures, kernels bit-identical for any thread count, SPEC rule).
"""
from __future__ import annotations

import logging
import os
import sys
import threading
import time
import traceback

from .scenes import SCENES
from .store import utc_now

WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "OPENBLAS_NUM_THREADS": "1"}


def _cap_threads() -> None:
    # numba.set_num_threads only: changing NUMBA_NUM_THREADS in a process whose Numba threads
    # are already running makes Numba's next config reload (at a compilation) raise. Local
    # workers get the variable at spawn (WORKER_ENV); this caps external workers and the parent.
    try:
        import numba
        if numba.get_num_threads() != 1:
            numba.set_num_threads(1)
    except Exception:  # numba missing or threading layer not initialisable: nothing to cap
        pass


def run_task(scene: str, params: dict, key: str) -> dict:
    """Run one task (in a worker). Returns the result dict the store writes; never raises."""
    _cap_threads()
    started = utc_now()
    t0 = time.perf_counter()
    try:
        out = SCENES[scene].run(dict(params))
        result = {
            "outputs": out.get("outputs", {}),
            "coords": out.get("coords", {}),
            "dims": out.get("dims", {}),
            "status": out.get("status", "converged"),
            "message": out.get("message", ""),
        }
    except Exception as exc:
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
        result = {"outputs": {}, "coords": {}, "dims": {}, "status": "failed",
                  "message": f"{type(exc).__name__}: {exc}{where}"}
    wall = time.perf_counter() - t0
    result["outputs"].setdefault("wall_time", wall)
    result["wall_time"] = wall
    result["started"] = started
    result["key"] = key
    return result


def warm_up(scene: str, params: dict) -> float:
    """Compile the scene's Numba code in this process (tiny task); returns seconds taken."""
    t0 = time.perf_counter()
    sc = SCENES[scene]
    if sc.tiny is not None:
        try:
            sc.run(sc.tiny(dict(params)))
        except Exception:
            pass  # the real task will report its own error
    return time.perf_counter() - t0


class Progress:
    """Plain-text progress on stderr: done/total, failures, elapsed and estimated time left."""

    HEARTBEAT = 30.0
    """Seconds between lines while no task finishes (long tasks: the run is still alive)."""

    def __init__(self, total: int, *, label: str = "", stream=None, enabled: bool = True):
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        self.enabled = enabled and total > 0
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        self._last = 0.0
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        if self.enabled:
            threading.Thread(target=self._heartbeat, daemon=True).start()

    def _heartbeat(self):
        while not self._stop.wait(1.0 if self.tty else 5.0):
            with self._lock:
                now = time.perf_counter()
                if now - self._last >= (1.0 if self.tty else self.HEARTBEAT):
                    self._last = now
                    self._print(now)

    def close(self):
        self._stop.set()

    def update(self, *, failed: bool) -> None:
        with self._lock:
            self.done += 1
            self.failed += int(failed)
            now = time.perf_counter()
            if self.enabled and (self.tty or now - self._last > 2.0 or self.done == self.total):
                self._last = now
                self._print(now)

    def _print(self, now):
        elapsed = now - self.t0
        left = elapsed / self.done * (self.total - self.done) if self.done else None
        width = 24
        fill = int(width * self.done / self.total)
        bar = "#" * fill + "." * (width - fill)
        eta = f"~{left:.0f} s left" if left is not None else "time left unknown"
        text = (f"{self.label} [{bar}] {self.done}/{self.total} done, {self.failed} failed, "
                f"{elapsed:.0f} s elapsed, {eta}")
        end = "" if self.tty and self.done < self.total else "\n"
        self.stream.write(("\r" if self.tty else "") + text + end)
        self.stream.flush()


def run_tasks(tasks, *, on_result, workers: int = 2, scheduler: str | None = None,
              progress: bool = True, label: str = "") -> dict:
    """Run ``tasks`` on dask; call ``on_result(task, result)`` in this process as each ends.

    Returns timing figures: {'startup': s, 'warmup': s, 'run': s}.
    """
    timings = {"warmup": 0.0, "startup": 0.0, "run": 0.0}
    if not tasks:
        return timings
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    from distributed import Client, LocalCluster, as_completed

    # compile once here, before any worker exists (numba issue 4807): one tiny task per
    # distinct code path (random insertion, md vs quasistatic, induction)
    paths = {}
    for t in tasks:
        p = t.params
        paths.setdefault((t.scene, p.get("lattice") == "random", p.get("method"),
                          p.get("induction")), t)
    def say(text):
        if progress:
            print(f"{label}: {text}", file=sys.stderr, flush=True)
    say(f"{len(tasks)} task(s) to run; compiling/loading Numba code here first "
        f"({len(paths)} tiny task(s))")
    timings["warmup"] = sum(warm_up(t.scene, t.params) for t in paths.values())
    say(f"warm-up {timings['warmup']:.1f} s; starting "
        + (f"on {scheduler}" if scheduler else f"{workers} local worker process(es)"))

    t0 = time.perf_counter()
    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="30s")
    else:
        # loopback only; the dashboard on a free port (None still binds :8787 in
        # distributed 2026.11 and collides with other clusters on the machine)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address="127.0.0.1:0",
                               silence_logs=logging.ERROR, env=dict(WORKER_ENV))
        client = Client(cluster)
    timings["startup"] = time.perf_counter() - t0
    bar = Progress(len(tasks), label=label, enabled=progress)
    t1 = time.perf_counter()
    try:
        by_future = {}
        for t in tasks:
            fut = client.submit(run_task, t.scene, t.params, t.key, key=f"task-{t.key}",
                                pure=False)
            by_future[fut] = t
        for fut in as_completed(list(by_future)):
            t = by_future[fut]
            try:
                result = fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or the task was lost
                result = {"outputs": {}, "status": "failed", "wall_time": float("nan"),
                          "message": f"{type(exc).__name__}: {exc}", "started": ""}
            on_result(t, result)
            bar.update(failed=result.get("status") == "failed")
            fut.release()
    finally:
        bar.close()
        timings["run"] = time.perf_counter() - t1
        client.close()
        if cluster is not None:
            cluster.close()
    return timings
