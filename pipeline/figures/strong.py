"""The strong regime's figure (campaign fig6-strong, issue 17 item 5): strain against the field
for SC, BCC, FCC and random beside what the structure did (fraction of particles in clusters,
pairs held per particle, cluster extent along z, spanning fraction, <cos^2 theta>), one block of
panels per matrix modulus Y in the cube (the soft matrix first).

Status rule: a mean over seeds holds one equilibrium status only. On the strain panel the
contact-free (``converged``) and the ``contact`` equilibria are separate means (filled symbols
on a solid line, open symbols on a dashed one); tasks without an equilibrium (not-converged,
clamped, unstable, failed) are in no mean and are counted in the caption. The structure panels
average every equilibrium (a contact-free task is a structure without clusters, a value of the
same ensemble), never a task without one. Errors are standard errors over seeds (combined with
``strain_err`` on the strain panel); a perfect lattice is one task, counted once.

The md cross-checks (cubes fig6-strong-md and fig6-strong-md-lattices) are drawn, where
``make_figure`` finds them, as diamonds of the lattice's colour on the same panels.
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from kernel.constants import EQUILIBRIUM_STATUSES
from pipeline.analysis.cubes import param, replicas
from pipeline.figures.paper_common import boundaries
from pipeline.figures.style import (DOUBLE, boundary_notes, caption, figure_legend, panel_title,
                                    styled)
from pipeline.figures.symbols import value_text
from pipeline.figures.tools import (BAD_STATUS, MARKERSIZE, lattice_style, param_note,
                                    reduce_extra)

__all__ = ["fig_strong", "equilibrium_mean", "status_counts", "series_of", "MD_COMPANION"]

MD_COMPANION = {"fig6-strong": ("fig6-strong-md", "fig6-strong-md-lattices")}
"""Cube name -> the md cubes (random composite; lattices) drawn on the same panels, each series
from the cube that holds it, where they are stored beside it."""

STRUCTURE = (
    ("cluster_fraction", "particles in clusters [fraction]", "clusters"),
    ("contacts_per_particle", "pairs held per particle", "contacts"),
    ("mean_extent_z", r"cluster extent along $z$ [$\sigma$]", "extent"),
    ("spans_z", "structures spanning along $z$ [fraction]", "spanning"),
    ("contact_cos2", r"$\langle\cos^2\theta\rangle$ of contacts", "orientation"),
)
"""Structure panels: (variable, axis label, panel title); contacts_per_particle is
n_contacts / N."""
RANDOM_SHADES = ("#f4a6cf", "#e7298a", "#8c1050")
"""Random composites of increasing N: lighter to darker."""


def _text_status(ds, sel, keep):
    if "status" not in ds:
        return None
    return np.asarray(reduce_extra(ds["status"].sel(sel), keep, None).values).astype(str)


def _values(ds, name, sel, keep, notes, full):
    """The variable ``name`` at ``sel`` reduced to the kept dims (and seed); contacts per
    particle from n_contacts and the structure's particle count."""
    if name == "contacts_per_particle":
        if "n_contacts" not in ds:
            return None
        return reduce_extra(ds["n_contacts"].sel(sel), keep, notes) / _particles(ds, full)
    if name not in ds:
        return None
    return reduce_extra(ds[name].sel(sel), keep, notes).astype(float)


def _particles(ds, sel) -> float:
    from kernel.sizes import particles
    lat = sel.get("lattice", param(ds, "lattice", "random"))
    n = sel.get("N", param(ds, "N", 1024))
    nc = param(ds, "n_cells")                  # a fixed n_cells; NaN or absent: from N
    nc = int(nc) if nc is not None and np.isfinite(float(nc)) else None
    return float(particles(str(lat), int(n), nc))


