"""How the dipolar force field uses two threads: every way (``kernel.dipolar.schedule``) on the
benchmark's BCC systems, wall time and the CPU each thread spent, against one thread.

    NUMBA_NUM_THREADS=2 python benchmarks/bench_threads.py [--cells 8 16] [--accuracy 1e-5]
        [--repeats 30]

Parameters come from ``tune_spme`` at the accuracy (relative to force_scale); the same parameters
are timed on 1 thread and on 2 threads each way (concurrent, stage-wise, serial), in rounds, so
the ways see the same load. Printed per way: median wall ms, CPU per thread per evaluation
(``pipeline.bench.timing.thread_cpu``, /proc schedstat) and the run-queue wait. On a shared
machine read the busiest thread's CPU (the wall time of a quiet machine is at least that), not
the wall time; on a quiet machine the wall-time ratio is the speed-up.
"""
import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
_ROOT = Path(__file__).resolve().parent.parent
if (_ROOT / "kernel").is_dir():
    sys.path.insert(0, str(_ROOT))

import dataclasses  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

from kernel.dipolar import schedule, tuning  # noqa: E402
from pipeline.bench.systems import bcc_system  # noqa: E402
from pipeline.bench.timing import dipolar_sum, thread_cpu  # noqa: E402


def _ways(params):
    yield "1 thread", 1, params
    for mode in schedule.MODES:
        if mode == "serial":
            yield "2 thr serial", 2, dataclasses.replace(params, concurrent=None)
        else:
            yield f"2 thr {mode}", 2, dataclasses.replace(params, concurrent=mode == "concurrent")


def run(cells, accuracy, repeats, rounds=3):
    pos, mu, box = bcc_system(cells)
    n = len(mu)
    p = tuning.tune_spme(box, n, 1.0, accuracy=accuracy, prefactor=1.0)
    print(f"BCC N = {n}: alpha {p.alpha:.4f} r_cut {p.r_cut:.3f} mesh {p.mesh} order {p.order}")
    wall, cpu = {}, {}
    for _ in range(rounds):
        for name, threads, prm in _ways(p):
            numba.set_num_threads(threads)
            if name.endswith("serial"):  # the chooser's third way, forced
                def fn(prm=prm):
                    old = numba.get_num_threads()
                    numba.set_num_threads(1)
                    try:
                        return dipolar_sum(pos, mu, box, prm)
                    finally:
                        numba.set_num_threads(old)
            else:
                def fn(prm=prm):
                    return dipolar_sum(pos, mu, box, prm)
            fn()
            t0 = time.perf_counter()
            c, w = thread_cpu(fn, repeats=repeats)
            wall.setdefault(name, []).append(1e3 * (time.perf_counter() - t0) / repeats)
            cpu.setdefault(name, []).append((c, w))
    base = np.median(wall["1 thread"])
    base_cpu = np.median([c[0][0] for c in cpu["1 thread"] if c[0]])
    for name in wall:
        c = cpu[name][-1][0] or [float("nan")]
        busiest = np.median([x[0][0] for x in cpu[name] if x[0]])
        print(f"  {name:20s} wall {np.median(wall[name]):8.2f} ms (1 thread / this {base / np.median(wall[name]):.2f}); "
              f"CPU per thread {', '.join(f'{x:.2f}' for x in c)} ms; 1-thread CPU / busiest "
              f"{base_cpu / busiest:.2f}; run-queue wait {cpu[name][-1][1]:.2f} ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", type=int, nargs="+", default=[8, 16], help="BCC cells per axis")
    ap.add_argument("--accuracy", type=float, default=1e-5)
    ap.add_argument("--repeats", type=int, default=30)
    a = ap.parse_args(argv)
    if numba.config.NUMBA_NUM_THREADS < 2:
        print("error: needs NUMBA_NUM_THREADS >= 2", file=sys.stderr)
        return 2
    for nc in a.cells:
        run(nc, a.accuracy, a.repeats if nc < 12 else max(3, a.repeats // 6))
    return 0


if __name__ == "__main__":
    sys.exit(main())
