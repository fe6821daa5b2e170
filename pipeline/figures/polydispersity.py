"""Figure of the polydispersity study (campaign ``polydispersity``), made from its stored cube
only, with the seed statistics of :mod:`pipeline.analysis.finite_size`.

- ``fig_polydispersity(ds)``: the linear strain coefficient Sigma/E^2 of BCC, FCC and random
  composites against the polydispersity p (relative standard deviation of the radius): (a) the
  total, (b) its frozen-structure part, (c) its relaxation part, (d) the total of the lattices
  zoomed with their zero crossings (bootstrap error). One boundary convention is drawn (tin-foil
  and the conventions equal to it); the others are noted as their difference from it, read from
  the cube (the surface term depends on the total moment and the box only, both fixed by mean
  R^3 = (sigma/2)^3, so the difference is one constant: the note says when it is not).

Means and standard errors are over the converged seeds only (``finite_size.seed_statistics``);
the count of distinct structures behind each mean is read from the task keys, since the seeds of
a seed-free task (a perfect lattice of equal spheres) are one task: such a point is one
structure and its error bar is the task's own error estimate.

Display units: 1e-21 m^2/V^2 (the cubes hold SI).
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from kernel.constants import DEFAULT_BOUNDARY

from pipeline.analysis import finite_size as fs
from pipeline.figures.style import DOUBLE, boundary_notes, caption, figure_legend, styled
from pipeline.figures.tools import lattice_style, param_note
from pipeline.figures.random_composites import UNIT, crossing_notes, grid_panel, lattice_curve

MAIN_BOUNDARY = DEFAULT_BOUNDARY
ZOOMED = ("bcc", "fcc")


def distinct_structures(ds: xr.Dataset) -> xr.DataArray:
    """Distinct converged tasks (task keys) over ``seed`` at each grid point: the number of
    independent structures behind a seed mean (1 for a seed-free task on a seed axis)."""
    keys = ds["task_key"].astype(str)
    ok = ds["status"].astype(str) == "converged"
    return xr.apply_ufunc(lambda k, g: len(set(k[g])), keys, ok,
                          input_core_dims=[["seed"], ["seed"]], vectorize=True)


def poly_statistics(ds: xr.Dataset) -> xr.Dataset:
    """``finite_size.seed_statistics`` of the main boundary with ``n_structures`` (distinct
    structures per mean) and ``err`` [m^2/V^2]: the standard error over the structures, or
    the task's error estimate of the total where the mean rests on one structure."""
    if "seed" not in ds.dims or "task_key" not in ds:
        raise ValueError("the polydispersity figure needs a linear-scene cube with a seed axis "
                         "and task keys (python -m pipeline campaign polydispersity.yaml)")
    st = fs.seed_statistics(ds)
    if "boundary" in st.dims:
        st = st.sel(boundary=MAIN_BOUNDARY)
    n = distinct_structures(ds)
    st["n_structures"] = n
    one = st.get("task_err", xr.full_like(st["sem"], np.nan))
    st["err"] = st["sem"].where(n > 1, one)
    return st


def boundary_offsets(ds: xr.Dataset) -> list:
    """Per other group of conventions: (label, offset of the total [m^2/V^2], spread of that
    offset over every task [m^2/V^2], largest |offset| of the relaxation part [m^2/V^2])."""
    if "boundary" not in ds.dims:
        return []
    rows = []
    for group in fs.boundary_groups(ds):
        if MAIN_BOUNDARY in group:
            continue
        d = {part: (ds[var].sel(boundary=group[0]) - ds[var].sel(boundary=MAIN_BOUNDARY))
             for part, var in fs.PARTS.items()}
        total = d["total"].values[np.isfinite(d["total"].values)]
        rows.append((fs.group_label(group), float(np.mean(total)), float(np.ptp(total)),
                     float(np.nanmax(np.abs(d["relaxation"].values)))))
    return rows


def _offset_text(rows) -> str:
    if not rows:
        return ""
    parts = []
    for label, mean, spread, relax in rows:
        same = spread <= 1e-6 * abs(mean) and relax <= 1e-6 * abs(mean)
        parts.append(f"{label} {mean / UNIT:+.3f}" + ("" if same else
                     f" (spread {spread / UNIT:.2g}, relaxation up to {relax / UNIT:.2g})"))
    return ("other conventions add one constant to every task (frozen part; relaxation part "
            "unchanged): " + "; ".join(parts))


def _particles(ds, lat) -> int | None:
    """Particles of ``lat`` as stored (lattices resolve N to gamma n_cells^3)."""
    if "N" not in ds:
        return None
    n = ds["N"].sel(lattice=lat) if "lattice" in ds["N"].dims else ds["N"]
    values = np.unique(np.asarray(n.values, float))
    return int(values[0]) if values.size == 1 and np.isfinite(values[0]) else None


@styled
def fig_polydispersity(ds):
    """Polydispersity figure (module docstring). Needs a linear-scene cube with dims
    (lattice, polydispersity, seed[, boundary])."""
    st = poly_statistics(ds)
    lats = [str(v) for v in st["lattice"].values]
    x = np.asarray(st["polydispersity"].values, float)
    fig = Figure(figsize=(DOUBLE, 5.4), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    panels = [("total", None, r"total $\Sigma/E^2$"), ("frozen", None, "frozen structure"),
              ("relaxation", None, "relaxation"),
              ("total", ZOOMED, "total: BCC and FCC, zero crossings")]
    for k, (ax, (part, only, title)) in enumerate(zip(axes, panels)):
        crossings = []
        for lat in lats:
            if only and lat not in only:
                continue
            s = st.sel(lattice=lat, part=part)
            c = lattice_curve(ax, x, s["mean"].values / UNIT, s["err"].values / UNIT, lat,
                              crossing=bool(only))
            crossings += [c] if c else []
        crossing_notes(ax, crossings, "$p$", top=0.97)
        grid_panel(ax, k, title, r"polydispersity $p$ = std($R$)/mean($R$)")
    figure_legend(fig, [axes[0]], ncols=3)
    groups = fs.boundary_groups(ds)
    main = next((fs.group_label(g) for g in groups if MAIN_BOUNDARY in g), MAIN_BOUNDARY)
    sizes = ", ".join(f"{lattice_style(lat)['label']} {n}" for lat in lats
                      if (n := _particles(ds, lat)))
    n_used = st["n_used"].sel(part="total").values
    counts = (f"{int(n_used.min())}" if n_used.min() == n_used.max()
              else f"{int(n_used.min())}-{int(n_used.max())}")
    single = [f"{lattice_style(lat)['label']} at $p$ = {p:g}"
              for lat in lats for p, n in zip(x, st["n_structures"].sel(lattice=lat).values)
              if n == 1]
    one_text = (", each its own structure but " + ", ".join(single) + " (seed-free: one "
                "structure, error bar its task estimate)" if single else "")
    offsets = _offset_text(boundary_offsets(ds))
    notes = boundary_notes([b for g in groups for b in g]) if offsets else ""
    caption(fig, "Polydisperse inclusions in linear response: $\\Sigma/E^2$ against "
            f"polydispersity (boundary {main})",
            f"{param_note(ds, ('Y', 'eta', 'eps_p', 'eps_m'))}; {sizes} particles; "
            f"log-normal radii with mean $R^3$ = $(\\sigma/2)^3$; mean and standard error "
            f"over {counts} converged seeds per point{one_text}; {fs.excluded_text(st)}",
            offsets, notes)
    return fig
