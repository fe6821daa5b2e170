"""The paper's Figs. 6 and 7 (strain against the field; Fig. 6 also at a soft matrix) from stored
cubes. Display units only (SI in the cubes): E in MV/m, strain in %."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from pipeline.figures.style import (DOUBLE, SINGLE, add_legend_note, boundary_notes, caption,
                                    figure_legend, panel_title, sci_text, styled)
from pipeline.analysis.cubes import param
from pipeline.figures.tools import (MARKERSIZE, MAXWELL_STYLE, cut_note, lat_sel, lattice_style,
                                    lattices, limit_to_values, maxwell_overlay, panel_values,
                                    param_note, sci_y, strain_pct)
from pipeline.figures.paper_common import (EQUILIBRIA, boundaries, count_rows, mark_legend,
                                            plot_status_series, seeds_differ, status_means)


MAXWELL_FACTOR = 20.0
"""The Maxwell strain is drawn on the strain axis when at most this many times the largest
strain shown; beyond, it would flatten every curve, and the legend gives its value instead."""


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
    notes, clipped_in, ymax = [], [], 0.0
    x = np.asarray(ds["E"].values, float) / 1e6
    for k, (ax, b) in enumerate(zip(axes, panels)):
        bsel = {"boundary": b} if b is not None else {}
        drawn, kinds, counts = [], set(), []
        for lat in lattices(ds):
            ser = status_means(ds, {**bsel, **lat_sel(ds, lat)}, {"E"}, notes)
            kinds |= plot_status_series(ax, x, ser, lattice_style(lat))
            for status, _ in EQUILIBRIA:
                y, err, cnt = ser[status]
                y = np.where(cnt > 0, y, np.nan)
                drawn.append((y, err))
                if np.any(np.isfinite(y)):
                    ymax = max(ymax, np.nanmax(np.abs(y)))
            if lat in tabled:
                st = lattice_style(lat)
                counts.append((st["label"], st["color"], ser))
        ax.axhline(0, color="0.6", lw=0.5)
        mark_legend(ax, kinds)
        if limit_to_values(ax, [y for y, _ in drawn], drawn):
            clipped_in.append(k)
        if counts:
            count_rows(grid[1][k], x, counts, "per E", labels=k == 0)
        ax.set_xlabel("$E$ [MV/m]")
        ax.tick_params(labelbottom=True)
        if k == 0:
            ax.set_ylabel(r"strain $\Sigma_z$ [%]")
        sci_y(ax)
        panel_title(ax, k if n > 1 else None,
                    f"boundary: {b if b is not None else param(ds, 'boundary', '?')}")
    maxwell_note = _maxwell(ds, axes, ymax)
    legend = figure_legend(fig, axes,
                           first=[lattice_style(lt)["label"] for lt in lattices(ds)])
    if maxwell_note[0]:
        add_legend_note(legend, maxwell_note[0], axes[-1])
    letters = ", ".join(f"({'abcdefghijklmnopqrstuvwxyz'[k]})" for k in clipped_in)
    caption(fig, title, param_note(ds), boundary_notes(boundaries(ds)), maxwell_note[1],
            (f"error bars clipped to the range of the central values in "
             f"{'panel ' + letters if n > 1 else 'the panel'}" if clipped_in else ""),
            cut_note(notes))
    return fig


def _maxwell(ds, axes, ymax):
    """The Maxwell strain of eqn 47 on every panel when it is comparable with the data
    (MAXWELL_FACTOR), else its value in the legend; returns (legend note, caption note)."""
    maxwell = maxwell_overlay(ds)
    if maxwell is None:
        return "", ""
    xm, ym = maxwell[0] / 1e6, 100 * maxwell[1]
    ok = np.isfinite(ym)
    if not ok.any():
        return "", ""
    mmax = float(np.max(np.abs(ym[ok])))
    if ymax == 0 or mmax <= MAXWELL_FACTOR * ymax:
        for ax in axes:
            ax.plot(xm, ym, **MAXWELL_STYLE)
        axes[0].plot([], [], label=r"Maxwell $\Sigma_M$ (eqn 47)", **MAXWELL_STYLE)
        return "", ""
    i = int(np.argmax(np.where(ok, np.abs(ym), -1)))
    value, times = sci_text(ym[i]), f"{float(f'{mmax / ymax:.3g}'):,.0f}"
    return (rf"Maxwell $\Sigma_M$ (eqn 47), off scale: {value} % at {xm[i]:g} MV/m",
            f"the Maxwell strain of eqn 47 ({value} % at {xm[i]:g} MV/m) is {times} times "
            "the largest strain drawn: not drawn, its value is in the legend")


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
    kinds, guide = set(), None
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
    figure_legend(fig, [ax], ncols=3, title="filled: elongation, open: contraction")
    caption(fig, "Fig. 7: BCC strain vs field at two volume fractions",
            param_note(ds, ("Y", "eps_p", "eps_m", "N", "boundary"))
            + "; $E$ = 0 (strain 0) is off the log axes",
            "some tasks without an equilibrium are left out" if kinds else "",
            boundary_notes(boundaries(ds)), cut_note(notes))
    return fig
