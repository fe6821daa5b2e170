"""Starting structures: SC, BCC, FCC lattices and random hard-sphere insertion (paper Sections 3-5).

Every structure holds N hard spheres of diameter ``sigma`` [m] at volume fraction ``eta`` in an
orthorhombic periodic box [m]. Lattices have ``N = gamma n^3`` particles (gamma = 1, 2, 4 for SC,
BCC, FCC) and lattice constant ``r_p = (gamma V_p / eta)^(1/3)`` (Section 4; the paper's
SC 4 sigma, BCC 5 sigma, FCC 6.3 sigma at eta = 0.0083).

Distortion (Section 5.3): ``ell = c/a`` at constant volume, ``a^2 c = r_p^3``, so
``a = r_p ell^(-1/3)``, ``c = r_p ell^(2/3)`` and the box is ``(n a, n a, n c)``.

Randomness (eqn 54, in units of sigma): each site moves by exactly ``delta * sigma`` in a uniformly
random direction, redrawn when it would come closer than ``CONTACT_GAP * sigma`` to an
already-placed particle (random insertion keeps the same gap).

Polydispersity (the paper's Section 7, "First"): the radii R_i are log-normal with relative
standard deviation ``polydispersity`` = std(R)/mean(R), ln R ~ Normal(m, s^2) with
s^2 = ln(1 + polydispersity^2), scaled per sample so that mean(R_i^3) = (sigma/2)^3 exactly. The
box and the lattice constant are those of the monodisperse structure of diameter sigma, so the
volume fraction sum_i (pi/6) d_i^3 / V is eta to rounding, the number density and the lattice
sites are unchanged, and so is the total dipole sum mu_i ~ sum R_i^3 (the macroscopic
polarisation at given eta and E). The population median is then (sigma/2) exp(-3 s^2/2). Every
pair of a polydisperse structure starts at r_ij >= CONTACT_GAP (R_i + R_j) (lattices too: their
radii are random, so two large neighbours could otherwise start inside the core). ``sigma`` stays
the nominal diameter: that of the particle of mean volume.

All random numbers come from ``numpy.random.default_rng(seed)`` (the radii from their own stream
of the same seed, so the positions' draws start as in the monodisperse structure); the Numba
loops only accept or reject candidates drawn in Python, so a structure is reproducible from
``seed`` alone.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

from .constants import CLOSE_PACKING, GAMMA, LATTICES, MAX_POLYDISPERSITY, RANDOM_ETA_MAX
from .space import distortion_scale, min_image_1d, minimum_image, wrap

# Basis of the conventional cubic cell in units of the lattice constant.
BASIS = {
    "sc": np.array([[0.0, 0.0, 0.0]]),
    "bcc": np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5]]),
    "fcc": np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]]),
}

# Nearest-neighbour distance of a uniform random (Poisson) distribution in units of (V_p/eta)^(1/3)
# (paper Section 4, ref. 81: Gamma(4/3) (3/(4 pi))^(1/3) = 0.554).
RANDOM_NN_FACTOR = 0.554

_MAX_TRIES_PER_PARTICLE = 2000
_RESTARTS = 5
_DEFAULT_SIGMA = 200e-9
_RADII_STREAM = 1      # spawn key of the radii's random stream (the positions use the root)



def _check_kind(kind):
    if kind not in LATTICES:
        raise ValueError(f"unknown lattice {kind!r}: allowed are {', '.join(LATTICES)}")


def _check_positive(name, value):
    if not (isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value)
            and value > 0):
        raise ValueError(f"{name} must be a finite number greater than zero, got {value!r}")


CONTACT_GAP = 1.05
"""Random insertion and delta displacements keep every pair at r >= CONTACT_GAP sigma
(polydisperse: CONTACT_GAP (R_i + R_j)): the
repulsive core (``kernel.core``, range 1.02 sigma in ``forcefield.build_model``) then exerts no
force on any starting structure, which stays stress-free at E = 0. (Found when a random N = 128
start with a pair at 1.013 sigma carried a 4.9 kPa core stress at E = 0.)"""


def particle_volume(sigma):
    """Volume V_p = pi sigma^3 / 6 of one sphere.

    Parameters
    ----------
    sigma : float
        Diameter [m], finite and > 0.

    Returns
    -------
    float
        V_p [m^3].

    Raises
    ------
    ValueError
        For a sigma that is not a finite positive number.
    """
    _check_positive("sigma", sigma)
    return math.pi * sigma ** 3 / 6.0


def lattice_constant(kind, *, eta, sigma=_DEFAULT_SIGMA):
    """Cubic lattice constant r_p = (gamma V_p / eta)^(1/3) (paper Section 4).

    Parameters
    ----------
    kind : str
        One of ``LATTICES``; for ``"random"`` gamma = 1: the cube root of the volume per
        particle.
    eta : float
        Volume fraction of the spheres [1], 0 < eta < 1.
    sigma : float, optional
        Sphere diameter [m] (default 200 nm).

    Returns
    -------
    float
        r_p [m].

    Raises
    ------
    ValueError
        For an unknown kind, a non-positive sigma or an eta outside (0, 1).
    """
    _check_kind(kind)
    _check_positive("eta", eta)
    if eta >= 1.0:
        raise ValueError(f"eta must be below 1 (a volume fraction), got {eta!r}")
    gamma = GAMMA.get(kind, 1)
    return (gamma * particle_volume(sigma) / eta) ** (1.0 / 3.0)


def nearest_neighbour_distance(kind, *, eta, sigma=_DEFAULT_SIGMA):
    """Nearest-neighbour distance of the undistorted structure.

    SC: r_p; BCC: (sqrt 3 / 2) r_p; FCC: r_p / sqrt 2; random: the paper's 0.554 (V_p / eta)^(1/3)
    (mean nearest-neighbour distance of a Poisson distribution, ref. 81).

    Parameters
    ----------
    kind : str
        One of ``LATTICES``.
    eta : float
        Volume fraction [1], 0 < eta < 1.
    sigma : float, optional
        Sphere diameter [m] (default 200 nm).

    Returns
    -------
    float
        Distance [m].

    Raises
    ------
    ValueError
        As ``lattice_constant``.
    """
    r_p = lattice_constant(kind, eta=eta, sigma=sigma)
    factor = {"sc": 1.0, "bcc": math.sqrt(3.0) / 2.0, "fcc": 1.0 / math.sqrt(2.0),
              "random": RANDOM_NN_FACTOR}[kind]
    return factor * r_p


@dataclass(frozen=True, eq=False)
class Structure:
    """A starting structure (SI units); ``make_structure`` builds it with read-only arrays.

    Parameters
    ----------
    kind : str
        "sc", "bcc", "fcc" or "random".
    positions : ndarray, shape (N, 3)
        Actual starting positions [m] (displaced by delta), wrapped into [0, L).
    box : ndarray, shape (3,)
        Orthorhombic periodic box (Lx, Ly, Lz) [m].
    sites : ndarray, shape (N, 3)
        Undisplaced positions in the *distorted* box [m] (lattice sites scaled by
        (ell^(-1/3), ell^(-1/3), ell^(2/3)); for random: the inserted positions, scaled the same
        way).
    bonds : ndarray, shape (M, 2), int64, or None
        ``make_structure`` leaves it None; ``springs.bond_network`` builds the network (store it
        with ``dataclasses.replace`` if wanted).
    sigma : float
        Nominal sphere diameter [m] (polydisperse: of the particle of mean volume).
    eta : float
        Volume fraction [1].
    ell : float
        c/a distortion [1].
    delta : float
        Randomness of eqn 54 [sigma].
    seed : int
        Seed of the random draws.
    n_cells : int or None
        Cells per side (None for random).
    polydispersity : float, optional
        Relative standard deviation of the radius [1] (0: monodisperse).
    radii : ndarray, shape (N,), optional
        Particle radii [m] (sigma / 2 for every particle when not given).
    """

    kind: str
    positions: np.ndarray
    box: np.ndarray
    sites: np.ndarray
    bonds: np.ndarray | None
    sigma: float
    eta: float
    ell: float
    delta: float
    seed: int
    n_cells: int | None
    polydispersity: float = 0.0
    radii: np.ndarray | None = None

    def __post_init__(self):
        if self.radii is None:
            radii = np.full(self.positions.shape[0], 0.5 * self.sigma)
            radii.flags.writeable = False
            object.__setattr__(self, "radii", radii)

    @property
    def polydisperse(self):
        """True when the radii are drawn (polydispersity > 0)."""
        return self.polydispersity > 0.0

    @property
    def n(self):
        """Number of particles N."""
        return int(self.positions.shape[0])

    @property
    def volume(self):
        """Box volume [m^3]."""
        return float(np.prod(self.box))

    @property
    def distortion_scale(self):
        """(3,) factors that map undistorted coordinates to distorted ones: (l^-1/3, l^-1/3, l^2/3)."""
        return distortion_scale(self.ell)

    @property
    def undistorted_sites(self):
        """(N, 3) [m] sites in the undistorted cubic box (the topology the bonds come from)."""
        return self.sites / self.distortion_scale

    @property
    def undistorted_box(self):
        """(3,) [m] the cubic box before the ell distortion."""
        return self.box / self.distortion_scale


# ----------------------------------------------------------------------------------------------
# Numba loops (no validation)

@njit(cache=True, parallel=True)
def _min_distance_rows(positions, box, out):
    n = positions.shape[0]
    for i in prange(n):
        best = np.inf
        for j in range(n):
            if j == i:
                continue
            r2 = 0.0
            for a in range(3):
                d = positions[i, a] - positions[j, a]
                d = min_image_1d(d, box[a])
                r2 += d * d
            if r2 < best:
                best = r2
        out[i] = best


@njit(cache=True)
def _cell_of(p, box, nc):
    c = 0
    for a in range(3):
        k = int(math.floor(p[a] / box[a] * nc[a])) % nc[a]     # p may lie outside the box
        c = c * nc[a] + k
    return c


@njit(cache=True)
def _overlaps(p, scale_p, placed, scale, head, nxt, nc, box, s2):
    """True if p is closer than sqrt(s2) (scale_p + scale_j) / 2 (minimum image) to a particle j
    in the cell grid (scale: diameters in units of sigma, 1 for every particle when
    monodisperse, where the threshold is then s2 itself, bit for bit).

    Cells are at least as wide as the largest threshold, so the 27 cells around p's hold every
    particle that can overlap it (with fewer than 3 cells along an axis some are visited twice:
    the answer is the same). The answer is that of checking every particle, so structures do
    not depend on it."""
    home_cell = np.empty(3, np.int64)
    for a in range(3):
        home_cell[a] = int(math.floor(p[a] / box[a] * nc[a])) % nc[a]
    for dx in range(-1, 2):
        cx = (home_cell[0] + dx) % nc[0]
        for dy in range(-1, 2):
            cy = (home_cell[1] + dy) % nc[1]
            for dz in range(-1, 2):
                cz = (home_cell[2] + dz) % nc[2]
                j = head[(cx * nc[1] + cy) * nc[2] + cz]
                while j >= 0:
                    r2 = 0.0
                    for a in range(3):
                        d = p[a] - placed[j, a]
                        d = min_image_1d(d, box[a])
                        r2 += d * d
                    q = 0.5 * (scale_p + scale[j])
                    if r2 < s2 * (q * q):
                        return True
                    j = nxt[j]
    return False


@njit(cache=True)
def _add_to_grid(i, p, head, nxt, nc, box):
    c = _cell_of(p, box, nc)
    nxt[i] = head[c]
    head[c] = i


def _grid(n, box, s2, scale):
    """Empty cell grid (head (cells,), next (n,), cells per axis (3,)) for overlap checks at
    distances up to sqrt(s2) max(scale): cells at least that wide and about one particle per
    cell."""
    box = np.asarray(box, dtype=np.float64)
    width = max(math.sqrt(s2) * float(np.max(scale)),
                (float(np.prod(box)) / max(n, 1)) ** (1.0 / 3.0))
    nc = np.maximum(1, np.floor(box / width)).astype(np.int64)
    return np.full(int(np.prod(nc)), -1, np.int64), np.full(n, -1, np.int64), nc


@njit(cache=True)
def _place(sites, directions, step, placed, scale, n_placed, fails, box, s2, max_fail, head,
           nxt, nc):
    """Place particles n_placed.. one by one at sites[i] + step * directions[k] (k the next
    unused draw), redrawing on overlap (particle i has diameter scale[i] sigma). Displacement
    (eqn 54): the lattice sites and unit directions; random insertion: sites 0, step 1 and
    uniform candidate positions as the directions.

    A candidate is checked against the particles already moved (indices < i): every pair is then
    checked once, when its later member is placed, so the final configuration has no overlap.
    ``fails`` counts consecutive redraws (carried across batches); returns (n_placed, fails, failed).
    """
    n = sites.shape[0]
    used = 0
    p = np.empty(3)
    while n_placed < n and used < directions.shape[0]:
        i = n_placed
        for a in range(3):
            p[a] = sites[i, a] + step * directions[used, a]
        used += 1
        if _overlaps(p, scale[i], placed, scale, head, nxt, nc, box, s2):
            fails += 1
            if fails > max_fail:
                return n_placed, fails, True
        else:
            for a in range(3):
                placed[i, a] = p[a]
            _add_to_grid(i, p, head, nxt, nc, box)
            n_placed += 1
            fails = 0
    return n_placed, fails, False


# ----------------------------------------------------------------------------------------------
# Public API

def min_distance(positions, box):
    """Minimum-image closest-pair distance.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m], N >= 2.
    box : array_like, shape (3,)
        Periodic box [m], every side > 0.

    Returns
    -------
    float
        Closest pair distance [m].

    Raises
    ------
    ValueError
        For positions not of shape (N, 3) with N >= 2, or a box that is not three positive lengths.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    box = np.ascontiguousarray(box, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or positions.shape[0] < 2:
        raise ValueError(f"positions must have shape (N, 3) with N >= 2, got {positions.shape}")
    if box.shape != (3,) or not np.all(box > 0):
        raise ValueError(f"box must be three positive lengths, got {box!r}")
    out = np.empty(positions.shape[0])
    _min_distance_rows(positions, box, out)
    return float(math.sqrt(out.min()))


def close_pairs(positions, box, r):
    """Pairs closer than r (minimum image) and their vectors (k-d tree on the wrapped positions).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m] (any real values; wrapped here).
    box : array_like, shape (3,)
        Periodic box [m].
    r : float
        Distance [m].

    Returns
    -------
    pairs : ndarray, shape (M, 2), int64
        Pairs i < j.
    d : ndarray, shape (M, 3)
        d = x_i - x_j, minimum image [m].
    """
    x = wrap(positions, box)
    pairs = cKDTree(x, boxsize=box).query_pairs(r, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), np.int64), np.zeros((0, 3))
    d = minimum_image(x[pairs[:, 0]] - x[pairs[:, 1]], box)
    return pairs.astype(np.int64), d


