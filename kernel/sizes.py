"""System size: the unit cells per box edge of a lattice from a particle number, one rule
for the kernel and the pipeline. Plain Python (the campaign checks use it before any Numba
code is loaded)."""
from __future__ import annotations

from .constants import GAMMA

__all__ = ["cells_per_edge", "particles"]


def cells_per_edge(lattice: str, N: int, n_cells: int | None = None) -> int | None:
    """Cells per edge of an SC/BCC/FCC box from a particle number.

    Parameters
    ----------
    lattice : str
        One of ``LATTICES``.
    N : int
        Requested particle number; the nearest N = gamma n_cells^3 is taken.
    n_cells : int or None, optional
        Cells per edge; returned as given when not None.

    Returns
    -------
    int or None
        ``n_cells`` when given, else ``max(1, round((N / gamma)^(1/3)))``; None for a random
        structure.
    """
    if lattice not in GAMMA:
        return None
    if n_cells is not None:
        return int(n_cells)
    return max(1, int(round((N / GAMMA[lattice]) ** (1.0 / 3.0))))


def particles(lattice: str, N: int, n_cells: int | None = None) -> int:
    """Number of particles of one structure.

    Parameters
    ----------
    lattice : str
        One of ``LATTICES``.
    N : int
        Requested particle number.
    n_cells : int or None, optional
        Cells per edge (:func:`cells_per_edge`).

    Returns
    -------
    int
        gamma n_cells^3 on a lattice, N for random. Safe for any integer N: beyond 10^18 (where
        (N/gamma)^(1/3) would lose the integer, and far beyond any size limit) N itself is returned.
    """
    if lattice not in GAMMA or (n_cells is None and N > 10**18):
        return int(N)
    return GAMMA[lattice] * cells_per_edge(lattice, N, n_cells) ** 3
