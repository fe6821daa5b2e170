"""The tables of the finite-size and disorder analysis (:mod:`pipeline.analysis.finite_size`)::

    python -m pipeline.analysis.finite_size_report [--results DIR] [--n-min N]
"""
from __future__ import annotations
from __future__ import annotations

import math

import numpy as np
import xarray as xr

from kernel.constants import DEFAULT_BOUNDARY


from pipeline.analysis.finite_size import (approach, correlation_hole_coefficient, crossing,
                                           delta_trend, extrapolate, model_spread,
                                           pooled_reference, reference_of)
from pipeline.analysis.seeds import (PARTS, boundary_groups, excluded_text, group_label,
                                     seed_statistics)

def _e(v, e=None, scale=1e21) -> str:
    if e is None:
        return f"{v * scale:+.3f}"
    return f"{v * scale:+.3f} +- {e * scale:.3f}"


def report_finite_size(ds: xr.Dataset, *, n_min: int = 0) -> str:
    """The finite-size tables (units 1e-21 m^2/V^2): per N and boundary the seed mean +- s.e.
    of each part, then per boundary and part every model's fit and the chosen one's sign."""
    st = seed_statistics(ds)
    groups = boundary_groups(ds)
    bounds = [g[0] for g in groups]
    labels = {g[0]: group_label(g) for g in groups}
    lines = [f"finite-size: Sigma/E^2 [1e-21 m^2/V^2], seed mean +- s.e.; {excluded_text(st)}"]
    for b in bounds:
        lines.append(f"\nboundary {labels[b]}")
        lines.append(f"{'N':>8} {'n':>4} " + " ".join(f"{p:>18}" for p in PARTS))
        for n in st["N"].values:
            s = st.sel(N=n, **({"boundary": b} if b else {}))
            cells = [_e(float(s["mean"].sel(part=p)), float(s["sem"].sel(part=p)))
                     for p in PARTS]
            lines.append(f"{int(n):>8} {int(s['n_used'].sel(part='total')):>4} "
                         + " ".join(f"{c:>18}" for c in cells))
    for b in bounds:
        lines.append(f"\nextrapolation N -> infinity, boundary {labels[b]} (N >= {n_min}; weighted "
                     "least squares, errors scaled by chi2/dof when > 1)")
        for p in PARTS:
            ex = extrapolate(st, p, b, n_min=n_min)
            for m, f in ex.fits.items():
                mark = "*" if m == ex.chosen else " "
                amp = ", ".join(f"a = {_e(a, math.sqrt(f.cov[i + 1, i + 1]))}"
                                for i, a in enumerate(f.coefficients[1:]))
                lines.append(f"  {p:>10} {mark} {m:<12} S_inf = {_e(f.S_inf, f.S_inf_err)}  "
                             f"chi2/dof = {f.chi2:.1f}/{f.dof}  p = {f.p_value:.3g}  {amp}")
            sg = ex.best.sign()
            lines.append(f"  {p:>10}   sign: z = {sg['z']:+.1f}, P(>0) = {sg['p_positive']:.4g}, "
                         f"model spread {model_spread(ex) / 1e-21:.3f}"
                         + (f"; also acceptable and different: {', '.join(ex.disagree)}"
                            if ex.disagree else ""))
    hole = correlation_hole_coefficient(ds)
    lines.append(f"\ncorrelation-hole mean field (tinfoil frozen part): {_e(hole)}")
    return "\n".join(lines)


def report_disorder(ds: xr.Dataset, *, boundary=DEFAULT_BOUNDARY, limit=None) -> str:
    """Sigma/E^2 against delta per lattice (tinfoil unless asked), its zero crossings and the
    approach to the random composite of the same cube and, given ``limit`` (S_inf, error) of
    the finite-size fit, to the random composite at N -> infinity."""
    st = seed_statistics(ds)
    bsel = {"boundary": boundary} if "boundary" in st.dims else {}
    ref = None
    lines = [f"disorder ({boundary}): Sigma/E^2 [1e-21 m^2/V^2]; {excluded_text(st)}"]
    if "random" in st["lattice"].values:
        ref = reference_of(ds, boundary=boundary)
        pooled = pooled_reference(ds, boundary=boundary)
        lines.append(f"random composite at delta = {ref[4]:g} (n = {ref[2]}): "
                     f"{_e(ref[0], ref[1])}; pooled over delta (n = {pooled[2]}): "
                     f"{_e(pooled[0], pooled[1])}")
        for part in PARTS:
            t = delta_trend(st, part=part, boundary=boundary)
            slope = _e(t.coefficients[1], math.sqrt(t.cov[1, 1]))
            lines.append(f"  displaced random, {part}: slope {slope} per sigma, "
                         f"chi2/dof = {t.chi2:.1f}/{t.dof}")
    x = np.asarray(st["delta"].values, float)
    for lat in [str(v) for v in st["lattice"].values if v != "random"]:
        s = st.sel(lattice=lat, part="total", **bsel)
        m, e = np.asarray(s["mean"].values), np.asarray(s["sem"].values)
        lines.append(f"\n{lat}: " + ", ".join(f"{d:g}: {_e(a, b)}" for d, a, b in zip(x, m, e)))
        c = crossing(x, m, e)
        lines.append(f"  zero crossing: mean curve {c['x_mean']:.3g}, bootstrap "
                     f"{c['x_median']:.3g} +- {c['x_err']:.2g} ({100 * c['fraction']:.0f} % "
                     "of draws cross)")
        for what, r in (("the random composite (same N)", ref), ("N -> infinity", limit)):
            if r:
                a = approach(x, m, e, r[0], r[1])
                lines.append(f"  within 2 s.e. of {what} from delta = {a['x_from']:.3g}; at "
                             f"delta = {x[-1]:g}: difference {_e(m[-1] - r[0])}, "
                             f"z = {a['z'][-1]:+.1f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    import argparse
    from pathlib import Path

    ap = argparse.ArgumentParser(prog="python -m pipeline.analysis.finite_size_report",
                                 description="Print the finite-size and disorder analysis of "
                                             "the stored linear-scene cubes.")
    ap.add_argument("--results", default="results", help="results directory (default results)")
    ap.add_argument("--n-min", type=int, default=0, help="smallest N fitted (default all)")
    args = ap.parse_args(argv)
    done, limit = False, None
    for name, fn in (("finite-size", report_finite_size), ("finite-size-disorder",
                                                           report_disorder)):
        path = Path(args.results) / f"{name}.nc"
        if path.exists():
            with xr.open_dataset(path) as ds:
                ds.load()
            if fn is report_finite_size:
                print(fn(ds, n_min=args.n_min), end="\n\n")
                f = extrapolate(seed_statistics(ds), "total", DEFAULT_BOUNDARY,
                                n_min=args.n_min).best
                limit = (f.S_inf, f.S_inf_err)
            else:
                print(fn(ds, limit=limit), end="\n\n")
            done = True
    if not done:
        print(f"no finite-size or finite-size-disorder cube in {args.results}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
