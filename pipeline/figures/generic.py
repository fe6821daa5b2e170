"""Figures of the campaigns that are not paper figures: the convergence campaign (error
against run time), the stability campaigns, and the generic figure of any other cube (one
panel per combination of its grid axes, up to MAX_FACETS)."""
from __future__ import annotations


import numpy as np
from matplotlib.figure import Figure

from pipeline.figures.finish import axes_legend
from pipeline.figures.style import (DOUBLE, SINGLE, boundary_notes, caption, figure_legend,
                                    panel_title, styled)
from pipeline.figures.symbols import axis_label, symbol, value_text, variable_label
from pipeline.analysis.cubes import coord_values, param, seed_mean
from pipeline.figures.tools import (STATUS_COLOURS, combos, first_var, lattice_style, param_note,
                                    sci_y, short)


@styled
def fig_convergence(ds):
    """Convergence campaign: error against run time, log-log.

    Left: RMS force error [N] measured against the tight reference (``force_rms_error``, filled)
    and the Wang-Holm estimate (``force_rms_error_est``, open) against the time per force
    evaluation (``time_per_eval``, else ``wall_time``), along the ``accuracy`` axis (points
    labelled with the target), one series per combination of the other axes. Middle: energy
    error per particle [J] (``energy_error``). Right (only when the cube has ``strain``, i.e.
    a solver-settings sweep): |strain - strain of the longest run| against ``wall_time``."""
    tname = first_var(ds, ("time_per_eval", "wall_time"))
    if tname is None:
        raise ValueError("convergence figure needs `time_per_eval` or `wall_time`")
    acc = "accuracy" if "accuracy" in ds.dims else None
    has_strain = "strain" in ds
    fig = Figure(figsize=(DOUBLE, 3.4), layout="constrained")
    axes = fig.subplots(1, 3 if has_strain else 2)
    others = [d for d in ds[tname].dims if d not in (acc, "seed")]
    markers = "osd^v<>*pPX"
    colours = [f"C{i}" for i in range(10)]
    for ax, (meas, est, unit, what) in zip(
            axes[:2], [("force_rms_error", "force_rms_error_est", "N", "RMS force error"),
                       ("energy_error", None, "J", "energy error per particle")]):
        if meas not in ds:
            ax.text(0.5, 0.5, f"no `{meas}` stored", ha="center", va="center")
            continue
        for k, (sel, lab) in enumerate(combos(ds, others)):
            c, mk = colours[k % 10], markers[k % len(markers)]
            t = ds[tname].sel(sel)
            t = t.mean("seed") if "seed" in t.dims else t
            tv = np.ravel(t.values).astype(float)
            for name, filled in ((meas, True), (est, False)):
                if name is None or name not in ds:
                    continue
                e = ds[name].sel(sel)
                e = e.mean("seed") if "seed" in e.dims else e
                ev = np.abs(np.ravel(e.values).astype(float))
                ok = (tv > 0) & (ev > 0) & np.isfinite(tv) & np.isfinite(ev)
                ax.loglog(tv[ok], ev[ok], marker=mk, color=c, ls="-" if filled else ":",
                          mfc=c if filled else "white",
                          label=(lab or "measured") if filled else None)
                if filled and acc and t.ndim == 1 and k == 0:
                    for a, tt, ee in zip(np.ravel(ds[acc].values)[ok], tv[ok], ev[ok]):
                        ax.annotate(f"{a:.0e}", (tt, ee), textcoords="offset points",
                                    xytext=(4, 2), fontsize=7)
        ax.set_xlabel(f"{'time per force evaluation' if tname == 'time_per_eval' else 'wall time'}"
                      " [s]")
        ax.set_ylabel(f"{what} [{unit}]")
        panel_title(ax, list(axes).index(ax), what)
    if has_strain:
        ax = axes[2]
        s, t = ds["strain"], ds["wall_time"] if "wall_time" in ds else ds[tname]
        sv = np.ravel(s.values).astype(float)
        tv = np.ravel(t.broadcast_like(s).values).astype(float)
        ok = np.isfinite(sv) & np.isfinite(tv) & (tv > 0)
        if ok.sum() >= 2:
            ref = sv[ok][np.argmax(tv[ok])]
            dev = np.abs(sv - ref)
            dims = [d for d in s.dims if s.sizes[d] > 1 and d in s.coords]
            labels = [", ".join(f"{d}={short(s[d].values[i])}" for d, i in zip(dims, ix))
                      for ix in np.ndindex(*[s.sizes[d] for d in dims])] or [""]
            pos = ok & (dev > 0)
            ax.loglog(tv[pos], dev[pos], ls="none", marker="o", color="C0")
            for lab, tt, dd, pp in zip(labels, tv, dev, pos):
                if pp:
                    ax.annotate(lab, (tt, dd), textcoords="offset points", xytext=(4, 2),
                                fontsize=7)
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel(r"|strain - strain$_{ref}$| [1]")
        panel_title(ax, 2, "solver settings")
    figure_legend(fig, axes[:1], ncols=3, title="filled: measured, open: Wang-Holm estimate")
    ref_acc = param(ds, "reference_accuracy")
    caption(fig, "Convergence: error against run time"
            + (f" (reference accuracy {float(ref_acc):.0e})" if ref_acc else ""),
            "points labelled with their target accuracy"
            + ("; (c) the deviation from the longest run's strain" if has_strain else ""),
            param_note(ds))
    return fig


