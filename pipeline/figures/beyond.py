"""Figures of the campaigns beyond the paper (docs/beyond-the-paper.md), from stored cubes only.

- ``design-map`` (campaigns/design-map.yaml, the design scene): which perfect-lattice composite
  elongates most per V^2 and up to which field; Sigma/E^2 beside the Maxwell term of eqn 47 and
  the onset field over eta x eps_p/eps_m at ell = 1, and both over ell (docs/design-map.md).
- ``orthorhombic`` (campaigns/orthorhombic.yaml): does a BCO or FCO box appear anywhere, from
  the stored lateral strain ratio L_x/L_y - 1 of the orthorhombic relaxation.
- ``spring-laws`` (campaigns/spring-laws.yaml, also spring-laws-short.yaml): strain against E
  up to the clamping field for each spring law at the paper-scale modulus.

Status rule as everywhere (pipeline.figures.tools): only tasks with an equilibrium enter a
curve; the others are marked and counted.
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from kernel.constants import LATTICES
from kernel.onset import ONSET_MODES

from pipeline.figures.style import DOUBLE, caption, figure_legend, panel_title, sci_text, styled
from pipeline.analysis.cubes import param
from pipeline.figures.tools import (MAXWELL_STYLE, add_mark_legend, cut_note, lattice_style,
                                    param_note, plot_series, strain_pct)

_ETA_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02")
_BOUNDARY_LS = {"tinfoil": "-", "vacuum-box": "--", "vacuum-box-center": ":"}


def _converged(ds, name):
    """``ds[name]`` where the task converged, NaN elsewhere."""
    return ds[name].where(ds["status"] == "converged")


def _ell_one(ds):
    ells = np.asarray(ds["ell"].values, float)
    return float(ells[np.argmin(abs(ells - 1.0))])


def best_composite(ds):
    """The grid point with the largest converged Sigma/E^2 (a dict of its coordinates and
    values), over the whole cube or, with ``ell`` fixed, at that ell."""
    coef = _converged(ds, "strain_coefficient")
    if not np.isfinite(coef).any():
        return None
    idx = coef.argmax(...)
    point = {d: ds[d].values[int(i)] for d, i in idx.items()}
    at = ds.isel({d: int(i) for d, i in idx.items()})
    point.update({v: float(at[v]) for v in ("strain_coefficient", "strain_coefficient_err",
                                            "strain_coefficient_maxwell", "E_onset",
                                            "strain_onset", "onset_mode")})
    return point


def _describe_best(ds, p, eps_m):
    mode = ONSET_MODES[int(p["onset_mode"])]
    return (f"{str(p['lattice']).upper()} ({p['boundary']}), $\\eta$ = {p['eta']:g}, "
            f"$\\varepsilon_p/\\varepsilon_m$ = {p['eps_p'] / eps_m:g}, $\\ell$ = {p['ell']:g}: "
            f"$\\Sigma/E^2$ = {p['strain_coefficient']:.3g} $\\pm$ "
            f"{p['strain_coefficient_err']:.1g} m$^2$/V$^2$ (Maxwell "
            f"{p['strain_coefficient_maxwell']:.3g}) up to $E_{{onset}}$ = "
            f"{p['E_onset'] / 1e6:.4g} MV/m ({mode}, strain {100 * p['strain_onset']:.3g} %)")


@styled
def fig_design_map(ds):
    """Design map (design scene): rows (a-c) |Sigma/E^2| [m^2/V^2] against eps_p/eps_m at
    ell = 1, one panel per lattice, one colour per eta, filled symbols an elongation and open
    ones a contraction, solid lines tin-foil and dashed vacuum-box, the magnitude of the Maxwell
    coefficient of eqn 47 (a contraction) in green; (d-f) the onset field E_onset [MV/m] on the
    same axes (a lattice unstable at any field is said in the panel); (g-i) at the largest eta
    and contrast, Sigma/E^2 (the Maxwell value written in the panel), E_onset and the strain at
    onset over ell per lattice. The title names the composite with the largest Sigma/E^2
    and its onset field. Needs the design scene's variables and status."""
    for name in ("strain_coefficient", "E_onset", "strain_coefficient_maxwell", "status"):
        if name not in ds:
            raise ValueError(f"design-map figure needs `{name}` (the design scene)")
    for dim in ("lattice", "boundary", "eta", "eps_p", "ell"):
        if dim not in ds.dims:     # a campaign that fixed it: a dim of length one
            ds = ds.expand_dims(dim) if dim in ds.coords else ds.expand_dims(
                {dim: [param(ds, dim)]})
    eps_m = float(param(ds, "eps_m", 2.0))
    lats = [str(v) for v in ds["lattice"].values]
    bounds = [str(v) for v in ds["boundary"].values]
    etas = np.asarray(ds["eta"].values, float)
    contrast = np.asarray(ds["eps_p"].values, float) / eps_m
    ell1 = _ell_one(ds)
    fig = Figure(figsize=(DOUBLE, 8.2), layout="constrained")
    axes = fig.subplots(3, max(3, len(lats)), squeeze=False)
    coef = _converged(ds, "strain_coefficient")
    onset_e = _converged(ds, "E_onset")
    for j, lat in enumerate(lats):
        _design_lattice_panels(ds, axes[0, j], axes[1, j], lat, bounds, etas, contrast, coef,
                               onset_e, ell1, k=(j, len(lats) + j))
    row_note = _design_over_ell(ds, axes[2], lats, bounds, etas.max(),
                                float(ds["eps_p"].values.max()), first=2 * len(lats))
    axes[0, 0].plot([], [], color=MAXWELL_STYLE["color"], ls=":", label="Maxwell (eqn 47)")
    axes[0, 0].plot([], [], ls="none", marker="o", color="0.3", label="elongation")
    axes[0, 0].plot([], [], ls="none", marker="o", mfc="white", mec="0.3", label="contraction")
    for b in bounds:
        axes[0, 0].plot([], [], color="0.3", ls=_BOUNDARY_LS.get(b, "-."), label=b)
    figure_legend(fig, [axes[0, 0], axes[1, 0], axes[2, 0]], ncols=6)
    lines = [param_note(ds, ("Y", "eps_m", "sigma", "N"))]
    for b in bounds:
        best = best_composite(ds.sel(boundary=[b]))
        if best is not None:
            lines.append("most elongation per $E^2$: " + _describe_best(ds, best, eps_m))
    lines.append(row_note)
    n_bad = int((ds["status"] != "converged").sum())
    if n_bad:
        lines.append(f"{n_bad} tasks without a result are left out")
    caption(fig, "Design map: strain per $E^2$ and the field up to which the balance is stable "
            "(perfect lattices, kernel.onset)", *lines)
    return fig


