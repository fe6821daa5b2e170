"""Scene ``strain``: the strain at the balance point P_z = P_xy (eqn 46) with the task's method:
the solvers of ``kernel.solvers`` (``quasistatic``, ``md``), or the exact small-field limit
(``method: linear``, ``kernel.linear``). An ``E = 0`` task skips electrostatics (strain 0, status
converged: kernel.solvers). The trajectory scene (:mod:`pipeline.scenes.trajectory`) runs the
same solve with the md time series."""
from __future__ import annotations

import time

import numpy as np

from kernel.constants import DEFAULT_RELAXATION

from pipeline.scenes.common import coupling, maxwell_strain, model, structure, tiny_size
from pipeline.scenes.registry import register

MD_PARAMS = ("s", "t_equil", "t_gather", "max_cycles", "refine_s", "s_min", "n_window",
             "strain_limit", "max_inner_steps", "energy_tol")
"""Settings of the md protocol (kernel.solvers.solve_md), every limit that can stop a run
among them (its message names the parameter)."""

SOLVER_PARAMS = ("boundary", "method", *MD_PARAMS, "strain_tol", "springs", "max_extension",
                 "polydispersity")
"""What every strain solve reads (strain and trajectory scenes)."""

QUASISTATIC_PARAMS = ("max_relax_steps", "max_expansions", "max_saddle_restarts",
                      "max_branch_restarts")
"""The quasi-static solver's limits (kernel.solvers.solve_quasistatic), campaign parameters."""

STRAIN_PARAMS = SOLVER_PARAMS + ("keep_positions", "relax") + QUASISTATIC_PARAMS

STRAIN_OUTPUTS = ("strain", "strain_err", "P_z", "P_xy", "U_el", "chi", "Y_MD", "mu",
                  "force_rms_error", "n_force_evals", "n_contacts", "E_first_contact",
                  "strain_maxwell", "coupling")

STRUCTURE_OUTPUTS = ("n_clusters", "largest_cluster", "cluster_fraction", "mean_cluster_size",
                     "mean_extent_z", "spans_z", "n_spanning_z", "contact_cos2")
"""What the structure did (kernel.structure), at the task's end (n_contacts is the solver's)."""

def _budget(params: dict) -> dict:
    """The task budget (campaign parameters max_force_evals, max_task_seconds), passed whole."""
    evals = params.get("max_force_evals")
    return {"max_force_evals": None if evals is None else int(evals),
            "max_seconds": params.get("max_task_seconds")}


def _solver_options(params: dict, *, record: bool) -> dict:
    """The kernel.solvers options of a task (only those of its method)."""
    budget = _budget(params)
    if params["method"] == "md":
        return {"dt": params["dt"], "temperature": params["temperature"],
                "t_equil": params["t_equil"], "t_gather": params["t_gather"], "s": params["s"],
                "max_cycles": int(params["max_cycles"]), "refine_s": bool(params["refine_s"]),
                "s_min": float(params["s_min"]), "n_window": int(params["n_window"]),
                "strain_limit": float(params["strain_limit"]),
                "max_inner_steps": int(params["max_inner_steps"]),
                "energy_tol": float(params["energy_tol"]),
                "seed": int(params["seed"]), "record": record, **budget}
    # counts may arrive as floats (task JSON); None (max_relax_steps) means the budget bounds it
    limits = {name: None if params[name] is None else int(params[name])
              for name in QUASISTATIC_PARAMS if name in params}
    return {"strain_tol": params["strain_tol"], "record": False, **limits, **budget}


def _strain_outputs(res) -> dict:
    return {name: float(getattr(res, name)) for name in STRAIN_OUTPUTS[:-2]}


def structure_outputs(m, res) -> dict:
    """The contact structure of the particles where the solve ended (kernel.structure, with the
    core's own contact criterion); NaN when the solve left no positions."""
    from kernel import structure as contacts
    positions = np.asarray(res.positions, float)
    if positions.ndim != 2 or not np.all(np.isfinite(positions)):
        return {name: float("nan") for name in STRUCTURE_OUTPUTS}
    scalars = contacts.core_structure(positions, np.asarray(res.box, float), m.core).scalars()
    return {name: scalars[name] for name in STRUCTURE_OUTPUTS}


_LINEAR_PARTS = ("strain_coefficient", "strain_coefficient_err", "strain_frozen",
                 "strain_frozen_err", "strain_relaxation", "strain_relaxation_err", "dP_dip")


