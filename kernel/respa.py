"""Multiple time stepping: impulse r-RESPA, microcanonical and with a Nose-Hoover chain.

Tuckerman, Berne and Martyna, J. Chem. Phys. 97, 1990 (1992), eqns 2.22-2.24: the forces are
split into slow ones (here springs and dipoles, evaluated once per outer step dt) and fast ones
(the repulsive core, integrated over the outer step with n velocity-Verlet sub-steps of dt/n).
One outer step is the symmetric composition

    exp(iL_slow dt/2) [exp(iL_fast dt/n)]^n exp(iL_slow dt/2),

symplectic and time-reversible for fixed n; with n = 1 it is velocity Verlet with the summed
force (to rounding). The thermostat wraps the outer step in two half-steps of the chain, as in
``integrators.nvt_nose_hoover`` (Martyna, Tuckerman, Tobias, Klein, Mol. Phys. 87, 1117
(1996): XO-RESPA, the chain propagated at the outer level), so its extended energy is conserved
in the same way.

The fast part is a pair ``(init, propagate)``:

- ``init(x) -> (energy [J], forces (N,3) [N], aux)`` at positions x [m];
- ``propagate(x, v, f, dt) -> (x, v, energy, forces, aux)``: the fast dynamics over one outer
  step dt [s] from positions x, velocities v [m/s] and the fast forces f at x (new arrays).

``verlet_substeps(force_fn, n_inner, masses)`` builds it from any force function (NumPy, the
reference); ``kernel.fast_pairs.propagator`` is the fused Numba loop of the core and the near
field of contacts, with its own choice of n.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .integrators import (SUZUKI_YOSHIDA, ChainState, NVEState, _chain_half_step, _identity,
                          _masses, _maxwell_boltzmann, _nvt_start)

__all__ = ["RespaState", "nve_respa", "nvt_respa", "verlet_substeps"]


@dataclass(frozen=True)
class RespaState(NVEState):
    """positions (N,3) [m], velocities [m/s], forces: the slow forces [N], energy: slow + fast
    potential energy [J], aux: the slow aux, masses (N,1) [kg], n_steps; fast_forces [N],
    fast_energy [J], fast_aux (the fast part's), chain (``integrators.ChainState``, None in
    NVE)."""

    fast_forces: np.ndarray = field(kw_only=True)
    fast_energy: float = field(kw_only=True)
    fast_aux: Any = field(kw_only=True)
    chain: ChainState | None = field(default=None, kw_only=True)

    @property
    def conserved_energy(self) -> float:
        """Kinetic + potential [+ chain] energy [J], conserved by the dynamics."""
        e = self.kinetic + self.energy
        return e if self.chain is None else e + self.chain.energy


def verlet_substeps(force_fn: Callable, n_inner: int, masses):
    """The fast part from ``force_fn(x) -> (energy, forces, aux)``: n_inner velocity-Verlet
    sub-steps of dt/n_inner per outer step (NumPy; the reference for fused propagators)."""
    if not (isinstance(n_inner, (int, np.integer)) and n_inner >= 1):
        raise ValueError(f"n_inner must be an integer >= 1, got {n_inner!r}")

    def init(x):
        return force_fn(np.array(x, dtype=float))

    def propagate(x, v, f, dt):
        m = _masses(masses, len(x))
        h = dt / n_inner
        e, aux = None, None
        for _ in range(n_inner):
            v = v + (0.5 * h) * f / m
            x = x + h * v
            e, f, aux = force_fn(x)
            v = v + (0.5 * h) * f / m
        return x, v, e, f, aux

    return init, propagate


def _outer(state, slow_fn, propagate, dt, shift_fn):
    """One r-RESPA outer step (slow half kick, fast inner loop, slow force, slow half kick)."""
    m = state.masses
    v = state.velocities + (0.5 * dt) * state.forces / m
    x, v, e_fast, f_fast, aux_fast = propagate(state.positions, v, state.fast_forces, dt)
    x = shift_fn(x)
    e_slow, f_slow, aux = slow_fn(x)
    v = v + (0.5 * dt) * f_slow / m
    return dataclasses.replace(state, positions=x, velocities=v, forces=f_slow,
                               energy=float(e_slow) + float(e_fast), aux=aux,
                               fast_forces=f_fast, fast_energy=float(e_fast), fast_aux=aux_fast,
                               n_steps=state.n_steps + 1)


def _start(slow_fn, fast_init, x, v, m, chain):
    e_fast, f_fast, aux_fast = fast_init(x)
    e_slow, f_slow, aux = slow_fn(x)
    return RespaState(x, v, f_slow, float(e_slow) + float(e_fast), aux, m, fast_forces=f_fast,
                      fast_energy=float(e_fast), fast_aux=aux_fast, chain=chain)


def nve_respa(slow_fn: Callable, fast, *, dt: float, masses, shift_fn: Callable = _identity):
    """Impulse r-RESPA in the microcanonical ensemble.

    Parameters
    ----------
    slow_fn : positions -> (energy [J], forces [N], aux), once per outer step.
    fast : (init, propagate) of the fast forces (module docstring).
    dt : outer time step [s].
    masses : (N,) or scalar [kg].
    shift_fn : positions -> positions wrapped into the box (after the inner loop).

    Returns
    -------
    init(positions, *, velocities=None, kT=0.0, seed=0) -> RespaState (Maxwell-Boltzmann
    velocities at kT [J], zero total momentum, when not given); step(state) -> RespaState.
    """
    if not dt > 0:
        raise ValueError(f"dt must be positive [s], got {dt!r}")
    fast_init, propagate = fast

    def init(positions, *, velocities=None, kT=0.0, seed=0):
        x = np.array(positions, dtype=float)
        m = _masses(masses, len(x))
        v = (_maxwell_boltzmann(len(x), m, kT, seed) if velocities is None
             else np.array(velocities, dtype=float))
        return _start(slow_fn, fast_init, x, v, m, None)

    def step(state):
        return _outer(state, slow_fn, propagate, dt, shift_fn)

    return init, step


def nvt_respa(slow_fn: Callable, fast, *, dt: float, kT: float, masses, tau: float,
              chain_length: int = 3, chain_steps: int = 2, sy_order: int = 3,
              shift_fn: Callable = _identity, remove_com: bool = True):
    """Impulse r-RESPA with a Nose-Hoover chain at the outer step (canonical ensemble).

    Parameters as ``nve_respa`` and ``integrators.nvt_nose_hoover`` (kT [J], tau [s], chain
    masses Q_1 = N_f kT tau^2, Q_j = kT tau^2; chain_length, chain_steps, sy_order, remove_com
    with the same defaults and meaning).

    Returns
    -------
    init(positions, *, velocities=None, seed=0, chain=None) -> RespaState; step(state) ->
    RespaState. ``state.conserved_energy`` is the extended energy the dynamics conserves.
    """
    if not dt > 0 or not kT > 0 or not tau > 0:
        raise ValueError(f"dt, kT and tau must be positive: got dt={dt!r} s, kT={kT!r} J, "
                         f"tau={tau!r} s")
    if sy_order not in SUZUKI_YOSHIDA:
        raise ValueError(f"sy_order must be one of {sorted(SUZUKI_YOSHIDA)}, got {sy_order!r}")
    if chain_length < 1 or chain_steps < 1:
        raise ValueError("chain_length and chain_steps must be at least 1")
    weights = np.array(SUZUKI_YOSHIDA[sy_order])
    fast_init, propagate = fast

    def init(positions, *, velocities=None, seed=0, chain=None):
        x, v, m, chain = _nvt_start(positions, velocities, seed, chain, masses=masses, kT=kT,
                                    tau=tau, chain_length=chain_length, remove_com=remove_com)
        return _start(slow_fn, fast_init, x, v, m, chain)

    def step(state):
        v, chain = _chain_half_step(state.velocities, state.chain, state.masses, dt,
                                    chain_steps, weights)
        state = _outer(dataclasses.replace(state, velocities=v), slow_fn, propagate, dt,
                       shift_fn)
        v, chain = _chain_half_step(state.velocities, chain, state.masses, dt, chain_steps,
                                    weights)
        return dataclasses.replace(state, velocities=v, chain=chain)

    return init, step
