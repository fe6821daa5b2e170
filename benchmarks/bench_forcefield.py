"""Force-field benchmark: speed and accuracy of the dipolar energy + forces + virial.

``python -m pipeline bench [--json PATH] [--quick] [--scaling] [--max-n N]`` (or
``python benchmarks/bench_forcefield.py ...`` from a clone). Parts:

1. main table (the issue's systems): BCC N=1024, BCT N=1024 (c/a = 2 at the same volume), BCC
   N=8192; lattice constant 1 (reduced units, prefactor 1, all mu = 1 along z), each site moved by
   0.05 in a random direction, tin-foil. For RMS relative force errors 1e-4 and 1e-6 (RMS |dF| over
   RMS |F|, against a converged plain-Ewald reference) on 1 and 2 Numba threads: median and
   min-max wall ms of SPME (``dipolar.dipolar`` with ``PMEParams``: energy, forces, virial),
   the measured error and the parameters; plain Ewald on the N=1024 systems for scale; ratios
   against the anchor table of the issue (kept below as data) and, when LAMMPS can be started
   (``pip install -e ".[bench]"``), against LAMMPS pppm/dipole timed in the same run on the same
   systems with 1 and 2 MPI ranks, its cut-off and accuracy scanned for the least time at a
   measured error within the target (``benchmarks/bench_lammps.py``). OpenMM is not driven (its
   anchors are 50-70x slower than LAMMPS's, so it is never the fastest).
2. issue-2 bench: BCC (0.05 displacements) at N=1024 and N=9826, target 1e-5, 1 and 2 threads,
   with the N-scaling exponent between them.
3. scaling: time per evaluation and memory (tracemalloc peak of one evaluation, current RSS)
   vs N = 128 .. --max-n (BCC), fitted exponent; plain Ewald alongside for N <= 2662 (the data
   behind ``dipolar.choose_method``).
4. calibrate (``--parts calibrate``): measured SPME reciprocal error against the exact k-sum (the
   data behind ``estimates._REC_FIT``).
5. safety (``--parts safety``): measured real-space error against the Wang-Holm estimate on
   random and perturbed lattices (the data behind ``estimates.REAL_SAFETY``).

Parameters come from ``tuning.tune_spme`` (accuracy = target x RMS force / force_scale), refined against
the reference: the fastest (measured) pick of tune over accuracy factors 1/2..4 and
reciprocal-estimate scales 1 .. 0.2 whose measured error is <= 0.9 target (tune's reciprocal estimate is
calibrated on random positions and 2-5x pessimistic for perturbed lattices); both the plain
tune pick (with its error) and the chosen one are printed; the choice is made on each thread count
(on 2 threads small systems run real space and reciprocal concurrently, which moves the best
split). The machine may be shared: medians, and ratios within one run.
"""
from __future__ import annotations

import argparse
import ctypes
import dataclasses
import json
import math
import os
import platform
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numba
import numpy as np

from kernel import dipolar
from kernel.dipolar import estimates, kspace, real, spme, tuning

LAMMPS_DRIVER = Path(__file__).resolve().with_name("bench_lammps.py")


def passive_threads():
    """Numba's OpenMP layer spins idle threads by default; on a machine shared with other
    processes (the normal case for sweeps) a spinning thread holds a core while the thread it
    waits for is descheduled, and 2 threads ran 5-10x slower than 1 (96 ms vs 16 ms median, BCC
    N=1024); with passive waiting 2 threads were faster than 1. Set before the first parallel
    region runs; an explicit user setting wins."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def retain_heap() -> bool:
    """Ask glibc to keep freed memory in the process (no heap trimming; mmap only above 32 MiB).

    scipy.fft allocates its output (and pocketfft its scratch) on every call; with the default
    dynamic thresholds the heap top is trimmed and the MB-sized arrays page-fault again on every
    evaluation (N=8192, 72^3 mesh: ~2200 faults, 23.4 -> 19.5 ms reciprocal on 1 thread). A
    process setting like OMP_WAIT_POLICY (``passive_threads``); True if glibc accepted it."""
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc malloc.h
    return bool(libc.mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1 and libc.mallopt(M_MMAP_THRESHOLD, 32 << 20) == 1)


# --------------------------------------------------------------------------------------------
# Anchors: the issue's table (reduced units, BCC a = 1, random displacements 0.05, dipoles
# (0,0,1), tin-foil, RMS force error relative to the RMS force, 2-core machine).
ANCHOR_PROVENANCE = (
    "Timings quoted in the performance issue (2026-12-13): LAMMPS "
    "pppm/dipole (order 7) and ewald/disp, OpenMM AMOEBA PME, plain NumPy Ewald; measured by the "
    "issue author on a 2-core machine, not re-measured here. ms per energy+force evaluation.")
ANCHORS = [
    # system, engine, target, ms 1 thread, ms 2 threads
    ("bcc1024", "lammps pppm/dipole order 7", 1e-4, 9.98, 5.38),
    ("bcc1024", "lammps pppm/dipole order 7", 1e-6, 24.3, 13.9),
    ("bcc1024", "lammps ewald/disp", 1e-6, 26.5, 14.1),
    ("bcc1024", "openmm amoeba pme", 1e-6, 496.0, 507.0),
    ("bct1024", "lammps pppm/dipole order 7", 1e-4, 9.77, 5.42),
    ("bct1024", "lammps pppm/dipole order 7", 1e-6, 20.6, 12.0),
    ("bcc8192", "lammps pppm/dipole order 7", 1e-4, 81.6, 44.7),
    ("bcc8192", "lammps pppm/dipole order 7", 1e-6, 207.5, 114.0),
    ("bcc8192", "openmm amoeba pme", 1e-6, 2999.0, 2941.0),
    ("bcc1024", "plain numpy ewald", 1e-6, 73.5, 80.7),
]

SYSTEMS = {  # name: (BCC cells per axis, c/a)
    "bcc1024": (8, 1.0),
    "bct1024": (8, 2.0),
    "bcc8192": (16, 1.0),
}


def anchor_ms(system, target, threads):
    """[(engine, ms)] of the issue's table for one system, target and thread count."""
    col = 3 if threads == 1 else 4
    return [(a[1], a[col]) for a in ANCHORS if a[0] == system and a[2] == target and threads in (1, 2)]


