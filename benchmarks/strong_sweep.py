"""The strong-coupling sweep through the kernel API: every quasistatic task's status, strain,
pairs held and time (issue 17, item 2 "Done when").

Run from the repository root (nothing happens at import):

    python benchmarks/strong_sweep.py [--n 128 512 1024] [--seeds 2] [--seeds-1024 16]
        [--fields 25 50 100 150 200 250] [--boundaries vacuum-box-center tinfoil]
        [--lattices sc bcc fcc] [--Y 300] [--accuracy 1e-5] [--workers 1]

Each task is built as the strain scene builds it (pipeline/scenes.py ``_model``/``_solve``):
``lattice.make_structure`` (random: ``n_particles``; lattices: the cells nearest to N),
``forcefield.build_model`` with the paper's parameters (eta 0.0083, eps_p 100, eps_m 2,
sigma 200 nm) and the soft matrix Y = 300 Pa, the linear-response warm start for random
structures, then ``solvers.solve_strain(method="quasistatic")`` with the campaign's default
budget (max_force_evals 1e6, max_task_seconds 3600) and every other option at its default.
Times are per task (model build, warm start and solve), wall clock; several workers share the
machine's cores (say how many when quoting times).

Printed: one line per task (status, strain +- error, pairs held, force calls, Newton steps,
wall and CPU seconds; the message for a status that is not an equilibrium), then per size and
boundary the status counts, the strain per field (mean +- standard error over seeds, equilibria
only), the median pairs held and the median and largest task time (wall and CPU).

The timing of a campaign run through the pipeline (every record keeps its wall and CPU time):

    python benchmarks/strong_sweep.py --store /work/strong-results [--campaign fig6-strong]
        [--target-task "random 1024 300 250"]

prints per (lattice, N, Y, E) the status counts and the median and largest wall and CPU times,
the median and largest of the target task group (random N = 1024, Y = 300 Pa, 250 MV/m by
default), and the summed task CPU time over 2 workers (the campaign's time on 2 free cores).
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time
from collections import Counter, defaultdict

import numpy as np

PAPER = dict(eta=0.0083, eps_p=100.0, eps_m=2.0, sigma=200e-9)
BUDGET = dict(max_force_evals=1_000_000, max_seconds=3600.0)
EQUILIBRIA = frozenset({"converged", "contact"})


def _structure(kind, n, seed):
    from kernel import lattice
    from kernel.constants import GAMMA
    if kind == "random":
        return lattice.make_structure("random", eta=PAPER["eta"], sigma=PAPER["sigma"],
                                      n_particles=n, seed=seed)
    cells = max(1, round((n / GAMMA[kind]) ** (1 / 3)))
    return lattice.make_structure(kind, eta=PAPER["eta"], sigma=PAPER["sigma"], n_cells=cells,
                                  seed=seed)


def run_task(task):
    """(task, outcome dict) of one (kind, N, E [V/m], seed, boundary, Y [Pa], accuracy)."""
    from kernel import forcefield as ff
    from kernel import linear, solvers
    kind, n, e, seed, boundary, y, accuracy = task
    t0, c0 = time.perf_counter(), time.process_time()
    s = _structure(kind, n, seed)
    m = ff.build_model(s, E=e, Y=y, eps_p=PAPER["eps_p"], eps_m=PAPER["eps_m"],
                       boundary=boundary, accuracy=accuracy)
    options = dict(BUDGET)
    if kind == "random":
        options["initial_displacement"] = linear.warm_start(m)
    r = solvers.solve_strain(m, method="quasistatic", **options)
    return task, {"status": r.status, "strain": r.strain, "strain_err": r.strain_err,
                  "n_contacts": r.n_contacts, "n": m.n, "calls": r.n_force_evals,
                  "newton": r.details.get("n_relax_steps", 0), "seconds": time.perf_counter() - t0,
                  "cpu": time.process_time() - c0,
                  "message": r.message}


def _line(task, out):
    kind, n, e, seed, boundary, _, _ = task
    head = (f"{kind:6s} N={out['n']:5d} E={e / 1e6:5.0f} MV/m seed={seed:2d} {boundary:18s} "
            f"{out['status']:13s}")
    if out["status"] in EQUILIBRIA:
        head += f" strain {out['strain']:+.4e} +- {out['strain_err']:.1e}"
    else:
        head += " " * 30
    head += (f" pairs {out['n_contacts']:4d} calls {out['calls']:6d} newton "
             f"{out['newton']:5d} {out['seconds']:7.1f} s wall {out['cpu']:7.1f} s CPU")
    if out["status"] not in EQUILIBRIA:
        head += f"\n      {out['message'][:400]}"
    return head



def _summary(results):
    groups = defaultdict(list)
    for task, out in results:
        groups[(task[0], out["n"], task[4])].append((task, out))
    for (kind, n, boundary), rows in sorted(groups.items()):
        counts = Counter(o["status"] for _, o in rows)
        times = [o["seconds"] for _, o in rows]
        cpus = [o["cpu"] for _, o in rows]
        pairs = [o["n_contacts"] for _, o in rows if o["status"] in EQUILIBRIA]
        print(f"\n{kind} N = {n}, {boundary}: {len(rows)} tasks, status "
              f"{dict(sorted(counts.items()))}; time median {statistics.median(times):.1f} s, "
              f"max {max(times):.1f} s (CPU median {statistics.median(cpus):.1f} s, max "
              f"{max(cpus):.1f} s); pairs held (equilibria) median "
              f"{statistics.median(pairs) if pairs else float('nan'):.0f}")
        by_e = defaultdict(list)
        for task, o in rows:
            if o["status"] in EQUILIBRIA:
                by_e[task[2]].append((o["strain"], o["n_contacts"] / o["n"]))
        for e in sorted(by_e):
            v = np.array([a for a, _ in by_e[e]])
            held = np.array([b for _, b in by_e[e]])
            sem = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
            print(f"    E = {e / 1e6:5.0f} MV/m: strain {100 * v.mean():+8.3f} % +- "
                  f"{100 * sem:.3f} % ({len(v)} equilibria), pairs / N {held.mean():.2f}")


def _records(store, campaign):
    """(params, status, n_contacts, wall [s], cpu [s]) of every task record of ``campaign`` in
    the results directory ``store``."""
    import json
    from pathlib import Path
    import xarray as xr
    files = sorted(Path(store, "tasks").glob("*.nc"))
    if campaign:      # records are shared by campaigns: the campaign's own task keys
        from pipeline.api import as_campaign
        from pipeline.campaign.expand import expand
        keys = {t.key for t in expand(as_campaign(campaign))}
        files = [f for f in files if f.stem in keys]
    rows = []
    for f in files:
        with xr.open_dataset(f) as d:
            p = json.loads(d.attrs["task_json"])["params"]
            rows.append((p, d.attrs["status"], float(d["n_contacts"]),
                         float(d.attrs["wall_time"]), float(d.attrs["cpu_time"])))
    return rows


def store_timing(store, campaign, target):
    """Print the timing of a campaign's records (module docstring)."""
    rows = _records(store, campaign)
    groups = defaultdict(list)
    for p, status, pairs, wall, cpu in rows:
        groups[(p["lattice"], int(p["N"]), p["Y"], p["E"])].append((status, pairs, wall, cpu))
    for (kind, n, y, e), g in sorted(groups.items()):
        walls, cpus = [w for *_, w, _ in g], [c for *_, c in g]
        counts = dict(sorted(Counter(st for st, *_ in g).items()))
        print(f"{kind:6s} N={n:5d} Y={y:8g} Pa E={e / 1e6:4.0f} MV/m {len(g):3d} tasks {counts} "
              f"pairs median {statistics.median(p for _, p, *_ in g):5.0f}  wall median "
              f"{statistics.median(walls):6.1f} max {max(walls):6.1f} s  CPU median "
              f"{statistics.median(cpus):6.1f} max {max(cpus):6.1f} s")
    kind, n, y, e = target.split()
    g = groups.get((kind, int(n), float(y), float(e) * 1e6), [])
    if g:
        walls, cpus = [w for *_, w, _ in g], [c for *_, c in g]
        print(f"\ntarget {target} ({len(g)} tasks): wall median {statistics.median(walls):.1f} "
              f"s, max {max(walls):.1f} s; CPU median {statistics.median(cpus):.1f} s, max "
              f"{max(cpus):.1f} s")
    total = sum(r[4] for r in rows)
    print(f"{len(rows)} records: summed task CPU {total:.0f} s = {total / 60:.1f} min; over 2 "
          f"workers {total / 120:.1f} min; summed task wall {sum(r[3] for r in rows) / 60:.1f} min")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python benchmarks/strong_sweep.py",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[128, 512, 1024])
    ap.add_argument("--seeds", type=int, default=2, help="seeds 0..k-1 below N = 1024")
    ap.add_argument("--seeds-1024", type=int, default=16, help="seeds at N >= 1024")
    ap.add_argument("--fields", type=float, nargs="+", default=[25, 50, 100, 150, 200, 250],
                    help="fields [MV/m]")
    ap.add_argument("--boundaries", nargs="+", default=["vacuum-box-center", "tinfoil"])
    ap.add_argument("--lattices", nargs="*", default=[], help="sc bcc fcc at N = 1024 as well")
    ap.add_argument("--Y", type=float, default=300.0, help="host modulus [Pa]")
    ap.add_argument("--accuracy", type=float, default=1e-5)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--store", help="summarise the records of a results directory instead")
    ap.add_argument("--campaign", default="",
                    help="with --store: only this campaign's tasks (a file or bare name)")
    ap.add_argument("--target-task", default="random 1024 300 250",
                    help="with --store: the group 'lattice N Y[Pa] E[MV/m]' timed on its own")
    a = ap.parse_args(argv)
    if a.store:
        store_timing(a.store, a.campaign, a.target_task)
        return 0
    tasks = []
    for n in a.n:
        for seed in range(a.seeds_1024 if n >= 1024 else a.seeds):
            for e in a.fields:
                for b in a.boundaries:
                    tasks.append(("random", n, e * 1e6, seed, b, a.Y, a.accuracy))
    for kind in a.lattices:
        for e in a.fields:
            for b in a.boundaries:
                tasks.append((kind, 1024, e * 1e6, 0, b, a.Y, a.accuracy))
    run_task(("random", 128, 250e6, 0, a.boundaries[0], a.Y, a.accuracy))   # compile first
    print(f"{len(tasks)} tasks, {a.workers} worker(s), Y = {a.Y:g} Pa, accuracy "
          f"{a.accuracy:g}", flush=True)
    t0 = time.perf_counter()
    results = []
    if a.workers > 1:
        with mp.get_context("fork").Pool(a.workers) as pool:
            for task, out in pool.imap_unordered(run_task, tasks):
                results.append((task, out))
                print(_line(task, out), flush=True)
    else:
        for task in tasks:
            task, out = run_task(task)
            results.append((task, out))
            print(_line(task, out), flush=True)
    _summary(results)
    print(f"\nwall time {time.perf_counter() - t0:.0f} s for {len(tasks)} tasks")
    return 0


if __name__ == "__main__":
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # this checkout's kernel
    raise SystemExit(main())
