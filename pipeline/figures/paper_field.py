"""The paper's Figs. 6 and 7 (strain against the field; Fig. 6 also at a soft matrix) from stored
cubes. Display units only (SI in the cubes): E in MV/m, strain in %."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from pipeline.figures.style import (DOUBLE, HIDDEN_ERROR_BARS, SINGLE, add_legend_note,
                                    boundary_notes, error_bars_hidden, figure_legend,
                                    note_small_error_bars, panel_title, styled, suptitle)
from pipeline.analysis.cubes import param
from pipeline.figures.tools import (MARKERSIZE, MAXWELL_STYLE, cut_note, lat_sel, lattice_style,
                                    lattices, limit_to_values, maxwell_overlay, panel_values,
                                    param_note, sci_y, small_text, strain_pct)
from pipeline.figures.paper_common import (EQUILIBRIA, boundaries, count_rows, mark_legend,
                                            plot_status_series, seeds_differ, status_means)


def _strain_vs_field(ds, title):
    if "strain" not in ds:
        raise ValueError("cube has no `strain` variable")
    panels = panel_values(ds, "boundary")
    n = len(panels)
    tabled = [lat for lat in lattices(ds) if seeds_differ(ds, lat)]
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
        mark_legend(ax, kinds)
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
    notes_b = boundary_notes(boundaries(ds))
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
    notes_b = boundary_notes(boundaries(ds))
    suptitle(fig, "Fig. 7: BCC strain vs field at two volume fractions\n"
             + param_note(ds, ("Y", "eps_p", "eps_m", "N", "boundary"))
             + "; $E$ = 0 (strain 0) is off the log axes"
             + (f"\n{notes_b}" if notes_b else "") + cut_note(notes))
    return fig
