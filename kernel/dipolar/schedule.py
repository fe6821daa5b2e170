"""The 2-thread scheduler: how one evaluation uses two (or more) Numba threads.

Two ways, with the same bits as one thread (every kernel is thread-count independent and the
real-space chunks are summed in a fixed order whoever computed them):

- stage-wise: real space, then the reciprocal part, each data-parallel over all threads;
- concurrent: a helper thread takes real-space chunks while the calling thread computes the
  reciprocal part, then takes the chunks left; one Numba thread each (the kernels release the
  GIL). Per-stage data parallelism scales poorly for small systems (short parallel regions,
  thread wake-ups, FFTs of a few 10^4 points), so this wins there.
"""
from __future__ import annotations

import itertools
import os

import numba

from .real import CHUNKS

__all__ = ["TASK_SPLIT_MAX_N", "PARALLEL_2_FRACTION", "runs_concurrently", "run_terms"]

# With params.concurrent None: up to this many particles real space and reciprocal run
# concurrently on >= 2 threads; measured on the 2-core machine (the force-field benchmark,
# BCC N = 1024). Above it the better way depends on the balance of the two parts (concurrent
# 19.2 vs stage-wise 20.7 ms at N = 8192 mesh 75^3, but 36.5 vs 31.3 ms at mesh 90^3 order 10):
# ``tuning.tune_spme(threads=2)`` decides with the cost model.
TASK_SPLIT_MAX_N = 3000

# 2-thread time of the stage-wise path as a fraction of the 1-thread time: measured 0.63-0.82
# (SPME, BCC N = 1024 .. 65536, meshes 36^3 .. 130^3, min of 40); short parallel regions and
# scipy.fft's poor 2-worker scaling keep it well above 1/2 (the cost model uses it).
PARALLEL_2_FRACTION = 0.75

_POOL = None


def runs_concurrently(concurrent, n) -> bool:
    """PMEParams.concurrent resolved: None means concurrent up to TASK_SPLIT_MAX_N particles."""
    return (n <= TASK_SPLIT_MAX_N) if concurrent is None else bool(concurrent)


def _pool():
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():  # a pool inherited through fork has no thread
        from concurrent.futures import ThreadPoolExecutor
        _POOL = (os.getpid(), ThreadPoolExecutor(max_workers=1, thread_name_prefix="dipolar-real"))
    return _POOL[1]


def run_terms(plan, reciprocal, *, concurrent):
    """Run every chunk of the real-space ``plan`` (``real.RowsPlan``) and ``reciprocal()``; return
    what ``reciprocal`` returns (the caller then calls ``plan.finish``). concurrent: the second way
    above (needs >= 2 Numba threads to help); the thread count is restored afterwards."""
    if not concurrent:
        plan.run(0, CHUNKS)
        return reciprocal()
    chunks = itertools.count()  # next() is atomic under the GIL: each chunk is taken once

    def take_chunks():
        for c in chunks:
            if c >= CHUNKS:
                return
            plan.run(c, c + 1)

    def helper():
        numba.set_num_threads(1)  # thread-local setting of the helper thread
        take_chunks()

    fut = _pool().submit(helper)
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        rec = reciprocal()
        take_chunks()
    finally:
        numba.set_num_threads(old)
        fut.result()  # waits; re-raises the helper's exception
    return rec
