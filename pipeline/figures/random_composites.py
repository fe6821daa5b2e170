"""Figures of the random-composite study (campaigns finite-size and finite-size-disorder), made
from stored cubes only, with the analysis of :mod:`pipeline.analysis.finite_size`.

- ``fig_finite_size(ds)``: Sigma/E^2 of the random composite against the scaling variable of
  the chosen fit (1/N unless the data prefer another), one panel per group of boundary
  conventions with identical values; the total and both parts with their seed errors, the fits
  and the extrapolated values at N -> infinity; below, the tin-foil values against N
  (logarithmic) with every model's fit and the extrapolated band, the seed spread times
  sqrt(N) (constant for a self-averaging quantity), and each model's extrapolated value minus
  the chosen one's.
- ``fig_finite_size_disorder(ds)``: Sigma/E^2 of SC, BCC and FCC against the randomness delta
  (eqn 54), total and both parts, BCC and FCC zoomed with their zero crossings, with the random
  composite at the same N (its delta = 0 row: a displaced random structure keeps the network of
  its undisplaced positions) and, when the finite-size cube is stored beside this one, its
  N -> infinity value.

Display units: 1e-21 m^2/V^2 (the cubes hold SI).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from kernel.constants import DEFAULT_BOUNDARY

from pipeline.analysis import finite_size as fs
from pipeline.figures.style import (DOUBLE, boundary_notes, caption, figure_legend, panel_title,
                                    styled)
from pipeline.analysis.cubes import param
from pipeline.figures.tools import LATTICE_STYLE, MARKERSIZE, lattice_style, param_note, small_text

UNIT = 1e-21
UNIT_TEXT = r"$10^{-21}$ m$^2$/V$^2$"
PART_STYLE = {
    "total": dict(color="black", marker="o", label=r"total $\Sigma/E^2$"),
    "frozen": dict(color="tab:blue", marker="s", label="frozen structure"),
    "relaxation": dict(color="tab:red", marker="^", label="relaxation"),
}
SCALING_TEXT = {"1/N": "$1/N$", "N^-2/3": "$N^{-2/3}$", "N^-1/3": "$N^{-1/3}$",
                "1/N + 1/N^2": "$1/N$"}
MODEL_STYLE = {"1/N": "-", "N^-2/3": "--", "N^-1/3": ":", "1/N + 1/N^2": "-."}
MODEL_TEXT = {"1/N": "$1/N$", "N^-2/3": "$N^{-2/3}$", "N^-1/3": "$N^{-1/3}$",
              "1/N + 1/N^2": "$1/N + 1/N^2$"}
"""The fit models of pipeline.analysis.finite_size in math text."""
HOLE_STYLE = dict(color="tab:cyan", ls=(0, (1, 1.2)), lw=1.6, zorder=0)


def _scaling(model: str, N):
    """The abscissa of a model's fit: its (leading) N^-p."""
    return np.asarray(N, float) ** -fs.MODELS[model][0]


