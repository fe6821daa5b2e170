"""Scene ``convergence``: the Ewald trade-off for one structure, with the production method:
RMS force error [N] and energy error [J/particle] at the task's ``accuracy`` against a tight
reference (plain Ewald with exact erfc at ``reference_accuracy``), next to the measured time
per force evaluation [s] and the estimated error. A campaign puts ``accuracy`` on a grid axis
to get the error-vs-time curve as a cube."""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from pipeline.scenes.common import (PARAMETER_OUTPUTS, dipoles_of, no_dipoles, parameter_outputs,
                                    structure, tiny_size, tuned)
from pipeline.scenes.registry import register

OUTPUTS = ("force_rms_error", "force_rms_error_est", "energy_error", "time_per_eval",
           "U_el") + PARAMETER_OUTPUTS


def median_time(fn, repeats=3):
    """(last result, median wall time [s]) of ``repeats`` calls of ``fn``."""
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, float(np.median(times))


# memory: the reference's real-space pairs within a cut-off that grows with the box (~N^2)
@register("convergence", outputs=OUTPUTS,
          params=("boundary", "method", "reference_accuracy", "polydispersity"),
          tiny=tiny_size, memory=(48.0, 1.0e5))
def convergence(params: dict) -> dict:
    """Measured force/energy errors of the production method at ``accuracy`` against plain Ewald
    with exact erfc at ``reference_accuracy``, and the median wall time of one force evaluation
    (3 repeats) at ``accuracy``."""
    from kernel import dipolar
    s = structure(params)
    n = len(s.positions)
    mu, pref = dipoles_of(params, s)
    if not np.any(mu):
        raise ValueError(f"the convergence scene needs E > 0 and eps_p != eps_m "
                         f"({no_dipoles(params)})")
    ep = tuned(s.box, n, mu, accuracy=params["accuracy"], prefactor=pref)
    ref = dataclasses.replace(tuned(s.box, n, mu, accuracy=params["reference_accuracy"],
                                    prefactor=pref, method="ewald"), exact=True)

    def run(p):
        return dipolar.dipolar(s.positions, mu, s.box, params=p, boundary=params["boundary"],
                               prefactor=pref)
    run(ep)  # first call outside the timing (allocation, any lazy compilation)
    efv, t_eval = median_time(lambda: run(ep))
    efv_ref = run(ref)
    df = efv.forces - efv_ref.forces
    out = {"force_rms_error": float(np.sqrt(np.mean(np.sum(df**2, axis=1)))),
           "force_rms_error_est": ep.est_force_error,
           "energy_error": abs(efv.energy - efv_ref.energy) / n,
           "time_per_eval": t_eval, "U_el": efv_ref.energy / n, "n_force_evals": 5.0,
           **parameter_outputs(ep)}
    return {"outputs": out, "status": "converged", "message": ""}
