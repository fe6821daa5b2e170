"""Steep repulsive core that keeps the hard inclusions apart at contact.

The paper's inclusions are hard spheres of diameter sigma; the springs and the dipoles alone do not
stop two particles from passing through each other (dipolar clamping, Appendix A, pulls head-to-tail
pairs together). This term is a shifted-force power law in the surface gap ``h = r - sigma`` that
acts only inside a thin skin ``h < w = skin * sigma``:

    U(h) = eps_c [ (w/h)^n - 1 - n (1 - h/w) ],      eps_c = F_c w / n,
    f(h) = -dU/dr = F_c [ (w/h)^(n+1) - 1 ]          (repulsive, along r_ij),

so energy and force vanish continuously at the skin (no impulse when a pair enters), and the energy
diverges at contact (h -> 0): a pair can never cross r = sigma under any finite force. A pair
pressed together by a force f sits at the gap

    h(f) = w (1 + f / F_c)^(-1/(n+1)),

e.g. with n = 12 and f = 10 F_c, h = 0.83 w. ``F_c`` is chosen by the force field from the largest
forces that occur (head-to-tail dipolar contact force, spring forces), so every pair stays at
``r >= sigma (1 + skin (1 + f/F_c)^(-1/13))`` with margin (``kernel.forcefield`` documents the
choice). The curvature at gap h is ``k(h) = F_c (n+1)/w (w/h)^(n+2)``: the stability check
(``kernel.solvers``) uses it for the time step when pairs are in contact.

Polydisperse particles (radii R_i, ``CoreParams.radii``): the same law in the gap
h = r - (R_i + R_j) of each pair, with the same skin width w = skin * sigma (sigma the nominal
diameter) and the same F_c for every pair, so the gap under a load is the same function of the
load for every pair. Without radii every pair has contact distance sigma (bit for bit: the
kernel gets R_i = sigma / 2, and sigma/2 + sigma/2 = sigma exactly).

Short ranged: with the paper's spacings (4-6 sigma) almost every step has no pair in range, so the
search is a cell list with cells no smaller than the interaction range, capped at about 2N cells
(the pair test is then a handful of distance checks per particle). Serial and deterministic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from kernel.efv import EFV
from kernel.lattice import close_pairs, min_distance

__all__ = ["CoreParams", "CoreInfo", "repulsion", "repulsion_with_info", "pair_force",
           "pair_energy", "contact_stiffness", "gap_at_force", "outside_range"]


@dataclass(frozen=True)
class CoreParams:
    """Parameters of the repulsive core.

    Parameters
    ----------
    sigma : float
        Inclusion diameter [m] (contact distance); with ``radii``, the nominal diameter that sets
        the skin width.
    force_scale : float
        F_c [N]; the force at which the gap has shrunk to w 2^(-1/(n+1)).
    skin : float, optional
        Range of the core beyond contact, as a fraction of sigma [1] (default 0.01).
    exponent : int, optional
        n [1] of the power law (default 12).
    radii : ndarray, shape (N,), optional
        Per-particle radii of polydisperse inclusions [m] (contact at R_i + R_j), or None: every
        pair at sigma.
    """

    sigma: float
    force_scale: float
    skin: float = 0.01
    exponent: int = 12
    radii: np.ndarray | None = field(default=None, compare=False)

    @property
    def width(self) -> float:
        """Skin width w = skin * sigma [m], the core's range beyond contact (every pair)."""
        return self.skin * self.sigma

    @property
    def r_cut(self) -> float:
        """Range of the core [m]: of the pair of the two largest particles when polydisperse."""
        if self.radii is None:
            return self.sigma * (1.0 + self.skin)
        return float(np.sum(np.sort(self.radii)[-2:])) + self.width

    def contact(self, pairs):
        """Contact distances of pairs.

        Parameters
        ----------
        pairs : array_like, shape (M, 2)
            Particle index pairs.

        Returns
        -------
        float or ndarray, shape (M,)
            sigma (a float) without radii, else R_i + R_j [m].
        """
        if self.radii is None:
            return self.sigma
        pairs = np.asarray(pairs)
        return self.radii[pairs[:, 0]] + self.radii[pairs[:, 1]]

    def pair_r_cut(self, pairs):
        """Range of the core for pairs.

        Parameters
        ----------
        pairs : array_like, shape (M, 2)
            Particle index pairs.

        Returns
        -------
        float or ndarray, shape (M,)
            ``r_cut`` without radii, else R_i + R_j + w [m].
        """
        if self.radii is None:
            return self.r_cut
        return self.contact(pairs) + self.width


