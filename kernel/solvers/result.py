"""The outcome of a strain solve (``StrainResult``) and the recorder every solver builds it with."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from kernel import forcefield
from kernel.constants import EQUILIBRIUM_STATUSES
from kernel.forcefield import Model, pressure_tensor

from .budget import Budget

__all__ = ["StrainResult", "Recorder", "pressure_difference", "zero_field_result"]


@dataclass(frozen=True, eq=False)
class StrainResult:
    """Outcome of a strain solve (SI).

    strain : Sigma_z = L_z / L_z0 - 1 [1] of an equilibrium (status in EQUILIBRIUM_STATUSES),
    NaN for every other status (``details["strain_at_stop"]`` keeps the box where it stopped);
    strain_err [1] (md: bounce range and block-average statistics; quasistatic: bracket
    tolerance and the pressure residual over Y_MD).
    P_z, P_xy [Pa] at the result (md: window averages, kinetic part included).
    U_el [J] electrostatic energy per particle; chi [N/m]; Y_MD [Pa]; mu [C m] (RMS dipole).
    force_rms_error [N] (Ewald estimate; 0 without electrostatics); n_force_evals; wall_time [s].
    status : one of STATUSES; message : what happened, in words.
    box (3,) [m] and positions (N,3) [m] at the end; method ("md" or "quasistatic").
    series : dict of arrays or None (md with record=True: per step "time" [s], "P_z", "P_xy" [Pa],
    "strain"; per cycle "cycle_time", "cycle_strain", "cycle_dP"); details : extra diagnostics.
    n_contacts : pairs held inside the core's skin at the result (status ``contact`` when > 0 at
    an equilibrium). E_first_contact [V/m] : quasistatic with contacts, the smallest field at
    which relaxation at the start box pulls a pair into the core (``contact``); NaN otherwise.
    lateral_ratio : (L_x / L_y) / (L_x0 / L_y0) - 1 [1], which is L_x / L_y - 1 for every
    structure ``kernel.lattice`` builds (L_x0 = L_y0): 0 for the tetragonal solvers (L_x = L_y
    by construction), the orthorhombic relaxation's result otherwise (NaN, like the strain,
    unless the status is an equilibrium); lateral_ratio_err [1] its error estimate. ``box`` is
    the full box (L_x, L_y, L_z) in every case.
    """

    strain: float
    strain_err: float
    P_z: float
    P_xy: float
    U_el: float
    chi: float
    Y_MD: float
    mu: float
    force_rms_error: float
    n_force_evals: int
    wall_time: float
    status: str
    message: str
    box: np.ndarray
    positions: np.ndarray
    method: str
    series: dict | None = None
    details: dict = field(default_factory=dict)
    n_contacts: int = 0
    E_first_contact: float = float("nan")
    lateral_ratio: float = 0.0
    lateral_ratio_err: float = 0.0


def pressure_difference(P) -> float:
    """P_z - P_xy [Pa] of a pressure tensor (eqn 46)."""
    return float(P[2, 2] - 0.5 * (P[0, 0] + P[1, 1]))


class Recorder:
    """What every solve shares: the model, the method name, the start time, the force-call
    counter and the budget. ``force_function`` gives the counted, budget-checked force
    functions; ``result`` builds the ``StrainResult`` from the quantities of the final state
    (strain NaN unless the status is an equilibrium)."""

    def __init__(self, model: Model, method: str, budget: Budget | None = None):
        self.model = model
        self.method = method
        self.t0 = time.perf_counter()
        self.counter = [0]
        self.budget = Budget() if budget is None else budget

    def force_function(self, box, params, model=None):
        """``forcefield.force_function`` of the solve's model (or ``model``) at ``box`` with
        these Ewald parameters, counted; each call first checks the budget (raises
        ``BudgetExceeded``)."""
        ffn = forcefield.force_function(self.model if model is None else model, box, params,
                                        self.counter)
        if self.budget.unlimited:
            return ffn
        budget, counter, elapsed = self.budget, self.counter, self.elapsed

        def checked(x):
            budget.check(counter[0], elapsed())
            return ffn(x)

        return checked

    @property
    def n_force_evals(self) -> int:
        return self.counter[0]

    def elapsed(self) -> float:
        """Seconds since the solve started."""
        return time.perf_counter() - self.t0

    def result(self, *, status, message, strain, strain_err, box, positions, P=None, ev=None,
               params=None, series=None, details=None,
               E_first_contact=float("nan")) -> StrainResult:
        """The result at a final state: pressure tensor P [Pa] (None: NaN), evaluation ``ev``
        (U_el; None: 0), Ewald ``params`` (its force-error estimate)."""
        model = self.model
        details = dict(details or {})
        if status not in EQUILIBRIUM_STATUSES:
            if math.isfinite(strain):
                details.setdefault("strain_at_stop", float(strain))
            strain, strain_err = np.nan, np.nan
        P = np.full((3, 3), np.nan) if P is None else P
        u_el = ev.U_el / model.n if ev is not None else 0.0
        fre = 0.0
        if model.electrostatics:
            fre = float(getattr(params, "est_force_error", np.nan)) if params is not None else np.nan
        return StrainResult(strain=float(strain), strain_err=float(strain_err), P_z=float(P[2, 2]),
                            P_xy=float(0.5 * (P[0, 0] + P[1, 1])), U_el=float(u_el),
                            chi=model.chi, Y_MD=model.Y_MD, mu=model.mu_rms, force_rms_error=fre,
                            n_force_evals=int(self.counter[0]), wall_time=self.elapsed(),
                            status=status, message=message, box=np.array(box, float),
                            positions=np.array(positions, float), method=self.method,
                            series=series, details=details,
                            n_contacts=int(ev.core_info.n_contacts) if ev is not None else 0,
                            E_first_contact=float(E_first_contact))


def _why_no_dipoles(model) -> str:
    """Why a model carries no dipoles: no field, or particles as polarisable as the matrix."""
    if model.E == 0:
        return "E = 0"
    return "the particles carry no dipole (eps_p = eps_m gives beta = 0, eqn 15)"


def zero_field_result(rec: Recorder) -> StrainResult:
    """No dipoles (E = 0, or eps_p = eps_m): the stress-free start is the balance point; one
    spring+core call confirms it."""
    model = rec.model
    _, _, ev = rec.force_function(model.box0, None)(model.positions0)
    P = pressure_tensor(ev, model.box0)
    resid = abs(pressure_difference(P))
    return rec.result(strain=0.0, strain_err=resid / model.Y_MD, P=P, ev=ev, status="converged",
                      message=f"{_why_no_dipoles(model)}: no electrostatics; the stress-free "
                              f"start balances (|P_z - P_xy| = {resid:.2e} Pa)", box=model.box0,
                      positions=model.positions0)
