"""Figures of the paper, and of the other campaigns, made from stored result cubes only.

Each ``figN(ds)`` takes the assembled cube of one campaign (an ``xarray.Dataset`` with the
schema of the results store: grid axes as dims, ``seed`` for replicas, ``time`` for
trajectories, ``atom``/``xyz`` for stored positions) and returns a ``matplotlib.figure.Figure``
at print size (journal column widths, fonts >= 7 pt, TrueType in PDFs: pipeline.figures.style).
``make_figure(name, results_dir)`` opens ``results_dir/<name>.nc`` and writes
``results_dir/figures/<name>.png``, ``.pdf`` and the caption ``<name>.caption.md`` (atomically, never through a planted link:
pipeline.store.safe_io); ``make_all`` draws every stored cube and reports the ones it could not draw.

Nothing here runs a simulation. Theory overlays come from variables the campaign stored in the
cube (``strain_maxwell``, ``strain_pd``, ``psi``, ``E_c``, ``ell_max``/``ell_min``); where a
variable is missing and the overlay is a cheap closed form of stored parameters (eqns 47, A3,
A5), it is evaluated here and the figure says so.

Modules: the paper's Figs. 6-11 in pipeline.figures.paper_field, paper_disorder and
paper_distortion, Figs. 4-5 in pipeline.figures.md,
the convergence, stability and generic figures here; the shared helpers in
pipeline.figures.tools. Figures are built on ``matplotlib.figure.Figure`` directly (no pyplot,
no global backend switch), so this works without a screen and does not disturb a notebook.
"""
from __future__ import annotations

import sys
from pathlib import Path

import xarray as xr

from pipeline.errors import CubeUnreadable
from pipeline.figures.style import caption_lines, caption_markdown, style
from pipeline.figures.clamping import fig_clamping
from pipeline.figures.generic import fig_convergence, fig_generic, fig_stability
from pipeline.figures.beyond import fig_design_map, fig_orthorhombic, fig_spring_laws
from pipeline.figures.md import fig4, fig5
from pipeline.figures.paper_disorder import fig8
from pipeline.figures.paper_distortion import fig9, fig10, fig11
from pipeline.figures.paper_field import fig6, fig7, fig_paper_scale
from pipeline.figures.polydispersity import fig_polydispersity
from pipeline.figures.coupling import fig_coupling
from pipeline.figures.strong import MD_COMPANION, fig_strong
from pipeline.figures.random_composites import fig_finite_size, fig_finite_size_disorder
from pipeline.store.safe_io import atomic_path, atomic_write_text


class StoreMissing(FileNotFoundError):
    """The cube a figure needs has not been computed yet (or the name is not a figure)."""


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
    "finite-size": fig_finite_size,
    "finite-size-disorder": fig_finite_size_disorder,
    "clamping": fig_clamping,
    "design-map": fig_design_map,
    "orthorhombic": fig_orthorhombic,
    "spring-laws": fig_spring_laws,
    "polydispersity": fig_polydispersity,
    "fig6-strong": fig_strong,
    "coupling": fig_coupling,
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


def _missing(name, results_dir: Path) -> StoreMissing:
    known = name in FIGURES or figure_function(name) is not fig_generic
    from pipeline.campaign.files import project_root
    root = project_root()
    has_campaign = root is not None and (root / "campaigns" / f"{name}.yaml").is_file()
    if known or has_campaign:
        return StoreMissing(f"no stored results for {name}: run `python -m pipeline campaign "
                            f"{name}.yaml` first (looked for {results_dir / (name + '.nc')})")
    cubes = sorted(p.stem for p in results_dir.glob("*.nc"))
    return StoreMissing(f"no figure or stored cube named {name[:60]!r}: figures are "
                        + ", ".join(FIGURES) + "; stored cubes in " + str(results_dir) + ": "
                        + (", ".join(cubes) if cubes else "none") + "; or all")


def _figures_dir(results_dir: Path) -> Path:
    out = results_dir / "figures"
    if out.is_symlink():
        raise OSError(40, "is a symbolic link, and figures are never written through one",
                      str(out))
    out.mkdir(parents=True, exist_ok=True)
    return out


