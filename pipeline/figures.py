"""Figures of the paper, made from stored result cubes only.

Each ``figN(ds)`` takes the assembled cube of one campaign (an ``xarray.Dataset`` with the
schema of the results store: grid axes as dims, ``seed`` for replicas, ``time`` for
trajectories, ``atom``/``xyz`` for stored positions) and returns a ``matplotlib.figure.Figure``.
``make_figure(name, results_dir)`` opens ``results_dir/<name>.nc`` and writes
``results_dir/figures/<name>.png`` and ``.pdf``.

Nothing here runs a simulation. Theory overlays come from variables the campaign stored in the
cube (``strain_maxwell``, ``strain_pd``, ``psi``, ``E_c``, ``ell_max``/``ell_min``); where a
variable is missing and the overlay is a cheap closed form of stored parameters (eqn A3), it is
evaluated here and the figure says so.

Display units only (SI in the cubes): E in MV/m, strain in %, energies in J per particle or in
the paper's rescaled units 4 pi eps0 eps_m sigma U / e^2 (Fig. 9 text).

Figures are built on ``matplotlib.figure.Figure`` directly (no pyplot, no global backend
switch): saving picks the Agg/PDF canvases, so this works without a screen and does not
disturb a notebook's backend.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from kernel.constants import E_CHARGE, EPS0

"""Elementary charge [C] (the e of the paper's rescaled energy, Fig. 9 text)."""

# Paper legends (Fig. 6 caption): BCC red squares, FCC blue circles, SC black triangles,
# random pink stars, Maxwell green dashed.
LATTICE_STYLE = {
    "bcc": dict(color="red", marker="s", label="BCC"),
    "fcc": dict(color="blue", marker="o", label="FCC"),
    "sc": dict(color="black", marker="^", label="SC"),
    "random": dict(color="#e7298a", marker="*", markersize=9, label="random"),
}
MAXWELL_STYLE = dict(color="green", ls="--", lw=1.5)
STATUS_COLOURS = {
    "converged": "#b8e0b8",
    "not-converged": "#ffe08a",
    "clamped": "#ffb070",
    "unstable": "#ff8080",
    "failed": "#d05050",
    "skipped": "#d0d0d0",
}
BAD_STATUS = ("not-converged", "clamped", "unstable", "failed")

# Defaults used only to label figures when a cube lacks the attribute (the paper's values).
_PAPER_DEFAULTS = {"eps_m": 2.0, "eps_p": 100.0, "sigma": 200e-9, "Y": 1e5, "eta": 0.0083}


class StoreMissing(FileNotFoundError):
    """The cube a figure needs has not been computed yet."""


# --------------------------------------------------------------------------------------------
# Analysis helpers (tested in tests/test_figures.py)
# --------------------------------------------------------------------------------------------
def zero_crossings(x, y):
    """Abscissae where ``y(x)`` crosses zero, by linear interpolation between samples.

    Parameters
    ----------
    x, y : 1-D arrays of equal length (any units); x increasing. NaN pairs are dropped.

    Returns
    -------
    ndarray of the crossing positions [units of x], increasing. A sample that is exactly zero
    counts once (as a crossing if the sign differs on its two sides or it is an end point of
    a zero run); touching zero without changing sign is not a crossing.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x and y must be 1-D of equal length: got {x.shape} and {y.shape}")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    out = []
    s = np.sign(y)
    nz = np.flatnonzero(s != 0)
    # Walk over consecutive non-zero samples; a sign change between them is one crossing.
    for a, b in zip(nz[:-1], nz[1:]):
        if s[a] == s[b]:
            continue
        if b == a + 1:
            out.append(x[a] - y[a] * (x[b] - x[a]) / (y[b] - y[a]))
        else:  # exact zeros in between: the crossing is the middle of the zero run
            out.append(0.5 * (x[a + 1] + x[b - 1]))
    return np.asarray(out, dtype=float)


def locate_extrema(x, y):
    """Interior local maxima and minima of a sampled curve, from its cubic-spline interpolant.

    The samples are interpolated by a not-a-knot cubic spline (exact for a cubic polynomial);
    the extrema are the roots of the spline's derivative strictly inside the sampled range,
    classified by the sign of the second derivative. For a curve smooth on the scale of the
    spacing h the position error is O(h^3): about 1e-4 for the fig9 grid (h = 0.05) on curves
    like the paper's (tested to 1e-3 on analytic curves).

    Parameters
    ----------
    x, y : 1-D arrays (any units); NaN pairs are dropped; x strictly increasing.

    Returns
    -------
    (maxima, minima) : two arrays of shape (k, 2) with rows ``[x_extremum, y_extremum]``,
    sorted by x. End points are never reported.
    """
    from scipy.interpolate import CubicSpline

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    empty = np.zeros((0, 2))
    if len(x) < 4:
        return empty, empty
    if np.any(np.diff(x) <= 0):
        raise ValueError("locate_extrema: x must be strictly increasing")
    cs = CubicSpline(x, y)
    roots = np.unique(np.round(cs.derivative().roots(extrapolate=False), 12))
    h = np.min(np.diff(x))
    maxima, minima = [], []
    for r in roots:
        if not (x[0] + 1e-9 * h < r < x[-1] - 1e-9 * h):
            continue
        curv = float(cs(r, 2))
        if curv < 0:
            maxima.append((r, float(cs(r))))
        elif curv > 0:
            minima.append((r, float(cs(r))))
    return np.asarray(maxima, float).reshape(-1, 2), np.asarray(minima, float).reshape(-1, 2)


def seed_mean(da, err=None):
    """Mean over the ``seed`` dim with its standard error.

    Returns ``(mean, error)``: the error is the standard error of the mean over seeds
    (std with ddof=1 / sqrt(n), 0 for a single seed) combined in quadrature with the per-seed
    errors ``err`` (``sqrt(sum err^2) / n``) when given. Without a ``seed`` dim, returns
    ``(da, err)`` (err may be None).
    """
    if "seed" not in da.dims:
        return da, err
    n = da.count("seed")
    mean = da.mean("seed", skipna=True)
    sem = (da.std("seed", ddof=1, skipna=True) / np.sqrt(n)).fillna(0.0)
    if err is not None and "seed" in err.dims:
        per = np.sqrt((err.where(np.isfinite(da)) ** 2).sum("seed", skipna=True)) / n
        sem = np.sqrt(sem**2 + per.fillna(0.0) ** 2)
    return mean, sem


# --------------------------------------------------------------------------------------------
# Cube access helpers
# --------------------------------------------------------------------------------------------
def param(ds, name, default=None):
    """A fixed parameter of the campaign: scalar coord, attr, ``param_<name>`` attr, or an
    entry of a JSON ``params`` attr; ``default`` when absent."""
    if name in ds.coords and ds[name].ndim == 0:
        return ds[name].item()
    for key in (name, f"param_{name}", f"params.{name}"):
        if key in ds.attrs:
            v = ds.attrs[key]
            return v.item() if hasattr(v, "item") and np.ndim(v) == 0 else v
    for key in ("params", "parameters", "fixed_params"):
        if key in ds.attrs:
            try:
                d = json.loads(ds.attrs[key])
            except (TypeError, ValueError):
                continue
            if isinstance(d, dict) and name in d:
                return d[name]
    return default


def _fmt_si(v, unit=""):
    if v is None:
        return "?"
    try:
        v = float(v)
    except (TypeError, ValueError):
        return f"{v}{unit}"
    return f"{v:.3g}{unit}"


def _param_note(ds, names=("Y", "eta", "eps_p", "eps_m", "E", "N")):
    units = {"Y": " Pa", "E": " V/m"}
    parts = []
    for n in names:
        v = param(ds, n)
        if v is None or n in ds.dims:
            continue
        if n == "E":
            try:
                parts.append(f"E = {float(v) / 1e6:.4g} MV/m")
            except (TypeError, ValueError):
                pass
            continue
        if n == "N":
            # The cube's N attr is the campaign's request; with n_cells given the lattice size
            # is gamma n_cells^3, so say n_cells (or the count of stored positions).
            nc = param(ds, "n_cells")
            try:
                parts.append(f"n_cells = {int(nc)}")
                continue
            except (TypeError, ValueError):  # null / None / NaN: N is what was built
                pass
            parts.append(f"N = {int(float(v))}")
            continue
        parts.append(f"{n} = {_fmt_si(v, units.get(n, ''))}")
    return ", ".join(parts)


def _reduce_extra(da, keep, notes=None):
    """Select the first value of every dim not in ``keep`` (``seed`` is kept for averaging);
    append ``"dim=value"`` to ``notes`` when a dim of size > 1 was cut."""
    sel = {}
    for d in da.dims:
        if d in keep or d == "seed":
            continue
        sel[d] = 0
        if da.sizes[d] > 1 and notes is not None:
            v = da[d].values[0] if d in da.coords else 0
            note = f"{d}={v}"
            if note not in notes:
                notes.append(note)
    return da.isel(sel) if sel else da


def _coord_values(ds, dim):
    return [v.item() if hasattr(v, "item") else v for v in ds[dim].values]


def _strain_pct(ds, sel, keep, notes):
    """(mean strain %, error %, bad) at selection ``sel``, seed-averaged over the converged
    tasks only: a clamped/unstable/not-converged/failed task's strain is not a balance point
    (a clamped solve may report 0), so it must not enter the mean. ``bad`` is None or
    (mask of points with any such task, strain % of those tasks) for the grey markers."""
    s = _reduce_extra(ds["strain"].sel(sel), keep, notes)
    e = ds["strain_err"].sel(sel) if "strain_err" in ds else None
    if e is not None:
        e = _reduce_extra(e, keep, None)
    bad = None
    if "status" in ds:
        st = _reduce_extra(ds["status"].sel(sel), keep, None)
        badarr = xr.DataArray(np.isin(np.asarray(st.values).astype(str), BAD_STATUS),
                              dims=st.dims)
        raw = s.where(badarr)
        s = s.where(~badarr)
        if e is not None:
            e = e.where(~badarr)
        if "seed" in badarr.dims:
            raw = raw.mean("seed", skipna=True)
            badarr = badarr.any("seed")
        bad = (np.asarray(badarr.values, bool), 100 * np.asarray(raw.values, float))
    m, err = seed_mean(s, e)
    err_v = None if err is None else 100 * np.asarray(err.values, float)
    return 100 * np.asarray(m.values, float), err_v, bad


def _lattices(ds):
    if "lattice" in ds.dims:
        return _coord_values(ds, "lattice")
    lat = param(ds, "lattice")
    return [lat] if lat is not None else [None]


def _lat_sel(ds, lat):
    return {"lattice": lat} if "lattice" in ds.dims else {}


def _style(lat):
    return dict(LATTICE_STYLE.get(str(lat), dict(color="grey", marker="d", label=str(lat))))


def _plot_series(ax, x, y, err, bad, style, ls="-"):
    st = dict(style)
    ms = st.pop("markersize", 6)
    ax.errorbar(x, y, yerr=err, ls=ls, ms=ms, capsize=3, lw=1.2, **st)
    if bad is not None and np.any(bad[0]):
        mask, yb = bad
        ax.plot(np.asarray(x)[mask], yb[mask], ls="none", marker="x", color="grey",
                ms=ms + 4, mew=1.5, zorder=5)
        return True
    return False


def _limit_to_values(ax, ys, errs):
    """Set the y range from the central values (10 % margin, 0 included), not from the error
    bars, so one huge stored error bar cannot flatten every curve; return True when some error
    bar is clipped (the caller says so in the title)."""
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


def _sci_y(ax):
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3), useMathText=True)


def _panel_values(ds, dim):
    return _coord_values(ds, dim) if dim in ds.dims else [None]


def _title_note(notes):
    return ("  [first of: " + ", ".join(notes) + "]") if notes else ""


def _suptitle(fig, text, **kw):
    """Figure title with each line wrapped to the figure's width (about 12 characters/inch)."""
    import textwrap

    width = max(40, int(fig.get_figwidth() * 12))
    lines = [w for line in str(text).split("\n") for w in (textwrap.wrap(line, width) or [""])]
    return fig.suptitle("\n".join(lines), **kw)


def _add_bad_legend(ax, any_bad):
    if any_bad:
        ax.plot([], [], ls="none", marker="x", color="grey", ms=9, mew=1.5,
                label="clamped/unstable/not converged\n(excluded from the mean)")


# --------------------------------------------------------------------------------------------
# Theory overlays
# --------------------------------------------------------------------------------------------
def _maxwell_overlay(ds):
    """Maxwell strain [1] vs E from the stored ``strain_maxwell`` variable, or None."""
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
        m = _maxwell_closed_form(ds, E)
        if m is not None:
            return E, m
    return None


def psi_eqn_a3(r_over_sigma, *, A, rp_over_sigma):
    """Stability function of eqn A3: psi = A (r_p/sigma - r/sigma)^2 (r/sigma)^3 [1]
    (``kernel.theory.stability_psi``)."""
    from kernel import theory

    return np.asarray(theory.stability_psi(r_over_sigma, A=A, rp_reduced=rp_over_sigma), float)


def _maxwell_closed_form(ds, E):
    """Maxwell strain [1] (negative: contraction) of eqn 47 (eqn 26 with the mixing rules 30-31)
    from the cube's fixed eps_p, eps_m, Y, eta; None when one of them is a grid axis."""
    names = ("eps_p", "eps_m", "Y", "eta")
    if any(n in ds.dims for n in names):
        return None
    try:
        from kernel import theory

        kw = {n: float(param(ds, n, _PAPER_DEFAULTS[n])) for n in names}
        return -theory.maxwell_strain_coefficient(**kw) * np.asarray(E, float) ** 2
    except Exception:  # noqa: BLE001 - an overlay must never break a figure
        return None


def energy_rescale(ds):
    """Factor turning U_el [J per particle] into the paper's 4 pi eps0 eps_m sigma U / e^2."""
    eps_m = float(param(ds, "eps_m", _PAPER_DEFAULTS["eps_m"]))
    sigma = float(param(ds, "sigma", _PAPER_DEFAULTS["sigma"]))
    return 4 * math.pi * EPS0 * eps_m * sigma / E_CHARGE**2


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------
def _strain_vs_field(ds, title):
    if "strain" not in ds:
        raise ValueError("cube has no `strain` variable")
    panels = _panel_values(ds, "boundary")
    fig = Figure(figsize=(6.2 * len(panels), 4.8), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    maxwell = _maxwell_overlay(ds)
    notes = []
    twins = []
    for ax, b in zip(axes, panels):
        any_bad = False
        bsel = {"boundary": b} if b is not None else {}
        ymax = 0.0
        drawn = []
        for lat in _lattices(ds):
            sel = {**bsel, **_lat_sel(ds, lat)}
            y, err, bad = _strain_pct(ds, sel, {"E"}, notes)
            x = np.asarray(ds["E"].values, float) / 1e6
            any_bad |= _plot_series(ax, x, y, err, bad, _style(lat))
            drawn.append((y, err))
            if np.any(np.isfinite(y)):
                ymax = max(ymax, np.nanmax(np.abs(y)))
        if maxwell is not None:
            xm, ym = maxwell[0] / 1e6, 100 * maxwell[1]
            mmax = np.nanmax(np.abs(ym)) if np.any(np.isfinite(ym)) else 0
            if ymax > 0 and mmax > 20 * ymax:
                # The SI Maxwell strain dwarfs the electrostriction (DESIGN.md section 3):
                # a twin axis keeps both readable.
                ax2 = ax.twinx()
                ax2.plot(xm, ym, **MAXWELL_STYLE)
                twins.append((ax, ax2, ym))
                ax2.set_ylabel(r"Maxwell strain $\Sigma_M$ [%] (eqn 47)", color="green")
                ax2.tick_params(axis="y", colors="green")
                ax.plot([], [], label=r"Maxwell $\Sigma_M$ (right axis)", **MAXWELL_STYLE)
            else:
                ax.plot(xm, ym, label=r"Maxwell $\Sigma_M$ (eqn 47)", **MAXWELL_STYLE)
        ax.axhline(0, color="0.6", lw=0.6)
        _add_bad_legend(ax, any_bad)
        clipped = _limit_to_values(ax, [y for y, _ in drawn], drawn)
        ax.set_xlabel("E [MV/m]")
        ax.set_ylabel(r"strain $\Sigma_z$ [%]")
        _sci_y(ax)
        ax.set_title(f"boundary: {b if b is not None else param(ds, 'boundary', '?')}"
                     + (" (error bars clipped)" if clipped else ""))
        ax.legend(fontsize=8)
    for ax, ax2, ym in twins:
        # Align the zero of the Maxwell axis with the strain axis' zero.
        lo, hi = ax.get_ylim()
        m = float(np.nanmin(ym))
        if lo < 0 < hi and m < 0:
            r = m / lo
            ax2.set_ylim(lo * r, hi * r)
    _suptitle(fig, f"{title}\n{_param_note(ds)}{_title_note(notes)}", fontsize=10)
    return fig


def fig6(ds):
    """Paper Fig. 6: strain vs E for SC, BCC, FCC and random (seed mean with standard error),
    Maxwell strain (stored ``strain_maxwell``) as the green dashed line; one panel per
    ``boundary``. Needs ``strain`` (dims lattice, [boundary], E, [seed]); uses ``strain_err``,
    ``status``."""
    return _strain_vs_field(ds, "Fig. 6: strain vs field")


def fig_paper_scale(ds):
    """Fig. 6 at a softer matrix (campaign paper-scale), where strains reach the paper's size."""
    return _strain_vs_field(ds, "paper-scale: strain vs field at a soft matrix")


def fig7(ds):
    """Paper Fig. 7: BCC strain vs E for each ``eta`` (0.0083 red squares, 0.064 blue circles).
    Needs ``strain`` with dims (eta, E) (lattice fixed to bcc or a lattice dim)."""
    if "strain" not in ds:
        raise ValueError("cube has no `strain` variable")
    fig = Figure(figsize=(6.2, 4.8), layout="constrained")
    ax = fig.subplots()
    notes = []
    lsel = {"lattice": "bcc"} if "lattice" in ds.dims and "bcc" in ds["lattice"].values else {}
    etas = _panel_values(ds, "eta")
    styles = [dict(color="red", marker="s"), dict(color="blue", marker="o"),
              dict(color="black", marker="^"), dict(color="#e7298a", marker="*")]
    any_bad = False
    for k, eta in enumerate(etas):
        sel = dict(lsel)
        if eta is not None:
            sel["eta"] = eta
        y, err, bad = _strain_pct(ds, sel, {"E"}, notes)
        x = np.asarray(ds["E"].values, float) / 1e6
        lab = rf"$\eta$ = {eta if eta is not None else param(ds, 'eta', '?')}"
        any_bad |= _plot_series(ax, x, y, err, bad, dict(styles[k % 4], label=lab))
    ax.axhline(0, color="0.6", lw=0.6)
    _add_bad_legend(ax, any_bad)
    ax.set_xlabel("E [MV/m]")
    ax.set_ylabel(r"strain $\Sigma_z$ [%]")
    _sci_y(ax)
    ax.legend(fontsize=9)
    _suptitle(fig, "Fig. 7: BCC strain vs field at two volume fractions\n"
                 f"{_param_note(ds, ('Y', 'eps_p', 'eps_m', 'N'))}"
                 f"{_title_note(notes)}", fontsize=10)
    return fig


def fig8(ds):
    """Paper Fig. 8: strain vs randomness delta for SC/BCC/FCC, error bars over seeds; the
    random composite as a pink reference line (its mean over all stored delta and seeds when
    ``random`` is on the lattice axis, or a stored ``strain_random``). Needs ``strain`` with
    dims (lattice, delta, [seed])."""
    if "strain" not in ds:
        raise ValueError("cube has no `strain` variable")
    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.subplots()
    notes = []
    any_bad = False
    lattices = _lattices(ds)
    x = np.asarray(ds["delta"].values, float)
    for lat in lattices:
        if lat == "random":
            continue
        y, err, bad = _strain_pct(ds, _lat_sel(ds, lat), {"delta"}, notes)
        any_bad |= _plot_series(ax, x, y, err, bad, _style(lat))
    ref = None
    if "random" in lattices:
        r = ds["strain"].sel(lattice="random")
        if "status" in ds:  # converged tasks only, as in _strain_pct
            st = np.asarray(ds["status"].sel(lattice="random").values).astype(str)
            r = r.where(~xr.DataArray(np.isin(st, BAD_STATUS), dims=r.dims))
        r = _reduce_extra(r, {"delta"}, notes)
        vals = np.asarray(r.values, float)
        vals = vals[np.isfinite(vals)]
        if vals.size:
            ref = (100 * vals.mean(), 100 * vals.std(ddof=1) / np.sqrt(vals.size)
                   if vals.size > 1 else 0.0)
    elif "strain_random" in ds:
        vals = np.asarray(ds["strain_random"].values, float)
        vals = vals[np.isfinite(vals)]
        if vals.size:
            ref = (100 * vals.mean(), 0.0)
    if ref is not None:
        c = LATTICE_STYLE["random"]["color"]
        ax.axhline(ref[0], color=c, lw=1.5, label="random composite")
        if ref[1] > 0:
            ax.axhspan(ref[0] - ref[1], ref[0] + ref[1], color=c, alpha=0.15, lw=0)
    ax.axhline(0, color="0.6", lw=0.6)
    _add_bad_legend(ax, any_bad)
    ax.set_xlabel(r"randomness $\delta$ [$\sigma$]")
    ax.set_ylabel(r"strain $\Sigma_z$ [%]")
    _sci_y(ax)
    ax.legend(fontsize=9)
    nseed = ds.sizes.get("seed", 1)
    _suptitle(fig, f"Fig. 8: strain vs randomness (mean of {nseed} seed(s), standard error)\n"
                 f"{_param_note(ds)}{_title_note(notes)}", fontsize=10)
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


def fig9(ds):
    """Paper Fig. 9: electrostatic energy per particle vs ell for SC, BCC, FCC, random; one
    panel per ``boundary``. Left axis in the paper's rescaled units 4 pi eps0 eps_m sigma U/e^2,
    right axis in J per particle. Extrema: stored ``ell_max``/``ell_min`` if present, otherwise
    located here with ``locate_extrema`` (marked and listed in the legend). Needs ``U_el``
    [J per particle] with dims (lattice, [boundary], ell, [seed])."""
    if "U_el" not in ds:
        raise ValueError("cube has no `U_el` variable")
    k = energy_rescale(ds)
    panels = _panel_values(ds, "boundary")
    fig = Figure(figsize=(6.4 * len(panels), 5.0), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    notes = []
    x = np.asarray(ds["ell"].values, float)
    for ax, b in zip(axes, panels):
        bsel = {"boundary": b} if b is not None else {}
        for lat in _lattices(ds):
            u = _reduce_extra(ds["U_el"].sel({**bsel, **_lat_sel(ds, lat)}), {"ell"}, notes)
            m, err = seed_mean(u)
            y = k * np.asarray(m.values, float)
            st = _style(lat)
            lab = st.pop("label")
            extra = ""
            stored = _stored_extrema(ds, lat, b)
            if stored:
                exts = stored
            elif lat == "random":
                exts = {}  # seed noise, not structure: no extrema for the random composite
            else:
                mx, mn = locate_extrema(x, y)
                exts = {}
                if len(mx):
                    exts["ell_max"] = mx[0, 0]
                if len(mn):
                    exts["ell_min"] = mn[0, 0]
            if exts:
                extra = " (" + ", ".join(
                    rf"$\ell_{{{kk[4:]}}}$={v:.4f}" for kk, v in exts.items()) + ")"
            ms = st.pop("markersize", 5)
            ax.plot(x, y, ms=ms * 0.8, lw=1.2, label=lab + extra, **st)
            if err is not None and "seed" in u.dims:
                e = k * np.asarray(err.values, float)
                ax.fill_between(x, y - e, y + e, color=st["color"], alpha=0.2, lw=0)
            for kk, v in exts.items():
                yv = np.interp(v, x, y)
                ax.plot([v], [yv], ls="none", marker="v" if kk == "ell_max" else "^",
                        ms=11, mfc="none", mec=st["color"], mew=1.8)
        ax.axvline(1.0, color="0.7", lw=0.6, ls=":")
        ax.set_xlabel(r"distortion ratio $\ell = c/a$")
        ax.set_ylabel(r"$U_{el}\ 4\pi\varepsilon_0\varepsilon_m\sigma/e^2$ per particle")
        _sci_y(ax)
        sec = ax.secondary_yaxis("right", functions=(lambda v: v / k, lambda v: v * k))
        sec.set_ylabel(r"$U_{el}$ [J per particle]")
        ax.set_title(f"boundary: {b if b is not None else param(ds, 'boundary', '?')}")
        ax.legend(fontsize=8, title=r"open $\triangledown$: $\ell_{max}$, "
                  r"open $\triangle$: $\ell_{min}$", title_fontsize=8)
    _suptitle(fig, "Fig. 9: electrostatic energy per particle vs initial distortion\n"
                 f"{_param_note(ds)}{_title_note(notes)}", fontsize=10)
    return fig


def _pd_curve(ds, sel, notes):
    """Polarisation-driven strain for fig10, in % of strain.

    Stored ``strain_pd`` [1] when present; otherwise eqn 55 in linear-response strain units
    (``kernel.theory.polarization_driven_strain``: -(3/2) ell rho dU/dell / Y) from a stored
    energy per particle (``U_el_start``, else ``U_el``) differentiated along ell, with
    rho = eta / V_p and Y = stored ``Y_MD`` (else the matrix Y). Returns (values %, source)."""
    if "strain_pd" in ds:
        da = _reduce_extra(ds["strain_pd"].sel(sel), {"ell"}, notes)
        m, _ = seed_mean(da)
        return 100 * np.asarray(m.values, float), "strain_pd"
    for name in ("U_el_start", "U_el0", "U_el_initial", "U_el"):
        if name not in ds:
            continue
        m, _ = seed_mean(_reduce_extra(ds[name].sel(sel), {"ell"}, notes))
        u = np.asarray(m.values, float)
        x = np.asarray(ds["ell"].values, float)
        ok = np.isfinite(u)
        if ok.sum() < 3:
            return None
        dudl = np.full_like(u, np.nan)
        dudl[ok] = np.gradient(u[ok], x[ok])
        if "Y_MD" in ds:
            ym, _ = seed_mean(_reduce_extra(ds["Y_MD"].sel(sel), {"ell"}, None))
            Y = np.asarray(ym.values, float)
            Y = np.where(np.isfinite(Y) & (Y > 0), Y, float(param(ds, "Y", 1e5)))
        else:
            Y = float(param(ds, "Y", _PAPER_DEFAULTS["Y"]))
        eta = float(sel.get("eta", param(ds, "eta", _PAPER_DEFAULTS["eta"])))
        sigma = float(param(ds, "sigma", _PAPER_DEFAULTS["sigma"]))
        rho = eta / (math.pi * sigma**3 / 6)
        from kernel import theory

        pd = theory.polarization_driven_strain(ell=x, dU_dell=dudl, rho=rho, Y=Y)
        return 100 * np.asarray(pd, float), f"eqn 55 from stored {name}"
    return None


def fig10(ds):
    """Paper Fig. 10: strain vs ell, panels (a) BCC, (b) FCC, (c) SC (rows per ``boundary``),
    with the polarisation-driven strain Sigma_PD of eqn 55 (stored ``strain_pd`` on the strain
    axis; otherwise -dU_el/dell from a stored energy on a twin axis). Elongation windows
    (strain > 0) shaded, zero crossings (``zero_crossings``) marked. Needs ``strain`` with
    dims (lattice, [boundary], ell)."""
    if "strain" not in ds:
        raise ValueError("cube has no `strain` variable")
    order = [l for l in ("bcc", "fcc", "sc") if l in _lattices(ds)]
    order += [l for l in _lattices(ds) if l not in order]
    rows = _panel_values(ds, "boundary")
    fig = Figure(figsize=(4.8 * len(order), 3.9 * len(rows)), layout="constrained")
    axes = fig.subplots(len(rows), len(order), squeeze=False)
    notes = []
    x = np.asarray(ds["ell"].values, float)
    letters = "abcdefgh"
    for r, b in enumerate(rows):
        bsel = {"boundary": b} if b is not None else {}
        for c, lat in enumerate(order):
            ax = axes[r, c]
            sel = {**bsel, **_lat_sel(ds, lat)}
            y, err, bad = _strain_pct(ds, sel, {"ell"}, notes)
            st = _style(lat)
            st["label"] = r"simulation $\Sigma_z$"
            any_bad = _plot_series(ax, x, y, err, bad, st)
            zc = zero_crossings(x, y)
            # Shade the elongation windows: intervals between crossings where strain > 0.
            edges = np.concatenate([[x[0]], zc, [x[-1]]])
            for lo, hi in zip(edges[:-1], edges[1:]):
                mid = np.interp(0.5 * (lo + hi), x, np.nan_to_num(y))
                if mid > 0:
                    ax.axvspan(lo, hi, color=st["color"], alpha=0.08, lw=0)
            for z in zc:
                ax.axvline(z, color=st["color"], ls=":", lw=0.8)
                ax.annotate(f"{z:.3f}", (z, 0), textcoords="offset points", xytext=(4, -11),
                            fontsize=7, color=st["color"],
                            bbox=dict(fc="white", ec="none", alpha=0.8, pad=0.5))
            if len(zc):
                ax.plot(zc, np.zeros_like(zc), ls="none", marker="o", mfc="white",
                        mec=st["color"], ms=6, zorder=6, label="zero crossings")
            pd = _pd_curve(ds, sel, notes)
            if pd is not None:
                ax.plot(x, pd[0], color=st["color"], lw=2.0, alpha=0.55,
                        label=r"$\Sigma_{PD}$ (" + pd[1] + ")")
            ax.axhline(0, color="0.6", lw=0.6)
            _add_bad_legend(ax, any_bad)
            ax.set_xlabel(r"$\ell = c/a$")
            ax.set_ylabel(r"strain $\Sigma_z$ [%]")
            _sci_y(ax)
            lbl = f"({letters[c]}) {_style(lat)['label']}"
            ax.set_title(lbl + (f", boundary: {b}" if b is not None else ""), fontsize=10)
            ax.legend(fontsize=7)
    _suptitle(fig, "Fig. 10: strain vs initial distortion, elongation windows shaded\n"
                 f"{_param_note(ds)}{_title_note(notes)}", fontsize=10)
    return fig


def fig11(ds):
    """Paper Fig. 11: psi(r) of eqn A3 for A = 0.015 ... 0.15 at r_p = 4 sigma with the
    psi = 1 line and its crossings (filled: right-hand, open: left-hand), and E_c of eqn A5
    per lattice. Uses stored ``psi`` (dims A, r) and ``E_c`` (dim lattice) when present;
    otherwise psi from the closed form eqn A3."""
    fig = Figure(figsize=(11.5, 4.6), layout="constrained")
    ax, axb = fig.subplots(1, 2, width_ratios=[1.6, 1])
    rp = float(param(ds, "rp_over_sigma", 4.0))
    a_dim = next((d for d in ("A", "prefactor_A") if d in ds.dims), None)
    r_dim = next((d for d in ("r", "r_over_sigma", "separation") if d in ds.dims), None)
    if "psi" in ds and a_dim and r_dim:
        As = _coord_values(ds, a_dim)
        r = np.asarray(ds[r_dim].values, float)
        if ds[r_dim].attrs.get("units") == "m":
            r = r / float(param(ds, "sigma", _PAPER_DEFAULTS["sigma"]))
        curves = [(A, np.asarray(_reduce_extra(ds["psi"].sel({a_dim: A}), {r_dim}).values,
                                 float)) for A in As]
        src = "stored psi"
    else:
        As = [0.015, 0.028, 0.06, 0.11, 0.15]
        r = np.linspace(1.0, rp, 400)
        curves = [(A, psi_eqn_a3(r, A=A, rp_over_sigma=rp)) for A in As]
        src = "eqn A3 closed form"
    styles = [dict(color="blue", ls="-.", lw=1.0), dict(color="orange", ls="--", lw=1.2),
              dict(color="green", ls=":", lw=1.6), dict(color="red", ls="-", lw=1.6),
              dict(color="black", ls="-", lw=2.4)]
    for k, (A, p) in enumerate(curves):
        s = styles[k % len(styles)]
        ax.plot(r, p, label=f"A = {A:g}", **s)
        zc = zero_crossings(r, p - 1.0)
        for j, z in enumerate(zc):
            right = j == len(zc) - 1
            ax.plot([z], [1.0], marker="o", ms=7, color=s["color"],
                    mfc=s["color"] if right else "white", zorder=6)
    ax.axhline(1.0, color="0.3", lw=1.0, label=r"$\psi = 1$")
    ax.set_xlim(1.0, rp)
    ax.set_xlabel(r"separation $r/\sigma$")
    ax.set_ylabel(r"stability function $\psi(r)$ (eqn A3)")
    ax.legend(fontsize=8, title=r"filled: right crossing, open: left", title_fontsize=8)
    ax.set_title(rf"$r_p = {rp:g}\,\sigma$ ({src})", fontsize=10)
    if "E_c" in ds:
        ec = ds["E_c"]
        if "lattice" in ec.dims:
            lats = _coord_values(ds, "lattice")
            vals = [float(_reduce_extra(ec.sel(lattice=l), set()).values) / 1e6 for l in lats]
        else:
            lats, vals = [str(param(ds, "lattice", "?"))], [float(ec.values.ravel()[0]) / 1e6]
        cols = [_style(l)["color"] for l in lats]
        bars = axb.bar([_style(l)["label"] for l in lats], vals, color=cols, alpha=0.7)
        extra = {}
        for key, fmt in (("r_p", lambda v: rf"$r_p$={v / float(param(ds, 'sigma', 2e-7)):.3g}$\sigma$"),
                         ("A", lambda v: f"A={v:.3g}")):
            if key in ds and "lattice" in ds[key].dims:
                extra[key] = [fmt(float(_reduce_extra(ds[key].sel(lattice=l), set()).values))
                              for l in lats]
        for i, (bar, v) in enumerate(zip(bars, vals)):
            axb.annotate(f"{v:.3g}", (bar.get_x() + bar.get_width() / 2, v),
                         ha="center", va="bottom", fontsize=9)
            txt = "\n".join(e[i] for e in extra.values())
            if txt:
                axb.annotate(txt, (bar.get_x() + bar.get_width() / 2, 0.5 * v), ha="center",
                             va="center", fontsize=8, color="white")
        axb.set_ylabel(r"critical field $E_c$ [MV/m] (eqn A5)")
        axb.set_title(_param_note(ds, ("Y", "eta", "eps_p", "eps_m", "E"))
                      + ("\nA (eqn A4) at this E" if "A" in extra else ""), fontsize=8)
    else:
        # Not stored: eqn A5 (kernel.theory.critical_field, printed form) for each lattice's
        # r_p = (gamma V_p / eta)^(1/3) from the cube's fixed parameters.
        from kernel import theory

        eta = float(param(ds, "eta", _PAPER_DEFAULTS["eta"]))
        kw = {n: float(param(ds, n, _PAPER_DEFAULTS[n])) for n in ("eps_p", "eps_m", "Y")}
        lats = ["sc", "bcc", "fcc"]
        vals = [theory.critical_field(rp_reduced=(g * math.pi / 6 / eta) ** (1 / 3), **kw) / 1e6
                for g in (1, 2, 4)]
        bars = axb.bar([_style(l)["label"] for l in lats], vals,
                       color=[_style(l)["color"] for l in lats], alpha=0.7)
        for bar, v in zip(bars, vals):
            axb.annotate(f"{v:.3g}", (bar.get_x() + bar.get_width() / 2, v),
                         ha="center", va="bottom", fontsize=9)
        axb.set_ylabel(r"critical field $E_c$ [MV/m] (eqn A5, printed)")
        axb.set_title(_param_note(ds, ("Y", "eta", "eps_p", "eps_m")) + " (closed form)",
                      fontsize=8)
    _suptitle(fig, "Fig. 11: clamping stability function and critical field", fontsize=11)
    return fig


def fig5(ds):
    """Paper Fig. 5 (Appendix B protocol): P_z and P_xy vs time (top: red solid P_xy, blue
    dashed P_z) and strain vs time (bottom). Needs dim ``time`` [s] and ``P_z``, ``P_xy``
    [Pa], ``strain`` [1] along it (or ``*_t`` variants)."""
    if "time" not in ds.dims:
        raise ValueError("fig5 needs a cube with a `time` dim (trajectory scene)")
    notes = []

    def get(name):
        for n in (f"{name}_t", f"{name}_time", name):
            if n in ds and "time" in ds[n].dims:
                return np.asarray(_reduce_extra(ds[n], {"time"}, notes).values, float)
        return None

    t = np.asarray(ds["time"].values, float)
    scale, unit = (1e-6, "µs") if np.nanmax(np.abs(t)) >= 1e-6 else (1e-9, "ns")
    t = t / scale
    fig = Figure(figsize=(6.4, 6.4), layout="constrained")
    top, bot = fig.subplots(2, 1, sharex=True)
    pxy, pz, s = get("P_xy"), get("P_z"), get("strain")
    if pxy is not None:
        top.plot(t, pxy, color="red", ls="-", lw=1.2, label=r"$P_{xy}$")
    if pz is not None:
        top.plot(t, pz, color="blue", ls="--", lw=1.2, label=r"$P_z$")
    top.set_ylabel("pressure [Pa]")
    _sci_y(top)
    top.legend(fontsize=9)
    if s is not None:
        bot.plot(t, 100 * s, color="black", lw=1.2)
        if "strain" in ds and "time" not in ds["strain"].dims and ds["strain"].size:
            fin = float(np.ravel(ds["strain"].values)[0])
            if np.isfinite(fin):
                bot.axhline(100 * fin, color="0.5", ls=":", label=f"final {100 * fin:.3g} %")
                bot.legend(fontsize=9)
    bot.set_ylabel(r"strain $\Sigma_z$ [%]")
    _sci_y(bot)
    bot.set_xlabel(f"time [{unit}]")
    _suptitle(fig, "Fig. 5: pressures and strain during the Appendix B protocol\n"
                 f"lattice {param(ds, 'lattice', '?')}, "
                 f"{_param_note(ds)}{_title_note(notes)}", fontsize=10)
    return fig


def _positions(ds, which):
    names = {"start": ("positions_start", "positions_initial", "positions0", "sites"),
             "final": ("positions_final", "positions_end", "positions")}[which]
    for n in names:
        if n in ds and "atom" in ds[n].dims and "xyz" in ds[n].dims:
            da = _reduce_extra(ds[n], {"atom", "xyz"})
            da = da.isel(seed=0) if "seed" in da.dims else da
            return np.asarray(da.transpose("atom", "xyz").values, float)
    return None


def _box(ds, which, positions):
    names = {"start": ("box_start", "box_initial", "box0"),
             "final": ("box_final", "box_end", "box")}[which]
    for n in names:
        if n in ds and "xyz" in ds[n].dims:
            da = _reduce_extra(ds[n], {"xyz"})
            da = da.isel(seed=0) if "seed" in da.dims else da
            return np.asarray(da.values, float)
    return np.ptp(positions, axis=0) * (1 + 1 / max(2, round(len(positions) ** (1 / 3))))


def _bonds(ds, pos, box, n_neigh):
    if "bonds" in ds:
        b = np.asarray(ds["bonds"].values)
        b = b.reshape(-1, 2).astype(np.int64)
        return b[(b >= 0).all(axis=1)]
    # Reconstruct from nearest neighbours (periodic), the union of each bead's n_neigh closest.
    from scipy.spatial import cKDTree

    tree = cKDTree(np.mod(pos, box), boxsize=box)
    _, idx = tree.query(np.mod(pos, box), k=n_neigh + 1)
    pairs = {(min(i, j), max(i, j)) for i, row in enumerate(idx) for j in row[1:]}
    return np.asarray(sorted(pairs), dtype=np.int64).reshape(-1, 2)


def fig4(ds, *, max_beads=1200):
    """Paper Fig. 4: BCC start (left) and final (right) configurations in 3D: beads coloured
    by height z, springs as green lines (stored ``bonds`` or the 14 nearest neighbours), dipoles
    as pink arrows. Displacements from start to final are exaggerated by a stated factor when
    they are too small to see. Needs ``positions_start``/``positions_final`` (dims atom, xyz)
    [m]; uses ``box_start``/``box_final`` [m], ``mu``."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection  # noqa: F401 - registers 3d

    p0, p1 = _positions(ds, "start"), _positions(ds, "final")
    if p0 is None and p1 is None:
        raise ValueError("fig4 needs stored positions (dims atom, xyz): positions_start and "
                         "positions_final")
    if p0 is None:
        p0 = p1
    if p1 is None:
        p1 = p0
    box0, box1 = _box(ds, "start", p0), _box(ds, "final", p1)
    lat = str(param(ds, "lattice", "bcc"))
    n_neigh = {"fcc": 12}.get(lat, 14)
    bonds = _bonds(ds, p0, box0, n_neigh)
    # Unwrapped displacement (minimum image in the final box).
    d = p1 - p0
    d -= box1 * np.round(d / box1)
    spacing = (np.prod(box0) / len(p0)) ** (1 / 3)
    dmax = float(np.max(np.linalg.norm(d, axis=1))) if len(d) else 0.0
    factor = 1.0
    lbox = float(np.max(box0))
    if 0 < dmax < 0.05 * lbox:
        # The displacement is mostly the affine strain (dmax ~ |strain| L): scale it so the
        # box visibly deforms (~20 %), to a 1-2-5 number.
        raw = 0.2 * lbox / dmax
        exp = 10 ** math.floor(math.log10(raw))
        factor = max(m * exp for m in (1, 2, 5) if m * exp <= raw)
    p1s = p0 + factor * d
    mu = None
    if "mu" in ds:
        mu_da = ds["mu"]
        mu = np.asarray(_reduce_extra(mu_da, {"atom"}).values, float).ravel()
    sel = np.arange(len(p0))
    if len(p0) > max_beads:
        sel = np.random.default_rng(0).choice(len(p0), max_beads, replace=False)
    fig = Figure(figsize=(12, 6), layout="constrained")
    zmin, zmax = min(p0[:, 2].min(), p1s[:, 2].min()), max(p0[:, 2].max(), p1s[:, 2].max())
    titles = ["start", "final" + (f" (displacements exaggerated x{factor:g})"
                                  if factor != 1 else "")]
    for k, (p, title) in enumerate(zip((p0, p1s), titles)):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        scale = 1e6  # display in µm
        q = p * scale
        seg = q[bonds]
        # Draw only bonds that do not wrap through the periodic boundary.
        ok = np.linalg.norm(seg[:, 0] - seg[:, 1], axis=1) < 0.5 * np.min(box0) * scale
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        ax.add_collection3d(Line3DCollection(seg[ok], colors="green", linewidths=0.3,
                                             alpha=0.4))
        sc = ax.scatter(q[sel, 0], q[sel, 1], q[sel, 2], c=q[sel, 2], cmap="viridis",
                        vmin=zmin * scale, vmax=zmax * scale, s=14, depthshade=False)
        if mu is not None and mu.size in (1, len(p)):
            m = np.broadcast_to(mu, (len(p),))
            mref = np.max(np.abs(m)) or 1.0
            length = 0.4 * spacing * scale * m[sel] / mref
            ax.quiver(q[sel, 0], q[sel, 1], q[sel, 2], 0 * length, 0 * length, length,
                      color="#ff3fa4", linewidth=0.6, arrow_length_ratio=0.3)
        bx = box0 if k == 0 else box0 + factor * (box1 - box0)
        ax.set_box_aspect(tuple(bx / bx.max()), zoom=0.8)  # true proportions, room for labels
        ax.set_xlabel("x [µm]")
        ax.set_ylabel("y [µm]")
        ax.set_zlabel("z [µm]")
        ax.set_title(title, fontsize=10)
        if k == 1:
            fig.colorbar(sc, ax=ax, shrink=0.6, label="height z [µm]")
    strain = float(np.ravel(ds["strain"].values)[0]) if "strain" in ds else float("nan")
    _suptitle(fig, f"Fig. 4: {lat.upper()} bead-spring model, N = {len(p0)}, "
                 f"{_param_note(ds, ('E', 'Y', 'eta'))}; strain = {100 * strain:.3g} %"
                 "\nbeads coloured by height, springs green, dipoles pink", fontsize=10)
    return fig


def _first_var(ds, names):
    return next((n for n in names if n in ds), None)


def _combos(ds, dims):
    """Yield (selection, label) over the Cartesian product of ``dims``' coordinate values."""
    import itertools

    if not dims:
        yield {}, ""
        return
    for combo in itertools.product(*[ds[d].values for d in dims]):
        sel = dict(zip(dims, combo))
        yield sel, ", ".join(f"{k}={_short(v)}" for k, v in sel.items())


def fig_convergence(ds):
    """Convergence campaign: error against run time, log-log.

    Left: RMS force error [N] measured against the tight reference (``force_rms_error``, filled)
    and the Wang-Holm estimate (``force_rms_error_est``, open) against the time per force
    evaluation (``time_per_eval``, else ``wall_time``), along the ``accuracy`` axis (points
    labelled with the target), one series per combination of the other axes. Middle: energy
    error per particle [J] (``energy_error``). Right (only when the cube has ``strain``, i.e.
    a solver-settings sweep): |strain - strain of the longest run| against ``wall_time``."""
    tname = _first_var(ds, ("time_per_eval", "wall_time"))
    if tname is None:
        raise ValueError("convergence figure needs `time_per_eval` or `wall_time`")
    acc = "accuracy" if "accuracy" in ds.dims else None
    has_strain = "strain" in ds
    fig = Figure(figsize=(6.0 * (3 if has_strain else 2), 4.8), layout="constrained")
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
        for k, (sel, lab) in enumerate(_combos(ds, others)):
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
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, title="filled: measured, open: estimate"
                      if meas == "force_rms_error" else None, title_fontsize=7)
        ax.set_title(f"{what} vs cost (labels: target accuracy)", fontsize=10)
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
            labels = [", ".join(f"{d}={_short(s[d].values[i])}" for d, i in zip(dims, ix))
                      for ix in np.ndindex(*[s.sizes[d] for d in dims])] or [""]
            pos = ok & (dev > 0)
            ax.loglog(tv[pos], dev[pos], ls="none", marker="o", color="C0")
            for lab, tt, dd, pp in zip(labels, tv, dev, pos):
                if pp:
                    ax.annotate(lab, (tt, dd), textcoords="offset points", xytext=(4, 2),
                                fontsize=6)
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel(r"|strain - strain$_{ref}$| [1]")
        ax.set_title("solver settings (reference: the longest run)", fontsize=10)
    ref_acc = param(ds, "reference_accuracy")
    _suptitle(fig, "Convergence: error against run time"
                 + (f" (reference accuracy {float(ref_acc):.0e})" if ref_acc else "")
                 + f"\n{_param_note(ds)}", fontsize=10)
    return fig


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
        case = ", ".join(f"{d}={_short(ds[d].values[i])}" for d, i in sel.items()
                         if d in ds.coords and ds.sizes[d] > 1)
        status = str(st.isel(sel).values)
        strain = (f"{100 * float(ds['strain'].isel(sel).values):.3g}"
                  if "strain" in ds and ds["strain"].isel(sel).ndim == 0 else "")
        msg = str(ds["message"].isel(sel).values) if "message" in ds else ""
        if len(msg) > 75:
            # converged: the start says how; otherwise the end says what went wrong.
            msg = msg[:72] + "..." if status == "converged" else "..." + msg[-72:]
        rows.append([case or "(single case)", status, strain, msg])
    n = len(rows)
    fig = Figure(figsize=(13, 0.8 + 0.2 * (n + 1)), layout="constrained")
    ax = fig.subplots()
    ax.set_axis_off()
    table = ax.table(cellText=rows, colLabels=["case", "status", "strain [%]", "message"],
                     loc="upper center", cellLoc="left", colWidths=[0.38, 0.1, 0.1, 0.42])
    table.auto_set_font_size(False)
    table.set_fontsize(7)
    for i, row in enumerate(rows, start=1):
        table[i, 1].set_facecolor(STATUS_COLOURS.get(row[1], "white"))
    counts = {}
    for row in rows:
        counts[row[1]] = counts.get(row[1], 0) + 1
    _suptitle(fig, "Stability campaign: outcome per case  ("
                 + ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())) + ")",
                 fontsize=10)
    return fig


