"""Integrators and a minimiser: velocity Verlet (NVE), Nose-Hoover chain (NVT), FIRE.

Every integrator is a factory returning ``init, step`` (the jax-md pattern, STYLE.md point 2); the
state is a frozen dataclass updated with ``dataclasses.replace``. NVE and NVT share one
velocity-Verlet step; NVT wraps it in two half-steps of the thermostat chain.

A force function is ``force_fn(positions) -> (energy [J], forces (N,3) [N], aux)``; ``aux`` is
whatever the caller wants carried along with the forces (the force field passes its
``Evaluation`` with the virials, so pressures cost no extra force call). ``shift_fn(positions)``
maps positions back into the box after a drift (default: identity).

Hot loops are vectorised NumPy: the thermostat is a handful of scalars, and the force evaluation
(Ewald, springs, core; Numba) dominates the cost of every step.

References
----------
- Velocity Verlet: Swope, Andersen, Berens, Wilson, J. Chem. Phys. 76, 637 (1982).
- Nose-Hoover chains: Martyna, Klein, Tuckerman, J. Chem. Phys. 97, 2635 (1992); the factorised
  chain propagator with Suzuki-Yoshida weights: Martyna, Tuckerman, Tobias, Klein, Mol. Phys. 87,
  1117 (1996); as in jax-md ``simulate.nvt_nose_hoover`` (Q_1 = N_f kT tau^2, Q_j = kT tau^2).
- FIRE: Bitzek et al., Phys. Rev. Lett. 97, 170201 (2006); FIRE 2.0: Guenole et al., Comput.
  Mater. Sci. 173, 109584 (2020) (semi-implicit Euler, half-step back-off on an uphill step).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from numba import njit

__all__ = ["NVEState", "ChainState", "NVTState", "FireState", "FireResult", "nve_verlet",
           "nvt_nose_hoover", "fire", "fire_minimize", "kinetic_energy", "kinetic_virial",
           "SUZUKI_YOSHIDA"]

# Suzuki-Yoshida weights (MTTK 1996, Table 1), order -> weights summing to 1
SUZUKI_YOSHIDA = {
    1: (1.0,),
    3: (1.0 / (2.0 - 2.0 ** (1.0 / 3.0)), 1.0 - 2.0 / (2.0 - 2.0 ** (1.0 / 3.0)),
        1.0 / (2.0 - 2.0 ** (1.0 / 3.0))),
    5: tuple([1.0 / (4.0 - 4.0 ** (1.0 / 3.0))] * 2 + [1.0 - 4.0 / (4.0 - 4.0 ** (1.0 / 3.0))]
             + [1.0 / (4.0 - 4.0 ** (1.0 / 3.0))] * 2),
    7: (0.784513610477560, 0.235573213359357, -1.17767998417887, 1.31518632068391,
        -1.17767998417887, 0.235573213359357, 0.784513610477560),
}


def _identity(x):
    return x


def _masses(masses, n):
    m = np.broadcast_to(np.asarray(masses, dtype=float), (n,)).astype(float)
    if not np.all(m > 0):
        raise ValueError("masses must be positive [kg]")
    return m[:, None]


def kinetic_energy(velocities, masses) -> float:
    """Kinetic energy [J] of velocities (N,3) [m/s] with masses (N,) or scalar [kg]."""
    m = np.broadcast_to(np.asarray(masses, float), (len(velocities),))
    return float(0.5 * np.sum(m[:, None] * velocities * velocities))


def kinetic_virial(velocities, masses) -> np.ndarray:
    """Kinetic tensor sum_i m_i v_ia v_ib [J] (3,3); add to the configurational virial, divide by V."""
    m = np.broadcast_to(np.asarray(masses, float), (len(velocities),))
    return np.einsum("i,ia,ib->ab", m, velocities, velocities)


@dataclass(frozen=True)
class NVEState:
    """positions (N,3) [m], velocities (N,3) [m/s], forces (N,3) [N], potential energy [J],
    aux (from force_fn), masses (N,1) [kg], n_steps."""

    positions: np.ndarray
    velocities: np.ndarray
    forces: np.ndarray
    energy: float
    aux: Any
    masses: np.ndarray
    n_steps: int = 0

    @property
    def kinetic(self) -> float:
        """Kinetic energy [J]."""
        return float(0.5 * np.sum(self.masses * self.velocities ** 2))

    @property
    def total_energy(self) -> float:
        """Kinetic + potential [J] (conserved by NVE)."""
        return self.kinetic + self.energy


@dataclass(frozen=True)
class ChainState:
    """Nose-Hoover chain: positions xi (M,) [1], velocities v_xi (M,) [1/s], masses Q (M,) [J s^2],
    degrees of freedom n_dof, kT [J]."""

    xi: np.ndarray
    v_xi: np.ndarray
    Q: np.ndarray
    n_dof: int
    kT: float

    @property
    def energy(self) -> float:
        """Chain energy [J]: sum Q v^2/2 + N_f kT xi_1 + kT sum_{j>1} xi_j (MKT 1992, eqn 2.9)."""
        return float(0.5 * np.sum(self.Q * self.v_xi ** 2) + self.n_dof * self.kT * self.xi[0]
                     + self.kT * np.sum(self.xi[1:]))


@dataclass(frozen=True)
class NVTState(NVEState):
    """Particle state (as NVEState) plus the thermostat chain (keyword ``chain``)."""

    chain: ChainState = field(kw_only=True)

    @property
    def conserved_energy(self) -> float:
        """Extended energy [J] conserved by the Nose-Hoover chain dynamics."""
        return self.kinetic + self.energy + self.chain.energy


def _verlet(state, force_fn, dt, shift_fn):
    """One velocity-Verlet step shared by NVE and NVT (one force call)."""
    v = state.velocities + (0.5 * dt) * state.forces / state.masses
    x = shift_fn(state.positions + dt * v)
    energy, forces, aux = force_fn(x)
    v = v + (0.5 * dt) * forces / state.masses
    return dataclasses.replace(state, positions=x, velocities=v, forces=forces,
                               energy=float(energy), aux=aux, n_steps=state.n_steps + 1)


def _maxwell_boltzmann(n, masses, kT, seed, remove_com=True):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3)) * np.sqrt(kT / masses)
    if remove_com and n > 1:
        p = np.sum(masses * v, axis=0)
        v = v - p / np.sum(masses)
    return v


def nve_verlet(force_fn: Callable, *, dt: float, masses, shift_fn: Callable = _identity):
    """Velocity Verlet in the microcanonical ensemble.

    Parameters
    ----------
    force_fn : positions -> (energy [J], forces [N], aux).
    dt : time step [s].
    masses : (N,) or scalar [kg].
    shift_fn : positions -> positions wrapped into the box.

    Returns
    -------
    init(positions, *, velocities=None, kT=0.0, seed=0) -> NVEState
        (velocities drawn from Maxwell-Boltzmann at kT [J], centre-of-mass momentum removed,
        when not given), and step(state) -> NVEState.
    """
    if not dt > 0:
        raise ValueError(f"dt must be positive [s], got {dt!r}")

    def init(positions, *, velocities=None, kT=0.0, seed=0):
        x = np.array(positions, dtype=float)
        m = _masses(masses, len(x))
        v = (_maxwell_boltzmann(len(x), m, kT, seed) if velocities is None
             else np.array(velocities, dtype=float))
        energy, forces, aux = force_fn(x)
        return NVEState(x, v, forces, float(energy), aux, m)

    def step(state):
        return _verlet(state, force_fn, dt, shift_fn)

    return init, step


@njit(cache=True)
def _chain_kernel(xi, vx, Q, kT, nf, ke2, dt, n_chain_steps, weights, G):
    """exp(iL_NHC dt/2) of MTTK 1996 (eqns 29-34) on the chain arrays in place.

    ke2 = 2 K [J] of the particles; returns the factor that scales the particle velocities.
    """
    M = vx.shape[0]
    scale = 1.0
    for _ in range(n_chain_steps):
        for w in weights:
            d = w * dt / n_chain_steps  # this half-step of dt/2 is split into kicks of d/4
            G[0] = (ke2 - nf * kT) / Q[0]
            for j in range(1, M):
                G[j] = (Q[j - 1] * vx[j - 1] ** 2 - kT) / Q[j]
            vx[M - 1] += 0.25 * d * G[M - 1]
            for j in range(M - 2, -1, -1):
                e = math.exp(-0.125 * d * vx[j + 1])
                vx[j] = e * (e * vx[j] + 0.25 * d * G[j])
            f = math.exp(-0.5 * d * vx[0])
            scale *= f
            ke2 *= f * f
            for j in range(M):
                xi[j] += 0.5 * d * vx[j]
            G[0] = (ke2 - nf * kT) / Q[0]
            for j in range(M - 1):
                e = math.exp(-0.125 * d * vx[j + 1])
                vx[j] = e * (e * vx[j] + 0.25 * d * G[j])
                G[j + 1] = (Q[j] * vx[j] ** 2 - kT) / Q[j + 1]
            vx[M - 1] += 0.25 * d * G[M - 1]
    return scale


CHAIN_SUBSTEP = 0.05
"""Largest rate x sub-step of the chain propagator: a half step dt/2 is split into
n_c = max(chain_steps, ceil(rate dt / (2 CHAIN_SUBSTEP))) sub-steps, rate the fastest of the
chain's own rates |v_xi_j| and sqrt(|G_j|) (``_chain_rate``). At thermal equilibrium rate dt is
of order 1e-3 and n_c = chain_steps; when chains form, the kinetic energy jumps to 100-1000 times
its thermal value, G_1 = (2K / (N_f kT) - 1) / tau^2 with it, and two fixed sub-steps let the
extended energy drift by 27 % of the released energy within 40 ns (random N = 128, 250 MV/m,
dt 380 ps, tau 100 dt); eight sub-steps bring it to 0.1 %."""


@njit(cache=True)
def _chain_rate(vx, Q, kT, nf, ke2):
    """The fastest rate [1/s] of the chain at particle kinetic energy ke2 / 2 [J]: max over j
    of |v_xi_j| and sqrt(|G_j|) (G_1 = (2K - N_f kT)/Q_1, G_j = (Q_{j-1} v_{j-1}^2 - kT)/Q_j)."""
    rate = math.sqrt(abs(ke2 - nf * kT) / Q[0])
    for j in range(vx.shape[0]):
        rate = max(rate, abs(vx[j]))
        if j > 0:
            rate = max(rate, math.sqrt(abs(Q[j - 1] * vx[j - 1] ** 2 - kT) / Q[j]))
    return rate


@njit(cache=True)
def _twice_kinetic(v, masses):
    """sum_i m_i |v_i|^2 [J] (masses (N,1))."""
    s = 0.0
    for i in range(v.shape[0]):
        s += masses[i, 0] * (v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
    return s


def _chain_half_step(v, chain, masses, dt, n_chain_steps, weights):
    """Thermostat half step: returns scaled velocities and the new chain state."""
    xi = chain.xi.copy()
    vx = chain.v_xi.copy()
    ke2 = float(_twice_kinetic(v, np.ascontiguousarray(masses, dtype=np.float64)))
    kT, nf = float(chain.kT), float(chain.n_dof)
    rate = _chain_rate(vx, chain.Q, kT, nf, ke2)
    n_c = int(n_chain_steps)
    if math.isfinite(rate):         # a non-finite state is left to the caller's checks
        n_c = max(n_c, math.ceil(rate * dt / (2.0 * CHAIN_SUBSTEP)))
    scale = _chain_kernel(xi, vx, chain.Q, kT, nf, ke2, float(dt), n_c, weights,
                          np.empty(len(vx)))
    return v * scale, dataclasses.replace(chain, xi=xi, v_xi=vx)


def _nvt_start(positions, velocities, seed, chain, *, masses, kT, tau, chain_length,
               remove_com):
    """(x, v, m, chain) of an NVT start: positions copied, velocities given or drawn from
    Maxwell-Boltzmann, and the chain given or at rest with masses Q_0 = nf kT tau^2,
    Q_k = kT tau^2 (shared by nvt_nose_hoover and kernel.respa.nvt_respa)."""
    x = np.array(positions, dtype=float)
    n = len(x)
    m = _masses(masses, n)
    v = (_maxwell_boltzmann(n, m, kT, seed, remove_com) if velocities is None
         else np.array(velocities, dtype=float))
    nf = 3 * n - 3 if (remove_com and n > 1) else 3 * n
    if chain is None:
        Q = np.full(chain_length, kT * tau ** 2)
        Q[0] *= nf
        chain = ChainState(np.zeros(chain_length), np.zeros(chain_length), Q, nf, kT)
    return x, v, m, chain


def nvt_nose_hoover(force_fn: Callable, *, dt: float, kT: float, masses, tau: float,
                    chain_length: int = 3, chain_steps: int = 2, sy_order: int = 3,
                    shift_fn: Callable = _identity, remove_com: bool = True):
    """Velocity Verlet with a Nose-Hoover chain thermostat (canonical ensemble).

    Parameters
    ----------
    force_fn : positions -> (energy [J], forces [N], aux).
    dt : time step [s].
    kT : target thermal energy [J].
    masses : (N,) or scalar [kg].
    tau : thermostat time [s]; chain masses Q_1 = N_f kT tau^2, Q_j = kT tau^2 (jax-md's
        choice; tau of order 100 dt couples gently, the jax-md default is 100 dt).
    chain_length : M thermostats in the chain (3: MKT 1992 show 3-5 suffice for ergodicity
        of stiff harmonic systems where a single Nose-Hoover thermostat fails).
    chain_steps : n_c sub-steps of the chain propagator per half step (jax-md default 2).
    sy_order : Suzuki-Yoshida order, 1, 3, 5 or 7 (jax-md default 3).
    shift_fn : positions -> positions wrapped into the box.
    remove_com : start with zero total momentum and count N_f = 3N - 3 degrees of freedom
        (the force field conserves momentum); otherwise N_f = 3N.

    Returns
    -------
    init(positions, *, velocities=None, seed=0, chain=None) -> NVTState; step(state) -> NVTState.
    ``state.conserved_energy`` is the extended energy that the dynamics conserves.
    """
    if not dt > 0 or not kT > 0 or not tau > 0:
        raise ValueError(f"dt, kT and tau must be positive: got dt={dt!r} s, kT={kT!r} J, "
                         f"tau={tau!r} s")
    if sy_order not in SUZUKI_YOSHIDA:
        raise ValueError(f"sy_order must be one of {sorted(SUZUKI_YOSHIDA)}, got {sy_order!r}")
    if chain_length < 1 or chain_steps < 1:
        raise ValueError("chain_length and chain_steps must be at least 1")
    weights = np.array(SUZUKI_YOSHIDA[sy_order])

    def init(positions, *, velocities=None, seed=0, chain=None):
        x, v, m, chain = _nvt_start(positions, velocities, seed, chain, masses=masses, kT=kT,
                                    tau=tau, chain_length=chain_length, remove_com=remove_com)
        energy, forces, aux = force_fn(x)
        return NVTState(x, v, forces, float(energy), aux, m, chain=chain)

    def step(state):
        v, chain = _chain_half_step(state.velocities, state.chain, state.masses, dt,
                                    chain_steps, weights)
        state = _verlet(dataclasses.replace(state, velocities=v), force_fn, dt, shift_fn)
        v, chain = _chain_half_step(state.velocities, chain, state.masses, dt, chain_steps,
                                    weights)
        return dataclasses.replace(state, velocities=v, chain=chain)

    return init, step


# ----------------------------------------------------------------------------------------------
# FIRE 2.0
@dataclass(frozen=True)
class FireState(NVEState):
    """FIRE state: positions [m], velocities [m/s], forces [N], energy [J], aux, masses (N,1) [kg],
    dt [s], alpha, n_pos (downhill steps in a row), n_neg (uphill steps), n_steps."""

    dt: float = field(kw_only=True)
    alpha: float = field(kw_only=True)
    n_pos: int = field(default=0, kw_only=True)
    n_neg: int = field(default=0, kw_only=True)


@dataclass(frozen=True)
class FireResult:
    """Outcome of ``fire_minimize``: final positions [m], energy [J], forces [N], aux,
    max_force [N] (largest |F_i|), n_steps, n_force_evals, converged (bool), message."""

    positions: np.ndarray
    energy: float
    forces: np.ndarray
    aux: Any
    max_force: float
    n_steps: int
    n_force_evals: int
    converged: bool
    message: str


def fire(force_fn: Callable, *, dt0: float, masses=1.0, dt_max: float | None = None,
         dt_min: float | None = None, n_min: int = 5, f_inc: float = 1.1, f_dec: float = 0.5,
         alpha0: float = 0.1, f_alpha: float = 0.99, initial_delay: bool = True,
         shift_fn: Callable = _identity):
    """FIRE 2.0 descent as ``init, step`` (Guenole et al. 2020, Algorithm 2, semi-implicit Euler).

    Parameters (published defaults): dt0 initial step [s]; dt_max = 10 dt0; dt_min = 0.02 dt0;
    n_min = 5 downhill steps before dt grows by f_inc = 1.1 and alpha decays by f_alpha = 0.99;
    on an uphill step (F.v <= 0) dt shrinks by f_dec = 0.5 (not during the first n_min steps
    when initial_delay), alpha resets to alpha0 = 0.1, positions go back half a step and
    velocities are zeroed. masses (N,) or scalar [kg]. A step that lands on an infinite
    energy (an overlap of hard cores) is rejected: positions stay, velocities are zeroed and dt
    shrinks by f_dec (the force call is still counted as a step).

    Returns init(positions) -> FireState and step(state) -> FireState (one force call per step).
    """
    dt_max = 10.0 * dt0 if dt_max is None else dt_max
    dt_min = 0.02 * dt0 if dt_min is None else dt_min

    def init(positions):
        x = np.array(positions, dtype=float)
        energy, forces, aux = force_fn(x)
        m = _masses(masses, len(x))
        return FireState(x, np.zeros_like(x), forces, float(energy), aux, m, dt=dt0,
                         alpha=alpha0)

    def step(s):
        p = float(np.sum(s.forces * s.velocities))
        x, v, dt, alpha = s.positions, s.velocities, s.dt, s.alpha
        n_pos, n_neg = s.n_pos, s.n_neg
        if p > 0.0:
            n_pos += 1
            n_neg = 0
            if n_pos > n_min:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_alpha
        else:
            n_pos = 0
            n_neg += 1
            if not (initial_delay and s.n_steps < n_min):
                if dt * f_dec >= dt_min:
                    dt *= f_dec
                alpha = alpha0
            x = x - 0.5 * dt * v
            v = np.zeros_like(v)
        v = v + dt * s.forces / s.masses
        fn = math.sqrt(float(np.sum(s.forces ** 2)))
        if fn > 0.0:
            vn = math.sqrt(float(np.sum(v ** 2)))
            v = (1.0 - alpha) * v + alpha * vn * s.forces / fn
        x_new = shift_fn(x + dt * v)
        energy, forces, aux = force_fn(x_new)
        if not math.isfinite(energy) and math.isfinite(s.energy) and dt * f_dec >= dt_min:
            # a step into an infinite energy (a hard core: an overlap, whose force is undefined)
            # is rejected: back to the previous positions at rest with a shorter step
            return dataclasses.replace(s, velocities=np.zeros_like(v), dt=dt * f_dec,
                                       alpha=alpha0, n_pos=0, n_neg=n_neg + 1,
                                       n_steps=s.n_steps + 1)
        return FireState(x_new, v, forces, float(energy), aux, s.masses, s.n_steps + 1, dt=dt,
                         alpha=alpha, n_pos=n_pos, n_neg=n_neg)

    return init, step


def fire_minimize(force_fn: Callable, x0, *, dt0: float, f_tol: float, max_steps: int = 10000,
                  masses=1.0, shift_fn: Callable = _identity, stop_fn: Callable | None = None,
                  **fire_options) -> FireResult:
    """Minimise the energy of ``force_fn`` from x0 (N,3) [m] with FIRE 2.0 until max |F_i| < f_tol [N].

    dt0 [s] is the initial FIRE step (a fraction of the shortest vibration period works well:
    the solvers pass 0.1 / omega_max); other options as ``fire``. A non-finite energy or force
    stops the descent with converged=False and a message. ``stop_fn(state) -> str | None``
    ends the descent early (converged=False) with the returned message (e.g. pairs reached a
    hard core).
    """
    init, step = fire(force_fn, dt0=dt0, masses=masses, shift_fn=shift_fn, **fire_options)
    s = init(x0)
    evals = 1
    fmax = float(np.sqrt(np.max(np.sum(s.forces ** 2, axis=1)))) if len(s.forces) else 0.0
    while True:
        if not (math.isfinite(fmax) and math.isfinite(s.energy)):
            return FireResult(s.positions, s.energy, s.forces, s.aux, fmax, s.n_steps, evals,
                              False, f"non-finite energy or force after {s.n_steps} FIRE steps")
        if fmax < f_tol:
            return FireResult(s.positions, s.energy, s.forces, s.aux, fmax, s.n_steps, evals,
                              True, f"max force {fmax:.3e} N below {f_tol:.3e} N")
        if s.n_steps >= max_steps:
            return FireResult(s.positions, s.energy, s.forces, s.aux, fmax, s.n_steps, evals,
                              False, f"max force {fmax:.3e} N still above {f_tol:.3e} N after "
                              f"{max_steps} FIRE steps")
        s = step(s)
        evals += 1
        fmax = float(np.sqrt(np.max(np.sum(s.forces ** 2, axis=1))))
        if stop_fn is not None:
            why = stop_fn(s)
            if why:
                return FireResult(s.positions, s.energy, s.forces, s.aux, fmax, s.n_steps, evals,
                                  False, why)
