"""How the particles are arranged at the end of a task: pairs at the core and the clusters they form.

Contact: a pair is in contact when it is inside the repulsive core's skin, the criterion of
``kernel.core`` (``CoreInfo.n_contacts``): its gap h = r - (R_i + R_j) is below the skin width
w = skin * sigma (monodisperse: r < sigma (1 + skin)), r the minimum-image distance.

Clusters: the connected components of the contact graph (``scipy.sparse.csgraph``) with at least
two particles; a particle without contact belongs to no cluster.

Spanning along z (REFERENCES.md, "Clusters of contacting pairs"): a cluster is infinite along z in
the periodic structure when some cycle of its bonds has a net image shift along z. A spanning tree
of each cluster assigns every particle an integer image vector n_i (its unwrapped position is
x_i + n_i L); every bond (i, j) carries the integer shift s_ij of its minimum image; a bond with
n_i + s_ij - n_j != 0 closes a wrapping cycle along the axes where it is non-zero. The test is
exact integer arithmetic: a cluster that only reaches across a face of the box (no closed cycle)
never counts.

Extent along z: of a cluster that does not span along z, the height of its spheres in the
unwrapped frame, [max(z_i + R_i) - min(z_i - R_i)] / sigma (monodisperse: (z_max - z_min) /
sigma + 1, so a single sphere would be 1, a touching pair along z 2 + h/sigma, a straight chain
of k touching spheres along z about k). A cluster that spans along z has no finite extent (inf in
``extents_z``) and is counted in ``n_spanning_z`` instead of the mean.

Orientation: <cos^2 theta> over contact bonds, theta the angle of the bond to z (the field): 1 when
every bond is along z, 1/3 for isotropic bonds, 0 when all are normal to z; NaN with no contact.

Units: SI (positions and lengths in m); extents in units of sigma.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from kernel.lattice import close_pairs
from kernel.space import wrap

__all__ = ["ContactStructure", "contact_structure", "core_structure", "contact_bonds",
           "STRUCTURE_SCALARS"]

STRUCTURE_SCALARS = ("n_contacts", "n_clusters", "largest_cluster", "cluster_fraction",
                     "mean_cluster_size", "mean_extent_z", "spans_z", "n_spanning_z",
                     "contact_cos2")
"""The scalar outputs of ``ContactStructure.scalars()`` (all dimensionless)."""


@dataclass(frozen=True, eq=False)
class ContactStructure:
    """The contact structure of one configuration (module docstring for the definitions).

    Parameters
    ----------
    n_particles, n_contacts : int
        Particles, and pairs in contact.
    n_clusters : int
        Clusters (components of two or more particles).
    largest_cluster : int
        Particles in the largest cluster (0 when there is none).
    cluster_fraction : float
        Particles in clusters over N [1].
    mean_cluster_size : float
        Number mean of the cluster sizes [1] (NaN when there are none).
    mean_extent_z : float
        Mean height in sigma of the clusters that do not span along z [1] (NaN when there are none).
    spans_z : bool
        Some cluster spans along z.
    n_spanning_z : int
        How many clusters span along z.
    contact_cos2 : float
        <cos^2 theta> of the contact bonds against z [1] (NaN without contact).
    sizes : ndarray, shape (n_clusters,)
        Cluster sizes, largest first.
    extents_z : ndarray, shape (n_clusters,)
        Their heights in sigma in the same order [1] (inf for a cluster that spans along z).
    wraps : ndarray, shape (n_clusters, 3)
        Whether each cluster spans along x, y, z.
    """

    n_particles: int
    n_contacts: int
    n_clusters: int
    largest_cluster: int
    cluster_fraction: float
    mean_cluster_size: float
    mean_extent_z: float
    spans_z: bool
    n_spanning_z: int
    contact_cos2: float
    sizes: np.ndarray = field(repr=False)
    extents_z: np.ndarray = field(repr=False)
    wraps: np.ndarray = field(repr=False)

    def scalars(self) -> dict:
        """The scalar outputs as floats.

        Returns
        -------
        dict of str to float
            Keyed as ``STRUCTURE_SCALARS``.
        """
        return {name: float(getattr(self, name)) for name in STRUCTURE_SCALARS}


def contact_bonds(positions, box, *, sigma, skin, radii=None):
    """The pairs in contact and their minimum-image vectors.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m], any real values (wrapped here).
    box : array_like, shape (3,)
        Orthorhombic periodic box [m].
    sigma : float
        Nominal diameter [m]: the contact distance without ``radii`` and the unit of the skin.
    skin : float
        The core's skin as a fraction of sigma [1] (``CoreParams.skin``).
    radii : array_like, shape (N,), optional
        Per-particle radii [m] (contact at R_i + R_j), or None.

    Returns
    -------
    pairs : ndarray, shape (M, 2), int
        Pairs in contact, i < j.
    d : ndarray, shape (M, 3)
        x_i - x_j, minimum image [m].
    x : ndarray, shape (N, 3)
        The wrapped positions [m].
    radii : ndarray, shape (N,)
        Radii used [m] (sigma / 2 for every particle without ``radii``).

    Raises
    ------
    ValueError
        For arrays of the wrong shape, a non-positive box, sigma, skin or radius, or a contact
        range not below half the shortest box side (one minimum image per pair, as for the core).
    """
    x, box, radii = _checked(positions, box, sigma, skin, radii)
    width = skin * sigma
    reach = float(np.sum(np.sort(radii)[-2:])) + width
    if 2.0 * reach >= box.min():
        raise ValueError(f"contact range {reach:.3e} m must be below half the shortest box side "
                         f"{box.min():.3e} m (one minimum image per pair), as for the core")
    pairs, d = close_pairs(x, box, reach)
    if len(pairs):
        r = np.sqrt(np.sum(d * d, axis=1))
        inside = r < radii[pairs[:, 0]] + radii[pairs[:, 1]] + width    # as kernel.core: r < rc
        pairs, d = pairs[inside], d[inside]
    return pairs, d, wrap(x, box), radii


def _checked(positions, box, sigma, skin, radii):
    x = np.asarray(positions, dtype=np.float64)
    box = np.asarray(box, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3): got {x.shape}")
    if box.shape != (3,) or not np.all(box > 0):
        raise ValueError(f"box must be three positive lengths [m]: got {box}")
    if not (sigma > 0 and skin > 0):
        raise ValueError(f"sigma and skin must be positive: got sigma = {sigma!r}, skin = {skin!r}")
    if radii is None:
        radii = np.full(len(x), 0.5 * float(sigma))      # R_i + R_j = sigma exactly, as the core
    radii = np.asarray(radii, dtype=np.float64)
    if radii.shape != (len(x),) or not np.all(radii > 0):
        raise ValueError(f"radii must be {len(x)} positive lengths [m] (one per particle), got "
                         f"shape {radii.shape}")
    return x, box, radii


def contact_structure(positions, box, *, sigma, skin, radii=None) -> ContactStructure:
    """Pairs at the core, their clusters, the clusters' extent along z, spanning and bond orientation.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m], any real values (wrapped here).
    box : array_like, shape (3,)
        Orthorhombic periodic box [m].
    sigma : float
        Nominal diameter [m]: the contact distance without ``radii`` and the unit of the skin.
    skin : float
        The core's skin as a fraction of sigma [1] (``CoreParams.skin``).
    radii : array_like, shape (N,), optional
        Per-particle radii [m] (contact at R_i + R_j), or None.

    Returns
    -------
    ContactStructure

    Raises
    ------
    ValueError
        For arrays of the wrong shape, a non-positive box, sigma, skin or radius, or a contact
        range not below half the shortest box side (one minimum image per pair, as for the core).
    """
    pairs, d, x, radii = contact_bonds(positions, box, sigma=sigma, skin=skin, radii=radii)
    box = np.asarray(box, dtype=np.float64)
    n = len(x)
    if len(pairs) == 0:
        return _no_contact(n)
    # integer image shift of each bond's minimum image: x_i - x_j = d + shift L
    shift = np.rint((x[pairs[:, 0]] - x[pairs[:, 1]] - d) / box).astype(np.int64)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    n_comp, labels = connected_components(graph, directed=False)
    images, wraps_comp = _unwrap(n, pairs, shift, labels, n_comp)
    counts = np.bincount(labels, minlength=n_comp)
    clusters = np.flatnonzero(counts >= 2)
    z = x[:, 2] + images[:, 2] * box[2]
    top = np.full(n_comp, -np.inf)
    bottom = np.full(n_comp, np.inf)
    np.maximum.at(top, labels, z + radii)
    np.minimum.at(bottom, labels, z - radii)
    sizes = counts[clusters]
    wraps = wraps_comp[clusters]
    extents = np.where(wraps[:, 2], np.inf, (top - bottom)[clusters] / sigma)
    order = np.lexsort((clusters, -sizes))       # largest first; ties by first particle
    sizes, wraps, extents = sizes[order], wraps[order], extents[order]
    finite = extents[np.isfinite(extents)]
    cos2 = d[:, 2] ** 2 / np.sum(d * d, axis=1)
    return ContactStructure(
        n_particles=n, n_contacts=len(pairs), n_clusters=len(sizes),
        largest_cluster=int(sizes[0]), cluster_fraction=float(sizes.sum()) / n,
        mean_cluster_size=float(np.mean(sizes)),
        mean_extent_z=float(np.mean(finite)) if len(finite) else math.nan,
        spans_z=bool(wraps[:, 2].any()), n_spanning_z=int(wraps[:, 2].sum()),
        contact_cos2=float(np.mean(cos2)), sizes=sizes, extents_z=extents, wraps=wraps)


def core_structure(positions, box, params) -> ContactStructure:
    """``contact_structure`` with the contact criterion of a core: the pairs ``CoreInfo.n_contacts``
    counts.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Orthorhombic periodic box [m].
    params : core.CoreParams
        Its sigma, skin and radii set the criterion.

    Returns
    -------
    ContactStructure
    """
    return contact_structure(positions, box, sigma=params.sigma, skin=params.skin,
                             radii=params.radii)


def _no_contact(n):
    empty = np.zeros(0, dtype=np.int64)
    return ContactStructure(
        n_particles=n, n_contacts=0, n_clusters=0, largest_cluster=0, cluster_fraction=0.0,
        mean_cluster_size=math.nan, mean_extent_z=math.nan, spans_z=False, n_spanning_z=0,
        contact_cos2=math.nan, sizes=empty, extents_z=np.zeros(0),
        wraps=np.zeros((0, 3), dtype=bool))


def _unwrap(n, pairs, shift, labels, n_comp):
    """(images (N, 3) int: n_i of a spanning tree of each component; wraps (n_comp, 3) bool:
    the component has a bond that closes a cycle with a net shift along each axis)."""
    sources = np.concatenate([pairs[:, 0], pairs[:, 1]])
    order = np.argsort(sources, kind="stable")
    ends = np.concatenate([pairs[:, 1], pairs[:, 0]])[order]
    # bond (i, j) is consistent when u_i - u_j = d, u = x + n L: n_j = n_i + s_ij from i,
    # n_i = n_j - s_ij from j
    steps = np.concatenate([shift, -shift])[order]
    starts = np.searchsorted(sources[order], np.arange(n + 1))
    images = np.zeros((n, 3), dtype=np.int64)
    wraps = np.zeros((n_comp, 3), dtype=np.bool_)
    _bfs_images(starts, ends, steps, labels.astype(np.int64), images, wraps)
    return images, wraps


@njit(cache=True)
def _bfs_images(starts, ends, steps, labels, images, wraps):
    """Breadth-first spanning trees over the adjacency (starts, ends, steps: CSR of directed
    edges with their integer image steps); fills images and flags wrapping cycles. Serial and
    deterministic (visits particles and edges in index order)."""
    n = starts.shape[0] - 1
    seen = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    for root in range(n):
        if seen[root]:
            continue
        seen[root] = True
        head, tail = 0, 1
        queue[0] = root
        while head < tail:
            i = queue[head]
            head += 1
            for e in range(starts[i], starts[i + 1]):
                j = ends[e]
                if not seen[j]:
                    seen[j] = True
                    for a in range(3):
                        images[j, a] = images[i, a] + steps[e, a]
                    queue[tail] = j
                    tail += 1
                else:
                    for a in range(3):
                        if images[i, a] + steps[e, a] != images[j, a]:
                            wraps[labels[i], a] = True
