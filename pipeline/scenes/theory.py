"""Scene ``theory``: the closed forms of ``kernel.theory`` only (no particles, no Ewald)."""
from __future__ import annotations

import math

from pipeline.scenes.common import coupling, maxwell_strain, no_dipoles
from pipeline.scenes.registry import register

OUTPUTS = ("strain_maxwell", "eps_eff", "Y_eff", "r_p", "mu", "A", "E_c", "Gamma", "coupling")


@register("theory", outputs=OUTPUTS, params=("boundary", "method"), particles=False,
          memory=(0.0, 0.0))
def theory_scene(params: dict) -> dict:
    """Closed forms: Maxwell strain (eqn 47), eps~ (eqn 30), Y~ (eqn 31), lattice constant r_p,
    dipole moment (eqn 15), stability coefficient A (eqn A4), critical field E_c (eqn A5) and
    coupling Gamma (eqn 22), and the dipolar coupling g of the electro-elastic balance
    (kernel.theory.dipolar_coupling). No particles, no Ewald."""
    from kernel import dipoles, lattice, theory
    kind = params["lattice"]
    r_p = float(lattice.lattice_constant(kind, eta=params["eta"], sigma=params["sigma"]))
    common = {"eps_p": params["eps_p"], "eps_m": params["eps_m"]}
    mu = float(dipoles.dipole_moment(params["E"], sigma=params["sigma"], **common))
    notes = []
    if mu == 0:   # psi = E_elastic / V_ij is infinite without dipoles: nothing can clamp
        A = math.inf
        notes.append(f"A is infinite ({no_dipoles(params)}: no dipolar attraction)")
    else:
        A = float(theory.stability_A(E=params["E"], sigma=params["sigma"], Y=params["Y"],
                                     r_p=r_p, **common))
    if mu == 0:
        gamma = 0.0
    elif params["temperature"] > 0:
        gamma = float(theory.coupling_lattice(mu=mu, eps_m=params["eps_m"], r_p=r_p,
                                              temperature=params["temperature"]))
    else:
        gamma = math.inf
        notes.append("Gamma is infinite at T = 0 (no thermal energy)")
    out = {
        "strain_maxwell": maxwell_strain(params),
        "eps_eff": float(theory.effective_permittivity(eta=params["eta"], **common)),
        "Y_eff": float(theory.composite_modulus(Y=params["Y"], eta=params["eta"])),
        "r_p": r_p, "mu": mu,
        "A": A,
        "E_c": float(theory.critical_field(Y=params["Y"], rp_reduced=r_p / params["sigma"],
                                           **common)),
        "Gamma": gamma,
        "coupling": coupling(params),
        "n_force_evals": 0.0,
    }
    return {"outputs": out, "status": "converged", "message": "; ".join(notes)}
