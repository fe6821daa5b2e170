"""One task on a worker (:func:`run_task`, which never raises) and the parent's warm-up.

Numba: worker processes get ``NUMBA_NUM_THREADS=1`` (pipeline.execute.cluster.WORKER_ENV) and
:func:`run_task` calls ``numba.set_num_threads(1)``, so that 2 workers on 2 cores do not
oversubscribe. Before any local worker starts, the parent runs the scene once on a tiny copy of
a task (:func:`warm_up`) so the ``cache=True`` on-disk cache is complete and workers only read
it (concurrent compilation into the same cache is racy: numba issue 4807).
"""
from __future__ import annotations

import time
import traceback

from pipeline.scenes import SCENES
from pipeline.store.provenance import utc_now, worker_provenance

__all__ = ["run_task", "warm_up"]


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
    """Run one task (in a worker). Returns the result dict the store writes; never raises.

    Besides the scene's outputs: ``wall_time`` and ``cpu_time`` [s] (CPU time of this
    process, all its threads), ``started`` (UTC) and ``provenance`` (the worker's host, pid,
    kernel hash, versions)."""
    _cap_threads()
    started = utc_now()
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        out = SCENES[scene].run(dict(params))
        result = {
            "outputs": out.get("outputs", {}),
            "coords": out.get("coords", {}),
            "dims": out.get("dims", {}),
            "status": out.get("status", "converged"),
            "message": out.get("message", ""),
        }
    except Exception as exc:  # MemoryError included: a complete record with status failed
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
        hint = (": the task needs more memory than this worker has" if isinstance(
            exc, MemoryError) else "")
        result = {"outputs": {}, "coords": {}, "dims": {}, "status": "failed",
                  "message": f"{type(exc).__name__}: {exc}{hint}{where}"}
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    result["outputs"].setdefault("wall_time", wall)
    result.update(wall_time=wall, cpu_time=cpu, started=started, key=key,
                  provenance=worker_provenance())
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