def closest_contact(positions, box, radii):
    """The pair closest to contact relative to its contact distance (minimum image).

    Among pairs closer than CONTACT_GAP times their contact distance R_i + R_j.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Periodic box [m].
    radii : array_like, shape (N,)
        Radii [m].

    Returns
    -------
    ratio : float
        r_ij / (R_i + R_j) [1] (inf if no pair is that close).
    i, j : int
        The pair (-1, -1 if there is none).
    """
    radii = np.asarray(radii, dtype=float)
    top = np.sort(radii)[-2:].sum()
    pairs, d = close_pairs(np.asarray(positions, float), np.asarray(box, float),
                           CONTACT_GAP * top)
    if len(pairs) == 0:
        return math.inf, -1, -1
    ratio = np.sqrt(np.sum(d * d, axis=1)) / (radii[pairs[:, 0]] + radii[pairs[:, 1]])
    k = int(np.argmin(ratio))
    return float(ratio[k]), int(pairs[k, 0]), int(pairs[k, 1])


def lognormal_radii(n, *, sigma, polydispersity, rng):
    """Log-normal radii with relative standard deviation ``polydispersity``.

    ln R ~ Normal(m, s^2) with s^2 = ln(1 + polydispersity^2) (then std(R) / mean(R) =
    polydispersity), drawn from ``rng`` and scaled so that the sample's mean(R^3) is (sigma/2)^3
    exactly: n spheres then fill the volume of n spheres of diameter sigma, so the box of the
    monodisperse structure holds them at the same eta. For the population this is
    m = ln(sigma/2) - 3 s^2 / 2 (E[R^3] = exp(3 m + 9 s^2 / 2)).

    Parameters
    ----------
    n : int
        Number of radii.
    sigma : float
        Nominal diameter [m].
    polydispersity : float
        Relative standard deviation of the radius [1].
    rng : numpy.random.Generator
        Source of the draws.

    Returns
    -------
    ndarray, shape (n,)
        Radii [m].
    """
    s = math.sqrt(math.log1p(polydispersity * polydispersity))
    raw = np.exp(s * rng.standard_normal(int(n)))
    return raw * (0.5 * sigma / np.cbrt(np.mean(raw ** 3)))