def equilibrium_mean(values: xr.DataArray, status, statuses, *, keys=None, err=None):
    """(mean, standard error, count) along the non-seed dim of ``values`` over the seeds whose
    status is one of ``statuses`` and whose value is finite; a seed repeating an earlier task
    (``keys``: the task keys, a perfect lattice stored once per seed) counts once. The error
    is the standard error over the seeds (0 for one), combined in quadrature with the per-task
    ``err`` (sqrt(sum err^2)/n) when given."""
    text = np.full(values.shape, "converged") if status is None else np.asarray(status)
    mask = np.isin(text, statuses) & np.isfinite(np.asarray(values.values, float))
    if keys is not None and "seed" in values.dims:
        mask &= ~replicas(keys, values.dims.index("seed"))
    m = xr.DataArray(mask, dims=values.dims)
    good = values.where(m)
    if "seed" not in values.dims:
        e = 0.0 * good if err is None else err.where(m)
        return (np.asarray(good.values, float), np.asarray(e.values, float),
                np.asarray(m.values, int))
    n = m.sum("seed")
    mean = good.mean("seed", skipna=True)
    sem = (good.std("seed", ddof=1, skipna=True) / np.sqrt(n)).where(n > 1, 0.0)
    if err is not None:
        per = np.sqrt((err.where(m) ** 2).sum("seed", skipna=True)) / n
        sem = np.sqrt(sem ** 2 + per.fillna(0.0) ** 2)
    mean = mean.where(n > 0)
    return np.asarray(mean.values, float), np.asarray(sem.where(n > 0).values, float), \
        np.asarray(n.values, int)


def _keys(ds, sel, keep, like):
    if "task_key" not in ds or "seed" not in like.dims:
        return None
    return reduce_extra(ds["task_key"].sel(sel), keep, None).transpose(*like.dims).values


def status_counts(ds, sel, keep=("E",)) -> dict:
    """{status: number of tasks} at ``sel`` for the statuses without an equilibrium, a missing
    record included (each perfect-lattice task once)."""
    text = _text_status(ds, sel, set(keep))
    if text is None:
        return {}
    s = reduce_extra(ds["status"].sel(sel), set(keep), None)
    keys = _keys(ds, sel, set(keep), s)
    if keys is not None:
        text = np.where(replicas(keys, s.dims.index("seed")), "replica", text)
    # every status but the equilibria: the solver's (BAD_STATUS) first, then the store's
    # (missing: no record yet, skipped, ...), so a partial cube says what it lacks
    other = sorted(set(np.unique(text)) - set(EQUILIBRIUM_STATUSES) - set(BAD_STATUS)
                   - {"replica"})
    return {st: int(np.sum(text == st)) for st in (*BAD_STATUS, *other) if np.sum(text == st)}


def series_of(ds, name, sel, notes, statuses):
    """(mean, error, count) of variable ``name`` along E at ``sel`` over the seeds of
    ``statuses``: the strain in % with strain_err folded in, other variables as stored."""
    keep = {"E"}
    full, sel = sel, {k: v for k, v in sel.items() if k in ds.dims}
    v = _values(ds, name, sel, keep, notes, full)
    if v is None:
        return None
    err = None
    if name == "strain":
        v = 100 * v
        if "strain_err" in ds:
            err = 100 * reduce_extra(ds["strain_err"].sel(sel), keep, None).astype(float)
    st = _text_status(ds, sel, keep)
    return equilibrium_mean(v, st, statuses, keys=_keys(ds, sel, keep, v), err=err)


def _groups(ds):
    """(selection, style) of every series: each lattice, random at each N (largest darkest);
    lattices at the largest N only (a perfect lattice's strain does not depend on N)."""
    lats = [str(v) for v in ds["lattice"].values] if "lattice" in ds.dims else \
        [str(param(ds, "lattice", "random"))]
    sizes = sorted(int(v) for v in ds["N"].values) if "N" in ds.dims else [None]
    out = []
    for lat in lats:
        base = {"lattice": lat} if "lattice" in ds.dims else {}
        st = lattice_style(lat)
        if lat == "random" and len(sizes) > 1:
            for k, n in enumerate(sizes):
                shade = RANDOM_SHADES[min(k + len(RANDOM_SHADES) - len(sizes), 2)] \
                    if len(sizes) <= 3 else RANDOM_SHADES[1]
                out.append(({**base, "N": n}, {**st, "color": shade,
                                               "label": f"random, $N$ = {n}"}))
        elif sizes[0] is None:
            out.append((base, st))
        else:
            out.append(({**base, "N": _largest_with_data(ds, base, sizes)}, st))
    return out


