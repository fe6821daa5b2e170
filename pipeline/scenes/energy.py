"""Scene ``energy``: the electrostatic energy per particle U_el [J] and the electrostatic
pressures [Pa] of a frozen starting structure: ``lattice.make_structure`` ->
``dipoles.dipole_moment`` -> ``dipolar.tune`` -> ``dipolar.dipolar``, with the method
production uses for that size (``dipolar.choose_method``: SPME from N = 50 on). Never builds
springs or runs dynamics."""
from __future__ import annotations

import numpy as np

from pipeline.scenes.common import (PARAMETER_OUTPUTS, dipoles_of, no_dipoles, parameter_outputs,
                                    structure, tiny_size, tuned)
from pipeline.scenes.registry import register

OUTPUTS = ("U_el", "P_z", "P_xy", "mu", "force_rms_error", "n_force_evals") + PARAMETER_OUTPUTS


@register("energy", outputs=OUTPUTS, params=("boundary", "method", "polydispersity"),
          tiny=tiny_size, memory=(0.0, 4.0e3))
def energy(params: dict) -> dict:
    """U_el per particle [J] and electrostatic pressures [Pa] of the frozen starting structure."""
    from kernel import dipolar
    s = structure(params)
    n = len(s.positions)
    mu, pref = dipoles_of(params, s)
    if not np.any(mu):
        zero = {"U_el": 0.0, "P_z": 0.0, "P_xy": 0.0, "mu": 0.0, "force_rms_error": 0.0,
                "n_force_evals": 0.0}
        return {"outputs": zero, "status": "converged", "message": no_dipoles(params)}
    message = ""
    ep = tuned(s.box, n, mu, accuracy=params["accuracy"], prefactor=pref)
    status = "converged"
    if params["induction"]:
        mu, message = induce(params, s, mu, ep)
        if "NOT converged" in message:
            status = "not-converged"
    efv = dipolar.dipolar(s.positions, mu, s.box, params=ep, boundary=params["boundary"],
                          prefactor=pref)
    volume = float(np.prod(s.box))
    w = efv.virial
    out = {"U_el": efv.energy / n, "P_z": w[2, 2] / volume,
           "P_xy": (w[0, 0] + w[1, 1]) / (2 * volume), "mu": float(np.sqrt(np.mean(mu**2))),
           "force_rms_error": ep.est_force_error, "n_force_evals": 1.0, **parameter_outputs(ep)}
    return {"outputs": out, "status": status, "message": message}


def induce(params, s, mu0, ep):
    """Self-consistent dipoles of eqn 14 (kernel.induction); returns (mu, message)."""
    from kernel import dipoles, induction
    _, alpha_p = dipoles.structure_dipoles(s, E=params["E"], eps_p=params["eps_p"],
                                           eps_m=params["eps_m"])
    mu, info = induction.induce(s.positions, s.box, mu0=mu0, alpha_p=alpha_p,
                                eps_m=params["eps_m"], params=ep, boundary=params["boundary"],
                                tol=1e-10)
    # when induction is on, its size is reported (docs/physics.md)
    msg = (f"induction ({info.get('method', '?')}): {info.get('iterations', '?')} iterations, "
           f"max |mu - mu0|/mu0 = {info.get('max_rel_change', float('nan')):.3e}"
           + ("" if info.get("converged", True) else ", NOT converged"))
    return mu, msg