def lattice_min_distance(kind, *, r_p, ell=1.0):
    """Closest pair distance of the infinite (distorted) lattice.

    Computed from the basis and the 27 neighbouring conventional cells, so it is exact for any
    number of cells (the box's images are lattice vectors).

    Parameters
    ----------
    kind : {"sc", "bcc", "fcc"}
        Lattice.
    r_p : float
        Cubic lattice constant [m].
    ell : float, optional
        c/a distortion at constant volume [1].

    Returns
    -------
    float
        Distance [m].
    """
    basis = BASIS[kind]
    scale = distortion_scale(ell) * r_p
    shifts = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)],
                      dtype=float)
    others = (basis[None, :, :] + shifts[:, None, :]).reshape(-1, 3)
    d = (others - basis[0]) * scale
    r = np.sqrt((d ** 2).sum(axis=1))
    return float(r[r > 1e-12 * r_p].min())


def lattice_sites(kind, *, n_cells, r_p, ell=1.0):
    """Sites and box of ``n_cells``^3 conventional cells, distorted by ``ell``.

    Site order: cell index (ix, iy, iz) with iz fastest, then the basis atom.

    Parameters
    ----------
    kind : {"sc", "bcc", "fcc"}
        Lattice.
    n_cells : int
        Cells per side.
    r_p : float
        Cubic lattice constant [m].
    ell : float, optional
        c/a distortion at constant volume [1].

    Returns
    -------
    sites : ndarray, shape (gamma n_cells^3, 3)
        Sites [m].
    box : ndarray, shape (3,)
        Box [m].
    """
    basis = BASIS[kind]
    idx = np.arange(n_cells, dtype=float)
    cells = np.stack(np.meshgrid(idx, idx, idx, indexing="ij"), axis=-1).reshape(-1, 3)
    frac = (cells[:, None, :] + basis[None, :, :]).reshape(-1, 3)
    scale = distortion_scale(ell) * r_p
    return frac * scale, n_cells * scale


