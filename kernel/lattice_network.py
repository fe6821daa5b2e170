"""A perfect-lattice composite along the quasi-static tetragonal path, as the onset search needs
it (``kernel.onset``): one site's bonds and spring law, the dipoles' lattice sums, the energy per
particle along the path and the Bloch blocks of the Hessian at any wavevector.

The path: L_z = lam L_z0, L_x,y = L_0 / sqrt(lam); the positions of a perfect Bravais lattice
follow the box affinely (every site is a centre of inversion, so no internal relaxation).

Lattice sums: ``kernel.lattice_sums`` (Ewald; the dipolar energy per particle and Bloch blocks
D(k) of the infinite lattice). Springs: each bond of one site (both d and -d, half of each per
particle) with its law's U, U', U'' (``kernel.spring_laws``); Bloch block K_b = [U'' n n^T +
(U'/r)(I - n n^T)] (1 - cos k.d). The vacuum conventions add the surface energy 2 pi p D_z / v
per particle (D_z of the box: ``kernel.dipolar.depolarisation_factor``; p = prefactor mu^2).

Units: SI; k in 1/m; force constants in N/m; energies per particle in J.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kernel.constants import GAMMA
from kernel.dipolar import depolarisation_factor
from kernel.lattice import lattice_min_distance
from kernel.lattice_sums import dipolar_blocks, dipole_sum_zz, primitive_cell, reciprocal_cell
from kernel.space import distortion_scale, minimum_image
from kernel.spring_laws import pair_energy_force

__all__ = ["LatticeNetwork", "lattice_network", "spring_blocks", "softening_ratio",
           "box_k_points", "stretch", "FLOPPY_TOL", "PATH_RANGE", "PATH_STEP"]

FLOPPY_TOL = 1e-10
"""A spring block with an eigenvalue below this fraction of its largest is singular (a floppy
mode: SC's network has chain-sliding modes of zero stiffness at the M points of its zone)."""

PATH_RANGE = (0.1, 4.0)
"""The lam range searched at most: 90 % compression to 300 % extension (far beyond the
validity of any spring law here)."""

PATH_STEP = 2e-3
"""Relative finite-difference step in lam of the dipolar path derivatives (``dipoles_path``)."""


def spring_blocks(kvecs, bonds, rest, *, chi, law="hookean", max_extension=None):
    """Bloch blocks K(k) of a spring network given by one site's bonds.

    K(k) = sum_b [U'' n n^T + (U'/r)(I - n n^T)] (1 - cos k.d_b) with the law's tension U' and
    stiffness U''.

    Parameters
    ----------
    kvecs : array_like, shape (nk, 3) or (3,)
        Wavevectors [1/m].
    bonds : array_like, shape (m, 3)
        The site's bond vectors [m] (both d and -d).
    rest : array_like, shape (m,)
        Rest lengths [m].
    chi : float
        Spring constant [N/m].
    law : str, optional
        Spring law (``kernel.spring_laws.pair_energy_force``).
    max_extension : float or None, optional
        Contour length / rest length [1] of fene and langevin bonds.

    Returns
    -------
    ndarray, shape (nk, 3, 3)
        K(k) [N/m].
    """
    bonds = np.asarray(bonds, float)
    r = np.linalg.norm(bonds, axis=1)
    _, du, d2u = pair_energy_force(r, rest, chi=chi, law=law, max_extension=max_extension)
    n = bonds / r[:, None]
    nn = n[:, :, None] * n[:, None, :]
    block = (d2u - du / r)[:, None, None] * nn + (du / r)[:, None, None] * np.eye(3)
    w = 2.0 * np.sin(0.5 * np.atleast_2d(kvecs) @ bonds.T) ** 2      # 1 - cos, exact at small k
    return np.einsum("kb,bac->kac", w, block)


def softening_ratio(k_blocks, d_blocks):
    """Largest ratio mu of dipolar softening to spring stiffness, -D e = mu K e, per wavevector.

    Where K is singular (eigenvalue below FLOPPY_TOL of its largest: a floppy mode) mu is inf if D
    is negative somewhere on the null space of K (any field destabilises it) and the largest ratio
    on the rest otherwise.

    Parameters
    ----------
    k_blocks : array_like, shape (nk, 3, 3)
        Spring blocks K(k), positive semi-definite [N/m].
    d_blocks : array_like, shape (nk, 3, 3)
        Dipolar blocks D(k) [N/m].

    Returns
    -------
    mu : ndarray, shape (nk,)
        Largest eigenvalue [1] (inf for a destabilised floppy mode).
    e : ndarray, shape (nk, 3)
        Its eigenvector, unit norm.
    """
    kv, kw = np.linalg.eigh(np.asarray(k_blocks, float))
    rigid = kv > FLOPPY_TOL * np.maximum(kv[:, -1:], 0.0)
    back = kw * np.where(rigid, 1.0 / np.sqrt(np.where(rigid, kv, 1.0)), 0.0)[:, None, :]
    a = -np.swapaxes(back, -1, -2) @ np.asarray(d_blocks, float) @ back
    vals, vecs = np.linalg.eigh(0.5 * (a + np.swapaxes(a, -1, -2)))
    mu = vals[:, -1].copy()
    e = np.einsum("kab,kb->ka", back, vecs[:, :, -1])
    for i in np.flatnonzero(~np.all(rigid, axis=1)):
        null = kw[i][:, ~rigid[i]]
        dv, dw = np.linalg.eigh(null.T @ d_blocks[i] @ null)
        if dv[0] < 0.0:
            mu[i] = math.inf
            e[i] = null @ dw[:, 0]
    norm = np.linalg.norm(e, axis=1)
    return mu, e / np.where(norm > 0.0, norm, 1.0)[:, None]


def box_k_points(kind, n_cells, box):
    """The Bloch wavevectors of a periodic box of n_cells^3 conventional cells.

    k_a = 2 pi m_a / L_a on the grid of the sites (SC: n_cells values per axis, BCC and FCC
    2 n_cells); k = 0 excluded; vectors equal to a reciprocal lattice vector (translations) are
    dropped by the onset search.

    Parameters
    ----------
    kind : {"sc", "bcc", "fcc"}
        Lattice.
    n_cells : int
        Conventional cells per side.
    box : array_like, shape (3,)
        Periodic box [m].

    Returns
    -------
    ndarray, shape (nk, 3)
        Wavevectors [1/m].
    """
    per_axis = n_cells * (1 if kind == "sc" else 2)
    m = np.arange(per_axis)
    grid = np.stack(np.meshgrid(m, m, m, indexing="ij"), axis=-1).reshape(-1, 3)[1:]
    grid = grid - per_axis * (grid > per_axis // 2)
    return 2.0 * math.pi * grid / np.asarray(box, float)[None, :]


def stretch(lam):
    """Axis factors of the constant-volume tetragonal path.

    Parameters
    ----------
    lam : float
        Stretch L_z / L_z0 along the tetragonal path [1].

    Returns
    -------
    ndarray, shape (3,)
        (lam^-1/2, lam^-1/2, lam) [1].
    """
    return np.array([lam ** -0.5, lam ** -0.5, lam])


@dataclass(frozen=True, eq=False)
class LatticeNetwork:
    """A perfect lattice composite as the onset needs it (SI).

    ``lattice_network(model)`` builds it from a ``forcefield.Model``.

    Parameters
    ----------
    kind : str
        "sc", "bcc" or "fcc".
    cell : ndarray, shape (3, 3)
        Primitive vectors as rows [m].
    box : ndarray, shape (3,)
        The periodic box [m] (its shape sets D_z of the vacuum conventions).
    bonds : ndarray, shape (m, 3)
        One site's bond vectors [m].
    rest : ndarray, shape (m,)
        Their rest lengths [m].
    chi : float
        Spring constant [N/m].
    law : str
        Spring law.
    max_extension : float
        Contour length / rest length [1].
    pair : float
        prefactor mu^2 [J m^3] at the field E.
    E : float
        Field [V/m].
    boundary : str
        Boundary convention.
    r_core : float
        The core's range [m].
    r_p : float
        Cubic lattice constant [m].
    ell : float
        Distortion c/a [1].
    """

    kind: str
    cell: np.ndarray
    box: np.ndarray
    bonds: np.ndarray
    rest: np.ndarray
    chi: float
    law: str
    max_extension: float
    pair: float
    E: float
    boundary: str
    r_core: float
    r_p: float
    ell: float

    @property
    def volume(self) -> float:
        """Volume per particle v [m^3]."""
        return abs(float(np.linalg.det(self.cell)))

    def springs_path(self, lam):
        """Spring energy derivatives per particle along the path (analytic).

        Parameters
        ----------
        lam : float
            Stretch L_z / L_z0 along the tetragonal path [1].

        Returns
        -------
        (float, float)
            (dU_s/dlam, d^2U_s/dlam^2) [J] per particle.
        """
        d = self.bonds
        rho2 = d[:, 0] ** 2 + d[:, 1] ** 2
        z2 = d[:, 2] ** 2
        r = np.sqrt(rho2 / lam + z2 * lam * lam)
        dr2 = -rho2 / lam ** 2 + 2.0 * z2 * lam
        d2r2 = 2.0 * rho2 / lam ** 3 + 2.0 * z2
        r1 = dr2 / (2.0 * r)
        r2 = (d2r2 - 2.0 * r1 * r1) / (2.0 * r)
        _, du, d2u = pair_energy_force(r, self.rest, chi=self.chi, law=self.law,
                                       max_extension=self._ext)
        return 0.5 * float(np.sum(du * r1)), 0.5 * float(np.sum(d2u * r1 * r1 + du * r2))

    def dipoles_path(self, lam, step=PATH_STEP):
        """Dipolar energy per particle and its lam derivatives at the field E along the path.

        The lattice sum plus the boundary's surface term, five-point differences in lam (truncation
        ~step^4, rounding ~1e-16/step^2 of U_d; near ell = 1 U_d' is ~100 times smaller than U_d,
        which a three-point stencil would resolve only to 1e-4).

        Parameters
        ----------
        lam : float
            Stretch L_z / L_z0 along the tetragonal path [1].
        step : float, optional
            Relative finite-difference step in lam (default ``PATH_STEP``).

        Returns
        -------
        (float, float, float)
            (U_d, dU_d/dlam, d^2U_d/dlam^2) [J] per particle.
        """
        lams = lam * (1.0 + step * np.arange(-2.0, 3.0))
        u = np.array([self._dipole_energy(x) for x in lams])
        h = lam * step
        d1 = (u[0] - 8.0 * u[1] + 8.0 * u[3] - u[4]) / (12.0 * h)
        d2 = (-u[0] + 16.0 * u[1] - 30.0 * u[2] + 16.0 * u[3] - u[4]) / (12.0 * h * h)
        return float(u[2]), float(d1), float(d2)

    def _dipole_energy(self, lam):
        s = stretch(lam)
        u = -0.5 * self.pair * dipole_sum_zz(self.cell * s[None, :])
        if self.boundary != "tinfoil":
            dz = depolarisation_factor(self.box * s, self.boundary)[0]
            u += 2.0 * math.pi * self.pair * dz / self.volume
        return u

    @property
    def _ext(self):
        return None if self.law == "hookean" else self.max_extension

    def hessian_blocks(self, kvecs, lam, field2):
        """Bloch blocks of the full Hessian (springs + field2 times dipoles) at lam.

        Parameters
        ----------
        kvecs : array_like, shape (nk, 3)
            Wavevectors in the strained lattice [1/m].
        lam : float
            Stretch L_z / L_z0 along the tetragonal path [1].
        field2 : float
            (E'/E)^2 [1], the dipolar blocks' scale.

        Returns
        -------
        ndarray, shape (nk, 3, 3)
            Hessian blocks [N/m].
        """
        s = stretch(lam)
        return (spring_blocks(kvecs, self.bonds * s[None, :], self.rest, chi=self.chi,
                              law=self.law, max_extension=self._ext)
                + field2 * dipolar_blocks(kvecs, self.cell * s[None, :], pair=self.pair))

    def lowest_curvature(self, kfrac, lam, field2):
        """Lowest Hessian eigenvalue per wavevector, normalised by chi * sum_b (1 - cos k.d_b).

        The weight is positive with the same k^2 behaviour, so the value stays finite as k -> 0.

        Parameters
        ----------
        kfrac : array_like, shape (nk, 3)
            Wavevectors in reciprocal-cell coordinates of the unstrained lattice (they stretch with the
            box) [1].
        lam : float
            Stretch L_z / L_z0 along the tetragonal path [1].
        field2 : float
            (E'/E)^2 [1].

        Returns
        -------
        values : ndarray, shape (nk,)
            Normalised lowest eigenvalues [1].
        vectors : ndarray, shape (nk, 3)
            Their eigenvectors.
        """
        s = stretch(lam)
        kvecs = (np.atleast_2d(kfrac) @ reciprocal_cell(self.cell)) / s[None, :]
        vals, vecs = np.linalg.eigh(self.hessian_blocks(kvecs, lam, field2))
        weight = self.chi * np.sum(2.0 * np.sin(0.5 * kvecs @ (self.bonds * s[None, :]).T) ** 2,
                                   axis=1)
        return vals[:, 0] / weight, vecs[:, :, 0]

    def path_limits(self):
        """The lam range within PATH_RANGE where the affinely strained lattice stays valid.

        Valid: every pair beyond the core's range and every finitely extensible bond below its contour
        length (bisection in log lam towards each end).

        Returns
        -------
        (float, float)
            (lam_lo, lam_hi) [1].
        """
        def ok(lam):
            d = lattice_min_distance(self.kind, r_p=self.r_p, ell=self.ell * lam ** 1.5)
            if not d > self.r_core:
                return False
            if self.law == "hookean":
                return True
            r = np.linalg.norm(self.bonds * stretch(lam)[None, :], axis=1)
            return bool(np.all(r < self.max_extension * self.rest * (1.0 - 1e-9)))
        lims = []
        for far in PATH_RANGE:
            near = 1.0
            if ok(far):
                lims.append(far)
                continue
            for _ in range(50):
                mid = math.sqrt(near * far)
                near, far = (mid, far) if ok(mid) else (near, mid)
            lims.append(near)
        return lims[0], lims[1]


def lattice_network(model, *, boundary=None) -> LatticeNetwork:
    """The ``LatticeNetwork`` of a ``forcefield.Model`` of a perfect lattice.

    Its bonds from particle 0, its chi, spring law, bare dipoles at its E, core range.

    Parameters
    ----------
    model : forcefield.Model
        A perfect SC/BCC/FCC lattice (delta = 0) with E > 0 and no induction.
    boundary : str, optional
        Boundary convention (default the model's).

    Returns
    -------
    LatticeNetwork

    Raises
    ------
    ValueError
        For random or displaced structures, E = 0 (no dipoles) or mutual induction.
    """
    if model.kind not in GAMMA or model.delta != 0.0:
        raise ValueError(f"the onset is computed for perfect lattices (sc, bcc, fcc with "
                         f"delta = 0), got {model.kind!r} with delta = {model.delta!r}")
    if not model.electrostatics:
        raise ValueError("the onset needs dipoles: E > 0 and eps_p != eps_m")
    if model.induction:
        raise ValueError("the onset is computed for the bare dipoles of eqn 15 (induction off)")
    n_cells = round((model.n / GAMMA[model.kind]) ** (1.0 / 3.0))
    r_p = float(model.box0[0]) / n_cells / distortion_scale(model.ell)[0]
    x, box, bonds = model.positions0, model.box0, np.asarray(model.bonds)
    mine = (bonds[:, 0] == 0) | (bonds[:, 1] == 0)
    other = np.where(bonds[mine, 0] == 0, bonds[mine, 1], bonds[mine, 0])
    return LatticeNetwork(
        kind=model.kind, cell=primitive_cell(model.kind, r_p=r_p, ell=model.ell),
        box=np.asarray(box, float), bonds=minimum_image(x[other] - x[0], box),
        rest=np.asarray(model.rest)[mine], chi=model.chi, law=model.spring_law,
        max_extension=model.max_extension, pair=model.prefactor * float(model.mu[0]) ** 2,
        E=model.E, boundary=boundary or model.boundary, r_core=model.core.r_cut, r_p=r_p,
        ell=model.ell)
