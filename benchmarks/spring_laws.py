"""Strain against field for the three spring laws at the paper-scale modulus (issue 12 item 2).

Run from the worktree root:
``NUMBA_NUM_THREADS=1 python benchmarks/spring_laws.py [--max-extension L] [--fields E1,E2,...]``

BCC, N = 128 (4 x 4 x 4 cells), the parameters of campaigns/paper-scale.yaml (Y = 300 Pa,
eta = 0.0083, eps_p = 100, eps_m = 2, sigma = 200 nm, boundary vacuum-box-center), the
quasi-static solver (``kernel.solvers.solve_strain(model, method="quasistatic")``) at each field
for hookean, fene and langevin springs (``forcefield.build_model(spring_law=...,
max_extension=...)``). Prints per field and law: strain, status, force evaluations, and the
relative difference from the Hookean strain; then the solver messages of the non-converged
points. Counts and strains only (timings on a shared machine mean little).
"""
from __future__ import annotations

import argparse

PAPER_SCALE = {"Y": 300.0, "eta": 0.0083, "eps_p": 100.0, "eps_m": 2.0, "sigma": 200e-9,
               "boundary": "vacuum-box-center"}
FIELDS = (25e6, 50e6, 100e6, 150e6, 200e6, 250e6)     # V/m
LAWS = ("hookean", "fene", "langevin")


def run(fields=FIELDS, *, max_extension=None, n_cells=4, laws=LAWS):
    """{(E, law): StrainResult} for BCC with n_cells^3 conventional cells."""
    from kernel import forcefield as ff, lattice, solvers

    p = PAPER_SCALE
    s = lattice.make_structure("bcc", eta=p["eta"], sigma=p["sigma"], n_cells=n_cells)
    out = {}
    for E in fields:
        for law in laws:
            m = ff.build_model(s, E=E, Y=p["Y"], eps_p=p["eps_p"], eps_m=p["eps_m"],
                               boundary=p["boundary"], spring_law=law,
                               max_extension=None if law == "hookean" else max_extension)
            out[E, law] = solvers.solve_strain(m, method="quasistatic")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-extension", type=float, default=None,
                    help="contour length / rest length of fene and langevin bonds "
                         "(default: kernel.spring_laws.DEFAULT_MAX_EXTENSION)")
    ap.add_argument("--fields", default=None, help="comma-separated fields [V/m]")
    ap.add_argument("--n-cells", type=int, default=4, help="BCC cells per side (N = 2 n^3)")
    args = ap.parse_args(argv)
    from kernel import spring_laws

    fields = FIELDS if args.fields is None else tuple(float(v) for v in args.fields.split(","))
    lam = args.max_extension or spring_laws.DEFAULT_MAX_EXTENSION
    res = run(fields, max_extension=lam, n_cells=args.n_cells)
    print(f"BCC N = {2 * args.n_cells ** 3}, Y = {PAPER_SCALE['Y']} Pa, "
          f"{PAPER_SCALE['boundary']}, max_extension = {lam:g} (fene, langevin)")
    print(f"{'E [MV/m]':>9} {'law':>9} {'strain':>12} {'+-':>8} {'status':>13} {'evals':>6} "
          f"{'vs hookean':>11}")
    for E in fields:
        ref = res[E, "hookean"].strain
        for law in LAWS:
            r = res[E, law]
            rel = r.strain / ref - 1.0 if law != "hookean" and ref == ref and ref != 0 else 0.0
            print(f"{E / 1e6:9.0f} {law:>9} {r.strain:12.5e} {r.strain_err:8.1e} "
                  f"{r.status:>13} {r.n_force_evals:6d} {rel:+11.3e}")
    for (E, law), r in res.items():
        if r.status != "converged":
            print(f"  {E / 1e6:.0f} MV/m {law}: {r.message}")


if __name__ == "__main__":
    main()
