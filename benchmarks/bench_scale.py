"""One force-field evaluation at scale: first call, warm calls and peak memory, each N in a fresh
process (so the first call and the peak RSS are those of a real run).

    python benchmarks/bench_scale.py [--n 262144 1048576] [--threads 1] [--accuracy 1e-5]
        [--lattice random|bcc] [--json PATH]

System: N uniformly random unit z-dipoles at unit density (or BCC with 0.05 displacements),
tin-foil, parameters from ``dipolar.tune`` at the accuracy (relative to ``force_scale``), the
package's defaults (the Numba cache warm from an earlier run: compile time is not counted).
Reported per N: the first evaluation's wall time, the median of the warm ones, peak RSS of the
process (``ru_maxrss``) and the RSS after the evaluations, and the CPU times of the calls (robust
to other load on a shared machine; on one thread they are the compute time); then the fit peak = a + b N over the
sizes run and the largest N whose peak fits 16 GiB by that fit.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, os, resource, sys, time
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
sys.path.insert(0, {root!r})
import numba, numpy as np
numba.set_num_threads({threads})
from kernel import dipolar
from pipeline.bench.systems import bcc_system, random_system
n, lattice = {n}, {lattice!r}
if lattice == "random":
    pos, mu, box = random_system(n, seed=0)
else:
    pos, mu, box = bcc_system(round((n / 2) ** (1 / 3)), seed=0)
    n = len(mu)
p = dipolar.tune(box, n, 1.0, accuracy={accuracy}, prefactor=1.0)
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**30
before = rss()
times, cpu = [], []
for k in range({calls}):
    c0 = time.process_time()
    t0 = time.perf_counter()
    r = dipolar.dipolar(pos, mu, box, params=p, boundary="tinfoil", prefactor=1.0)
    times.append(time.perf_counter() - t0)
    cpu.append(time.process_time() - c0)
    del r
print(json.dumps(dict(n=n, lattice=lattice, threads={threads}, first_s=times[0],
                      warm_s=float(np.median(times[1:])), warm_all_s=times[1:], first_cpu_s=cpu[0],
                      warm_cpu_s=float(np.median(cpu[1:])),
                      peak_rss_gib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
                      rss_before_gib=before, rss_after_gib=rss(), load=list(os.getloadavg()),
                      params=dict(alpha=p.alpha, r_cut=p.r_cut, mesh=list(p.mesh), order=p.order))))
"""


def run(n, *, threads, accuracy, lattice, calls):
    code = CHILD.format(root=str(ROOT), threads=threads, n=n, lattice=lattice, accuracy=accuracy,
                        calls=calls)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"N = {n}: {r.stderr.strip()[-800:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2**18, 2**20])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--accuracy", type=float, default=1e-5)
    ap.add_argument("--lattice", choices=["random", "bcc"], default="random")
    ap.add_argument("--calls", type=int, default=4, help="evaluations per process (first + warm)")
    ap.add_argument("--json", metavar="PATH")
    a = ap.parse_args(argv)
    out = []
    for n in a.n:
        r = run(n, threads=a.threads, accuracy=a.accuracy, lattice=a.lattice, calls=a.calls)
        out.append(r)
        print(f"N = {r['n']:9d} {r['lattice']}, {r['threads']} thread(s): first {r['first_s']:.2f} s, "
              f"warm {r['warm_s']:.2f} s (first / warm {r['first_s'] / r['warm_s']:.2f}); CPU first "
              f"{r['first_cpu_s']:.2f} s, warm {r['warm_cpu_s']:.2f} s (first / warm "
              f"{r['first_cpu_s'] / r['warm_cpu_s']:.2f}); peak RSS "
              f"{r['peak_rss_gib']:.3f} GiB, after {r['rss_after_gib']:.3f} GiB; {r['params']}; "
              f"load {[round(x, 2) for x in r['load']]}", flush=True)
    if len(out) >= 2:
        import numpy as np
        b, a0 = np.polyfit([r["n"] for r in out], [r["peak_rss_gib"] for r in out], 1)
        print(f"peak RSS ~ {a0:.3f} GiB + {b * 2**30 / 1e3:.2f} kB x N: 16 GiB holds N <= "
              f"{(16 - a0) / b:.3g} at accuracy {a.accuracy:g}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
