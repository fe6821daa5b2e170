"""Timing of the force field: process settings, repeated timings, the parameter refinement
against the reference, and the per-stage breakdown of one evaluation."""
from __future__ import annotations

import ctypes
import dataclasses
import glob
import itertools
import math
import os
import time

import numba
import numpy as np

from kernel import dipolar
from kernel.dipolar import bspline, estimates, real, spme, tuning

from .systems import rel_error, rms


def passive_threads():
    """Numba's OpenMP layer spins idle threads by default; on a machine shared with other
    processes a spinning thread holds a core while the thread it waits for is descheduled, and
    2 threads ran 5-10x slower than 1 (96 ms vs 16 ms median, BCC N=1024); with passive waiting
    2 threads were faster than 1. Set before the first parallel region runs; an explicit user
    setting wins."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def retain_heap() -> bool:
    """Ask glibc to keep freed memory in the process (no heap trimming; mmap only above 32 MiB):
    MB-sized arrays allocated per call (scipy.fft's outputs, pocketfft's scratch) otherwise
    page-fault again on every evaluation. True if glibc accepted it."""
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc malloc.h
    return bool(libc.mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1 and libc.mallopt(M_MMAP_THRESHOLD, 32 << 20) == 1)


SETTLE_SECONDS = 0.3
"""Warm-up time of a timing after other work (the LAMMPS job of the round before): for 40-60 ms
after other processes end, the scheduler keeps both of our threads on one core (measured on the
2-core VM after two 1-5 s busy loops: 2-thread evaluations at BCC N = 1024 took 3.4 ms with 1.9 ms
of run-queue wait per evaluation for about 13 evaluations, then 1.85 ms and no wait; with 2
warm-up calls the bench's 2-thread rows timed that transient: 3.1-3.5 ms against 1.7-1.8 ms)."""


def run_for(fn, seconds, *, calls=0):
    """Call fn() ``calls`` times and then until ``seconds`` have passed since the start."""
    t_end = time.perf_counter() + seconds
    for _ in range(calls):
        fn()
    while time.perf_counter() < t_end:
        fn()


def timeit(fn, *, repeats, warmup=2, settle=0.0):
    """Wall-clock ms of fn(): (list of ``repeats`` times, median CPU ms of the process), after
    ``warmup`` calls and as many more as take ``settle`` seconds."""
    run_for(fn, settle, calls=warmup)
    wall, cpu = [], []
    for _ in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        fn()
        wall.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.process_time() - c0))
    return wall, float(np.median(cpu))


def _schedstat():
    """{thread id: (ns on a CPU, ns waiting in the run queue)} of this process's threads (Linux
    /proc/self/task/*/schedstat; empty elsewhere). Covers threads Python does not know: Numba's
    OpenMP workers and pocketfft's pool; a thread that ends between two snapshots is not seen
    (the kernel's threads are pools that live on)."""
    out = {}
    for f in glob.glob("/proc/self/task/*/schedstat"):
        try:
            with open(f) as fh:
                a = fh.read().split()
            out[f.split("/")[-2]] = (int(a[0]), int(a[1]))
        except (OSError, ValueError, IndexError):
            pass
    return out


def thread_cpu(fn, *, repeats):
    """CPU per thread of fn() [ms per call, busiest first; threads below 2 % of the busiest left
    out] and the run-queue wait summed over threads [ms per call] (time a runnable thread waited
    for a core: the load of other processes), or (None, None) without /proc. On a shared machine
    the busiest thread's CPU is the robust figure for 2 threads: the wall time includes waits for
    a core that a quiet machine does not have."""
    s0 = _schedstat()
    if not s0:
        return None, None
    for _ in range(repeats):
        fn()
    s1 = _schedstat()
    cpu = sorted(((v[0] - s0.get(k, (0, 0))[0]) / repeats / 1e6 for k, v in s1.items()), reverse=True)
    wait = sum((v[1] - s0.get(k, (0, 0))[1]) / repeats / 1e6 for k, v in s1.items())
    return [c for c in cpu if c > 0.02 * cpu[0]], wait


def dipolar_sum(pos, mu, box, params):
    """Energy, forces and virial with the method of ``params`` (tin-foil, prefactor 1)."""
    return dipolar.dipolar(pos, mu, box, params=params, boundary="tinfoil", prefactor=1.0)


def pme_settings(p):
    return {"alpha": round(p.alpha, 6), "r_cut": round(p.r_cut, 6), "mesh": list(p.mesh),
            "order": p.order, "est_force_error": p.est_force_error, "tune_accuracy": p.accuracy,
            "concurrent": p.concurrent}


