"""The comparison with the paper, regenerated from stored cubes only.

``python -m pipeline compare`` reads the cubes of READS (fig6, fig8, fig9, fig10, fig11,
paper-scale, and the strong regime's fig6-strong and its md cross-check fig6-strong-md), derives the numbers the paper quotes (strain signs, Fig. 9 extrema, Fig. 10 elongation windows,
the delta where Fig. 8 turns to contraction, magnitudes, eqn 47, E_c), prints one markdown table
row per claim (paper value, ours, convention) and stores every derived number in
``results/comparison.json`` next to ``results/comparison.md``. Cubes that are missing are named
with the campaign to run; their rows are left out.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import xarray as xr

from kernel.constants import E_CHARGE, EPS0, EQUILIBRIUM_STATUSES, LATTICES

from pipeline.analysis.cubes import locate_extrema, param, replicas, seed_mean, zero_crossings
from pipeline.store.safe_io import atomic_write_text
from pipeline.store import results_dir

LATTICE_ORDER = LATTICES
PAPER_SIGN = {"sc": "-", "bcc": "+", "fcc": "+", "random": "-"}
PAPER_EXTREMA = {"bcc": (0.7664, 1.6565), "fcc": (0.5637, 1.241)}
PAPER_U1 = {"fcc": -3.16e-3, "bcc": -1.52e-2, "sc": -3.05e-2}
READS = ("fig6", "fig8", "fig9", "fig10", "fig11", "paper-scale", "fig6-strong",
         "fig6-strong-md", "fig6-strong-md-lattices")
"""The cubes the comparison reads (``python -m pipeline compare`` verifies them first)."""
STRONG = (("fig6-strong", "quasistatic"), ("fig6-strong-md", "md"),
          ("fig6-strong-md-lattices", "md"))
"""The strong regime's cubes (a grid axis Y: the soft matrix and the printed modulus) and the
method each computed."""


def _open(results: Path, name: str, missing: list):
    path = results / f"{name}.nc"
    if not path.exists():
        missing.append(f"{name} (run `python -m pipeline campaign {name}.yaml`)")
        return None
    return xr.open_dataset(path)


def _converged(cube, var="strain"):
    """The variable with non-converged tasks masked (a clamped solve is no strain)."""
    return cube[var].where(cube["status"] == "converged")


EQUILIBRIA = EQUILIBRIUM_STATUSES
"""The equilibrium statuses, each averaged on its own: contact-free and with pairs in contact."""


def status_stats(strain, status, err=None, keys=None) -> dict:
    """Over every value of ``strain`` (the seeds of one point): for each status of EQUILIBRIA
    {"mean", "sem", "n"} (sem: standard error over the seeds, with the per-task errors ``err``
    in quadrature: sqrt(sum err^2) / n) and "n_other": tasks without an equilibrium. With the
    task ``keys``, a task stored once per seed (a perfect lattice) counts once."""
    v = np.asarray(strain, float).ravel()
    st = np.asarray(status).astype(str).ravel()
    e = np.zeros_like(v) if err is None else np.asarray(err, float).ravel()
    if keys is not None:
        first = ~replicas(np.asarray(keys).ravel())
        v, st, e = v[first], st[first], e[first]
    out = {}
    for name in EQUILIBRIA:
        m = (st == name) & np.isfinite(v)
        n = int(m.sum())
        if n == 0:
            out[name] = {"mean": float("nan"), "sem": float("nan"), "n": 0}
            continue
        sem = float(v[m].std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0
        per = float(np.sqrt(np.sum(np.where(np.isfinite(e[m]), e[m], 0.0) ** 2)) / n)
        out[name] = {"mean": float(v[m].mean()), "sem": float(np.hypot(sem, per)), "n": n}
    out["n_other"] = int(np.sum(~np.isin(st, EQUILIBRIA)))
    return out


def _point_stats(cube, sel) -> dict:
    sub = cube.sel(sel)
    return status_stats(sub["strain"].values, sub["status"].values,
                        sub["strain_err"].values if "strain_err" in sub else None,
                        sub["task_key"].values if "task_key" in sub else None)


def _mean_over_seeds(da):
    if "seed" in da.dims:
        mean, _ = seed_mean(da)
        return mean
    return da


def _fmt(x, nd=4):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{nd}g}"


def _pct(x):
    return "n/a" if x is None or not np.isfinite(x) else f"{100 * x:+.3g} %"


def _pct_err(row) -> str:
    """'+1.2e-02 +- 3e-03 % (16 seeds)' of one status's stats, or 'none'."""
    if not row or row["n"] == 0:
        return "none"
    return (f"{100 * row['mean']:+.2e} +- {100 * row['sem']:.1e} % ({row['n']} task"
            f"{'s' if row['n'] != 1 else ''})")