def _largest_with_data(ds, base, sizes):
    """The largest N at which the series ``base`` holds a finite strain (else the largest)."""
    for n in reversed(sizes):
        if np.isfinite(ds["strain"].sel({**base, "N": n}).values.astype(float)).any():
            return n
    return sizes[-1]


def _draw_strain(ax, x, ds, sel, st, notes, *, md=False):
    """Contact-free and contact means of one series (md: diamonds, no line); the kinds drawn."""
    kinds = set()
    style = dict(st)
    ms = style.pop("markersize", MARKERSIZE)
    label = style.pop("label")
    if md:
        style["marker"] = "D"
        ms = MARKERSIZE - 0.5
    for status, ls, open_ in (("converged", "-", False), ("contact", "--", True)):
        ser = series_of(ds, "strain", sel, notes, (status,))
        if ser is None or not np.any(ser[2] > 0):
            continue
        y, e, _ = ser
        kw = dict(mfc="white", mew=1.0) if open_ else {}
        tag = ", ".join(t for t in ("md" if md else "", "pairs in contact" if open_ else "")
                        if t)
        ax.errorbar(x, y, yerr=e, ls="none" if md else ls, ms=ms + open_, lw=1.0 - 0.2 * open_,
                    label=", ".join(t for t in (label, tag) if t), zorder=4 + md, **kw,
                    **style)
        kinds.add(status)
    return kinds


def _draw_structure(ax, x, ds, name, sel, st, notes, *, md=False):
    ser = series_of(ds, name, sel, notes, EQUILIBRIUM_STATUSES)
    if ser is None or not np.any(ser[2] > 0):
        return False
    style = dict(st)
    ms = style.pop("markersize", MARKERSIZE)
    style.pop("label")
    if md:
        style["marker"] = "D"
    ax.errorbar(x, ser[0], yerr=ser[1], ls="none" if md else "-", ms=ms - 0.5 * md, lw=0.9,
                **style)
    return True


def _moduli(ds):
    if "Y" in ds.dims:
        return sorted(float(v) for v in ds["Y"].values)
    return [None]


def _md_of(mds, sel):
    """The first md cube of ``mds`` that holds the series ``sel``, or None."""
    return next((m for m in mds if _has(m, sel)), None)


def _block(fig_axes, k0, ds, mds, y_mod, notes):
    """One modulus' six panels (strain and the structure), letters from ``k0``; ``mds``: the
    md cubes, each series drawn from the first that holds it."""
    ysel = {"Y": y_mod} if y_mod is not None else {}
    ytext = value_text("Y", y_mod if y_mod is not None else param(ds, "Y", 1e5))
    x = np.asarray(ds["E"].values, float) / 1e6
    ax = fig_axes[0]
    for sel, st in _groups(ds):
        _draw_strain(ax, x, ds, {**ysel, **sel}, st, notes)
        md = _md_of(mds, {**ysel, **sel})
        if md is not None:
            _draw_strain(ax, np.asarray(md["E"].values, float) / 1e6, md, {**ysel, **sel},
                         st, notes, md=True)
    ax.axhline(0, color="0.6", lw=0.5)
    ax.set_ylabel(r"strain $\Sigma_z$ [%]")
    panel_title(ax, k0, f"strain, {ytext}")
    for j, (name, label, title) in enumerate(STRUCTURE, start=1):
        ax = fig_axes[j]
        drawn = False
        for sel, st in _groups(ds):
            drawn |= _draw_structure(ax, x, ds, name, {**ysel, **sel}, st, notes)
            md = _md_of(mds, {**ysel, **sel})
            if md is not None:
                _draw_structure(ax, np.asarray(md["E"].values, float) / 1e6, md, name,
                                {**ysel, **sel}, st, notes, md=True)
        if not drawn:
            what = "not stored" if name not in ds and name != "contacts_per_particle" \
                else "no contacts"
            ax.text(0.5, 0.5, what, transform=ax.transAxes, ha="center", fontsize=7)
        ax.set_ylabel(label)
        panel_title(ax, k0 + j, f"{title}, {ytext}")
    for ax in fig_axes:
        ax.set_xlabel("$E$ [MV/m]")
        ax.tick_params(labelbottom=True)


