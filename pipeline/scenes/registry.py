"""Scenes: which kernel calls a task needs. A registry ``SCENES[name] -> Scene``.

A scene's ``run(params) -> dict`` takes the FULL parameter set of one task (SI units, see
:data:`pipeline.campaign.validation.PARAMS`) and returns::

    {"outputs": {variable: scalar or 1-D array},   # names/units in pipeline.store.store.VARIABLES
     "coords": {dim: 1-D array},                   # extra dims, e.g. "time" for trajectories
     "dims": {variable: (dim, ...)},               # extra dims of the array outputs
     "status": one of kernel.constants.TASK_STATUSES,
     "message": str}

A scene computes only what its outputs need: ``energy`` never builds
springs or runs dynamics, ``theory`` never touches the particle kernel, an ``E = 0`` strain
task skips electrostatics (strain 0, status converged). Exceptions are not caught here: the
executor records them as status ``failed``.

Scenes:

- ``energy``: electrostatic energy per particle U_el [J] (and the electrostatic pressures) of a
  frozen starting structure: ``lattice.make_structure`` -> ``dipoles.dipole_moment`` ->
  ``dipolar.tune`` -> ``dipolar.dipolar``, with the method production uses for that size
  (``dipolar.choose_method``: SPME from N = 50 on).
- ``convergence``: the Ewald trade-off for one structure, with the production method: RMS force
  error [N] and energy error [J/particle] at the task's ``accuracy`` against a tight reference
  (plain Ewald with exact erfc at ``reference_accuracy``), next to the measured time per force
  evaluation [s] and the estimated error. A campaign puts ``accuracy`` on a grid axis to get the
  error-vs-time curve as a cube.
- ``strain``, ``trajectory``: the strain solvers (``kernel.forcefield``/``kernel.solvers``), or
  with ``method: linear`` the exact small-field limit (``kernel.linear``).
- ``linear``: the linear-response strain coefficient Sigma/E^2 for every boundary convention at
  once (one dipolar evaluation and one CG solve per structure; an extra dim ``boundary``).
- ``design``: for perfect lattices, Sigma/E^2 beside the Maxwell term and the onset field of
  instability of the quasi-static balance (``kernel.onset``): the design map.
- ``theory``: closed forms of ``kernel.theory`` only.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Scene:
    """A registered scene: ``run(params) -> result dict``; ``outputs``: the scalar variables it
    always returns (the cube has them even when every task is missing); ``tiny(params)``: a
    cheap copy of a task that compiles the same Numba code (the parent's warm-up)."""

    name: str
    run: Callable[[dict], dict]
    outputs: tuple
    tiny: Callable[[dict], dict] | None = None
    doc: str = ""


SCENES: dict[str, Scene] = {}


def register(name: str, *, outputs: tuple, tiny: Callable | None = None):
    """Decorator adding a scene function to :data:`SCENES`."""
    def deco(fn):
        SCENES[name] = Scene(name=name, run=fn, outputs=tuple(outputs), tiny=tiny,
                             doc=(fn.__doc__ or "").strip())
        return fn
    return deco


def _tiny_size(params: dict) -> dict:
    """The same task on the smallest system the kernel builds (compiles the same code)."""
    p = dict(params)
    # n_cells = 3: the smallest lattice with a unique minimum image for every bond (springs)
    if p["lattice"] == "random":
        p["N"], p["n_cells"] = 64, None
    else:
        p["n_cells"] = 3
        p["N"] = {"sc": 1, "bcc": 2, "fcc": 4}[p["lattice"]] * 27
    p["delta"] = 0.0
    return p


# --- shared kernel steps ---------------------------------------------------------------------

def structure(params: dict):
    """The starting structure of a task (kernel.lattice.make_structure)."""
    from kernel import lattice
    kind = params["lattice"]
    size = ({"n_particles": int(params["N"])} if kind == "random"
            else {"n_cells": int(params["n_cells"])})
    return lattice.make_structure(kind, eta=params["eta"], sigma=params["sigma"],
                                  ell=params["ell"], delta=params["delta"],
                                  seed=int(params["seed"]),
                                  polydispersity=params.get("polydispersity", 0.0), **size)


def dipoles_of(params: dict, s):
    """(mu (N,) [C m], prefactor [m/F]): the induced z-dipoles of eqn 15 (slab host) of the
    structure ``s`` (per particle from its radius when polydisperse)."""
    from kernel import dipoles
    mu, _ = dipoles.structure_dipoles(s, E=params["E"], eps_p=params["eps_p"],
                                      eps_m=params["eps_m"])
    return mu, float(dipoles.prefactor(params["eps_m"]))


def _no_dipoles(params: dict) -> str:
    """Why a task has no dipoles (E = 0, or particles as polarisable as the matrix)."""
    if params["E"] == 0:
        return "E = 0: no dipoles"
    return "eps_p = eps_m: the particles carry no dipole (beta = 0, eqn 15)"


def _tuned(box, n, mu, *, accuracy, prefactor, method="auto"):
    """Dipolar parameters at ``accuracy`` (``dipolar.tune``; "auto": the production method)."""
    from kernel import dipolar
    mu_rms = float(np.sqrt(np.mean(mu**2)))
    return dipolar.tune(box, n, mu_rms, accuracy=accuracy, prefactor=prefactor, method=method,
                        spread=dipolar.moment_spread(mu))


def _parameter_outputs(ep) -> dict:
    """alpha, r_cut and the reciprocal cutoff: k_max (plain Ewald) or mesh and order (SPME), NaN
    for the method not used."""
    from kernel import dipolar
    spme = isinstance(ep, dipolar.PMEParams)
    nan = float("nan")
    return {"alpha": ep.alpha, "r_cut": ep.r_cut,
            "k_max": nan if spme else float(max(ep.k_max)),
            "mesh": float(max(ep.mesh)) if spme else nan, "order": float(ep.order) if spme else nan}


_PARAMETER_OUTPUTS = ("alpha", "r_cut", "k_max", "mesh", "order")


# --- energy ----------------------------------------------------------------------------------

@register("energy", outputs=("U_el", "P_z", "P_xy", "mu", "force_rms_error", "n_force_evals")
          + _PARAMETER_OUTPUTS, tiny=_tiny_size)
def energy(params: dict) -> dict:
    """U_el per particle [J] and electrostatic pressures [Pa] of the frozen starting structure."""
    from kernel import dipolar
    s = structure(params)
    n = len(s.positions)
    mu, pref = dipoles_of(params, s)
    if not np.any(mu):
        zero = {"U_el": 0.0, "P_z": 0.0, "P_xy": 0.0, "mu": 0.0, "force_rms_error": 0.0,
                "n_force_evals": 0.0}
        return {"outputs": zero, "status": "converged", "message": _no_dipoles(params)}
    message = ""
    ep = _tuned(s.box, n, mu, accuracy=params["accuracy"], prefactor=pref)
    status = "converged"
    if params["induction"]:
        mu, message = _induce(params, s, mu, ep)
        if "NOT converged" in message:
            status = "not-converged"
    efv = dipolar.dipolar(s.positions, mu, s.box, params=ep, boundary=params["boundary"],
                          prefactor=pref)
    volume = float(np.prod(s.box))
    w = efv.virial
    out = {"U_el": efv.energy / n, "P_z": w[2, 2] / volume,
           "P_xy": (w[0, 0] + w[1, 1]) / (2 * volume), "mu": float(np.sqrt(np.mean(mu**2))),
           "force_rms_error": ep.est_force_error, "n_force_evals": 1.0, **_parameter_outputs(ep)}
    return {"outputs": out, "status": status, "message": message}


def _induce(params, s, mu0, ep):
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


# --- convergence (accuracy of the production method vs run time) ----------------------------

def _median_time(fn, repeats=3):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, float(np.median(times))


@register("convergence", outputs=("force_rms_error", "force_rms_error_est", "energy_error",
                                  "time_per_eval", "U_el") + _PARAMETER_OUTPUTS,
          tiny=_tiny_size)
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
                         f"({_no_dipoles(params)})")
    ep = _tuned(s.box, n, mu, accuracy=params["accuracy"], prefactor=pref)
    ref = dataclasses.replace(_tuned(s.box, n, mu, accuracy=params["reference_accuracy"],
                                     prefactor=pref, method="ewald"), exact=True)

    def run(p):
        return dipolar.dipolar(s.positions, mu, s.box, params=p, boundary=params["boundary"],
                               prefactor=pref)
    run(ep)  # first call outside the timing (allocation, any lazy compilation)
    efv, t_eval = _median_time(lambda: run(ep))
    efv_ref = run(ref)
    df = efv.forces - efv_ref.forces
    out = {"force_rms_error": float(np.sqrt(np.mean(np.sum(df**2, axis=1)))),
           "force_rms_error_est": ep.est_force_error,
           "energy_error": abs(efv.energy - efv_ref.energy) / n,
           "time_per_eval": t_eval, "U_el": efv_ref.energy / n, "n_force_evals": 5.0,
           **_parameter_outputs(ep)}
    return {"outputs": out, "status": "converged", "message": ""}


