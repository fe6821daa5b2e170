"""Names, units and long names of every variable a cube or record holds: one table.

Units are strings of the one unit table :data:`pipeline.store.units.UNITS` (read the same way
by UDUNITS-2/cf_xarray and plain pint); None: a string variable, which carries no units. A
scene whose outputs are not in the table declares them when it registers
(:func:`add_variables`, called by :func:`pipeline.scenes.registry.register`), in units of that
table.
"""
from __future__ import annotations

from pipeline.store.units import check_units

__all__ = ["VARIABLES", "describe_variable", "variable_attrs", "add_variables",
           "remove_variables"]

VARIABLES = {
    "strain": ("1", "strain along the field, (L_z - L_z0)/L_z0"),
    "strain_err": ("1", "error estimate of the strain"),
    "U_el": ("J", "electrostatic energy per particle"),
    "P_z": ("Pa", "pressure tensor component zz"),
    "P_xy": ("Pa", "lateral pressure (P_xx + P_yy)/2"),
    "chi": ("N/m", "spring constant"),
    "Y_MD": ("Pa", "modulus of the spring network (uniaxial, constant volume)"),
    "mu": ("coulomb m", "dipole moment per particle (RMS)"),
    "force_rms_error": ("N", "RMS error of the dipolar forces"),
    "force_rms_error_est": ("N", "estimated RMS error of the dipolar forces (Wang-Holm)"),
    "energy_error": ("J", "error of the electrostatic energy per particle"),
    "wall_time": ("s", "wall-clock run time of the task"),
    "n_force_evals": ("1", "number of force evaluations"),
    "n_contacts": ("1", "pairs held by the repulsive core at the equilibrium"),
    "E_first_contact": ("V/m", "smallest field at which relaxation pulls a pair into the core "
                               "(NaN without contact)"),
    "strain_coefficient": ("m^2/V^2", "linear-response strain coefficient Sigma/E^2"),
    "strain_coefficient_err": ("m^2/V^2", "error estimate of the strain coefficient"),
    "strain_coefficient_frozen": ("m^2/V^2", "frozen-structure part of Sigma/E^2 (dipolar "
                                            "stress of the start)"),
    "strain_coefficient_relaxation": ("m^2/V^2", "relaxation part of Sigma/E^2 (dipolar forces "
                                                "moving the particles)"),
    "strain_frozen": ("1", "frozen-structure part of the linear-response strain"),
    "strain_frozen_err": ("1", "error estimate of the frozen-structure part"),
    "strain_relaxation": ("1", "relaxation part of the linear-response strain"),
    "strain_relaxation_err": ("1", "error estimate of the relaxation part"),
    "dP_dip": ("Pa", "dipolar P_z - P_xy of the starting structure"),
    "Y_relaxed": ("Pa", "relaxed modulus of the spring network (uniaxial, constant volume)"),
    "cg_iterations": ("1", "conjugate-gradient iterations of the linear-response solves"),
    "time_per_eval": ("s", "wall-clock time per force evaluation"),
    "alpha": ("1/m", "Ewald splitting parameter"),
    "r_cut": ("m", "Ewald real-space cutoff"),
    "k_max": ("1", "largest reciprocal-space index (max over axes)"),
    "mesh": ("1", "SPME mesh points per axis (max over axes)"),
    "order": ("1", "SPME B-spline interpolation order"),
    "strain_maxwell": ("1", "Maxwell strain of the composite (eqn 26 with eqns 30-31)"),
    "strain_theory": ("1", "closed-form electrostriction strain"),
    "N_actual": ("1", "number of particles simulated"),
    "L_z": ("m", "box length along the field"),
    "L_x": ("m", "box length along x, normal to the field"),
    "L_y": ("m", "box length along y, normal to the field"),
    "lateral_ratio": ("1", "lateral strain ratio L_x/L_y - 1 (orthorhombic relaxation; 0 when "
                           "tetragonal)"),
    "lateral_ratio_err": ("1", "error estimate of the lateral strain ratio"),
    "eps_eff": ("1", "effective permittivity of the composite (eqn 30)"),
    "Y_eff": ("Pa", "composite modulus (eqn 31)"),
    "r_p": ("m", "lattice constant"),
    "A": ("1", "stability coefficient of psi (eqn A4)"),
    "E_c": ("V/m", "critical clamping field (eqn A5)"),
    "Gamma": ("1", "dipolar coupling parameter (eqn 22): pair energy over k_B T"),
    "coupling": ("1", "dipolar coupling g = rho^2 mu^2 / (4 pi eps0 eps_m Y): the dipolar "
                      "stress scale over the host modulus"),
    "positions_start": ("m", "particle positions of the starting structure"),
    "positions_final": ("m", "particle positions at the result"),
    "box_start": ("m", "box edges of the starting structure"),
    "box_final": ("m", "box edges at the result"),
    "P_z_t": ("Pa", "pressure tensor zz vs time (block averages)"),
    "P_xy_t": ("Pa", "lateral pressure vs time (block averages)"),
    "strain_t": ("1", "strain vs time"),
    "dP_t": ("Pa", "P_z - P_xy vs time (block averages)"),
    "n_contacts_t": ("1", "pairs held by the repulsive core vs time (block averages)"),
    "cycle_n_contacts": ("1", "mean pairs held by the repulsive core over each cycle's gather"),
    "t_first_contact": ("s", "md: simulated time at which a pair first reached the core (NaN "
                             "without contact)"),
    "cycle_time": ("s", "simulation time at the end of each protocol cycle"),
    "cycle_strain": ("1", "strain during each protocol cycle"),
    "cycle_dP": ("Pa", "mean P_z - P_xy gathered in each protocol cycle"),
    "atom": ("1", "particle index"),
    "xyz": ("1", "Cartesian component"),
    "cycle": ("1", "protocol cycle (Appendix B)"),
    "cpu_time": ("s", "CPU time of the worker process spent on the task"),
    "strain_coefficient_maxwell": ("m^2/V^2", "Maxwell strain coefficient Sigma_M/E^2 of the "
                                             "composite (eqn 47; negative: a contraction)"),
    "E_onset": ("V/m", "field at which the quasi-static balance of the perfect lattice stops "
                         "being a stable minimum (0: at any field; inf: never)"),
    "strain_onset": ("1", "strain along the field at the onset field"),
    "onset_mode": ("1", "how the branch of balances ends: 0 none, 1 bloch (a lattice mode), "
                        "2 shear (a long-wavelength shear), 3 fold (the strain runs away), "
                        "4 contact (pairs reach the core)"),
    "E_fold": ("V/m", "field at which the branch of balances on the tetragonal path ends "
                        "(clamping; inf: it does not)"),
    "E_onset_linear": ("V/m", "small-strain estimate of the Bloch onset field (generalised "
                                "eigenvalue problem at the start)"),
    "strain_maxwell_onset": ("1", "Maxwell strain of the composite at the onset field (eqn 47)"),
    "onset_wavevector": ("1/m", "wavevector of the soft lattice mode at the onset"),
    "onset_polarisation": ("1", "unit displacement of the soft lattice mode at the onset"),
    "worker": (None, "worker that computed the task (host:pid)"),
    # what the structure did (kernel.structure, at the end of a strain or trajectory task)
    "n_clusters": ("1", "clusters of particles in contact (two or more particles)"),
    "largest_cluster": ("1", "particles in the largest cluster"),
    "cluster_fraction": ("1", "fraction of the particles in clusters"),
    "mean_cluster_size": ("1", "mean number of particles per cluster"),
    "mean_extent_z": ("1", "mean height along z of the clusters that do not span the box, in "
                           "units of sigma"),
    "spans_z": ("1", "a cluster spans the periodic box along z (1) or none does (0)"),
    "n_spanning_z": ("1", "clusters that span the periodic box along z"),
    "contact_cos2": ("1", "mean squared cosine of the contact bonds against the field (1/3: "
                          "isotropic, 1: all along z)"),
}


