"""Do BCO / FCO structures appear? The orthorhombic solver over lattice x ell x E x Y x delta.

Run from the repository root (nothing happens at import):

    python benchmarks/orthorhombic_scan.py [--lattices bcc,fcc,sc] [--ells 0.4,...,2.5]
        [--fields 0.25,0.5,1,2] [--moduli 1e5,300] [--deltas 0,0.5] [--n-cells 3]
        [--boundary vacuum-box] [--stability-check auto|true|false] [--seed 0]

Each point is solved twice in the same process, one after the other: the tetragonal
quasistatic solver (L_x = L_y) and the orthorhombic one (L_x, L_y, L_z free at constant
volume), with the same options, so that their force calls and wall times compare directly.
Fields are multiples of the clamping field E_c of eqn A5 (printed form) of each lattice and
modulus: E_c ~ 0.5-1.2 GV/m at the paper's Y = 0.1 MPa, 27-66 MV/m at the paper-scale
Y = 300 Pa. The paper's eta = 0.0083, eps_p = 100, eps_m = 2, sigma = 200 nm throughout.

Per point: both statuses and strains, the orthorhombic lateral_ratio L_x / L_y - 1 with its
error, the reduced lateral stiffness S / Y_MD of the tetragonal balance (S < 0: unstable to an
orthorhombic distortion) and the force calls and seconds of both. The summary counts the
points where the tetragonal balance is unstable and where the lateral ratio is resolved
(|lateral_ratio| > 10 lateral_ratio_err), and the cost ratios (calls, time) orthorhombic /
tetragonal over the points where both reach an equilibrium.

Measured with the defaults (576 points, N = 27-108, one thread, machine shared): the two
moduli give the same strains and lateral ratios at the same E / E_c (every stress scales as
Y there). The field stiffens the lateral mode of BCC and SC (S / Y_MD grows with E at every
ell) and softens that of FCC at ell >= 1; the only unstable tetragonal balance is FCC at
ell = 2.5 and 1.25 E_c (S = -7e-4 Y_MD), which becomes face-centred orthorhombic with
L_x / L_y = 1.107 (its positions a minimum by the Bloch-block check); FCC at ell = 2 reaches
S = 0.003 Y_MD at 2 E_c. Beyond those fields the tetragonal solver itself finds no equilibrium
(the lattice is a saddle in its positions). With delta = 0.5 the sample's own anisotropy gives
|L_x / L_y - 1| of a median 0.1 of the strain (N = 54: it falls with N; 1.4e-6 against a
strain of 2.1e-4 at BCC N = 1024). Cost ratio orthorhombic / tetragonal in force calls:
perfect lattices 1.12 (one call more), delta = 0.5 median 1.44, max 1.83; the FCO points 4.4
(a search of 10 balances).
"""
from __future__ import annotations

import argparse
import math
import statistics
import time

from kernel import forcefield as ff
from kernel import lattice, solvers, theory
from kernel.constants import EQUILIBRIUM_STATUSES

PAPER = dict(eta=0.0083, eps_p=100.0, eps_m=2.0, sigma=200e-9)


def _floats(text):
    return [float(v) for v in text.split(",")]


def clamping_field(kind, Y):
    """E_c [V/m] of eqn A5 (printed form) at the lattice constant of ``kind``."""
    r_p = lattice.lattice_constant(kind, eta=PAPER["eta"], sigma=PAPER["sigma"])
    return theory.critical_field(eps_p=PAPER["eps_p"], eps_m=PAPER["eps_m"], Y=Y,
                                 rp_reduced=r_p / PAPER["sigma"])


def _timed(fn):
    t = time.perf_counter()
    res = fn()
    return res, time.perf_counter() - t


def scan_point(kind, *, ell, E, Y, delta, n_cells, boundary, seed, accuracy, options):
    """(tetragonal result, its seconds, orthorhombic result, its seconds), or the message why
    the structure cannot be built (overlaps)."""
    try:
        s = lattice.make_structure(kind, eta=PAPER["eta"], sigma=PAPER["sigma"],
                                   n_cells=n_cells, ell=ell, delta=delta, seed=seed)
    except ValueError as exc:
        return str(exc)
    m = ff.build_model(s, E=E, Y=Y, eps_p=PAPER["eps_p"], eps_m=PAPER["eps_m"],
                       boundary=boundary, accuracy=accuracy)
    tet, t_tet = _timed(lambda: solvers.solve_strain(m, **options))
    ort, t_ort = _timed(lambda: solvers.solve_strain(m, relax="orthorhombic", **options))
    return tet, t_tet, ort, t_ort