def _by_status_text(stats) -> str:
    """'contact-free ...; pairs in contact ...; k without equilibrium' of status_stats."""
    parts = [f"contact-free {_pct_err(stats['converged'])}",
             f"pairs in contact {_pct_err(stats['contact'])}"]
    if stats.get("n_other"):
        parts.append(f"{stats['n_other']} without equilibrium")
    return "; ".join(parts)


def strain_signs(fig6) -> dict:
    """Strain at the largest field per lattice and boundary: "strain" the seed mean of the
    contact-free (converged) tasks, "by_status" every equilibrium status apart."""
    e = float(fig6["E"].max())
    out, by = {}, {}
    for b in fig6["boundary"].values:
        for lat in fig6["lattice"].values:
            da = _mean_over_seeds(_converged(fig6).sel(boundary=b, lattice=lat, E=e))
            out[f"{lat}/{b}"] = float(da)
            by[f"{lat}/{b}"] = _point_stats(fig6, {"boundary": b, "lattice": lat, "E": e})
    return {"E": e, "strain": out, "by_status": by}


def fig9_extrema(fig9) -> dict:
    """ell_max, ell_min of U_el(ell) per lattice and boundary, and U_el(ell = 1) rescaled."""
    sigma = float(param(fig9, "sigma", 200e-9))
    eps_m = float(param(fig9, "eps_m", 2.0))
    scale = 4 * np.pi * EPS0 * eps_m * sigma / E_CHARGE ** 2
    out = {}
    u = _mean_over_seeds(fig9["U_el"].where(fig9["status"] == "converged"))
    ell = fig9["ell"].values
    for b in fig9["boundary"].values:
        for lat in fig9["lattice"].values:
            y = u.sel(boundary=b, lattice=lat).values
            mx, mn = locate_extrema(ell, y)
            i1 = int(np.argmin(np.abs(ell - 1.0)))
            out[f"{lat}/{b}"] = {"ell_max": mx[:, 0].tolist(), "ell_min": mn[:, 0].tolist(),
                                 "U1_rescaled": float(y[i1] * scale) if ell[i1] == 1.0 else None}
    return out


def fig10_windows(fig10) -> dict:
    """Zero crossings and the position of the largest strain of Sigma_z(ell)."""
    out = {}
    s = _converged(fig10)
    ell = fig10["ell"].values
    for b in fig10["boundary"].values:
        for lat in fig10["lattice"].values:
            y = s.sel(boundary=b, lattice=lat).values
            ok = np.isfinite(y)
            out[f"{lat}/{b}"] = {"crossings": zero_crossings(ell, y).tolist(),
                                 "ell_at_max": float(ell[ok][np.argmax(y[ok])]),
                                 "max_strain": float(np.max(y[ok]))}
    return out


def _sign_runs(delta, stats, status):
    """(crossings of the seed mean of ``status`` along delta (NaN points dropped), the deltas
    where it is positive / negative by more than 2 standard errors)."""
    y = np.array([r[status]["mean"] for r in stats])
    e = np.array([r[status]["sem"] for r in stats])
    pos = [float(d) for d, m, s in zip(delta, y, e) if np.isfinite(m) and m > 2 * s]
    neg = [float(d) for d, m, s in zip(delta, y, e) if np.isfinite(m) and m < -2 * s]
    return zero_crossings(delta, y).tolist(), pos, neg


