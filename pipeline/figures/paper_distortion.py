"""The paper's Figs. 9-11 (energy and strain against the initial distortion ell, the clamping
function psi and E_c) from stored cubes; energies in J per particle or in the paper's rescaled
units 4 pi eps0 eps_m sigma U / e^2 (Fig. 9 text)."""
from __future__ import annotations

import math

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from kernel.constants import GAMMA

from pipeline.figures.finish import axes_legend
from pipeline.figures.style import (DOUBLE, SINGLE, boundary_notes, caption, figure_legend,
                                    panel_title, styled)
from pipeline.analysis.cubes import (locate_extrema, param, param_or_default, seed_mean,
                                     zero_crossings)
from pipeline.figures.tools import (add_mark_legend, cut_note, energy_rescale,
                                    lat_sel, lattice_style, lattices, panel_values, param_note,
                                    plot_series, psi_eqn_a3, reduce_extra, sci_y, small_text,
                                    strain_pct)
from pipeline.figures.paper_common import boundaries, seeds_differ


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


def _extrema(ds, x, y, lat, b):
    stored = _stored_extrema(ds, lat, b)
    if stored:
        return stored
    if lat == "random":
        return {}  # seed noise, not structure: no extrema for the random composite
    mx, mn = locate_extrema(x, y)
    out = {}
    if len(mx):
        out["ell_max"] = mx[0, 0]
    if len(mn):
        out["ell_min"] = mn[0, 0]
    return out


