"""Figures made from stored cubes only (nothing here runs a simulation).

- :mod:`~pipeline.figures.make`: the registry of figure names, :func:`make_figure`,
  :func:`make_all`; :mod:`~pipeline.figures.names` the names alone (read by the command line
  without loading matplotlib);
- :mod:`~pipeline.figures.style`, :mod:`~pipeline.figures.tools`: the look of every figure and
  the helpers they share;
- one module per family: ``paper_field`` (Figs. 6, 7), ``paper_disorder`` (Fig. 8),
  ``paper_distortion`` (Figs. 9-11), ``md`` (Figs. 4, 5), ``random_composites``,
  ``polydispersity``, ``clamping``, ``beyond`` (design map, orthorhombic, spring laws),
  ``generic`` (convergence, stability, any other cube).

``from pipeline import figures; figures.make_figure(...)`` works; matplotlib is loaded only when
a figure function is first asked for.
"""


def __getattr__(name):
    # the figure functions load matplotlib: only when one is asked for (the CLI's parser reads
    # pipeline.figures.names without it). import_module, not ``from pipeline.figures import
    # make``: the latter asks this very function for ``make`` before the submodule is loaded
    # and recursed without end.
    import importlib

    make = importlib.import_module("pipeline.figures.make")
    if name == "make":
        return make
    try:
        return getattr(make, name)
    except AttributeError:
        raise AttributeError(f"module 'pipeline.figures' has no attribute {name!r}") from None