def fig8_reversal(fig8, fig6=None) -> dict:
    """Per lattice along delta: each equilibrium status's seed mean, standard error and count
    (never mixed), the crossings of each mean and where it is significantly (2 standard
    errors) positive or negative; the random composite (fig8's random row, else fig6's random
    tasks at fig8's E and boundary) by status."""
    out = {}
    delta = np.asarray(fig8["delta"].values, float)
    boundary = str(param(fig8, "boundary", "?"))
    for lat in fig8["lattice"].values:
        if lat == "random":
            continue
        stats = [_point_stats(fig8, {"lattice": lat, "delta": d}) for d in fig8["delta"].values]
        row = {"delta": delta.tolist(), "delta_max": float(delta.max()), "boundary": boundary,
               "n_seeds": int(fig8.sizes.get("seed", 1)), "by_status": stats,
               "strain": [r["converged"]["mean"] for r in stats],
               "n_contact": [r["contact"]["n"] for r in stats]}
        for status in EQUILIBRIA:
            cr, pos, neg = _sign_runs(delta, stats, status)
            row[status] = {"crossings": cr, "positive": pos, "negative": neg}
        row["crossings"] = row["converged"]["crossings"]
        out[str(lat)] = row
    ref = None
    if "random" in fig8["lattice"].values:
        sub = fig8.sel(lattice="random")
        ref = status_stats(sub["strain"].values, sub["status"].values,
                           sub["strain_err"].values if "strain_err" in sub else None,
                           sub["task_key"].values if "task_key" in sub else None)
        ref["source"] = "fig8 random row"
    elif fig6 is not None:
        E = float(param(fig8, "E", np.nan))
        ok = ("random" in fig6["lattice"].values and E in fig6["E"].values
              and ("boundary" not in fig6.dims or boundary in fig6["boundary"].values))
        if ok:
            sel = {"lattice": "random", "E": E}
            if "boundary" in fig6.dims:
                sel["boundary"] = boundary
            ref = _point_stats(fig6, sel)
            ref["source"] = f"fig6 random tasks at {E / 1e6:g} MV/m, {boundary}"
    if ref is not None:
        out["random_reference"] = ref
    return out


def magnitudes(cube, boundary=None) -> dict:
    s = _converged(cube)
    if boundary is not None and "boundary" in s.dims:
        s = s.sel(boundary=boundary)
    s = _mean_over_seeds(s)
    st = cube["status"]
    if boundary is not None and "boundary" in st.dims:
        st = st.sel(boundary=boundary)
    out = {}
    for lat in cube["lattice"].values:
        row = {}
        for e in cube["E"].values:
            sel = st.sel(lattice=lat, E=e).values.ravel()
            point = {"lattice": lat, "E": e}
            if boundary is not None and "boundary" in cube.dims:
                point["boundary"] = boundary
            row[f"{e / 1e6:g}"] = {"strain": float(s.sel(lattice=lat, E=e)),
                                   "n_clamped": int(np.sum(sel == "clamped")),
                                   "n_contact": int(np.sum(sel == "contact")),
                                   "n_tasks": int(sel.size),
                                   "by_status": _point_stats(cube, point)}
        out[str(lat)] = row
    return out


