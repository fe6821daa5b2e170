"""The paper's Figs. 6-11 (and Fig. 6 at a soft matrix) from stored cubes: each ``figN(ds)``
takes one campaign's cube and returns a ``matplotlib.figure.Figure`` at print size
(:mod:`pipeline.figures.style`). Figs. 4 and 5 (configurations, time series) are in
:mod:`pipeline.figures.md`.

Display units only (SI in the cubes): E in MV/m, strain in %, energies in J per particle or in
the paper's rescaled units 4 pi eps0 eps_m sigma U / e^2 (Fig. 9 text). Every figure whose
values depend on the boundary convention names it, in the panel titles when it is a grid axis
and in the parameter line otherwise.
"""
from __future__ import annotations

import math

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from pipeline.figures.style import (DOUBLE, HIDDEN_ERROR_BARS, MIN_FONT_PT, SINGLE, add_legend_note,
                           boundary_notes,
                           error_bars_hidden, figure_legend, note_small_error_bars, panel_title,
                           styled, suptitle)
from pipeline.figures.tools import (BAD_STATUS, LATTICE_STYLE, MARKERSIZE, MAXWELL_STYLE, PAPER_DEFAULTS,
                           add_mark_legend, cut_note, energy_rescale, lat_sel, lattice_style,
                           lattices, limit_to_values, locate_extrema, maxwell_overlay,
                           panel_values, param, param_note, plot_series, psi_eqn_a3,
                           reduce_extra, replicas, sci_y, seed_mean, small_text, strain_pct,
                           zero_crossings)


def _boundaries(ds):
    return panel_values(ds, "boundary") if "boundary" in ds.dims else [param(ds, "boundary")]


EQUILIBRIA = (("converged", "contact-free"), ("contact", "pairs in contact"))
"""The two equilibrium statuses a strain figure averages, each on its own (never together)."""


def status_means(ds, sel, keep, notes):
    """Per equilibrium status (EQUILIBRIA): (seed mean %, its standard error %, number of seeds
    in the mean) along the kept dim at selection ``sel``, and the points holding tasks without
    an equilibrium: {"converged": (y, err, n), "contact": (y, err, n), "bad": (mask, y)}.
    The error is the standard error over seeds combined with the per-task strain_err
    (``seed_mean``); without a status variable every task counts as converged."""
    s = reduce_extra(ds["strain"].sel(sel), keep, notes)
    e = reduce_extra(ds["strain_err"].sel(sel), keep, None) if "strain_err" in ds else None
    if "status" in ds:
        text = np.asarray(reduce_extra(ds["status"].sel(sel), keep, None).values).astype(str)
    else:
        text = np.full(s.shape, "converged")
    if "task_key" in ds and "seed" in s.dims:    # a seed-free task counts once in its mean
        keys = reduce_extra(ds["task_key"].sel(sel), keep, None).transpose(*s.dims)
        text = np.where(replicas(keys.values, s.dims.index("seed")), "replica", text)
    out = {}
    for status, _ in EQUILIBRIA:
        mask = xr.DataArray(text == status, dims=s.dims)
        m, err = seed_mean(s.where(mask), None if e is None else e.where(mask))
        n = mask.sum("seed") if "seed" in mask.dims else mask.astype(int)
        out[status] = (100 * np.asarray(m.values, float),
                       None if err is None else 100 * np.asarray(err.values, float),
                       np.asarray(n.values, int))
    bad = xr.DataArray(np.isin(text, BAD_STATUS), dims=s.dims)
    raw = s.where(bad)
    if "seed" in bad.dims:
        raw, bad = raw.mean("seed", skipna=True), bad.any("seed")
    out["bad"] = (np.asarray(bad.values, bool), 100 * np.asarray(raw.values, float))
    return out


def plot_status_series(ax, x, series, style):
    """The contact-free mean (filled symbols, solid line) and the contact mean (open symbols,
    dashed line), each with its error bars, and grey crosses where tasks have no equilibrium;
    returns the set of mark kinds drawn ("contact", "bad")."""
    st = dict(style)
    ms = st.pop("markersize", MARKERSIZE)
    label = st.pop("label")
    y, err, n = series["converged"]
    ax.errorbar(x, np.where(n > 0, y, np.nan), yerr=err, ls="-", ms=ms, lw=1.0, label=label,
                **st)
    kinds = set()
    yc, errc, nc = series["contact"]
    if np.any(nc > 0):
        ax.errorbar(x, np.where(nc > 0, yc, np.nan), yerr=errc, ls="--", ms=ms + 1, lw=0.8,
                    mfc="white", mew=1.0, label=f"{label}, pairs in contact", zorder=4, **st)
        kinds.add("contact")
    mask, yb = series["bad"]
    if np.any(mask):
        ax.plot(np.asarray(x, float)[mask], np.where(np.isfinite(yb), yb, 0.0)[mask], ls="none",
                marker="x", color="grey", ms=ms + 2, mew=1.0, zorder=5)
        kinds.add("bad")
    return kinds


