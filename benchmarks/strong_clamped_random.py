"""Where the random composites' `clamped` tasks of the soft matrix come from (docs/strong-regime.md,
section 3): each task solved as the strain scene solves it, then again with the quasi-static
bracket's contact limit left where it was when a probe's affine start overlaps.

kernel/solvers/bracket.py ``_probe`` moves the bracket's contact limit to any box at which the
affine image of the nearest relaxed state overlaps. With pairs already at the core (gap ~0.017
sigma) a compression step of a few percent overlaps from a far state, and later probes from
closer states are never let past that box: the search ends "no balance of P_z and P_xy before
the structure touches (lam -> 0.97)". Measured (random N = 128, Y = 300 Pa, tin-foil, seed 0,
250 MV/m): as is `clamped`; with the limit kept, `contact` at -2.79 % (98 pairs held).

Run from the repository root (nothing happens at import; the kernel is not changed, the second
solve replaces ``bracket._probe`` in this process only):

    python benchmarks/strong_clamped_random.py [--E 250e6] [--seeds 0 1 2] [--N 128]
"""
from __future__ import annotations

import argparse
import time


def _probe_keeping_limits(path, frm, cand, limits, strain_tol, lam_start):
    """bracket._probe without moving ``limits`` on an affine overlap (halves towards frm)."""
    from kernel.solvers.relaxed import AffineOverlap, RelaxationFailed
    while True:
        try:
            return cand, path.g(cand)
        except (AffineOverlap, RelaxationFailed) as exc:
            cand = 0.5 * (frm + cand)
            if abs(cand - frm) < max(strain_tol, 1e-3 * abs(cand - lam_start)):
                if isinstance(exc, AffineOverlap):
                    return None
                raise


def _solve(E, seed, n):
    from kernel import forcefield as ff, lattice, linear, solvers
    s = lattice.make_structure("random", eta=0.0083, sigma=200e-9, ell=1.0, delta=0.0,
                               seed=seed, n_particles=n)
    m = ff.build_model(s, E=E, Y=300.0, eps_p=100.0, eps_m=2.0, boundary="tinfoil",
                       accuracy=1e-5)
    t = time.process_time()
    r = solvers.solve_quasistatic(m, strain_tol=1e-6, initial_displacement=linear.warm_start(m))
    return r, time.process_time() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--E", type=float, default=250e6, help="field [V/m]")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--N", type=int, default=128)
    args = ap.parse_args(argv)
    from kernel.solvers import bracket
    original = bracket._probe
    for label, probe in (("as is", original), ("limit kept", _probe_keeping_limits)):
        bracket._probe = probe
        for seed in args.seeds:
            r, cpu = _solve(args.E, seed, args.N)
            print(f"{label:10s} seed {seed}: {r.status:13s} strain {100 * r.strain:+.3f} % "
                  f"pairs {r.n_contacts:4d}  cpu {cpu:.1f} s  {r.message[:110]}", flush=True)
    bracket._probe = original


if __name__ == "__main__":
    main()