def make_structure(kind, *, eta, sigma=_DEFAULT_SIGMA, n_cells=None, n_particles=None, ell=1.0,
                   delta=0.0, seed=0, polydispersity=0.0):
    """Build a starting structure: lattice or random insertion, distortion, displacements, radii.

    Parameters
    ----------
    kind : str
        ``"sc"``, ``"bcc"``, ``"fcc"`` or ``"random"`` (one of ``LATTICES``).
    eta : float
        Volume fraction of the spheres [1].
    sigma : float, optional
        Sphere diameter [m] (default 200 nm, the paper's).
    n_cells : int, optional
        Lattices: conventional cells per side, N = gamma n_cells^3 (``n_particles`` may be given
        too if it agrees). Not used for random.
    n_particles : int, optional
        Random: the number of spheres N. Lattices: alternative to ``n_cells`` if gamma n^3.
    ell : float, optional
        c/a distortion at constant volume [1] (Section 5.3); for random the inserted cubic
        configuration is distorted affinely the same way.
    delta : float, optional
        Randomness (eqn 54) [sigma]: every particle ends exactly delta*sigma from its site.
    seed : int, optional
        Seed of ``numpy.random.default_rng``.
    polydispersity : float, optional
        Relative standard deviation of the radius [1], 0 <= p <= MAX_POLYDISPERSITY
        (log-normal, ``lognormal_radii``; module docstring). 0 (default): every diameter sigma.

    Returns
    -------
    Structure
        Read-only arrays; ``bonds`` is None (``springs.bond_network`` builds them).

    Raises
    ------
    ValueError
        For unknown kinds, non-positive sizes, eta beyond close packing (lattices) or beyond
        what random insertion reaches (random), overlapping distorted lattices, a delta whose
        displacements cannot avoid overlaps, a polydispersity out of range, or polydisperse
        lattice radii that put a pair closer than CONTACT_GAP (R_i + R_j).
    """
    _check_structure_args(kind, eta=eta, sigma=sigma, ell=ell, delta=delta, seed=seed,
                          polydispersity=polydispersity)
    rng = np.random.default_rng(int(seed))
    eta, sigma, ell, delta = float(eta), float(sigma), float(ell), float(delta)
    polydispersity = float(polydispersity)
    radii = None
    if polydispersity > 0.0:
        radii = _draw_radii(_particle_count(kind, n_cells, n_particles), sigma=sigma,
                            polydispersity=polydispersity, seed=seed)
    sizes = np.ones(1) if radii is None else radii / (0.5 * sigma)   # diameters / sigma

    if kind == "random":
        sites, box = _random_sites(n_cells, n_particles, eta=eta, sigma=sigma, ell=ell, rng=rng,
                                   sizes=sizes)
        n_cells_out = None
    else:
        sites, box, n_cells_out = _checked_lattice_sites(kind, n_cells, n_particles, eta=eta,
                                                         sigma=sigma, ell=ell)
        if radii is not None and delta == 0.0:
            _check_lattice_radii(kind, sites, box, radii, eta, polydispersity, seed)

    if delta > 0.0:
        positions = _displace_sites(sites, box, sigma, delta, rng,
                                    np.broadcast_to(sizes, (sites.shape[0],)))
    else:
        positions = sites.copy()
    positions = wrap(positions, box)
    for arr in (positions, sites, box) + (() if radii is None else (radii,)):
        arr.flags.writeable = False
    return Structure(kind=kind, positions=positions, box=box, sites=sites, bonds=None,
                     sigma=sigma, eta=eta, ell=ell, delta=delta, seed=int(seed),
                     n_cells=n_cells_out, polydispersity=polydispersity, radii=radii)


