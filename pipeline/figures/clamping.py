"""The clamping figure (campaign clamping): the field of the first contact of random composites
against N, and the fraction of seeds with a contact against E, with eqn A5's E_c.

Numbers from :mod:`pipeline.analysis.clamping`; display units MV/m.
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from pipeline.analysis.clamping import contact_fraction, critical_fields, first_contact_by_size
from pipeline.figures.finish import axes_legend
from pipeline.figures.style import DOUBLE, caption, panel_title, styled
from pipeline.figures.tools import param_note, small_text

__all__ = ["fig_clamping"]

COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d")
PAPER_FIELD = 250e6
"""The largest field of the paper's Figs. 6 and 8 [V/m]."""


@styled
def fig_clamping(ds):
    """(a) E_first_contact against N over seeds: mean with its standard error, median with the
    68 % range of the order statistics, min-max; (b) the fraction of seeds whose first contact
    lies below E, with Wilson 68 % intervals; eqn A5's E_c (as printed, and as eqn A4 gives it)
    and the paper's 250 MV/m in both. Needs ``E_first_contact`` with dims (N, seed)."""
    stats = first_contact_by_size(ds)
    ec = critical_fields(ds)
    sizes = [n for n in stats if n != "E"]
    E_task = stats["E"]
    fig = Figure(figsize=(DOUBLE, 3.2), layout="constrained")
    ax, axf = fig.subplots(1, 2)
    x = np.array(sizes, float)
    rows = [stats[n] for n in sizes]
    has = np.array([r["n_values"] > 0 for r in rows])
    get = lambda key: np.array([r.get(key, np.nan) for r in rows], float) / 1e6  # noqa: E731
    mean, sem, med = get("mean"), get("sem"), get("median")
    ax.vlines(x[has], get("min")[has], get("max")[has], color="0.6", lw=0.8,
              label="min-max over seeds")
    ax.errorbar(x[has], mean[has], yerr=sem[has], ls="-", marker="o", ms=4, color="black",
                capsize=2, label="mean, standard error")
    lo, hi = get("median_lo"), get("median_hi")
    ax.errorbar(x[has] * 1.06, med[has], yerr=[med[has] - lo[has], hi[has] - med[has]],
                ls="none", marker="s", ms=3.5, mfc="white", color="C0", capsize=2,
                label="median, 68 % range")
    for key, ls, what in (("printed", "--", "eqn A5 as printed"), ("A4", ":", "eqn A5 from A4")):
        ax.axhline(ec[key] / 1e6, color="green", ls=ls, lw=1.0,
                   label=f"$E_c$, {what}: {ec[key] / 1e6:.0f} MV/m")
    ax.axhline(PAPER_FIELD / 1e6, color="0.3", ls="-.", lw=0.8, label="the paper's 250 MV/m")
    ax.set_xscale("log")
    ax.set_xticks(x, [f"{n}" for n in sizes])
    ax.minorticks_off()
    ax.set_xlabel("$N$ (random composite)")
    ax.set_ylabel(r"$E_{first\ contact}$ [MV/m]")
    axes_legend(ax, loc="upper right")
    counts = ", ".join(f"{n}: {r['n_values']}" + (f" (+{r['n_censored']} above "
                                                    f"{E_task / 1e6:g} MV/m)"
                                                    if r["n_censored"] else "")
                       for n, r in zip(sizes, rows))
    small_text(ax, 0.02, 0.02, f"seeds with a first contact: {counts}", ha="left",
               va="bottom")
    panel_title(ax, 0, r"field of the first contact vs $N$")
    fields = np.linspace(0.0, E_task if np.isfinite(E_task) else 500e6, 241)
    frac = contact_fraction(ds, fields)
    for k, n in enumerate(sizes):
        f = frac[n]
        c = COLOURS[k % len(COLOURS)]
        axf.plot(fields / 1e6, f["fraction"], color=c, lw=1.0, drawstyle="steps-post",
                 label=f"$N$ = {n} ({f['n']} seeds)")
        axf.fill_between(fields / 1e6, f["lo"], f["hi"], color=c, alpha=0.15, lw=0,
                         step="post")
    for key, ls in (("printed", "--"), ("A4", ":")):
        axf.axvline(ec[key] / 1e6, color="green", ls=ls, lw=1.0)
    axf.axvline(PAPER_FIELD / 1e6, color="0.3", ls="-.", lw=0.8)
    axf.set_ylim(-0.02, 1.02)
    axf.set_xlabel("$E$ [MV/m]")
    axf.set_ylabel(r"fraction of seeds with $E_{first\ contact} < E$")
    axes_legend(axf, loc="lower right", title="band: Wilson 68 % interval",
               frameon=True, framealpha=0.9, edgecolor="none")
    panel_title(axf, 1, "seeds with pairs in contact vs field")
    caption(fig, "Clamping of random composites: first contact in the start box "
            "(bisection to 1 % in E)",
            param_note(ds, ("Y", "eta", "eps_p", "eps_m", "boundary"))
            + f"; random $r_p^*$ = {ec['rp_reduced']:.3f} for eqn A5")
    return fig