@styled
def fig_finite_size(ds):
    """Finite-size figure of the random composite (module docstring). Needs a linear-scene
    cube with dims (N, seed, boundary)."""
    st = fs.seed_statistics(ds)
    groups = fs.boundary_groups(ds)[:3]
    ex_tin = {p: fs.extrapolate(st, p, groups[0][0]) for p in fs.PARTS}
    model = ex_tin["total"].chosen
    N = np.asarray(st["N"].values, float)
    x = _scaling(model, N)
    fig = Figure(figsize=(DOUBLE, 5.6), layout="constrained")
    axes = fig.subplots(2, 3)
    k = 0
    for ax, group in zip(axes[0], groups):
        b = group[0]
        for part, sty in PART_STYLE.items():
            s = st.sel(part=part, **({"boundary": b} if b else {}))
            m, e = s["mean"].values / UNIT, s["sem"].values / UNIT
            ax.errorbar(x, m, yerr=e, ls="none", ms=MARKERSIZE - 1, color=sty["color"],
                        marker=sty["marker"], label=sty["label"], lw=0.8)
            f = fs.extrapolate(st, part, b).fits[model]
            xx = np.linspace(0, x.max(), 50)
            # x = N^-p: N = x^(-1/p), infinite at x = 0 (the fit's limit)
            nn = np.full_like(xx, np.inf)
            nn[1:] = xx[1:] ** (-1 / fs.MODELS[model][0])
            ax.plot(xx, f.predict(nn) / UNIT, color=sty["color"], lw=0.8)
            ax.errorbar([0], [f.S_inf / UNIT], yerr=[f.S_inf_err / UNIT], color=sty["color"],
                        marker="D", ms=MARKERSIZE + 1, mfc="white", mew=1.0, lw=1.0,
                        label=r"$N\to\infty$ (fit)" if part == "total" else None)
        if b in (None, DEFAULT_BOUNDARY):
            hole = fs.correlation_hole_coefficient(ds) / UNIT
            ax.axhline(hole, label=r"correlation hole $-\rho^2\mu^2/(5\varepsilon_0"
                                   r"\varepsilon_m Y)$", **HOLE_STYLE)
        ax.axhline(0, color="0.6", lw=0.5)
        ax.set_xlabel(f"{SCALING_TEXT[model]}  (fit: {MODEL_TEXT.get(model, model)})")
        ax.set_xlim(-0.04 * x.max(), 1.05 * x.max())
        if k == 0:
            ax.set_ylabel(rf"$\Sigma/E^2$ [{UNIT_TEXT}]")
        panel_title(ax, k, " = ".join(str(g) for g in group if g)
                    or str(param(ds, "boundary", "")))
        k += 1
    for ax in axes[0][len(groups):]:
        ax.set_axis_off()
    _against_n(axes[1][0], st, groups[0][0], N, k)
    _spread(axes[1][1], st, groups[0][0], N, k + 1)
    _models(axes[1][2], ex_tin, k + 2)
    figure_legend(fig, [axes[0][0], axes[1][0]], ncols=4,
                  first=[s["label"] for s in PART_STYLE.values()])
    n_seeds = int(st["n_used"].sel(part="total").min())
    sg = ex_tin["total"].best.sign()
    ex = ex_tin["total"].best
    notes = boundary_notes([b for g in groups for b in g])
    excluded = fs.excluded_text(st)
    caption(fig, "Random composite, linear response: finite-size scaling of $\\Sigma/E^2$",
            f"{param_note(ds, ('Y', 'eta', 'eps_p', 'eps_m'))}; at least {n_seeds} seeds per "
            f"$N$ (mean and standard error), {excluded}; tin-foil $N\\to\\infty$: "
            f"{ex.S_inf / UNIT:.3f} $\\pm$ {ex.S_inf_err / UNIT:.3f} ({model}, $\\chi^2$/dof = "
            f"{ex.chi2:.1f}/{ex.dof}), {sg['z']:+.0f} standard errors from 0",
            _finite_size_panels(k), notes)
    return fig


def _finite_size_panels(k: int) -> str:
    """The caption's reading of the panels; ``k``: the number of top-row panels."""
    a = "abcdefghijklmnopqrstuvwxyz"
    top = f"(a-{a[k - 1]})" if k > 1 else "(a)"
    return (f"{top}: the boundary conventions with equal values share a panel; ({a[k]}) the "
            "bands are the extrapolated values $N\\to\\infty$ $\\pm$ their standard error; "
            f"({a[k + 1]}) the seed spread times $\\sqrt{{N}}$ is flat for a self-averaging "
            f"quantity; ({a[k + 2]}) filled: the chosen model")


def _against_n(ax, st, b, N, k):
    """Tin-foil values against N (log) with every model's fit of the total and the chosen
    extrapolated band of each part."""
    for part, sty in PART_STYLE.items():
        s = st.sel(part=part, **({"boundary": b} if b else {}))
        ax.errorbar(N, s["mean"].values / UNIT, yerr=s["sem"].values / UNIT, ls="none",
                    ms=MARKERSIZE - 1, color=sty["color"], marker=sty["marker"], lw=0.8)
        ex = fs.extrapolate(st, part, b)
        f = ex.best
        ax.axhspan((f.S_inf - f.S_inf_err) / UNIT, (f.S_inf + f.S_inf_err) / UNIT,
                   color=sty["color"], alpha=0.2, lw=0)
        nn = np.geomspace(N.min(), N.max(), 100)
        for name, g in ex.fits.items():
            ax.plot(nn, g.predict(nn) / UNIT, color=sty["color"], lw=0.7, ls=MODEL_STYLE[name],
                    label=f"fit {MODEL_TEXT.get(name, name)}" if part == "total" else None)
    ax.set_xscale("log", base=2)
    ax.set_xticks(N[::2], [f"{int(n)}" for n in N[::2]], rotation=30)
    ax.minorticks_off()
    ax.axhline(0, color="0.6", lw=0.5)
    ax.set_xlabel("$N$")
    ax.set_ylabel(rf"$\Sigma/E^2$ [{UNIT_TEXT}]")
    panel_title(ax, k, f"{b} against $N$")


