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

The composite along the path (one site's bonds, the lattice sums, the energy per particle and
the Bloch blocks of the Hessian): ``kernel.lattice_network``.

Units: SI; k in 1/m; force constants in N/m; energies per particle in J.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq, minimize

from kernel.lattice import lattice_min_distance
from kernel.lattice_network import (FLOPPY_TOL, PATH_RANGE, PATH_STEP, LatticeNetwork,
                                    box_k_points, lattice_network, softening_ratio,
                                    spring_blocks, stretch)
from kernel.lattice_sums import dipolar_blocks, reciprocal_cell

__all__ = ["OnsetResult", "LatticeNetwork", "spring_blocks", "softening_ratio", "box_k_points",
           "lattice_network", "onset_field", "linear_onset", "strain_coefficient",
           "ONSET_STATUSES", "ONSET_MODES", "PATH_RANGE",
           "K_GRID", "LONG_WAVELENGTH", "FLOPPY_TOL", "N_CANDIDATES"]


ONSET_MODES = ("none", "bloch", "shear", "fold", "contact")
"""How the branch ends (module docstring)."""

ONSET_STATUSES = ("converged", "unstable")
"""``OnsetResult.status``: the stress-free start is stable for small fields, or unstable at any
field (E_onset = 0)."""

K_GRID = 8
"""Points per reciprocal axis of the Brillouin-zone scan (plus long-wavelength probes and a
local refinement of the softest point at the onset)."""

LONG_WAVELENGTH = 1e-3
"""|k| of the long-wavelength probes in units of the shortest reciprocal vector: the k -> 0
limit depends on the direction of k (the G = 0 term); the k^2 corrections are 1e-6 relative
and the cancellation in T(0) - T(k) costs 1e-10."""

N_CANDIDATES = 24
"""Wavevectors followed along the branch (the softest of the scan at small strain; the
softest of a new scan are added when the scan at the onset finds a softer one)."""

_N_DIRECTIONS = 200
_N_SAMPLES = 32            # geometric samples of the strain along the branch


def _fibonacci_directions(n):
    i = np.arange(n) + 0.5
    z = 1.0 - i / n                       # upper hemisphere: k and -k are one mode
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