def _row(kind, ell, Y, f, E, delta, pt):
    head = f"{kind:4s} {ell:5.2f} {Y:8.3g} {f:5.2f} {E / 1e6:7.1f} {delta:4.2f}"
    if isinstance(pt, str):
        return head + f"  (not built: {pt[:80]})"
    tet, t_tet, ort, t_ort = pt
    S = ort.details.get("lateral_stiffness", math.nan) / ort.Y_MD
    return (f"{head} | {tet.status[:9]:9s} {tet.strain:+.4e} {tet.n_force_evals:5d} "
            f"{t_tet:6.2f} | {ort.status[:9]:9s} {ort.strain:+.4e} {ort.lateral_ratio:+.3e} "
            f"{ort.lateral_ratio_err:.1e} {S:+.4f} {ort.n_force_evals:5d} {t_ort:6.2f} | "
            f"{ort.n_force_evals / max(tet.n_force_evals, 1):5.2f} {t_ort / t_tet:5.2f}")


def _summary(points):
    done = [p for p in points if not isinstance(p[-1], str)]
    both = [p[-1] for p in done if p[-1][0].status in EQUILIBRIUM_STATUSES
            and p[-1][2].status in EQUILIBRIUM_STATUSES]
    print(f"\n{len(points)} points, {len(done)} built, {len(both)} with an equilibrium in both "
          f"solvers")
    for name, idx in (("tetragonal", 0), ("orthorhombic", 2)):
        counts = {}
        for p in done:
            counts[p[-1][idx].status] = counts.get(p[-1][idx].status, 0) + 1
        print(f"  {name} statuses: {counts}")
    unstable = [p for p in done if p[-1][2].details.get("lateral_stiffness", 1.0) <= 0]
    print(f"  tetragonal balance unstable to an orthorhombic distortion (S <= 0): "
          f"{len(unstable)}")
    for p in unstable:
        print("    " + _row(*p[:-1], p[-1]))
    resolved = [p for p in done if p[-1][2].status in EQUILIBRIUM_STATUSES
                and abs(p[-1][2].lateral_ratio) > 10 * p[-1][2].lateral_ratio_err]
    print(f"  resolved lateral ratio (|L_x/L_y - 1| > 10 err): {len(resolved)}")
    for delta in sorted({p[5] for p in done}):
        lr = [abs(p[-1][2].lateral_ratio / p[-1][2].strain) for p in done if p[5] == delta
              and p[-1][2].status in EQUILIBRIUM_STATUSES and p[-1][2].strain != 0]
        if lr:
            print(f"  delta {delta:g}: |lateral_ratio / strain| median {statistics.median(lr):.3g}"
                  f", max {max(lr):.3g} ({len(lr)} equilibria)")
    for delta in sorted({p[5] for p in done}):
        sel = [p[-1] for p in done if p[5] == delta and p[-1] in both]
        if not sel:
            continue
        calls = [o.n_force_evals / t.n_force_evals for t, _, o, _ in sel]
        times = [to / tt for t, tt, o, to in sel]
        print(f"  delta {delta:g}: cost orthorhombic / tetragonal, force calls median "
              f"{statistics.median(calls):.2f} max {max(calls):.2f}; time median "
              f"{statistics.median(times):.2f} max {max(times):.2f} ({len(sel)} points, "
              f"same process, machine shared)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lattices", default="bcc,fcc,sc")
    ap.add_argument("--ells", default="0.4,0.6,0.8,1.0,1.25,1.6,2.0,2.5")
    ap.add_argument("--fields", default="0.25,0.5,1,2", help="multiples of E_c (eqn A5)")
    ap.add_argument("--moduli", default="1e5,300", help="Y [Pa]")
    ap.add_argument("--deltas", default="0,0.5", help="site randomness [sigma]")
    ap.add_argument("--n-cells", type=int, default=3)
    ap.add_argument("--boundary", default="vacuum-box")
    ap.add_argument("--accuracy", type=float, default=1e-5, help="relative Ewald force error")
    ap.add_argument("--stability-check", default="auto", choices=("auto", "true", "false"))
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    check = {"auto": "auto", "true": True, "false": False}[a.stability_check]
    options = {"stability_check": check}
    print(f"n_cells {a.n_cells}, boundary {a.boundary}, accuracy {a.accuracy:g}, "
          f"stability_check {a.stability_check}, "
          f"seed {a.seed}; columns: lattice ell Y[Pa] E/E_c E[MV/m] delta | tetragonal: status "
          f"strain calls s | orthorhombic: status strain lateral_ratio err S/Y_MD calls s | "
          f"ratio calls, time")
    # compile and load the kernels once, so the first point's times are not the JIT's
    scan_point("bcc", ell=1.0, E=1e8, Y=1e5, delta=0.5, n_cells=3, boundary=a.boundary,
               seed=0, accuracy=a.accuracy, options=options)
    points = []
    for kind in a.lattices.split(","):
        for Y in _floats(a.moduli):
            E_c = clamping_field(kind, Y)
            for ell in _floats(a.ells):
                for f in _floats(a.fields):
                    for delta in _floats(a.deltas):
                        pt = scan_point(kind, ell=ell, E=f * E_c, Y=Y, delta=delta,
                                        n_cells=a.n_cells, boundary=a.boundary, seed=a.seed,
                                        accuracy=a.accuracy, options=options)
                        key = (kind, ell, Y, f, f * E_c, delta)
                        print(_row(*key, pt), flush=True)
                        points.append((*key, pt))
    _summary(points)


if __name__ == "__main__":
    main()