# --- strain (the solvers of kernel.solvers) -------------------------------------------------

_STRAIN_OUTPUTS = ("strain", "strain_err", "P_z", "P_xy", "U_el", "chi", "Y_MD", "mu",
                   "force_rms_error", "n_force_evals", "n_contacts", "E_first_contact",
                   "strain_maxwell")

QUASISTATIC_MAX_FORCE_EVALS = 2000
"""The quasi-static solver's own limit (``solve_quasistatic``): a task budget above it does not
let a stuck root search run on."""


def _budget(params: dict, method: str) -> dict:
    """The task budget (campaign parameters max_force_evals, max_task_seconds)."""
    evals = params.get("max_force_evals")
    if method == "quasistatic":
        evals = min(evals, QUASISTATIC_MAX_FORCE_EVALS) if evals else QUASISTATIC_MAX_FORCE_EVALS
    return {"max_force_evals": None if evals is None else int(evals),
            "max_seconds": params.get("max_task_seconds")}


def _solver_options(params: dict, *, record: bool) -> dict:
    """The kernel.solvers options of a task (only those of its method)."""
    budget = _budget(params, params["method"])
    if params["method"] == "md":
        return {"dt": params["dt"], "temperature": params["temperature"],
                "t_equil": params["t_equil"], "t_gather": params["t_gather"], "s": params["s"],
                "max_cycles": int(params["max_cycles"]), "refine_s": bool(params["refine_s"]),
                "seed": int(params["seed"]), "record": record, **budget}
    return {"strain_tol": params["strain_tol"], "record": False, **budget}