def _short(v):
    v = v.item() if hasattr(v, "item") else v
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def fig_generic(ds):
    """Fallback for campaigns without a paper figure: each of strain / U_el against the first
    numeric grid axis, one line per combination of the other axes (first values)."""
    var = _first_var(ds, ("strain", "U_el", "P_z"))
    if var is None:
        raise ValueError("cube has none of strain, U_el, P_z to plot")
    da = ds[var]
    numeric = [d for d in da.dims if d in ds.coords and np.issubdtype(ds[d].dtype, np.number)
               and d not in ("seed", "atom", "xyz")]
    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.subplots()
    scale, unit = (100, "%") if var == "strain" else (1, ds[var].attrs.get("units", ""))
    if not numeric:
        vals = np.ravel(da.values).astype(float) * scale
        ax.bar(range(len(vals)), vals)
        ax.set_xlabel("case")
    else:
        xdim = numeric[0]
        x = np.asarray(ds[xdim].values, float)
        xs, xunit = (1e-6, "MV/m") if xdim == "E" else (1, ds[xdim].attrs.get("units", ""))
        line_dims = [d for d in da.dims if d not in (xdim, "seed")]
        if line_dims and da.sizes[line_dims[0]] > 1:
            for v in ds[line_dims[0]].values:
                sub = _reduce_extra(da.sel({line_dims[0]: v}), {xdim})
                m, e = seed_mean(sub)
                st = ({k: w for k, w in _style(v).items() if k != "markersize"}
                      if line_dims[0] == "lattice" else {"label": f"{line_dims[0]}={_short(v)}"})
                st.setdefault("marker", "o")
                ax.plot(x * xs, scale * np.asarray(m.values, float), **st)
            ax.legend(fontsize=8)
        else:
            m, e = seed_mean(_reduce_extra(da, {xdim}))
            ax.plot(x * xs, scale * np.asarray(m.values, float), marker="o")
        ax.set_xlabel(f"{xdim} [{xunit}]" if xunit else xdim)
    ax.set_ylabel(f"{var} [{unit}]" if unit else var)
    _sci_y(ax)
    _suptitle(fig, f"{ds.attrs.get('name', '')} {ds.attrs.get('description', '')}".strip()
                 or var, fontsize=10)
    return fig


