"""Where the time of one linear-response task goes, N = 128 .. 65,536 (random composites).

Run from the worktree root: ``NUMBA_NUM_THREADS=1 python benchmarks/bench_linear.py [N ...]``.
Each size is one task as a strain scene would run it, timed part by part in one process:

- structure: ``lattice.make_structure`` (random insertion);
- bonds: ``springs.bond_network`` (inside ``forcefield.build_model``);
- calibration: the network's CG solve (``harmonic.network_response``, the chi calibration);
- model rest: the rest of ``build_model`` (it calls the two above; its calibration is timed
  fresh, so build = bonds + calibration + rest);
- tune, SPME: the Ewald parameters and the one dipolar evaluation (``forcefield``);
- displacements: the CG solve for u (``linear_strain`` with minus without displacements);
- linear rest: what ``linear_strain`` adds besides tune and SPME;
- 5 boundaries: ``linear.linear_strain_boundaries`` without displacements (the finite-size
  study's task after the model is built).

Prints seconds, fractions of the task total and the CG iteration counts. Timings on a shared
machine are only comparable within one run.
"""
from __future__ import annotations

import sys
import time


def _timed(fn, *args, **kw):
    t = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t


def one_task(n, *, seed=1, E=100e6, Y=1e5, eps_p=100.0, eps_m=2.0, eta=0.0083, sigma=200e-9):
    """Seconds per part of one random task of n particles (dict) and its linear result."""
    from kernel import forcefield as ff, harmonic, lattice, linear, springs

    t = {}
    s, t["structure"] = _timed(lattice.make_structure, "random", eta=eta, sigma=sigma,
                               n_particles=n, seed=seed)
    (bonds, rest), t["bonds"] = _timed(springs.bond_network, s)
    harmonic.clear_cache()
    net, t["calibration"] = _timed(harmonic.network_response, s.positions, s.box, bonds, rest)
    harmonic.clear_cache()
    model, t_build = _timed(ff.build_model, s, E=E, Y=Y, eps_p=eps_p, eps_m=eps_m,
                            boundary="tinfoil")
    t["model rest"] = max(t_build - t["bonds"] - t["calibration"], 0.0)
    tuner = ff.EwaldTuner(model)
    params, t["tune"] = _timed(tuner.params, model.box0)
    _, t["SPME"] = _timed(ff.evaluate, model, model.positions0, model.box0, params)
    r0, t_lin0 = _timed(linear.linear_strain, model, displacements=False)
    r, t_lin = _timed(linear.linear_strain, model)
    t["displacements"] = max(t_lin - t_lin0, 0.0)
    t["linear rest"] = max(t_lin0 - t["tune"] - t["SPME"], 0.0)
    _, t_all = _timed(linear.linear_strain_boundaries, model, displacements=False)
    info = {"iterations": (net.cg_iterations, r.details["cg_iterations_displacements"]),
            "total": sum(t.values()), "5 boundaries": t_all, "result": r}
    return t, info


def main(sizes=(128, 512, 2048, 8192, 32768, 65536)):
    one_task(128)                                   # compile / load the Numba caches
    parts = ("structure", "bonds", "calibration", "model rest", "tune", "SPME",
             "displacements", "linear rest")
    print("N      total[s] " + " ".join(f"{p:>13s}" for p in parts)
          + "  CG iterations  5-boundary task[s]  Sigma/E^2 [m^2/V^2]")
    for n in sizes:
        t, info = one_task(n)
        tot = info["total"]
        r = info["result"]
        cells = " ".join(f"{t[p]:6.2f} {t[p] / tot:5.1%}" for p in parts)
        task = t["structure"] + t["bonds"] + t["calibration"] + t["model rest"] + info["5 boundaries"]
        print(f"{n:<6d} {tot:8.2f} {cells}  {info['iterations'][0]:4d} + {info['iterations'][1]:4d}"
              f"  {task:8.2f}  {r.strain_coefficient:.4e} +- {r.strain_coefficient_err:.1e}",
              flush=True)


if __name__ == "__main__":
    main(tuple(int(a) for a in sys.argv[1:]) or (128, 512, 2048, 8192, 32768, 65536))