def _has(ds, sel) -> bool:
    """Whether cube ``ds`` holds the series ``sel`` (a grid value, or its fixed lattice)."""
    for k, v in sel.items():
        if k in ds.dims and v not in ds[k].values.tolist():
            return False
        if k == "lattice" and k not in ds.dims and str(param(ds, "lattice", v)) != str(v):
            return False
    return True


def _count_note(ds, what) -> str:
    """The tasks without an equilibrium, counted per series and modulus (in no mean)."""
    parts = []
    for y_mod in _moduli(ds):
        ysel = {"Y": y_mod} if y_mod is not None else {}
        for sel, st in _groups(ds):
            c = status_counts(ds, {**ysel, **sel})
            if c:
                name = st["label"].replace("$", "")
                where = f"{name}" + (f" at {value_text('Y', y_mod)}" if y_mod else "")
                parts.append(where + ": " + ", ".join(f"{n} {s}" for s, n in c.items()))
    if not parts:
        return f"every {what} task has an equilibrium"
    return f"{what} tasks without an equilibrium (in no mean): " + "; ".join(parts)


def _prepare(ds):
    return ds.sortby("E") if "E" in ds.dims else ds


@styled
def fig_strong(ds, md=None):
    """Strain and structure against E, one row pair per modulus (module docstring). Needs
    ``strain`` with dims ([lattice], [Y], [N], E, [seed]); uses ``strain_err``, ``status``,
    ``task_key`` and the structure variables. ``md``: the md cube (or a list of md cubes, e.g.
    the random composite's and the lattices') of the same structures."""
    if "strain" not in ds or "E" not in ds.dims:
        raise ValueError("cube has no `strain` along a grid axis `E`")
    mds = [] if md is None else [_prepare(m) for m in (md if isinstance(md, (list, tuple))
                                                       else [md])]
    ds = _prepare(ds)
    moduli = _moduli(ds)
    fig = Figure(figsize=(DOUBLE, 4.3 * len(moduli) + 0.6), layout="constrained")
    axes = fig.subplots(2 * len(moduli), 3, sharex=True)
    notes = []
    for r, y_mod in enumerate(moduli):
        block = list(axes[2 * r]) + list(axes[2 * r + 1])
        _block(block, 6 * r, ds, mds, y_mod, notes)
    first = [st["label"] for _, st in _groups(ds)]
    figure_legend(fig, [a for row in axes for a in row], first=first, ncols=4)
    md_note = ("md (Appendix B protocol, cubes fig6-strong-md*): diamonds; "
               + "; ".join(_count_note(m, f"md ({m.attrs['campaign']})" if "campaign" in
                                       m.attrs else "md") for m in mds)) if mds else ""
    caption(fig, "Strong regime: strain and structure vs field (fig6-strong)",
            param_note(ds, ("Y", "eta", "eps_p", "eps_m", "boundary", "method")),
            "strain: filled symbols, solid line = mean over contact-free (converged) "
            "equilibria; open symbols, dashed line = mean over contact equilibria; the two "
            "statuses never in one mean; error bars: standard error over seeds combined with "
            "the per-task strain error",
            "structure panels: mean over every equilibrium (contact-free ones have no "
            "clusters) with the standard error over seeds; extent: mean height along $z$ of "
            "the clusters that do not span the box; spanning: fraction of structures with a "
            "cluster spanning the periodic box along $z$",
            _count_note(ds, str(param(ds, "method", "quasistatic"))), md_note,
            boundary_notes(boundaries(ds)),
            ("shown at the first value of: " + ", ".join(notes)) if notes else "")
    return fig
