"""Exact small-field limit of the quasi-static strain (``method: linear``, docs/physics.md).

Expansion around the stress-free start (E = 0 equilibrium), to second order in the particle
displacements u (N, 3) [m] and the constant-volume strain eps (L_z = (1 + eps) L_z0,
L_x,y = L_0 / sqrt(1 + eps)), with the dipolar terms (proportional to E^2) to first order::

    E_springs = u.K.u / 2 + eps u.f + eps^2 (a + p) / 2          (kernel.harmonic, K = chi K1)
    E_dip     = E_dip,0 - F.u + eps W                            (F = dipolar forces at the start,
                                                                  W = dE_dip/d eps along the path)

Positions are ``stretched(x0) + u`` in the stretched box (u is measured from the affine image
of the start). The dipolar terms of higher order (u^2 E^2, eps u E^2, ...) change the
equilibrium only at order E^4, relative E^2. Stationarity:

    d/du:   K u + eps f - F = 0           =>  u = K^+ (F - eps f)
    d/deps: u.f + eps (a + p) + W = 0     =>  eps = -(W + f.K^+.F) / (V Y_relaxed),
    V Y_relaxed = a + p - f.K^+.f         (the relaxed modulus of the chi calibration).

W = -(W_el,zz - (W_el,xx + W_el,yy) / 2) = -V (P_z - P_xy)_dip in terms of the dipolar virial
(``kernel.efv``: -dE/dlam = W_zz - (W_xx + W_yy) / 2 at lam = 1). A pressure excess along z
(P_z > P_xy) gives W < 0 and elongation; the head-to-tail attraction (P_z < P_xy) contracts.
f.K^+.F = x_f.F with x_f = K1^+ f1 the calibration's own solution (K1 symmetric), so the strain
needs no solve beyond the calibration's; only the displacement field needs K^+ F.

The split into two parts (both over the same relaxed modulus, so they add up to the strain):

- ``strain_frozen = -W / (V Y_relaxed)``: the dipolar stress anisotropy of the frozen starting
  structure, taken up by the network with its elastic (non-affine) relaxation: the strain if the
  dipolar forces did not move the particles. It equals eqn 55 on a perfect lattice and the
  quasi-static solver's first guess g(1) / Y_MD.
- ``strain_relaxation = -x_f.F / (V Y_relaxed)``: what the dipolar forces add by moving the
  particles within the network (u_F = K^+ F), through the network's coupling of displacements
  to the strain. Zero by symmetry on a Bravais lattice (f = 0 there).

Error estimate (``strain_err``, ``strain_coefficient_err``): per point, from the Ewald
parameters actually used, the displacement field and the CG solves (``kernel.linear_error``).
- Ewald, W: the truncated sums bias W by an intensive stress (the errors of all pairs add with
  one sign). Its mean for uncorrelated positions follows from alpha, r_cut and the k-cut or mesh
  (real-space tail at uniform density; the exact discrete k-sum of one dipole's truncation or
  mesh error times sum mu_i^2); the estimate is ``linear_error.VIRIAL_SAFETY`` times the sum of
  the two magnitudes. Measured (benchmarks/bench_linear_error.py, accuracy 1e-3 .. 1e-6 against
  1e-10, 180 points): actual / estimate up to 0.27 on random structures (the mean field is the
  error), 0.44 on perturbed and 0.67 on perfect lattices, where shells and Bragg peaks scatter
  around the mean field. On a perfect lattice the lattice sums (``kernel.onset``) are an
  independent value: the estimate covers the difference (tests/test_linear.py).
- Ewald, x_f.F: |x_f.dF| <= |x_f| sqrt(N) dF with dF the parameters' estimated RMS force error
  (Cauchy-Schwarz: no assumption on how the force errors correlate; an independent-error model
  fell short by 11x at N = 32768); zero on a perfect lattice (x_f = 0). Measured up to 0.40 of
  the bound.
- CG: the squared energy-norm error of x_f (Hestenes-Stiefel tail) is the error of f.x_f
  (modulus); |e_f.F| <= |e_f|_K |F|_K^+ (Cauchy-Schwarz) for the relaxation term, with
  |F|^2_K^+ = F.K^+.F from the displacement solve (or bounded by F.M^-1.F over the lowest Ritz
  value of the preconditioned K when that solve is skipped).
The boundary conventions' surface terms are exact (no error of their own).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from kernel import springs
from kernel.constants import BOUNDARIES
from kernel.dipolar import depolarisation_factor
from kernel.forcefield import EwaldTuner, Model, evaluate
from kernel.harmonic import network_response
from kernel.linear_error import VIRIAL_SAFETY, relaxation_error, virial_bias

__all__ = ["LinearResult", "linear_strain", "linear_strain_boundaries", "warm_start"]


@dataclass(frozen=True, eq=False)
class LinearResult:
    """Linear-response strain of one model and boundary (SI).

    Parameters
    ----------
    boundary : str
        Boundary convention (one of ``BOUNDARIES``).
    E : float
        The model's field [V/m].
    strain_coefficient, strain_coefficient_err : float
        Sigma / E^2 and its error [m^2/V^2] (NaN at E = 0: the coefficient needs a field).
    strain, strain_err : float
        Strain at the model's E and its error, all parts combined [1].
    strain_frozen, strain_frozen_err : float
        Frozen-structure part -W / (V Y_relaxed) and its error [1] (module docstring).
    strain_relaxation, strain_relaxation_err : float
        Relaxation part -x_f.F / (V Y_relaxed) and its error [1].
    dP_dip : float
        Dipolar P_z - P_xy of the start [Pa].
    Y_relaxed, Y_affine : float
        The network's relaxed and affine constant-volume uniaxial moduli [Pa].
    displacements : ndarray, shape (N, 3), or None
        Displacements at the model's E and the strain, from the affine image of the start [m];
        None when not asked for.
    force_rms_error : float
        Ewald estimate of the RMS force error [N].
    n_force_evals : int
        1, or 0 at E = 0.
    cg_iterations : int
        The relaxation solve shared with the chi calibration plus the displacement solve.
    wall_time : float
        Wall time of this call [s] (the shared calibration solve is timed by the model build).
    status : str
        "converged" (a CG solve that does not converge raises RuntimeError).
    message : str
        What was computed, in words.
    details : dict
        The error budget and the CG data.
    """

    boundary: str
    E: float
    strain_coefficient: float
    strain_coefficient_err: float
    strain: float
    strain_err: float
    strain_frozen: float
    strain_frozen_err: float
    strain_relaxation: float
    strain_relaxation_err: float
    dP_dip: float
    Y_relaxed: float
    Y_affine: float
    displacements: np.ndarray | None
    force_rms_error: float
    n_force_evals: int
    cg_iterations: int
    wall_time: float
    status: str
    message: str
    details: dict = field(default_factory=dict)


def linear_strain(model: Model, *, displacements=True) -> LinearResult:
    """Linear-response strain of ``model`` (its E, boundary, dipoles).

    One dipolar evaluation and, with ``displacements``, one CG solve for the displacement field
    (module docstring). E = 0 gives exactly 0 with no dipolar call (the coefficient is then NaN: it
    needs a field). Mutual induction is allowed: the forces and the virial at the self-consistent
    dipoles are the first derivatives of the variational energy.

    Parameters
    ----------
    model : forcefield.Model
        The model; its start must be force-free.
    displacements : bool, optional
        Also solve for the displacement field (default True).

    Returns
    -------
    LinearResult

    Raises
    ------
    ValueError
        When the start is not a valid expansion point (pairs inside the core's range).
    RuntimeError
        When a CG solve does not converge.
    """
    return _linear(model, (model.boundary,), displacements)[model.boundary]


def linear_strain_boundaries(model: Model, *, boundaries=BOUNDARIES,
                             displacements=True) -> dict[str, LinearResult]:
    """``linear_strain`` for several boundary conventions from ONE dipolar evaluation and one CG.

    The surface term (2 pi / V) D_z M_z^2 (times the prefactor) does not depend on the positions
    (M_z = sum of the fixed dipoles), so F is the same for every boundary and only W changes, by
    (2 pi prefactor M_z^2 / V) dD_z/d eps (zero for the fixed shapes sphere and slab);
    u = K^+ F - eps x_f needs the one solve for K^+ F.

    Parameters
    ----------
    model : forcefield.Model
        The model (its own boundary is one of those computed when listed).
    boundaries : sequence of str, optional
        Boundary conventions (default all ``BOUNDARIES``).
    displacements : bool, optional
        Also solve for the displacement field (default True).

    Returns
    -------
    dict of str to LinearResult
        {boundary: LinearResult}.

    Raises
    ------
    ValueError
        For an empty or unknown boundary list, or a model with mutual induction (the induced
        dipoles depend on the boundary), or a start that is no expansion point.
    """
    boundaries = tuple(boundaries)
    unknown = [b for b in boundaries if b not in BOUNDARIES]
    if unknown or not boundaries:
        raise ValueError(f"unknown boundary {unknown or boundaries!r}; allowed: "
                         f"{', '.join(BOUNDARIES)}")
    if model.induction and model.electrostatics:
        raise ValueError("mutual induction makes the dipoles, hence the forces, depend on the "
                         "boundary: call linear_strain on a model per boundary instead")
    return _linear(model, boundaries, displacements)


def warm_start(model: Model):
    """The linear-response displacement field as a function of the box on the tetragonal path.

    Parameters
    ----------
    model : forcefield.Model
        The model.

    Returns
    -------
    callable or None
        ``u(box) = K^+ F - eps(box) x_f`` [m], (N, 3), with eps = L_z / L_z0 - 1 (u measured from
        the affine image of the start, as ``solvers.solve_quasistatic(initial_displacement=...)``
        takes it); None when there is nothing to relax (no dipoles) or the start is no expansion
        point.
    """
    if not model.electrostatics:
        return None
    try:
        res = linear_strain(model)
    except ValueError:
        return None
    xf = network_response(model.positions0, model.box0, model.bonds, model.rest,
                          weights=model.bond_weights).relaxation
    u_lin, e_lin, lz0 = res.displacements, res.strain, float(model.box0[2])
    return lambda box: u_lin + (e_lin - (float(box[2]) / lz0 - 1.0)) * xf


# ----------------------------------------------------------------------------------------------

def _surface_strain_derivative(box, boundary):
    """dD_z/d eps [1] of a boundary's depolarising factor along the constant-volume path
    (d box/d eps = (-L_x/2, -L_y/2, L_z)); 0 for tin-foil and the fixed shapes."""
    path = np.asarray(box, float) * np.array([-0.5, -0.5, 1.0])
    return float(depolarisation_factor(box, boundary)[1] @ path)


def _aniso(w):
    return float(w[2, 2] - 0.5 * (w[0, 0] + w[1, 1]))


def _zero_field(model, boundaries, t0, displacements):
    y_md = model.Y_MD
    out = {}
    for b in boundaries:
        out[b] = LinearResult(
            boundary=b, E=model.E, strain_coefficient=math.nan, strain_coefficient_err=math.nan,
            strain=0.0, strain_err=0.0, strain_frozen=0.0, strain_frozen_err=0.0,
            strain_relaxation=0.0, strain_relaxation_err=0.0, dP_dip=0.0, Y_relaxed=y_md,
            Y_affine=math.nan, displacements=np.zeros_like(model.positions0) if displacements
            else None, force_rms_error=0.0, n_force_evals=0, cg_iterations=0,
            wall_time=time.perf_counter() - t0, status="converged",
            message="E = 0: no dipoles, the start is the equilibrium (strain exactly 0); the "
                    "coefficient Sigma/E^2 needs a field (NaN)")
    return out


def _displacement_solve(model, net, f_dip, displacements):
    """(K1^+ F [m N] or None, CG iterations, |F|^2 in K1^+ [m N^2] or its bound)."""
    if not displacements:
        # |F|^2 in K1^+ bounded by F.M^-1.F / (lowest Ritz value of M^-1 K1)
        return None, 0, (net.jacobi_norm2(f_dip) / net.ritz_min if net.ritz_min > 0 else 0.0)
    # floor: 1e-13 of the head-to-tail force at the mean spacing per particle (a perfect
    # lattice has F = 0 by symmetry up to rounding)
    d = (model.volume / model.n) ** (1.0 / 3.0)
    floor = 1e-13 * math.sqrt(model.n) * 6.0 * model.prefactor * model.mu_rms ** 2 / d ** 4
    u_f, it_f, _ = net.solve(f_dip, atol=floor)            # K1^+ F [m N]
    return u_f, it_f, float(np.sum(u_f * f_dip))


def _linear(model, boundaries, displacements):
    t0 = time.perf_counter()
    if not model.electrostatics:
        return _zero_field(model, boundaries, t0, displacements)
    x0, box = model.positions0, model.box0
    net = network_response(x0, box, model.bonds, model.rest, weights=model.bond_weights)
    chi = model.chi
    vy = chi * (net.affine - float(np.sum(net.coupling * net.relaxation)))   # V Y_relaxed [J]
    volume = model.volume
    params = EwaldTuner(model).params(box)
    ev = evaluate(model, x0, box, params)
    if ev.core_info.n_contacts > 0:
        raise ValueError(f"the start has {ev.core_info.n_contacts} pair(s) inside the core's "
                         f"range: not a force-free expansion point for the linear response")
    # dipolar forces alone: the spring forces of the stress-free start are rounding, and the core
    # exerts none outside its range
    sp = springs.springs(x0, box, model.bonds, model.rest, chi=chi, weights=model.bond_weights)
    f_dip = ev.forces - sp.forces
    f_dip = f_dip - f_dip.mean(axis=0)        # a net force is an Ewald artefact
    w_model = -_aniso(ev.W_el)                # dE_dip/d eps at the start [J]
    m_z = float(np.sum(ev.mu))
    surface = 2.0 * math.pi * model.prefactor * m_z ** 2 / volume
    w_tinfoil = w_model - surface * _surface_strain_derivative(box, model.boundary)
    coupling_term = float(np.sum(net.relaxation * f_dip))      # f.K^+.F [J]

    # error budget (module docstring, kernel.linear_error)
    n = model.n
    dF = float(getattr(params, "est_force_error", math.nan))
    bias_real, bias_recip = virial_bias(box, params, mu=ev.mu, prefactor=model.prefactor)
    err_w_ewald = VIRIAL_SAFETY * (abs(bias_real) + abs(bias_recip))
    xf = net.relaxation
    err_relax_ewald = relaxation_error(xf, dF)
    err_modulus = chi * net.cg_error2                          # error of V Y_relaxed [J]
    u_f, it_f, f_norm2 = _displacement_solve(model, net, f_dip, displacements)
    err_relax_cg = math.sqrt(max(net.cg_error2, 0.0) * f_norm2)

    out = {}
    for b in boundaries:
        w = (w_model if b == model.boundary
             else w_tinfoil + surface * _surface_strain_derivative(box, b))
        strain_frozen = -w / vy
        strain_relax = -coupling_term / vy
        strain = strain_frozen + strain_relax
        e_frozen = math.hypot(err_w_ewald / vy, abs(strain_frozen) * err_modulus / vy)
        e_relax = math.hypot(math.hypot(err_relax_ewald, err_relax_cg) / vy,
                             abs(strain_relax) * err_modulus / vy)
        e_strain = math.hypot(e_frozen, e_relax)
        u = None
        if u_f is not None:
            u = u_f / chi - strain * xf
        details = {"W_dip": w, "f_K_F": coupling_term, "V_Y_relaxed": vy,
                   "U_el": (ev.U_el + surface * (depolarisation_factor(box, b)[0]
                                                 - depolarisation_factor(box, model.boundary)[0])) / n,
                   "err_virial_ewald": err_w_ewald / vy, "err_relax_ewald": err_relax_ewald / vy,
                   "virial_bias_real": bias_real / vy, "virial_bias_recip": bias_recip / vy,
                   "err_relax_cg": err_relax_cg / vy, "err_modulus_rel": err_modulus / vy,
                   "cg_iterations_relaxation": net.cg_iterations,
                   "cg_iterations_displacements": it_f, "ritz_min": net.ritz_min,
                   "ewald_params": params}
        e2 = model.E ** 2
        out[b] = LinearResult(
            boundary=b, E=model.E, strain_coefficient=strain / e2,
            strain_coefficient_err=e_strain / e2, strain=strain, strain_err=e_strain,
            strain_frozen=strain_frozen, strain_frozen_err=e_frozen,
            strain_relaxation=strain_relax, strain_relaxation_err=e_relax,
            dP_dip=-w / volume, Y_relaxed=vy / volume,
            Y_affine=chi * net.affine_modulus_per_chi, displacements=u, force_rms_error=dF,
            n_force_evals=1, cg_iterations=net.cg_iterations + it_f,
            wall_time=time.perf_counter() - t0, status="converged",
            message=(f"linear response: strain {strain:.4e} +- {e_strain:.1e} (frozen "
                     f"{strain_frozen:.4e}, relaxation {strain_relax:.4e}); "
                     f"{net.cg_iterations} + {it_f} CG iterations"),
            details=details)
    return out