# --------------------------------------------------------------------------------------------
# Systems and reference
def bcc_system(n_cells, *, c_over_a=1.0, displacement=0.05, seed=0):
    """BCC (BCT for c/a != 1) with 2 n^3 sites, a^2 c = 1, each site moved by `displacement`
    in a uniformly random direction; all mu = 1. Returns (positions, mu, box), reduced units."""
    a = c_over_a ** (-1.0 / 3.0)
    cell = np.array([a, a, a * c_over_a])
    g = np.arange(n_cells)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    s = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1).astype(float)
    sites = np.concatenate([s, s + 0.5]) * cell
    rng = np.random.default_rng(seed)
    v = rng.normal(size=sites.shape)
    v /= np.linalg.norm(v, axis=1)[:, None]
    box = n_cells * cell
    pos = (sites + displacement * v) % box
    return pos, np.ones(len(pos)), box


def reference(pos, mu, box):
    """Converged plain Ewald with exact erfc: r_cut = L_min/2, alpha r_cut = 6, k-space cut where
    exp(-k^2/4 alpha^2) = exp(-40). Returns (EFV, settings dict)."""
    rc = 0.5 * float(np.min(box)) * (1 - 1e-9)
    alpha = 6.0 / rc
    kc = 2.0 * alpha * math.sqrt(40.0)
    k_max = tuple(int(math.ceil(kc * L / (2 * math.pi))) for L in box)
    prm = dipolar.EwaldParams(alpha=alpha, r_cut=rc, k_max=k_max, exact=True)
    res = dipolar.dipolar(pos, mu, box, params=prm, boundary="tinfoil", prefactor=1.0)
    n = len(mu)
    est = math.hypot(estimates.real_force_error(box, n, 1.0, alpha=alpha, r_cut=rc, prefactor=1.0),
                     estimates.kspace_force_error(box, n, 1.0, alpha=alpha, k_max=k_max, prefactor=1.0))
    return res, {"alpha": alpha, "r_cut": rc, "k_max": list(k_max), "est_force_error": est}


def rms(a):
    return float(np.sqrt(np.mean(np.sum(a * a, axis=1))))


def rel_error(res, ref):
    return rms(res.forces - ref.forces) / rms(ref.forces)