def _check_structure_args(kind, *, eta, sigma, ell, delta, seed, polydispersity):
    """Refuse bad scalar arguments of ``make_structure`` (the sizes N are checked later)."""
    _check_kind(kind)
    _check_positive("eta", eta)
    _check_positive("sigma", sigma)
    _check_positive("ell", ell)
    if not (isinstance(delta, (int, float, np.integer, np.floating)) and math.isfinite(delta)
            and delta >= 0):
        raise ValueError(f"delta must be a finite number >= 0 (units of sigma), got {delta!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    if not (isinstance(polydispersity, (int, float, np.integer, np.floating))
            and 0.0 <= polydispersity <= MAX_POLYDISPERSITY):
        raise ValueError(f"polydispersity (relative standard deviation of the radius) must be a "
                         f"number in [0, {MAX_POLYDISPERSITY}], got {polydispersity!r}")


def _draw_radii(n, *, sigma, polydispersity, seed):
    """Log-normal radii from their own stream of the seed, so the positions' draws start as
    without them."""
    stream = np.random.SeedSequence(int(seed), spawn_key=(_RADII_STREAM,))
    return lognormal_radii(n, sigma=sigma, polydispersity=polydispersity,
                           rng=np.random.default_rng(stream))


def _random_sites(n_cells, n_particles, *, eta, sigma, ell, rng, sizes):
    """(sites, box) of random insertion into the cube of N spheres at eta, then distorted."""
    if n_cells is not None:
        raise ValueError("random structures take n_particles, not n_cells")
    if n_particles is None or not isinstance(n_particles, (int, np.integer)) or n_particles < 2:
        raise ValueError(f"random structures need an integer n_particles >= 2, got {n_particles!r}")
    if eta > RANDOM_ETA_MAX:
        raise ValueError(
            f"eta = {eta} is too high for random insertion: random sequential addition of hard "
            f"spheres jams near 0.38 and becomes impractically slow before; allowed is "
            f"eta <= {RANDOM_ETA_MAX}")
    n = int(n_particles)
    side = (n * particle_volume(sigma) / eta) ** (1.0 / 3.0)
    cube = np.full(3, side)
    inserted = _random_insertion(n, cube, sigma, rng, np.broadcast_to(sizes, (n,)))
    scale = distortion_scale(ell)
    return inserted * scale, cube * scale


