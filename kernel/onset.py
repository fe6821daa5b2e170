"""Onset field of a perfect-lattice composite: where its field-driven balance loses stability.

A perfect Bravais lattice (SC, BCC, FCC, also distorted by ell) stays force-free in a field by
symmetry (every site is a centre of inversion): on the quasi-static tetragonal path
(L_z = lam L_z0, L_x,y = L_0 / sqrt(lam)) its positions follow the box affinely and the balance
P_z = P_xy is the stationary point of the energy per particle along lam,

    u(lam; E) = U_s(lam) + (E / E_ref)^2 U_d(lam),

(springs U_s, dipoles U_d proportional to E^2: mu = 4 pi eps0 R^3 beta E, eqn 15). Read
backwards, every lam on the path is the balance at one field, E^2 = E_ref^2 Phi(lam) with
Phi = -U_s'/U_d': the branch that starts at the stress-free state (lam = 1, E = 0) is a curve in
lam, and the onset is the first point on it where the balance stops being a stable minimum:

- ``bloch``: a lattice mode goes soft. The Hessian at fixed box is block-diagonal in Bloch waves
  u_j = e exp(i k.R_j): 3x3 blocks K(k; lam) (springs, with the bonds' tension at that strain)
  plus Phi D(k; lam) (dipoles). Unstable when the lowest eigenvalue over the Brillouin zone
  crosses zero. ``shear`` is the same at k -> 0: a long-wavelength shear wave, the composite's
  own shear modulus (in a plane normal to the field for BCC and FCC) vanishing, a change of
  shape rather than a contact;
- ``fold``: the box mode. d(Phi)/d(lam) = 0, i.e. d^2u/d lam^2 = 0: beyond this field no
  balance is near, the strain runs away (dipolar clamping on the tetragonal path);
- ``contact``: the affinely strained lattice brings a pair within the core's range while still
  stable: the core holds it from there (status contact of the quasi-static solver);
- ``none``: no instability before the path ends (a finitely extensible chain locks).

At the onset the strain Sigma = lam - 1 is that of the quasi-static solver (exact on perfect
lattices: no relaxation, tests/test_onset.py). The onset of an infinite lattice searches the whole
zone; a periodic box of n_cells^3 cells holds only the k of its own grid (``box_k_points``), so
its onset is the same or higher. For Hookean springs the branch depends on E only through
E^2 mu^2/(eps_m chi r_p^5) (the lattice scales with r_p), so Sigma at onset is a number of the
lattice and ell alone.

The small-strain limit (``linear_onset``): to first order in E^2 the Hessian at the branch is
K0(k) + E^2 [D1(k) + c K'(k)] (c = Sigma/E^2, K' = dK/d lam: the pre-strain's geometric
stiffness), so it first fails at E^2 = 1/max_k(largest eigenvalue mu of -(D1 + c K') e =
mu K0 e): a generalised eigenvalue problem, exact as E -> 0 but off by a relative amount of
order Sigma at the onset.

Lattice sums: ``kernel.lattice_sums`` (Ewald; the dipolar energy per particle and Bloch blocks
D(k) of the infinite lattice). Springs: each bond of one site (both d and -d, half of each per
particle) with its law's U, U', U'' (``kernel.spring_laws``); Bloch block K_b = [U'' n n^T +
(U'/r)(I - n n^T)] (1 - cos k.d). The vacuum conventions add the surface energy 2 pi p D_z / v
per particle (D_z of the box: ``kernel.dipolar.depolarisation_factor``; p = prefactor mu^2).

Units: SI; k in 1/m; force constants in N/m; energies per particle in J.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq, minimize

from kernel.constants import GAMMA
from kernel.dipolar import depolarisation_factor
from kernel.lattice import lattice_min_distance
from kernel.lattice_sums import dipolar_blocks, dipole_sum_zz, primitive_cell, reciprocal_cell
from kernel.space import distortion_scale, minimum_image
from kernel.spring_laws import pair_energy_force

__all__ = ["OnsetResult", "LatticeNetwork", "spring_blocks", "softening_ratio", "box_k_points",
           "lattice_network", "onset_field", "linear_onset", "ONSET_MODES", "PATH_RANGE",
           "K_GRID", "LONG_WAVELENGTH", "FLOPPY_TOL", "N_CANDIDATES"]

ONSET_MODES = ("none", "bloch", "shear", "fold", "contact")
"""How the branch ends (module docstring)."""

K_GRID = 8
"""Points per reciprocal axis of the Brillouin-zone scan (plus long-wavelength probes and a
local refinement of the softest point at the onset)."""

LONG_WAVELENGTH = 1e-3
"""|k| of the long-wavelength probes in units of the shortest reciprocal vector: the k -> 0
limit depends on the direction of k (the G = 0 term); the k^2 corrections are 1e-6 relative
and the cancellation in T(0) - T(k) costs 1e-10."""

FLOPPY_TOL = 1e-10
"""A spring block with an eigenvalue below this fraction of its largest is singular (a floppy
mode: SC's network has chain-sliding modes of zero stiffness at the M points of its zone)."""

PATH_RANGE = (0.1, 4.0)
"""The lam range searched at most: 90 % compression to 300 % extension (far beyond the
validity of any spring law here)."""

N_CANDIDATES = 24
"""Wavevectors followed along the branch (the softest of the scan at small strain; the
softest of a new scan are added when the scan at the onset finds a softer one)."""

_N_DIRECTIONS = 200
_PATH_STEP = 2e-3          # finite-difference step in lam of the dipolar path derivatives
_N_SAMPLES = 32            # geometric samples of the strain along the branch


def spring_blocks(kvecs, bonds, rest, *, chi, law="hookean", max_extension=None):
    """Bloch blocks K(k) [N/m] of a spring network whose site has the bond vectors ``bonds``
    (m, 3) [m] (both d and -d) with rest lengths ``rest`` (m,) [m]: sum_b [U'' n n^T +
    (U'/r)(I - n n^T)] (1 - cos k.d_b) with the law's tension U' and stiffness U'' (chi, law,
    max_extension as ``kernel.spring_laws.pair_energy_force``); (nk, 3, 3)."""
    bonds = np.asarray(bonds, float)
    r = np.linalg.norm(bonds, axis=1)
    _, du, d2u = pair_energy_force(r, rest, chi=chi, law=law, max_extension=max_extension)
    n = bonds / r[:, None]
    nn = n[:, :, None] * n[:, None, :]
    block = (d2u - du / r)[:, None, None] * nn + (du / r)[:, None, None] * np.eye(3)
    w = 2.0 * np.sin(0.5 * np.atleast_2d(kvecs) @ bonds.T) ** 2      # 1 - cos, exact at small k
    return np.einsum("kb,bac->kac", w, block)


def softening_ratio(k_blocks, d_blocks):
    """Largest eigenvalue mu (nk,) of -D e = mu K e for positive semi-definite K, and its
    eigenvector e (nk, 3) (unit norm). Where K is singular (eigenvalue below FLOPPY_TOL of its
    largest: a floppy mode) mu is inf if D is negative somewhere on the null space of K (any
    field destabilises it) and the largest ratio on the rest otherwise."""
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
    """The Bloch wavevectors (nk, 3) [1/m] of a periodic box of n_cells^3 conventional cells:
    k_a = 2 pi m_a / L_a on the grid of the sites (SC: n_cells values per axis, BCC and FCC
    2 n_cells); k = 0 excluded, vectors equal to a reciprocal lattice vector (translations) are
    dropped by the onset search."""
    per_axis = n_cells * (1 if kind == "sc" else 2)
    m = np.arange(per_axis)
    grid = np.stack(np.meshgrid(m, m, m, indexing="ij"), axis=-1).reshape(-1, 3)[1:]
    grid = grid - per_axis * (grid > per_axis // 2)
    return 2.0 * math.pi * grid / np.asarray(box, float)[None, :]


def _fibonacci_directions(n):
    i = np.arange(n) + 0.5
    z = 1.0 - i / n                       # upper hemisphere: k and -k are one mode
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


# --- the lattice composite along the path -----------------------------------------------------

def _stretch(lam):
    return np.array([lam ** -0.5, lam ** -0.5, lam])


@dataclass(frozen=True, eq=False)
class LatticeNetwork:
    """A perfect lattice composite as the onset needs it (SI): kind, cell (3, 3) primitive
    vectors [m], box (3,) the periodic box (its shape sets D_z of the vacuum conventions),
    bonds (m, 3) [m] and rest (m,) [m] one site's bonds, chi [N/m], law, max_extension,
    pair = prefactor mu^2 [J m^3] at the field E [V/m], boundary, r_core [m] the core's range,
    r_p [m], ell. ``lattice_network(model)`` builds it from a ``forcefield.Model``."""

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
        """(U_s', U_s'') [J] per particle along the path at lam (analytic)."""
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

    def dipoles_path(self, lam, step=_PATH_STEP):
        """(U_d, U_d', U_d'') [J] per particle at the field E along the path at lam: the lattice
        sum plus the boundary's surface term, five-point differences in lam (truncation
        ~step^4, rounding ~1e-16/step^2 of U_d; near ell = 1 U_d' is ~100 times smaller than
        U_d, which a three-point stencil would resolve only to 1e-4)."""
        lams = lam * (1.0 + step * np.arange(-2.0, 3.0))
        u = np.array([self._dipole_energy(x) for x in lams])
        h = lam * step
        d1 = (u[0] - 8.0 * u[1] + 8.0 * u[3] - u[4]) / (12.0 * h)
        d2 = (-u[0] + 16.0 * u[1] - 30.0 * u[2] + 16.0 * u[3] - u[4]) / (12.0 * h * h)
        return float(u[2]), float(d1), float(d2)

    def _dipole_energy(self, lam):
        s = _stretch(lam)
        u = -0.5 * self.pair * dipole_sum_zz(self.cell * s[None, :])
        if self.boundary != "tinfoil":
            dz = depolarisation_factor(self.box * s, self.boundary)[0]
            u += 2.0 * math.pi * self.pair * dz / self.volume
        return u

    @property
    def _ext(self):
        return None if self.law == "hookean" else self.max_extension

    def hessian_blocks(self, kvecs, lam, field2):
        """Bloch blocks of the full Hessian at lam and (E'/E)^2 = field2, (nk, 3, 3) [N/m]."""
        s = _stretch(lam)
        return (spring_blocks(kvecs, self.bonds * s[None, :], self.rest, chi=self.chi,
                              law=self.law, max_extension=self._ext)
                + field2 * dipolar_blocks(kvecs, self.cell * s[None, :], pair=self.pair))

    def lowest_curvature(self, kfrac, lam, field2):
        """Lowest eigenvalue of the Hessian blocks over chi * sum_b (1 - cos k.d_b) (a positive
        weight with the same k^2 behaviour: the value stays finite as k -> 0), at wavevectors
        given in reciprocal-cell coordinates of the unstrained lattice (they stretch with the
        box), (nk,) and the eigenvectors (nk, 3)."""
        s = _stretch(lam)
        kvecs = (np.atleast_2d(kfrac) @ reciprocal_cell(self.cell)) / s[None, :]
        vals, vecs = np.linalg.eigh(self.hessian_blocks(kvecs, lam, field2))
        weight = self.chi * np.sum(2.0 * np.sin(0.5 * kvecs @ (self.bonds * s[None, :]).T) ** 2,
                                   axis=1)
        return vals[:, 0] / weight, vecs[:, :, 0]

    def path_limits(self):
        """(lam_lo, lam_hi) within PATH_RANGE: where the affinely strained lattice keeps every
        pair beyond the core's range and every finitely extensible bond below its contour
        length."""
        def ok(lam):
            d = lattice_min_distance(self.kind, r_p=self.r_p, ell=self.ell * lam ** 1.5)
            if not d > self.r_core:
                return False
            if self.law == "hookean":
                return True
            r = np.linalg.norm(self.bonds * _stretch(lam)[None, :], axis=1)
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
    """The ``LatticeNetwork`` of a ``forcefield.Model`` of a perfect lattice (its bonds from
    particle 0, its chi, spring law, bare dipoles at its E, core range); ``boundary`` defaults
    to the model's. ValueError for random or displaced structures, E = 0 or induction."""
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


# --- the onset --------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class OnsetResult:
    """Where the branch of balances of a perfect lattice loses stability (SI; module docstring).

    E_onset [V/m] (0: unstable at any field; inf: stable to the end of the path); strain_onset
    [1] the strain there; mode in ONSET_MODES; k_soft (3,) [1/m] and polarisation (3,) of the
    soft Bloch mode at the onset (NaN for fold, contact, none); E_fold [V/m] where the branch
    itself ends (inf if it does not before the path's end; the quasi-static solver clamps there
    when nothing else came first); E_linear [V/m] the small-strain Bloch onset
    (``linear_onset``); strain_coefficient [m^2/V^2] Sigma/E^2 at E -> 0 from the lattice sums;
    boundary; n_k wavevectors evaluated; wall_time [s]; details: branch samples and the like.
    """

    E_onset: float
    strain_onset: float
    mode: str
    k_soft: np.ndarray
    polarisation: np.ndarray
    E_fold: float
    E_linear: float
    strain_coefficient: float
    boundary: str
    n_k: int
    wall_time: float
    details: dict = field(default_factory=dict)


class _Branch:
    """The balances along the path from lam = 1 in the direction the dipoles push."""

    def __init__(self, net: LatticeNetwork):
        self.net = net
        _, d1, _ = net.dipoles_path(1.0)
        self.direction = -1.0 if d1 > 0 else 1.0      # dU_d/dlam > 0: the dipoles contract
        lo, hi = net.path_limits()
        end = hi if self.direction > 0 else lo
        self.t_max = abs(end - 1.0)
        # what ends the path: a pair reaching the core, or a chain locking (or neither)
        beyond = lattice_min_distance(net.kind, r_p=net.r_p,
                                      ell=net.ell * (end * (1.0 + 1e-6 * self.direction)) ** 1.5)
        self.limit = "contact" if beyond <= net.r_core * (1.0 + 1e-6) else "none"
        self.n_k = 0

    def lam(self, t):
        return 1.0 + self.direction * t

    def state(self, t):
        """(field2 = (E'/E)^2 of the balance at strain t along the direction, box-mode
        stiffness [J])."""
        lam = self.lam(t)
        s1, s2 = self.net.springs_path(lam)
        _, d1, d2 = self.net.dipoles_path(lam)
        if d1 * self.direction >= 0.0:          # the dipoles no longer push this way
            return math.inf, math.inf
        f2 = -s1 / d1
        return f2, s2 + f2 * d2

    def curvature(self, t, kfrac):
        f2, _ = self.state(t)
        self.n_k += len(kfrac)
        return self.net.lowest_curvature(kfrac, self.lam(t), f2)


def _scan_points(net, k_points):
    """Candidate wavevectors in reciprocal-cell coordinates: the box's (k_points [1/m]) or the
    zone scan and the long-wavelength probes; and the flags marking the probes."""
    recip = reciprocal_cell(net.cell)
    if k_points is not None:
        frac = np.atleast_2d(np.asarray(k_points, float)) @ net.cell.T / (2.0 * math.pi)
        frac = frac[np.max(np.abs(frac - np.round(frac)), axis=1) > 1e-9]   # k = G: translations
        return frac, np.zeros(len(frac), bool)
    m = np.arange(K_GRID) / K_GRID
    grid = np.stack(np.meshgrid(m, m, m, indexing="ij"), axis=-1).reshape(-1, 3)[1:]
    grid = grid - np.round(grid)
    kscale = float(np.min(np.linalg.norm(recip, axis=1)))
    probes = (LONG_WAVELENGTH * kscale * _fibonacci_directions(_N_DIRECTIONS)) @ net.cell.T / (
        2.0 * math.pi)
    return np.concatenate([grid, probes]), np.r_[np.zeros(len(grid), bool),
                                                  np.ones(len(probes), bool)]


def _refine(branch, t, start, is_probe):
    """Nelder-Mead on the softest mode's wavevector at strain t (directions only for a
    long-wavelength probe): the wavevector in reciprocal-cell coordinates."""
    if is_probe:
        length = float(np.linalg.norm(start))
        d0 = start / length
        x0 = np.array([math.acos(float(np.clip(d0[2], -1.0, 1.0))), math.atan2(d0[1], d0[0])])

        def to_frac(x):
            return length * np.array([math.sin(x[0]) * math.cos(x[1]),
                                      math.sin(x[0]) * math.sin(x[1]), math.cos(x[0])])
    else:
        x0 = np.asarray(start, float)
        floor = 1e-6

        def to_frac(x):
            n = float(np.linalg.norm(x))
            return x if n > floor else floor * (x / n if n > 0 else np.array([0.0, 0.0, 1.0]))
    res = minimize(lambda x: float(branch.curvature(t, to_frac(x)[None, :])[0][0]), x0,
                   method="Nelder-Mead", options={"xatol": 1e-5, "fatol": 1e-12, "maxiter": 300})
    return to_frac(res.x)


def onset_field(net: LatticeNetwork, *, k_points=None, refine=True) -> OnsetResult:
    """The onset of instability along the branch of balances of ``net`` (module docstring):
    the Brillouin zone of the infinite lattice, or only ``k_points`` (nk, 3) [1/m] (a finite
    box: ``box_k_points``); ``refine``: a local search for the softest wavevector at the onset.

    The branch is sampled at _N_SAMPLES strains (geometric, from 1e-4 to the path's end); the
    Bloch modes followed are the N_CANDIDATES softest of the scan. At the first sample that is
    unstable the full scan is repeated at the last stable one (a softer point restarts the
    sampling with it among the candidates), the softest wavevector is refined, and the crossing
    is found by Brent's method on the strain.
    """
    t0 = time.perf_counter()
    branch = _Branch(net)
    frac, probe = _scan_points(net, k_points)
    t_first = min(1e-4, 0.5 * branch.t_max)
    ts = np.geomspace(t_first, branch.t_max * (1.0 - 1e-9), _N_SAMPLES)
    states = [branch.state(t) for t in ts]
    fold_t = _fold(branch, ts, states)
    values, _ = branch.curvature(t_first, frac)
    cand = np.argsort(values)[:N_CANDIDATES] if k_points is None else np.arange(len(frac))

    def softest(t, idx):
        return float(np.min(branch.curvature(t, frac[idx])[0]))

    t_bloch = math.inf
    for _ in range(3):      # restarts when a full scan finds a softer point than the candidates
        j = next((i for i, t in enumerate(ts) if t > fold_t or not math.isfinite(states[i][0])
                  or softest(t, cand) <= 0.0), None)
        if j is None or ts[j] > fold_t or not math.isfinite(states[j][0]):
            break                               # stable up to the fold or the path's end
        t_lo = ts[j - 1] if j > 0 else 0.0
        if t_lo > 0.0 and k_points is None:
            full, _ = branch.curvature(t_lo, frac)
            if np.min(full) <= 0.0:
                cand = np.union1d(cand, np.argsort(full)[:N_CANDIDATES])
                continue
        t_bloch = _crossing(lambda t: softest(t, cand), t_lo, ts[j])
        if refine and k_points is None and t_bloch > 0.0:
            vals, _ = branch.curvature(t_bloch, frac[cand])
            best = cand[int(np.argmin(vals))]
            kf = _refine(branch, t_bloch, frac[best], bool(probe[best]))
            frac = np.concatenate([frac, kf[None, :]])
            probe = np.r_[probe, probe[best]]
            cand = np.r_[cand, len(frac) - 1]
            if t_lo > 0.0 and softest(t_lo, cand) <= 0.0:
                continue                        # the refined point was soft earlier: restart
            t_bloch = _crossing(lambda t: softest(t, cand), t_lo, t_bloch)
        break
    if t_bloch <= fold_t and math.isfinite(t_bloch):
        t_on = t_bloch
        vals, vecs = branch.curvature(max(t_on, t_first), frac[cand])
        i = int(np.argmin(vals))
        kf = frac[cand][i]
        k_soft = (kf @ reciprocal_cell(net.cell)) / _stretch(branch.lam(t_on))
        pol = vecs[i]
        mode = "shear" if probe[cand][i] or np.linalg.norm(kf) < 2e-2 else "bloch"
    else:
        k_soft = pol = np.full(3, np.nan)
        t_on, mode = fold_t, "fold"
        if not math.isfinite(fold_t):
            t_on = next((t for t, st in zip(ts, states) if not math.isfinite(st[0])), branch.t_max)
            mode = "contact" if t_on == branch.t_max and branch.limit == "contact" else "none"
    f2_on = branch.state(t_on)[0] if t_on > 0.0 else 0.0
    e_fold = net.E * math.sqrt(branch.state(fold_t)[0]) if math.isfinite(fold_t) else math.inf
    coef = _strain_coefficient(net)
    return OnsetResult(
        E_onset=net.E * math.sqrt(f2_on), strain_onset=branch.direction * t_on, mode=mode,
        k_soft=k_soft, polarisation=pol, E_fold=e_fold,
        E_linear=linear_onset(net, coef, k_points=k_points), strain_coefficient=coef,
        boundary=net.boundary, n_k=branch.n_k, wall_time=time.perf_counter() - t0,
        details={"strain_samples": branch.direction * ts,
                 "field_samples": net.E * np.sqrt([st[0] for st in states]),
                 "direction": branch.direction, "t_max": branch.t_max})


def _fold(branch, ts, states):
    """The strain t where the box-mode stiffness of the branch first reaches zero (inf if it
    does not along the samples)."""
    for i, (t, (f2, stiff)) in enumerate(zip(ts, states)):
        if not math.isfinite(f2):
            return math.inf
        if stiff <= 0.0:
            lo = ts[i - 1] if i > 0 else 0.0
            return _crossing(lambda x: branch.state(x)[1], lo, t)
    return math.inf


def _crossing(fn, lo, hi):
    """The first zero of fn in [lo, hi] by Brent (fn(lo) > 0 >= fn(hi)); lo itself when fn
    is not positive there (0 when lo = 0: unstable as soon as the field is on)."""
    if lo == 0.0:
        lo = 1e-12
        if not fn(lo) > 0.0:
            return 0.0                # unstable at any field
    if not fn(lo) > 0.0:
        return lo
    if fn(hi) > 0.0:
        return hi
    return brentq(fn, lo, hi, xtol=1e-10 * max(hi, 1e-6), rtol=1e-10)


def _strain_coefficient(net):
    """Sigma/E^2 [m^2/V^2] as E -> 0: -U_d'(1) / (U_s''(1) E^2)."""
    _, s2 = net.springs_path(1.0)
    _, d1, _ = net.dipoles_path(1.0)
    return -d1 / s2 / net.E ** 2


def linear_onset(net: LatticeNetwork, coefficient, *, k_points=None) -> float:
    """Small-strain Bloch onset [V/m]: E^2 = E_net^2 / max_k mu(k), mu the largest eigenvalue
    of -(D(k) + c E_net^2 K'(k)) e = mu K0(k) e over the zone scan (or ``k_points``), c the
    strain coefficient [m^2/V^2]; K' = dK/dlam at lam = 1 by central differences. 0 when the
    dipoles and the pre-strain soften a floppy mode of the network."""
    frac, _ = _scan_points(net, k_points)
    kvecs = frac @ reciprocal_cell(net.cell)
    h = 1e-4
    blocks = [spring_blocks(kvecs / _stretch(lam)[None, :], net.bonds * _stretch(lam)[None, :],
                            net.rest, chi=net.chi, law=net.law, max_extension=net._ext)
              for lam in (1.0 - h, 1.0, 1.0 + h)]
    k_prime = (blocks[2] - blocks[0]) / (2.0 * h)
    strain = coefficient * net.E ** 2
    mu, _ = softening_ratio(blocks[1], dipolar_blocks(kvecs, net.cell, pair=net.pair)
                            + strain * k_prime)
    top = float(np.max(mu))
    return net.E / math.sqrt(top) if top > 0 else math.inf