FIGURES = {
    "fig4": fig4,
    "fig5": fig5,
    "fig6": fig6,
    "fig7": fig7,
    "fig8": fig8,
    "fig9": fig9,
    "fig10": fig10,
    "fig11": fig11,
    "paper-scale": fig_paper_scale,
    "convergence": fig_convergence,
    "stability": fig_stability,
}
"""Figure name -> function; the name is also the campaign (and cube) name."""


def figure_function(name):
    """The figure function for cube ``name``: exact match, a known name followed by ``-`` or
    ``_`` (``fig6-soft`` uses fig6), or the generic fallback."""
    if name in FIGURES:
        return FIGURES[name]
    for key in sorted(FIGURES, key=len, reverse=True):
        if name.startswith(key + "-") or name.startswith(key + "_"):
            return FIGURES[key]
    return fig_generic


def clean_name(name):
    """A figure or cube name from a name, a path or a campaign file name."""
    name = Path(str(name)).name
    for suf in (".nc", ".yaml", ".yml"):
        if name.endswith(suf):
            name = name[: -len(suf)]
    return name


def make_figure(name, results_dir="results", *, formats=("png", "pdf"), dpi=150):
    """Make the figure of campaign ``name`` from ``results_dir/<name>.nc`` only.

    Writes ``results_dir/figures/<name>.<fmt>`` for each format and returns the written paths.
    ``name="all"`` makes every known figure whose cube exists (and any other cube in
    ``results_dir`` with the generic layout), prints which were skipped, and returns all
    written paths.

    Raises
    ------
    StoreMissing (a FileNotFoundError) when the cube does not exist, with the command that
    creates it.
    """
    results_dir = Path(results_dir)
    name = clean_name(name)
    if name == "all":
        written, skipped = [], []
        names = list(FIGURES)
        names += sorted(p.stem for p in results_dir.glob("*.nc") if p.stem not in FIGURES)
        for n in names:
            try:
                written += make_figure(n, results_dir, formats=formats, dpi=dpi)
            except StoreMissing:
                skipped.append(n)
        if skipped:
            print(f"skipped (no stored results): {', '.join(skipped)}", file=sys.stderr)
        return written
    path = results_dir / f"{name}.nc"
    if not path.exists():
        raise StoreMissing(
            f"no stored results for {name}: run `python -m pipeline campaign {name}.yaml` "
            f"first (looked for {path})")
    with xr.open_dataset(path) as ds:
        ds.load()
    fig = figure_function(name)(ds)
    out_dir = results_dir / "figures"
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt in formats:
        out = out_dir / f"{name}.{fmt}"
        fig.savefig(out, dpi=dpi)
        written.append(out)
    return written
