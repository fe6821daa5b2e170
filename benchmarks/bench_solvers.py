"""Benchmark of the strain solvers (prints figures; not a timed test).

Run from the repository root (nothing happens at import):

    python benchmarks/bench_solvers.py [--section paper|disorder|extremes|all] [--n-cells 8] [--full-md]
                                       [--md-cycles 2] [--temperature 300]

paper: BCC at the paper's parameters (eta 0.0083, E 250 MV/m, Y 0.1 MPa, eps_p 100, eps_m 2,
sigma 200 nm, N = 2 n^3 = 1024, boundary vacuum-box: the paper's Ewald "with a correction for the
rectangular shape of the cell"). Force evaluations and wall time to reach a strain within 1 % of
its converged value:
  - quasistatic: run to convergence (strain_tol 1e-3 of the strain), count the force calls until
    the first visited box within 1 %;
  - md (Appendix B, dt 380 ps, Delta tau 380 ns, Delta t 38 ns, s 1e-3): the full protocol costs
    1101 force calls per cycle; by default a few cycles are run to measure the cost per call and
    the thermal noise of P_z - P_xy per gather, and the cost to 1 % is computed from them
    (refined s: cycles = halvings from s to 1 % of the strain, plus the gathers needed to bring
    the noise below 1 % of Y_MD Sigma); --full-md runs the refined protocol to the end instead.
disorder: the disordered-lattice task of the random-composite issue (BCC N = 1024, delta 1.0,
250 MV/m, tin-foil, the production accuracy 1e-5) over seeds, cold and warm started (the strain
scene's warm start is the linear-response displacement, ``kernel.linear.warm_start``): status,
force calls and wall time per solve, and their medians.
extremes: the stiff and extreme cases (Y up to 3 GPa, E around and above E_c, ell 0.4 and 2.5,
eta 0.064, delta 1.5, N ~ 10^4 quasistatic) with their outcome (status and message).
Timings on a shared machine are noisy: medians of repeated calls where it matters.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numpy as np

from kernel import forcefield as ff
from kernel import lattice, linear, solvers, theory

PAPER = dict(eta=0.0083, E=250e6, Y=0.1e6, eps_p=100.0, eps_m=2.0, sigma=200e-9)


def _model(kind="bcc", *, n_cells=8, E=PAPER["E"], Y=PAPER["Y"], eta=PAPER["eta"], ell=1.0,
           delta=0.0, boundary="vacuum-box", accuracy=1e-4, seed=0):
    s = lattice.make_structure(kind, eta=eta, sigma=PAPER["sigma"], n_cells=n_cells, ell=ell,
                               delta=delta, seed=seed)
    return ff.build_model(s, E=E, Y=Y, eps_p=PAPER["eps_p"], eps_m=PAPER["eps_m"],
                          boundary=boundary, accuracy=accuracy)


def _eval_cost(m, repeats=5):
    p = ff.EwaldTuner(m).params(m.box0)
    ff.evaluate(m, m.positions0, m.box0, p)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        ff.evaluate(m, m.positions0, m.box0, p)
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), p


def paper_section(n_cells, full_md, md_cycles, temperature):
    m = _model(n_cells=n_cells)
    print(f"BCC N = {m.n}, eta {m.eta}, E {m.E:.3g} V/m, Y~ = {m.Y_target:.4g} Pa, chi = "
          f"{m.chi:.4g} N/m, Y_MD = {m.Y_MD:.4g} Pa, mu = {m.mu_rms:.4g} C m, boundary "
          f"{m.boundary}")
    t_eval, p = _eval_cost(m)
    k_space = (f"mesh {p.mesh}, order {p.order} (SPME)" if m.el_method == "pme"
               else f"k_max {p.k_max} (plain Ewald)")
    print(f"one force evaluation: {t_eval * 1e3:.1f} ms (median of 5); alpha "
          f"{p.alpha:.3g} 1/m, r_cut {p.r_cut:.3g} m, {k_space}, est. RMS force error "
          f"{p.est_force_error:.3g} N")
    # --- quasistatic
    ref = solvers.solve_quasistatic(m, strain_tol=1e-7, stability_check=False)
    qs = solvers.solve_quasistatic(m, strain_tol=1e-3 * abs(ref.strain), record=True)
    ser = qs.series
    within = np.nonzero(np.abs(ser["strain"] - ref.strain) <= 0.01 * abs(ref.strain))[0]
    evals_to_1pc = int(within[0]) + 1 if within.size else None
    print(f"\nquasistatic: strain {qs.strain:.6e} +- {qs.strain_err:.1e} ({qs.status}); reference "
          f"(tol 1e-7) {ref.strain:.6e}; {qs.n_force_evals} force calls, {qs.wall_time:.2f} s "
          f"(incl. stability check: {qs.message.split(';')[-1].strip()})")
    print(f"  force calls until within 1 %: {evals_to_1pc} (boxes visited: "
          f"{', '.join(f'{x:.4e}' for x in ser['strain'])})")
    # --- md: measured cost per cycle and noise
    dt = solvers.DEFAULT_DT
    n_cycle = int(round(380e-9 / dt)) + int(round(38e-9 / dt)) + 1
    print(f"\nmd (Appendix B): dt {dt:g} s, {n_cycle} force calls per cycle, T = {temperature} K")
    if full_md:
        md = solvers.solve_md(m, temperature=temperature, refine_s=True,
                              s_min=0.005 * abs(ref.strain))
        print(f"  full refined run: strain {md.strain:.4e} +- {md.strain_err:.1e} ({md.status}: "
              f"{md.message}); {md.n_force_evals} calls, {md.wall_time:.0f} s")
        return
    md = solvers.solve_md(m, temperature=temperature, refine_s=True,
                          max_force_evals=md_cycles * n_cycle, max_cycles=md_cycles)
    d = md.details
    sem = np.asarray(d["cycle_dP_sem"])
    t_call = md.wall_time / max(md.n_force_evals, 1)
    print(f"  ran {d['n_cycles']} cycle(s): {md.n_force_evals} calls, {md.wall_time:.0f} s "
          f"({t_call * 1e3:.1f} ms per call incl. integration); Delta P per cycle "
          f"{', '.join(f'{x:.3g}' for x in d['cycle_dP'])} Pa, block s.e.m. "
          f"{', '.join(f'{x:.2g}' for x in sem)} Pa; status {md.status}")
    target = 0.01 * abs(ref.strain)
    halvings = max(0, math.ceil(math.log2(solvers.DEFAULT_S / target)))
    noise = float(np.nanmedian(sem)) / m.Y_MD            # strain noise of one gather
    gather_factor = max(1.0, (noise / target) ** 2)
    cycles = halvings + 2
    calls = cycles * (int(round(380e-9 / dt)) + gather_factor * int(round(38e-9 / dt)) + 1)
    print(f"  to 1 % ({target:.2e} in strain): s = 1e-3 must halve {halvings} times -> about "
          f"{cycles} cycles; thermal noise of one gather = {noise:.2e} in strain -> gathers "
          f"{gather_factor:.3g} x longer; predicted {calls:.3g} force calls, "
          f"{calls * t_call / 3600:.2f} h at the measured cost")
    print(f"  faithful protocol (s = 1e-3, no refinement): bounces by 1e-3 around the balance "
          f"point, i.e. {1e-3 / abs(ref.strain):.1f} times the strain itself: it cannot reach 1 %")
    if evals_to_1pc:
        print(f"\nratio md / quasistatic force calls to 1 %: {calls / evals_to_1pc:.3g} "
              f"(quasistatic with its stability check: {calls / qs.n_force_evals:.3g})")


EXTREMES = [
    # (label, structure kwargs, model kwargs, solver, solver kwargs)
    ("Y = 3 GPa, quasistatic", dict(kind="bcc", n_cells=3), dict(Y=3e9), "quasistatic", {}),
    ("Y = 3 GPa, md at 380 ps", dict(kind="bcc", n_cells=3), dict(Y=3e9), "md", {}),
    ("Y = 3 GPa, md dt=auto (1 short cycle)", dict(kind="bcc", n_cells=3), dict(Y=3e9), "md",
     dict(dt="auto", t_equil=50e-12, t_gather=20e-12, max_cycles=1)),
    ("E = E_c (A5 printed), BCC", dict(kind="bcc", n_cells=3), dict(E="Ec1"), "quasistatic", {}),
    ("E = 4 E_c, BCC", dict(kind="bcc", n_cells=3), dict(E="Ec4"), "quasistatic", {}),
    ("E = 8 E_c, BCC", dict(kind="bcc", n_cells=3), dict(E="Ec8"), "quasistatic", {}),
    ("E = 8 E_c, SC", dict(kind="sc", n_cells=3), dict(E="Ec8"), "quasistatic", {}),
    ("E = 4 E_c, BCC, md short stages", dict(kind="bcc", n_cells=3), dict(E="Ec4"), "md",
     dict(t_equil=20 * 380e-12, t_gather=10 * 380e-12, s=0.01, max_cycles=40,
          temperature=300.0)),
    ("E = 8 E_c, BCC, md short stages", dict(kind="bcc", n_cells=3), dict(E="Ec8"), "md",
     dict(t_equil=20 * 380e-12, t_gather=10 * 380e-12, s=0.01, max_cycles=40,
          temperature=300.0)),
    ("Y = 1 kPa, E = 250 MV/m, SC md short", dict(kind="sc", n_cells=3), dict(Y=1e3), "md",
     dict(t_equil=20 * 380e-12, t_gather=10 * 380e-12, s=0.01, max_cycles=40)),
    ("ell = 0.4 BCC", dict(kind="bcc", n_cells=3, ell=0.4), {}, "quasistatic", {}),
    ("ell = 2.5 BCC", dict(kind="bcc", n_cells=3, ell=2.5), {}, "quasistatic", {}),
    ("ell = 0.4 SC", dict(kind="sc", n_cells=3, ell=0.4), {}, "quasistatic", {}),
    ("ell = 2.5 FCC", dict(kind="fcc", n_cells=2, ell=2.5), {}, "quasistatic", {}),
    ("eta = 0.064 BCC", dict(kind="bcc", n_cells=3, eta=0.064), {}, "quasistatic", {}),
    ("delta = 1.5 BCC (n = 3: bonds too long)", dict(kind="bcc", n_cells=3, delta=1.5), {},
     "quasistatic", {}),
    ("delta = 1.5 BCC", dict(kind="bcc", n_cells=4, delta=1.5), {}, "quasistatic", {}),
    ("delta = 1.5 BCC, Y = 1 kPa", dict(kind="bcc", n_cells=4, delta=1.5), dict(Y=1e3),
     "quasistatic", {}),
    ("N = 16000 BCC (n = 20), quasistatic", dict(kind="bcc", n_cells=20), {}, "quasistatic",
     dict(stability_check=False)),
]


def disorder_section(seeds, threads_note):
    print(f"disordered BCC N = 1024, delta 1.0, E 250 MV/m, tinfoil, accuracy 1e-5 ({threads_note})")
    print(f"{'seed':>4s} {'start':5s} {'status':10s} {'strain':>12s} {'err':>9s} {'calls':>6s} "
          f"{'time':>7s}")
    rows = {"cold": [], "warm": []}
    builds = []
    solvers.solve_quasistatic(_model("bcc", n_cells=3, delta=1.0, boundary="tinfoil"),
                              max_force_evals=3)            # compile outside the timings
    for seed in seeds:
        t = time.perf_counter()
        m = _model("bcc", n_cells=8, delta=1.0, seed=seed, boundary="tinfoil", accuracy=1e-5)
        builds.append(time.perf_counter() - t)  # structure, bonds, chi calibration
        for start in ("cold", "warm"):
            t = time.perf_counter()
            kw = {"initial_displacement": linear.warm_start(m)} if start == "warm" else {}
            r = solvers.solve_quasistatic(m, **kw)
            dt = time.perf_counter() - t       # the warm start's own cost included
            rows[start].append((r.n_force_evals, dt))
            print(f"{seed:4d} {start:5s} {r.status:10s} {r.strain:12.4e} {r.strain_err:9.1e} "
                  f"{r.n_force_evals:6d} {dt:6.2f}s", flush=True)
    print(f"model build (structure, bonds, calibration): median {statistics.median(builds):.2f} s")
    for start, v in rows.items():
        print(f"median {start}: {statistics.median(c for c, _ in v):.0f} force calls, solve "
              f"{statistics.median(t for _, t in v):.2f} s, task (build + solve) "
              f"{statistics.median(t + b for (_, t), b in zip(v, builds)):.2f} s over {len(v)} "
              "seeds")


def extremes_section(skip_large=False):
    print(f"{'case':42s} {'status':14s} {'strain':>12s} {'err':>9s} {'calls':>6s} {'time':>7s}"
          f"  message")
    for label, skw, mkw, method, okw in EXTREMES:
        if skip_large and skw.get("n_cells", 0) > 10:
            continue
        skw = dict(skw)
        kind = skw.pop("kind")
        mkw = dict(mkw)
        eta = skw.get("eta", PAPER["eta"])
        if isinstance(mkw.get("E"), str):
            rp = lattice.lattice_constant(kind, eta=eta, sigma=PAPER["sigma"]) / PAPER["sigma"]
            ec = theory.critical_field(eps_p=PAPER["eps_p"], eps_m=PAPER["eps_m"],
                                       Y=mkw.get("Y", PAPER["Y"]), rp_reduced=rp)
            mkw["E"] = float(mkw["E"][2:]) * ec
        t = time.perf_counter()
        try:
            m = _model(kind, **skw, **mkw)
            r = solvers.solve_strain(m, method=method, **okw)
            print(f"{label:42s} {r.status:14s} {r.strain:12.4e} {r.strain_err:9.1e} "
                  f"{r.n_force_evals:6d} {time.perf_counter() - t:6.1f}s  {r.message[:160]}",
                  flush=True)
        except Exception as exc:  # a refusal at build time is an outcome too
            print(f"{label:42s} {'refused':14s} {'':12s} {'':9s} {'':6s} "
                  f"{time.perf_counter() - t:6.1f}s  {type(exc).__name__}: {exc}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python benchmarks/bench_solvers.py",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--section", choices=("paper", "disorder", "extremes", "all"),
                    default="all")
    ap.add_argument("--seeds", type=int, default=7, help="seeds of the disorder section")
    ap.add_argument("--n-cells", type=int, default=8, help="BCC cells per side (N = 2 n^3)")
    ap.add_argument("--full-md", action="store_true", help="run the refined md to the end")
    ap.add_argument("--md-cycles", type=int, default=1, help="md cycles to measure (default 1)")
    ap.add_argument("--temperature", type=float, default=300.0, help="md temperature [K]")
    ap.add_argument("--skip-large", action="store_true", help="leave out the N ~ 10^4 case")
    a = ap.parse_args(argv)
    if a.section in ("paper", "all"):
        paper_section(a.n_cells, a.full_md, a.md_cycles, a.temperature)
    if a.section in ("disorder", "all"):
        print()
        threads = os.environ.get("NUMBA_NUM_THREADS", "all")
        disorder_section(range(a.seeds), f"NUMBA_NUM_THREADS={threads}")
    if a.section in ("extremes", "all"):
        print()
        extremes_section(a.skip_large)
    return 0


if __name__ == "__main__":
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # this checkout's kernel
    raise SystemExit(main())