def _checked_cell_count(kind, n_cells, n_particles):
    """Cells per side of a lattice from n_cells or n_particles = gamma n_cells^3, checked."""
    gamma = GAMMA[kind]
    if n_cells is None:
        if n_particles is None:
            raise ValueError(f"{kind} needs n_cells (N = {gamma} n_cells^3) or n_particles")
        n_cells = round((n_particles / gamma) ** (1.0 / 3.0))
        if gamma * n_cells ** 3 != n_particles:
            raise ValueError(f"n_particles = {n_particles} is not {gamma} n^3 for {kind}; "
                             f"nearest allowed: {gamma * n_cells ** 3}")
    if not isinstance(n_cells, (int, np.integer)) or isinstance(n_cells, bool) or n_cells < 1:
        raise ValueError(f"n_cells must be an integer >= 1, got {n_cells!r}")
    if n_particles is not None and n_particles != gamma * n_cells ** 3:
        raise ValueError(f"n_particles = {n_particles} disagrees with n_cells = {n_cells} "
                         f"({kind}: N = {gamma} n_cells^3 = {gamma * n_cells ** 3})")
    return int(n_cells)


def _checked_lattice_sites(kind, n_cells, n_particles, *, eta, sigma, ell):
    """(sites, box, n_cells) of a distorted lattice, refused beyond close packing, for a bad
    size, or when the distortion brings two sites closer than sigma."""
    if eta >= CLOSE_PACKING[kind] * (1.0 + 1e-12):
        raise ValueError(
            f"eta = {eta} exceeds the close packing of {kind} ({CLOSE_PACKING[kind]:.6f}); "
            f"allowed is 0 < eta <= {CLOSE_PACKING[kind]:.6f}")
    n_cells = _checked_cell_count(kind, n_cells, n_particles)
    r_p = lattice_constant(kind, eta=eta, sigma=sigma)
    d_min = lattice_min_distance(kind, r_p=r_p, ell=ell)
    if d_min < sigma * (1.0 - 1e-12):
        raise ValueError(
            f"{kind} at eta = {eta} with ell = {ell} puts spheres closer than sigma "
            f"(closest pair {d_min / sigma:.4f} sigma); lower eta or bring ell closer to 1")
    sites, box = lattice_sites(kind, n_cells=n_cells, r_p=r_p, ell=ell)
    return sites, box, n_cells