# refinement grid of tune_for_target: tune accuracy factors, reciprocal-estimate scales, and how
# many of the candidates (cheapest by the cost model first, overall and per B-spline order) are
# timed
REFINE_FACTORS = (0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0)
REFINE_REC_SCALES = (1.0, 0.5, 0.3, 0.2, 0.14)
REFINE_ORDERS = (5, 6, 7, 8, 9, 10)
REFINE_R_CUT_STEP = 1 / 16  # r_cut grid of the refinement [d]: half the tuners' step
# cost-model order is only a rough guide (measured BCC 1024 at 1e-4: the fastest passing setting
# 4.13 ms was not among the 6 cheapest by the model, the pick of those 4.3-4.9 ms; after the
# kernels' speed-ups the fastest, order 8 on 36^3 at 3.07 ms, was no cost-model pick of any
# factor: the model's best of every order is a candidate now)
REFINE_TIMED = 10
REFINE_PER_ORDER = 2
REFINE_FINALISTS = 4  # the fastest of the first pass, timed again in REFINE_ROUNDS rounds
REFINE_ROUNDS = 5
PASS_FRACTION = 1.0  # a candidate passes at a measured error <= this x target: LAMMPS's criterion


def tune_for_target(pos, mu, box, target, ref, *, extra=()):
    """tuning.tune_spme at the target converted to the force_scale unit; then the fastest by
    measured time (min of 5, current thread count; the thread's CPU time on one thread; the
    REFINE_FINALISTS fastest by the median of REFINE_ROUNDS more rounds) of the
    candidates whose measured error is <= PASS_FRACTION x target, among the cost model's best
    of each order in REFINE_ORDERS (``tuning.tune_spme_orders`` on r_cuts of step
    REFINE_R_CUT_STEP x the mean spacing d) at accuracy x f (f in REFINE_FACTORS) and rec_scale
    (REFINE_REC_SCALES) (tune's reciprocal estimate is calibrated on random positions and 2-5x
    pessimistic for perturbed lattices), with isotropic and z-fine meshes (``z_fine``: the
    bench measures forces, whose error the z spacing sets): the REFINE_TIMED cheapest by the
    cost model and the REFINE_PER_ORDER cheapest of each order, plus ``extra`` candidates (params, error, factors);
    on >= 2 threads each is timed concurrent and stage-wise.
    Returns (params, error, (f, rec_scale), first pick, its error)."""
    n = len(mu)
    mu_rms = float(np.sqrt(np.mean(mu**2)))
    acc0 = target * rms(ref.forces) / estimates.force_scale(box, n, mu_rms, prefactor=1.0)
    threads = numba.get_num_threads()
    d = (float(np.prod(box)) / n) ** (1.0 / 3.0)
    r_cuts = np.append(d * np.arange(1.0, 6.0 + 1e-9, REFINE_R_CUT_STEP),
                       0.5 * box.min() * tuning.R_CUT_MARGIN)
    errors = {}

    def error(p):
        key = (p.alpha, p.r_cut, p.mesh, p.order)
        if key not in errors:
            errors[key] = rel_error(dipolar_sum(pos, mu, box, p), ref)
        return errors[key]

    # on one thread the thread's CPU time, as _interleaved_ms: on the shared machine (load 6-8
    # on 2 cores) the least wall time of 5 still carried waits for a core
    clock = time.thread_time if threads == 1 else time.perf_counter

    def speed(p):  # warm-up call: first use of a mesh/order fills caches (moduli, k-space factors)
        dipolar_sum(pos, mu, box, p)
        ts = []
        for _ in range(5):
            t0 = clock()
            dipolar_sum(pos, mu, box, p)
            ts.append(clock() - t0)
        return min(ts)

    first = tuning.tune_spme(box, n, mu_rms, accuracy=acc0, prefactor=1.0, threads=threads)
    e_first = error(first)
    cands, seen = [], set()
    for rs, f, z_fine in itertools.product(REFINE_REC_SCALES, REFINE_FACTORS, (False, True)):
        for p in tuning.tune_spme_orders(box, n, mu_rms, accuracy=acc0 * f, prefactor=1.0,
                                         rec_scale=rs, threads=threads, orders=REFINE_ORDERS,
                                         r_cuts=r_cuts, z_fine=z_fine).values():
            key = (p.alpha, p.r_cut, p.mesh, p.order)
            if key not in seen and error(p) <= PASS_FRACTION * target:
                cands.append((p, error(p), (f, rs)))
            seen.add(key)
    if not cands:  # nothing met the target: tighten until it does
        f = 0.5
        while True:
            f /= 2
            p = tuning.tune_spme(box, n, mu_rms, accuracy=acc0 * f, prefactor=1.0, threads=threads)
            if error(p) <= PASS_FRACTION * target or f < 1e-3:
                return p, error(p), (f, 1.0), first, e_first
    cands.sort(key=lambda c: c[0].est_time_ms)
    chosen = cands[:REFINE_TIMED]
    for order in REFINE_ORDERS:
        chosen += [c for c in cands if c[0].order == order][:REFINE_PER_ORDER]
    chosen = list({id(c): c for c in chosen}.values())
    chosen += [e for e in extra if e[1] <= PASS_FRACTION * target]
    if threads >= 2:  # both ways of using the threads (same bits, so same error)
        chosen = [(dataclasses.replace(c[0], concurrent=m), c[1], c[2]) for c in chosen
                  for m in (True, False)]
        chosen.append((dataclasses.replace(chosen[0][0], concurrent=None), *chosen[0][1:]))
    run_for(lambda: dipolar_sum(pos, mu, box, chosen[0][0]), SETTLE_SECONDS)
    timed = sorted(((speed(c[0]), k) for k, c in enumerate(chosen)), key=lambda t: t[0])
    # the first pass's best few again, in interleaved rounds: with one pass's minimum, two runs of
    # the same code on the VM picked settings that then timed 2.89 and 3.41 ms CPU (bcc1024, 1e-4)
    finalists = [chosen[k] for _, k in timed[:REFINE_FINALISTS]]
    rounds = [[speed(c[0]) for c in finalists] for _ in range(REFINE_ROUNDS)]
    best = finalists[int(np.argmin(np.median(rounds, axis=0)))]
    return best[0], best[1], best[2], first, e_first


