"""Benchmark of the MD step (prints figures; not a timed test).

Run from the repository root (nothing happens at import):

    python benchmarks/bench_md.py [--section step|contacts|task|all] [--repeats 40]
                                  [--warmup 300] [--E 250e6] [--seed 0]

step: BCC N = 1024 at the paper's parameters (eta 0.0083, E 250 MV/m, Y 0.1 MPa, eps_p 100,
eps_m 2, sigma 200 nm, vacuum-box, accuracy 1e-4): no pair comes near the core. One force
evaluation (``forcefield.evaluate``: springs, dipoles, core) against one MD step of md
(``solvers.md_cycle.integrator``: r-RESPA NVT, the chain at the outer step) and of the velocity
Verlet + Nose-Hoover step md used before (``integrators.nvt_nose_hoover`` on
``forcefield.force_function``), interleaved in rotating order at successive positions of the
run; medians of the per-repeat times and of the per-repeat ratios. Also the time the md step
spends outside its slow force call (integrator, thermostat, fast pairs), median.
contacts: random N = 1024 at the soft matrix of campaigns/paper-scale.yaml (Y = 300 Pa,
vacuum-box-center, accuracy 1e-5, the campaign default), E (default 250 MV/m): ``--warmup``
md steps into contacts first, then as above, with the sub-steps per step, the listed pairs and
pairs at the core; and the cost of plain velocity Verlet at the step the core needs (n sub-steps
of the outer step: n force evaluations per 380 ps instead of one md step).
task: one md task with the paper's Appendix B settings (dt 380 ps, t_equil 380 ns, t_gather
38 ns, s 1e-3, 300 K) on that random N = 1024: one line per cycle, then status, strain, force
calls and wall time.
Timings on a shared machine are noisy: compare the ratios measured in one run; the CPU times
(process time, both threads) are less sensitive to other processes than the wall times.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from kernel import forcefield as ff
from kernel import fast_pairs, integrators, lattice, respa, solvers
from kernel.constants import KB
from kernel.solvers import SAFE_OMEGA_DT, md, md_cycle
from kernel.solvers.result import Recorder
from kernel.space import wrap

SIGMA = 200e-9
DT = solvers.DEFAULT_DT
TAU = 100 * DT


def _bcc():
    s = lattice.make_structure("bcc", eta=0.0083, sigma=SIGMA, n_cells=8)
    return ff.build_model(s, E=250e6, Y=0.1e6, eps_p=100.0, eps_m=2.0, boundary="vacuum-box",
                          accuracy=1e-4)


def _random(E, seed):
    s = lattice.make_structure("random", eta=0.0083, sigma=SIGMA, n_particles=1024, seed=seed)
    return ff.build_model(s, E=E, Y=300.0, eps_p=100.0, eps_m=2.0,
                          boundary="vacuum-box-center", accuracy=1e-5)


def _md_step(m, box, p, inside):
    """md's step at ``box`` (``md_cycle.integrator``'s composition), with the time spent in
    its slow force call added to inside[0]."""
    init_f, propagate, near = fast_pairs.propagator(
        m.core, m.mass, box, mu=m.mu, prefactor=m.prefactor, safe_omega_dt=SAFE_OMEGA_DT,
        max_inner_steps=4096)
    slow = md_cycle._slow_function(Recorder(m, "md"), box, p, near)

    def timed(x):
        t = time.perf_counter()
        out = slow(x)
        inside[0] += time.perf_counter() - t
        return out

    return respa.nvt_respa(timed, (init_f, propagate), dt=DT, kT=KB * 300.0, masses=m.mass,
                           tau=TAU, chain_length=3, shift_fn=lambda q: wrap(q, box))


def _compare(m, st, step, repeats, old=None):
    """Interleaved medians: force evaluation, md step (and old step), outside-slow time."""
    box, p = m.box0, ff.EwaldTuner(m).params(m.box0)
    inside = step.inside
    times = {"eval": [], "md": [], "old": []}
    cpu = {"eval": [], "md": [], "old": []}
    outside, n_inner = [], []
    state = {"md": st, "old": old[1] if old else None}

    def run(name):
        t, c = time.perf_counter(), time.process_time()
        if name == "eval":
            ff.evaluate(m, state["md"].positions, box, p)
        elif name == "md":
            inside[0] = 0.0
            state["md"] = step(state["md"])
            outside.append(time.perf_counter() - t - inside[0])
            n_inner.append(state["md"].fast_aux.n_inner)
        else:
            state["old"] = old[0](state["old"])
        times[name].append(time.perf_counter() - t)
        cpu[name].append(time.process_time() - c)

    names = ["eval", "md"] + (["old"] if old else [])
    for r in range(repeats):
        for name in names[r % len(names):] + names[:r % len(names)]:
            run(name)
    e = np.array(times["eval"])
    out = {"eval_ms": 1e3 * statistics.median(e), "md_ms": 1e3 * statistics.median(times["md"]),
           "md_per_eval": float(np.median(np.array(times["md"]) / e)),
           "outside_slow_ms": 1e3 * statistics.median(outside),
           "inner_median": statistics.median(n_inner),
           "eval_cpu_ms": 1e3 * statistics.median(cpu["eval"]),
           "md_cpu_ms": 1e3 * statistics.median(cpu["md"])}
    if old:
        out["old_ms"] = 1e3 * statistics.median(times["old"])
        out["old_per_eval"] = float(np.median(np.array(times["old"]) / e))
    return out, state["md"]


class _Timed:
    """An md step function with the slow-call timer it reports into."""

    def __init__(self, m, box, p):
        self.inside = [0.0]
        self.init, self.fn = _md_step(m, box, p, self.inside)

    def __call__(self, st):
        return self.fn(st)


def step_section(repeats):
    m = _bcc()
    box, p = m.box0, ff.EwaldTuner(m).params(m.box0)
    step = _Timed(m, box, p)
    st = step.init(m.positions0, seed=0)
    i0, s0 = integrators.nvt_nose_hoover(ff.force_function(m, box, p), dt=DT, kT=KB * 300.0,
                                         masses=m.mass, tau=TAU, shift_fn=lambda q: wrap(q, box))
    so = i0(m.positions0, seed=0)
    for _ in range(3):
        st, so = step(st), s0(so)
    res, st = _compare(m, st, step, repeats, old=(s0, so))
    print(f"BCC N = {m.n}, {m.el_method}, paper's parameters (no pair near the core):")
    print(f"  force evaluation {res['eval_ms']:.2f} ms; md step {res['md_ms']:.2f} ms = "
          f"{res['md_per_eval']:.3f} evaluations (outside its slow force call "
          f"{res['outside_slow_ms']:.3f} ms; CPU time {res['eval_cpu_ms']:.2f} and "
          f"{res['md_cpu_ms']:.2f} ms); velocity Verlet + Nose-Hoover step {res['old_ms']:.2f}"
          f" ms = {res['old_per_eval']:.3f} evaluations (medians of {repeats})")


def contacts_section(repeats, warmup, E, seed):
    m = _random(E, seed)
    box, p = m.box0, ff.EwaldTuner(m).params(m.box0)
    step = _Timed(m, box, p)
    st = step.init(m.positions0, seed=0)
    t = time.perf_counter()
    for _ in range(warmup):
        st = step(st)
    t_warm = time.perf_counter() - t
    res, st = _compare(m, st, step, repeats)
    fa = st.fast_aux
    n = res["inner_median"]
    print(f"random N = {m.n}, Y = 300 Pa, E = {E:.3g} V/m, {m.el_method}, accuracy "
          f"{m.accuracy:g}, after {warmup} steps ({warmup * DT * 1e9:.0f} ns, {t_warm:.0f} s): "
          f"{fa.info.n_contacts} pairs at the core, {fa.n_pairs} listed, sub-steps {n}")
    print(f"  force evaluation {res['eval_ms']:.2f} ms; md step {res['md_ms']:.2f} ms = "
          f"{res['md_per_eval']:.3f} evaluations (outside its slow force call "
          f"{res['outside_slow_ms']:.3f} ms); CPU time {res['eval_cpu_ms']:.2f} and "
          f"{res['md_cpu_ms']:.2f} ms; plain velocity Verlet at the core's step "
          f"(dt / {n}) would cost {n:.0f} evaluations per 380 ps: "
          f"{n / res['md_per_eval']:.1f} x md (medians of {repeats})")


def task_section(E, seed):
    m = _random(E, seed)
    orig, t0 = md.run_cycle, time.perf_counter()

    def logged(model, proto, state, tuner, rec, cycle):
        t = time.perf_counter()
        g, c, stop = orig(model, proto, state, tuner, rec, cycle)
        dp = (np.mean([q[2, 2] - 0.5 * (q[0, 0] + q[1, 1]) for q in g]) if g else float("nan"))
        print(f"  cycle {cycle}: strain {state.lam - 1:+.4f}, P_z - P_xy {dp:+.3e} Pa, "
              f"{c[0] if c else float('nan'):.1f} pairs at the core, "
              f"{time.perf_counter() - t:.1f} s "
              f"(total {time.perf_counter() - t0:.0f} s)", flush=True)
        return g, c, stop

    md.run_cycle = logged
    try:
        r = solvers.solve_md(m)
    finally:
        md.run_cycle = orig
    d = r.details
    print(f"random N = {m.n}, E = {E:.3g} V/m, Appendix B settings: {r.status}, strain "
          f"{r.strain:+.5f} +- {r.strain_err:.1e}, {r.n_contacts} pairs at the core, "
          f"{d['n_cycles']} cycles, {r.n_force_evals} force calls, {r.wall_time:.0f} s; "
          f"sub-steps {d['inner_steps_mean']:.1f} per step (max {d['inner_steps_max']}), "
          f"extended-energy drift {d['energy_drift_max']:.1e}\n  {r.message}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--section", choices=("step", "contacts", "task", "all"), default="all")
    ap.add_argument("--repeats", type=int, default=40)
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--E", type=float, default=250e6)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.section in ("step", "all"):
        step_section(a.repeats)
    if a.section in ("contacts", "all"):
        contacts_section(a.repeats, a.warmup, a.E, a.seed)
    if a.section == "task":
        task_section(a.E, a.seed)


if __name__ == "__main__":
    main()
