"""Spring network between the inclusions (paper Sections 3.1 and 4, eqns 37-38, 42, 44).

Bonds (docs/physics.md):

- SC: 6 at r_p + 8 at sqrt(3) r_p (the paper prints "r_p sqrt 2" but counts 8: those are the body
  diagonals; the 12 face diagonals would be at sqrt 2),
- BCC: 8 at (sqrt 3 / 2) r_p + 6 at r_p,
- FCC: 12 at r_p / sqrt 2,
- random: each particle to its 14 nearest neighbours; the bond set is the union, so some
  particles have more than 14.

Topology comes from the undistorted, undisplaced structure; rest lengths are the minimum-image bond
lengths in the actual starting structure, so every start (distorted or displaced) is stress-free at
E = 0 (eqn 44 writes r_p as the rest length of every bond: that would pre-stress the network).

Energy ``E = sum_b U(r_b)`` [J] with the bond law of ``kernel.spring_laws`` (Hookean
``chi (r_b - r0_b)^2 / 2`` by default; FENE and inverse-Langevin chains with the same rest length
and the same stiffness chi there); forces [N]; virial per ``kernel.efv``. The modulus and chi
calibration below are those of the harmonic network, which is the small-strain limit of every law.

Graded springs (polydisperse inclusions, the paper's Section 7 "First" (i)): bond b = (i, j) has
the spring constant chi w_b with ``bond_weights`` w_b = (R_i^2 + R_j^2) / (2 (sigma/2)^2), the
mean surface of its two particles over that of a particle of the nominal diameter. Every law is
linear in its spring constant, so a weight multiplies the bond's energy, force and stiffness;
without weights (None) every w_b is 1 (bit for bit: the loops multiply by 1.0). The calibration
fixes the weights and scales the one chi, so the network's modulus is still Y~.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from .efv import EFV
from .harmonic import network_response
from .constants import LATTICES
from .lattice import lattice_constant
from .space import min_image_1d, minimum_image, wrap
from .spring_laws import (DEFAULT_SPRING_LAW, HOOKEAN, BondOverstretched, bond_pair,
                          bond_stiffness, law_code, law_constants, resolve_max_extension)

N_NEAREST_RANDOM = 14

# Shell vectors in units of r_p / 2 (all lattice coordinates are then integers).
_SHELLS_HALF = {
    "sc": [(2, 0, 0), (0, 2, 0), (0, 0, 2)] + [(2, sy, sz) for sy in (-2, 2) for sz in (-2, 2)],
    "bcc": [(1, sy, sz) for sy in (-1, 1) for sz in (-1, 1)] + [(2, 0, 0), (0, 2, 0), (0, 0, 2)],
    "fcc": [(1, 1, 0), (1, -1, 0), (1, 0, 1), (1, 0, -1), (0, 1, 1), (0, 1, -1)],
}
# (Each list holds one vector of every +-v pair: the bond i-j is found once from each end anyway.)

# A bond is unambiguous under the minimum image only if every component is below L/2; we ask for
# a margin (components <= 0.45 L) so that displacements and relaxation cannot flip an image.
_MAX_COMPONENT_FRACTION = 0.45


# ----------------------------------------------------------------------------------------------
# Bond network

def bond_network(structure):
    """Bonds and rest lengths of the spring network of ``structure``.

    Parameters
    ----------
    structure : lattice.Structure
        The starting structure.

    Returns
    -------
    bonds : ndarray, shape (M, 2), int64
        i < j, unique rows, sorted.
    rest : ndarray, shape (M,)
        Minimum-image bond lengths in ``structure.positions`` [m] (stress-free start).

    Raises
    ------
    ValueError
        When the box is too small for the bonds to have an unambiguous minimum image (SC and BCC
        need n_cells >= 3, FCC n_cells >= 2; random needs enough particles), or the kind is unknown.
    """
    kind = structure.kind
    if kind not in LATTICES:
        raise ValueError(f"unknown lattice {kind!r}: allowed are {', '.join(LATTICES)}")
    scale = structure.distortion_scale
    box0 = structure.undistorted_box
    sites0 = structure.undistorted_sites
    n = structure.n
    if kind == "random":
        if n < N_NEAREST_RANDOM + 1:
            raise ValueError(f"random networks need more than {N_NEAREST_RANDOM} particles, got {n}")
        wrapped = wrap(sites0, box0)
        wrapped = np.where(wrapped >= box0, wrapped - box0, wrapped)
        tree = cKDTree(wrapped, boxsize=box0)
        _, idx = tree.query(wrapped, k=N_NEAREST_RANDOM + 1)
        i = np.repeat(np.arange(n), N_NEAREST_RANDOM)
        j = idx[:, 1:].reshape(-1)
        if np.any(j == i) or np.any(j >= n):
            raise ValueError("random network: coincident particles or too few neighbours")
    else:
        n_cells = structure.n_cells
        min_cells = 2 if kind == "fcc" else 3
        if n_cells is None or n_cells < min_cells:
            raise ValueError(
                f"{kind} bond network needs n_cells >= {min_cells} so that every bond has a unique "
                f"minimum image, got n_cells = {n_cells}")
        r_p = lattice_constant(kind, eta=structure.eta, sigma=structure.sigma)
        period = 2 * n_cells
        q = np.rint(2.0 * sites0 / r_p).astype(np.int64)
        if np.max(np.abs(q - 2.0 * sites0 / r_p)) > 1e-6:
            raise ValueError("structure sites are not on the lattice of its kind, eta and sigma")
        q %= period
        lookup = np.full((period, period, period), -1, dtype=np.int64)
        lookup[q[:, 0], q[:, 1], q[:, 2]] = np.arange(n)
        ii, jj = [], []
        for v in _SHELLS_HALF[kind]:
            qn = (q + np.array(v)) % period
            nb = lookup[qn[:, 0], qn[:, 1], qn[:, 2]]
            if np.any(nb < 0):
                raise ValueError("structure sites are not a complete lattice")
            ii.append(np.arange(n))
            jj.append(nb)
        i = np.concatenate(ii)
        j = np.concatenate(jj)

    # Topological bond vectors: minimum image in the undistorted undisplaced structure, then the
    # affine distortion, then the actual displacements (positions - sites, minimum image).
    d0 = sites0[i] - sites0[j]
    d0 = minimum_image(d0, box0)
    disp = np.asarray(structure.positions) - np.asarray(structure.sites)
    disp = minimum_image(disp, structure.box)
    vec = d0 * scale + disp[i] - disp[j]
    limit = _MAX_COMPONENT_FRACTION * structure.box
    if np.any(np.abs(vec) > limit):
        worst = np.max(np.abs(vec) / structure.box)
        raise ValueError(
            f"box too small for the {kind} bond network: a bond spans {worst:.3f} of a box side "
            f"(allowed <= {_MAX_COMPONENT_FRACTION}); use more cells/particles or a smaller delta")
    lo = np.minimum(i, j)
    hi = np.maximum(i, j)
    pairs, first = np.unique(np.stack([lo, hi], axis=1), axis=0, return_index=True)
    vec = (vec * np.where(lo == i, 1.0, -1.0)[:, None])[first]   # r_lo - r_hi
    rest = np.sqrt((vec ** 2).sum(axis=1))
    # Self-consistency: the minimum image of the actual positions is this same vector.
    pos = np.asarray(structure.positions)
    dp = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    dp = minimum_image(dp, structure.box)
    if not np.allclose(dp, vec, rtol=0, atol=1e-9 * float(np.max(structure.box))):
        raise ValueError("bond vectors disagree with the minimum image of the positions")
    return pairs.astype(np.int64), rest


def bonds_per_particle(bonds, n):
    """Number of bonds at each particle.

    Parameters
    ----------
    bonds : array_like, shape (M, 2), int
        Bonded pairs.
    n : int
        Number of particles N.

    Returns
    -------
    ndarray, shape (n,)
        Bond count per particle.
    """
    return np.bincount(np.asarray(bonds).reshape(-1), minlength=n)


def bond_weights(structure, bonds):
    """Spring-constant weights of the bonds of a polydisperse structure.

    w_b = (R_i^2 + R_j^2) / (2 (sigma/2)^2). Why the mean surface: the chains anchored on a
    particle are proportional to its surface, and the strands of a bond are those of both of its
    particles acting in parallel, so their stiffnesses add. The product or geometric mean R_i R_j
    would let a bond vanish with its smaller particle, leaving small inclusions nearly free although
    they are embedded in the matrix; the mean surface keeps every bond at least half as stiff as its
    larger particle's surface makes it.

    Parameters
    ----------
    structure : lattice.Structure
        The starting structure.
    bonds : array_like, shape (M, 2), int
        Its bonds (``bond_network``).

    Returns
    -------
    ndarray, shape (M,), or None
        w_b [1]; None for a monodisperse structure (every w_b = 1).
    """
    if not structure.polydisperse:
        return None
    r2 = np.asarray(structure.radii, dtype=float) ** 2
    bonds = np.asarray(bonds, dtype=np.int64)
    return (r2[bonds[:, 0]] + r2[bonds[:, 1]]) / (2.0 * (0.5 * structure.sigma) ** 2)


def _weights(weights, m):
    """Per-bond weights as a contiguous (m,) array (ones for None)."""
    if weights is None:
        return np.ones(m)
    w = np.ascontiguousarray(weights, dtype=np.float64)
    if w.shape != (m,) or not np.all(np.isfinite(w) & (w > 0)):
        raise ValueError(f"bond weights must be {m} finite numbers > 0 (one per bond), got "
                         f"shape {w.shape}")
    return w


# ----------------------------------------------------------------------------------------------
# Energy, forces, virial

@njit(cache=True)
def _springs_kernel(positions, box, bonds, rest, weights, code, chi, max_extension, forces,
                    virial, e_bond):
    """System loop over bonds for the law ``code`` (``spring_laws``), bond m with the spring
    constant chi weights[m]. Returns (energy [J], -1), or (nan, m) as soon as bond m is at or
    beyond its maximum extension (fene, langevin)."""
    # Serial on purpose: bonds scatter into two rows each; serial accumulation keeps the result
    # bit-identical whatever the number of threads (SPEC rule), and the loop is cheap (M ~ 7 N).
    for a in range(3):
        for b in range(3):
            virial[a, b] = 0.0
    for p in range(positions.shape[0]):
        for a in range(3):
            forces[p, a] = 0.0
    c0, c1 = law_constants(code, max_extension)
    d = np.empty(3)
    for m in range(bonds.shape[0]):
        i = bonds[m, 0]
        j = bonds[m, 1]
        r2 = 0.0
        for a in range(3):
            x = positions[i, a] - positions[j, a]
            x = min_image_1d(x, box[a])
            d[a] = x
            r2 += x * x
        r = math.sqrt(r2)
        if code != HOOKEAN and r >= max_extension * rest[m]:
            return math.nan, m
        e, dudr = bond_pair(code, r, rest[m], chi * weights[m], max_extension, c0, c1)
        e_bond[m] = e
        # Force on i from j: -U'(r) r_ij / r (Hookean: -chi (r - r0) r_ij / r).
        g = -dudr / r
        for a in range(3):
            f = g * d[a]
            forces[i, a] += f
            forces[j, a] -= f
            for b in range(3):
                virial[a, b] += d[a] * g * d[b]
    total = 0.0
    for m in range(bonds.shape[0]):
        total += e_bond[m]
    return total, -1


def _check_network(positions, box, bonds, rest):
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    box = np.ascontiguousarray(box, dtype=np.float64)
    bonds = np.ascontiguousarray(bonds, dtype=np.int64)
    rest = np.ascontiguousarray(rest, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {positions.shape}")
    if box.shape != (3,):
        raise ValueError(f"box must have shape (3,), got {box.shape}")
    if bonds.ndim != 2 or bonds.shape[1] != 2 or rest.shape != (bonds.shape[0],):
        raise ValueError(f"bonds must be (M, 2) and rest (M,), got {bonds.shape} and {rest.shape}")
    if bonds.size and (bonds.min() < 0 or bonds.max() >= positions.shape[0]):
        raise ValueError(f"bond indices must lie in [0, {positions.shape[0]})")
    return positions, box, bonds, rest


def _overstretched(m, positions, box, bonds, rest, law, max_extension):
    i, j = bonds[m]
    length = float(np.linalg.norm(minimum_image(positions[i] - positions[j], box)))
    return BondOverstretched(bond=m, particles=(i, j), length=length,
                             max_length=max_extension * float(rest[m]), law=law)


def springs(positions, box, bonds, rest, *, chi, law=DEFAULT_SPRING_LAW, max_extension=None,
            weights=None):
    """Spring network energy ``E = sum_b U(r_b)`` with the bond law ``law`` (``spring_laws``).

    ``hookean`` (default): ``U = chi (r - r0)^2 / 2`` (paper eqn 44 with rest lengths r0_b);
    ``fene`` and ``langevin``: finitely extensible chains with U(r0) = U'(r0) = 0 and
    U''(r0) = chi, contour length ``max_extension * r0_b``.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Periodic box [m].
    bonds : array_like, shape (M, 2), int
        Bonded pairs.
    rest : array_like, shape (M,)
        Rest lengths [m].
    chi : float
        Spring constant [N/m] (the stiffness of every law at its rest length).
    law : str, optional
        One of ``spring_laws.SPRING_LAWS`` (default hookean).
    max_extension : float or None, optional
        Contour length / rest length [1] for fene and langevin (default
        ``spring_laws.DEFAULT_MAX_EXTENSION``); must be None (or inf) for hookean.
    weights : array_like, shape (M,), optional
        Bond b has the spring constant chi weights[b] [1] (``bond_weights``); None: every bond chi.

    Returns
    -------
    EFV
        Energy [J], forces (N, 3) [N], virial (3, 3) [J] with
        ``virial[a, b] = sum_bonds r_ij[a] F_ij[b]`` (``kernel.efv`` convention).

    Raises
    ------
    BondOverstretched
        (a ValueError) when a fene or langevin bond is at or beyond its contour length; it names
        the bond, its particles, its length and its maximum.
    ValueError
        For an unknown law, a bad max_extension, arrays of the wrong shape or bad weights.
    """
    code = law_code(law)
    lam = resolve_max_extension(law, max_extension)
    positions, box, bonds, rest = _check_network(positions, box, bonds, rest)
    forces = np.empty_like(positions)
    virial = np.empty((3, 3))
    e_bond = np.empty(bonds.shape[0])
    energy, bad = _springs_kernel(positions, box, bonds, rest, _weights(weights, len(rest)),
                                  code, float(chi), lam, forces, virial, e_bond)
    if bad >= 0:
        raise _overstretched(bad, positions, box, bonds, rest, law, lam)
    return EFV(float(energy), forces, virial)


@njit(cache=True)
def _max_stiffness_kernel(positions, box, bonds, rest, weights, code, chi, max_extension):
    c0, c1 = law_constants(code, max_extension)
    k_max = 0.0
    for m in range(bonds.shape[0]):
        i = bonds[m, 0]
        j = bonds[m, 1]
        r2 = 0.0
        for a in range(3):
            x = min_image_1d(positions[i, a] - positions[j, a], box[a])
            r2 += x * x
        r = math.sqrt(r2)
        if code != HOOKEAN and r >= max_extension * rest[m]:
            return math.inf
        k = bond_stiffness(code, r, rest[m], chi * weights[m], max_extension, c0, c1)
        _, dudr = bond_pair(code, r, rest[m], chi * weights[m], max_extension, c0, c1)
        k = max(abs(k), abs(dudr) / r)
        if k > k_max:
            k_max = k
    return k_max


def max_bond_stiffness(positions, box, bonds, rest, *, chi, law=DEFAULT_SPRING_LAW,
                       max_extension=None, weights=None):
    """Largest stiffness of any bond at this configuration (the spring part of an MD time-step bound).

    max over bonds of max(|U''(r)|, |U'(r)| / r), the along-bond and transverse eigenvalues of the
    bond's 3x3 Hessian block.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Periodic box [m].
    bonds : array_like, shape (M, 2), int
        Bonded pairs.
    rest : array_like, shape (M,)
        Rest lengths [m].
    chi : float
        Spring constant [N/m] (the stiffness of every law at its rest length).
    law : str, optional
        One of ``spring_laws.SPRING_LAWS`` (default hookean).
    max_extension : float or None, optional
        Contour length / rest length [1] for fene and langevin (default
        ``spring_laws.DEFAULT_MAX_EXTENSION``); must be None (or inf) for hookean.
    weights : array_like, shape (M,), optional
        Bond b has the spring constant chi weights[b] [1] (``bond_weights``); None: every bond chi.

    Returns
    -------
    float
        Stiffness [N/m]: chi (chi max(weights)) for an unstressed network; inf when a
        fene/langevin bond is at or beyond its contour length.
    """
    code = law_code(law)
    lam = resolve_max_extension(law, max_extension)
    positions, box, bonds, rest = _check_network(positions, box, bonds, rest)
    return float(_max_stiffness_kernel(positions, box, bonds, rest,
                                       _weights(weights, len(rest)), code, float(chi), lam))


# ----------------------------------------------------------------------------------------------
# Spring constant and modulus

def chi_guess(*, Y, r0):
    """Eqn 42 first guess of the spring constant: chi = Y / (rho_p r0^2) = (4 pi / 3) Y r0.

    The second form uses rho_p = 3 / (4 pi r0^3), the paper's r_ij^0 = (3 / (4 pi rho_p))^(1/3).

    Parameters
    ----------
    Y : float
        Young's modulus [Pa].
    r0 : float
        Nearest-neighbour distance r_ij^0 (or r_p for lattices) [m].

    Returns
    -------
    float
        chi [N/m].

    Raises
    ------
    ValueError
        Unless Y > 0 and r0 > 0.
    """
    if not (Y > 0 and r0 > 0):
        raise ValueError(f"Y and r0 must be > 0, got Y = {Y!r}, r0 = {r0!r}")
    return 4.0 * math.pi / 3.0 * Y * r0


def uniaxial_box(box, strain):
    """Box after the constant-volume uniaxial strain L_z -> (1+eps) L_z, L_x,y -> L / sqrt(1+eps).

    Parameters
    ----------
    box : array_like, shape (3,)
        Box [m].
    strain : float
        eps [1].

    Returns
    -------
    ndarray, shape (3,)
        Strained box [m].
    """
    lam = 1.0 + strain
    return np.asarray(box, dtype=float) * np.array([lam ** -0.5, lam ** -0.5, lam])


def affine_modulus(positions, box, bonds, rest, *, chi, weights=None):
    """Constant-volume uniaxial modulus of the network under affine deformation.

    Second derivative of the spring energy per volume under L_z -> (1+eps) L_z,
    L_x,y -> L / sqrt(1+eps), at eps = 0 (eqns 36-38: energy per volume = Y eps^2 / 2):
    with s_b = r_b^2, s' = 2 z^2 - x^2 - y^2, s'' = 2 (x^2 + y^2 + z^2),
    ``Y = (chi / V) sum_b [ (r')^2 + (r - r0) r'' ]``, r' = s'/(2r), r'' = s''/(2r) - s'^2/(4 r^3).
    For a stress-free network (r = r0) this is ``(chi / (4 V)) sum_b r_b^2 (3 n_z^2 - 1)^2``.
    Exact for Bravais lattices (affine deformation is then the equilibrium path).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Periodic box [m].
    bonds : array_like, shape (M, 2), int
        Bonded pairs.
    rest : array_like, shape (M,)
        Rest lengths [m].
    chi : float
        Spring constant [N/m] (the stiffness of every law at its rest length).
    weights : array_like, shape (M,), optional
        Bond b has the spring constant chi weights[b] [1] (``bond_weights``); None: every bond chi.

    Returns
    -------
    float
        Y [Pa].
    """
    positions = np.asarray(positions, dtype=float)
    box = np.asarray(box, dtype=float)
    d = positions[bonds[:, 0]] - positions[bonds[:, 1]]
    d = minimum_image(d, box)
    x2 = d[:, 0] ** 2 + d[:, 1] ** 2
    z2 = d[:, 2] ** 2
    r = np.sqrt(x2 + z2)
    s1 = 2.0 * z2 - x2
    s2 = 2.0 * (x2 + z2)
    r1 = s1 / (2.0 * r)
    r2 = s2 / (2.0 * r) - s1 ** 2 / (4.0 * r ** 3)
    terms = r1 ** 2 + (r - rest) * r2
    if weights is not None:
        terms = _weights(weights, len(rest)) * terms
    return float(chi * np.sum(terms) / np.prod(box))


def relaxed_energy(positions, box, bonds, rest, *, chi, strain, gtol=1e-13, maxiter=20000,
                   law=DEFAULT_SPRING_LAW, max_extension=None, weights=None):
    """Spring energy minimised over positions at the uniaxially strained box.

    The start is the affine image of ``positions``; L-BFGS (scipy) with the analytic gradient in
    scaled units (lengths / median rest length, energy / (chi l0^2)); every law is scale-free in
    these units.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Periodic box [m].
    bonds : array_like, shape (M, 2), int
        Bonded pairs.
    rest : array_like, shape (M,)
        Rest lengths [m].
    chi : float
        Spring constant [N/m] (the stiffness of every law at its rest length).
    strain : float
        Constant-volume uniaxial strain eps [1].
    gtol : float, optional
        L-BFGS gradient tolerance in the scaled units.
    maxiter : int, optional
        L-BFGS iteration cap.
    law : str, optional
        One of ``spring_laws.SPRING_LAWS`` (default hookean).
    max_extension : float or None, optional
        Contour length / rest length [1] for fene and langevin (default
        ``spring_laws.DEFAULT_MAX_EXTENSION``); must be None (or inf) for hookean.
    weights : array_like, shape (M,), optional
        Bond b has the spring constant chi weights[b] [1] (``bond_weights``); None: every bond chi.

    Returns
    -------
    energy : float
        Minimised energy [J].
    result : scipy.optimize.OptimizeResult
        The L-BFGS result (scaled units).

    Raises
    ------
    BondOverstretched
        When a fene or langevin bond reaches its contour length during the minimisation.
    """
    code = law_code(law)
    lam = resolve_max_extension(law, max_extension)
    positions = np.asarray(positions, dtype=float)
    box = np.asarray(box, dtype=float)
    new_box = uniaxial_box(box, strain)
    l0 = float(np.median(rest))
    x0 = (positions * (new_box / box) / l0).reshape(-1)
    b = new_box / l0
    r0 = np.asarray(rest, dtype=float) / l0
    bonds = np.ascontiguousarray(bonds, dtype=np.int64)
    n = positions.shape[0]
    forces = np.empty((n, 3))
    virial = np.empty((3, 3))
    e_bond = np.empty(bonds.shape[0])
    w = _weights(weights, len(r0))

    def fun(x):
        e, bad = _springs_kernel(x.reshape(n, 3), b, bonds, r0, w, code, 1.0, lam, forces,
                                 virial, e_bond)
        if bad >= 0:
            raise _overstretched(bad, x.reshape(n, 3) * l0, new_box, bonds, rest, law, lam)
        return e, -forces.reshape(-1).copy()

    res = minimize(fun, x0, jac=True, method="L-BFGS-B",
                   options={"maxiter": maxiter, "maxcor": 30, "ftol": 1e-16, "gtol": gtol})
    return float(res.fun) * chi * l0 ** 2, res


def pair_stiffness_matrix(pairs, blocks, n):
    """Sparse matrix of pair terms: the Hessian of pair energies that depend on x_i - x_j.

    Each pair (i, j) with its 3x3 block B adds [[B, -B], [-B, B]] at rows/columns i, j.

    Parameters
    ----------
    pairs : ndarray, shape (M, 2), int
        Particle pairs.
    blocks : ndarray, shape (M, 3, 3)
        Pair blocks [N/m].
    n : int
        Number of particles N.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (3N, 3N)
        The matrix [N/m].
    """
    import scipy.sparse as sparse

    i3 = 3 * pairs[:, 0][:, None] + np.arange(3)[None, :]
    j3 = 3 * pairs[:, 1][:, None] + np.arange(3)[None, :]
    rows, cols, vals = [], [], []
    for ri, ci, sgn in ((i3, i3, 1.0), (j3, j3, 1.0), (i3, j3, -1.0), (j3, i3, -1.0)):
        rows.append(np.repeat(ri, 3, axis=1).reshape(-1))
        cols.append(np.tile(ci, (1, 3)).reshape(-1))
        vals.append(sgn * blocks.reshape(-1))
    return sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(3 * n, 3 * n))


def linear_response_modulus(positions, box, bonds, rest, *, chi, weights=None):
    """Relaxed constant-volume uniaxial modulus in the strict small-strain limit.

    Harmonic expansion of the spring energy around ``positions`` in the particle displacements u
    and the strain eps (L_z -> (1+eps) L_z, L_x,y -> L / sqrt(1+eps)):
    ``E = u.K.u / 2 + eps u.f + eps^2 (a + p) / 2`` with the stiffness matrix K (including the
    tension term of pre-stressed bonds), the affine force coupling f and the affine modulus term
    a + p; minimising over u gives ``Y = (a + p - f.K^+.f) / V`` (K^+ on the complement of the
    translations). Much faster than the L-BFGS relaxation for large N, and the same limit (tested
    against each other). Valid around a force-free configuration. The solve is
    ``harmonic.network_response``'s (shared with ``kernel.linear``).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Periodic box [m].
    bonds : array_like, shape (M, 2), int
        Bonded pairs.
    rest : array_like, shape (M,)
        Rest lengths [m].
    chi : float
        Spring constant [N/m] (the stiffness of every law at its rest length).
    weights : array_like, shape (M,), optional
        Bond b has the spring constant chi weights[b] [1] (``bond_weights``); None: every bond chi.

    Returns
    -------
    float
        Y [Pa].

    Raises
    ------
    ValueError
        For a particle without bonds or bad weights.
    RuntimeError
        When the CG solve does not converge.
    """
    return chi * network_response(positions, box, bonds, rest, weights=weights).modulus_per_chi


def relaxed_modulus(positions, box, bonds, rest, *, chi, strain=1e-3, law=DEFAULT_SPRING_LAW,
                    max_extension=None, weights=None):
    """Constant-volume uniaxial modulus with internal relaxation by energy minimisation.

    Second difference of the relaxed energy: ``Y = (E(+eps) + E(-eps) - 2 E(0)) / (V eps^2)``
    (energy per volume Y eps^2 / 2, eqns 36-38), each E minimised over positions with L-BFGS, with
    the bond law ``law`` (the same limit for every law: U''(r0) = chi; tested). The O(eps^2) error
    of the second difference is checked in the tests by comparing two strain sizes.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Periodic box [m].
    bonds : array_like, shape (M, 2), int
        Bonded pairs.
    rest : array_like, shape (M,)
        Rest lengths [m].
    chi : float
        Spring constant [N/m] (the stiffness of every law at its rest length).
    strain : float, optional
        eps of the second difference [1], 0 < strain < 0.1 (default 1e-3).
    law : str, optional
        One of ``spring_laws.SPRING_LAWS`` (default hookean).
    max_extension : float or None, optional
        Contour length / rest length [1] for fene and langevin (default
        ``spring_laws.DEFAULT_MAX_EXTENSION``); must be None (or inf) for hookean.
    weights : array_like, shape (M,), optional
        Bond b has the spring constant chi weights[b] [1] (``bond_weights``); None: every bond chi.

    Returns
    -------
    float
        Y [Pa].

    Raises
    ------
    ValueError
        For a strain outside (0, 0.1).
    RuntimeError
        When a relaxation does not converge.
    """
    if not (0 < strain < 0.1):
        raise ValueError(f"strain must be in (0, 0.1), got {strain!r}")
    e = {}
    for s in (-strain, 0.0, strain):
        energy, res = relaxed_energy(positions, box, bonds, rest, chi=chi, strain=s, law=law,
                                     max_extension=max_extension, weights=weights)
        if not res.success and "ABNORMAL" not in str(res.message):
            raise RuntimeError(f"relaxation at strain {s} did not converge: {res.message}")
        e[s] = energy
    return (e[strain] + e[-strain] - 2.0 * e[0.0]) / (float(np.prod(box)) * strain ** 2)


RELAX_METHODS = ("linear", "lbfgs")


def network_modulus(positions, box, bonds, rest, *, chi, relax, strain=1e-3, method="linear",
                    weights=None):
    """Constant-volume uniaxial modulus Y_MD of the spring network (eqns 37-38, eps -> 0).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Periodic box [m].
    bonds : array_like, shape (M, 2), int
        Bonded pairs.
    rest : array_like, shape (M,)
        Rest lengths [m].
    chi : float
        Spring constant [N/m] (the stiffness of every law at its rest length).
    relax : bool
        False: closed form for affine deformation (exact for SC/BCC/FCC, also distorted). True:
        with internal relaxation (needed for random, delta-displaced and graded networks, which are
        not Bravais lattices of equal bonds).
    strain : float, optional
        eps of the ``lbfgs`` second difference [1], 0 < strain < 0.1.
    method : {"linear", "lbfgs"}, optional
        With relax: ``"linear"`` (default) the exact small-strain limit by a sparse linear solve
        (``linear_response_modulus``), ``"lbfgs"`` positions minimised at +-strain and the second
        difference of the energy (``relaxed_modulus``).
    weights : array_like, shape (M,), optional
        Bond b has the spring constant chi weights[b] [1] (``bond_weights``); None: every bond chi.

    Returns
    -------
    float
        Y_MD [Pa].

    Raises
    ------
    ValueError
        For an unknown method or a strain outside (0, 0.1).
    """
    if method not in RELAX_METHODS:
        raise ValueError(f"unknown method {method!r}: allowed are {', '.join(RELAX_METHODS)}")
    if not (0 < strain < 0.1):
        raise ValueError(f"strain must be in (0, 0.1), got {strain!r}")
    if relax:
        if method == "lbfgs":
            return relaxed_modulus(positions, box, bonds, rest, chi=chi, strain=strain,
                                   weights=weights)
        return linear_response_modulus(positions, box, bonds, rest, chi=chi, weights=weights)
    return affine_modulus(positions, box, bonds, rest, chi=chi, weights=weights)


def needs_relaxation(structure):
    """Whether the network's modulus needs internal relaxation.

    Parameters
    ----------
    structure : lattice.Structure
        The starting structure.

    Returns
    -------
    bool
        True unless the structure is an undisplaced (possibly distorted) Bravais lattice of equal
        particles (graded springs make the affine deformation unbalanced).
    """
    return structure.kind == "random" or structure.delta > 0.0 or structure.polydisperse


def calibrate_chi(structure, bonds, rest, *, Y_target=None, Y=None, method="linear",
                  strain=1e-3, weights=None):
    """Spring constant chi for which the network modulus Y_MD equals ``Y_target``.

    Y_MD is linear in chi, so one measurement at chi = 1 N/m suffices. Lattices without delta use
    the closed form, others the relaxed modulus (``method``, see ``network_modulus``).

    Parameters
    ----------
    structure : lattice.Structure
        The starting structure.
    bonds : array_like, shape (M, 2), int
        Its bonds.
    rest : array_like, shape (M,)
        Rest lengths [m].
    Y_target : float, optional
        Target modulus [Pa]; default (None): the composite modulus Y~ of eqn 31 for the host
        modulus ``Y`` and structure.eta.
    Y : float, optional
        Host modulus [Pa], used when Y_target is None.
    method : {"linear", "lbfgs"}, optional
        As ``network_modulus``.
    strain : float, optional
        As ``network_modulus``.
    weights : array_like, shape (M,), optional
        The bond grading [1] (``bond_weights``), held fixed: bond b gets chi weights[b].

    Returns
    -------
    chi : float
        Spring constant [N/m].
    Y_MD : float
        Network modulus at that chi [Pa].

    Raises
    ------
    ValueError
        When neither Y_target nor Y is given, or Y_target <= 0.
    RuntimeError
        When the network has no uniaxial stiffness.
    """
    if Y_target is None:
        if Y is None:
            raise ValueError("calibrate_chi needs Y_target [Pa] or the host modulus Y [Pa]")
        from .theory import composite_modulus
        Y_target = composite_modulus(Y=Y, eta=structure.eta)
    if not Y_target > 0:
        raise ValueError(f"Y_target must be > 0 Pa, got {Y_target!r}")
    y1 = network_modulus(structure.positions, structure.box, bonds, rest, chi=1.0,
                         relax=needs_relaxation(structure), strain=strain, method=method,
                         weights=weights)
    if not y1 > 0:
        raise RuntimeError(f"network has no uniaxial stiffness (Y_MD per unit chi = {y1})")
    chi = Y_target / y1
    return chi, chi * y1