def build(results: Path) -> tuple[dict, list]:
    from kernel import theory
    missing: list = []
    data: dict = {}
    fig6 = _open(results, "fig6", missing)
    if fig6 is not None:
        data["signs"] = strain_signs(fig6)
        data["fig6"] = {b: magnitudes(fig6, b) for b in fig6["boundary"].values}
    fig9 = _open(results, "fig9", missing)
    if fig9 is not None:
        data["fig9"] = fig9_extrema(fig9)
    fig10 = _open(results, "fig10", missing)
    if fig10 is not None:
        data["fig10"] = fig10_windows(fig10)
    fig8 = _open(results, "fig8", missing)
    if fig8 is not None:
        data["fig8"] = fig8_reversal(fig8, fig6)
    ps = _open(results, "paper-scale", missing)
    if ps is not None:
        data["paper_scale"] = {"Y": float(param(ps, "Y", np.nan)), **magnitudes(ps)}
    for name, method in STRONG:
        cube = _open(results, name, missing)
        if cube is not None:
            data[name] = {"method": method, "boundary": str(param(cube, "boundary", "?")),
                          "by_Y": {f"{y:g}": magnitudes(cube.sel(Y=y))
                                   for y in np.atleast_1d(cube["Y"].values)}}
    fig11 = _open(results, "fig11", missing)
    if fig11 is not None:
        data["E_c"] = {str(l): float(fig11["E_c"].sel(lattice=l)) for l in fig11["lattice"].values}
    data["eqn47"] = float(theory.maxwell_strain_coefficient(Y=0.1e6, eta=0.0083, eps_p=100.0,
                                                             eps_m=2.0))
    return data, missing


def _fig8_text(v) -> str:
    """The reversal row of one lattice: the contact-free mean's sign along delta (crossings,
    where it is 2 standard errors from zero) and where contact equilibria take over."""
    parts = []
    for status, what in (("converged", "contact-free"), ("contact", "pairs in contact")):
        r = v.get(status)
        if not r:
            continue
        n = [row[status]["n"] for row in v["by_status"]]
        have = [d for d, k in zip(v["delta"], n) if k]
        if not have:
            continue
        cr = ", ".join(f"{x:.2f}" for x in r["crossings"]) or "none"
        parts.append(f"{what} (delta {have[0]:g}-{have[-1]:g}): crossings {cr}; > 0 by 2 SE at "
                     f"{', '.join(f'{d:g}' for d in r['positive']) or 'none'}; < 0 by 2 SE at "
                     f"{', '.join(f'{d:g}' for d in r['negative']) or 'none'}")
    return "; ".join(parts) or f"none up to {v['delta_max']:g}"


FIG6_CLAIMS = (("random", "250", "about -50 %"), ("fcc", "200", "about +12 %"),
               ("bcc", "250", "largest elongation"))
"""(lattice, field [MV/m], the paper's claim) of Fig. 6's magnitudes."""


def _magnitude_rows(mag, claims, what, where) -> list:
    """Table rows of ``magnitudes`` output for each claim: every equilibrium status apart."""
    rows = []
    for lat, e, paper in claims:
        if lat in mag and e in mag[lat]:
            m = mag[lat][e]
            note = f", {m['n_clamped']}/{m['n_tasks']} clamped" if m["n_clamped"] else ""
            rows.append(f"| Fig. 6 {lat.upper()} strain at {e} MV/m{what} | {paper} | "
                        f"{_by_status_text(m['by_status'])} | {where}{note} |")
    return rows


def _strong_rows(name, strong) -> list:
    """Rows of a strong-regime cube: Fig. 6's claims (and SC's contraction) at each modulus."""
    rows = []
    for y, mag in strong["by_Y"].items():
        what = ", soft matrix" if float(y) < 1e4 else ""
        rows += _magnitude_rows(mag, FIG6_CLAIMS + (("sc", "250", "contraction"),),
                                f"{what}, {strong['method']}",
                                f"{name}, {strong['boundary']}, Y = {float(y):g} Pa")
    return rows