@styled
def fig_stability(ds):
    """Stability campaign: a table of cases (one row per grid point) with their status
    (cells coloured by status), strain and message. Needs ``status``; uses ``strain``,
    ``message``."""
    if "status" not in ds:
        raise ValueError("stability figure needs `status`")
    st = ds["status"]
    dims = [d for d in st.dims]
    rows = []
    for ix in np.ndindex(*[st.sizes[d] for d in dims]) if dims else [()]:
        sel = dict(zip(dims, ix))
        case = ", ".join(value_text(d, ds[d].values[i]) for d, i in sel.items()
                         if d in ds.coords and ds.sizes[d] > 1)
        status = str(st.isel(sel).values)
        value = (float(ds["strain"].isel(sel).values)
                 if "strain" in ds and ds["strain"].isel(sel).ndim == 0 else float("nan"))
        strain = f"{100 * value:.3g}" if np.isfinite(value) else ""
        msg = str(ds["message"].isel(sel).values) if "message" in ds else ""
        if len(msg) > 46:
            # converged: the start says how; otherwise the end says what went wrong.
            msg = msg[:43] + "..." if status == "converged" else "..." + msg[-43:]
        rows.append([case or "(single case)", status, strain, msg])
    n = len(rows)
    fig = Figure(figsize=(DOUBLE, 0.8 + 0.16 * (n + 1)), layout="constrained")
    ax = fig.subplots()
    ax.set_axis_off()
    table = ax.table(cellText=rows, colLabels=["case", "status", "strain [%]", "message"],
                     loc="upper center", cellLoc="left", colWidths=[0.44, 0.12, 0.1, 0.34])
    table.auto_set_font_size(False)
    table.set_fontsize(7)
    for i, row in enumerate(rows, start=1):
        table[i, 1].set_facecolor(STATUS_COLOURS.get(row[1], "white"))
    counts = {}
    for row in rows:
        counts[row[1]] = counts.get(row[1], 0) + 1
    caption(fig, "Stability campaign: outcome per case ("
            + ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())) + ")", param_note(ds))
    return fig




MAX_FACETS = 12
"""Most panels the generic figure draws; beyond that it says which values it took."""


@styled
def fig_generic(ds):
    """Fallback for campaigns without a paper figure: the first of strain / U_el / P_z against
    the first numeric grid axis, one line per value of the next axis, and one panel per
    combination of the remaining axes (at most MAX_FACETS; the caption says when more were
    cut). Seeds are averaged (converged tasks). Symbols and display units from
    :mod:`pipeline.figures.symbols`; a single panel carries no letter."""
    var = first_var(ds, ("strain", "U_el", "P_z"))
    if var is None:
        raise ValueError("cube has none of strain, U_el, P_z to plot")
    da = ds[var]
    if "status" in ds and set(ds["status"].dims) <= set(da.dims):
        da = da.where(ds["status"] == "converged")
    grid = [d for d in da.dims if d not in ("seed", "atom", "xyz", "time", "cycle")]
    numeric = [d for d in grid if d in ds.coords and np.issubdtype(ds[d].dtype, np.number)]
    xdim = numeric[0] if numeric else None
    rest = [d for d in grid if d != xdim]
    line_dim = rest[0] if rest else None
    facet_dims = rest[1:]
    facets = list(combos(ds, facet_dims))
    cut = len(facets) > MAX_FACETS
    facets = facets[:MAX_FACETS]
    ncol = min(3, len(facets))
    nrow = -(-len(facets) // ncol)
    fig = Figure(figsize=(SINGLE if ncol == 1 else DOUBLE, 0.8 + 2.2 * nrow),
                 layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    scale, ylabel, what = variable_label(var, ds[var].attrs.get("units"),
                                         ds[var].attrs.get("long_name"))
    for k, (ax, (sel, label)) in enumerate(zip(axes, facets)):
        _generic_panel(ds, ax, da.sel(sel) if sel else da, xdim, line_dim, scale)
        if line_dim and k == 0:
            axes_legend(ax, loc="best")
        ax.set_ylabel(ylabel)
        sci_y(ax)
        panel_title(ax, k if len(facets) > 1 else None, label)
    for ax in axes[len(facets):]:
        ax.set_axis_off()
    how = ((f", one line per {symbol(line_dim)}" if line_dim else "")
           + (f", one panel per {' x '.join(symbol(d) for d in facet_dims)}"
              if facet_dims else "")
           + (f" (first {MAX_FACETS} panels)" if cut else ""))
    name = ds.attrs.get("campaign", ds.attrs.get("name", ""))
    caption(fig, f"{name}: {what}" + (f" against {symbol(xdim)}" if xdim else "") + how
            + ("; seed mean of converged tasks" if "seed" in da.dims else ""),
            param_note(ds),
            boundary_notes(coord_values(ds, "boundary") if "boundary" in ds.dims
                           else [param(ds, "boundary")]))
    return fig


def _generic_panel(ds, ax, sub, xdim, line_dim, scale):
    """One panel of the generic figure: the seed mean of ``sub`` (times ``scale``) against
    ``xdim``, one line per value of ``line_dim``; bars over the cases without a numeric axis."""
    if xdim is None:
        vals = scale * np.ravel(seed_mean(sub)[0].values).astype(float)
        ax.bar(range(len(vals)), vals)
        ax.set_xlabel("case")
        return
    xs, xlabel = axis_label(xdim, ds[xdim].attrs.get("units"))
    x = np.asarray(ds[xdim].values, float) * xs
    for v in coord_values(ds, line_dim) if line_dim else [None]:
        m, _ = seed_mean(sub.sel({line_dim: v}) if line_dim else sub)
        if line_dim == "lattice":
            st = {kk: w for kk, w in lattice_style(v).items() if kk != "markersize"}
        else:
            st = {"label": value_text(line_dim, v) if line_dim else None, "marker": "o"}
        ax.plot(x, scale * np.ravel(np.asarray(m.values, float)), ms=3, **st)
    ax.set_xlabel(xlabel)