def _spread(ax, st, b, N, k):
    """Seed standard deviation times sqrt(N): flat when the seed error falls as N^-1/2."""
    for part, sty in PART_STYLE.items():
        s = st.sel(part=part, **({"boundary": b} if b else {}))
        ax.plot(N, s["std"].values * np.sqrt(N) / UNIT, color=sty["color"],
                marker=sty["marker"], ms=MARKERSIZE - 1, lw=0.8)
    ax.set_xscale("log", base=2)
    ax.set_xticks(N[::2], [f"{int(n)}" for n in N[::2]], rotation=30)
    ax.minorticks_off()
    ax.set_ylim(bottom=0)
    ax.set_xlabel("$N$")
    ax.set_ylabel(rf"seed std $\times\sqrt{{N}}$ [{UNIT_TEXT}]")
    panel_title(ax, k, "seed spread $\\times\\sqrt{N}$")


def _models(ax, ex_by_part, k):
    """Each model's extrapolated value of each part minus the chosen model's, with its error
    and chi^2/dof: the model dependence of the limit."""
    ticks, labels, colours = [], [], []
    y = 0.0
    for part, ex in ex_by_part.items():
        sty = PART_STYLE[part]
        ref = ex.best.S_inf
        ax.text(0.98, y - 0.45, part, transform=ax.get_yaxis_transform(), ha="right",
                va="center", color=sty["color"], fontsize=7)
        for name, f in ex.fits.items():
            ax.errorbar([(f.S_inf - ref) / UNIT], [y], xerr=[f.S_inf_err / UNIT],
                        color=sty["color"], marker=sty["marker"], ms=MARKERSIZE - 1, lw=0.8,
                        mfc=sty["color"] if name == ex.chosen else "white")
            ticks.append(y)
            labels.append(f"{MODEL_TEXT.get(name, name)}  {f.chi2:.1f}/{f.dof}")
            colours.append(sty["color"])
            y += 1
        y += 0.9
    ax.set_yticks(ticks, labels)
    for t, c in zip(ax.get_yticklabels(), colours):
        t.set_color(c)
    ax.set_ylim(y - 0.6, -1.1)
    ax.axvline(0, color="0.6", lw=0.5)
    ax.set_xlabel(rf"limit $-$ chosen [{UNIT_TEXT}]")
    panel_title(ax, k, "limit per model ($\\chi^2$/dof)")


def _finite_size_reference(ds):
    """The finite-size cube stored beside ``ds`` (its extrapolated tin-foil value), or None."""
    src = ds.encoding.get("source")
    if not src:
        return None
    path = Path(src).with_name("finite-size.nc")
    if not path.exists() or path.resolve() == Path(src).resolve():
        return None
    with xr.open_dataset(path) as ref:
        ref.load()
    return ref


def lattice_curve(ax, x, mean, err, lat, *, crossing=False):
    """One lattice's seed-mean curve ``mean`` +- ``err`` (display units) against ``x``; with
    ``crossing`` its first zero crossing (bootstrap, :func:`finite_size.crossing`) as a dashed
    line, returned as (label, crossing, colour), else None."""
    sty = lattice_style(lat)
    sty.pop("markersize", None)
    ax.errorbar(x, mean, yerr=err, ms=MARKERSIZE - 0.5, lw=0.9, **sty)
    if not crossing:
        return None
    c = fs.crossing(x, mean, err)
    if not np.isfinite(c["x_median"]):
        return None
    ax.axvline(c["x_median"], color=sty["color"], lw=0.6, ls="--")
    return sty["label"], c, sty["color"]


def crossing_notes(ax, crossings, symbol, *, top):
    """One line per crossing of :func:`lattice_curve` in the panel's top left, from ``top``
    (axes fraction) down: "BCC crosses 0 at <symbol> = x +- err"."""
    for i, (lab, c, col) in enumerate(crossings):
        small_text(ax, 0.02, top - 0.08 * i,
                   f"{lab} crosses 0 at {symbol} = {c['x_median']:.3f} $\\pm$ "
                   f"{c['x_err']:.3f}", ha="left", va="top", color=col)


def grid_panel(ax, k, title, xlabel):
    """Panel k of a 2 x 2 grid of Sigma/E^2: the zero line, the x label on the bottom row, the
    y label on the left column, letter and title."""
    ax.axhline(0, color="0.6", lw=0.5)
    if k >= 2:
        ax.set_xlabel(xlabel)
    if k % 2 == 0:
        ax.set_ylabel(rf"$\Sigma/E^2$ [{UNIT_TEXT}]")
    panel_title(ax, k, title)