# --------------------------------------------------------------------------------------------
# Timing
def timeit(fn, *, repeats, warmup=2):
    """Wall-clock ms of fn(): (median, min, max, median CPU ms of the process)."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        fn()
        wall.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.process_time() - c0))
    return float(np.median(wall)), float(np.min(wall)), float(np.max(wall)), float(np.median(cpu))


def pme_settings(p):
    return {"alpha": round(p.alpha, 6), "r_cut": round(p.r_cut, 6), "mesh": list(p.mesh),
            "order": p.order, "est_force_error": p.est_force_error, "tune_accuracy": p.accuracy,
            "concurrent": p.concurrent}


# refinement grid of tune_for_target: tune accuracy factors, reciprocal-estimate scales, and how
# many of the candidates (cheapest by the cost model first) are timed
REFINE_FACTORS = (0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0)
REFINE_REC_SCALES = (1.0, 0.5, 0.3, 0.2)
REFINE_TIMED = 10


def dipolar_sum(pos, mu, box, params):
    """Energy, forces and virial with the method of ``params`` (tin-foil, prefactor 1)."""
    return dipolar.dipolar(pos, mu, box, params=params, boundary="tinfoil", prefactor=1.0)


def tune_for_target(pos, mu, box, target, ref, *, refine=True, extra=()):
    """tuning.tune_spme at the target converted to the force_scale unit; then, if ``refine``, the fastest
    by measured time (min of 3, current thread count) of the REFINE_TIMED candidates cheapest by
    the cost model among accuracy x f (f in REFINE_FACTORS, 1/2 .. 4) and rec_scale (in
    REFINE_REC_SCALES) whose measured error is <= 0.9 target; on >= 2 threads each is timed both
    concurrent (real space and reciprocal one thread each) and stage-wise parallel.
    Returns (params, error, (f, rec_scale), first pick, its error)."""
    n = len(mu)
    mu_rms = float(np.sqrt(np.mean(mu**2)))
    acc0 = target * rms(ref.forces) / estimates.force_scale(box, n, mu_rms, prefactor=1.0)

    def trial(f, rs):
        p = tuning.tune_spme(box, n, mu_rms, accuracy=acc0 * f, prefactor=1.0, rec_scale=rs,
                             threads=numba.get_num_threads())
        return p, rel_error(dipolar_sum(pos, mu, box, p), ref)

    def speed(p):  # warm-up call: first use of a mesh/order fills caches (moduli, k-space factors)
        return timeit(lambda: dipolar_sum(pos, mu, box, p), repeats=5, warmup=1)[1]

    first, e_first = trial(1.0, 1.0)
    if not refine:
        return first, e_first, (1.0, 1.0), first, e_first
    cands = [(first, e_first, (1.0, 1.0))] if e_first <= 0.9 * target else []
    seen = {(first.alpha, first.r_cut, first.mesh, first.order)}
    for rs in REFINE_REC_SCALES:
        for f in REFINE_FACTORS:
            p, e = trial(f, rs)
            key = (p.alpha, p.r_cut, p.mesh, p.order)
            if e <= 0.9 * target and key not in seen:
                cands.append((p, e, (f, rs)))
            seen.add(key)
    if not cands:  # nothing met the target: tighten until it does
        f = 0.5
        while True:
            f /= 2
            p, e = trial(f, 1.0)
            if e <= 0.9 * target or f < 1e-3:
                return p, e, (f, 1.0), first, e_first
    # cheapest few by the cost model, then measured
    cands.sort(key=lambda c: c[0].est_time_ms)
    # plus ``extra`` (params, error, factors), e.g. the pick for another thread count
    chosen = cands[:REFINE_TIMED] + [e for e in extra if e[1] <= 0.9 * target]
    if numba.get_num_threads() >= 2:  # both ways of using the threads (same bits, so same error)
        chosen = [(dataclasses.replace(c[0], concurrent=m), c[1], c[2]) for c in chosen for m in (True, False)]
    timed = [(speed(c[0]), c) for c in chosen]
    best = min(timed, key=lambda t: t[0])[1]
    return best[0], best[1], best[2], first, e_first


# --------------------------------------------------------------------------------------------
# Optional external engines (timed in the same run when importable)
def _lammps_env():
    """Environment for the MPI driver: the PyPI ``lammps[mpi]`` wheel needs the venv's lib folder
    (libmpi) on LD_LIBRARY_PATH."""
    env = dict(os.environ)
    lib = os.path.join(sys.prefix, "lib")
    env["LD_LIBRARY_PATH"] = lib + (os.pathsep + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    env["OMP_NUM_THREADS"] = "1"
    return env


def _mpiexec():
    import shutil
    return shutil.which("mpiexec", path=os.path.dirname(sys.executable)) or shutil.which("mpiexec")


def external_engines():
    """{'lammps': bool, 'openmm': bool}: LAMMPS counts when the MPI driver can start it."""
    import importlib.util
    import subprocess
    out = {"lammps": False, "openmm": importlib.util.find_spec("openmm") is not None}
    if importlib.util.find_spec("lammps") is not None and _mpiexec():
        probe = ("from lammps import lammps; l = lammps(cmdargs=['-log', 'none', '-screen', 'none']); "
                 "print(l.has_style('kspace', 'pppm/dipole')); l.close()")
        try:
            r = subprocess.run([sys.executable, "-c", probe], env=_lammps_env(), capture_output=True,
                               text=True, timeout=120)
            out["lammps"] = r.returncode == 0 and r.stdout.strip().endswith("True")
        except (OSError, subprocess.SubprocessError):
            pass
    return out


_LAMMPS_SCANS: dict = {}


def _run_lammps_driver(pos, box, ref, target, ranks, repeats, candidates=None):
    import subprocess
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        sysf, outf = os.path.join(tmp, "sys.npz"), os.path.join(tmp, "out.json")
        np.savez(sysf, positions=pos, box=box, forces=ref.forces)
        cmd = [_mpiexec(), "-n", str(ranks), sys.executable, str(LAMMPS_DRIVER),
               "--system", sysf, "--target", str(target), "--out", outf, "--repeats", str(repeats)]
        if candidates is not None:
            candf = os.path.join(tmp, "candidates.json")
            with open(candf, "w") as fh:
                json.dump(candidates, fh)
            cmd += ["--candidates", candf]
        r = subprocess.run(cmd, env=_lammps_env(), capture_output=True, text=True, timeout=3600)
        if r.returncode != 0 or not os.path.exists(outf):
            raise RuntimeError(f"LAMMPS driver failed (exit {r.returncode}): {r.stderr.strip()[-400:]}")
        with open(outf) as fh:
            return json.load(fh)


def time_lammps(pos, mu, box, ref, target, threads, repeats):
    """LAMMPS pppm/dipole (order 7) on the same system with ``threads`` MPI ranks: cut-off and
    accuracy scanned once on one rank for the least time at a measured error <= target, then the
    four fastest passing settings re-timed on ``threads`` ranks (``bench_lammps.py``).
    Returns (median, min, max ms, measured error, settings)."""
    if not np.all(mu == 1.0):
        raise ValueError("the LAMMPS driver sets unit z-dipoles")
    key = (hash(pos.tobytes()), tuple(np.round(box, 9)), target)
    if key not in _LAMMPS_SCANS:
        _LAMMPS_SCANS[key] = _run_lammps_driver(pos, box, ref, target, 1, repeats)
    scan = _LAMMPS_SCANS[key]
    if not scan.get("passing"):
        raise RuntimeError(f"no scanned LAMMPS setting met the target {target:g}")
    res = scan if threads == 1 else _run_lammps_driver(pos, box, ref, target, threads, repeats,
                                                       candidates=scan["passing"])
    best = res["best"]
    settings = {"kspace": "pppm/dipole", "order": 7, "cutoff": best["cutoff"],
                "lammps_accuracy": best["accuracy"], "ranks": res["ranks"],
                "scanned": len(scan["tried"]), "passing": len(scan["passing"])}
    return res["median_ms"], res["min_ms"], res["max_ms"], res["error"], settings


# --------------------------------------------------------------------------------------------
def _print(*a):
    print(*a, flush=True)


def run_main(args, records):
    engines = external_engines()
    _print("== main table (issue anchors): energy+forces+virial, tin-foil, reduced units ==")
    _print(f"external engines importable: {engines}  "
           + ("" if any(engines.values()) else "(neither LAMMPS nor OpenMM: ratios vs the issue's anchor table)"))
    systems = ["bcc1024", "bct1024"] if args.quick else list(SYSTEMS)
    rows = []
    for name in systems:
        nc, ca = SYSTEMS[name]
        pos, mu, box = bcc_system(nc, c_over_a=ca, seed=args.seed)
        t0 = time.perf_counter()
        ref, ref_set = reference(pos, mu, box)
        _print(f"\n{name}: N={len(mu)} box={np.round(box, 4).tolist()} RMS|F|={rms(ref.forces):.4g} "
               f"reference plain Ewald {ref_set} ({time.perf_counter() - t0:.1f} s)")
        for target in (1e-4, 1e-6):
            picks = []
            for threads in args.threads:
                # parameters chosen (and timed) on the thread count they are used with: on 2 threads
                # small systems run real and reciprocal concurrently, which moves the best split
                # (the picks for the thread counts before are candidates too)
                numba.set_num_threads(threads)
                prm, err, f, first, e_first = tune_for_target(pos, mu, box, target, ref, extra=picks)
                picks.append((prm, err, f))
                _print(f"  target {target:g}, {threads} thr: tune_spme pick {pme_settings(first)} -> error "
                       f"{e_first:.2e}; chosen (tune accuracy x{f[0]:g}, rec_scale {f[1]:g}) "
                       f"{pme_settings(prm)} -> error {err:.2e}")
                med, lo, hi, cpu = timeit(lambda: dipolar_sum(pos, mu, box, prm),
                                          repeats=args.repeats if len(mu) < 4000 else max(3, args.repeats // 2))
                anchors = anchor_ms(name, target, threads)
                best = min(anchors, key=lambda t: t[1]) if anchors else None
                ratio = best[1] / med if best else float("nan")
                _print(f"    pme  {threads} thr: median {med:8.2f} ms  [{lo:.2f}-{hi:.2f}] cpu {cpu:.2f} ms"
                       f"  error {err:.2e}" + (f"  fastest anchor {best[0]} {best[1]} ms -> x{ratio:.2f}" if best else ""))
                rec = dict(system=name, engine="pme", target=target, threads=threads, median_ms=med,
                           min_ms=lo, max_ms=hi, error=err,
                           settings={**pme_settings(prm), "tune_factor": f, "cpu_ms": cpu,
                                     "reference": ref_set,
                                     "anchor_fastest": best[0] if best else None,
                                     "anchor_ms": best[1] if best else None,
                                     "speedup_vs_anchor": ratio})
                records.append(rec)
                rows.append(rec)
                if engines.get("lammps"):
                    try:
                        lm, llo, lhi, lerr, lset = time_lammps(pos, mu, box, ref, target, threads, 5)
                        _print(f"    lammps {threads} rank(s): median {lm:8.2f} ms  [{llo:.2f}-{lhi:.2f}]  error "
                               f"{lerr:.2e}  {lset}  -> pme speedup x{lm / med:.2f} (same run)")
                        records.append(dict(system=name, engine="lammps pppm/dipole", target=target,
                                            threads=threads, median_ms=lm, min_ms=llo, max_ms=lhi,
                                            error=lerr, settings=lset))
                        rec["settings"]["lammps_same_run_ms"] = lm
                        rec["settings"]["speedup_vs_lammps_same_run"] = lm / med
                    except Exception as exc:  # noqa: BLE001 - report and go on
                        _print(f"    lammps importable but the driver failed: {exc!r}")
            if engines.get("openmm"):
                _print("    openmm importable: AMOEBA multipole driver not implemented in this bench "
                       "(anchor numbers used)")
            if len(mu) <= 1024:
                fs = estimates.force_scale(box, len(mu), 1.0, prefactor=1.0)
                ep = tuning.tune_ewald(box, len(mu), 1.0, accuracy=target * rms(ref.forces) / fs, prefactor=1.0)
                e_ew = rel_error(dipolar_sum(pos, mu, box, ep), ref)
                for threads in args.threads:
                    numba.set_num_threads(threads)
                    med, lo, hi, cpu = timeit(lambda: dipolar_sum(pos, mu, box, ep), repeats=max(3, args.repeats // 2))
                    _print(f"    ewald {threads} thr: median {med:8.2f} ms  [{lo:.2f}-{hi:.2f}]  error {e_ew:.2e}"
                           f"  alpha={ep.alpha:.4g} r_cut={ep.r_cut:.4g} k_max={ep.k_max}")
                    records.append(dict(system=name, engine="ewald", target=target, threads=threads,
                                        median_ms=med, min_ms=lo, max_ms=hi, error=e_ew,
                                        settings={"alpha": ep.alpha, "r_cut": ep.r_cut,
                                                  "k_max": list(ep.k_max), "cpu_ms": cpu}))
    _print("\n  summary (pme vs fastest anchor on the same thread count; aim >= 2x):")
    _print(f"  {'system':8s} {'target':>7s} {'thr':>3s} {'ms':>8s} {'error':>9s} {'anchor ms':>9s} {'speedup':>7s}"
           f" {'lammps ms':>9s} {'speedup':>7s}  (lammps: same run, same machine)")
    for r in rows:
        s = r["settings"]
        _print(f"  {r['system']:8s} {r['target']:7.0e} {r['threads']:3d} {r['median_ms']:8.2f} "
               f"{r['error']:9.2e} {s['anchor_ms'] if s['anchor_ms'] else float('nan'):9.2f} "
               f"{s['speedup_vs_anchor']:7.2f} {s.get('lammps_same_run_ms', float('nan')):9.2f} "
               f"{s.get('speedup_vs_lammps_same_run', float('nan')):7.2f}")
    _print(f"  anchors: {ANCHOR_PROVENANCE}")


def run_issue2(args, records):
    _print("\n== issue-2 bench: BCC, 0.05 displacements, target 1e-5 ==")
    cells = [8] if args.quick else [8, 17]
    res = {}
    for nc in cells:
        pos, mu, box = bcc_system(nc, seed=args.seed)
        ref, ref_set = reference(pos, mu, box)
        picks = []
        for threads in args.threads:
            numba.set_num_threads(threads)
            prm, err, f, _, _ = tune_for_target(pos, mu, box, 1e-5, ref, extra=picks)
            picks.append((prm, err, f))
            med, lo, hi, cpu = timeit(lambda: dipolar_sum(pos, mu, box, prm),
                                      repeats=args.repeats if len(mu) < 4000 else max(3, args.repeats // 2))
            res[(len(mu), threads)] = med
            _print(f"  N={len(mu):6d} {threads} thr: median {med:8.2f} ms [{lo:.2f}-{hi:.2f}] error {err:.2e} "
                   f"{pme_settings(prm)} (tune x{f[0]:g}, rec_scale {f[1]:g})")
            records.append(dict(system=f"issue2-bcc{len(mu)}", engine="pme", target=1e-5, threads=threads,
                                median_ms=med, min_ms=lo, max_ms=hi, error=err,
                                settings={**pme_settings(prm), "tune_factor": f, "cpu_ms": cpu,
                                          "reference": ref_set}))
    ns = sorted({k[0] for k in res})
    if len(ns) == 2:
        for threads in args.threads:
            ex = math.log(res[(ns[1], threads)] / res[(ns[0], threads)]) / math.log(ns[1] / ns[0])
            _print(f"  N-scaling exponent {ns[0]} -> {ns[1]}, {threads} thr: {ex:.3f}")
            records.append(dict(system="issue2-scaling", engine="pme", target=1e-5, threads=threads,
                                median_ms=float("nan"), min_ms=float("nan"), max_ms=float("nan"),
                                error=float("nan"), settings={"exponent": ex, "n": ns}))


def current_rss_mib():
    """Resident set size now [MiB] (Linux /proc; the process maximum elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_scaling(args, records):
    _print(f"\n== scaling: BCC, tune_spme accuracy {args.scaling_accuracy:g} (relative to force_scale), "
           f"{args.threads[0]} thread(s) ==")
    numba.set_num_threads(args.threads[0])
    out = []
    for nc in (2, 3, 4, 6, 8, 11, 16, 22, 26, 32, 40):
        n = 2 * nc**3
        if n > args.max_n:
            break
        pos, mu, box = bcc_system(nc, seed=args.seed)
        prm = tuning.tune_spme(box, n, 1.0, accuracy=args.scaling_accuracy, prefactor=1.0)
        fn = lambda: dipolar_sum(pos, mu, box, prm)  # noqa: E731
        med, lo, hi, cpu = timeit(fn, repeats=max(3, args.repeats if n < 20000 else 3))
        tracemalloc.start()
        fn()
        peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        rss = current_rss_mib()
        line = (f"  N={n:6d}  pme {med:9.2f} ms [{lo:.2f}-{hi:.2f}]  {1e3 * med / n:6.2f} us/particle  "
                f"tracemalloc peak {peak:7.1f} MiB  RSS {rss:7.1f} MiB  {pme_settings(prm)}")
        ew_ms = float("nan")
        if n <= 2662:
            ep = tuning.tune_ewald(box, n, 1.0, accuracy=args.scaling_accuracy, prefactor=1.0)
            ew_ms = timeit(lambda: dipolar_sum(pos, mu, box, ep), repeats=3)[0]
            line += f"  | ewald {ew_ms:.2f} ms (k_max {ep.k_max})"
        _print(line)
        out.append((n, med))
        records.append(dict(system=f"scaling-bcc{n}", engine="pme", target=args.scaling_accuracy,
                            threads=args.threads[0], median_ms=med, min_ms=lo, max_ms=hi, error=float("nan"),
                            settings={**pme_settings(prm), "tracemalloc_peak_mib": peak, "rss_mib": rss,
                                      "ewald_ms": ew_ms, "cpu_ms": cpu}))
    if len(out) >= 2:
        n_, t_ = np.log([o[0] for o in out]), np.log([o[1] for o in out])
        ex_all = float(np.polyfit(n_, t_, 1)[0])
        big = [o for o in out if o[0] >= 2000]
        ex_big = float(np.polyfit(np.log([o[0] for o in big]), np.log([o[1] for o in big]), 1)[0]) \
            if len(big) >= 2 else float("nan")
        _print(f"  fitted exponent t ~ N^a: all N a = {ex_all:.3f}; N >= 2000 a = {ex_big:.3f}")
        records.append(dict(system="scaling-fit", engine="pme", target=args.scaling_accuracy,
                            threads=args.threads[0], median_ms=float("nan"), min_ms=float("nan"),
                            max_ms=float("nan"), error=float("nan"),
                            settings={"exponent_all": ex_all, "exponent_n_ge_2000": ex_big,
                                      "n": [o[0] for o in out]}))


def run_calibrate(args, records):
    """Measured SPME reciprocal error vs (order, alpha h): the data behind estimates._REC_FIT."""
    _print("\n== calibration: SPME reciprocal RMS force error vs exact Ewald k-sum (N=1024 random) ==")
    rng = np.random.default_rng(args.seed)
    box = np.array([8.0, 8.0, 8.0])
    pos = rng.random((1024, 3)) * box
    mu = np.ones(1024)
    for alpha in (1.0, 1.6):
        km = tuple(int(math.ceil(2 * alpha * math.sqrt(36) * L / (2 * math.pi))) + 1 for L in box)
        ref = kspace.reciprocal(pos, mu, box, alpha=alpha, k_max=km, prefactor=1.0)
        for p in (4, 5, 6, 7, 8):
            for K in (16, 24, 32, 48):
                r = spme.reciprocal(pos, mu, box, alpha=alpha, mesh=(K, K, K), order=p, prefactor=1.0)
                err = rms(r.forces - ref.forces)
                est = estimates.spme_force_error(box, 1024, 1.0, alpha=alpha, mesh=(K,) * 3, order=p,
                                                 prefactor=1.0)
                _print(f"  alpha {alpha} order {p} K {K:3d} alpha h {alpha * 8 / K:.3f}: "
                       f"measured {err:.3e} estimate {est:.3e} ratio {est / err:.2f}")


# systems of the safety part: (name, lattice or "random", cells per axis, displacement / d)
SAFETY_SYSTEMS = [("random", "random", 0, 0.0), ("bcc-0.01", "bcc", 5, 0.01),
                  ("bcc-0.05", "bcc", 5, 0.05), ("bcc-0.2", "bcc", 5, 0.2),
                  ("fcc-0.05", "fcc", 4, 0.05), ("sc-0.05", "sc", 6, 0.05)]
SAFETY_SHAPES = (1.0, 0.4, 2.5)            # L_z / L_x at the same volume
SAFETY_X = (3.0, 3.5, 4.0, 4.5)            # alpha r_cut
SAFETY_RC = np.arange(1.0, 3.01, 0.125)    # r_cut / d, the tuners' grid


def safety_system(kind, n_cells, shape, displacement, rng):
    """Unit density (d = 1), L_z/L_x = shape: a lattice with every site moved by ``displacement``
    in a random direction, or 250 random positions at least 0.5 apart. Returns (pos, box)."""
    f = np.array([shape ** (-1 / 3), shape ** (-1 / 3), shape ** (2 / 3)])
    if kind == "random":
        box = np.full(3, 250 ** (1 / 3)) * f
        pos = []
        while len(pos) < 250:
            p = rng.random(3) * box
            dd = np.array(pos) - p if pos else np.ones((1, 3))
            dd -= box * np.round(dd / box)
            if np.min(np.sum(dd * dd, axis=1)) >= 0.25:
                pos.append(p)
        return np.array(pos), box
    basis = {"sc": [[0, 0, 0]], "bcc": [[0, 0, 0], [.5, .5, .5]],
             "fcc": [[0, 0, 0], [.5, .5, 0], [.5, 0, .5], [0, .5, .5]]}[kind]
    g = np.arange(n_cells)
    s = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(float)
    sites = np.concatenate([s + b for b in np.array(basis, float)])
    a = len(basis) ** (1 / 3)                      # cubic cell side at unit density
    v = rng.normal(size=sites.shape)
    v /= np.linalg.norm(v, axis=1)[:, None]
    box = n_cells * a * f
    return (sites * a * f + displacement * v) % box, box


def real_space_error(pos, box, alpha, r_cut):
    """Measured RMS real-space force error [reduced] of the cutoff r_cut (unit dipoles, exact erfc)
    against the same alpha with r_cut half the shortest side of the system tiled m^3 times (an
    exact periodic copy), m large enough that erfc(alpha r_ref) < 1e-9 erfc(alpha r_cut)."""
    n = len(pos)
    m = 1
    while math.erfc(alpha * 0.5 * m * box.min()) > 1e-9 * math.erfc(alpha * r_cut):
        m += 1
    g = np.arange(m)
    shifts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) * box
    tiled = (pos[None] + shifts[:, None]).reshape(-1, 3)
    f = real.real_space(pos, np.ones(n), box, alpha=alpha, r_cut=r_cut, prefactor=1.0, exact=True)
    ref = real.real_space(tiled, np.ones(len(tiled)), m * box, alpha=alpha,
                          r_cut=0.4999 * m * box.min(), prefactor=1.0, exact=True)
    return rms(f.forces - ref.forces[:n])