def _design_lattice_panels(ds, ax_s, ax_e, lat, bounds, etas, contrast, coef, onset_e, ell1, *,
                           k):
    """|Sigma/E^2| (ax_s) and E_onset (ax_e) of one lattice against the contrast at ell1, one
    colour per eta, one line style per boundary; k: the two panels' letters."""
    unstable_everywhere = True
    for i, eta in enumerate(etas):
        colour = _ETA_COLOURS[i % len(_ETA_COLOURS)]
        for b in bounds:
            sel = dict(lattice=lat, boundary=b, eta=eta, ell=ell1)
            c = np.asarray(coef.sel(sel).values, float)
            ls = _BOUNDARY_LS.get(b, "-.")
            ax_s.plot(contrast, abs(c), ls=ls, color=colour, lw=0.8)
            pos, neg = c > 0, c < 0
            ax_s.plot(contrast[pos], c[pos], ls="none", marker="o", color=colour, ms=3)
            ax_s.plot(contrast[neg], -c[neg], ls="none", marker="o", mfc="white",
                      mec=colour, ms=3)
            e = np.asarray(onset_e.sel(sel).values, float)
            ok = np.isfinite(e) & (e > 0)
            unstable_everywhere &= not ok.any()
            ax_e.plot(contrast[ok], e[ok] / 1e6, ls=ls, marker="o", color=colour, ms=3,
                      label=(f"$\\eta$ = {eta:g}" if b == bounds[0] else None))
        m = -np.asarray(ds["strain_coefficient_maxwell"].sel(
            lattice=lat, boundary=bounds[0], eta=eta, ell=ell1).values, float)
        ax_s.plot(contrast, m, color=MAXWELL_STYLE["color"], ls=":", lw=0.8)
    for ax in (ax_s, ax_e):
        ax.set_xscale("log")
        if not (ax is ax_e and unstable_everywhere):   # a log axis needs a value > 0
            ax.set_yscale("log")
        ax.set_xlabel(r"$\varepsilon_p/\varepsilon_m$")
    ax_s.set_ylabel(r"$|\Sigma/E^2|$ [m$^2$/V$^2$]")
    ax_e.set_ylabel(r"$E_{onset}$ [MV/m]")
    panel_title(ax_s, k[0], f"{lat.upper()}, $\\ell$ = {ell1:g}")
    panel_title(ax_e, k[1], f"{lat.upper()}, onset field")
    if unstable_everywhere:
        ax_e.text(0.5, 0.5, "unstable at any field\n($E_{onset}$ = 0 on this grid)",
                  transform=ax_e.transAxes, ha="center", va="center")
        ax_e.set_xlim(contrast.min(), contrast.max())
        ax_e.set_yticks([])


