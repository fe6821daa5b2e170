"""Force-field benchmark: speed and accuracy of the dipolar energy + forces + virial.

``python -m pipeline bench [--json PATH] [--quick] [--parts ...]`` (``add_arguments`` and
``main`` for the command line). Parts:

1. main: the issue's table, BCC N = 1024 and 8192 (lattice constant 1, reduced units,
   prefactor 1, unit z-dipoles, each site moved by 0.05 in a random direction, tin-foil) at RMS
   relative force errors 1e-4 and 1e-6 (RMS |dF| / RMS |F| against a converged plain-Ewald
   reference), on 1 and 2 Numba threads. Our SPME parameters are refined against the reference
   (``timing.tune_for_target``); first, where the time goes: the per-stage breakdown on 1 thread
   (``timing.stage_ms``). When LAMMPS can be started (``pip install "electrostriction[bench]"``)
   pppm/dipole is timed on the same systems with 1 and 2 MPI ranks, its settings scanned for the
   fastest at a measured error within the target (scan cached, ``lammps``), interleaved with
   ours in ROUNDS_MIN-ROUNDS rounds (as many as LAMMPS_ROW_SECONDS allows): medians and the
   median of the per-round ratios.
2. scaling: time per evaluation and memory vs N (BCC) on the first thread count.
3. calibrate, safety (``calibration``): the data behind the error estimates.

The machine may be shared: medians, ratios within one run, and the load averages in the output.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numba
import numpy as np

from kernel.dipolar import tuning

from . import calibration, child, lammps
from .systems import MAIN_SYSTEMS, SYSTEMS, TARGETS, bcc_system, reference, rms
from .timing import (SETTLE_SECONDS, STAGES, dipolar_sum, passive_threads, pme_settings,
                     retain_heap, stage_ms, thread_cpu, timeit, tune_for_target)

ROUNDS = 5  # interleaved rounds of ours and LAMMPS per row and thread count (median of their ratios)
LAMMPS_REPEATS = 5  # timed repeats of a setting in one LAMMPS job
ROUNDS_MIN = 3  # ... fewer where a LAMMPS job is slow, down to this:
LAMMPS_ROW_SECONDS = 40.0  # the LAMMPS jobs of a row's rounds after the pick take about this long
# (each job sets pppm/dipole up again: 22 s of a 26 s job at BCC N = 8192, 1e-6, 1 rank)
SCALING_CELLS = (2, 3, 4, 6, 8, 11, 16, 22, 26, 32, 40, 50, 64, 81)


def _print(*a):
    print(*a, flush=True)


def _load():
    return [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None


def _lammps_pick(side, name, pos, box, ref, target, ranks):
    """(scan, its source, best setting, its timing, seconds of one job per setting) on ``ranks``
    ranks: the PICK_CANDIDATES fastest passing settings of the 1-rank scan timed in one MPI job,
    the fastest whose error measured in that job meets the target kept; a stored scan none of
    whose candidates meets it here is run again."""
    scan, source = side.scan(name, pos, box, ref.forces, target)
    while True:
        if not scan["passing"]:
            raise RuntimeError(f"no scanned LAMMPS setting met the target {target:g} "
                               f"({len(scan['tried'])} tried)")
        cands = scan["passing"][:lammps.PICK_CANDIDATES]
        t0 = time.perf_counter()
        runs = side.time(pos, box, ref.forces, target, cands, ranks, LAMMPS_REPEATS)
        job_s = (time.perf_counter() - t0) / len(cands)
        ok = [k for k in range(len(runs)) if runs[k]["error"] <= target]
        if ok:
            best = min(ok, key=lambda k: np.median(runs[k]["ms"]))
            return scan, source, cands[best], runs[best], job_s
        if source == "run now":
            raise RuntimeError(f"the scan's passing LAMMPS settings missed the target {target:g} "
                               "when timed")
        scan, source = side.scan(name, pos, box, ref.forces, target, rescan=True)


def _row(args, side, name, pos, mu, box, ref, ref_set, target, threads, picks, records):
    numba.set_num_threads(threads)
    prm, err, f, first, e_first = tune_for_target(pos, mu, box, target, ref, extra=picks)
    picks.append((prm, err, f))
    _print(f"  target {target:g}, {threads} thr: tune_spme pick {pme_settings(first)} -> error "
           f"{e_first:.2e}; chosen (tune accuracy x{f[0]:g}, rec_scale {f[1]:g}) "
           f"{pme_settings(prm)} -> error {err:.2e}")
    st, tc = _where_the_time_goes(pos, mu, box, prm, threads)
    reps = args.repeats if len(mu) < 4000 else max(3, args.repeats // 2)
    ours, theirs, ratios, cpu, theirs_cpu = [], [], [], [], []
    lm = None
    if side is not None:
        try:
            scan, source, setting, first_run, job_s = _lammps_pick(side, name, pos, box, ref,
                                                                   target, threads)
        except (RuntimeError, OSError, ValueError) as exc:
            _print(f"    lammps: not timed for this row: {exc}")
            side = None
    if side is not None:
        lm = {"setting": setting, "source": source, "scanned": len(scan["tried"]),
              "passing": len(scan["passing"]), "error": first_run["error"]}
    # the pick's job is the first round's LAMMPS timing; the later rounds' jobs fit the budget
    rounds = 1 if side is None else int(np.clip(LAMMPS_ROW_SECONDS // job_s + 1, ROUNDS_MIN, ROUNDS))
    for k in range(rounds):
        wall, c = timeit(lambda: dipolar_sum(pos, mu, box, prm), repeats=reps, settle=SETTLE_SECONDS)
        ours += wall
        cpu.append(c)
        if side is not None:
            r = first_run if k == 0 else side.time(pos, box, ref.forces, target, [lm["setting"]],
                                                   threads, LAMMPS_REPEATS)[0]
            theirs += r["ms"]
            theirs_cpu += r.get("cpu_ms", [])
            ratios.append(float(np.median(r["ms"]) / np.median(wall)))
    med = float(np.median(ours))
    rec = dict(system=name, n=len(mu), engine="pme", target=target, threads=threads, median_ms=med,
               min_ms=float(np.min(ours)), max_ms=float(np.max(ours)), error=err,
               settings={**pme_settings(prm), "tune_factor": f, "cpu_ms": float(np.median(cpu)),
                         "reference": ref_set}, stages_ms=st, thread_cpu=tc, load=_load())
    line = f"    pme  {threads} thr: median {med:8.2f} ms [{rec['min_ms']:.2f}-{rec['max_ms']:.2f}] error {err:.2e}"
    if side is not None:
        lmed = float(np.median(theirs))
        rec["lammps"] = dict(median_ms=lmed, min_ms=float(np.min(theirs)), max_ms=float(np.max(theirs)),
                             error=lm["error"], ranks=threads, cutoff=lm["setting"]["cutoff"],
                             lammps_accuracy=lm["setting"]["accuracy"], order=lammps.ORDER,
                             scan_source=lm["source"], scanned=lm["scanned"], passing=lm["passing"],
                             round_ratios=ratios,
                             cpu_ms=float(np.median(theirs_cpu)) if theirs_cpu else None)
        rec["ratio"] = float(np.median(ratios))
        if threads == 1 and theirs_cpu:  # one thread, one rank: CPU time is robust to other load
            rec["cpu_ratio"] = float(np.median(theirs_cpu) / np.median(cpu))
        line += (f"\n    lammps {threads} rank(s): median {lmed:8.2f} ms  error {lm['error']:.2e}  "
                 f"cutoff {lm['setting']['cutoff']} accuracy {lm['setting']['accuracy']:.3g} "
                 f"(scan: {lm['source']}) -> LAMMPS / ours x{rec['ratio']:.2f} "
                 f"(rounds {', '.join(f'{r:.2f}' for r in ratios)})"
                 + (f"; CPU ms {rec['lammps']['cpu_ms']:.2f} vs ours {np.median(cpu):.2f}: x{rec['cpu_ratio']:.2f}"
                    if "cpu_ratio" in rec else ""))
    _print(line + f"  load {rec['load']}")
    records.append(rec)
    return rec


def _where_the_time_goes(pos, mu, box, prm, threads):
    """Print and return (stage ms on 1 thread or None, per-thread CPU dict or None): on 1 thread
    the stage-by-stage CPU breakdown (``timing.stage_ms``); on more, the CPU each thread spent
    per evaluation in the chosen way and the run-queue wait (``timing.thread_cpu``)."""
    if threads == 1:
        st = stage_ms(pos, mu, box, prm)
        tot = st["total"]
        _print(f"    where the time goes (1 thr, CPU stage by stage, total {tot:.2f} ms): "
               + ", ".join(f"{k} {st[k]:.2f} ({100 * st[k] / tot:.0f} %)" for k in (*STAGES, "other")))
        return st, None
    fn = lambda: dipolar_sum(pos, mu, box, prm)  # noqa: E731
    fn()
    cpu, wait = thread_cpu(fn, repeats=20 if len(mu) < 4000 else 5)
    if cpu is None:
        return None, None
    way = {True: "concurrent", False: "stage-wise", None: "measured choice"}[prm.concurrent]
    _print(f"    where the time goes ({threads} thr, {way}): CPU per thread per evaluation "
           + ", ".join(f"{c:.2f}" for c in cpu) + f" ms (busiest {cpu[0]:.2f} ms: the wall time of "
           f"a quiet machine is at least that); run-queue wait {wait:.2f} ms (other load: wall "
           "times on this machine are not thread scaling)")
    return None, {"cpu_ms": cpu, "runqueue_wait_ms": wait, "way": way}


def run_main(args, records):
    version = None if args.no_lammps else lammps.probe()
    side = lammps.LammpsSide(version, cache=args.lammps_cache, rescan=args.lammps_rescan) \
        if version else None
    _print("== main table: energy+forces+virial, tin-foil, reduced units ==")
    _print(f"LAMMPS: {'version ' + version + ', scans cached in ' + str(side.cache) if side else 'not timed (pip install electrostriction[bench], or --no-lammps)'}")
    rows = []
    for name in (["bcc1024"] if args.quick else args.systems):
        nc, ca = SYSTEMS[name]
        pos, mu, box = bcc_system(nc, c_over_a=ca, seed=args.seed)
        t0 = time.perf_counter()
        ref, ref_set = reference(pos, mu, box)
        _print(f"\n{name}: N={len(mu)} box={np.round(box, 4).tolist()} RMS|F|={rms(ref.forces):.4g} "
               f"reference plain Ewald {ref_set} ({time.perf_counter() - t0:.1f} s)")
        for target in args.targets:
            picks = []
            for threads in args.threads:
                rows.append(_row(args, side, name, pos, mu, box, ref, ref_set, target, threads,
                                 picks, records))
    _print("\n  summary (medians; LAMMPS / ours: median of the interleaved rounds' ratios):")
    _print(f"  {'system':8s} {'target':>7s} {'thr':>3s} {'ours ms':>8s} {'error':>9s} {'lammps ms':>9s}"
           f" {'error':>9s} {'ratio':>6s}")
    for r in rows:
        lmr = r.get("lammps") or {}
        _print(f"  {r['system']:8s} {r['target']:7.0e} {r['threads']:3d} {r['median_ms']:8.2f} "
               f"{r['error']:9.2e} {lmr.get('median_ms', float('nan')):9.2f} "
               f"{lmr.get('error', float('nan')):9.2e} {r.get('ratio', float('nan')):6.2f}")
    return version


def current_rss_mib():
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return float("nan")


def run_scaling(args, records):
    _print(f"\n== scaling: BCC, tune_spme accuracy {args.scaling_accuracy:g} (relative to force_scale), "
           f"{args.threads[0]} thread(s) ==")
    numba.set_num_threads(args.threads[0])
    out = []
    for nc in SCALING_CELLS:
        n = 2 * nc**3
        if n > args.max_n:
            break
        pos, mu, box = bcc_system(nc, seed=args.seed)
        prm = tuning.tune_spme(box, n, 1.0, accuracy=args.scaling_accuracy, prefactor=1.0)
        wall, cpu = timeit(lambda: dipolar_sum(pos, mu, box, prm),
                           repeats=max(3, args.repeats if n < 20000 else 3), warmup=1)
        med = float(np.median(wall))
        rss = current_rss_mib()
        _print(f"  N={n:8d}  pme {med:10.2f} ms  {1e3 * med / n:6.2f} us/particle  RSS {rss:7.1f} MiB  "
               f"{pme_settings(prm)}")
        out.append((n, med))
        records.append(dict(system=f"scaling-bcc{n}", n=n, engine="pme", target=args.scaling_accuracy,
                            threads=args.threads[0], median_ms=med, min_ms=float(np.min(wall)),
                            max_ms=float(np.max(wall)), error=None,
                            settings={**pme_settings(prm), "rss_mib": rss, "cpu_ms": cpu}))
    if len(out) >= 2:
        big = [o for o in out if o[0] >= 2000]
        if len(big) >= 2:
            ex = float(np.polyfit(np.log([o[0] for o in big]), np.log([o[1] for o in big]), 1)[0])
            _print(f"  fitted exponent t ~ N^a for N >= 2000: a = {ex:.3f}")


def _json_clean(x):
    """Strict JSON: NaN -> null, tuples -> lists, NumPy scalars -> Python."""
    if isinstance(x, dict):
        return {k: _json_clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def add_arguments(ap: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The benchmark's options on ``ap`` (the CLI's ``bench`` sub-command)."""
    ap.add_argument("--json", metavar="PATH", help="write the run (meta data and every record) as JSON")
    ap.add_argument("--quick", action="store_true", help="bcc1024 only, fewer repeats")
    ap.add_argument("--systems", nargs="+", default=list(MAIN_SYSTEMS), choices=sorted(SYSTEMS),
                    help="systems of the main table (default: %(default)s)")
    ap.add_argument("--targets", nargs="+", type=float, default=list(TARGETS),
                    help="RMS relative force errors of the main table (default: %(default)s)")
    ap.add_argument("--parts", nargs="+", default=None,
                    choices=["main", "scaling", "calibrate", "safety"],
                    help="parts to run (default: main, and scaling with --scaling)")
    ap.add_argument("--scaling", action="store_true", help="also the scaling part up to --max-n")
    ap.add_argument("--max-n", type=int, default=65536, help="largest N of the scaling part")
    ap.add_argument("--scaling-accuracy", type=float, default=1e-5,
                    help="tune_spme accuracy (relative to force_scale) of the scaling part")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="Numba thread counts")
    ap.add_argument("--repeats", type=int, default=None, help="timed evaluations per round")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-lammps", action="store_true", help="do not time LAMMPS even if installed")
    ap.add_argument("--lammps-cache", metavar="PATH", default=None,
                    help=f"JSON cache of the LAMMPS settings scans (default {lammps.default_cache()})")
    ap.add_argument("--lammps-rescan", action="store_true",
                    help="scan LAMMPS's settings again (the cache entries are replaced)")
    ap.add_argument("--no-retain-heap", action="store_true",
                    help="leave glibc's default heap trimming (see timing.retain_heap)")
    return ap