def _model(params: dict, s, *, boundary=None):
    from kernel import forcefield
    return forcefield.build_model(s, E=params["E"], Y=params["Y"], eps_p=params["eps_p"],
                                  eps_m=params["eps_m"],
                                  boundary=boundary or params["boundary"],
                                  accuracy=params["accuracy"], induction=params["induction"],
                                  density=params["density"],
                                  spring_law=params.get("springs", "hookean"),
                                  max_extension=params.get("max_extension"))


def _maxwell_strain(params: dict) -> float:
    """Eqn 26 with the composite eps~ and Y~ of eqns 30-31 (eqn 47): a contraction [1]."""
    from kernel import theory
    coef = theory.maxwell_strain_coefficient(eps_p=params["eps_p"], eps_m=params["eps_m"],
                                             Y=params["Y"], eta=params["eta"])
    return -float(coef) * params["E"] ** 2


def _strain_outputs(res) -> dict:
    return {name: float(getattr(res, name)) for name in _STRAIN_OUTPUTS[:-1]}


_LINEAR_PARTS = ("strain_coefficient", "strain_coefficient_err", "strain_frozen",
                 "strain_frozen_err", "strain_relaxation", "strain_relaxation_err", "dP_dip")


def _linear_outputs(res, model) -> dict:
    """Outputs of one ``kernel.linear.LinearResult`` (P_z and P_xy are not solved for: NaN)."""
    out = {name: float(getattr(res, name)) for name in _LINEAR_PARTS}
    out.update(strain=res.strain, strain_err=res.strain_err, P_z=float("nan"),
               P_xy=float("nan"), U_el=float(res.details.get("U_el", 0.0)), chi=model.chi,
               Y_MD=model.Y_MD, Y_relaxed=res.Y_relaxed, mu=model.mu_rms,
               force_rms_error=res.force_rms_error, n_force_evals=float(res.n_force_evals),
               cg_iterations=float(res.cg_iterations), n_contacts=0.0,
               E_first_contact=float("nan"))
    return out


