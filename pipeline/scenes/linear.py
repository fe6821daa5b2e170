"""Scene ``linear``: the linear-response strain coefficient Sigma/E^2 of one structure for
every boundary convention at once (one dipolar evaluation and one CG solve; an extra dim
``boundary``)."""
from __future__ import annotations

import time

import numpy as np

from kernel.constants import BOUNDARIES, DEFAULT_BOUNDARY

from pipeline.scenes.common import model, structure, tiny_size
from pipeline.scenes.registry import register

_PER_BOUNDARY = ("strain_coefficient", "strain_coefficient_err", "strain_coefficient_frozen",
                 "strain_coefficient_relaxation", "strain", "strain_err", "dP_dip", "U_el")


@register("linear", outputs=_PER_BOUNDARY + ("Y_relaxed", "chi", "Y_MD", "mu",
                                             "force_rms_error", "n_force_evals",
                                             "cg_iterations"),
          params=("springs", "max_extension", "polydispersity"), tiny=tiny_size,
          memory=(0.0, 1.0e4))
def linear_scene(params: dict) -> dict:
    """Linear-response strain (``kernel.linear.linear_strain_boundaries``) of one structure for
    every boundary convention (dim ``boundary``): the coefficient Sigma/E^2 [m^2/V^2] with its
    frozen-structure and relaxation parts, and the strain at the task's E. One dipolar
    evaluation and one CG solve; the conventions differ only by the surface term's shape
    derivative."""
    from kernel import linear
    if params["induction"]:
        raise ValueError("the linear scene computes every boundary from one set of dipoles; "
                         "with induction the dipoles depend on the boundary: use the strain "
                         "scene with method: linear and a boundary axis")
    t0 = time.perf_counter()
    s = structure(params)
    m = model(params, s, boundary=DEFAULT_BOUNDARY)
    results = linear.linear_strain_boundaries(m, displacements=False)
    e2 = params["E"] ** 2 if params["E"] else float("nan")
    rows = [results[b] for b in BOUNDARIES]
    per = {"strain_coefficient": [r.strain_coefficient for r in rows],
           "strain_coefficient_err": [r.strain_coefficient_err for r in rows],
           "strain_coefficient_frozen": [r.strain_frozen / e2 for r in rows],
           "strain_coefficient_relaxation": [r.strain_relaxation / e2 for r in rows],
           "strain": [r.strain for r in rows], "strain_err": [r.strain_err for r in rows],
           "dP_dip": [r.dP_dip for r in rows],
           "U_el": [float(r.details.get("U_el", 0.0)) for r in rows]}
    r = results[DEFAULT_BOUNDARY]
    outputs = {k: np.asarray(v, float) for k, v in per.items()}
    outputs.update(Y_relaxed=r.Y_relaxed, chi=m.chi, Y_MD=m.Y_MD, mu=m.mu_rms,
                   force_rms_error=r.force_rms_error, n_force_evals=float(r.n_force_evals),
                   cg_iterations=float(r.cg_iterations), wall_time=time.perf_counter() - t0)
    return {"outputs": outputs, "dims": {k: ("boundary",) for k in per},
            "coords": {"boundary": np.array(BOUNDARIES, dtype=object)}, "status": r.status,
            "message": r.message}
