"""The parameter table: every task parameter once, with its default, validator, units, long
name and the source of its default (STYLE.md points 7-8).

Defaults are the paper's wherever the paper states a value; ``source`` says where each comes
from (``python -m pipeline campaign --help`` prints the table: :func:`pipeline.campaign.schema.
schema_table`). ``common`` parameters (the structure, the materials, the budget) are accepted by
every scene; the others only by the scenes that name them in their registration
(:mod:`pipeline.scenes.registry`): which scenes use a parameter is read from the registry, never
written here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from kernel.constants import (BOUNDARIES, DEFAULT_BOUNDARY, DEFAULT_MAX_EXTENSION,
                              DEFAULT_RELAXATION, DEFAULT_SPRING_LAW, DEFAULT_STRAIN_METHOD,
                              LATTICES, MAX_POLYDISPERSITY, RELAXATIONS, SPRING_LAWS,
                              STRAIN_METHODS)

from pipeline.campaign.validators import _boolean, _choice, _integer, _number, _time_step

__all__ = ["ParamSpec", "PARAMS"]


@dataclass(frozen=True)
class ParamSpec:
    """One task parameter: default, validator, units and long_name (for the netCDF attrs), the
    source of the default, and whether every scene accepts it (``common``)."""

    name: str
    default: Any
    check: Callable
    units: str
    long_name: str
    source: str
    common: bool = True
    # False for parameters added after tasks were first stored: at their default they are left
    # out of the task key, so the records of every existing campaign keep their keys.
    keyed_at_default: bool = True


def _specs(*specs: ParamSpec) -> dict:
    return {s.name: s for s in specs}


# Bounds beyond which no task could run (the arithmetic overflows or the physics is meaningless);
# each says why, in the message a user sees.
_BEYOND_BREAKDOWN = "above any material's dielectric strength (below 1e10 V/m)"
_PRECISION_FLOOR = 1e-12

PARAMS: dict[str, ParamSpec] = _specs(
    ParamSpec("lattice", "bcc", _choice(LATTICES), "1", "particle arrangement",
              "paper Fig. 4: the BCC composite with N = 1024 is its showcase"),
    ParamSpec("E", 250e6, _number(ge=0, le=1e11, why=_BEYOND_BREAKDOWN), "V/m",
              "applied electric field along z",
              "paper section 5: 250 MV/m, the largest field used"),
    ParamSpec("eta", 0.0083, _number(gt=0, lt=1), "1", "particle volume fraction",
              "paper section 4 (the 0.083 printed in section 5 is a typo: it would not give "
              "the quoted r_p = 4, 5, 6.3 sigma; docs/decisions.md)"),
    ParamSpec("delta", 0.0, _number(ge=0, le=100, why="a displacement of 100 particle "
                                                        "diameters leaves no lattice"),
              "1", "site randomness (eqn 54), in units of sigma",
              "paper eqn 54: perfect lattice"),
    ParamSpec("ell", 1.0, _number(ge=0.01, le=100, why="a box 100 times longer than wide "
                                                        "holds no 3-D structure"),
              "1", "initial distortion ratio c/a", "paper section 5: undistorted lattice"),
    ParamSpec("Y", 0.1e6, _number(gt=0, le=1e13, why="stiffer than diamond (1.2e12 Pa)"),
              "Pa", "Young's modulus of the host matrix", "paper section 5: Y = 0.1 MPa"),
    ParamSpec("eps_p", 100.0, _number(ge=1, le=1e6, why="above any known permittivity"),
              "1", "relative permittivity of the particles", "paper section 5"),
    ParamSpec("eps_m", 2.0, _number(ge=1, le=1e6, why="above any known permittivity"),
              "1", "relative permittivity of the host matrix", "paper section 5"),
    ParamSpec("sigma", 200e-9, _number(ge=1e-10, le=1.0, why="particles from an atom to a "
                                                            "metre", why_low="smaller than an atom"),
              "m", "particle diameter", "paper section 4: 200 nm"),
    ParamSpec("N", 1024, _integer(ge=2), "1", "number of particles",
              "paper Fig. 4 (BCC, N = 1024); lattices use gamma*round((N/gamma)^(1/3))^3"),
    ParamSpec("n_cells", None, _integer(ge=1, allow_none=True), "1",
              "unit cells per box edge",
              "null: resolved from N as round((N/gamma)^(1/3)); ignored for random"),
    ParamSpec("temperature", 300.0, _number(ge=0, le=1e5, why="far above where any elastomer "
                                                            "decomposes"),
              "K", "thermostat temperature",
              "not stated in the paper; room temperature (its section 6 mentions it)"),
    ParamSpec("boundary", DEFAULT_BOUNDARY, _choice(BOUNDARIES), "1",
              "electrostatic boundary condition",
              "docs/boundaries.md: conducting surroundings, the bulk limit and the film between "
              "electrodes at fixed voltage; vacuum-box-center reproduces the paper's numbers",
              common=False),
    ParamSpec("method", DEFAULT_STRAIN_METHOD, _choice(STRAIN_METHODS), "1", "strain solver",
              "docs/physics.md: the fast path (T = 0); md is the paper's Appendix B protocol; "
              "linear the exact small-field limit",
              common=False),
    ParamSpec("induction", False, _boolean, "1", "mutual induction of dipoles (eqn 14 sum)",
              "docs/decisions.md: off unless asked (paper eqn 20 estimate: weak)"),
    ParamSpec("accuracy", 1e-5, _number(ge=_PRECISION_FLOOR, lt=1,
                                        why_low="Ewald sums cannot reach a relative force error "
                                            "below about 1e-12 in double precision"), "1",
              "relative RMS Ewald force error target",
              "docs/decisions.md: RMS force error / ewald.force_scale; 1e-5 keeps the "
              "cut-off bias of P_z - P_xy below 1e-4"),
    ParamSpec("dt", 380e-12, _time_step, "s", "MD time step",
              "paper section 5: h = 380 ps; auto: the largest safe step, at most 380 ps"),
    ParamSpec("density", 6020.0, _number(gt=0, le=1e5, why="denser than any material "
                                                         "(osmium: 22,590 kg/m^3)"),
              "kg/m^3", "particle mass density",
              "not in the paper; BaTiO3 (a typical high-permittivity filler), 6020 kg/m^3"),
    ParamSpec("seed", 0, _integer(ge=0, le=2**53, why="seeds are hashed as floating-point "
                                                    "numbers, exact up to 2^53"), "1",
              "random seed of the structure",
              "0; seeds: n in a campaign makes a seed axis 0..n-1"),
    # strain solver settings (kernel.solvers defaults; paper section 5 where it gives them)
    ParamSpec("s", 1e-3, _number(gt=0, lt=1), "1", "md: relative box increment per cycle",
              "kernel.solvers.DEFAULT_S (the paper gives no value)", common=False),
    ParamSpec("t_equil", 380e-9, _number(gt=0, le=1.0), "s", "md: equilibration time per cycle",
              "paper section 5: Delta tau = 380 ns", common=False),
    ParamSpec("t_gather", 38e-9, _number(gt=0, le=1.0), "s", "md: statistics time per cycle",
              "paper section 5: Delta t = 38 ns", common=False),
    ParamSpec("max_cycles", 400, _integer(ge=1, le=10_000, why="25 times the default; a run "
                                                             "that needs more is not converging"),
              "1", "md: cycles before giving up",
              "kernel.solvers.solve_md default", common=False),
    ParamSpec("refine_s", False, _boolean, "1", "md: halve s at each sign change",
              "kernel.solvers.solve_md default (faithful protocol)", common=False),
    # md limits that can stop a run (kernel.solvers.solve_md): each message names its parameter
    ParamSpec("s_min", 1e-6, _number(ge=1e-14, lt=1, why_low="the box parameter resolves "
                                                         "about 1e-14 in double precision"),
              "1", "md: refine_s stops when s falls below this",
              "kernel.solvers.solve_md default", common=False, keyed_at_default=False),
    ParamSpec("n_window", 8, _integer(ge=2, le=1000, why="1000 cycles are 418 us at the paper's "
                                                         "cycle"),
              "1", "md: cycles of the convergence test and of the final average",
              "kernel.solvers.solve_md default", common=False, keyed_at_default=False),
    ParamSpec("strain_limit", 0.9, _number(gt=0, lt=1, why="a strain of -1 collapses the box"),
              "1", "md: |strain| at which a run still pulling the same way is a runaway "
              "(status clamped)", "kernel.solvers.solve_md default", common=False,
              keyed_at_default=False),
    ParamSpec("max_inner_steps", 4096, _integer(ge=1, le=2**20, why="a million core sub-steps "
                                                                  "per step: lower dt instead"),
              "1", "md: most core sub-steps per time step (status unstable beyond)",
              "kernel.fast_pairs.DEFAULT_MAX_INNER_STEPS", common=False,
              keyed_at_default=False),
    ParamSpec("energy_tol", 0.05, _number(gt=0, le=1, why="a drift as large as the energy "
                                                        "in motion checks nothing"),
              "1", "md: largest drift of the extended energy per cycle, in units of 3/2 N kT "
              "+ max |U - U_0| (status unstable beyond)",
              "kernel.solvers.md_cycle.DEFAULT_ENERGY_TOL (velocity Verlet at the safe step "
              "keeps about 3 %)", common=False, keyed_at_default=False),
    ParamSpec("strain_tol", 1e-6, _number(ge=_PRECISION_FLOOR, lt=1,
                                          why_low="the relaxation's force tolerance is strain_tol "
                                              "x chi x bond length: below about 1e-12 it is "
                                              "under the rounding noise of the forces "
                                              "(positions resolve 2.2e-16 of the box) and "
                                              "is never met"), "1",
              "quasistatic: strain tolerance",
              "kernel.solvers.solve_quasistatic default", common=False),
    ParamSpec("keep_positions", False, _boolean, "1",
              "store start and final positions and boxes (atom, xyz dims)",
              "off: only Fig. 4 draws them (N x 6 numbers per task otherwise)",
              common=False),
    # convergence scene only: the tight Ewald accuracy the errors are measured against.
    ParamSpec("reference_accuracy", 1e-9, _number(ge=_PRECISION_FLOOR, lt=1,
                                                  why_low="Ewald sums cannot reach a relative force "
                                                      "error below about 1e-12 in double "
                                                      "precision"), "1",
              "relative accuracy of the reference calculation",
              "far below any accuracy a campaign sweeps (docs/campaigns.md)",
              common=False),
    # beyond the paper (its Section 7): new axes whose defaults keep every stored task's key
    ParamSpec("relax", DEFAULT_RELAXATION, _choice(RELAXATIONS), "1",
              "box lengths relaxed at constant volume",
              "docs/physics.md: L_x = L_y as the paper; orthorhombic frees L_x/L_y too (the "
              "BCC -> BCO, FCC -> FCO question of its Section 7; quasistatic only)",
              common=False, keyed_at_default=False),
    ParamSpec("springs", DEFAULT_SPRING_LAW, _choice(SPRING_LAWS), "1", "bond force law",
              "docs/physics.md: Hookean springs (paper Section 3); fene and langevin chains keep "
              "the small-strain modulus and lock at the contour length",
              common=False, keyed_at_default=False),
    ParamSpec("max_extension", None, _number(gt=1, le=1e3, allow_none=True,
                                             why="a chain that long is Hookean at any strain "
                                                 "a task can reach"), "1",
              "chain contour length over the bond's rest length (fene, langevin)",
              f"null: {DEFAULT_MAX_EXTENSION:g} (16 Kuhn segments: Gaussian statistics hold to a "
              "third of the contour length, the paper's 30-40 % strain; docs/physics.md)",
              common=False, keyed_at_default=False),
    ParamSpec("polydispersity", 0.0, _number(ge=0, le=MAX_POLYDISPERSITY,
                                             why="the log-normal radii then span more than a "
                                                 "factor of 20"), "1",
              "relative standard deviation of the particle radius (log-normal)",
              "docs/physics.md: 0, the paper's equal spheres; mean R^3 = (sigma/2)^3 keeps eta "
              "and the box, springs graded by the mean surface (its Section 7)",
              common=False,
              keyed_at_default=False),
    # the quasi-static solver's limits (kernel.solvers.solve_quasistatic): each is the user's
    # to raise, and a task stopped by one says so by this name
    ParamSpec("max_relax_steps", None, _integer(ge=1, le=10_000_000, allow_none=True,
                                                why="the budget max_force_evals bounds it "
                                                    "anyway: leave it null"), "1",
              "quasistatic: Newton steps per relaxation",
              "kernel.solvers.solve_quasistatic default: null, bounded by the task's budget "
              "(max_force_evals, max_task_seconds) alone",
              common=False, keyed_at_default=False),
    ParamSpec("max_expansions", 40, _integer(ge=1, le=10_000, why="each expansion at least "
                                                               "doubles the step: 40 span 2^40"),
              "1", "quasistatic: bracket expansions of the balance search",
              "kernel.solvers.solve_quasistatic default", common=False, keyed_at_default=False),
    ParamSpec("max_saddle_restarts", 2, _integer(ge=0, le=1000), "1",
              "quasistatic: restarts of the balance search from a saddle",
              "kernel.solvers.solve_quasistatic default", common=False, keyed_at_default=False),
    ParamSpec("max_branch_restarts", 4, _integer(ge=0, le=1000), "1",
              "quasistatic: restarts of the balance search past a jump of P_z - P_xy",
              "kernel.solvers.solve_quasistatic default", common=False, keyed_at_default=False),
    # per-task budget: a task that reaches it ends not-converged/failed with the reason
    ParamSpec("max_force_evals", 1_000_000, _integer(ge=1), "1",
              "largest number of force evaluations of one task",
              "docs/campaigns.md: above the most an md task at the defaults takes (400 cycles "
              "x 1100 steps = 440,000)", keyed_at_default=False),
    ParamSpec("max_task_seconds", 3600.0, _number(gt=0, le=3.2e7, why="a year"), "s",
              "largest wall-clock time of one task",
              "docs/campaigns.md: an hour, above the largest shipped task (stability-large, "
              "minutes)", keyed_at_default=False),
)
