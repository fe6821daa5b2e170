"""The coupling figure (campaign coupling, issue 17 item 6): the strain against the dipolar
coupling g = rho^2 mu^2 / (4 pi eps0 eps_m Y) for every matrix modulus Y of the cube, on the same
structures.

Why g: dipolar forces scale as mu^2 / (eps0 eps_m sigma^4), proportional to E^2, and spring forces
as chi sigma, proportional to Y; the repulsive core's force scale F_c is the larger of twice the
head-to-tail contact force and chi sigma (kernel.forcefield.build_model), so it scales with them.
At a given structure every force of the temperature-zero quasi-static balance is g times a
function of the positions in units of sigma, and so is every solver criterion (f_tol from the
strain tolerance chi l and from the relative Ewald error): the strain is a function of g alone,
contacts included. What breaks this is outside the T = 0 model: kT against the elastic and
dipolar energies in md, and the md protocol's fixed times against the elastic period
(docs/strong-regime.md).

Panels: (a) the strain per unit coupling Sigma_z / g (flat where the response is linear, so the
weak regime's collapse is visible over decades of g), (b) the strain in %. Each (lattice, Y) is one
series; the contact-free and the contact means are apart (filled and open symbols), tasks without
an equilibrium in no mean (counted in the caption); a triangle on the top edge marks the
coupling of the first contact.
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory

from kernel.constants import EQUILIBRIUM_STATUSES
from pipeline.analysis.cubes import param, param_or_default
from pipeline.figures.strong import equilibrium_mean, status_counts
from pipeline.figures.paper_common import boundaries
from pipeline.figures.style import (DOUBLE, boundary_notes, caption, figure_legend, panel_title,
                                    sci_text, styled)
from pipeline.figures.symbols import value_text
from pipeline.figures.tools import MARKERSIZE, lattice_style, param_note, reduce_extra

__all__ = ["fig_coupling", "coupling_axis", "first_contact_coupling"]

Y_LINES = ("--", "-", ":", "-.")
"""Line style per modulus, softest first."""
PRINTED = (1e5, 250e6)
"""The paper's printed Fig. 6 modulus [Pa] and its largest field [V/m]."""


def coupling_axis(ds) -> xr.DataArray:
    """g [1] on the cube's (Y, E) grid (the dims of the two it has): the stored ``coupling``
    (every task of a grid point has the same g; NaN tasks skipped), else
    ``kernel.theory.dipolar_coupling`` of the fixed parameters."""
    dims = [d for d in ("Y", "E") if d in ds.dims]
    if "coupling" in ds:
        g = ds["coupling"].astype(float)
        return g.max([d for d in g.dims if d not in dims], skipna=True)
    from kernel import theory
    kw = {n: float(param_or_default(ds, n)) for n in ("eta", "eps_p", "eps_m", "sigma")}
    Y = ds["Y"] if "Y" in ds.dims else float(param_or_default(ds, "Y"))
    E = ds["E"].astype(float)
    return xr.apply_ufunc(lambda e, y: theory.dipolar_coupling(E=e, Y=y, **kw),
                          E, Y, vectorize=True)


def first_contact_coupling(ds, sel, g) -> tuple[float, str]:
    """(g of the first contact, how it was found) of the series ``sel``, over its equilibrium
    tasks: from the smallest stored E_first_contact, g(E) (E_fc / E)^2 (g is proportional to
    E^2), else the smallest g at which an equilibrium holds pairs at the core; (nan, "") with no
    contact."""
    ok = True
    if "status" in ds:
        ok = ds["status"].sel(sel).astype(str).isin(list(EQUILIBRIUM_STATUSES))
    for var, how in (("E_first_contact", "E_first_contact"), ("n_contacts", "n_contacts")):
        if var not in ds:
            continue
        v = ds[var].sel(sel).astype(float).where(ok)
        gg = g.sel({k: x for k, x in sel.items() if k in g.dims}).broadcast_like(v)
        if var == "E_first_contact":
            val = (gg * (v / v["E"]) ** 2).where(v["E"] > 0)
        else:
            val = gg.where(v > 0)
        if np.isfinite(val.values).any():
            return float(val.min(skipna=True)), how
    return float("nan"), ""


