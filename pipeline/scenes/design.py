"""Scene ``design``: for perfect lattices, the strain per V^2 beside the Maxwell term and the
onset field of instability of the quasi-static balance (``kernel.onset``): the design map
(docs/design-map.md)."""
from __future__ import annotations

import time

import numpy as np

from kernel.constants import GAMMA
from kernel.sizes import cells_per_edge

from pipeline.scenes.common import model, structure, tiny_size
from pipeline.scenes.registry import register

OUTPUTS = ("strain_coefficient", "strain_coefficient_err", "strain_coefficient_maxwell",
           "E_onset", "strain_onset", "onset_mode", "E_fold", "E_onset_linear",
           "strain_maxwell_onset", "E_c", "chi", "Y_MD", "n_force_evals", "spring_curvature",
           "dipolar_curvature")

VARIABLES = {
    "spring_curvature": ("N/m", "spring curvature of the soft lattice mode at the stress-free "
                                "start (0: a floppy mode of the network)"),
    "dipolar_curvature": ("N/m", "dipolar curvature of the soft lattice mode at the stress-free "
                                 "start, at the task's field (negative: it softens the mode)"),
}

MIN_CELLS = 3
"""The spring network's minimum image needs 3 cells per edge (kernel.onset)."""

CHECKED = ("E", "eps_p", "eps_m", "lattice", "delta", "induction", "N", "n_cells")


def check(p: dict):
    """(parameter, reason) of a combination the design scene cannot compute, or None: it needs
    perfect lattices (a Brillouin zone), the bare dipoles of eqn 15, a reference field E > 0,
    contrast, and a spring network of at least 3 cells per edge."""
    if not p["E"] > 0:
        return "E", ("the design scene needs a reference field E > 0 (every output is "
                     "independent of its value)")
    if p["eps_p"] == p["eps_m"]:
        return "eps_p", "equals eps_m: without contrast there are no dipoles and no onset"
    if p["lattice"] not in GAMMA:
        return "lattice", ("the design scene computes perfect lattices (sc, bcc, fcc): a random "
                           "structure has no Brillouin zone")
    if p["delta"] > 0:
        return "delta", ("the design scene computes perfect lattices: delta must be 0 "
                         "(displaced sites: use the linear or strain scene)")
    if p["induction"]:
        return "induction", ("the design scene uses the bare dipoles of eqn 15: induction must "
                             "be false")
    cells = cells_per_edge(p["lattice"], p["N"], p["n_cells"])
    if cells < MIN_CELLS:
        return ("n_cells" if p["n_cells"] is not None else "N",
                f"the design scene needs at least {MIN_CELLS} cells per edge (the spring "
                f"network's minimum image), got {cells}")
    return None


@register("design", outputs=OUTPUTS, params=("boundary", "springs", "max_extension"),
          tiny=tiny_size, check=check, check_params=CHECKED, variables=VARIABLES)
def design_scene(params: dict) -> dict:
    """What a composite maker reads off a perfect lattice (``kernel.onset``): the strain
    coefficient Sigma/E^2 [m^2/V^2] (``kernel.linear``, the task's boundary) beside the Maxwell
    coefficient of eqn 47 (a contraction), and the field up to which the quasi-static balance
    stays a stable minimum, E_onset [V/m], with the strain there and how it ends (onset_mode:
    the index in ``kernel.onset.ONSET_MODES``), the end of the branch E_fold, the small-strain
    estimate E_onset_linear and eqn A5's E_c. The onset is that of the infinite lattice (the
    whole Brillouin zone): the task's N sets only the box of the strain coefficient, which is
    the same for every N on a perfect lattice. The E of the task is a reference: every output
    is independent of it (the dipolar terms scale as E^2), the dipolar curvature excepted.

    Status ``unstable`` where the stress-free lattice is unstable at any field (E_onset = 0:
    the dipoles soften a floppy mode of the springs, ``kernel.onset``): its balance is not a
    stable minimum, so Sigma/E^2 and its error are NaN (the formal value is in the message),
    like every strain without a stable equilibrium."""
    from kernel import linear, onset, theory
    t0 = time.perf_counter()
    s = structure(params)
    m = model(params, s)
    lin = linear.linear_strain(m, displacements=False)
    net = onset.lattice_network(m)
    res = onset.onset_field(net)
    maxwell = -float(theory.maxwell_strain_coefficient(
        eps_p=params["eps_p"], eps_m=params["eps_m"], Y=params["Y"], eta=params["eta"]))
    e_c = float(theory.critical_field(eps_p=params["eps_p"], eps_m=params["eps_m"],
                                      Y=params["Y"], rp_reduced=net.r_p / params["sigma"]))
    check = abs(res.strain_coefficient / lin.strain_coefficient - 1.0)
    outputs = {"strain_coefficient": lin.strain_coefficient,
               "strain_coefficient_err": lin.strain_coefficient_err,
               "strain_coefficient_maxwell": maxwell, "E_onset": res.E_onset,
               "strain_onset": res.strain_onset,
               "onset_mode": float(onset.ONSET_MODES.index(res.mode)), "E_fold": res.E_fold,
               "E_onset_linear": res.E_linear, "strain_maxwell_onset": maxwell * res.E_onset ** 2,
               "E_c": e_c, "chi": m.chi, "Y_MD": m.Y_MD,
               "n_force_evals": float(lin.n_force_evals),
               "onset_wavevector": np.asarray(res.k_soft, float),
               "onset_polarisation": np.asarray(res.polarisation, float),
               "spring_curvature": res.spring_curvature,
               "dipolar_curvature": res.dipolar_curvature,
               "wall_time": time.perf_counter() - t0}
    message = (f"onset: {res.mode} at E = {res.E_onset:.4g} V/m (strain {res.strain_onset:+.4g}); "
               f"branch ends (fold) at {res.E_fold:.4g} V/m; small-strain Bloch onset "
               f"{res.E_linear:.4g} V/m; Sigma/E^2 = {lin.strain_coefficient:.4e} m^2/V^2 "
               f"(lattice sums agree to {check:.1e}); {res.n_k} wavevectors")
    if res.status != "converged":
        outputs["strain_coefficient"] = outputs["strain_coefficient_err"] = float("nan")
        message = f"{res.message}; {message}"
    return {"outputs": outputs,
            "dims": {"onset_wavevector": ("xyz",), "onset_polarisation": ("xyz",)},
            "coords": {"xyz": np.array(["x", "y", "z"], dtype=object)},
            "status": res.status, "message": message}