# --- the onset --------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class OnsetResult:
    """Where the branch of balances of a perfect lattice loses stability (SI; module docstring).

    Parameters
    ----------
    E_onset : float
        Onset field [V/m] (0: unstable at any field; inf: stable to the end of the path).
    strain_onset : float
        The strain there [1].
    mode : str
        One of ``ONSET_MODES``.
    k_soft : ndarray, shape (3,)
        Wavevector of the soft Bloch mode at the onset [1/m] (NaN for fold, contact, none).
    polarisation : ndarray, shape (3,)
        Its polarisation (NaN for fold, contact, none).
    E_fold : float
        Where the branch itself ends [V/m] (inf if it does not before the path's end; the
        quasi-static solver clamps there when nothing else came first).
    E_linear : float
        The small-strain Bloch onset [V/m] (``linear_onset``).
    strain_coefficient, strain_coefficient_err : float
        Sigma/E^2 at E -> 0 from the lattice sums and its error [m^2/V^2] (``strain_coefficient``).
    boundary : str
        Boundary convention.
    n_k : int
        Wavevectors evaluated.
    wall_time : float
        Wall time [s].
    status : str
        "converged" when the stress-free start is a stable minimum for small fields (the onset, if
        any, is at E_onset > 0); "unstable" when it is unstable at any field E > 0 (E_onset = 0:
        the dipoles soften a floppy mode of the spring network, or the start is already at the end
        of the path).
    message : str
        Says which status and why.
    spring_curvature, dipolar_curvature : float
        The soft mode's curvatures at the stress-free start (lam = 1) [N/m]: e.K0(k).e of the
        springs and e.D(k).e of the dipoles at the field E (it scales as E^2), e = polarisation,
        k = k_soft mapped back to the unstrained lattice (NaN for fold, contact, none). An unstable
        start has spring_curvature ~ 0 (a floppy mode) and dipolar_curvature < 0.
    details : dict
        Branch samples and the like.
    """

    E_onset: float
    strain_onset: float
    mode: str
    k_soft: np.ndarray
    polarisation: np.ndarray
    E_fold: float
    E_linear: float
    strain_coefficient: float
    strain_coefficient_err: float
    boundary: str
    n_k: int
    wall_time: float
    status: str
    message: str
    spring_curvature: float
    dipolar_curvature: float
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
    """The onset of instability along the branch of balances of ``net`` (module docstring).

    The branch is sampled at _N_SAMPLES strains (geometric, from 1e-4 to the path's end); the
    Bloch modes followed are the N_CANDIDATES softest of the scan. At the first sample that is
    unstable the full scan is repeated at the last stable one (a softer point restarts the
    sampling with it among the candidates), the softest wavevector is refined, and the crossing
    is found by Brent's method on the strain.

    Parameters
    ----------
    net : LatticeNetwork
        The perfect lattice (``lattice_network``).
    k_points : array_like, shape (nk, 3), optional
        Only these wavevectors [1/m] (a finite box: ``box_k_points``); default: the Brillouin zone
        of the infinite lattice plus long-wavelength probes.
    refine : bool, optional
        A local search for the softest wavevector at the onset (default True).

    Returns
    -------
    OnsetResult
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
        k_soft = (kf @ reciprocal_cell(net.cell)) / stretch(branch.lam(t_on))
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
    coef, coef_err = strain_coefficient(net)
    e_on = net.E * math.sqrt(f2_on)
    ks, kd = _start_curvatures(net, k_soft, pol, branch.lam(t_on))
    status, message = _verdict(net, e_on, branch.direction * t_on + 0.0, mode, k_soft, pol,
                               ks, kd)
    return OnsetResult(
        E_onset=e_on, strain_onset=branch.direction * t_on + 0.0, mode=mode,
        k_soft=k_soft, polarisation=pol, E_fold=e_fold,
        E_linear=linear_onset(net, coef, k_points=k_points), strain_coefficient=coef,
        strain_coefficient_err=coef_err, boundary=net.boundary, n_k=branch.n_k,
        wall_time=time.perf_counter() - t0, status=status, message=message,
        spring_curvature=ks, dipolar_curvature=kd,
        details={"strain_samples": branch.direction * ts,
                 "field_samples": net.E * np.sqrt([st[0] for st in states]),
                 "direction": branch.direction, "t_max": branch.t_max})


def _start_curvatures(net, k_soft, pol, lam):
    """(e.K0(k).e, e.D(k).e) [N/m] at the stress-free start for the soft mode (k_soft [1/m] at
    the onset's box lam, polarisation e); NaN without a soft mode."""
    if not np.all(np.isfinite(k_soft)):
        return math.nan, math.nan
    k0 = (np.asarray(k_soft, float) * stretch(lam))[None, :]     # the same mode at lam = 1
    e = np.asarray(pol, float)
    ks = spring_blocks(k0, net.bonds, net.rest, chi=net.chi, law=net.law,
                       max_extension=net._ext)[0]
    kd = dipolar_blocks(k0, net.cell, pair=net.pair)[0]
    return float(e @ ks @ e), float(e @ kd @ e)


def _verdict(net, e_on, strain_on, mode, k_soft, pol, ks, kd):
    """(status, message) of an onset search."""
    if e_on > 0.0:
        where = ("stable to the end of the path" if not math.isfinite(e_on) else
                 f"onset ({mode}) at E = {e_on:.4g} V/m, strain {strain_on:+.4g}")
        return "converged", f"the stress-free lattice is stable for small fields; {where}"
    if mode in ("bloch", "shear"):
        kind = ("a floppy mode of the spring network (no stiffness at the start)"
                if abs(ks) <= FLOPPY_TOL * net.chi else f"spring stiffness {ks:.3e} N/m")
        why = (f"the {mode} mode at k = ({', '.join(f'{v:.4g}' for v in k_soft)}) 1/m, "
               f"polarisation ({', '.join(f'{v:+.3f}' for v in pol)}): {kind}, dipolar "
               f"curvature {kd:.3e} N/m at E = {net.E:.4g} V/m (scales as E^2)")
    else:
        why = f"the branch ends at the start ({mode})"
    return "unstable", (f"the stress-free lattice is unstable at any field E > 0 (E_onset = 0): "
                        f"{why}; its Sigma/E^2 is that of a saddle, not of a stable balance")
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


def strain_coefficient(net: LatticeNetwork) -> tuple[float, float]:
    """Sigma/E^2 as E -> 0 from the lattice sums, -U_d'(1) / (U_s''(1) E^2), and its error.

    U_s'' is analytic; U_d' is the five-point difference of the lattice sums with step h =
    PATH_STEP, whose truncation error is O(h^4): the Richardson estimate |c(h) - c(2h)| / 15
    (measured: it predicts the difference to a step of h/4 and to kernel.linear at accuracy
    1e-11 within 2 % on SC, BCC, FCC at ell 0.5 .. 2, where it is 1e-10 .. 4e-9 relative),
    plus the rounding of the energies, bounded by 1e-15 |U_d| per energy (measured below
    1e-16 |U_d|: the differences at h / 2 and h / 4 agree to their h^4 terms) through the
    stencil's weights (18 / 12 per step).

    Parameters
    ----------
    net : LatticeNetwork
        The perfect lattice at field E > 0.

    Returns
    -------
    coefficient : float
        Sigma/E^2 [m^2/V^2].
    error : float
        Its error estimate [m^2/V^2].
    """
    _, s2 = net.springs_path(1.0)
    u, d1, _ = net.dipoles_path(1.0)
    _, d1_wide, _ = net.dipoles_path(1.0, step=2.0 * PATH_STEP)
    scale = 1.0 / (s2 * net.E ** 2)
    rounding = 1.5 * 1e-15 * abs(u) / PATH_STEP
    return -d1 * scale, (abs(d1 - d1_wide) / 15.0 + rounding) * abs(scale)


def _strain_coefficient(net):
    """Sigma/E^2 [m^2/V^2] as E -> 0 (``strain_coefficient`` without its error)."""
    return strain_coefficient(net)[0]


def linear_onset(net: LatticeNetwork, coefficient, *, k_points=None) -> float:
    """Small-strain Bloch onset field.

    E^2 = E_net^2 / max_k mu(k), mu the largest eigenvalue of -(D(k) + c E_net^2 K'(k)) e =
    mu K0(k) e over the zone scan (or ``k_points``), c the strain coefficient; K' = dK/dlam at
    lam = 1 by central differences.

    Parameters
    ----------
    net : LatticeNetwork
        The perfect lattice at field E_net > 0.
    coefficient : float
        Strain coefficient c [m^2/V^2] (``strain_coefficient``).
    k_points : array_like, shape (nk, 3), optional
        Only these wavevectors [1/m]; default the zone scan.

    Returns
    -------
    float
        Onset field [V/m]: 0 when the dipoles and the pre-strain soften a floppy mode of the
        network, inf when no mode softens.
    """
    frac, _ = _scan_points(net, k_points)
    kvecs = frac @ reciprocal_cell(net.cell)
    h = 1e-4
    blocks = [spring_blocks(kvecs / stretch(lam)[None, :], net.bonds * stretch(lam)[None, :],
                            net.rest, chi=net.chi, law=net.law, max_extension=net._ext)
              for lam in (1.0 - h, 1.0, 1.0 + h)]
    k_prime = (blocks[2] - blocks[0]) / (2.0 * h)
    strain = coefficient * net.E ** 2
    mu, _ = softening_ratio(blocks[1], dipolar_blocks(kvecs, net.cell, pair=net.pair)
                            + strain * k_prime)
    top = float(np.max(mu))
    return net.E / math.sqrt(top) if top > 0 else math.inf