def _meta(args, lammps_version, t0):
    from pipeline.store import provenance
    return {"date": provenance.utc_now(), "machine": {"node": platform.node(),
            "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count()},
            "revision": provenance.code_revision(), "versions": provenance.package_versions(),
            "lammps": lammps_version, "threads": args.threads, "seconds": time.perf_counter() - t0,
            "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY"), "load_end": _load(),
            "argv": sys.argv[1:]}


def _run_parts(args, parts, records):
    """The parts in order; the LAMMPS version (None if not timed)."""
    version = None
    numba.set_num_threads(args.threads[0])
    cost = tuning.calibrate_cost()
    _print(f"cost model measured on this machine ({args.threads[0]} thread, CPU ms): "
           + ", ".join(f"{k}={v:.3g}" for k, v in cost.items()))
    if "calibrate" in parts:
        calibration.run_calibrate(args, records)
    if "safety" in parts:
        calibration.run_safety(args, records)
    if "main" in parts:
        version = run_main(args, records)
    if "scaling" in parts:
        run_scaling(args, records)
    return version


def main(args) -> int:
    """Run the benchmark with parsed ``args`` (``add_arguments``); 0 on success."""
    if args.repeats is None:
        args.repeats = 5 if args.quick else 11
    parts = args.parts or (["main", "scaling"] if args.scaling else ["main"])
    maxt = numba.config.NUMBA_NUM_THREADS
    bad = [t for t in args.threads if not 1 <= t <= maxt]
    if bad:
        print(f"error: --threads {bad} outside 1..{maxt} (NUMBA_NUM_THREADS)", file=sys.stderr)
        return 2
    passive_threads()
    heap = False if args.no_retain_heap else retain_heap()
    _print(f"bench: {platform.node()} {platform.processor() or platform.machine()} cpus={os.cpu_count()} "
           f"numba {numba.__version__} numpy {np.__version__} threads {args.threads} "
           f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')} retain_heap={heap} load {_load()}")
    records, version = [], None
    t0 = time.perf_counter()
    old = numba.get_num_threads()
    try:
        with child.sigterm_raises():  # `kill PID` unwinds like Ctrl-C: the LAMMPS child is ended
            version = _run_parts(args, parts, records)
    finally:
        numba.set_num_threads(old)
    _print(f"\nbench done in {time.perf_counter() - t0:.0f} s, load {_load()}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(_json_clean({"meta": _meta(args, version, t0), "records": records}), fh, indent=1)
        _print(f"wrote {len(records)} records to {args.json}")
    return 0


def cli(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline bench", description=__doc__.split("\n\n")[0])
    return main(add_arguments(ap).parse_args(argv))


if __name__ == "__main__":
    sys.exit(cli())