def _solve(params: dict, s, *, record: bool):
    """(result, outputs, wall time [s]) of a strain task with its method; the quasi-static
    relaxations of a structure that needs them start from the linear-response displacement
    (``kernel.linear.warm_start``)."""
    from kernel import linear, solvers
    t0 = time.perf_counter()
    model = _model(params, s)
    if params["method"] == "linear":
        res = linear.linear_strain(model)
        outputs = _linear_outputs(res, model)
    else:
        options = _solver_options(params, record=record)
        if params["method"] == "quasistatic" and (s.kind == "random" or s.delta > 0):
            options["initial_displacement"] = linear.warm_start(model)
        relax = params.get("relax", "tetragonal")
        res = solvers.solve_strain(model, method=params["method"], relax=relax, **options)
        outputs = _strain_outputs(res)
        if relax == "orthorhombic":     # only then: cubes of the tetragonal default stay as they were
            outputs.update(lateral_ratio=float(res.lateral_ratio),
                           lateral_ratio_err=float(res.lateral_ratio_err),
                           L_x=float(res.box[0]), L_y=float(res.box[1]), L_z=float(res.box[2]))
    outputs["strain_maxwell"] = _maxwell_strain(params)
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


def _tiny_strain(params: dict) -> dict:
    p = _tiny_size(params)
    if p["method"] == "md":
        # the same compiled code on a very short run: 1 cycle of a few steps
        from kernel.solvers import DEFAULT_DT
        dt = DEFAULT_DT if p["dt"] == "auto" else p["dt"]
        p["t_equil"], p["t_gather"], p["max_cycles"] = 4 * dt, 2 * dt, 1
    return p


@register("strain", outputs=_STRAIN_OUTPUTS, tiny=_tiny_strain)
def strain(params: dict) -> dict:
    """Strain at the balance point P_z = P_xy (eqn 46) with the task's method, plus the
    start and final configurations when ``keep_positions`` is set. E = 0 needs no electrostatics (strain 0: kernel.solvers)."""
    s = structure(params)
    res, outputs = _solve(params, s, record=False)
    dims, coords = {}, {}
    if params["keep_positions"] and params["method"] != "linear":  # only Fig. 4 draws them: N x 6 numbers per task otherwise
        pos, dims, coords = _positions(s, res)
        outputs.update(pos)
    return {"outputs": outputs, "dims": dims, "coords": coords, "status": res.status,
            "message": res.message}


# --- linear (every boundary convention from one structure) ----------------------------------

_PER_BOUNDARY = ("strain_coefficient", "strain_coefficient_err", "strain_coefficient_frozen",
                 "strain_coefficient_relaxation", "strain", "strain_err", "dP_dip", "U_el")


@register("linear", outputs=_PER_BOUNDARY + ("Y_relaxed", "chi", "Y_MD", "mu",
                                             "force_rms_error", "n_force_evals",
                                             "cg_iterations"), tiny=_tiny_size)