def _series(ds, sel, status):
    keep = {"E"}
    s = 100 * reduce_extra(ds["strain"].sel(sel), keep, None).astype(float)
    e = (100 * reduce_extra(ds["strain_err"].sel(sel), keep, None).astype(float)
         if "strain_err" in ds else None)
    st = (np.asarray(reduce_extra(ds["status"].sel(sel), keep, None).values).astype(str)
          if "status" in ds else None)
    keys = None
    if "task_key" in ds and "seed" in s.dims:
        keys = reduce_extra(ds["task_key"].sel(sel), keep, None).transpose(*s.dims).values
    return equilibrium_mean(s, st, (status,), keys=keys, err=e)


def _lattices(ds):
    if "lattice" in ds.dims:
        return [str(v) for v in ds["lattice"].values]
    return [str(param(ds, "lattice", "random"))]


def _draw(axes, ds, g, lat, y_mod, ls):
    """One (lattice, Y) series on both panels; returns the first-contact g and the marks."""
    sel = {**({"lattice": lat} if "lattice" in ds.dims else {}),
           **({"Y": y_mod} if y_mod is not None else {})}
    gx = np.asarray(g.sel({k: v for k, v in sel.items() if k in g.dims}).values, float)
    st = lattice_style(lat)
    ms = st.pop("markersize", MARKERSIZE)
    st.pop("label")
    order = np.argsort(gx)
    kinds = set()
    for status, open_ in (("converged", False), ("contact", True)):
        y, e, n = _series(ds, sel, status)
        ok = (n > 0) & (gx > 0) & np.isfinite(y)
        if not ok.any():
            continue
        o = order[ok[order]]
        kw = dict(mfc="white", mew=1.0) if open_ else {}
        with np.errstate(divide="ignore", invalid="ignore"):
            per_g = y[o] / 100 / gx[o]
            per_g_err = e[o] / 100 / gx[o]
        axes[0].errorbar(gx[o], per_g, yerr=per_g_err, ls=ls, lw=0.9 - 0.2 * open_,
                         ms=ms + open_, **kw, **st)
        axes[1].errorbar(gx[o], y[o], yerr=e[o], ls=ls, lw=0.9 - 0.2 * open_, ms=ms + open_,
                         **kw, **st)
        kinds.add(status)
    gfc, how = first_contact_coupling(ds, sel, g)
    if np.isfinite(gfc):
        for ax in axes:
            tr = blended_transform_factory(ax.transData, ax.transAxes)
            ax.plot([gfc], [0.97], transform=tr, ls="none", marker="v", ms=5, color=st["color"],
                    mfc="white" if ls != "-" else st["color"], mew=1.0, clip_on=False,
                    gid=f"first-contact {lat} {y_mod}")
    return gfc, how, kinds


def _moduli(ds):
    return sorted(float(v) for v in ds["Y"].values) if "Y" in ds.dims else [None]