def run_safety(args, records):
    """Measured real-space RMS force error / Wang-Holm estimate (without REAL_SAFETY) over the
    tuners' r_cut grid and at the parameters both tuners pick: the data behind REAL_SAFETY."""
    _print("\n== safety: real-space error / Wang-Holm estimate (no safety factor), z-dipoles ==")
    rng = np.random.default_rng(args.seed)
    worst_grid, worst_tuned = 0.0, 0.0
    for name, kind, n_cells, disp in SAFETY_SYSTEMS:
        for shape in SAFETY_SHAPES:
            pos, box = safety_system(kind, n_cells, shape, disp, rng)
            n = len(pos)

            def ratio(alpha, rc):
                wh = estimates.real_force_error(box, n, 1.0, alpha=alpha, r_cut=rc, prefactor=1.0)
                return real_space_error(pos, box, alpha, rc) / (wh / estimates.REAL_SAFETY)
            grid = [(rc, x, ratio(x / rc, rc)) for rc in SAFETY_RC if rc <= 0.5 * box.min()
                    for x in SAFETY_X]
            tuned = []
            for method in ("pme", "ewald"):
                for acc in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7):
                    p = dipolar.tune(box, n, 1.0, accuracy=acc, prefactor=1.0, method=method)
                    tuned.append((method, acc, p.r_cut, p.alpha * p.r_cut, ratio(p.alpha, p.r_cut)))
            g_max = max(grid, key=lambda t: t[2])
            t_max = max(tuned, key=lambda t: t[4])
            worst_grid, worst_tuned = max(worst_grid, g_max[2]), max(worst_tuned, t_max[4])
            _print(f"  {name:9s} L_z/L_x {shape:3.1f} N={n}: grid ratio {min(t[2] for t in grid):.2f}-"
                   f"{g_max[2]:.2f} (max at r_cut {g_max[0]:.3f} d, alpha r_cut {g_max[1]}); tuned "
                   f"{min(t[4] for t in tuned):.2f}-{t_max[4]:.2f} (max: {t_max[0]} {t_max[1]:g}, "
                   f"r_cut {t_max[2]:.3f} d)")
            records.append(dict(system=f"safety-{name}-{shape}", engine="real", target=float("nan"),
                                threads=numba.get_num_threads(), median_ms=float("nan"),
                                min_ms=float("nan"), max_ms=float("nan"), error=float("nan"),
                                settings={"grid": grid, "tuned": tuned}))
    _print(f"  worst ratio: grid {worst_grid:.2f}, tuned parameters {worst_tuned:.2f} "
           f"(REAL_SAFETY = {estimates.REAL_SAFETY})")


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", metavar="PATH", help="write every measurement as a JSON list of records")
    ap.add_argument("--quick", action="store_true", help="N=1024 systems only, fewer repeats (about a minute)")
    ap.add_argument("--scaling", action="store_true", help="scaling part up to --max-n (default 65536)")
    ap.add_argument("--max-n", type=int, default=None, help="largest N of the scaling part")
    ap.add_argument("--scaling-accuracy", type=float, default=1e-5,
                    help="tune_spme accuracy (relative to force_scale) of the scaling part")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="Numba thread counts")
    ap.add_argument("--repeats", type=int, default=None, help="timed evaluations per point")
    ap.add_argument("--parts", nargs="+", default=None,
                    choices=["main", "issue2", "scaling", "calibrate", "safety"], help="parts to run")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-retain-heap", action="store_true",
                    help="leave glibc's default heap trimming (see retain_heap)")
    args = ap.parse_args(argv)
    if args.repeats is None:
        args.repeats = 5 if args.quick else 11
    if args.max_n is None:
        args.max_n = 65536 if args.scaling else (2662 if args.quick else 8192)
    parts = args.parts or ["main", "issue2", "scaling"]
    maxt = numba.config.NUMBA_NUM_THREADS
    bad = [t for t in args.threads if not 1 <= t <= maxt]
    if bad:
        print(f"error: --threads {bad} outside 1..{maxt} (NUMBA_NUM_THREADS)", file=sys.stderr)
        return 2
    passive_threads()
    heap = False if args.no_retain_heap else retain_heap()
    _print(f"bench: {platform.node()} {platform.processor() or platform.machine()} cpus={os.cpu_count()} "
           f"numba {numba.__version__} numpy {np.__version__} threads {args.threads} "
           f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')} retain_heap={heap} "
           f"load {os.getloadavg() if hasattr(os, 'getloadavg') else 'n/a'}")
    records = []
    t0 = time.perf_counter()
    numba.set_num_threads(args.threads[0])
    cost = tuning.calibrate_cost()
    _print(f"cost model measured on this machine ({args.threads[0]} thread, CPU ms): "
           + ", ".join(f"{k}={v:.3g}" for k, v in cost.items()))
    old = numba.get_num_threads()
    try:
        if "calibrate" in parts:
            run_calibrate(args, records)
        if "safety" in parts:
            run_safety(args, records)
        if "main" in parts:
            run_main(args, records)
        if "issue2" in parts:
            run_issue2(args, records)
        if "scaling" in parts:
            run_scaling(args, records)
    finally:
        numba.set_num_threads(old)
    _print(f"\nbench done in {time.perf_counter() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(_json_clean(records), fh, indent=1)
        _print(f"wrote {len(records)} records to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