@dataclass(frozen=True)
class CoreInfo:
    """What the core saw in one evaluation.

    Parameters
    ----------
    n_contacts : int
        Pairs inside the skin (r < contact + w; monodisperse: r < sigma (1 + skin)).
    n_overlaps : int
        Pairs at or inside contact (never happens in a stable run; energy is then inf).
    min_distance : float
        The smallest pair distance among pairs in range [m] (inf if none).
    min_gap : float, optional
        The smallest gap r - contact among pairs in range [m] (inf if none).
    max_force : float, optional
        The largest core force of any pair [N] (0 if none; inf with an overlap); for polydisperse
        particles the pair at min_distance need not be the most loaded one.
    """

    n_contacts: int
    n_overlaps: int
    min_distance: float
    min_gap: float = math.inf
    max_force: float = 0.0


def _gap(r, params, contact):
    return r - (params.sigma if contact is None else contact)


def _skin(r, params: CoreParams, contact):
    """(gap h [m], skin width w [m], exponent n) of pairs at distance r [m]."""
    return _gap(np.asarray(r, dtype=float), params, contact), params.skin * params.sigma, \
        params.exponent


def _inside(h, w, value):
    """``value`` inside the skin, 0 beyond it, inf at or past contact."""
    return np.where(h <= 0.0, np.inf, np.where(h >= w, 0.0, value))


def pair_energy(r, *, params: CoreParams, contact=None):
    """Core energy U(r) of one pair.

    Parameters
    ----------
    r : float or array_like
        Pair distance(s) [m].
    params : CoreParams
        The core.
    contact : float or array_like, optional
        The pairs' contact distance [m] (default sigma), e.g. ``params.contact(pairs)``.

    Returns
    -------
    float or ndarray
        U [J]: inf at or inside contact, 0 beyond the skin.
    """
    h, w, n = _skin(r, params, contact)
    eps = params.force_scale * w / n
    with np.errstate(divide="ignore", invalid="ignore"):
        return _inside(h, w, eps * ((w / h) ** n - 1.0 - n * (1.0 - h / w)))


def pair_force(r, *, params: CoreParams, contact=None):
    """Core force f(r) = -dU/dr of one pair (positive = repulsive).

    Parameters
    ----------
    r : float or array_like
        Pair distance(s) [m].
    params : CoreParams
        The core.
    contact : float or array_like, optional
        The pairs' contact distance [m] (default sigma), e.g. ``params.contact(pairs)``.

    Returns
    -------
    float or ndarray
        f [N]: inf at or inside contact, 0 beyond the skin.
    """
    h, w, n = _skin(r, params, contact)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _inside(h, w, params.force_scale * ((w / h) ** (n + 1) - 1.0))


def contact_stiffness(r, *, params: CoreParams, contact=None):
    """Core curvature d^2U/dr^2 of one pair, k(h) = F_c (n+1)/w (w/h)^(n+2).

    Parameters
    ----------
    r : float or array_like
        Pair distance(s) [m].
    params : CoreParams
        The core.
    contact : float or array_like, optional
        The pairs' contact distance [m] (default sigma), e.g. ``params.contact(pairs)``.

    Returns
    -------
    float or ndarray
        Stiffness [N/m]: 0 beyond the skin, inf at or inside contact.
    """
    h, w, n = _skin(r, params, contact)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _inside(h, w, params.force_scale * (n + 1) / w * (w / h) ** (n + 2))


def gap_at_force(f, *, params: CoreParams):
    """Surface gap at which the core pushes back with a given force, h(f) = w (1 + f/F_c)^(-1/(n+1)).

    Parameters
    ----------
    f : float or array_like
        Compressive force [N], f >= 0.
    params : CoreParams
        The core.

    Returns
    -------
    float or ndarray
        Gap h [m].
    """
    return params.skin * params.sigma * (1.0 + np.asarray(f, float) / params.force_scale) ** (
        -1.0 / (params.exponent + 1))


