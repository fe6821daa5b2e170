"""What the paper's strain figures share: the boundary conventions of a cube, the means of each
equilibrium status apart, their series and counts under a panel."""
from __future__ import annotations

import numpy as np
import xarray as xr

from pipeline.figures.style import MIN_FONT_PT
from pipeline.analysis.cubes import param, replicas, seed_mean
from pipeline.figures.tools import BAD_STATUS, MARKERSIZE, panel_values, reduce_extra


def boundaries(ds):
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


def seeds_differ(ds, lat) -> bool:
    """Whether the seeds of lattice ``lat`` are different structures (random, or displaced by
    a delta > 0): then the figure says how many are in each mean."""
    if "seed" not in ds.dims:
        return False
    if str(lat) == "random":
        return True
    delta = ds["delta"].values if "delta" in ds.dims else [param(ds, "delta", 0.0)]
    return bool(np.any(np.asarray(delta, float) > 0))


def mark_legend(ax, kinds):
    """Legend entry for the points without an equilibrium (the contact series carry labels)."""
    if "bad" in kinds:
        ax.plot([], [], ls="none", marker="x", color="grey", ms=MARKERSIZE + 2, mew=1.0,
                label="no equilibrium (not in any mean)")