def linear_scene(params: dict) -> dict:
    """Linear-response strain (``kernel.linear.linear_strain_boundaries``) of one structure for
    every boundary convention (dim ``boundary``): the coefficient Sigma/E^2 [m^2/V^2] with its
    frozen-structure and relaxation parts, and the strain at the task's E. One dipolar
    evaluation and one CG solve; the conventions differ only by the surface term's shape
    derivative."""
    from kernel import linear
    from kernel.constants import BOUNDARIES
    if params["induction"]:
        raise ValueError("the linear scene computes every boundary from one set of dipoles; "
                         "with induction the dipoles depend on the boundary: use the strain "
                         "scene with method: linear and a boundary axis")
    t0 = time.perf_counter()
    s = structure(params)
    model = _model(params, s, boundary="tinfoil")
    results = linear.linear_strain_boundaries(model, displacements=False)
    e2 = params["E"] ** 2 if params["E"] else float("nan")
    rows = [results[b] for b in BOUNDARIES]
    per = {"strain_coefficient": [r.strain_coefficient for r in rows],
           "strain_coefficient_err": [r.strain_coefficient_err for r in rows],
           "strain_coefficient_frozen": [r.strain_frozen / e2 for r in rows],
           "strain_coefficient_relaxation": [r.strain_relaxation / e2 for r in rows],
           "strain": [r.strain for r in rows], "strain_err": [r.strain_err for r in rows],
           "dP_dip": [r.dP_dip for r in rows],
           "U_el": [float(r.details.get("U_el", 0.0)) for r in rows]}
    r = results["tinfoil"]
    outputs = {k: np.asarray(v, float) for k, v in per.items()}
    outputs.update(Y_relaxed=r.Y_relaxed, chi=model.chi, Y_MD=model.Y_MD, mu=model.mu_rms,
                   force_rms_error=r.force_rms_error, n_force_evals=float(r.n_force_evals),
                   cg_iterations=float(r.cg_iterations), wall_time=time.perf_counter() - t0)
    return {"outputs": outputs, "dims": {k: ("boundary",) for k in per},
            "coords": {"boundary": np.array(BOUNDARIES, dtype=object)}, "status": r.status,
            "message": r.message}


# --- design (strain per V^2 and the onset field of perfect lattices: the design map) --------

_DESIGN_OUTPUTS = ("strain_coefficient", "strain_coefficient_err", "strain_coefficient_maxwell",
                   "E_onset", "strain_onset", "onset_mode", "E_fold", "E_onset_linear",
                   "strain_maxwell_onset", "E_c", "chi", "Y_MD", "n_force_evals")


@register("design", outputs=_DESIGN_OUTPUTS, tiny=_tiny_size)
def design_scene(params: dict) -> dict:
    """What a composite maker reads off a perfect lattice (``kernel.onset``): the strain
    coefficient Sigma/E^2 [m^2/V^2] (``kernel.linear``, the task's boundary) beside the Maxwell
    coefficient of eqn 47 (a contraction), and the field up to which the quasi-static balance
    stays a stable minimum, E_onset [V/m], with the strain there and how it ends (onset_mode:
    the index in ``kernel.onset.ONSET_MODES``), the end of the branch E_fold, the small-strain
    estimate E_onset_linear and eqn A5's E_c. The onset is that of the infinite lattice (the
    whole Brillouin zone): the task's N sets only the box of the strain coefficient, which is
    the same for every N on a perfect lattice. The E of the task is a reference: every output
    is independent of it (the dipolar terms scale as E^2)."""
    from kernel import linear, onset, theory
    t0 = time.perf_counter()
    s = structure(params)
    model = _model(params, s)
    lin = linear.linear_strain(model, displacements=False)
    net = onset.lattice_network(model)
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
               "E_c": e_c, "chi": model.chi, "Y_MD": model.Y_MD,
               "n_force_evals": float(lin.n_force_evals),
               "onset_wavevector": np.asarray(res.k_soft, float),
               "onset_polarisation": np.asarray(res.polarisation, float),
               "wall_time": time.perf_counter() - t0}
    message = (f"onset: {res.mode} at E = {res.E_onset:.4g} V/m (strain {res.strain_onset:+.4g}); "
               f"branch ends (fold) at {res.E_fold:.4g} V/m; small-strain Bloch onset "
               f"{res.E_linear:.4g} V/m; Sigma/E^2 = {lin.strain_coefficient:.4e} m^2/V^2 "
               f"(lattice sums agree to {check:.1e}); {res.n_k} wavevectors")
    return {"outputs": outputs,
            "dims": {"onset_wavevector": ("xyz",), "onset_polarisation": ("xyz",)},
            "coords": {"xyz": np.array(["x", "y", "z"], dtype=object)},
            "status": "converged", "message": message}