def _design_over_ell(ds, axes, lats, bounds, eta, eps_p, *, first):
    """Row (g-i) of the design map: Sigma/E^2, E_onset and the strain at onset over ell."""
    ell = np.asarray(ds["ell"].values, float)
    for lat in lats:
        st = lattice_style(lat)
        for b in bounds:
            sel = dict(lattice=lat, boundary=b, eta=eta, eps_p=eps_p)
            ls = _BOUNDARY_LS.get(b, "-.")
            kw = dict(color=st["color"], marker=st["marker"], ms=3, ls=ls)
            label = st["label"] if b == bounds[0] else None
            axes[0].plot(ell, _converged(ds, "strain_coefficient").sel(sel).values, label=label,
                         **kw)
            e = np.asarray(_converged(ds, "E_onset").sel(sel).values, float)
            axes[1].plot(ell, np.where(e > 0, e, np.nan) / 1e6, **kw)
            s = np.asarray(_converged(ds, "strain_onset").sel(sel).values, float)
            axes[2].plot(ell, np.where(e > 0, 100 * s, np.nan), **kw)
    # the Maxwell term (independent of ell) would flatten the lattice curves: it is written
    maxwell = float(ds["strain_coefficient_maxwell"].isel(lattice=0, boundary=0, ell=0).sel(
        eta=eta, eps_p=eps_p))
    axes[0].text(0.97, 0.3, f"Maxwell (eqn 47):\n{sci_text(maxwell)} m$^2$/V$^2$", ha="right",
                 transform=axes[0].transAxes, color=MAXWELL_STYLE["color"])
    axes[0].set_ylabel(r"$\Sigma/E^2$ [m$^2$/V$^2$]")
    axes[0].ticklabel_format(axis="y", style="sci", scilimits=(-2, 3), useMathText=True)
    axes[1].set_yscale("log")
    axes[1].set_ylabel(r"$E_{onset}$ [MV/m]")
    axes[2].set_ylabel("strain at onset [%]")
    eps_m = float(param(ds, "eps_m", 2.0))
    for k, (ax, what) in enumerate(zip(axes, ("strain per $E^2$", "onset field",
                                              "strain at onset"))):
        ax.set_xlabel(r"$\ell$")
        panel_title(ax, first + k, what)
    return (f"(g-i): $\\eta$ = {eta:g}, $\\varepsilon_p/\\varepsilon_m$ = {eps_p / eps_m:g}; "
            "SC ends where its onset is 0 (unstable at any field)")


