"""Kernel steps that several scenes share: the starting structure, its dipoles, the tuned
dipolar parameters, the force-field model, the tiny copy of a task for the warm-up.

Kernel modules are imported inside the functions: the scene registry is read by the command
line's parser, which must not load Numba.
"""
from __future__ import annotations

import numpy as np

from kernel.constants import DEFAULT_SPRING_LAW, GAMMA

__all__ = ["structure", "dipoles_of", "no_dipoles", "tuned", "parameter_outputs",
           "PARAMETER_OUTPUTS", "model", "MODEL_PARAMS", "coupling", "maxwell_strain",
           "tiny_size"]

MODEL_PARAMS = {"E": "E", "Y": "Y", "eps_p": "eps_p", "eps_m": "eps_m", "boundary": "boundary",
                "accuracy": "accuracy", "induction": "induction", "density": "density",
                "spring_law": "springs", "max_extension": "max_extension"}
"""Keyword of ``kernel.forcefield.build_model`` -> the task parameter that sets it."""

# Defaults of the parameters a scene without springs does not accept (its model is Hookean).
_MODEL_DEFAULTS = {"springs": DEFAULT_SPRING_LAW, "max_extension": None}


def tiny_size(params: dict) -> dict:
    """The same task on the smallest system the kernel builds (compiles the same code)."""
    p = dict(params)
    # n_cells = 3: the smallest lattice with a unique minimum image for every bond (springs)
    if p["lattice"] == "random":
        p["N"], p["n_cells"] = 64, None
    else:
        p["n_cells"] = 3
        p["N"] = GAMMA[p["lattice"]] * 27
    p["delta"] = 0.0
    return p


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


def no_dipoles(params: dict) -> str:
    """Why a task has no dipoles (E = 0, or particles as polarisable as the matrix)."""
    if params["E"] == 0:
        return "E = 0: no dipoles"
    return "eps_p = eps_m: the particles carry no dipole (beta = 0, eqn 15)"


def tuned(box, n, mu, *, accuracy, prefactor, method="auto"):
    """Dipolar parameters at ``accuracy`` (``dipolar.tune``; "auto": the production method)."""
    from kernel import dipolar
    mu_rms = float(np.sqrt(np.mean(mu**2)))
    return dipolar.tune(box, n, mu_rms, accuracy=accuracy, prefactor=prefactor, method=method,
                        spread=dipolar.moment_spread(mu))


PARAMETER_OUTPUTS = ("alpha", "r_cut", "k_max", "mesh", "order")


def parameter_outputs(ep) -> dict:
    """alpha, r_cut and the reciprocal cutoff: k_max (plain Ewald) or mesh and order (SPME), NaN
    for the method not used."""
    from kernel import dipolar
    spme = isinstance(ep, dipolar.PMEParams)
    nan = float("nan")
    return {"alpha": ep.alpha, "r_cut": ep.r_cut,
            "k_max": nan if spme else float(max(ep.k_max)),
            "mesh": float(max(ep.mesh)) if spme else nan, "order": float(ep.order) if spme else nan}


def model(params: dict, s, *, boundary=None):
    """The force-field model of the structure ``s`` (kernel.forcefield.build_model) with the
    task's materials, field, accuracy and spring law; ``boundary`` overrides the task's."""
    from kernel import forcefield
    options = {kw: params.get(name, _MODEL_DEFAULTS.get(name))
               for kw, name in MODEL_PARAMS.items()}
    if boundary is not None:
        options["boundary"] = boundary
    return forcefield.build_model(s, **options)


def coupling(params: dict) -> float:
    """The dipolar coupling g of the task (kernel.theory.dipolar_coupling) [1]: at a given
    structure the temperature-zero strain depends on the materials and the field only through
    it."""
    from kernel import theory
    return float(theory.dipolar_coupling(E=params["E"], eta=params["eta"],
                                         eps_p=params["eps_p"], eps_m=params["eps_m"],
                                         Y=params["Y"], sigma=params["sigma"]))


def maxwell_strain(params: dict) -> float:
    """Eqn 26 with the composite eps~ and Y~ of eqns 30-31 (eqn 47): a contraction [1]."""
    from kernel import theory
    coef = theory.maxwell_strain_coefficient(eps_p=params["eps_p"], eps_m=params["eps_m"],
                                             Y=params["Y"], eta=params["eta"])
    return -float(coef) * params["E"] ** 2