def make_figure(name, results_dir="results", *, formats=("png", "pdf"), dpi=300):
    """Make the figure of campaign ``name`` from ``results_dir/<name>.nc`` only.

    Writes ``results_dir/figures/<name>.<fmt>`` for each format and the caption
    ``results_dir/figures/<name>.caption.md`` (the figure's title and notes, which the image
    does not carry; also in the PDF/PNG metadata), each atomically (a planted link at the
    target is replaced, never followed), and returns the written paths (the caption last). ``name="all"``
    draws every stored cube (:func:`make_all`), returns the written paths and raises
    RuntimeError naming the ones it could not draw, after drawing the rest.

    Raises
    ------
    StoreMissing (a FileNotFoundError) when the cube does not exist, with the command that
    creates it, or, for a name that is neither a figure nor a stored cube, the valid names.
    CubeUnreadable when the cube exists but cannot be read.
    """
    results_dir = Path(results_dir)
    name = clean_name(name)
    if name == "all":
        written, failed, skipped = make_all(results_dir, formats=formats, dpi=dpi)
        if skipped:
            print(f"skipped (no stored results): {', '.join(skipped)}", file=sys.stderr)
        if failed:
            raise RuntimeError("figures not drawn: " + "; ".join(f"{n}: {r}"
                                                                 for n, r in failed.items()))
        return written
    path = results_dir / f"{name}.nc"
    if not path.exists():
        raise _missing(name, results_dir)
    try:
        with xr.open_dataset(path) as ds:
            ds.load()
    except Exception as exc:  # noqa: BLE001 - netCDF/HDF5/xarray raise many types for a bad file
        raise CubeUnreadable(path, f"{type(exc).__name__}: {' '.join(str(exc).split())[:120]}"
                             ) from exc
    with style():
        fig = figure_function(name)(ds, **_companions(name, results_dir))
        out_dir = _figures_dir(results_dir)
        written = []
        for fmt in formats:
            out = out_dir / f"{name}.{fmt}"
            with atomic_path(out) as tmp:
                fig.savefig(tmp, format=fmt, dpi=dpi, metadata=_metadata(name, fig, fmt))
            written.append(out)
    written.append(atomic_write_text(out_dir / f"{name}.caption.md", caption_markdown(name, fig)))
    return written


def _companions(name, results_dir: Path) -> dict:
    """The extra cubes a figure draws beside its own, where stored (fig6-strong: its md
    cross-checks fig6-strong-md and fig6-strong-md-lattices, as ``md``, a list when both are
    there); {} otherwise."""
    paths = [results_dir / f"{other}.nc" for other in MD_COMPANION.get(name, ())]
    cubes = []
    for path in (p for p in paths if p.exists()):
        try:
            with xr.open_dataset(path) as md:
                cubes.append(md.load())
        except Exception as exc:  # noqa: BLE001 - netCDF/HDF5/xarray raise many types
            raise CubeUnreadable(path, f"{type(exc).__name__}: "
                                 f"{' '.join(str(exc).split())[:120]}") from exc
    if not cubes:
        return {}
    # each drawn apart: combined, their different protocol settings (s, refine_s) would
    # become dimensions of one cube
    return {"md": cubes[0] if len(cubes) == 1 else cubes}


def _metadata(name, fig, fmt) -> dict:
    """The caption in the image's metadata: PDF Title and Subject, PNG Title and Description
    (the keys each format defines)."""
    lines = caption_lines(fig)
    title = f"{name}: {lines[0]}" if lines else name
    text = " ".join(lines)
    if fmt == "pdf":
        return {"Title": title, "Subject": text}
    if fmt == "png":
        return {"Title": title, "Description": text}
    return {}


def make_all(results_dir="results", *, formats=("png", "pdf"), dpi=300):
    """Draw every known figure whose cube exists and every other stored cube (generic
    layout), going on past a cube that cannot be drawn.

    Returns (written paths, {name: reason} of the figures not drawn, names of the known
    figures skipped because their cube is missing)."""
    results_dir = Path(results_dir)
    written, failed, skipped = [], {}, []
    names = list(FIGURES)
    names += sorted(p.stem for p in results_dir.glob("*.nc") if p.stem not in FIGURES)
    for n in names:
        if not (results_dir / f"{n}.nc").exists():
            skipped.append(n)
            continue
        try:
            written += make_figure(n, results_dir, formats=formats, dpi=dpi)
        except Exception as exc:  # noqa: BLE001 - one figure's failure must not stop the rest
            failed[n] = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
    return written, failed, skipped
