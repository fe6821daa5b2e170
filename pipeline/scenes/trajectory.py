"""Scene ``trajectory``: the md protocol of Appendix B with its time series: P_z_t, P_xy_t,
dP_t = P_z - P_xy, strain_t and n_contacts_t (dim ``time``, block averages of at most
MAX_TIME_POINTS points) and cycle_time, cycle_strain, cycle_dP, cycle_n_contacts (dim
``cycle``): together they show a run through contacts (pairs falling into the core, the dipolar
stress they release, the strain following)."""
from __future__ import annotations

import numpy as np

from pipeline.scenes.common import structure
from pipeline.scenes.registry import register
from pipeline.scenes.strain import (SOLVER_PARAMS, STRAIN_OUTPUTS, STRUCTURE_OUTPUTS, solve,
                                    tiny_strain)

TIME_SERIES = ("P_z", "P_xy", "dP", "strain", "n_contacts")
"""Per-step series of ``solve_md(record=True)`` stored as <name>_t (dim time)."""

CYCLE_SERIES = ("cycle_time", "cycle_strain", "cycle_dP", "cycle_n_contacts")
"""Per-cycle series stored whole (dim cycle)."""

MAX_TIME_POINTS = 4000
"""Per-step series longer than this are averaged in contiguous blocks (display resolution;
the per-cycle series are kept whole)."""


def _blocks(x: np.ndarray, m: int) -> np.ndarray:
    n = len(x) // m * m
    head = x[:n].reshape(-1, m).mean(axis=1)
    return np.concatenate([head, [x[n:].mean()]]) if n < len(x) else head


@register("trajectory", outputs=STRAIN_OUTPUTS + STRUCTURE_OUTPUTS, params=SOLVER_PARAMS,
          tiny=tiny_strain,
          springs=True, memory=(0.0, 3.5e4))
def trajectory(params: dict) -> dict:
    """The md protocol with its time series (module docstring: TIME_SERIES as <name>_t, dim
    ``time``; CYCLE_SERIES, dim ``cycle``)."""
    if params["method"] != "md":
        raise ValueError("the trajectory scene needs method: md (the quasistatic and linear "
                         "methods have no time)")
    s = structure(params)
    res, outputs = solve(params, s, record=True)
    dims, coords = {}, {}
    ser = res.series or {}
    if len(ser.get("time", ())):
        m = max(1, int(np.ceil(len(ser["time"]) / MAX_TIME_POINTS)))
        coords["time"] = _blocks(np.asarray(ser["time"], float), m)
        for name in TIME_SERIES:
            outputs[f"{name}_t"] = _blocks(np.asarray(ser[name], float), m)
            dims[f"{name}_t"] = ("time",)
    if len(ser.get("cycle_strain", ())):
        coords["cycle"] = np.arange(1, len(ser["cycle_strain"]) + 1)
        for name in CYCLE_SERIES:
            outputs[name] = np.asarray(ser[name], float)
            dims[name] = ("cycle",)
    return {"outputs": outputs, "dims": dims, "coords": coords, "status": res.status,
            "message": res.message}
