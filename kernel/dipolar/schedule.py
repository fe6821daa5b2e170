"""The 2-thread scheduler: how one evaluation uses two (or more) Numba threads.

Three ways, with the same bits (every kernel is thread-count independent and the real-space
chunks are summed in a fixed order whoever computed them):

- ``"stagewise"``: real space, then the reciprocal part, each data-parallel over all threads;
- ``"concurrent"``: a helper thread takes real-space chunks while the calling thread computes the
  reciprocal mesh phase (spreading, FFTs); then both take the chunks left and the pieces of the
  gathering; one Numba thread each (the kernels release the GIL). Sharing the gathering keeps
  the helper busy when real space is the shorter part (BCC N = 8192: real 16 ms against 21 ms of
  reciprocal on one thread, of which 5 ms gathering). Per-stage data parallelism scales poorly for small systems (short parallel regions,
  thread wake-ups, FFTs of a few 10^4 points), so this wins there;
- ``"serial"``: everything on one thread (so 2 threads are never slower than 1, e.g. when the
  other core is busy).

``PMEParams.concurrent`` True or False fixes the first two; None (the default) lets ``Chooser``
pick by measurement, as the tuner picks parameters: the first ``TRIALS`` evaluations of a given
system size and parameter set on a given thread count run each way in turn (real evaluations,
nothing is computed twice) and the fastest way is kept for that key from then on.
"""
from __future__ import annotations

import itertools
import os
import threading
import time

import numba

from .real import CHUNKS

__all__ = ["MODES", "TRIALS", "PARALLEL_2_FRACTION", "TASK_SPLIT_MAX_N", "Chooser", "CHOOSER",
           "runs_concurrently", "run_terms"]

MODES = ("concurrent", "stagewise", "serial")

TRIALS = 2
"""Evaluations timed per way before the measured choice is made (the minimum counts)."""

# The cost model's rule for tune_spme on >= 2 threads: up to this many particles real space and
# reciprocal run concurrently; measured on the 2-core machine (BCC N = 1024). Above it the better
# way depends on the balance of the two parts: ``tuning.tune_spme(threads=2)`` costs both.
TASK_SPLIT_MAX_N = 3000

# 2-thread time of the stage-wise path as a fraction of the 1-thread time: measured 0.63-0.82
# (SPME, BCC N = 1024 .. 65536, meshes 36^3 .. 130^3, min of 40); short parallel regions and
# scipy.fft's poor 2-worker scaling keep it well above 1/2 (the cost model uses it).
PARALLEL_2_FRACTION = 0.75

_POOL = None


def runs_concurrently(concurrent, n) -> bool:
    """The cost model's rule (``tuning.cost_ms``): concurrent up to TASK_SPLIT_MAX_N particles
    unless ``concurrent`` says."""
    return (n <= TASK_SPLIT_MAX_N) if concurrent is None else bool(concurrent)


class Chooser:
    """Measured choice of the way to use >= 2 threads, per key (system size, parameters, thread
    count). ``mode(key)`` gives the way for the next evaluation, ``record(key, mode, seconds)``
    its wall time; after TRIALS timings of every way the fastest is fixed."""

    def __init__(self, modes=MODES, trials=TRIALS):
        self.modes, self.trials = tuple(modes), int(trials)
        self._times: dict = {}
        self._pick: dict = {}
        self._lock = threading.Lock()

    def mode(self, key):
        with self._lock:
            pick = self._pick.get(key)
            if pick is not None:
                return pick
            times = self._times.setdefault(key, {m: [] for m in self.modes})
            return min(self.modes, key=lambda m: len(times[m]))  # round robin

    def record(self, key, mode, seconds):
        with self._lock:
            if key in self._pick:
                return
            times = self._times.setdefault(key, {m: [] for m in self.modes})
            times[mode].append(float(seconds))
            if all(len(t) >= self.trials for t in times.values()):
                self._pick[key] = min(self.modes, key=lambda m: min(times[m]))
                if len(self._pick) > 256:  # many boxes/parameter sets: start afresh
                    self._pick.clear()
                    self._times.clear()

    def picks(self) -> dict:
        """{key: chosen way} of the keys decided so far."""
        with self._lock:
            return dict(self._pick)


CHOOSER = Chooser()


def _pool():
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():  # a pool inherited through fork has no thread
        from concurrent.futures import ThreadPoolExecutor
        _POOL = (os.getpid(), ThreadPoolExecutor(max_workers=1, thread_name_prefix="dipolar-real"))
    return _POOL[1]


def _concurrent(plan, rec):
    """Helper thread: real-space chunks, then (once the mesh is ready) gathering pieces; calling
    thread: the mesh phase, then the real-space chunks left, then gathering pieces. Each chunk and
    piece is taken once (next() on a shared counter is atomic under the GIL)."""
    chunks = itertools.count()
    pieces = itertools.count()
    ready = threading.Event()
    prepared = []

    def take_chunks():
        for c in chunks:
            if c >= CHUNKS:
                return
            plan.run(c, c + 1)

    def take_pieces():
        for k in pieces:
            if k >= rec.n_tasks:
                return
            rec.task(k)

    def helper():
        numba.set_num_threads(1)  # thread-local setting of the helper thread
        take_chunks()
        ready.wait()
        if prepared:  # the mesh phase did not raise
            take_pieces()

    fut = _pool().submit(helper)
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        try:
            rec.prepare()
            prepared.append(True)
        finally:
            ready.set()
        take_chunks()  # first: the helper then joins the gathering sooner (balance at N = 1024)
        take_pieces()
    finally:
        numba.set_num_threads(old)
        fut.result()  # waits; re-raises the helper's exception


def run_terms(plan, rec, *, mode):
    """Run every chunk of the real-space ``plan`` (``real.RowsPlan``) and the reciprocal
    evaluation ``rec`` (``rec.prepare()``, then ``rec.task(k)`` for k < ``rec.n_tasks``, as
    ``spme.Reciprocal``) the way ``mode`` (one of MODES) says; the caller then calls
    ``plan.finish`` and ``rec.finish``. The thread count is restored afterwards."""
    if mode == "concurrent":
        return _concurrent(plan, rec)
    if mode not in MODES:
        raise ValueError(f"unknown schedule mode {mode!r}; allowed: {', '.join(MODES)}")
    old = numba.get_num_threads()
    if mode == "serial":
        numba.set_num_threads(1)
    try:
        plan.run(0, CHUNKS)
        rec.prepare()
        for k in range(rec.n_tasks):
            rec.task(k)
    finally:
        numba.set_num_threads(old)


def timed(chooser, key, plan, rec):
    """run_terms in the way ``chooser`` gives for ``key``, its wall time recorded."""
    mode = chooser.mode(key)
    t0 = time.perf_counter()
    run_terms(plan, rec, mode=mode)
    chooser.record(key, mode, time.perf_counter() - t0)
