"""What the figures share: the status-aware strain series, series styles, parameter notes and
the theory overlays (reading cubes is pipeline.analysis.cubes).

Status rule (docs/campaigns.md): a mean over seeds uses ``converged`` tasks only. ``contact``
tasks (an equilibrium with pairs held at the core) are drawn as their own open symbols, never
averaged silently with contact-free ones; tasks without an equilibrium (clamped, unstable,
not-converged, failed) are drawn as grey crosses, at their stored value or, where that is NaN,
on the zero line.
"""
from __future__ import annotations

import math

import numpy as np
import xarray as xr

from kernel.constants import E_CHARGE, EPS0, EQUILIBRIUM_STATUSES, SOLVER_STATUSES

from pipeline.analysis.cubes import coord_values, param, param_or_default, seed_mean
from pipeline.figures.style import MIN_FONT_PT, param_text
from pipeline.figures.symbols import value_text

# Paper legends (Fig. 6 caption): BCC red squares, FCC blue circles, SC black triangles,
# random pink stars, Maxwell green dashed.
LATTICE_STYLE = {
    "bcc": dict(color="red", marker="s", label="BCC"),
    "fcc": dict(color="blue", marker="o", label="FCC"),
    "sc": dict(color="black", marker="^", label="SC"),
    "random": dict(color="#e7298a", marker="*", markersize=6, label="random"),
}
MAXWELL_STYLE = dict(color="green", ls="--", lw=1.0)
STATUS_COLOURS = {
    "converged": "#b8e0b8", "contact": "#cfe3ff", "not-converged": "#ffe08a",
    "clamped": "#ffb070", "unstable": "#ff8080", "failed": "#d05050", "skipped": "#d0d0d0",
}
BAD_STATUS = tuple(s for s in SOLVER_STATUSES if s not in EQUILIBRIUM_STATUSES)
"""Statuses without an equilibrium strain (excluded from every mean)."""
MARKERSIZE = 4.0
"""Symbol size [pt] of the data series."""



# --- cube access -----------------------------------------------------------------------------
def size_of(ds):
    """The system size as the cube knows it: n_cells when given (the lattice has gamma
    n_cells^3 particles), else N."""
    nc = param(ds, "n_cells")
    try:
        return f"$n_{{cells}}$ = {int(nc)}"
    except (TypeError, ValueError):
        n = param(ds, "N")
        return f"$N$ = {int(float(n))}" if n is not None else ""


def param_note(ds, names=("Y", "eta", "eps_p", "eps_m", "E", "N", "boundary")) -> str:
    """The fixed parameters ``names`` of the cube in math text (grid axes left out)."""
    dims = tuple(ds.dims)
    text = param_text(lambda n: param(ds, n), [n for n in names if n != "N"], dims=dims)
    if "N" in names and "N" not in dims and "n_cells" not in dims:
        size = size_of(ds)
        text = ", ".join(t for t in (text, size) if t)
    return text


def reduce_extra(da, keep, notes=None):
    """Select the first value of every dim not in ``keep`` (``seed`` is kept for averaging);
    append ``"dim=value"`` to ``notes`` when a dim of size > 1 was cut."""
    sel = {}
    for d in da.dims:
        if d in keep or d == "seed":
            continue
        sel[d] = 0
        if da.sizes[d] > 1 and notes is not None:
            v = da[d].values[0] if d in da.coords else 0
            note = f"{d}={short(v)}"
            if note not in notes:
                notes.append(note)
    return da.isel(sel) if sel else da


def short(v):
    v = v.item() if hasattr(v, "item") else v
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def strain_pct(ds, sel, keep, notes):
    """(mean strain %, its error %, marks) at selection ``sel``: the seed mean over converged
    tasks only. ``marks`` maps "contact" and "bad" to (mask over the points, strain % there)
    for the points holding such tasks (module docstring)."""
    s = reduce_extra(ds["strain"].sel(sel), keep, notes)
    e = ds["strain_err"].sel(sel) if "strain_err" in ds else None
    if e is not None:
        e = reduce_extra(e, keep, None)
    marks = {}
    if "status" in ds:
        st = reduce_extra(ds["status"].sel(sel), keep, None)
        text = np.asarray(st.values).astype(str)
        converged = xr.DataArray(text == "converged", dims=st.dims)
        for label, statuses in (("contact", ("contact",)), ("bad", BAD_STATUS)):
            mask = xr.DataArray(np.isin(text, statuses), dims=st.dims)
            raw = s.where(mask)
            if "seed" in mask.dims:
                raw = raw.mean("seed", skipna=True)
                mask = mask.any("seed")
            marks[label] = (np.asarray(mask.values, bool), 100 * np.asarray(raw.values, float))
        s = s.where(converged)
        if e is not None:
            e = e.where(converged)
    m, err = seed_mean(s, e)
    err_v = None if err is None else 100 * np.asarray(err.values, float)
    return 100 * np.asarray(m.values, float), err_v, marks


def lattices(ds):
    if "lattice" in ds.dims:
        return coord_values(ds, "lattice")
    lat = param(ds, "lattice")
    return [lat] if lat is not None else [None]


def lat_sel(ds, lat):
    return {"lattice": lat} if "lattice" in ds.dims else {}


def lattice_style(lat):
    return dict(LATTICE_STYLE.get(str(lat), dict(color="grey", marker="d", label=str(lat))))


