"""Time and peak memory of one finite-size task (scene ``linear``, random composite) per N.

Run from the worktree root:
``NUMBA_NUM_THREADS=1 python benchmarks/finite_size_timing.py [N ...] [--seeds K]``.

Each size runs in a fresh child process (so its peak resident memory, VmHWM, is that task's):
the child loads the Numba caches with a tiny task, reads its resident memory, then runs K seeds
of the task exactly as a campaign worker does (``pipeline.execute.run_task`` with the campaign
defaults and the paper's parameters) and prints the wall time of each seed and the peak
resident memory above the warmed-up process. The campaign estimate is the sum over sizes of
(mean seconds per task x seeds) / workers. Timings on a shared machine are only comparable
within one run; the lead measures on a quiet machine.
"""
from __future__ import annotations

import json
import subprocess
import sys

CHILD = r"""
import json, sys, time
from pipeline.campaign import defaults
from pipeline.execute import run_task

def vm(field):
    for line in open("/proc/self/status"):
        if line.startswith(field):
            return int(line.split()[1]) * 1024
    return 0

n, seeds = int(sys.argv[1]), int(sys.argv[2])
p = defaults("linear")
p.update(lattice="random", E=100e6, eta=0.0083, Y=1e5, eps_p=100.0, eps_m=2.0)
run_task("linear", dict(p, N=64, seed=0), "warm")
base = vm("VmRSS")
times, statuses = [], []
for seed in range(seeds):
    t = time.perf_counter()
    r = run_task("linear", dict(p, N=n, seed=seed), "bench")
    times.append(time.perf_counter() - t)
    statuses.append(r["status"])
print(json.dumps({"N": n, "times": times, "statuses": statuses,
                  "peak_above_process": vm("VmHWM") - base, "process": base}))
"""


def measure(n: int, seeds: int) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(seeds)], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv):
    seeds = 2
    if "--seeds" in argv:
        i = argv.index("--seeds")
        seeds = int(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    sizes = [int(a) for a in argv] or [128, 512, 2048, 8192, 32768, 65536]
    print(f"{'N':>8} {'s/task (mean)':>14} {'min':>7} {'max':>7} {'peak MB':>8}  statuses")
    for n in sizes:
        r = measure(n, seeds)
        t = r["times"]
        print(f"{n:>8} {sum(t) / len(t):>14.3f} {min(t):>7.3f} {max(t):>7.3f} "
              f"{r['peak_above_process'] / 1e6:>8.0f}  {','.join(sorted(set(r['statuses'])))}",
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