@styled
def fig_coupling(ds):
    """Strain against the coupling g, one series per (lattice, Y) (module docstring). Needs
    ``strain`` along ``E`` (dims [lattice], [Y], E, [seed]); uses ``coupling``,
    ``strain_err``, ``status``, ``n_contacts``, ``E_first_contact``, ``task_key``."""
    if "strain" not in ds or "E" not in ds.dims:
        raise ValueError("cube has no `strain` along a grid axis `E`")
    g = coupling_axis(ds)
    fig = Figure(figsize=(DOUBLE, 3.4), layout="constrained")
    axes = fig.subplots(1, 2, sharex=True)
    moduli = _moduli(ds)
    onsets, kinds = [], set()
    for lat in _lattices(ds):
        for k, y_mod in enumerate(moduli):
            gfc, how, kd = _draw(axes, ds, g, lat, y_mod, Y_LINES[k % len(Y_LINES)])
            kinds |= kd
            if np.isfinite(gfc):
                onsets.append((lat, y_mod, gfc, how))
        st = lattice_style(lat)
        axes[0].plot([], [], color=st["color"], marker=st["marker"], ls="none",
                     ms=MARKERSIZE, label=st["label"])
    for k, y_mod in enumerate(moduli):
        ytext = value_text("Y", y_mod if y_mod is not None else param(ds, "Y", 1e5))
        axes[0].plot([], [], color="0.2", ls=Y_LINES[k % len(Y_LINES)], label=ytext)
    if "contact" in kinds:
        axes[0].plot([], [], ls="none", marker="o", mfc="white", mec="0.2", ms=MARKERSIZE + 1,
                     label="pairs in contact")
    if onsets:
        axes[0].plot([], [], ls="none", marker="v", color="0.2", ms=5, label="first contact")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel(r"coupling $g = \rho^2\mu^2/(4\pi\varepsilon_0\varepsilon_m Y)$")
        ax.axhline(0, color="0.6", lw=0.5)
    axes[0].set_ylabel(r"strain per coupling $\Sigma_z/g$")
    axes[1].set_ylabel(r"strain $\Sigma_z$ [%]")
    panel_title(axes[0], 0, "strain per unit coupling")
    panel_title(axes[1], 1, "strain")
    figure_legend(fig, [axes[0]], ncols=4)
    caption(fig, "Strain against the dipolar coupling g at each matrix modulus "
            "(same structures)", param_note(ds, ("eta", "eps_p", "eps_m", "N", "boundary",
                                                 "method")),
            _printed_note(ds, g), _onset_note(onsets), _status_note(ds, moduli),
            boundary_notes(boundaries(ds)),
            "filled symbols: mean over contact-free (converged) equilibria; open: mean over "
            "contact equilibria (never one mean); error bars: standard error over seeds "
            "combined with the per-task strain error; E = 0 (g = 0) is off the log axis",
            "at temperature zero the quasi-static balance depends on E and Y only through g, "
            "contacts included (the core's force scale follows the dipolar and spring "
            "forces): the moduli must coincide at equal g; thermal energy (md) and the md "
            "protocol's fixed times are what break it (docs/strong-regime.md)")
    return fig


def _printed_note(ds, g) -> str:
    from kernel import theory
    kw = {n: float(param_or_default(ds, n)) for n in ("eta", "eps_p", "eps_m", "sigma")}
    gp = theory.dipolar_coupling(E=PRINTED[1], Y=PRINTED[0], **kw)
    top = float(np.nanmax(g.values)) if np.isfinite(g.values).any() else float("nan")
    return (f"the paper's printed Fig. 6 parameters ($Y$ = 0.1 MPa, 250 MV/m) give "
            f"$g$ = {sci_text(gp)}; the largest $g$ drawn is {sci_text(top)}")


def _onset_note(onsets) -> str:
    if not onsets:
        return "no task holds pairs at the core"
    parts = [f"{lattice_style(lat)['label']} at {value_text('Y', y) if y else ''}: "
             f"{sci_text(gfc)}" for lat, y, gfc, _ in onsets]
    how = sorted({h for *_, h in onsets})
    return ("first contact (triangles, from " + " and ".join(how) + "): $g$ = "
            + "; ".join(parts))


def _status_note(ds, moduli) -> str:
    parts = []
    for lat in _lattices(ds):
        for y_mod in moduli:
            sel = {**({"lattice": lat} if "lattice" in ds.dims else {}),
                   **({"Y": y_mod} if y_mod is not None else {})}
            c = status_counts(ds, sel)
            if c:
                parts.append(f"{lattice_style(lat)['label']}"
                             + (f" at {value_text('Y', y_mod)}" if y_mod else "") + ": "
                             + ", ".join(f"{n} {s}" for s, n in c.items()))
    if not parts:
        return "every task has an equilibrium"
    return "tasks without an equilibrium (in no mean): " + "; ".join(parts)