def count_rows(ax, x, rows, what, labels=True):
    """Under a panel (``ax`` shares its x axis): for each series (label, colour, status
    means) the number of seeds in its contact-free/contact means at every x, aligned with the
    points; the series' names left of the first panel only (``labels``)."""
    ax.set_axis_off()
    ax.set_ylim(0, len(rows) + 1)
    # the counts stay out of the layout: they sit under the points, and a table wider than its
    # panel must not shrink the panels
    if labels:
        ax.text(0.0, len(rows) + 0.5, f"seeds per mean, contact-free/contact ({what}):",
                transform=ax.get_yaxis_transform(), fontsize=MIN_FONT_PT, va="center",
                in_layout=False)
    for r, (label, colour, ser) in enumerate(rows):
        y = len(rows) - r - 0.3
        if labels:
            ax.text(-0.07, y, label, transform=ax.get_yaxis_transform(), ha="right",
                    va="center", fontsize=MIN_FONT_PT, color=colour)
        for xi, a, b in zip(x, ser["converged"][2], ser["contact"][2]):
            ax.text(xi, y, f"{a}/{b}", ha="center", va="center", fontsize=MIN_FONT_PT,
                    color=colour, in_layout=False)


def _seeds_differ(ds, lat) -> bool:
    """Whether the seeds of lattice ``lat`` are different structures (random, or displaced by
    a delta > 0): then the figure says how many are in each mean."""
    if "seed" not in ds.dims:
        return False
    if str(lat) == "random":
        return True
    delta = ds["delta"].values if "delta" in ds.dims else [param(ds, "delta", 0.0)]
    return bool(np.any(np.asarray(delta, float) > 0))


def _mark_legend(ax, kinds):
    """Legend entry for the points without an equilibrium (the contact series carry labels)."""
    if "bad" in kinds:
        ax.plot([], [], ls="none", marker="x", color="grey", ms=MARKERSIZE + 2, mew=1.0,
                label="no equilibrium (not in any mean)")


def _strain_vs_field(ds, title):
    if "strain" not in ds:
        raise ValueError("cube has no `strain` variable")
    panels = panel_values(ds, "boundary")
    n = len(panels)
    tabled = [lat for lat in lattices(ds) if _seeds_differ(ds, lat)]
    fig = Figure(figsize=(SINGLE if n == 1 else DOUBLE,
                          (3.6 if n == 1 else 3.2) + 0.18 * (len(tabled) + 1) * bool(tabled)),
                 layout="constrained")
    grid = fig.subplots(2 if tabled else 1, n, squeeze=False, sharex="col", sharey="row",
                        height_ratios=[5, 0.5 + 0.5 * len(tabled)] if tabled else None)
    axes = grid[0]
    maxwell = maxwell_overlay(ds)
    notes, twins, hidden = [], [], []
    x = np.asarray(ds["E"].values, float) / 1e6
    for k, (ax, b) in enumerate(zip(axes, panels)):
        bsel = {"boundary": b} if b is not None else {}
        drawn, kinds, ymax, counts = [], set(), 0.0, []
        for lat in lattices(ds):
            ser = status_means(ds, {**bsel, **lat_sel(ds, lat)}, {"E"}, notes)
            kinds |= plot_status_series(ax, x, ser, lattice_style(lat))
            for status, _ in EQUILIBRIA:
                y, err, cnt = ser[status]
                y = np.where(cnt > 0, y, np.nan)
                drawn.append((x, y, err))
                if np.any(np.isfinite(y)):
                    ymax = max(ymax, np.nanmax(np.abs(y)))
            if lat in tabled:
                st = lattice_style(lat)
                counts.append((st["label"], st["color"], ser))
        if maxwell is not None:
            xm, ym = maxwell[0] / 1e6, 100 * maxwell[1]
            mmax = np.nanmax(np.abs(ym)) if np.any(np.isfinite(ym)) else 0
            if ymax > 0 and mmax > 20 * ymax:
                # The SI Maxwell strain dwarfs the electrostriction (docs/physics.md,
                # "Magnitudes"): a twin axis keeps both readable.
                ax2 = ax.twinx()
                ax2.plot(xm, ym, **MAXWELL_STYLE)
                twins.append((ax, ax2, ym))
                ax2.tick_params(axis="y", colors="green")
                if k == n - 1:
                    ax2.set_ylabel(r"Maxwell strain $\Sigma_M$ [%]", color="green")
                ax.plot([], [], label=r"Maxwell $\Sigma_M$ (eqn 47, right axis)",
                        **MAXWELL_STYLE)
            else:
                ax.plot(xm, ym, label=r"Maxwell $\Sigma_M$ (eqn 47)", **MAXWELL_STYLE)
        ax.axhline(0, color="0.6", lw=0.5)
        _mark_legend(ax, kinds)
        clipped = limit_to_values(ax, [y for _, y, _ in drawn], [(y, e) for _, y, e in drawn])
        if counts:
            count_rows(grid[1][k], x, counts, "per E", labels=k == 0)
        ax.set_xlabel("$E$ [MV/m]")
        ax.tick_params(labelbottom=True)
        if k == 0:
            ax.set_ylabel(r"strain $\Sigma_z$ [%]")
        sci_y(ax)
        panel_title(ax, k if n > 1 else None,
                    f"boundary: {b if b is not None else param(ds, 'boundary', '?')}"
                    + (" (error bars clipped)" if clipped else ""))
        hidden.append(drawn)
    for ax, ax2, ym in twins:
        # Align the zero of the Maxwell axis with the strain axis' zero.
        lo, hi = ax.get_ylim()
        m = float(np.nanmin(ym))
        if lo < 0 < hi and m < 0:
            r = m / lo
            ax2.set_ylim(lo * r, hi * r)
        if ax2 is not twins[-1][1]:
            ax2.tick_params(labelright=False)  # the same scale in every panel: label it once
    legend = figure_legend(fig, axes,
                           first=[lattice_style(lt)["label"] for lt in lattices(ds)])
    if all(error_bars_hidden(ax, d, markersize=MARKERSIZE) for ax, d in zip(axes, hidden)):
        add_legend_note(legend, HIDDEN_ERROR_BARS)
    notes_b = boundary_notes(_boundaries(ds))
    suptitle(fig, f"{title}\n{param_note(ds)}" + (f"\n{notes_b}" if notes_b else "")
             + cut_note(notes))
    return fig