def _interleaved_ms(fns, rounds):
    """{name: median ms} of the functions ``fns`` called in turn, one call each per round (after
    one warm-up round): CPU time of the calling thread on one thread, wall time on more.
    Interleaving exposes every stage and the whole call to the same load, so the medians add up
    (least-of-7 per stage, the earlier way, put 0.5-1.1 ms of a 4.5 ms call at BCC N = 1024 into
    'other' on the loaded machine, where the calls outside the stages measure 0.09 ms)."""
    clock = time.thread_time if numba.get_num_threads() == 1 else time.perf_counter
    times = {k: [] for k in fns}
    for r in range(rounds + 1):
        for k, fn in fns.items():
            t0 = clock()
            fn()
            if r:
                times[k].append(1e3 * (clock() - t0))
    return {k: float(np.median(v)) for k, v in times.items()}


STAGES = ("cell sort", "real-space pairs", "spreading", "FFTs", "influence", "gathering")


def stage_ms(pos, mu, box, p, *, repeats=15):
    """Median ms (``_interleaved_ms``: CPU on one thread) of each stage of one SPME evaluation
    with params ``p`` on the current thread count, stage by stage (the stages as
    ``dipolar.dipolar`` runs them stage-wise), ``repeats`` rounds:
    {stage: ms} for STAGES plus 'total' (one whole evaluation) and 'other' (total minus the
    stages: checks, reductions, permutations, Python)."""
    K1, K2, K3 = p.mesh
    C, D = bspline.bspline_coeffs(p.order)
    plan = real.RowsPlan(pos, mu, box, alpha=p.alpha, r_cut=p.r_cut, exact=p.exact)
    xs, ys, zs, ms = plan.xs, plan.ys, plan.zs, plan.ms
    A = np.zeros((K1, K2, K3 // 2 + 1), complex)
    Q = A.view(np.float64)
    kx, ky, kz, gx, gy, gz = spme._influence_axes(tuple(p.mesh), box, float(p.alpha), p.order)
    acc = np.empty((K1, 9))
    F = np.empty((len(mu), 3))
    w = numba.get_num_threads()

    def spread():
        order, start = bspline.x_buckets(xs, box[0], K1)
        spme._zero(Q)
        bspline.spread(xs, ys, zs, ms, box, K1, K2, K3, C, order, start,
                       bspline.spread_chunks(K1, p.order), Q)

    def ffts():
        spme._fft_forward(A, K3, w)
        spme._fft_inverse(A, K3, w)

    def influence():
        spme._kspace(A, gx, gy, gz, kx, ky, kz, float(p.alpha), 2 * np.pi / np.prod(box),
                     2.0 * K1 * K2 * K3, K3, acc)

    fns = {"cell sort": lambda: real.RowsPlan(pos, mu, box, alpha=p.alpha, r_cut=p.r_cut),
           "real-space pairs": lambda: plan.run(0, real.CHUNKS),
           "spreading": spread, "FFTs": ffts, "influence": influence,
           "gathering": lambda: bspline.gather(xs, ys, zs, ms, box, K3, C, D, Q, F, None, None, 0,
                                                 bspline.n_blocks(len(mu))),
           "total": lambda: dipolar_sum(pos, mu, box, p)}
    out = _interleaved_ms(fns, repeats)
    out["other"] = out["total"] - sum(out[k] for k in STAGES)
    return out