@njit(cache=True)
def _core_kernel(pos, box, radii, w, fc, n, n_side, forces, e_part, vir_part, stats):
    """Cell-list loop; pair contact distance radii[i] + radii[j]. forces, e_part (N,),
    vir_part (N,9) are zeroed by the caller; cells are at least as wide as the largest range.

    stats[0] = contacts, stats[1] = overlaps, stats[2] = min distance, stats[3] = min gap,
    stats[4] = max pair force (init 0, 0, inf, inf, 0 by the caller).
    Each pair is handled once (i < j); its energy and virial go to row i (serial: deterministic).
    """
    npart = pos.shape[0]
    eps = fc * w / n
    nx, ny, nz = n_side[0], n_side[1], n_side[2]
    ncell = nx * ny * nz
    head = -np.ones(ncell, dtype=np.int64)
    nxt = -np.ones(npart, dtype=np.int64)
    cidx = np.empty((npart, 3), dtype=np.int64)
    for i in range(npart):
        cx = int(math.floor(pos[i, 0] / box[0] * nx)) % nx
        cy = int(math.floor(pos[i, 1] / box[1] * ny)) % ny
        cz = int(math.floor(pos[i, 2] / box[2] * nz)) % nz
        cidx[i, 0] = cx
        cidx[i, 1] = cy
        cidx[i, 2] = cz
        c = (cx * ny + cy) * nz + cz
        nxt[i] = head[c]
        head[c] = i
    # neighbour offsets: with fewer than 3 cells along an axis, visit each distinct cell once
    for i in range(npart):
        for ox in range(-1, 2):
            if nx < 3 and ox != 0 and (nx == 1 or ox == 1):
                continue
            for oy in range(-1, 2):
                if ny < 3 and oy != 0 and (ny == 1 or oy == 1):
                    continue
                for oz in range(-1, 2):
                    if nz < 3 and oz != 0 and (nz == 1 or oz == 1):
                        continue
                    cx = (cidx[i, 0] + ox) % nx
                    cy = (cidx[i, 1] + oy) % ny
                    cz = (cidx[i, 2] + oz) % nz
                    j = head[(cx * ny + cy) * nz + cz]
                    while j >= 0:
                        if j > i:
                            dx = pos[i, 0] - pos[j, 0]
                            dy = pos[i, 1] - pos[j, 1]
                            dz = pos[i, 2] - pos[j, 2]
                            dx -= box[0] * round(dx / box[0])
                            dy -= box[1] * round(dy / box[1])
                            dz -= box[2] * round(dz / box[2])
                            r2 = dx * dx + dy * dy + dz * dz
                            contact = radii[i] + radii[j]
                            rc = contact + w
                            if r2 < rc * rc:
                                r = math.sqrt(r2)
                                stats[0] += 1.0
                                if r < stats[2]:
                                    stats[2] = r
                                h = r - contact
                                if h < stats[3]:
                                    stats[3] = h
                                if h <= 0.0:
                                    stats[1] += 1.0
                                    e_part[i] = np.inf
                                    stats[4] = np.inf
                                else:
                                    q = w / h
                                    qn = q ** n
                                    e_part[i] += eps * (qn - 1.0 - n * (1.0 - h / w))
                                    f = fc * (qn * q - 1.0)
                                    if f > stats[4]:
                                        stats[4] = f
                                    fr = f / r
                                    fx = fr * dx
                                    fy = fr * dy
                                    fz = fr * dz
                                    forces[i, 0] += fx
                                    forces[i, 1] += fy
                                    forces[i, 2] += fz
                                    forces[j, 0] -= fx
                                    forces[j, 1] -= fy
                                    forces[j, 2] -= fz
                                    vir_part[i, 0] += dx * fx
                                    vir_part[i, 1] += dx * fy
                                    vir_part[i, 2] += dx * fz
                                    vir_part[i, 3] += dy * fx
                                    vir_part[i, 4] += dy * fy
                                    vir_part[i, 5] += dy * fz
                                    vir_part[i, 6] += dz * fx
                                    vir_part[i, 7] += dz * fy
                                    vir_part[i, 8] += dz * fz
                        j = nxt[j]


