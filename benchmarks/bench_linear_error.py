"""The linear-response error estimate (kernel.linear, kernel.linear_error) against the actual
error, measured by a tight reference (accuracy 1e-10) of the same structure.

Run from the worktree root: ``PYTHONPATH=. python benchmarks/bench_linear_error.py [--quick]``
(PYTHONPATH: the script's folder is first on the path, so the installed ``kernel`` would win). For every
structure and accuracy it prints

- W: the actual error of the virial term W / V over the sum of the magnitudes of its mean-field
  biases (real + reciprocal, ``linear_error.virial_bias``): the ratio VIRIAL_SAFETY must cover;
- R: the actual error of the relaxation term x_f.F over its Cauchy-Schwarz bound;
- S: the actual error of Sigma/E^2 over the estimate ``strain_coefficient_err`` (<= 1: covered);
- the estimate over the old constant one (15 x accuracy x prefactor mu_rms^2 / d^6 for W, 0.5
  for the relaxation), to show that it now follows the point.

and a summary per class of structure (max and median of each ratio).
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np

ACCURACIES = (1e-3, 1e-4, 1e-5, 1e-6)
REFERENCE = 1e-10


def cases(quick=False):
    """(class, label, make_structure kwargs) of the measured structures."""
    out = []
    ells = (0.6, 1.0, 1.5) if quick else (0.5, 0.6, 0.8, 1.0, 1.15, 1.5, 2.0)
    for kind in ("sc", "bcc", "fcc"):
        for ell in ells:
            out.append(("lattice", f"{kind} 3^3 ell {ell}", dict(kind=kind, n_cells=3, ell=ell)))
        out.append(("lattice", f"{kind} 5^3 ell 1.3", dict(kind=kind, n_cells=5, ell=1.3)))
    for kind in ("sc", "bcc", "fcc"):
        for delta in (0.1, 0.5):
            for ell in ((1.0,) if quick else (1.0, 1.5)):
                out.append(("perturbed", f"{kind} 4^3 delta {delta} ell {ell}",
                            dict(kind=kind, n_cells=4, ell=ell, delta=delta, seed=1)))
    sizes = (128, 1024) if quick else (128, 512, 2048, 4096)
    for n in sizes:
        for seed in ((0,) if quick else (0, 1)):
            out.append(("random", f"random N {n} seed {seed}",
                        dict(kind="random", n_particles=n, seed=seed)))
    out.append(("random", "random N 512 ell 0.6 eta 0.03",
                dict(kind="random", n_particles=512, ell=0.6, eta=0.03, seed=3)))
    out.append(("random", "random N 512 poly 0.5",
                dict(kind="random", n_particles=512, polydispersity=0.5, seed=2)))
    return out


def _model(kw, accuracy):
    from kernel import forcefield, lattice
    kw = dict(kw)
    kind = kw.pop("kind")
    eta = kw.pop("eta", 0.01)
    s = lattice.make_structure(kind, eta=eta, sigma=200e-9, **kw)
    return forcefield.build_model(s, E=100e6, Y=1e5, eps_p=60.0, eps_m=2.0,
                                  boundary="tinfoil", accuracy=accuracy)


def measure(kw):
    """Rows (accuracy, W ratio, R ratio, S ratio, estimate / old estimate) of one structure."""
    from kernel import linear
    ref = linear.linear_strain(_model(kw, REFERENCE), displacements=False)
    rows = []
    for acc in ACCURACIES:
        m = _model(kw, acc)
        r = linear.linear_strain(m, displacements=False)
        vy = r.details["V_Y_relaxed"]
        bias = (abs(r.details["virial_bias_real"]) + abs(r.details["virial_bias_recip"])) * vy
        w_ratio = abs(r.details["W_dip"] - ref.details["W_dip"]) / bias
        cs = r.details["err_relax_ewald"] * vy
        d_relax = abs(r.details["f_K_F"] - ref.details["f_K_F"])
        r_ratio = d_relax / cs if cs > 0 else (0.0 if d_relax == 0 else math.inf)
        s_ratio = abs(r.strain_coefficient - ref.strain_coefficient) / r.strain_coefficient_err
        d = (m.volume / m.n) ** (1.0 / 3.0)
        old = math.hypot(15.0, 0.5) * acc * m.prefactor * m.mu_rms ** 2 / d ** 6 * m.volume
        new = math.hypot(r.details["err_virial_ewald"], r.details["err_relax_ewald"]) * vy
        rows.append((acc, w_ratio, r_ratio, s_ratio, new / old))
    return rows


def main(argv):
    quick = "--quick" in argv
    t0 = time.perf_counter()
    summary = {}
    print(f"{'structure':34s} {'accuracy':>8s} {'W/bias':>8s} {'R/CS':>8s} {'S/est':>8s} "
          f"{'est/old':>8s}")
    for cls, label, kw in cases(quick):
        try:
            rows = measure(kw)
        except ValueError as exc:           # a start with pairs in contact: no linear response
            print(f"{label:34s} skipped: {exc}")
            continue
        for acc, w, r, s, ratio in rows:
            print(f"{label:34s} {acc:8.0e} {w:8.3f} {r:8.3f} {s:8.3f} {ratio:8.3f}", flush=True)
            summary.setdefault(cls, []).append((w, r, s, ratio))
    print()
    for cls, rows in summary.items():
        a = np.array(rows)
        print(f"{cls:10s} n = {len(a):3d}  W/bias max {a[:, 0].max():.3f} median "
              f"{np.median(a[:, 0]):.3f} | R/CS max {a[:, 1].max():.3f} | S/est max "
              f"{a[:, 2].max():.3f} median {np.median(a[:, 2]):.3f} | est/old "
              f"{a[:, 3].min():.3g} .. {a[:, 3].max():.3g}")
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