def _particle_count(kind, n_cells, n_particles):
    """N of a structure request (the radii are drawn before the sites; the sizes are checked
    again, with their messages, when the sites are built)."""
    if kind == "random":
        return int(n_particles) if isinstance(n_particles, (int, np.integer)) else 0
    if isinstance(n_cells, (int, np.integer)):
        return GAMMA[kind] * int(n_cells) ** 3
    if isinstance(n_particles, (int, np.integer)):
        return int(n_particles)
    return 0


def _check_lattice_radii(kind, sites, box, radii, eta, polydispersity, seed):
    ratio, i, j = closest_contact(sites, box, radii)
    if ratio < CONTACT_GAP:
        raise ValueError(
            f"{kind} at eta = {eta} with polydispersity = {polydispersity} (seed {seed}) puts "
            f"particles {i} and {j} (radii {radii[i]:.4g} m, {radii[j]:.4g} m) at "
            f"{ratio:.4f} times their contact distance, below {CONTACT_GAP}; lower eta or the "
            f"polydispersity, or add delta (displacements avoid such pairs)")


def _random_insertion(n, box, sigma, rng, scale):
    """Uniform random insertion of n non-overlapping spheres of diameters scale * sigma (minimum
    image) into ``box``, in index order."""
    placed = np.empty((n, 3))
    scale = np.ascontiguousarray(scale, dtype=np.float64)
    n_placed = 0
    fails = 0
    max_fail = _MAX_TRIES_PER_PARTICLE
    s2 = (CONTACT_GAP * sigma) ** 2
    head, nxt, nc = _grid(n, box, s2, scale)
    origin = np.zeros((n, 3))
    while n_placed < n:
        batch = rng.random((max(64, 2 * (n - n_placed)), 3)) * box
        n_placed, fails, failed = _place(origin, batch, 1.0, placed, scale, n_placed, fails,
                                         box, s2, max_fail, head, nxt, nc)
        if failed:
            raise ValueError(
                f"random insertion failed: {max_fail} consecutive overlapping attempts after "
                f"{n_placed} of {n} spheres; lower eta or n_particles")
    return placed