def table(data: dict) -> str:
    rows = ["| paper's claim | paper | ours | convention / note |", "|---|---|---|---|"]
    if "signs" in data:
        e = data["signs"]["E"] / 1e6
        for key, v in data["signs"]["strain"].items():
            lat, b = key.split("/")
            by = data["signs"].get("by_status", {}).get(key)
            ours = _by_status_text(by) if by else _pct(v)
            rows.append(f"| sign of strain, {lat.upper()}, ell = 1, {e:g} MV/m | "
                        f"{PAPER_SIGN[lat]} | {ours} | {b} |")
    if "fig9" in data:
        for key, v in data["fig9"].items():
            lat, b = key.split("/")
            if lat in PAPER_EXTREMA:
                pm, pn = PAPER_EXTREMA[lat]
                rows.append(f"| Fig. 9 {lat.upper()} ell_max, ell_min | {pm}, {pn} | "
                            f"{', '.join(f'{x:.4f}' for x in v['ell_max']) or 'none'}; "
                            f"{', '.join(f'{x:.4f}' for x in v['ell_min']) or 'none'} | {b} |")
        for key, v in data["fig9"].items():
            lat, b = key.split("/")
            if lat in PAPER_U1:
                rows.append(f"| Fig. 9 {lat.upper()} rescaled U_el(ell = 1) | {PAPER_U1[lat]:.3g} | "
                            f"{_fmt(v['U1_rescaled'], 3)} | {b} (4 pi eps0 eps_m sigma U/e^2) |")
    if "fig10" in data:
        for key, v in data["fig10"].items():
            lat, b = key.split("/")
            if lat == "sc":
                continue
            cr = ", ".join(f"{x:.3f}" for x in v["crossings"]) or "none"
            paper = "window; max near 1" if lat == "bcc" else "window; max near 0.75"
            rows.append(f"| Fig. 10 {lat.upper()} elongation window (zero crossings); ell at max | "
                        f"{paper} | {cr}; {v['ell_at_max']:.2f} | {b} |")
    if "fig8" in data:
        for lat, v in data["fig8"].items():
            if lat in ("sc", "random_reference"):
                continue
            rows.append(f"| Fig. 8 {lat.upper()} turns to contraction at delta | about 0.8 | "
                        f"{_fig8_text(v)} | {v.get('boundary', '?')}, {v.get('n_seeds', '?')} "
                        "seeds per delta |")
        ref = data["fig8"].get("random_reference")
        if ref:
            rows.append(f"| Fig. 8 random composite (the large-delta limit) | about -50 % | "
                        f"{_by_status_text(ref)} | {ref.get('source', '')} |")
    if "fig6" in data:
        for b, mag in data["fig6"].items():
            rows += _magnitude_rows(mag, FIG6_CLAIMS, "", f"{b}, Y = 0.1 MPa")
    if "paper_scale" in data:
        ps = data["paper_scale"]
        rows += _magnitude_rows(ps, FIG6_CLAIMS + (("sc", "250", "contraction"),),
                                ", soft matrix", f"paper-scale, Y = {ps['Y']:g} Pa")
    for name, _ in STRONG:
        if name in data:
            rows += _strong_rows(name, data[name])
    rows.append(f"| eqn 47 Maxwell coefficient [m^2/V^2] | 4.42e-17 | {data['eqn47']:.4g} | "
                "eta = 0.0083 (the 0.083 printed in section 5 is a typo) |")
    if "E_c" in data:
        ec = ", ".join(f"{k.upper()} {v / 1e6:.0f}" for k, v in data["E_c"].items())
        rows.append(f"| E_c (eqn A5) [MV/m] | about 500 | {ec} | A5 as printed, r_p* per lattice |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline compare",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default=None, help="results directory")
    args = ap.parse_args(argv)
    results = results_dir(args.results)
    data, missing = build(results)
    text = table(data)
    print(text)
    if missing:
        print("\nmissing cubes: " + "; ".join(missing), file=sys.stderr)
    results.mkdir(parents=True, exist_ok=True)
    # atomically, replacing (never following) a link planted at either name
    atomic_write_text(results / "comparison.md", text + "\n")
    atomic_write_text(results / "comparison.json", json.dumps(data, indent=1, default=float)
                      + "\n")
    return 1 if missing else 0  # an incomplete comparison is not a success


if __name__ == "__main__":
    sys.exit(main())