def plot_series(ax, x, y, err, marks, style, ls="-"):
    """A seed-mean series with error bars, its contact points (open symbols) and the points
    without an equilibrium (grey crosses); returns the set of mark kinds drawn."""
    st = dict(style)
    ms = st.pop("markersize", MARKERSIZE)
    ax.errorbar(x, y, yerr=err, ls=ls, ms=ms, lw=1.0, **st)
    drawn = set()
    x = np.asarray(x, float)
    for kind, (mask, yv) in (marks or {}).items():
        if not np.any(mask):
            continue
        yv = np.where(np.isfinite(yv), yv, 0.0)  # no stored value: on the zero line
        if kind == "contact":
            ax.plot(x[mask], yv[mask], ls="none", marker=st.get("marker", "o"), mfc="white",
                    mec=st.get("color", "grey"), ms=ms + 2, mew=1.0, zorder=5)
        else:
            ax.plot(x[mask], yv[mask], ls="none", marker="x", color="grey", ms=ms + 2,
                    mew=1.0, zorder=5)
        drawn.add(kind)
    return drawn


def add_mark_legend(ax, kinds):
    """Legend entries for the marks drawn (plot_series)."""
    if "contact" in kinds:
        ax.plot([], [], ls="none", marker="o", mfc="white", mec="0.3", ms=MARKERSIZE + 2,
                label="contact (not in the mean)")
    if "bad" in kinds:
        ax.plot([], [], ls="none", marker="x", color="grey", ms=MARKERSIZE + 2, mew=1.0,
                label="no equilibrium (not in the mean)")


def limit_to_values(ax, ys, errs):
    """Set the y range from the central values (10 % margin, 0 included), not from the error
    bars, so one huge stored error bar cannot flatten every curve; return True when some error
    bar is clipped (the caller says so in the caption)."""
    ys = np.concatenate([np.ravel(y) for y in ys]) if ys else np.array([])
    ys = ys[np.isfinite(ys)]
    if ys.size == 0:
        return False
    lo, hi = min(ys.min(), 0.0), max(ys.max(), 0.0)
    pad = 0.1 * (hi - lo) or 1e-12
    lo, hi = lo - pad, hi + pad
    clipped = False
    for y, e in errs:
        if e is None:
            continue
        y, e = np.ravel(y), np.ravel(e)
        ok = np.isfinite(y) & np.isfinite(e)
        if np.any((y[ok] - e[ok] < lo) | (y[ok] + e[ok] > hi)):
            clipped = True
    if clipped:
        ax.set_ylim(lo, hi)
    return clipped


def sci_y(ax):
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3), useMathText=True)


def panel_values(ds, dim):
    return coord_values(ds, dim) if dim in ds.dims else [None]


def cut_note(notes) -> str:
    """The note of the dims a figure drew at one value only."""
    return ("shown at the first value of: " + ", ".join(notes)) if notes else ""


def first_var(ds, names):
    return next((n for n in names if n in ds), None)


def combos(ds, dims):
    """Yield (selection, label) over the Cartesian product of ``dims``' coordinate values."""
    import itertools

    if not dims:
        yield {}, ""
        return
    for combo in itertools.product(*[ds[d].values for d in dims]):
        sel = dict(zip(dims, combo))
        # names (lattice, boundary) speak for themselves; numbers need their symbol
        yield sel, ", ".join(value_text(k, v) for k, v in sel.items())


def small_text(ax, x, y, text, **kw):
    """A note inside an axes at the smallest legible size."""
    kw.setdefault("fontsize", MIN_FONT_PT)
    return ax.text(x, y, text, transform=ax.transAxes, **kw)


# --- theory overlays -------------------------------------------------------------------------
def maxwell_overlay(ds):
    """Maxwell strain [1] vs E from the stored ``strain_maxwell`` variable, else the closed
    form of eqn 47 from the fixed parameters; None when neither is available."""
    for name in ("strain_maxwell", "maxwell_strain", "Sigma_M"):
        if name in ds:
            da = ds[name]
            # Same for every lattice/boundary/seed: average them, so a failed task (NaN)
            # does not punch a hole in the line.
            da = da.mean([d for d in da.dims if d != "E"], skipna=True)
            if "E" in da.dims:
                return np.asarray(da["E"].values, float), np.asarray(da.values, float)
    if "E" in ds.dims:
        E = np.asarray(ds["E"].values, float)
        E = np.linspace(E.min(), E.max(), 101)
        m = maxwell_closed_form(ds, E)
        if m is not None:
            return E, m
    return None


def psi_eqn_a3(r_over_sigma, *, A, rp_over_sigma):
    """Stability function of eqn A3: psi = A (r_p/sigma - r/sigma)^2 (r/sigma)^3 [1]
    (``kernel.theory.stability_psi``)."""
    from kernel import theory

    return np.asarray(theory.stability_psi(r_over_sigma, A=A, rp_reduced=rp_over_sigma), float)


def maxwell_closed_form(ds, E):
    """Maxwell strain [1] (negative: contraction) of eqn 47 (eqn 26 with the mixing rules 30-31)
    from the cube's fixed eps_p, eps_m, Y, eta; None when one of them is a grid axis."""
    names = ("eps_p", "eps_m", "Y", "eta")
    if any(n in ds.dims for n in names):
        return None
    try:
        from kernel import theory

        kw = {n: float(param_or_default(ds, n)) for n in names}
        return -theory.maxwell_strain_coefficient(**kw) * np.asarray(E, float) ** 2
    except Exception:  # noqa: BLE001 - an overlay must never break a figure
        return None


def energy_rescale(ds):
    """Factor turning U_el [J per particle] into the paper's 4 pi eps0 eps_m sigma U / e^2."""
    eps_m = float(param_or_default(ds, "eps_m"))
    sigma = float(param_or_default(ds, "sigma"))
    return 4 * math.pi * EPS0 * eps_m * sigma / E_CHARGE**2