@styled
def fig6(ds):
    """Paper Fig. 6: strain vs E for SC, BCC, FCC and random (seed mean with standard error),
    Maxwell strain (stored ``strain_maxwell``) as the green dashed line; one panel per
    ``boundary``. Needs ``strain`` (dims lattice, [boundary], E, [seed]); uses ``strain_err``,
    ``status``."""
    return _strain_vs_field(ds, "Fig. 6: strain vs field")


@styled
def fig_paper_scale(ds):
    """Fig. 6 at a softer matrix (campaign paper-scale), where strains reach the paper's size."""
    return _strain_vs_field(ds, "Fig. 6 at a soft matrix (paper-scale)")


@styled
def fig7(ds):
    """Paper Fig. 7: BCC strain vs E for each ``eta`` (0.0083 red squares, 0.064 blue circles)
    on log-log axes (|strain| against E > 0; filled symbols elongation, open contraction), so
    the small-eta curve is not flattened against the axis by the large one; a dotted line of
    slope 2 (strain proportional to E^2, the linear-response regime) through the first curve.
    Needs ``strain`` with dims (eta, E) (lattice fixed to bcc or a lattice dim)."""
    if "strain" not in ds:
        raise ValueError("cube has no `strain` variable")
    fig = Figure(figsize=(SINGLE, 2.8), layout="constrained")
    ax = fig.subplots()
    notes = []
    lsel = {"lattice": "bcc"} if "lattice" in ds.dims and "bcc" in ds["lattice"].values else {}
    styles = [dict(color="red", marker="s"), dict(color="blue", marker="o"),
              dict(color="black", marker="^"), dict(color="#e7298a", marker="*")]
    E = np.asarray(ds["E"].values, float) / 1e6
    pos = E > 0
    kinds, series, guide = set(), [], None
    for k, eta in enumerate(panel_values(ds, "eta")):
        sel = dict(lsel, **({"eta": eta} if eta is not None else {}))
        y, err, marks = strain_pct(ds, sel, {"E"}, notes)
        st = styles[k % 4]
        eta_text = eta if eta is not None else param(ds, "eta", "?")
        for sign, filled in ((1, True), (-1, False)):
            m = pos & np.isfinite(y) & (np.sign(y) == sign)
            if m.any():
                ax.errorbar(E[m], np.abs(y[m]), yerr=None if err is None else err[m], ls="none",
                            marker=st["marker"], color=st["color"], ms=MARKERSIZE,
                            mfc=st["color"] if filled else "white")
        ok = pos & np.isfinite(y) & (y != 0)
        ax.plot(E[ok], np.abs(y[ok]), color=st["color"], lw=0.8)
        ax.plot([], [], color=st["color"], lw=0.8, marker=st["marker"], ms=MARKERSIZE,
                label=rf"$\eta$ = {eta_text}")
        series.append((E[ok], np.abs(y[ok]), None if err is None else err[ok]))
        kinds |= {kd for kd, (mask, _) in marks.items() if np.any(mask)}
        if guide is None and ok.any():
            guide = (E[ok][-1], abs(y[ok][-1]))
    if guide is not None:
        # a reference slope below the data (on it, it would hide under the curve)
        xe = np.geomspace(E[pos].min(), E[pos].max(), 20)
        ax.plot(xe, 0.3 * guide[1] * (xe / guide[0]) ** 2, color="0.5", ls=":", lw=0.8,
                label=r"slope 2 ($\propto E^2$)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(E[pos], [f"{v:g}" for v in E[pos]])
    ax.minorticks_off()
    ax.set_xlabel("$E$ [MV/m]")
    ax.set_ylabel(r"$|\Sigma_z|$ [%]")
    if kinds:
        small_text(ax, 0.98, 0.02, "some tasks without an equilibrium are left out",
                   ha="right", va="bottom")
    fig.legend(loc="outside lower center", ncols=3,
               title="filled: elongation, open: contraction")
    note_small_error_bars(ax, series, markersize=MARKERSIZE, legend=fig.legends[0])
    notes_b = boundary_notes(_boundaries(ds))
    suptitle(fig, "Fig. 7: BCC strain vs field at two volume fractions\n"
             + param_note(ds, ("Y", "eps_p", "eps_m", "N", "boundary"))
             + "; $E$ = 0 (strain 0) is off the log axes"
             + (f"\n{notes_b}" if notes_b else "") + cut_note(notes))
    return fig


RANDOM_REFERENCE_KEYS = ("E", "eta", "Y", "eps_p", "eps_m", "N", "method", "accuracy")
"""Fixed parameters fig8's random reference must share with the figure's cube."""


def _random_from_fig6(ds):
    """The random composite's strain for fig8 from the fig6 cube stored next to ``ds`` (the
    same E, boundary, N and material; ``random`` on fig6's lattice axis): (strain, strain_err,
    status) DataArrays over seeds and a note, or None with the reason."""
    src = ds.encoding.get("source")
    if not src:
        return None, "no random reference (fig8 has no random row and its file is unknown)"
    from pathlib import Path
    path = Path(src).with_name("fig6.nc")
    if not path.exists():
        return None, "no random reference: run fig6 (its random tasks are the reference)"
    with xr.open_dataset(path) as f6:
        f6.load()
    if "lattice" not in f6.dims or "random" not in f6["lattice"].values:
        return None, "no random reference: fig6 has no random row"
    sel = {"lattice": "random"}
    E = float(param(ds, "E", np.nan))
    if "E" in f6.dims:
        if E not in f6["E"].values:
            return None, f"no random reference: fig6 has no E = {E / 1e6:g} MV/m"
        sel["E"] = E
    b = param(ds, "boundary")
    if "boundary" in f6.dims:
        if b not in f6["boundary"].values:
            return None, f"no random reference: fig6 has no boundary {b}"
        sel["boundary"] = b
    for key in RANDOM_REFERENCE_KEYS:
        if key == "E":
            continue
        mine, theirs = param(ds, key), param(f6, key)
        if mine != theirs and not (isinstance(mine, float) and isinstance(theirs, float)
                                   and math.isclose(mine, theirs, rel_tol=1e-12)):
            return None, f"no random reference: fig6 has {key} = {theirs}, fig8 {mine}"
    sub = f6.sel(sel)
    return sub, "random composite from fig6's tasks at this E, boundary and N"


def _random_reference(ds):
    """{status: (mean %, error %, n)} of the random composite (fig8's own random row over all
    delta and seeds, else fig6's random tasks) and a note; ({}, note) when there is none."""
    if "lattice" in ds.dims and "random" in ds["lattice"].values:
        sub, note = ds.sel(lattice="random"), "random composite: every delta and seed"
    else:
        sub, note = _random_from_fig6(ds)
        if sub is None:
            return {}, note
    strain = np.asarray(sub["strain"].values, float).ravel()
    err = (np.asarray(sub["strain_err"].values, float).ravel() if "strain_err" in sub
           else np.zeros_like(strain))
    st = (np.asarray(sub["status"].values).astype(str).ravel() if "status" in sub
          else np.full(strain.shape, "converged"))
    out = {}
    for status, _ in EQUILIBRIA:
        m = (st == status) & np.isfinite(strain)
        k = int(m.sum())
        if k:
            v = strain[m]
            sem = v.std(ddof=1) / math.sqrt(k) if k > 1 else 0.0
            out[status] = (100 * v.mean(), 100 * math.hypot(sem, math.sqrt(np.sum(err[m] ** 2))
                                                               / k), k)
    return out, note


@styled
def fig8(ds):
    """Paper Fig. 8: strain vs randomness delta for SC/BCC/FCC, error bars over seeds, the
    contact-free and the contact equilibria as separate means (with the number of seeds in
    each); the random composite as pink reference bands, one per status (fig8's own random
    row over all delta and seeds, else fig6's random tasks at the same E, boundary and N).
    Needs ``strain`` with dims (lattice, delta, [seed])."""
    if "strain" not in ds:
        raise ValueError("cube has no `strain` variable")
    tabled = [lat for lat in lattices(ds) if lat != "random" and _seeds_differ(ds, lat)]
    fig = Figure(figsize=(DOUBLE, 3.0 + 0.18 * (len(tabled) + 1) * bool(tabled)),
                 layout="constrained")
    if tabled:
        ax, ax_n = fig.subplots(2, 1, sharex=True,
                                height_ratios=[5, 0.5 + 0.5 * len(tabled)])
    else:
        ax, ax_n = fig.subplots(), None
    notes, kinds, series, counts = [], set(), [], []
    lats = lattices(ds)
    x = np.asarray(ds["delta"].values, float)
    for lat in lats:
        if lat == "random":
            continue
        ser = status_means(ds, lat_sel(ds, lat), {"delta"}, notes)
        kinds |= plot_status_series(ax, x, ser, lattice_style(lat))
        for status, _ in EQUILIBRIA:
            y, err, cnt = ser[status]
            series.append((x, np.where(cnt > 0, y, np.nan), err))
        if lat in tabled:
            st = lattice_style(lat)
            counts.append((st["label"], st["color"], ser))
    ref, ref_note = _random_reference(ds)
    c = LATTICE_STYLE["random"]["color"]
    for status, what in EQUILIBRIA:
        if status not in ref:
            continue
        m, e, k = ref[status]
        ls = "-" if status == "converged" else "--"
        ax.axhline(m, color=c, lw=1.0, ls=ls, label=f"random composite, {what} ({k} seeds)")
        if e > 0:
            ax.axhspan(m - e, m + e, color=c, alpha=0.15 if status == "converged" else 0.08,
                       lw=0)
    ax.axhline(0, color="0.6", lw=0.5)
    _mark_legend(ax, kinds)
    ax.set_xlabel(r"randomness $\delta$ [$\sigma$]")
    ax.set_ylabel(r"strain $\Sigma_z$ [%]")
    sci_y(ax)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.tick_params(labelbottom=True)
    note_small_error_bars(ax, series, markersize=MARKERSIZE)
    if counts:
        count_rows(ax_n, x, counts, "per delta")
    nseed = ds.sizes.get("seed", 1)
    notes_b = boundary_notes(_boundaries(ds))
    suptitle(fig, f"Fig. 8: strain vs randomness ({nseed} seeds; mean and standard error of "
             f"each status)\n{param_note(ds)}" + (f"\n{notes_b}" if notes_b else "")
             + (f"\n{ref_note}" if ref_note else "") + cut_note(notes))
    return fig


def _stored_extrema(ds, lat, b):
    out = {}
    for key in ("ell_max", "ell_min"):
        if key in ds:
            da = ds[key]
            sel = {}
            if "lattice" in da.dims:
                sel["lattice"] = lat
            if b is not None and "boundary" in da.dims:
                sel["boundary"] = b
            da = da.sel(sel)
            da = da.isel({d: 0 for d in da.dims})
            v = float(da.values)
            if np.isfinite(v):
                out[key] = v
    return out


def _extrema(ds, x, y, lat, b):
    stored = _stored_extrema(ds, lat, b)
    if stored:
        return stored
    if lat == "random":
        return {}  # seed noise, not structure: no extrema for the random composite
    mx, mn = locate_extrema(x, y)
    out = {}
    if len(mx):
        out["ell_max"] = mx[0, 0]
    if len(mn):
        out["ell_min"] = mn[0, 0]
    return out


@styled
def fig9(ds):
    """Paper Fig. 9: electrostatic energy per particle vs ell for SC, BCC, FCC, random; one
    panel per ``boundary``. Left axis in the paper's rescaled units 4 pi eps0 eps_m sigma U/e^2,
    right axis (last panel) in J per particle. Extrema: stored ``ell_max``/``ell_min`` if
    present, otherwise located here with ``locate_extrema`` (marked, and listed under each
    panel). Needs ``U_el`` [J per particle] with dims (lattice, [boundary], ell, [seed])."""
    if "U_el" not in ds:
        raise ValueError("cube has no `U_el` variable")
    k = energy_rescale(ds)
    panels = panel_values(ds, "boundary")
    n = len(panels)
    fig = Figure(figsize=(SINGLE if n == 1 else DOUBLE, 3.4), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    notes = []
    x = np.asarray(ds["ell"].values, float)
    for j, (ax, b) in enumerate(zip(axes, panels)):
        bsel = {"boundary": b} if b is not None else {}
        found = []
        for lat in lattices(ds):
            u = reduce_extra(ds["U_el"].sel({**bsel, **lat_sel(ds, lat)}), {"ell"}, notes)
            if "status" in ds:
                st = reduce_extra(ds["status"].sel({**bsel, **lat_sel(ds, lat)}), {"ell"}, None)
                u = u.where(xr.DataArray(np.asarray(st.values).astype(str) == "converged",
                                         dims=st.dims))
            m, err = seed_mean(u)
            y = k * np.asarray(m.values, float)
            st = lattice_style(lat)
            lab = st.pop("label")
            if _seeds_differ(ds, lat):
                n_min = int(u.count("seed").min())
                lab += f" (mean of {n_min} seeds, band: standard error)"
            st.pop("markersize", None)
            ax.plot(x, y, ms=2.5, lw=1.0, label=lab, **st)
            if err is not None and "seed" in u.dims:
                e = k * np.asarray(err.values, float)
                ax.fill_between(x, y - e, y + e, color=st["color"], alpha=0.2, lw=0)
            exts = _extrema(ds, x, y, lat, b)
            for kk, v in exts.items():
                ax.plot([v], [np.interp(v, x, y)], ls="none",
                        marker="v" if kk == "ell_max" else "^", ms=7, mfc="none",
                        mec=st["color"], mew=1.0)
            if exts:
                found.append(f"{lab}: " + ", ".join(f"{v:.3f}" for v in exts.values()))
        ax.axvline(1.0, color="0.7", lw=0.5, ls=":")
        ax.set_xlabel(r"distortion ratio $\ell = c/a$")
        if j == 0:
            ax.set_ylabel(r"$U_{el}\,4\pi\varepsilon_0\varepsilon_m\sigma/e^2$ per particle")
        sci_y(ax)
        if j == n - 1:
            zj = 1e21 / k  # rescaled units -> 1e-21 J
            sec = ax.secondary_yaxis("right", functions=(lambda v: v * zj, lambda v: v / zj))
            sec.set_ylabel(r"$U_{el}$ [$10^{-21}$ J per particle]")
        panel_title(ax, j if n > 1 else None,
                    f"boundary: {b if b is not None else param(ds, 'boundary', '?')}")
        if found:
            small_text(ax, 0.98, 0.02, r"extrema $\ell$:" + "\n" + "\n".join(found),
                       ha="right", va="bottom")
    figure_legend(fig, axes, title=r"open $\triangledown$: $\ell_{max}$, "
                                   r"open $\triangle$: $\ell_{min}$")
    notes_b = boundary_notes(_boundaries(ds))
    suptitle(fig, "Fig. 9: electrostatic energy per particle vs initial distortion\n"
             f"{param_note(ds, ('eta', 'eps_p', 'eps_m', 'sigma', 'E', 'N', 'boundary'))}" + (f"\n{notes_b}" if notes_b else "") + cut_note(notes))
    return fig


def _pd_curve(ds, sel, notes):
    """Polarisation-driven strain for fig10, in % of strain.

    Stored ``strain_pd`` [1] when present; otherwise eqn 55 in linear-response strain units
    (``kernel.theory.polarization_driven_strain``: -(3/2) ell rho dU/dell / Y) from a stored
    energy per particle (``U_el_start``, else ``U_el``) differentiated along ell, with
    rho = eta / V_p and Y = stored ``Y_MD`` (else the matrix Y). Returns (values %, source)."""
    if "strain_pd" in ds:
        da = reduce_extra(ds["strain_pd"].sel(sel), {"ell"}, notes)
        m, _ = seed_mean(da)
        return 100 * np.asarray(m.values, float), "stored"
    for name in ("U_el_start", "U_el0", "U_el_initial", "U_el"):
        if name not in ds:
            continue
        m, _ = seed_mean(reduce_extra(ds[name].sel(sel), {"ell"}, notes))
        u = np.asarray(m.values, float)
        x = np.asarray(ds["ell"].values, float)
        ok = np.isfinite(u)
        if ok.sum() < 3:
            return None
        dudl = np.full_like(u, np.nan)
        dudl[ok] = np.gradient(u[ok], x[ok])
        if "Y_MD" in ds:
            ym, _ = seed_mean(reduce_extra(ds["Y_MD"].sel(sel), {"ell"}, None))
            Y = np.asarray(ym.values, float)
            Y = np.where(np.isfinite(Y) & (Y > 0), Y, float(param(ds, "Y", 1e5)))
        else:
            Y = float(param(ds, "Y", PAPER_DEFAULTS["Y"]))
        eta = float(sel.get("eta", param(ds, "eta", PAPER_DEFAULTS["eta"])))
        sigma = float(param(ds, "sigma", PAPER_DEFAULTS["sigma"]))
        rho = eta / (math.pi * sigma**3 / 6)
        from kernel import theory

        pd = theory.polarization_driven_strain(ell=x, dU_dell=dudl, rho=rho, Y=Y)
        return 100 * np.asarray(pd, float), f"from stored {name}"
    return None


@styled
def fig10(ds):
    """Paper Fig. 10: strain vs ell, columns BCC, FCC, SC and one row per ``boundary`` (panels
    lettered (a), (b), ... row by row), with the polarisation-driven strain Sigma_PD of eqn 55
    (stored ``strain_pd``, or from a stored energy). Elongation windows (strain > 0) shaded,
    zero crossings (``zero_crossings``) marked and listed in the panel's corner. Needs
    ``strain`` with dims (lattice, [boundary], ell)."""
    if "strain" not in ds:
        raise ValueError("cube has no `strain` variable")
    lats = lattices(ds)
    order = [lt for lt in ("bcc", "fcc", "sc") if lt in lats] + \
            [lt for lt in lats if lt not in ("bcc", "fcc", "sc")]
    rows = panel_values(ds, "boundary")
    fig = Figure(figsize=(DOUBLE if len(order) > 1 else SINGLE, 0.6 + 2.0 * len(rows)),
                 layout="constrained")
    axes = fig.subplots(len(rows), len(order), squeeze=False, sharex=True)
    notes = []
    x = np.asarray(ds["ell"].values, float)
    for r, b in enumerate(rows):
        bsel = {"boundary": b} if b is not None else {}
        for c, lat in enumerate(order):
            ax = axes[r, c]
            sel = {**bsel, **lat_sel(ds, lat)}
            y, err, marks = strain_pct(ds, sel, {"ell"}, notes)
            st = lattice_style(lat)
            name = st["label"]
            st["label"] = r"simulation $\Sigma_z$"
            st["markersize"] = 2.5
            kinds = plot_series(ax, x, y, err, marks, st)
            zc = zero_crossings(x, y)
            # Shade the elongation windows: intervals between crossings where strain > 0.
            edges = np.concatenate([[x[0]], zc, [x[-1]]])
            for lo, hi in zip(edges[:-1], edges[1:]):
                if np.interp(0.5 * (lo + hi), x, np.nan_to_num(y)) > 0:
                    ax.axvspan(lo, hi, color=st["color"], alpha=0.08, lw=0)
            if len(zc):
                ax.plot(zc, np.zeros_like(zc), ls="none", marker="o", mfc="white",
                        mec=st["color"], ms=4, zorder=6, label="zero crossings")
                # the crossings as one list in a corner: labels at the points overlapped
                small_text(ax, 0.98, 0.03, r"$\Sigma_z = 0$ at $\ell$ = "
                           + ", ".join(f"{z:.3f}" for z in zc), ha="right", va="bottom",
                           color=st["color"],
                           bbox=dict(fc="white", ec="none", alpha=0.8, pad=0.5))
            pd = _pd_curve(ds, sel, notes)
            if pd is not None:
                ax.plot(x, pd[0], color=st["color"], lw=1.6, alpha=0.45,
                        label=r"$\Sigma_{PD}$, eqn 55 (" + pd[1] + ")")
            ax.axhline(0, color="0.6", lw=0.5)
            add_mark_legend(ax, kinds)
            if r == len(rows) - 1:
                ax.set_xlabel(r"$\ell = c/a$")
            if c == 0:
                ax.set_ylabel(r"strain $\Sigma_z$ [%]")
            sci_y(ax)
            panel_title(ax, r * len(order) + c, f"{name}" + (f", {b}" if b is not None else ""))
    figure_legend(fig, axes.ravel())
    notes_b = boundary_notes(_boundaries(ds))
    rows_note = "; rows: boundary conventions" if len(rows) > 1 else ""
    suptitle(fig, f"Fig. 10: strain vs initial distortion, elongation windows shaded{rows_note}\n"
             f"{param_note(ds)}" + (f"\n{notes_b}" if notes_b else "") + cut_note(notes))
    return fig


@styled
def fig11(ds):
    """Paper Fig. 11: (a) psi(r) of eqn A3 for A = 0.015 ... 0.15 at r_p = 4 sigma with the
    psi = 1 line and its crossings (filled: right-hand, open: left-hand), (b) E_c of eqn A5
    per lattice. Uses stored ``psi`` (dims A, r) and ``E_c`` (dim lattice) when present;
    otherwise psi from the closed form eqn A3 and E_c from eqn A5. Closed forms: no boundary
    convention enters."""
    fig = Figure(figsize=(DOUBLE, 2.7), layout="constrained")
    ax, axb = fig.subplots(1, 2, width_ratios=[1.6, 1])
    rp = float(param(ds, "rp_over_sigma", 4.0))
    a_dim = next((d for d in ("A", "prefactor_A") if d in ds.dims), None)
    r_dim = next((d for d in ("r", "r_over_sigma", "separation") if d in ds.dims), None)
    if "psi" in ds and a_dim and r_dim:
        r = np.asarray(ds[r_dim].values, float)
        if ds[r_dim].attrs.get("units") == "m":
            r = r / float(param(ds, "sigma", PAPER_DEFAULTS["sigma"]))
        curves = [(A, np.asarray(reduce_extra(ds["psi"].sel({a_dim: A}), {r_dim}).values,
                                 float)) for A in ds[a_dim].values]
        src = "stored psi"
    else:
        r = np.linspace(1.0, rp, 400)
        curves = [(A, psi_eqn_a3(r, A=A, rp_over_sigma=rp))
                  for A in (0.015, 0.028, 0.06, 0.11, 0.15)]
        src = "eqn A3"
    styles = [dict(color="blue", ls="-.", lw=0.8), dict(color="orange", ls="--", lw=1.0),
              dict(color="green", ls=":", lw=1.3), dict(color="red", ls="-", lw=1.0),
              dict(color="black", ls="-", lw=1.6)]
    for k, (A, p) in enumerate(curves):
        s = styles[k % len(styles)]
        ax.plot(r, p, label=f"$A$ = {float(A):g}", **s)
        zc = zero_crossings(r, p - 1.0)
        for j, z in enumerate(zc):
            right = j == len(zc) - 1
            ax.plot([z], [1.0], marker="o", ms=4, color=s["color"],
                    mfc=s["color"] if right else "white", zorder=6)
    ax.axhline(1.0, color="0.3", lw=0.8, label=r"$\psi = 1$")
    ax.set_xlim(1.0, rp)
    ax.set_xlabel(r"separation $r/\sigma$")
    ax.set_ylabel(r"stability function $\psi(r)$")
    top = max(float(np.nanmax(pv)) for _, pv in curves) if curves else 1.0
    ax.set_ylim(top=1.6 * top)  # room for the legend above the curves
    ax.legend(loc="upper center", ncols=3, title="filled: right crossing, open: left")
    panel_title(ax, 0, rf"$\psi(r)$ at $r_p = {rp:g}\,\sigma$ ({src})")
    if "E_c" in ds:
        ec = ds["E_c"]
        if "lattice" in ec.dims:
            lats = lattices(ds)
            vals = [float(reduce_extra(ec.sel(lattice=lt), set()).values) / 1e6 for lt in lats]
        else:
            lats, vals = [str(param(ds, "lattice", "?"))], [float(ec.values.ravel()[0]) / 1e6]
        src_b = "stored"
    else:
        from kernel import theory

        eta = float(param(ds, "eta", PAPER_DEFAULTS["eta"]))
        kw = {n: float(param(ds, n, PAPER_DEFAULTS[n])) for n in ("eps_p", "eps_m", "Y")}
        lats = ["sc", "bcc", "fcc"]
        vals = [theory.critical_field(rp_reduced=(g * math.pi / 6 / eta) ** (1 / 3), **kw) / 1e6
                for g in (1, 2, 4)]
        src_b = "closed form"
    bars = axb.bar([lattice_style(lt)["label"] for lt in lats], vals,
                   color=[lattice_style(lt)["color"] for lt in lats], alpha=0.7)
    for bar, v in zip(bars, vals):
        axb.annotate(f"{v:.0f}", (bar.get_x() + bar.get_width() / 2, v), ha="center",
                     va="bottom", fontsize=7)
    axb.set_ylabel(r"critical field $E_c$ [MV/m]")
    axb.margins(y=0.15)
    panel_title(axb, 1, f"$E_c$, eqn A5 as printed ({src_b})")
    suptitle(fig, "Fig. 11: clamping stability function and critical field\n"
             + param_note(ds, ("Y", "eta", "eps_p", "eps_m")))
    return fig


__all__ = ["fig6", "fig7", "fig8", "fig9", "fig10", "fig11", "fig_paper_scale", "BAD_STATUS"]
