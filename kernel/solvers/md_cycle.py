"""One Appendix-B cycle of ``solve_md``: NVT dynamics through contacts at a fixed box.

The dynamics is impulse r-RESPA (``kernel.respa.nvt_respa``): springs and dipoles are the slow
forces, evaluated once per time step dt (the paper's 380 ps); the repulsive core and the near
field of the dipoles of pairs at contact are the fast forces, integrated by
``kernel.fast_pairs`` in sub-steps chosen from their stiffness at every step (none while no
pair is near contact); the slow part is the springs and dipoles minus that near field. The
pressure takes the fast virial as its time average over the sub-steps (``fast_pairs``
explains why the value at the outer step would be biased). The Nose-Hoover chain acts at the outer step and absorbs
the dipolar energy released when pairs fall into contact and chains form; the kinetic energy
spikes at an impact are physical. What is checked instead is the integration itself: the
extended (Nose-Hoover) energy H = K + U + chain energy, conserved by the exact dynamics, must
stay within ``energy_tol`` of its value at the start of the cycle, in units of the energy the
dynamics moves around, 3/2 N kT + max |U(t) - U(start)| (the thermal energy plus the largest
potential energy released or taken up so far in the cycle). A drift beyond it, a non-finite
state, or a core that would need more than ``max_inner_steps`` sub-steps is status
``unstable`` with the criterion in the message.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kernel import fast_pairs, forcefield, integrators, respa
from kernel.space import stretched_box

from .stability import SAFE_OMEGA_DT

__all__ = ["Protocol", "Stop", "State", "run_cycle", "evaluation", "integrator",
           "DEFAULT_ENERGY_TOL"]

DEFAULT_ENERGY_TOL = 0.05
"""Largest drift of the extended energy within a cycle, in units of 3/2 N kT + max |U - U_0|
(module docstring). Velocity Verlet at omega dt = SAFE_OMEGA_DT = 0.5 keeps the energy of the
fastest mode within about (omega dt)^2 / 8 = 3 % of its value; a blow-up outgrows any bound
within a few steps."""


@dataclass(frozen=True)
class Protocol:
    """Resolved settings of one run (SI): time step dt [s] (outer) and its bound dt_safe [s],
    steps per stage, kT [J], thermostat time tau [s] and chain length, box step s and its
    refinement, convergence window, cycles, strain limit, seed, recording, most core sub-steps
    per step and the extended-energy tolerance."""

    dt: float
    dt_safe: float
    n_equil: int
    n_gather: int
    kT: float
    tau: float
    chain_length: int
    s: float
    refine_s: bool
    s_min: float
    n_window: int
    max_cycles: int
    strain_limit: float
    seed: int
    record: bool
    max_inner_steps: int
    energy_tol: float


@dataclass
class Stop:
    """How a run ends: status, message, strain [1], strain_err [1], pressure tensor [Pa] or None
    (strain NaN in the result unless an equilibrium), and extra details."""

    status: str
    message: str
    strain: float
    strain_err: float
    P: np.ndarray | None
    details: dict = field(default_factory=dict)


@dataclass
class State:
    """The run between cycles: box parameter lam, positions [m], box step s, velocities [m/s],
    thermostat chain, simulated time [s], last evaluation and Ewald parameters, the recorded
    series, the first contact (time [s] and strain) and the inner-loop counts."""

    lam: float
    x: np.ndarray
    s: float
    v: np.ndarray | None = None
    chain: object = None
    t_sim: float = 0.0
    ev: object = None
    params: object = None
    series: dict | None = None
    t_first_contact: float = math.nan
    strain_first_contact: float = math.nan
    n_inner: int = 0
    n_rejected: int = 0
    max_inner: int = 0
    max_drift: float = 0.0


def _slow_function(rec, box, params, near):
    """The springs + dipoles of the solve's model at ``box`` minus the near field of
    ``fast_pairs`` (``near``), counted by the recorder and checked against its budget before
    every call (as ``Recorder.force_function``). aux: (SlowTerms, near-field virial [J])."""
    ffn = forcefield.slow_force_function(rec.model, box, params, rec.counter)

    def slow_fn(x):
        if not rec.budget.unlimited:
            rec.budget.check(rec.counter[0], rec.elapsed())
        e, f, terms = ffn(x)
        e_near, f_near, w_near = near(x)
        if e_near == 0.0 and not f_near.any():     # nothing near: the forces as they are
            return e, f, (terms, w_near)
        return e - e_near, f - f_near, (terms, w_near)

    return slow_fn


def integrator(model, box, params, rec, *, dt, kT, tau, chain_length, max_inner_steps):
    """(init, step) of r-RESPA NVT at ``box``: slow the springs and dipoles minus the near
    field, fast the core and the near field (``fast_pairs.propagator`` with SAFE_OMEGA_DT)."""
    init_f, propagate, near = fast_pairs.propagator(
        model.core, model.mass, box, mu=model.mu, prefactor=model.prefactor,
        safe_omega_dt=SAFE_OMEGA_DT, max_inner_steps=max_inner_steps)
    return respa.nvt_respa(_slow_function(rec, box, params, near), (init_f, propagate), dt=dt,
                           kT=kT, masses=model.mass, tau=tau, chain_length=chain_length)


def evaluation(st) -> forcefield.Evaluation:
    """The full ``forcefield.Evaluation`` of an r-RESPA state at its positions."""
    terms, fast = st.aux[0], st.fast_aux
    return forcefield.Evaluation(
        forces=st.forces + st.fast_forces, U_spring=float(terms.spring.energy),
        U_el=float(terms.el.energy), U_core=fast.U_core, W_spring=terms.spring.virial,
        W_el=terms.el.virial, W_core=fast.W_core, core_info=fast.info, mu=terms.mu,
        params=terms.params, induction_info=terms.induction_info)


def _pressure(st, box, masses):
    """Pressure tensor [Pa] of a state: slow virial at the step, fast virial averaged over its
    sub-steps, kinetic part (eqn 43)."""
    terms, w_near = st.aux
    w = terms.spring.virial + terms.el.virial - w_near + st.fast_aux.virial_mean
    return (w + integrators.kinetic_virial(st.velocities, masses)) / float(np.prod(box))


class _Monitor:
    """The extended-energy check of one cycle (module docstring)."""

    def __init__(self, st, n, kT, tol):
        self.h0, self.u0 = st.conserved_energy, st.energy
        self.thermal, self.tol = 1.5 * n * kT, tol
        self.released = 0.0
        self.worst = 0.0

    def check(self, st):
        """None, or the reason the integration is not to be trusted."""
        h, u = st.conserved_energy, st.energy
        if not (math.isfinite(h) and math.isfinite(u)):
            return "non-finite energy or velocities"
        self.released = max(self.released, abs(u - self.u0))
        scale = self.thermal + self.released
        drift = abs(h - self.h0) / scale
        self.worst = max(self.worst, drift)
        if drift > self.tol:
            return (f"the extended (Nose-Hoover) energy drifted by {h - self.h0:.3e} J = "
                    f"{drift:.3g} x (3/2 N kT + max |U - U_0| = {scale:.3e} J), above "
                    f"energy_tol = {self.tol:g}")
        return None


def _record_step(ser, st, P, state, n_contacts):
    ser["time"].append(state.t_sim)
    ser["P_z"].append(P[2, 2])
    ser["P_xy"].append(0.5 * (P[0, 0] + P[1, 1]))
    ser["strain"].append(state.lam - 1.0)
    ser["n_contacts"].append(n_contacts)
    ser["extended_energy"].append(st.conserved_energy)


def run_cycle(model, proto: Protocol, state: State, tuner, rec, cycle):
    """One cycle at the current box: (gathered pressure tensors, mean (pairs at the core, pairs
    closer than two skin widths) over the gather, None), or (None, None, Stop) when the
    integration fails its checks. Updates ``state``."""
    box = stretched_box(model.box0, state.lam)
    state.params = tuner.params(box)
    init, step = integrator(model, box, state.params, rec, dt=proto.dt, kT=proto.kT,
                            tau=proto.tau, chain_length=proto.chain_length,
                            max_inner_steps=proto.max_inner_steps)
    st = init(state.x, velocities=state.v, seed=proto.seed, chain=state.chain)
    mon = _Monitor(st, model.n, proto.kT, proto.energy_tol)
    gathered, contacts, close = [], 0, 0
    for k in range(proto.n_equil + proto.n_gather):
        try:
            st = step(st)
        except fast_pairs.InnerStepsExceeded as exc:
            return None, None, _unstable(state, st, str(exc), cycle, mon, hint="")
        state.t_sim += proto.dt
        cs = st.fast_aux
        state.n_inner += cs.n_inner
        state.n_rejected += cs.n_rejected
        state.max_inner = max(state.max_inner, cs.n_inner)
        n_c = cs.info.n_contacts
        if n_c > 0 and math.isnan(state.t_first_contact):
            state.t_first_contact, state.strain_first_contact = state.t_sim, state.lam - 1.0
        why = mon.check(st)
        if why is not None:
            return None, None, _unstable(state, st, why, cycle, mon)
        if k >= proto.n_equil or proto.record:
            P = _pressure(st, box, model.mass)
            if k >= proto.n_equil:
                gathered.append(P)
                contacts += n_c
                close += cs.n_close
            if proto.record:
                _record_step(state.series, st, P, state, n_c)
    state.x, state.v, state.chain = st.positions, st.velocities, st.chain
    state.ev = evaluation(st)
    state.max_drift = max(state.max_drift, mon.worst)
    return gathered, (contacts / proto.n_gather, close / proto.n_gather), None


def _unstable(state, st, why, cycle, mon, hint=": lower dt") -> Stop:
    state.max_drift = max(state.max_drift, mon.worst)
    if np.all(np.isfinite(st.positions)):
        state.x = st.positions
        state.ev = evaluation(st)
    return Stop("unstable", f"{why} at t = {state.t_sim:.3e} s (cycle {cycle}, strain "
                f"{state.lam - 1:.4e}){hint}", np.nan, np.nan, None)
