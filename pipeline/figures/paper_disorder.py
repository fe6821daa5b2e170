"""The paper's Fig. 8 (strain against the randomness delta, with the random composite of Fig. 6
as reference) from stored cubes."""
from __future__ import annotations

import math

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from pipeline.figures.finish import axes_legend
from pipeline.figures.style import DOUBLE, boundary_notes, caption, styled
from pipeline.analysis.cubes import param
from pipeline.figures.tools import (LATTICE_STYLE, cut_note, lat_sel, lattice_style,
                                    lattices, param_note, sci_y)
from pipeline.figures.paper_common import (EQUILIBRIA, boundaries, count_rows, mark_legend,
                                            plot_status_series, seeds_differ, status_means)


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
    tabled = [lat for lat in lattices(ds) if lat != "random" and seeds_differ(ds, lat)]
    fig = Figure(figsize=(DOUBLE, 3.0 + 0.18 * (len(tabled) + 1) * bool(tabled)),
                 layout="constrained")
    if tabled:
        ax, ax_n = fig.subplots(2, 1, sharex=True,
                                height_ratios=[5, 0.5 + 0.5 * len(tabled)])
    else:
        ax, ax_n = fig.subplots(), None
    notes, kinds, counts = [], set(), []
    lats = lattices(ds)
    x = np.asarray(ds["delta"].values, float)
    for lat in lats:
        if lat == "random":
            continue
        ser = status_means(ds, lat_sel(ds, lat), {"delta"}, notes)
        kinds |= plot_status_series(ax, x, ser, lattice_style(lat))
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
        ax.axhline(m, color=c, lw=1.0, ls=ls, label=f"random composite, {what} ({k} seed{'s' if k != 1 else ''})")
        if e > 0:
            ax.axhspan(m - e, m + e, color=c, alpha=0.15 if status == "converged" else 0.08,
                       lw=0)
    ax.axhline(0, color="0.6", lw=0.5)
    mark_legend(ax, kinds)
    ax.set_xlabel(r"randomness $\delta$ [$\sigma$]")
    ax.set_ylabel(r"strain $\Sigma_z$ [%]")
    sci_y(ax)
    axes_legend(ax, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.tick_params(labelbottom=True)
    if counts:
        count_rows(ax_n, x, counts, r"per $\delta$")
    nseed = ds.sizes.get("seed", 1)
    caption(fig, f"Fig. 8: strain vs randomness ({nseed} seeds; mean and standard error of "
            "each status)", param_note(ds), boundary_notes(boundaries(ds)), ref_note,
            cut_note(notes))
    return fig