@styled
def fig_finite_size_disorder(ds):
    """Disordered lattices against delta (module docstring): (a) the total for every lattice,
    (b) the same zoomed on BCC and FCC with their zero crossings (bootstrap error), (c) the
    frozen and (d) the relaxation part. Needs a linear-scene cube with dims (lattice, delta,
    seed, boundary); the reference lines need ``random`` on the lattice axis and/or the
    finite-size cube beside it."""
    st = fs.seed_statistics(ds)
    b = DEFAULT_BOUNDARY if "boundary" in st.dims else None
    bsel = {"boundary": b} if b else {}
    lats = [str(v) for v in st["lattice"].values]
    x = np.asarray(st["delta"].values, float)
    ref_cube = _finite_size_reference(ds)
    ref_st = fs.seed_statistics(ref_cube) if ref_cube is not None else None
    fig = Figure(figsize=(DOUBLE, 5.4), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    panels = [("total", None, "total"), ("total", ("bcc", "fcc"), "total: BCC and FCC"),
              ("frozen", None, "frozen structure"), ("relaxation", None, "relaxation")]
    pink = LATTICE_STYLE["random"]["color"]
    for k, (ax, (part, only, title)) in enumerate(zip(axes, panels)):
        crossings = []
        for lat in lats:
            if lat == "random" or (only and lat not in only):
                continue
            s = st.sel(lattice=lat, part=part, **bsel)
            c = lattice_curve(ax, x, s["mean"].values / UNIT, s["sem"].values / UNIT, lat,
                              crossing=bool(only))
            crossings += [c] if c else []
        crossing_notes(ax, crossings, "$\\delta$", top=0.78)
        if "random" in lats:
            m, e, n, _, d0 = fs.reference_of(ds, part=part, boundary=b or DEFAULT_BOUNDARY)
            where = f"$\\delta$ = {d0:g}" if np.isfinite(d0) else "pooled over $\\delta$"
            ax.axhline(m / UNIT, color=pink, lw=1.0,
                       label=f"random, same $N$ ({where}, {n} tasks)")
            ax.axhspan((m - e) / UNIT, (m + e) / UNIT, color=pink, alpha=0.25, lw=0)
        if ref_st is not None:
            f = fs.extrapolate(ref_st, part, b).best
            ax.axhline(f.S_inf / UNIT, color="0.2", lw=0.9, ls=(0, (4, 2)),
                       label=r"random, $N\to\infty$ (finite-size fit)")
            ax.axhspan((f.S_inf - f.S_inf_err) / UNIT, (f.S_inf + f.S_inf_err) / UNIT,
                       color="0.2", alpha=0.2, lw=0)
        grid_panel(ax, k, title, r"randomness $\delta$ [$\sigma$]")
    figure_legend(fig, list(axes), ncols=5)
    offsets = []
    if "boundary" in ds.dims:
        for g in fs.boundary_groups(ds)[1:]:
            d = (ds["strain_coefficient"].sel(boundary=g[0])
                 - ds["strain_coefficient"].sel(boundary=DEFAULT_BOUNDARY)) / UNIT
            same = float(d.std()) <= 1e-6 * abs(float(d.mean()))
            offsets.append(f"{fs.group_label(g)} {float(d.mean()):+.2f}"
                           + ("" if same else f" (spread {float(d.std()):.2g})"))
    N = {lat: _size(ds, lat) for lat in lats}
    excluded = fs.excluded_text(st)
    caption(fig, "Disordered lattices, linear response: $\\Sigma/E^2$ against randomness "
            f"(boundary {b or '?'})",
            f"{param_note(ds, ('Y', 'eta', 'eps_p', 'eps_m'))}; "
            + ", ".join(f"{lt} {n}" for lt, n in N.items() if n) + " particles; "
            f"{ds.sizes.get('seed', 1)} seeds (mean and standard error), {excluded}; "
            "springs: the bonds of the undisplaced sites (docs/random-composites.md)",
            ("other conventions add the same constant to every task: " + "; ".join(offsets)
             if offsets else ""),
            "" if ref_st is not None else ("no finite-size cube beside this one: no "
                                           "$N\\to\\infty$ band"))
    return fig


def _size(ds, lat):
    """Particles of ``lat`` in the cube (gamma round((N/gamma)^(1/3))^3 on lattices)."""
    from kernel.sizes import particles
    n = param(ds, "N")
    cells = param(ds, "n_cells")
    try:
        return particles(lat, int(n), None if cells in (None, "null") else int(cells))
    except (TypeError, ValueError):
        return None