@styled
def fig_orthorhombic(ds):
    """Orthorhombic relaxation: the lateral strain ratio L_x/L_y - 1 (``lateral_ratio`` with
    ``lateral_ratio_err``) against E [MV/m], one panel per lattice and boundary, one colour per
    ell, solid delta = 0 and dashed the displaced lattices; tasks without an equilibrium are grey
    crosses. The title counts the points where the box is orthorhombic (|ratio| above 1e-3 and
    above three times its error), the answer to "does BCO/FCO appear"."""
    if "lateral_ratio" not in ds:
        raise ValueError("orthorhombic figure needs `lateral_ratio` (relax: orthorhombic)")
    lats = [str(v) for v in ds["lattice"].values] if "lattice" in ds.dims else [None]
    bounds = [str(v) for v in ds["boundary"].values] if "boundary" in ds.dims else [None]
    ells = np.asarray(ds["ell"].values, float) if "ell" in ds.dims else [None]
    deltas = np.asarray(ds["delta"].values, float) if "delta" in ds.dims else [None]
    E = np.asarray(ds["E"].values, float)
    fig = Figure(figsize=(DOUBLE, 1.0 + 2.1 * len(bounds)), layout="constrained")
    axes = fig.subplots(len(bounds), len(lats), squeeze=False)
    ok = ds["status"].isin(["converged", "contact"])
    ratio, err = ds["lateral_ratio"].where(ok), ds["lateral_ratio_err"].where(ok)
    found = (abs(ratio) > 1e-3) & (abs(ratio) > 3 * err)
    k = 0
    for r, b in enumerate(bounds):
        for c, lat in enumerate(lats):
            ax = axes[r, c]
            for i, ell in enumerate(ells):
                colour = _ETA_COLOURS[i % len(_ETA_COLOURS)]
                for d in deltas:
                    sel = {n: v for n, v in (("lattice", lat), ("boundary", b), ("ell", ell),
                                             ("delta", d)) if v is not None}
                    y = np.asarray(ratio.sel(sel).values, float)
                    e = np.asarray(err.sel(sel).values, float)
                    ax.errorbar(E / 1e6, y, yerr=e, color=colour, marker="o", ms=3,
                                ls="--" if d else "-",
                                label=(f"$\\ell$ = {ell:g}" if not d and r == c == 0
                                       else None))
                    bad = ~np.asarray(ok.sel(sel).values, bool)
                    ax.plot(E[bad] / 1e6, np.zeros(bad.sum()), ls="none", marker="x",
                            color="grey", ms=5)
            ax.set_xlabel("$E$ [MV/m]")
            ax.set_ylabel("$L_x/L_y - 1$")
            panel_title(ax, k, " ".join(t for t in ((lat or "").upper(), b or "") if t))
            k += 1
    axes[0, 0].plot([], [], color="0.3", ls="--", label=r"displaced ($\delta$ > 0)")
    axes[0, 0].plot([], [], ls="none", marker="x", color="grey", label="no equilibrium")
    figure_legend(fig, [axes[0, 0]], ncols=5)
    n_found, n_ok = int(found.sum()), int(ok.sum())
    worst = float(abs(ratio).max()) if n_ok else float("nan")
    per_delta = ""
    if "delta" in ds.dims:
        per_delta = "; ".join(f"$\\delta$ = {d:g}: largest "
                              f"{float(abs(ratio.sel(delta=d)).max()):.3g}" for d in deltas)
    caption(fig, "Orthorhombic relaxation: does a BCO/FCO box appear?",
            f"orthorhombic ($|L_x/L_y - 1|$ > 1e-3 and > 3 x its error) at {n_found} of {n_ok} "
            f"equilibria; largest $|L_x/L_y - 1|$ = {worst:.3g}; "
            f"{int(ds['status'].size - n_ok)} tasks without an equilibrium", per_delta,
            param_note(ds, ("Y", "eta", "eps_p", "eps_m", "N")))
    return fig


@styled
def fig_spring_laws(ds):
    """Spring laws: strain [%] against E [MV/m] for each spring law (``springs`` axis), one
    panel per lattice, up to and beyond the clamping field; contact points open, tasks without
    an equilibrium (clamped: no balance) grey crosses on the zero line."""
    if "springs" not in ds.dims or "strain" not in ds:
        raise ValueError("spring-laws figure needs a `springs` axis and `strain`")
    lats = [str(v) for v in ds["lattice"].values] if "lattice" in ds.dims else [None]
    E = np.asarray(ds["E"].values, float)
    fig = Figure(figsize=(DOUBLE, 3.0), layout="constrained")
    axes = fig.subplots(1, len(lats), squeeze=False)[0]
    law_ls = {"hookean": "-", "fene": "--", "langevin": "-."}
    notes, kinds = [], set()
    for k, lat in enumerate(lats):
        ax = axes[k]
        st = lattice_style(lat) if lat in LATTICES else {}
        for law in [str(v) for v in ds["springs"].values]:
            sel = {"springs": law, **({"lattice": lat} if lat else {})}
            y, e, marks = strain_pct(ds, sel, ("E",), notes)
            style = dict(color=st.get("color", "0.3"), marker=st.get("marker", "o"))
            kinds |= plot_series(ax, E / 1e6, y, e, marks, style, ls=law_ls.get(law, ":"))
        ax.set_xlabel("$E$ [MV/m]")
        ax.set_ylabel(r"strain $\Sigma_z$ [%]")
        panel_title(ax, k if len(lats) > 1 else None, (lat or "").upper())
    for law in [str(v) for v in ds["springs"].values]:   # the law is the line style
        axes[0].plot([], [], color="0.3", ls=law_ls.get(law, ":"), label=law)
    add_mark_legend(axes[0], kinds)
    figure_legend(fig, [axes[0]], ncols=5)
    ext = param(ds, "max_extension")
    caption(fig, "Strain against field for each spring law (same small-strain modulus)",
            param_note(ds, ("Y", "eta", "eps_p", "eps_m", "N", "boundary"))
            + (f", max_extension = {ext}" if ext is not None else ", max_extension default 4"),
            cut_note(notes))
    return fig
