"""The quasi-static solver's last failures of fig6-strong (issue 17), run as the strain scene runs
them: status, strain, pairs held, force calls, CPU and wall seconds per task.

Run from the repository root (nothing happens at import):

    python benchmarks/strong_stall.py [random:300:100e6:4 random:300:150e6:6 ...]

Each argument is lattice:Y:E:seed of a task of campaigns/fig6-strong.yaml (default: the three
that failed before kernel/solvers/escape.py and bracket._recheck). Measured on the shared
2-core machine (loaded: wall 3-6 times CPU), NUMBA_NUM_THREADS=1:

    random, Y = 300 Pa    before                            after
    100 MV/m, seed 4      not-converged (stall, 1.7e-14 N)       contact +1.7355 %, 363 pairs, 10.3 s
    150 MV/m, seed 6      clamped (lam -> 1.0201)            contact +2.1277 %, 503 pairs, 11.1 s
    150 MV/m, seed 12     clamped (lam -> 1.0252)            contact +2.6475 %, 534 pairs, 16.1 s
    (CPU seconds per task: model build, linear warm start and solve)
"""
from __future__ import annotations

import sys
import time

DEFAULT = ("random:300:100e6:4", "random:300:150e6:6", "random:300:150e6:12")


def _task(tasks, spec):
    lat, y, e, seed = spec.split(":")
    y, e, seed = float(y), float(e), int(seed)
    for t in tasks:
        p = t.params
        if (p["lattice"] == lat and p["Y"] == y and abs(p["E"] - e) < 1
                and (lat != "random" or p["seed"] == seed)):
            return t
    raise SystemExit(f"no fig6-strong task {spec}")


def main(specs):
    from pipeline import api
    from pipeline.scenes import common
    from pipeline.scenes import strain as scene
    tasks = api.expand(api.load_campaign("campaigns/fig6-strong.yaml"))
    for spec in specs:
        p = _task(tasks, spec).params
        cpu, wall = time.process_time(), time.perf_counter()
        res, out = scene.solve(p, common.structure(p), record=False)
        print(f"{spec:22s} {res.status:14s} strain {out['strain']:+.6e} pairs "
              f"{out['n_contacts']:5.0f} force calls {out['n_force_evals']:6.0f} "
              f"cpu {time.process_time() - cpu:6.1f} s wall {time.perf_counter() - wall:6.1f} s",
              flush=True)
        if res.status not in ("converged", "contact"):
            print("   ", res.message[:300])


if __name__ == "__main__":
    main(sys.argv[1:] or DEFAULT)