def _linear_outputs(res, m) -> dict:
    """Outputs of one ``kernel.linear.LinearResult`` (P_z and P_xy are not solved for: NaN)."""
    out = {name: float(getattr(res, name)) for name in _LINEAR_PARTS}
    out.update(strain=res.strain, strain_err=res.strain_err, P_z=float("nan"),
               P_xy=float("nan"), U_el=float(res.details.get("U_el", 0.0)), chi=m.chi,
               Y_MD=m.Y_MD, Y_relaxed=res.Y_relaxed, mu=m.mu_rms,
               force_rms_error=res.force_rms_error, n_force_evals=float(res.n_force_evals),
               cg_iterations=float(res.cg_iterations), n_contacts=0.0,
               E_first_contact=float("nan"))
    return out


def solve(params: dict, s, *, record: bool):
    """(result, outputs, wall time [s]) of a strain task with its method; the quasi-static
    relaxations of a structure that needs them start from the linear-response displacement
    (``kernel.linear.warm_start``)."""
    from kernel import linear, solvers
    t0 = time.perf_counter()
    m = model(params, s)
    if params["method"] == "linear":
        res = linear.linear_strain(m)
        outputs = _linear_outputs(res, m)
    else:
        options = _solver_options(params, record=record)
        if params["method"] == "quasistatic" and (s.kind == "random" or s.delta > 0):
            options["initial_displacement"] = linear.warm_start(m)
        relax = params.get("relax", DEFAULT_RELAXATION)
        res = solvers.solve_strain(m, method=params["method"], relax=relax, **options)
        outputs = _strain_outputs(res)
        outputs.update(structure_outputs(m, res))
        if params["method"] == "md":   # when the run went through its first contact
            outputs["t_first_contact"] = float(res.details.get("t_first_contact", np.nan))
        if relax == "orthorhombic":   # only then: cubes of the tetragonal default stay as they were
            outputs.update(lateral_ratio=float(res.lateral_ratio),
                           lateral_ratio_err=float(res.lateral_ratio_err),
                           L_x=float(res.box[0]), L_y=float(res.box[1]), L_z=float(res.box[2]))
    outputs["strain_maxwell"] = maxwell_strain(params)
    outputs["coupling"] = coupling(params)
    outputs["wall_time"] = time.perf_counter() - t0    # the model build (chi calibration) too
    return res, outputs


def _positions(s, res) -> tuple[dict, dict, dict]:
    """positions_start/final (atom, xyz) [m] and box_start/final (xyz) [m] (paper Fig. 4)."""
    n = len(s.positions)
    outputs = {"positions_start": np.asarray(s.positions, float),
               "positions_final": np.asarray(res.positions, float),
               "box_start": np.asarray(s.box, float), "box_final": np.asarray(res.box, float)}
    dims = {"positions_start": ("atom", "xyz"), "positions_final": ("atom", "xyz"),
            "box_start": ("xyz",), "box_final": ("xyz",)}
    coords = {"atom": np.arange(n), "xyz": np.array(["x", "y", "z"], dtype=object)}
    return outputs, dims, coords


def tiny_strain(params: dict) -> dict:
    """The warm-up copy of a strain task: the smallest system, and one short md cycle."""
    p = tiny_size(params)
    if p["method"] == "md":
        # the same compiled code on a very short run: 1 cycle of a few steps
        from kernel.solvers import DEFAULT_DT
        dt = DEFAULT_DT if p["dt"] == "auto" else p["dt"]
        p["t_equil"], p["t_gather"], p["max_cycles"] = 4 * dt, 2 * dt, 1
    return p


@register("strain", outputs=STRAIN_OUTPUTS + STRUCTURE_OUTPUTS, params=STRAIN_PARAMS,
          tiny=tiny_strain,
          springs=True, memory=(0.0, 3.5e4))
def strain(params: dict) -> dict:
    """Strain at the balance point P_z = P_xy (eqn 46) with the task's method, plus the start and
    final configurations when ``keep_positions`` is set (only Fig. 4 draws them: N x 6 numbers
    per task otherwise). E = 0 needs no electrostatics (strain 0: kernel.solvers)."""
    s = structure(params)
    res, outputs = solve(params, s, record=False)
    dims, coords = {}, {}
    if params["keep_positions"] and params["method"] != "linear":
        pos, dims, coords = _positions(s, res)
        outputs.update(pos)
    return {"outputs": outputs, "dims": dims, "coords": coords, "status": res.status,
            "message": res.message}