def describe_variable(name: str) -> tuple[str | None, str]:
    """(units, long_name) of a data variable; unknown names get units '1' and their name."""
    return VARIABLES.get(name, ("1", name.replace("_", " ")))


def variable_attrs(name: str) -> dict:
    """The netCDF attributes of a data variable: long_name, and units unless it is a string."""
    units, long_name = describe_variable(name)
    return {"long_name": long_name} if units is None else {"units": units,
                                                           "long_name": long_name}


def add_variables(table: dict) -> tuple:
    """Add ``{name: (units, long_name)}`` to :data:`VARIABLES`; returns the names that were
    new. A name already there with another meaning is refused (one name, one quantity)."""
    for name, entry in table.items():
        entry = tuple(entry)
        check_units(entry[0], f"variable {name!r}")
        if name in VARIABLES and VARIABLES[name] != entry:
            raise ValueError(f"variable {name!r} is already defined as {VARIABLES[name]}; "
                             f"got {entry}: choose another name")
    new = tuple(k for k in table if k not in VARIABLES)
    VARIABLES.update({k: tuple(v) for k, v in table.items()})
    return new


def remove_variables(names) -> None:
    """Remove variables added by :func:`add_variables` (tests that register a scene)."""
    for n in names:
        VARIABLES.pop(n, None)