# --- trajectory (the md time series of the Appendix B protocol) ------------------------------

MAX_TIME_POINTS = 4000
"""Per-step series longer than this are averaged in contiguous blocks (display resolution;
the per-cycle series are kept whole)."""


def _blocks(x: np.ndarray, m: int) -> np.ndarray:
    n = len(x) // m * m
    head = x[:n].reshape(-1, m).mean(axis=1)
    return np.concatenate([head, [x[n:].mean()]]) if n < len(x) else head


@register("trajectory", outputs=_STRAIN_OUTPUTS, tiny=_tiny_strain)
def trajectory(params: dict) -> dict:
    """The md protocol with its time series: P_z_t, P_xy_t, strain_t (dim ``time``, block
    averages of at most MAX_TIME_POINTS points) and cycle_strain, cycle_dP (dim ``cycle``)."""
    if params["method"] != "md":
        raise ValueError("the trajectory scene needs method: md (the quasistatic and linear "
                         "methods have no time)")
    s = structure(params)
    res, outputs = _solve(params, s, record=True)
    dims, coords = {}, {}
    ser = res.series or {}
    if len(ser.get("time", ())):
        m = max(1, int(np.ceil(len(ser["time"]) / MAX_TIME_POINTS)))
        coords["time"] = _blocks(np.asarray(ser["time"], float), m)
        for name in ("P_z", "P_xy", "strain"):
            outputs[f"{name}_t"] = _blocks(np.asarray(ser[name], float), m)
            dims[f"{name}_t"] = ("time",)
    if len(ser.get("cycle_strain", ())):
        coords["cycle"] = np.arange(1, len(ser["cycle_strain"]) + 1)
        outputs["cycle_time"] = np.asarray(ser["cycle_time"], float)
        outputs["cycle_strain"] = np.asarray(ser["cycle_strain"], float)
        outputs["cycle_dP"] = np.asarray(ser["cycle_dP"], float)
        dims.update({"cycle_time": ("cycle",), "cycle_strain": ("cycle",),
                     "cycle_dP": ("cycle",)})
    return {"outputs": outputs, "dims": dims, "coords": coords, "status": res.status,
            "message": res.message}


# --- theory (closed forms of kernel.theory only) ---------------------------------------------

@register("theory", outputs=("strain_maxwell", "eps_eff", "Y_eff", "r_p", "mu", "A", "E_c",
                             "Gamma"))
def theory_scene(params: dict) -> dict:
    """Closed forms: Maxwell strain (eqn 47), eps~ (eqn 30), Y~ (eqn 31), lattice constant r_p,
    dipole moment (eqn 15), stability coefficient A (eqn A4), critical field E_c (eqn A5) and
    coupling Gamma (eqn 22). No particles, no Ewald."""
    from kernel import dipoles, lattice, theory
    kind = params["lattice"]
    r_p = float(lattice.lattice_constant(kind, eta=params["eta"], sigma=params["sigma"]))
    common = {"eps_p": params["eps_p"], "eps_m": params["eps_m"]}
    mu = float(dipoles.dipole_moment(params["E"], sigma=params["sigma"], **common))
    notes = []
    if mu == 0:   # psi = E_elastic / V_ij is infinite without dipoles: nothing can clamp
        A = math.inf
        notes.append(f"A is infinite ({_no_dipoles(params)}: no dipolar attraction)")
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
        "strain_maxwell": _maxwell_strain(params),
        "eps_eff": float(theory.effective_permittivity(eta=params["eta"], **common)),
        "Y_eff": float(theory.composite_modulus(Y=params["Y"], eta=params["eta"])),
        "r_p": r_p, "mu": mu,
        "A": A,
        "E_c": float(theory.critical_field(Y=params["Y"], rp_reduced=r_p / params["sigma"],
                                           **common)),
        "Gamma": gamma,
        "n_force_evals": 0.0,
    }
    return {"outputs": out, "status": "converged", "message": "; ".join(notes)}