@styled
def fig9(ds):
    """Paper Fig. 9: electrostatic energy per particle vs ell for SC, BCC, FCC, random; one
    panel per ``boundary``. Left axis in the paper's rescaled units 4 pi eps0 eps_m sigma U/e^2,
    right axis (last panel) in J per particle. Extrema: stored ``ell_max``/``ell_min`` if
    present, otherwise located here with ``locate_extrema`` (marked, and listed under each
    panel). Needs ``U_el`` [J per particle] with dims (lattice, [boundary], ell, [seed])."""
    if "U_el" not in ds:
        raise ValueError("cube has no `U_el` variable")
    k = energy_rescale(ds)
    panels = panel_values(ds, "boundary")
    n = len(panels)
    fig = Figure(figsize=(SINGLE if n == 1 else DOUBLE, 3.4), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    notes = []
    x = np.asarray(ds["ell"].values, float)
    for j, (ax, b) in enumerate(zip(axes, panels)):
        bsel = {"boundary": b} if b is not None else {}
        found = []
        for lat in lattices(ds):
            u = reduce_extra(ds["U_el"].sel({**bsel, **lat_sel(ds, lat)}), {"ell"}, notes)
            if "status" in ds:
                st = reduce_extra(ds["status"].sel({**bsel, **lat_sel(ds, lat)}), {"ell"}, None)
                u = u.where(xr.DataArray(np.asarray(st.values).astype(str) == "converged",
                                         dims=st.dims))
            m, err = seed_mean(u)
            y = k * np.asarray(m.values, float)
            st = lattice_style(lat)
            lab = st.pop("label")
            if seeds_differ(ds, lat):
                n_min = int(u.count("seed").min())
                lab += f" (mean of {n_min} seeds, band: standard error)"
            st.pop("markersize", None)
            ax.plot(x, y, ms=2.5, lw=1.0, label=lab, **st)
            if err is not None and "seed" in u.dims:
                e = k * np.asarray(err.values, float)
                ax.fill_between(x, y - e, y + e, color=st["color"], alpha=0.2, lw=0)
            exts = _extrema(ds, x, y, lat, b)
            for kk, v in exts.items():
                ax.plot([v], [np.interp(v, x, y)], ls="none",
                        marker="v" if kk == "ell_max" else "^", ms=7, mfc="none",
                        mec=st["color"], mew=1.0)
            if exts:
                found.append(f"{lab}: " + ", ".join(f"{v:.3f}" for v in exts.values()))
        ax.axvline(1.0, color="0.7", lw=0.5, ls=":")
        ax.set_xlabel(r"distortion ratio $\ell = c/a$")
        if j == 0:
            ax.set_ylabel(r"$U_{el}\,4\pi\varepsilon_0\varepsilon_m\sigma/e^2$ per particle")
        sci_y(ax)
        if j == n - 1:
            zj = 1e21 / k  # rescaled units -> 1e-21 J
            sec = ax.secondary_yaxis("right", functions=(lambda v: v * zj, lambda v: v / zj))
            sec.set_ylabel(r"$U_{el}$ [$10^{-21}$ J per particle]")
        panel_title(ax, j if n > 1 else None,
                    f"boundary: {b if b is not None else param(ds, 'boundary', '?')}")
        if found:
            small_text(ax, 0.98, 0.02, r"extrema $\ell$:" + "\n" + "\n".join(found),
                       ha="right", va="bottom")
    figure_legend(fig, axes, title=r"open $\triangledown$: $\ell_{max}$, "
                                   r"open $\triangle$: $\ell_{min}$")
    caption(fig, "Fig. 9: electrostatic energy per particle vs initial distortion",
            param_note(ds, ("eta", "eps_p", "eps_m", "sigma", "E", "N", "boundary")),
            boundary_notes(boundaries(ds)), cut_note(notes))
    return fig


def _pd_curve(ds, sel, notes):
    """Polarisation-driven strain for fig10, in % of strain.

    Stored ``strain_pd`` [1] when present; otherwise eqn 55 in linear-response strain units
    (``kernel.theory.polarization_driven_strain``: -(3/2) ell rho dU/dell / Y) from a stored
    energy per particle (``U_el_start``, else ``U_el``) differentiated along ell, with
    rho = eta / V_p and Y = stored ``Y_MD`` (else the matrix Y). Returns (values %, source)."""
    if "strain_pd" in ds:
        da = reduce_extra(ds["strain_pd"].sel(sel), {"ell"}, notes)
        m, _ = seed_mean(da)
        return 100 * np.asarray(m.values, float), "stored"
    for name in ("U_el_start", "U_el0", "U_el_initial", "U_el"):
        if name not in ds:
            continue
        m, _ = seed_mean(reduce_extra(ds[name].sel(sel), {"ell"}, notes))
        u = np.asarray(m.values, float)
        x = np.asarray(ds["ell"].values, float)
        ok = np.isfinite(u)
        if ok.sum() < 3:
            return None
        dudl = np.full_like(u, np.nan)
        dudl[ok] = np.gradient(u[ok], x[ok])
        if "Y_MD" in ds:
            ym, _ = seed_mean(reduce_extra(ds["Y_MD"].sel(sel), {"ell"}, None))
            Y = np.asarray(ym.values, float)
            Y = np.where(np.isfinite(Y) & (Y > 0), Y, float(param(ds, "Y", 1e5)))
        else:
            Y = float(param_or_default(ds, "Y"))
        eta = float(sel.get("eta", param_or_default(ds, "eta")))
        sigma = float(param_or_default(ds, "sigma"))
        rho = eta / (math.pi * sigma**3 / 6)
        from kernel import theory

        pd = theory.polarization_driven_strain(ell=x, dU_dell=dudl, rho=rho, Y=Y)
        return 100 * np.asarray(pd, float), "from the stored " + (
            "$U_{el}$" if name == "U_el" else rf"$U_{{el}}$ of the start ({name})")
    return None


@styled
def fig10(ds):
    """Paper Fig. 10: strain vs ell, columns BCC, FCC, SC and one row per ``boundary`` (panels
    lettered (a), (b), ... row by row), with the polarisation-driven strain Sigma_PD of eqn 55
    (stored ``strain_pd``, or from a stored energy). Elongation windows (strain > 0) shaded,
    zero crossings (``zero_crossings``) marked and listed in the panel's corner. Needs
    ``strain`` with dims (lattice, [boundary], ell)."""
    if "strain" not in ds:
        raise ValueError("cube has no `strain` variable")
    lats = lattices(ds)
    order = [lt for lt in ("bcc", "fcc", "sc") if lt in lats] + \
            [lt for lt in lats if lt not in ("bcc", "fcc", "sc")]
    rows = panel_values(ds, "boundary")
    fig = Figure(figsize=(DOUBLE if len(order) > 1 else SINGLE, 0.6 + 2.0 * len(rows)),
                 layout="constrained")
    axes = fig.subplots(len(rows), len(order), squeeze=False, sharex=True)
    notes, legend_kinds = [], set()
    x = np.asarray(ds["ell"].values, float)
    for r, b in enumerate(rows):
        bsel = {"boundary": b} if b is not None else {}
        for c, lat in enumerate(order):
            ax = axes[r, c]
            sel = {**bsel, **lat_sel(ds, lat)}
            y, err, marks = strain_pct(ds, sel, {"ell"}, notes)
            st = lattice_style(lat)
            name = st.pop("label")
            st["markersize"] = 2.5
            kinds = plot_series(ax, x, y, err, marks, st)
            zc = zero_crossings(x, y)
            # Shade the elongation windows: intervals between crossings where strain > 0.
            edges = np.concatenate([[x[0]], zc, [x[-1]]])
            for lo, hi in zip(edges[:-1], edges[1:]):
                if np.interp(0.5 * (lo + hi), x, np.nan_to_num(y)) > 0:
                    ax.axvspan(lo, hi, color=st["color"], alpha=0.08, lw=0)
            if len(zc):
                ax.plot(zc, np.zeros_like(zc), ls="none", marker="o", mfc="white",
                        mec=st["color"], ms=4, zorder=6)
                legend_kinds.add("crossings")
                # the crossings as one list in a corner: labels at the points overlapped
                small_text(ax, 0.98, 0.03, r"$\Sigma_z = 0$ at $\ell$ = "
                           + ", ".join(f"{z:.3f}" for z in zc), ha="right", va="bottom",
                           color=st["color"],
                           bbox=dict(fc="white", ec="none", alpha=0.8, pad=0.5))
            pd = _pd_curve(ds, sel, notes)
            if pd is not None:
                ax.plot(x, pd[0], color=st["color"], lw=1.6, alpha=0.45)
                legend_kinds.add(r"$\Sigma_{PD}$, eqn 55 (" + pd[1] + ")")
            ax.axhline(0, color="0.6", lw=0.5)
            legend_kinds |= kinds
            if r == len(rows) - 1:
                ax.set_xlabel(r"$\ell = c/a$")
            if c == 0:
                ax.set_ylabel(r"strain $\Sigma_z$ [%]")
            sci_y(ax)
            panel_title(ax, r * len(order) + c, f"{name}" + (f", {b}" if b is not None else ""))
    _fig10_legend(fig, axes[0, 0], legend_kinds)
    rows_note = "; rows: boundary conventions" if len(rows) > 1 else ""
    caption(fig, "Fig. 10: strain vs initial distortion, elongation windows shaded; columns: "
            f"lattices{rows_note}", param_note(ds), boundary_notes(boundaries(ds)),
            cut_note(notes))
    return fig


def _fig10_legend(fig, ax, kinds):
    """One legend for every panel of fig10, in grey: the colours are the lattices, which the
    panel titles name."""
    grey = "0.35"
    ax.plot([], [], color=grey, marker="o", ms=2.5, lw=1.0, label=r"simulation $\Sigma_z$")
    for kind in sorted(k for k in kinds if k.startswith("$")):
        ax.plot([], [], color=grey, lw=1.6, alpha=0.45, label=kind)
    if "crossings" in kinds:
        ax.plot([], [], ls="none", marker="o", mfc="white", mec=grey, ms=4,
                label=r"zero crossings ($\Sigma_z = 0$)")
    add_mark_legend(ax, kinds)
    figure_legend(fig, [ax])


@styled
def fig11(ds):
    """Paper Fig. 11: (a) psi(r) of eqn A3 for A = 0.015 ... 0.15 at r_p = 4 sigma with the
    psi = 1 line and its crossings (filled: right-hand, open: left-hand), (b) E_c of eqn A5
    per lattice. Uses stored ``psi`` (dims A, r) and ``E_c`` (dim lattice) when present;
    otherwise psi from the closed form eqn A3 and E_c from eqn A5. Closed forms: no boundary
    convention enters."""
    fig = Figure(figsize=(DOUBLE, 2.7), layout="constrained")
    ax, axb = fig.subplots(1, 2, width_ratios=[1.6, 1])
    rp = float(param(ds, "rp_over_sigma", 4.0))
    a_dim = next((d for d in ("A", "prefactor_A") if d in ds.dims), None)
    r_dim = next((d for d in ("r", "r_over_sigma", "separation") if d in ds.dims), None)
    if "psi" in ds and a_dim and r_dim:
        r = np.asarray(ds[r_dim].values, float)
        if ds[r_dim].attrs.get("units") == "m":
            r = r / float(param_or_default(ds, "sigma"))
        curves = [(A, np.asarray(reduce_extra(ds["psi"].sel({a_dim: A}), {r_dim}).values,
                                 float)) for A in ds[a_dim].values]
        src = "the stored values"
    else:
        r = np.linspace(1.0, rp, 400)
        curves = [(A, psi_eqn_a3(r, A=A, rp_over_sigma=rp))
                  for A in (0.015, 0.028, 0.06, 0.11, 0.15)]
        src = "eqn A3"
    styles = [dict(color="blue", ls="-.", lw=0.8), dict(color="orange", ls="--", lw=1.0),
              dict(color="green", ls=":", lw=1.3), dict(color="red", ls="-", lw=1.0),
              dict(color="black", ls="-", lw=1.6)]
    for k, (A, p) in enumerate(curves):
        s = styles[k % len(styles)]
        ax.plot(r, p, label=f"$A$ = {float(A):g}", **s)
        zc = zero_crossings(r, p - 1.0)
        for j, z in enumerate(zc):
            right = j == len(zc) - 1
            ax.plot([z], [1.0], marker="o", ms=4, color=s["color"],
                    mfc=s["color"] if right else "white", zorder=6)
    ax.axhline(1.0, color="0.3", lw=0.8, label=r"$\psi = 1$")
    ax.set_xlim(1.0, rp)
    ax.set_xlabel(r"separation $r/\sigma$")
    ax.set_ylabel(r"stability function $\psi(r)$")
    top = max(float(np.nanmax(pv)) for _, pv in curves) if curves else 1.0
    ax.set_ylim(top=1.6 * top)  # room for the legend above the curves
    axes_legend(ax, loc="upper center", ncols=3, title="filled: right crossing, open: left")
    panel_title(ax, 0, rf"$\psi(r)$ at $r_p = {rp:g}\,\sigma$")
    if "E_c" in ds:
        ec = ds["E_c"]
        if "lattice" in ec.dims:
            lats = lattices(ds)
            vals = [float(reduce_extra(ec.sel(lattice=lt), set()).values) / 1e6 for lt in lats]
        else:
            lats, vals = [str(param(ds, "lattice", "?"))], [float(ec.values.ravel()[0]) / 1e6]
        src_b = "as stored"
    else:
        from kernel import theory

        eta = float(param_or_default(ds, "eta"))
        kw = {n: float(param_or_default(ds, n)) for n in ("eps_p", "eps_m", "Y")}
        lats = list(GAMMA)
        vals = [theory.critical_field(rp_reduced=(g * math.pi / 6 / eta) ** (1 / 3), **kw) / 1e6
                for g in (1, 2, 4)]
        src_b = "from the closed form"
    bars = axb.bar([lattice_style(lt)["label"] for lt in lats], vals,
                   color=[lattice_style(lt)["color"] for lt in lats], alpha=0.7)
    for bar, v in zip(bars, vals):
        axb.annotate(f"{v:.0f}", (bar.get_x() + bar.get_width() / 2, v), ha="center",
                     va="bottom", fontsize=7)
    axb.set_ylabel(r"critical field $E_c$ [MV/m]")
    axb.margins(y=0.15)
    panel_title(axb, 1, "$E_c$, eqn A5 as printed")
    caption(fig, "Fig. 11: clamping stability function and critical field",
            param_note(ds, ("Y", "eta", "eps_p", "eps_m")),
            rf"(a) $\psi$ from {src}, (b) $E_c$ {src_b}; the closed forms need no boundary "
            "convention")
    return fig
