"""The composite's force field: springs + dipolar Ewald + repulsive core (paper Sections 3-4).

``build_model`` turns a ``lattice.Structure`` and the material parameters into a frozen ``Model``
(bond network, calibrated spring constant, dipole moments, core, masses); ``evaluate`` returns
the energies, forces and the separate virials of the three terms at any positions and box, from
which the solvers build the pressure tensor (eqns 43-46).

Ewald parameters depend on the box. Every solver changes the box (Appendix B stage 4; the
quasistatic root search), and parameters tuned for another box are stale (espresso issues 2291,
3920: accuracy silently lost after a deformation; r_cut may exceed half a shrunken side).
``EwaldTuner`` retunes (``dipolar.tune``, analytic error estimates, about 0.1-0.2 s) whenever the
box has moved by more than ``retune_rtol`` (default 1 %) in any side since the last tune, or when
r_cut no longer fits the box; in between, the estimated error changes by well under its own
uncertainty, and keeping parameters fixed keeps P_z - P_xy a smooth function of the box for the
root finder.

Units: SI throughout. Dipoles are z-moments (N,) [C m]; energies [J]; forces [N]; virials [J]
in the ``kernel.efv`` convention.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kernel import core, dipolar, dipoles, induction, springs, theory
from kernel.constants import BOUNDARIES
from kernel.efv import EFV

__all__ = ["Model", "Evaluation", "SlowTerms", "build_model", "evaluate", "slow_terms", "combine",
           "EwaldTuner", "force_function", "slow_force_function", "pressure_tensor",
           "DEFAULT_DENSITY", "DEFAULT_ACCURACY"]

DEFAULT_DENSITY = 6020.0
"""Particle mass density [kg/m^3] (BaTiO3, a typical high-permittivity filler)."""

DEFAULT_ACCURACY = 1e-4
"""Relative RMS Ewald force error (``dipolar.force_scale`` units)."""


@dataclass(frozen=True, eq=False)
class Model:
    """Everything that defines the forces of one task (SI).

    Parameters
    ----------
    positions0 : ndarray, shape (N, 3)
        The starting positions [m].
    box0 : ndarray, shape (3,)
        The starting box [m].
    bonds : ndarray, shape (M, 2)
        Bonded pairs.
    rest : ndarray, shape (M,)
        Rest lengths [m].
    chi : float
        Spring constant [N/m].
    Y_MD : float
        The network's constant-volume uniaxial modulus at chi [Pa].
    Y_target : float
        The modulus chi was calibrated to [Pa] (eqn 31 composite modulus by default).
    E : float
        Applied field [V/m].
    mu : ndarray, shape (N,)
        Bare dipoles (eqn 15) [C m].
    prefactor : float
        1/(4 pi eps0 eps_m) [m/F].
    boundary : str
        One of ``BOUNDARIES``.
    accuracy : float
        Relative RMS Ewald force error [1].
    sigma : float
        The nominal diameter [m] (polydisperse: of the particle of mean volume), the length scale
        of the core's skin, of step limits, finite-difference steps and messages.
    mass : float or ndarray, shape (N,)
        Mass per particle [kg] ((N,) when polydisperse).
    core : core.CoreParams
        The repulsive core.
    induction : bool, optional
        Mutual induction (eqn 14) on/off.
    alpha_p : float or ndarray, shape (N,), optional
        Polarisability [C m^2/V] ((N,) when polydisperse).
    eps_m : float, optional
        Matrix relative permittivity [1].
    kind : str, optional
        Structure label (lattice kind).
    eta, ell, delta : float, optional
        Structure labels: volume fraction [1], distortion [1], randomness [sigma].
    el_method : {"ewald", "pme"}, optional
        Plain structure-factor Ewald or smooth PME, ``dipolar.tune``'s method.
    spring_law : str, optional
        Bond law (``spring_laws.SPRING_LAWS``).
    max_extension : float, optional
        Contour length / rest length of fene and langevin bonds [1] (inf for hookean).
    polydispersity : float, optional
        Relative standard deviation of the radius [1].
    radii : ndarray, shape (N,), optional
        Radii [m] (None: every particle sigma / 2).
    bond_weights : ndarray, shape (M,), optional
        The bonds' spring constants are chi bond_weights [1] (``springs.bond_weights``; None: all
        chi).
    """

    positions0: np.ndarray
    box0: np.ndarray
    bonds: np.ndarray
    rest: np.ndarray
    chi: float
    Y_MD: float
    Y_target: float
    E: float
    mu: np.ndarray
    prefactor: float
    boundary: str
    accuracy: float
    sigma: float
    mass: float
    core: core.CoreParams
    induction: bool = False
    alpha_p: float = 0.0
    eps_m: float = 1.0
    kind: str = ""
    eta: float = float("nan")
    ell: float = 1.0
    delta: float = 0.0
    el_method: str = "ewald"
    spring_law: str = "hookean"
    max_extension: float = math.inf
    polydispersity: float = 0.0
    radii: np.ndarray | None = None
    bond_weights: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of particles N."""
        return int(self.positions0.shape[0])

    @property
    def electrostatics(self) -> bool:
        """False when E = 0 (or all mu = 0): no Ewald call is ever made."""
        return bool(np.any(self.mu != 0.0))

    @property
    def volume(self) -> float:
        """Box volume [m^3] (constant in every solver)."""
        return float(np.prod(self.box0))

    @property
    def mu_rms(self) -> float:
        """RMS bare dipole [C m]."""
        return float(np.sqrt(np.mean(self.mu ** 2)))


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Energies, forces and virials of one configuration.

    Parameters
    ----------
    forces : ndarray, shape (N, 3)
        Total forces [N].
    U_spring, U_el, U_core : float
        Spring, dipolar (total dipolar energy, plus the polarisation term with induction) and core
        energies [J].
    W_spring, W_el, W_core : ndarray, shape (3, 3)
        The three virials [J].
    core_info : core.CoreInfo
        What the core saw.
    mu : ndarray, shape (N,)
        The dipoles used [C m] (induced ones with induction).
    params : dipolar.EwaldParams or dipolar.PMEParams, optional
        The dipolar parameters used (None without electrostatics).
    induction_info : dict, optional
        ``induction.induce``'s info (None without induction).
    """

    forces: np.ndarray
    U_spring: float
    U_el: float
    U_core: float
    W_spring: np.ndarray
    W_el: np.ndarray
    W_core: np.ndarray
    core_info: core.CoreInfo
    mu: np.ndarray
    params: object = None
    induction_info: dict | None = None

    @property
    def energy(self) -> float:
        """Total potential energy [J]."""
        return self.U_spring + self.U_el + self.U_core

    @property
    def virial(self) -> np.ndarray:
        """Total configurational virial [J]."""
        return self.W_spring + self.W_el + self.W_core


def build_model(structure, *, E, Y, eps_p, eps_m, boundary, accuracy=DEFAULT_ACCURACY,
                induction=False, density=DEFAULT_DENSITY, chi=None, core_skin=0.02,
                host="slab", el_method="auto", spring_law="hookean",
                max_extension=None) -> Model:
    """Model of one task from a ``lattice.Structure``.

    The core's force scale F_c is twice the head-to-tail contact force 6 prefactor mu^2/sigma^4
    (an infinite chain pulls with about 1.2 times the pair force) or the spring force chi sigma,
    whichever is larger, so a pair pressed by up to 10 F_c keeps a gap above 0.83 of the skin
    (``core.gap_at_force``).

    A polydisperse structure (``structure.polydispersity`` > 0) gives every particle its own
    radius R_i: mu_i = 4 pi eps0 R_i^3 beta E (eqn 15 per particle), alpha_p and the mass per
    particle proportional to R_i^3, the core at contact R_i + R_j, and graded springs
    chi w_b (``springs.bond_weights``; chi calibrated with the weights fixed, so Y_MD is still
    Y~). F_c then takes the largest head-to-tail contact force of any pair,
    6 prefactor mu_a mu_b / (R_a + R_b)^4 of the two largest particles (it grows with both
    radii), and the spring force chi max(w_b) sigma.

    Parameters
    ----------
    structure : lattice.Structure
        Positions, box, sigma, eta, ...
    E : float
        Applied field along z [V/m]; E = 0 gives mu = 0 and no electrostatics at all.
    Y : float
        Host modulus [Pa]; chi is calibrated (``springs.calibrate_chi``) so that the network's
        constant-volume uniaxial modulus equals the composite modulus Y~ of eqn 31.
    eps_p, eps_m : float
        Relative permittivities of particles and matrix [1].
    boundary : str
        One of ``BOUNDARIES``.
    accuracy : float, optional
        Relative RMS Ewald force error (default 1e-4).
    induction : bool, optional
        Mutual induction of eqn 14 (``kernel.induction``), off by default.
    density : float, optional
        Particle mass density [kg/m^3] (default 6020, BaTiO3); mass = density pi sigma^3/6
        (polydisperse: density (4/3) pi R_i^3 per particle).
    chi : float, optional
        Spring constant [N/m] to use instead of the calibration (Y_MD is then measured).
    core_skin : float, optional
        Range of the repulsive core beyond contact, fraction of sigma [1] (default 0.02).
    host : {"slab", "sphere"}, optional
        Dipole model of ``dipoles.dipole_moment`` ("slab", eqn 15, default).
    el_method : {"auto", "ewald", "pme"}, optional
        "auto" (default) takes ``dipolar.choose_method`` (SPME from N = 50 on, measured faster
        there by the force-field benchmark), with or without mutual induction (both methods give
        the field, ``dipolar.field_z``).
    spring_law : {"hookean", "fene", "langevin"}, optional
        Bond law (``kernel.spring_laws``); every law has stiffness chi at the rest length, so the
        calibration is the same for all.
    max_extension : float, optional
        Contour length / rest length of fene and langevin bonds [1] (default
        ``spring_laws.DEFAULT_MAX_EXTENSION``); None for hookean.

    Returns
    -------
    Model

    Raises
    ------
    ValueError
        For an unknown boundary, el_method or spring law, a negative or non-finite E, Y or
        density, Y or density not > 0, an accuracy outside (0, 1), a bad max_extension, or a box
        too small for the bond network.
    """
    _check_model_args(E=E, Y=Y, boundary=boundary, accuracy=accuracy, density=density,
                      el_method=el_method)
    if el_method == "auto":
        el_method = dipolar.choose_method(structure.n)
    net = _spring_network(structure, Y=Y, chi=chi, spring_law=spring_law,
                          max_extension=max_extension)
    sigma = float(structure.sigma)
    mu, alpha_p = dipoles.structure_dipoles(structure, E=E, eps_p=eps_p, eps_m=eps_m, host=host)
    pref = dipoles.prefactor(float(eps_m))
    radii, f_c, mass = _core_scale_and_mass(structure, mu=mu, prefactor=pref, chi=net.chi,
                                            weights=net.weights, density=density)
    return Model(positions0=np.array(structure.positions, float), box0=np.array(structure.box, float),
                 bonds=net.bonds, rest=net.rest, chi=float(net.chi), Y_MD=float(net.Y_MD),
                 Y_target=float(net.Y_target), E=float(E), mu=mu, prefactor=pref,
                 boundary=boundary, accuracy=float(accuracy), sigma=sigma, mass=mass,
                 core=core.CoreParams(sigma=sigma, force_scale=f_c, skin=core_skin, radii=radii),
                 induction=bool(induction), alpha_p=alpha_p, eps_m=float(eps_m),
                 kind=structure.kind, eta=float(structure.eta), ell=float(structure.ell),
                 delta=float(structure.delta), el_method=el_method, spring_law=spring_law,
                 max_extension=net.max_extension, polydispersity=float(structure.polydispersity),
                 radii=radii, bond_weights=net.weights)


def _check_model_args(*, E, Y, boundary, accuracy, density, el_method):
    """Refuse bad scalar arguments of ``build_model`` with a message naming the allowed values."""
    if boundary not in BOUNDARIES:
        raise ValueError(f"unknown boundary {boundary!r}; allowed: {', '.join(BOUNDARIES)}")
    for name, v in (("E", E), ("Y", Y), ("density", density)):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if not Y > 0 or not density > 0:
        raise ValueError(f"Y and density must be > 0: got Y={Y!r} Pa, density={density!r} kg/m^3")
    if not (0 < accuracy < 1):
        raise ValueError(f"accuracy must be a relative force error in (0, 1), got {accuracy!r}")
    if el_method not in ("auto", "ewald", "pme"):
        raise ValueError(f"unknown el_method {el_method!r}; allowed: 'auto', 'ewald', 'pme'")


@dataclass(frozen=True)
class _SpringNetwork:
    """The bonds of a structure with their calibrated (or given) spring constant chi [N/m]."""

    bonds: np.ndarray
    rest: np.ndarray
    weights: np.ndarray | None
    max_extension: float
    chi: float
    Y_MD: float
    Y_target: float


def _spring_network(structure, *, Y, chi, spring_law, max_extension):
    """Bond network, bond weights and chi calibrated to the eqn 31 composite modulus (or, for a
    given chi, the network modulus Y_MD measured at it)."""
    bonds, rest = springs.bond_network(structure)
    weights = springs.bond_weights(structure, bonds)
    max_extension = springs.resolve_max_extension(spring_law, max_extension)
    Y_target = theory.composite_modulus(Y=Y, eta=structure.eta)
    if chi is None:
        chi, Y_MD = springs.calibrate_chi(structure, bonds, rest, Y_target=Y_target,
                                          weights=weights)
    else:
        Y_MD = springs.network_modulus(structure.positions, structure.box, bonds, rest, chi=chi,
                                       relax=springs.needs_relaxation(structure), weights=weights)
    return _SpringNetwork(bonds, rest, weights, max_extension, chi, Y_MD, Y_target)


def _core_scale_and_mass(structure, *, mu, prefactor, chi, weights, density):
    """(radii or None, core force scale F_c [N], mass [kg]) as ``build_model`` documents: F_c is
    twice the largest head-to-tail contact force or the largest spring force chi w_b sigma."""
    sigma = float(structure.sigma)
    if structure.polydisperse:
        radii = np.array(structure.radii, float)
        a, b = np.argsort(radii)[-2:]
        f_dip = 6.0 * prefactor * abs(mu[a] * mu[b]) / (radii[a] + radii[b]) ** 4
        f_c = max(2.0 * f_dip, chi * float(np.max(weights)) * sigma)
        mass = density * (4.0 / 3.0) * math.pi * radii ** 3
        return radii, f_c, mass
    f_dip = 6.0 * prefactor * float(mu[0]) ** 2 / sigma ** 4
    f_c = max(2.0 * f_dip, chi * sigma)
    mass = density * math.pi * sigma ** 3 / 6.0
    return None, f_c, mass


@dataclass
class EwaldTuner:
    """Ewald parameters for a model, retuned when the box has moved (see module docstring).

    ``params(box)`` returns parameters valid for ``box``; ``n_tunes`` counts retunes.

    Parameters
    ----------
    model : Model
        The model (its N, dipoles, accuracy, prefactor and el_method set the tuning).
    retune_rtol : float, optional
        Relative change of any box side that triggers a retune (default 0.01).
    """

    model: Model
    retune_rtol: float = 0.01
    _box: np.ndarray | None = None
    _params: object = None
    n_tunes: int = 0

    def params(self, box):
        """Dipolar parameters valid for ``box``, retuned when it moved by more than retune_rtol.

        Also retuned when r_cut no longer fits below half the shortest side.

        Parameters
        ----------
        box : array_like, shape (3,)
            Periodic box [m].

        Returns
        -------
        dipolar.EwaldParams or dipolar.PMEParams or None
            None when the model has no electrostatics.
        """
        if not self.model.electrostatics:
            return None
        box = np.asarray(box, float)
        if (self._params is None or np.max(np.abs(box / self._box - 1.0)) > self.retune_rtol
                or self._params.r_cut >= 0.5 * box.min()):
            self._params = dipolar.tune(box, self.model.n, self.model.mu_rms,
                                        accuracy=self.model.accuracy,
                                        prefactor=self.model.prefactor,
                                        method=self.model.el_method,
                                        spread=dipolar.moment_spread(self.model.mu))
            self._box = box.copy()
            self.n_tunes += 1
        return self._params


@dataclass(frozen=True, eq=False)
class SlowTerms:
    """The springs and the dipoles of one configuration, the slow forces of multiple time stepping.

    (``kernel.respa``.)

    Parameters
    ----------
    spring : EFV
        Spring energy [J], forces (N, 3) [N], virial [J].
    el : EFV
        Dipolar energy (including the polarisation term with induction), forces, virial.
    mu : ndarray, shape (N,)
        The dipoles used [C m].
    params : dipolar.EwaldParams or dipolar.PMEParams, optional
        The dipolar parameters (None without electrostatics).
    induction_info : dict, optional
        ``induction.induce``'s info (None without induction).
    """

    spring: EFV
    el: EFV
    mu: np.ndarray
    params: object = None
    induction_info: dict | None = None

    @property
    def energy(self) -> float:
        """U_spring + U_el [J]."""
        return self.spring.energy + self.el.energy

    @property
    def forces(self) -> np.ndarray:
        """Spring + dipolar forces (N,3) [N]."""
        return self.spring.forces + self.el.forces


def slow_terms(model: Model, positions, box, ewald_params=None) -> SlowTerms:
    """Springs + dipolar Ewald (no core) at one configuration.

    Parameters
    ----------
    model : Model
        The model.
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Periodic box [m].
    ewald_params : dipolar.EwaldParams or dipolar.PMEParams, optional
        Dipolar parameters for this box (``EwaldTuner``); ignored (and may be None) when the model
        has no electrostatics (E = 0): then no dipolar function is called.

    Returns
    -------
    SlowTerms

    Raises
    ------
    ValueError
        When the model has electrostatics and ewald_params is None.
    BondOverstretched
        When a fene or langevin bond is at or beyond its contour length.
    """
    positions = np.asarray(positions, float)
    box = np.asarray(box, float)
    sp = springs.springs(positions, box, model.bonds, model.rest, chi=model.chi,
                         law=model.spring_law, max_extension=model.max_extension,
                         weights=model.bond_weights)
    mu = model.mu
    ind_info = None
    if model.electrostatics:
        if ewald_params is None:
            raise ValueError("evaluate needs ewald_params for a model with E != 0 "
                             "(use forcefield.EwaldTuner(model).params(box))")
        u_pol = 0.0
        if model.induction:
            mu, ind_info = induction.induce(positions, box, mu0=model.mu, alpha_p=model.alpha_p,
                                            eps_m=model.eps_m, params=ewald_params,
                                            boundary=model.boundary)
            # the energy whose gradient at fixed (self-consistent) mu gives the forces:
            # U_dd(mu) + prefactor sum_i (mu_i - mu0_i)^2 / (2 c_i), c_i = alpha_i / (4 pi eps0)
            # (see induction)
            c = model.alpha_p * model.prefactor * model.eps_m
            if np.ndim(c) == 0:
                u_pol = model.prefactor * float(np.sum((mu - model.mu) ** 2)) / (2.0 * c)
            else:
                u_pol = model.prefactor * float(np.sum((mu - model.mu) ** 2 / (2.0 * c)))
        el = dipolar.dipolar(positions, mu, box, params=ewald_params, boundary=model.boundary,
                             prefactor=model.prefactor)
        el = EFV(el.energy + u_pol, el.forces, el.virial)
    else:
        el = EFV(0.0, np.zeros_like(positions), np.zeros((3, 3)))
    return SlowTerms(sp, el, mu, ewald_params, ind_info)


def combine(slow: SlowTerms, co: EFV, info: core.CoreInfo) -> Evaluation:
    """The ``Evaluation`` of slow terms and the core's energy, forces, virial and info.

    Parameters
    ----------
    slow : SlowTerms
        Springs and dipoles.
    co : EFV
        The core's energy [J], forces [N] and virial [J].
    info : core.CoreInfo
        What the core saw.

    Returns
    -------
    Evaluation
    """
    sp, el = slow.spring, slow.el
    return Evaluation(forces=sp.forces + el.forces + co.forces, U_spring=float(sp.energy),
                      U_el=float(el.energy), U_core=float(co.energy), W_spring=sp.virial,
                      W_el=el.virial, W_core=co.virial, core_info=info, mu=slow.mu,
                      params=slow.params, induction_info=slow.induction_info)


def evaluate(model: Model, positions, box, ewald_params=None) -> Evaluation:
    """Springs + dipolar Ewald + core at one configuration.

    Parameters
    ----------
    model : Model
        The model.
    positions : array_like, shape (N, 3)
        Positions [m].
    box : array_like, shape (3,)
        Periodic box [m].
    ewald_params : dipolar.EwaldParams or dipolar.PMEParams, optional
        Dipolar parameters for this box (``EwaldTuner``); ignored (and may be None) when the model
        has no electrostatics (E = 0): then no dipolar function is called.

    Returns
    -------
    Evaluation

    Raises
    ------
    ValueError
        When the model has electrostatics and ewald_params is None, or the core's range does not
        fit the box.
    """
    slow = slow_terms(model, positions, box, ewald_params)
    co, info = core.repulsion_with_info(np.asarray(positions, float), np.asarray(box, float),
                                        params=model.core)
    return combine(slow, co, info)


def force_function(model: Model, box, ewald_params=None, counter=None):
    """The force function of the integrators at a fixed box.

    Parameters
    ----------
    model : Model
        The model.
    box : array_like, shape (3,)
        The fixed periodic box [m].
    ewald_params : dipolar.EwaldParams or dipolar.PMEParams, optional
        As ``evaluate``.
    counter : list of one int, optional
        Incremented at every call if given.

    Returns
    -------
    callable
        ``force_fn(positions) -> (energy [J], forces (N, 3) [N], Evaluation)``.
    """
    box = np.asarray(box, float)

    def force_fn(x):
        if counter is not None:
            counter[0] += 1
        ev = evaluate(model, x, box, ewald_params)
        return ev.energy, ev.forces, ev

    return force_fn


def slow_force_function(model: Model, box, ewald_params=None, counter=None):
    """The slow force function of ``kernel.respa`` at a fixed box (the core is the fast part).

    Parameters
    ----------
    model : Model
        The model.
    box : array_like, shape (3,)
        The fixed periodic box [m].
    ewald_params : dipolar.EwaldParams or dipolar.PMEParams, optional
        As ``evaluate``.
    counter : list of one int, optional
        Incremented at every call if given.

    Returns
    -------
    callable
        ``slow_fn(positions) -> (U_spring + U_el [J], spring + dipolar forces (N, 3) [N],
        SlowTerms)``.
    """
    box = np.asarray(box, float)

    def slow_fn(x):
        if counter is not None:
            counter[0] += 1
        st = slow_terms(model, x, box, ewald_params)
        return st.energy, st.forces, st

    return slow_fn


def pressure_tensor(evaluation: Evaluation, box, kinetic=None) -> np.ndarray:
    """Pressure tensor = (virial of springs + dipoles + core [+ kinetic tensor]) / V (eqn 43).

    P_z = P[2, 2], P_xy = (P[0, 0] + P[1, 1]) / 2 (eqn 46).

    Parameters
    ----------
    evaluation : Evaluation
        The configuration's virials.
    box : array_like, shape (3,)
        Periodic box [m].
    kinetic : ndarray, shape (3, 3), optional
        sum_i m v_a v_b [J] (``integrators.kinetic_virial``) or None (temperature zero).

    Returns
    -------
    ndarray, shape (3, 3)
        Pressure tensor [Pa].
    """
    w = evaluation.virial if kinetic is None else evaluation.virial + kinetic
    return w / float(np.prod(box))