def _random_directions(rng, m):
    v = rng.normal(size=(m, 3))
    return v / np.sqrt((v ** 2).sum(axis=1))[:, None]


def _displace_sites(sites, box, sigma, delta, rng, scale):
    """Eqn 54 displacements (diameters scale * sigma); a particle that finds no free direction
    (its neighbours moved towards it) restarts the whole pass with fresh draws, up to
    ``_RESTARTS`` times, then raises."""
    n = sites.shape[0]
    scale = np.ascontiguousarray(scale, dtype=np.float64)
    step = delta * sigma
    max_fail = _MAX_TRIES_PER_PARTICLE
    s2 = (CONTACT_GAP * sigma) ** 2
    for _ in range(_RESTARTS):
        placed = np.empty_like(sites)
        n_placed = 0
        fails = 0
        failed = False
        head, nxt, nc = _grid(n, box, s2, scale)
        while n_placed < n and not failed:
            directions = _random_directions(rng, max(64, 2 * (n - n_placed)))
            n_placed, fails, failed = _place(sites, directions, step, placed, scale, n_placed,
                                             fails, box, s2, max_fail, head, nxt, nc)
        if not failed:
            return placed
    raise ValueError(
        f"delta = {delta} cannot avoid overlaps: in {_RESTARTS} passes a particle found no "
        f"non-overlapping direction in {max_fail} draws; lower delta or eta")
