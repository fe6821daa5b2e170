"""The paper's Figs. 4 and 5 from stored cubes: the bead-spring configuration in 3-D (start
and final) and the pressures and strain along the Appendix B protocol in time. Print size and
style as in :mod:`pipeline.figures.style`."""
from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

from kernel.space import minimum_image

from pipeline.figures.finish import axes_legend
from pipeline.figures.style import (DOUBLE, SINGLE, boundary_notes, caption, panel_title,
                                    sci_text, styled)
from pipeline.analysis.cubes import param
from pipeline.figures.tools import cut_note, param_note, reduce_extra, sci_y


@styled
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
                return np.asarray(reduce_extra(ds[n], {"time"}, notes).values, float)
        return None

    t = np.asarray(ds["time"].values, float)
    scale, unit = (1e-6, "µs") if np.nanmax(np.abs(t)) >= 1e-6 else (1e-9, "ns")
    t = t / scale
    fig = Figure(figsize=(SINGLE, 3.8), layout="constrained")
    top, bot = fig.subplots(2, 1, sharex=True)
    pxy, pz, s = get("P_xy"), get("P_z"), get("strain")
    if pxy is not None:
        top.plot(t, pxy, color="red", ls="-", lw=0.8, label=r"$P_{xy}$")
    if pz is not None:
        top.plot(t, pz, color="blue", ls="--", lw=0.8, label=r"$P_z$")
    top.set_ylabel("pressure [Pa]")
    sci_y(top)
    axes_legend(top, loc="best")
    panel_title(top, 0, "pressures")
    if s is not None:
        bot.plot(t, 100 * s, color="black", lw=0.8)
        if "strain" in ds and "time" not in ds["strain"].dims and ds["strain"].size:
            fin = float(np.ravel(ds["strain"].values)[0])
            if np.isfinite(fin):
                bot.axhline(100 * fin, color="0.5", ls=":", label=f"final {sci_text(fin)}")
                axes_legend(bot, loc="best")
    bot.set_ylabel(r"strain $\Sigma_z$ [%]")
    sci_y(bot)
    bot.set_xlabel(f"time [{unit}]")
    panel_title(bot, 1, "strain")
    caption(fig, "Fig. 5: pressures and strain along the Appendix B protocol",
            f"{str(param(ds, 'lattice', '?')).upper()}, {param_note(ds)}",
            boundary_notes([param(ds, "boundary")]), cut_note(notes))
    return fig


def _positions(ds, which):
    names = {"start": ("positions_start", "positions_initial", "positions0", "sites"),
             "final": ("positions_final", "positions_end", "positions")}[which]
    for n in names:
        if n in ds and "atom" in ds[n].dims and "xyz" in ds[n].dims:
            da = reduce_extra(ds[n], {"atom", "xyz"})
            da = da.isel(seed=0) if "seed" in da.dims else da
            return np.asarray(da.transpose("atom", "xyz").values, float)
    return None


def _box(ds, which, positions):
    names = {"start": ("box_start", "box_initial", "box0"),
             "final": ("box_final", "box_end", "box")}[which]
    for n in names:
        if n in ds and "xyz" in ds[n].dims:
            da = reduce_extra(ds[n], {"xyz"})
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


@styled
def fig4(ds, *, max_beads=1200):
    """Paper Fig. 4: BCC start (left) and final (right) configurations in 3D: beads coloured
    by height z, springs as green lines (stored ``bonds`` or the 14 nearest neighbours), dipoles
    as pink arrows. Displacements from start to final are exaggerated by a stated factor when
    they are too small to see. Needs ``positions_start``/``positions_final`` (dims atom, xyz)
    [m]; uses ``box_start``/``box_final`` [m], ``mu``."""
    # importing mplot3d registers the 3d projection
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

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
    d = minimum_image(d, box1)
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
        mu = np.asarray(reduce_extra(mu_da, {"atom"}).values, float).ravel()
    sel = np.arange(len(p0))
    if len(p0) > max_beads:
        sel = np.random.default_rng(0).choice(len(p0), max_beads, replace=False)
    fig = Figure(figsize=(DOUBLE, 3.4), layout="constrained")
    zmin, zmax = min(p0[:, 2].min(), p1s[:, 2].min()), max(p0[:, 2].max(), p1s[:, 2].max())
    titles = ["start", "final" + (f" (displacements \u00d7{factor:g})" if factor != 1 else "")]
    for k, (p, title) in enumerate(zip((p0, p1s), titles)):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        scale = 1e6  # display in µm
        q = p * scale
        seg = q[bonds]
        # Draw only bonds that do not wrap through the periodic boundary.
        ok = np.linalg.norm(seg[:, 0] - seg[:, 1], axis=1) < 0.5 * np.min(box0) * scale
        ax.add_collection3d(Line3DCollection(seg[ok], colors="green", linewidths=0.3,
                                             alpha=0.4))
        sc = ax.scatter(q[sel, 0], q[sel, 1], q[sel, 2], c=q[sel, 2], cmap="viridis",
                        vmin=zmin * scale, vmax=zmax * scale, s=4, depthshade=False)
        if mu is not None and mu.size in (1, len(p)):
            m = np.broadcast_to(mu, (len(p),))
            mref = np.max(np.abs(m)) or 1.0
            length = 0.4 * spacing * scale * m[sel] / mref
            ax.quiver(q[sel, 0], q[sel, 1], q[sel, 2], 0 * length, 0 * length, length,
                      color="#ff3fa4", linewidth=0.4, arrow_length_ratio=0.3)
        bx = box0 if k == 0 else box0 + factor * (box1 - box0)
        ax.set_box_aspect(tuple(bx / bx.max()), zoom=0.85)  # true proportions, room for labels
        ax.set_xlabel("x [µm]")
        ax.set_ylabel("y [µm]")
        ax.set_zlabel("z [µm]")
        ax.tick_params(labelsize=7, pad=0)
        panel_title(ax, k, title)
        if k == 1:
            fig.colorbar(sc, ax=ax, shrink=0.6, label="height z [µm]")
    strain = float(np.ravel(ds["strain"].values)[0]) if "strain" in ds else float("nan")
    caption(fig, f"Fig. 4: {lat.upper()} bead-spring model, start and final configurations",
            f"$N$ = {len(p0)}, {param_note(ds, ('E', 'Y', 'eta', 'boundary'))}; strain "
            f"{100 * strain:.3g} %",
            "beads coloured by height, springs green, dipoles pink"
            + (f"; displacements from start to final exaggerated {factor:g} times"
               if factor != 1 else ""),
            boundary_notes([param(ds, "boundary")]))
    return fig


