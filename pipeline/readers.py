"""The reading side of :mod:`pipeline.api`: cubes verified before any use (a failing cube
rebuilt from its verified records, pipeline.store.rebuild), and figures drawn from verified
cubes only. ``pipeline.api`` exports these functions; use them from there."""
from __future__ import annotations

import os

import xarray as xr

from pipeline.errors import CubeUnreadable
from pipeline.scenes import SCENES
from pipeline.store import Store
from pipeline.store.rebuild import verified_cube

__all__ = ["load", "open_cubes", "verify_cubes", "figure", "figure_all", "FIGURE_READS"]


def load(name: str, *, results: str | os.PathLike | None = None,
         rebuild: bool = True) -> xr.Dataset:
    """The stored cube of a campaign, loaded in memory, its checksum verified.

    Parameters
    ----------
    name : str
        The campaign name, or a campaign file's name (``fig10``, ``fig10.yaml``).
    results : path, optional
        Results directory.
    rebuild : bool
        A cube that fails its checksum (or cannot be read, or has none) is assembled again
        from its verified task records, with a warning, when the run log names its campaign;
        False: refuse it.

    Returns
    -------
    xarray.Dataset
        ``results/<name>.nc`` as ``xarray.open_dataset`` decodes it.

    Raises
    ------
    FileNotFoundError
        There is no such cube (the message says which campaign to run).
    CubeUnreadable
        The cube fails and is not rebuilt (the message says how to rebuild it).
    """
    return verified_cube(Store(results), _cube_name(name), outputs_of=_outputs, rebuild=rebuild)


def open_cubes(cubes, *, results: str | os.PathLike | None = None,
               rebuild: bool = True) -> xr.Dataset:
    """Stored cubes of one scene combined into one Dataset, each verified first (:func:`load`).

    Parameters
    ----------
    cubes : list of str or path
        Cube names in ``results`` (``fig10``, ``fig10.nc``) or paths of cube files.
    results : path, optional
        Results directory of the names.
    rebuild : bool
        As in :func:`load`.

    Returns
    -------
    xarray.Dataset
        ``xarray.combine_by_coords`` of the cubes (an outer merge where their grids do not
        tile a hypercube), after the fixed parameters that vary among them, or are a dimension
        of another, became length-1 dimensions (:func:`pipeline.store.combine.expand_fixed`).
        ``source_cube`` names the cube each task comes from; ``provenance`` (JSON) holds every
        cube's global attributes (:func:`pipeline.store.combine.combine_provenance`).

    Raises
    ------
    ValueError
        The cubes are of different scenes, or they overlap with different values.
    """
    from pipeline.store.combine import combine_cubes
    return combine_cubes([_open_one(c, results, rebuild) for c in cubes])


def _open_one(cube, results, rebuild) -> xr.Dataset:
    path = os.fspath(cube)
    if os.sep in path or (path.endswith(".nc") and os.path.exists(path)):
        root, name = os.path.split(os.path.abspath(path))
        return verified_cube(Store(root), _cube_name(name), outputs_of=_outputs,
                             rebuild=rebuild)
    return load(path, results=results, rebuild=rebuild)


def _cube_name(name) -> str:
    name = os.path.basename(str(name))
    for suffix in (".yaml", ".yml", ".nc"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return name


def _outputs(scene: str) -> tuple:
    return SCENES[scene].outputs if scene in SCENES else ()


def verify_cubes(names=None, *, results: str | os.PathLike | None = None,
                 rebuild: bool = True) -> dict:
    """Verify stored cubes (every cube of the results directory by default), rebuilding those
    that fail where their campaign is known (:func:`load`); {name: "verified"}. Raises
    CubeUnreadable for the first that fails and is not rebuilt. ``figure`` and ``compare``
    call this first: a figure function may read other cubes than its own (fig8 reads fig6)."""
    store = Store(results)
    names = store.cube_names() if names is None else [_cube_name(n) for n in names]
    for n in names:
        verified_cube(store, n, outputs_of=_outputs, rebuild=rebuild, decode=False)
    return {n: "verified" for n in names}


FIGURE_READS = {"fig8": ("fig6",), "finite-size-disorder": ("finite-size",)}
"""Cubes a figure reads besides its own (its random reference: pipeline.figures.paper_disorder,
pipeline.figures.random_composites); verified with it."""


def _reads(name: str) -> tuple:
    import pipeline.figures.make as figures
    fn = figures.figure_function(name)
    return (name, *(c for f, cubes in FIGURE_READS.items() if figures.FIGURES.get(f) is fn
                    for c in cubes))


def figure(name: str, *, results: str | os.PathLike | None = None):
    """Draw a figure from stored cubes only (:func:`pipeline.figures.make.make_figure`), each
    cube it reads verified first (:func:`verify_cubes`).

    Parameters
    ----------
    name : str
        A figure name (``python -m pipeline figure --help`` lists them), a cube name (its
        generic figure), or ``"all"``.
    results : path, optional
        Results directory; the figures go to its ``figures/``.

    Returns
    -------
    list of Path
        The PNG and PDF files written.

    Raises
    ------
    CubeUnreadable
        A cube the figure reads fails its checksum and cannot be rebuilt.
    RuntimeError
        ``"all"``: naming the figures not drawn (after drawing the rest).
    """
    import pipeline.figures.make as figures
    store = Store(results)
    name = figures.clean_name(name)
    if name != "all":
        verify_cubes([c for c in _reads(name) if os.path.lexists(store.cube_path(c))],
                     results=results)
        return figures.make_figure(name, store.root)
    written, failed, skipped = figure_all(results=results)
    if failed:
        raise RuntimeError("figures not drawn: " + "; ".join(f"{n}: {r}"
                                                             for n, r in failed.items()))
    return written


def figure_all(*, results: str | os.PathLike | None = None):
    """Every figure whose cube exists and a generic one of every other stored cube, going on
    past one that fails (its cube, or a cube it reads, fails verification, or drawing fails).

    Returns
    -------
    tuple
        (written paths, {name: reason} of the figures not drawn, names of the known figures
        skipped because their cube is missing).
    """
    import pipeline.figures.make as figures
    store = Store(results)
    bad = {}
    for n in store.cube_names():
        try:
            verify_cubes([n], results=results)
        except CubeUnreadable as exc:
            bad[n] = str(exc)
    written, failed, skipped = [], {}, []
    for n in list(figures.FIGURES) + [c for c in store.cube_names() if c not in figures.FIGURES]:
        if not os.path.lexists(store.cube_path(n)):
            skipped.append(n)
            continue
        reason = next((bad[c] for c in _reads(n) if c in bad), None)
        try:
            if reason is None:
                written += figures.make_figure(n, store.root)
        except Exception as exc:  # noqa: BLE001 - one figure's failure must not stop the rest
            reason = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
        if reason is not None:
            failed[n] = reason
    return written, failed, skipped