def _n_side(box, r_cut, n):
    # cells no smaller than the range; at most ~2N cells in total (clearing the cell heads
    # costs O(cells); a larger cell only adds a few distance checks at these densities)
    side = np.maximum(np.floor(box / r_cut).astype(np.int64), 1)
    while side.prod() > max(2 * n, 27) and side.max() > 3:
        side = np.maximum(side * 0.8, 1).astype(np.int64)
        side = np.maximum(side, 1)
    return side


def repulsion_with_info(positions, box, *, params: CoreParams) -> tuple[EFV, CoreInfo]:
    """Core energy, forces and virial, and a contact summary.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Orthorhombic periodic box [m] (minimum image; the core's range must be below half the
        shortest side).
    params : CoreParams
        The core.

    Returns
    -------
    efv : EFV
        Energy [J], forces (N, 3) [N], virial (3, 3) [J].
    info : CoreInfo
        Contacts, overlaps, closest distance and gap, largest force.

    Raises
    ------
    ValueError
        For arrays of the wrong shape, a non-positive box or core parameter, radii of the wrong
        shape, or a core range not below half the shortest box side.
    """
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    box = np.ascontiguousarray(box, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3): got {pos.shape}")
    if box.shape != (3,) or not np.all(box > 0):
        raise ValueError(f"box must be three positive lengths [m]: got {box}")
    if params.sigma <= 0 or params.skin <= 0 or params.force_scale <= 0 or params.exponent < 1:
        raise ValueError(f"core parameters must be positive (exponent >= 1): got {params}")
    npart = pos.shape[0]
    radii = _radii(params, npart)
    if 2.0 * params.r_cut >= box.min():
        raise ValueError(f"core range {params.r_cut:.3e} m must be below half the shortest box "
                         f"side {box.min():.3e} m")
    forces = np.zeros((npart, 3))
    e_part = np.zeros(npart)
    vir_part = np.zeros((npart, 9))
    stats = np.array([0.0, 0.0, np.inf, np.inf, 0.0])
    side = _n_side(box, params.r_cut, npart)
    _core_kernel(pos, box, radii, float(params.skin * params.sigma),
                 float(params.force_scale), int(params.exponent), side, forces, e_part,
                 vir_part, stats)
    energy = float(np.sum(e_part))
    virial = np.sum(vir_part, axis=0).reshape(3, 3)
    info = CoreInfo(int(stats[0]), int(stats[1]), float(stats[2]), float(stats[3]),
                    float(stats[4]))
    return EFV(energy, forces, virial), info


def _radii(params, npart):
    if params.radii is None:
        return np.full(npart, 0.5 * float(params.sigma))    # R_i + R_j = sigma exactly
    radii = np.ascontiguousarray(params.radii, dtype=np.float64)
    if radii.shape != (npart,) or not np.all(radii > 0):
        raise ValueError(f"core radii must be {npart} positive lengths [m] (one per particle), "
                         f"got shape {radii.shape}")
    return radii


def outside_range(positions, box, *, params: CoreParams) -> bool:
    """Whether no pair is inside the core's range.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Orthorhombic periodic box [m] (minimum image; the core's range must be below half the
        shortest side).
    params : CoreParams
        The core.

    Returns
    -------
    bool
        True when every pair has r > R_i + R_j + w (monodisperse: the closest pair beyond r_cut).
    """
    if params.radii is None:
        return min_distance(positions, box) > params.r_cut
    pairs, d = close_pairs(positions, box, params.r_cut)
    r = np.sqrt(np.sum(d * d, axis=1))
    return bool(np.all(r > params.pair_r_cut(pairs)))


def repulsion(positions, box, *, params: CoreParams) -> EFV:
    """Core term as an EFV (module docstring).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Orthorhombic periodic box [m] (minimum image; the core's range must be below half the
        shortest side).
    params : CoreParams
        The core.

    Returns
    -------
    EFV
        Energy [J], forces (N, 3) [N], virial (3, 3) [J].

    Raises
    ------
    ValueError
        For arrays of the wrong shape, a non-positive box or core parameter, radii of the wrong
        shape, or a core range not below half the shortest box side.
    """
    return repulsion_with_info(positions, box, params=params)[0]
