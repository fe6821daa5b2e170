"""The comparison with the paper, regenerated from stored cubes only.

``python -m pipeline compare`` reads the fig6, fig8, fig9, fig10, fig11 and paper-scale cubes,
derives the numbers the paper quotes (strain signs, Fig. 9 extrema, Fig. 10 elongation windows,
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

from kernel.constants import E_CHARGE, EPS0

from .figures import locate_extrema, param, seed_mean, zero_crossings
from .store import results_dir

LATTICE_ORDER = ("sc", "bcc", "fcc", "random")
PAPER_SIGN = {"sc": "-", "bcc": "+", "fcc": "+", "random": "-"}
PAPER_EXTREMA = {"bcc": (0.7664, 1.6565), "fcc": (0.5637, 1.241)}
PAPER_U1 = {"fcc": -3.16e-3, "bcc": -1.52e-2, "sc": -3.05e-2}


def _open(results: Path, name: str, missing: list):
    path = results / f"{name}.nc"
    if not path.exists():
        missing.append(f"{name} (run `python -m pipeline campaign {name}.yaml`)")
        return None
    return xr.open_dataset(path)


def _converged(cube, var="strain"):
    """The variable with non-converged tasks masked (a clamped solve is no strain)."""
    return cube[var].where(cube["status"] == "converged")


def _mean_over_seeds(da):
    if "seed" in da.dims:
        mean, _ = seed_mean(da)
        return mean
    return da


def _fmt(x, nd=4):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{nd}g}"


def _pct(x):
    return "n/a" if x is None or not np.isfinite(x) else f"{100 * x:+.3g} %"


def strain_signs(fig6) -> dict:
    """Strain at the largest field per lattice and boundary (seed mean of converged tasks)."""
    e = float(fig6["E"].max())
    out = {}
    for b in fig6["boundary"].values:
        for lat in fig6["lattice"].values:
            da = _mean_over_seeds(_converged(fig6).sel(boundary=b, lattice=lat, E=e))
            out[f"{lat}/{b}"] = float(da)
    return {"E": e, "strain": out}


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


def fig8_reversal(fig8) -> dict:
    out = {}
    s = _mean_over_seeds(_converged(fig8))
    for lat in fig8["lattice"].values:
        if lat == "random":
            continue
        y = s.sel(lattice=lat).values
        out[lat] = {"crossings": zero_crossings(fig8["delta"].values, y).tolist(),
                    "delta_max": float(fig8["delta"].max()),
                    "strain": y.tolist()}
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
            row[f"{e / 1e6:g}"] = {"strain": float(s.sel(lattice=lat, E=e)),
                                   "n_clamped": int(np.sum(sel == "clamped")),
                                   "n_tasks": int(sel.size)}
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
        data["fig8"] = fig8_reversal(fig8)
    ps = _open(results, "paper-scale", missing)
    if ps is not None:
        data["paper_scale"] = {"Y": float(param(ps, "Y", np.nan)), **magnitudes(ps)}
    fig11 = _open(results, "fig11", missing)
    if fig11 is not None:
        data["E_c"] = {str(l): float(fig11["E_c"].sel(lattice=l)) for l in fig11["lattice"].values}
    data["eqn47"] = float(theory.maxwell_strain_coefficient(Y=0.1e6, eta=0.0083, eps_p=100.0,
                                                             eps_m=2.0))
    return data, missing


def table(data: dict) -> str:
    rows = ["| paper's claim | paper | ours | convention / note |", "|---|---|---|---|"]
    if "signs" in data:
        e = data["signs"]["E"] / 1e6
        for key, v in data["signs"]["strain"].items():
            lat, b = key.split("/")
            rows.append(f"| sign of strain, {lat.upper()}, ell = 1, {e:g} MV/m | "
                        f"{PAPER_SIGN[lat]} | {_pct(v)} | {b} |")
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
            if lat == "sc":
                continue
            cr = ", ".join(f"{x:.2f}" for x in v["crossings"]) or f"none up to {v['delta_max']:g}"
            rows.append(f"| Fig. 8 {lat.upper()} turns to contraction at delta | about 0.8 | {cr} | "
                        "vacuum-box, 3 seeds |")
    if "fig6" in data:
        for b, mag in data["fig6"].items():
            for lat, e, paper in (("random", "250", "about -50 %"), ("fcc", "200", "about +12 %"),
                                  ("bcc", "250", "largest elongation")):
                if lat in mag and e in mag[lat]:
                    m = mag[lat][e]
                    note = f", {m['n_clamped']}/{m['n_tasks']} clamped" if m["n_clamped"] else ""
                    rows.append(f"| Fig. 6 {lat.upper()} strain at {e} MV/m | {paper} | "
                                f"{_pct(m['strain'])} | {b}, Y = 0.1 MPa{note} |")
    if "paper_scale" in data:
        ps = data["paper_scale"]
        for lat, e, paper in (("random", "250", "about -50 %"), ("fcc", "200", "about +12 %"),
                              ("bcc", "250", "largest elongation"), ("sc", "250", "contraction")):
            if lat in ps and e in ps[lat]:
                m = ps[lat][e]
                note = f", {m['n_clamped']}/{m['n_tasks']} clamped" if m["n_clamped"] else ""
                rows.append(f"| Fig. 6 {lat.upper()} strain at {e} MV/m, soft matrix | {paper} | "
                            f"{_pct(m['strain'])} | paper-scale, Y = {ps['Y']:g} Pa{note} |")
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
    (results / "comparison.md").write_text(text + "\n")
    (results / "comparison.json").write_text(json.dumps(data, indent=1, default=float) + "\n")
    return 1 if missing else 0  # an incomplete comparison is not a success


if __name__ == "__main__":
    sys.exit(main())
